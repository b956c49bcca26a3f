//! CDR framing. A teleimp sample is a top-level struct of 8-byte scalars and fixed arrays
//! with no padding, every scalar at a multiple of 8 bytes from its start
//! (`ipc_types::schema::check_tiling`), so its bytes are its plain CDR (XCDR1)
//! little-endian encoding: a message is the encapsulation header followed by them.

use crate::FormatError;
use ipc_types::schema::StructDesc;

/// CDR_LE encapsulation: representation id 0x0001, options 0.
pub const ENCAPSULATION: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// Appends the message for `sample` (its bytes) to `out`.
pub fn frame_into(sample: &[u8], out: &mut Vec<u8>) {
    out.extend_from_slice(&ENCAPSULATION);
    out.extend_from_slice(sample);
}

/// The sample bytes of a message of type `desc`, after checking its length and header.
pub fn unframe<'a>(desc: &StructDesc, message: &'a [u8]) -> Result<&'a [u8], FormatError> {
    if message.len() != ENCAPSULATION.len() + desc.size {
        let (name, size, len) = (desc.name, desc.size, message.len());
        return Err(FormatError::MessageLength { name, size, len });
    }
    if message[..4] != ENCAPSULATION {
        let header = message[..4].try_into().expect("4 bytes");
        return Err(FormatError::Encapsulation(header));
    }
    Ok(&message[4..])
}

#[cfg(test)]
mod tests {
    use super::*;
    use ipc_types::schema::{check_tiling, Described};
    use ipc_types::{EmgSample, SAMPLE_TYPES};

    #[test]
    fn every_sample_type_is_plain_cdr() {
        for desc in SAMPLE_TYPES {
            check_tiling(desc, 0).unwrap();
        }
    }

    #[test]
    fn frames_round_trip_and_bad_frames_are_refused() {
        let mut s = EmgSample::default();
        s.header.seq = 7;
        s.raw[2] = -1.5;
        let mut msg = Vec::new();
        frame_into(bytemuck::bytes_of(&s), &mut msg);
        assert_eq!(msg.len(), 92);
        assert_eq!(&msg[..4], &[0, 1, 0, 0]);
        assert_eq!(msg[4], 7);
        let back: EmgSample =
            bytemuck::pod_read_unaligned(unframe(&EmgSample::DESC, &msg).unwrap());
        assert_eq!(back, s);
        assert!(unframe(&EmgSample::DESC, &msg[..91])
            .unwrap_err()
            .to_string()
            .contains("must be 92 bytes"));
        msg[1] = 0; // big-endian
        assert!(unframe(&EmgSample::DESC, &msg)
            .unwrap_err()
            .to_string()
            .contains("not CDR little-endian"));
    }
}
