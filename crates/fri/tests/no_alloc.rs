//! encode and decode (including the error paths) never touch the heap.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use teleimp_fri::*;

struct Counting;

thread_local! {
    // Per thread, so the test harness's own threads do not interfere.
    static ALLOCS: Cell<usize> = const { Cell::new(0) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCS.with(|c| c.set(c.get() + 1));
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn allocs() -> usize {
    ALLOCS.with(|c| c.get())
}

#[test]
fn codec_is_allocation_free() {
    let mut m = Measurement::default();
    m.msr_jnt_pos[3] = 0.5;
    let c = Command {
        cmd_flags: flags::JNTPOS,
        ..Command::default()
    };
    let mut mbuf = [0u8; MSR_SIZE];
    let mut cbuf = [0u8; CMD_SIZE];
    let mut bad_cmd = [0u8; CMD_SIZE];
    c.encode(&mut bad_cmd);
    bad_cmd[140] = 0x02; // unsupported flag
    let mut nan_msr = [0u8; MSR_SIZE];
    m.encode(&mut nan_msr);
    nan_msr[888..892].copy_from_slice(&f32::NAN.to_le_bytes());

    let before = allocs();
    for _ in 0..100 {
        m.encode(&mut mbuf);
        c.encode(&mut cbuf);
        let dm = Measurement::decode(&mbuf);
        let dc = Command::decode(&cbuf);
        assert!(dm.is_ok() && dc.is_ok());
        assert!(Measurement::decode(&mbuf[..915]).is_err());
        assert!(Command::decode(&mbuf).is_err());
        assert!(Command::decode(&bad_cmd).is_err());
        assert!(Measurement::decode(&nan_msr).is_err());
        assert!(peek_header(&mbuf).is_some());
    }
    assert_eq!(allocs() - before, 0, "codec allocated on the heap");
}
