//! A counting global allocator, for the tests that prove a hot path allocates nothing after
//! warm-up (safety-core's cycles at full load, perception's pass over the capture): one
//! implementation instead of one per test file. A test installs it
//! (`#[global_allocator] static A: alloc_count::Counting = alloc_count::Counting;`), watches
//! the thread that runs the hot path ([`watch_this_thread`]) and reads [`allocations`].
//!
//! Only allocations on watched threads count: the test harness's main thread allocates its
//! channel wait context whenever it first blocks, which under load can fall inside a watched
//! pass (counted on every thread, safety-core's test failed 28 of 40 runs beside three busy
//! loops). The code under test is single-threaded (the safety core is a `no_std` library: it
//! cannot start a thread), so its allocations are all on the watched one.
//!
//! What it must never do: be linked into a product binary (a dev-dependency only), change what
//! an allocation does (it forwards to the system allocator), or count another thread's
//! allocations.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicU64, Ordering};

/// The counting allocator: the system allocator, counting allocations and reallocations made
/// on watched threads.
#[derive(Debug)]
pub struct Counting;

static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

thread_local! {
    static WATCHED: Cell<bool> = const { Cell::new(false) };
}

fn watched() -> bool {
    WATCHED.try_with(Cell::get).unwrap_or(false)
}

/// Starts (`true`) or stops counting the allocations of the calling thread.
pub fn watch_this_thread(on: bool) {
    WATCHED.with(|w| w.set(on));
}

/// Allocations and reallocations counted so far, on every watched thread.
pub fn allocations() -> u64 {
    ALLOCATIONS.load(Ordering::SeqCst)
}

// SAFETY: every call forwards to `System` with the caller's arguments unchanged; the only
// addition is a relaxed atomic increment and a thread-local read, neither of which allocates.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        if watched() {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: the caller upholds `GlobalAlloc::alloc`'s contract for `l`.
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        // SAFETY: `p` was allocated by `System` (every allocation is forwarded) with `l`.
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        if watched() {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: as for `dealloc`; the caller upholds `realloc`'s contract for `n`.
        unsafe { System.realloc(p, l, n) }
    }
}
