//! An estimator instance's per-estimate bookkeeping never touches the heap, at a handover
//! (the new instance's hold-back queue is allocated once, at the start) or not.

use ipc_types::{EstimatorCommand, StiffnessEstimate};
use teleimp_handover::{Bookkeeping, Route, Window, HOLD_MAX};
use teleimp_testing::{allocations_in, Counting};

#[global_allocator]
static GLOBAL: Counting = Counting;

fn estimate(instance: u64, seq: u64) -> StiffnessEstimate {
    let mut e = StiffnessEstimate {
        instance,
        ..Default::default()
    };
    e.header.seq = seq;
    e
}

#[test]
fn a_handover_with_a_full_hold_back_is_allocation_free() {
    let (old_window, new_window) = Window::handover(1000);
    let command = |instance, w: Window| EstimatorCommand {
        instance,
        publish_from: w.from,
        publish_until: w.until,
        ..Default::default()
    };
    let (mut old, mut new) = (Bookkeeping::new(1, false), Bookkeeping::new(2, true));
    let (mut main, mut standby) = (Vec::with_capacity(8000), 0u64);
    let n = allocations_in(|| {
        let mut out = |r, seq, _| -> Result<(), ()> {
            match r {
                Route::Main => main.push(seq),
                Route::Standby => standby += 1,
            }
            Ok(())
        };
        for input in 1..2 * 900 {
            for b in [&mut old, &mut new] {
                if let Some(Some(seq)) = b.accept(input, input * 500_000) {
                    let id = b.id;
                    b.publish(seq, estimate(id, seq), &mut out).unwrap();
                }
            }
        }
        old.command(&command(1, old_window));
        new.command(&command(2, new_window));
        // The old instance stalls at 990; the new one runs on and holds 1001.. back until it
        // gives up (HOLD_MAX), then the old one comes back: its 991..=1000 are superseded.
        let mut input = 2 * 900;
        while new.gate.hold_timeouts == 0 {
            input += 1;
            let seq = (input % 2 == 1).then_some(input / 2);
            if seq.is_some_and(|s| s <= 990) {
                old.accept(input, input * 500_000);
                old.publish(input / 2, estimate(1, input / 2), &mut out)
                    .unwrap();
                new.seen(&estimate(1, input / 2));
            }
            if let Some(Some(seq)) = new.accept(input, input * 500_000) {
                new.publish(seq, estimate(2, seq), &mut out).unwrap();
            }
        }
        for seq in 1001..=1001 + HOLD_MAX as u64 {
            old.seen(&estimate(2, seq));
        }
        for seq in 991..=1010 {
            old.publish(seq, estimate(1, seq), &mut out).unwrap();
        }
        new.release(&mut out).unwrap();
    });
    assert_eq!(n, 0, "the bookkeeping allocated on the heap");
    assert_eq!(
        main.len(),
        1001 + HOLD_MAX + 1 - 10,
        "every seq but 991..=1000"
    );
    assert!(main.windows(2).all(|w| w[1] > w[0]), "in order");
    let (o, c) = (old.counters(), new.counters());
    assert_eq!(
        (o.superseded, c.hold_timeouts, c.held_back),
        (10, 1, HOLD_MAX as u64)
    );
    assert!(standby > 0);
}
