//! Helpers for teleimp's tests, shared so that each exists once: the counting allocator of
//! the allocation-free tests.
//!
//! Not for production code: a test binary installs [`Counting`] as its global allocator
//! (`#[global_allocator] static A: Counting = Counting;`) and asserts with [`allocations`]
//! that a sample path does not touch the heap.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

/// The system allocator, counting the allocations of each thread.
pub struct Counting;

thread_local! {
    // Per thread, so the test harness's own threads do not interfere.
    static ALLOCS: Cell<usize> = const { Cell::new(0) };
}

// SAFETY: every call is forwarded to the system allocator unchanged; the count is a
// thread-local Cell, which does not allocate.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCS.with(|c| c.set(c.get() + 1));
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

/// Allocations made so far by this thread (with [`Counting`] installed).
pub fn allocations() -> usize {
    ALLOCS.with(|c| c.get())
}

/// How many allocations `f` makes on this thread.
pub fn allocations_in(f: impl FnOnce()) -> usize {
    let before = allocations();
    f();
    allocations() - before
}
