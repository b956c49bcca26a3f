//! Hand-written byte helpers for building datagrams in tests, independent of
//! the crate's encoder.
#![allow(dead_code)]

pub fn put_u16(b: &mut [u8], off: usize, v: u16) {
    b[off..off + 2].copy_from_slice(&v.to_le_bytes());
}

pub fn put_u32(b: &mut [u8], off: usize, v: u32) {
    b[off..off + 4].copy_from_slice(&v.to_le_bytes());
}

pub fn put_i32(b: &mut [u8], off: usize, v: i32) {
    b[off..off + 4].copy_from_slice(&v.to_le_bytes());
}

pub fn put_f32(b: &mut [u8], off: usize, v: f32) {
    b[off..off + 4].copy_from_slice(&v.to_le_bytes());
}

pub fn get_u16(b: &[u8], off: usize) -> u16 {
    u16::from_le_bytes([b[off], b[off + 1]])
}

pub fn get_u32(b: &[u8], off: usize) -> u32 {
    u32::from_le_bytes([b[off], b[off + 1], b[off + 2], b[off + 3]])
}

pub fn get_f32(b: &[u8], off: usize) -> f32 {
    f32::from_bits(get_u32(b, off))
}

/// A minimal valid measurement: all zero except packetSize and datagramId
/// (state 0 OFF, quality 0 UNACCEPTABLE and control 0 OTHER are all valid).
pub fn zero_msr() -> Vec<u8> {
    let mut b = vec![0u8; 916];
    put_u16(&mut b, 4, 916);
    put_u16(&mut b, 6, 0x2006);
    b
}

/// A minimal valid command: all zero except packetSize and datagramId.
pub fn zero_cmd() -> Vec<u8> {
    let mut b = vec![0u8; 376];
    put_u16(&mut b, 4, 376);
    put_u16(&mut b, 6, 0x1005);
    b
}
