//! Encoding, decoding (including every error path) and the protocol state machines never
//! touch the heap.

use teleimp_netft::*;
use teleimp_testing::{allocations as allocs, Counting};

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn codec_and_state_machines_are_allocation_free() {
    let start = Request::new(Command::StartRealTime).encode();
    let bias = Request::new(Command::SetSoftwareBias).encode();
    let mut bad = start;
    bad[0] = 0;
    let mut server = Server::<u16>::new(Scale::default());
    let mut client = Client::new(7u16, Scale::default());
    let mut mean = Mean::default();

    let before = allocs();
    for _ in 0..100 {
        assert!(server.on_datagram(1, &start, &[0.0; 6]).is_ok());
        assert!(server.on_datagram(1, &bias, &[1.0; 6]).is_ok());
        assert!(server.on_datagram(1, &bad, &[0.0; 6]).is_err());
        assert!(server.on_datagram(1, &start[..3], &[0.0; 6]).is_err());
        let (_, rec) = server.sample(&[1e9, 2.0, 3.0, 4.0, 5.0, 6.0]).unwrap();
        let bytes = rec.encode();
        let r = client.accept(&7, &bytes).unwrap();
        mean.add(&r.ft);
        assert!(client.accept(&7, &bytes).is_err());
        assert!(client.accept(&8, &bytes).is_err());
        assert!(client.accept(&7, &bytes[..35]).is_err());
        assert!(Request::decode(&[0x12, 0x34, 0, 0x99, 0, 0, 0, 0]).is_err());
        client.restart();
    }
    assert!(mean.take().is_some());
    assert_eq!(allocs() - before, 0, "the codec allocated on the heap");
}
