//! Fixed-block allocation pool for the safety-core *process* (not the library, which never
//! allocates). After start-up the process's only heap use is iceoryx2 0.10's 48-byte
//! reference-counted handle per loaned sample (`ChunkMutSharedState::new`, freed at send).
//! Once [`PoolAlloc::activate`] is called, every allocation of at most [`BLOCK`] bytes (and
//! alignment) is served from a static arena of [`BLOCKS`] blocks through an atomic bitmap:
//! bounded time (at most `BLOCKS / 64` words, each tried a bounded number of times), no system
//! call, no lock. Anything else, or a full pool, falls back to the system allocator and is
//! counted, so the process and its tests can prove the system heap is untouched after start-up.
//!
//! Used by `main.rs` as the global allocator and included by the process allocation test.

use core::cell::UnsafeCell;
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};

/// Block size and largest alignment served, bytes.
pub const BLOCK: usize = 64;
/// Blocks in the arena (32 KiB).
pub const BLOCKS: usize = 512;
const WORDS: usize = BLOCKS / 64;

#[repr(C, align(64))]
struct Arena(UnsafeCell<[[u8; BLOCK]; BLOCKS]>);

// SAFETY: blocks are handed out exclusively through the atomic bitmap; the arena itself is
// only ever accessed through the pointers given to their single owners.
unsafe impl Sync for Arena {}

/// The pool (one static instance as the global allocator).
pub struct PoolAlloc {
    arena: Arena,
    used: [AtomicU64; WORDS],
    active: AtomicBool,
    in_use: AtomicUsize,
    peak: AtomicUsize,
    served: AtomicU64,
    system_while_active: AtomicU64,
}

impl PoolAlloc {
    /// An empty, inactive pool.
    pub const fn new() -> Self {
        Self {
            arena: Arena(UnsafeCell::new([[0; BLOCK]; BLOCKS])),
            used: [const { AtomicU64::new(0) }; WORDS],
            active: AtomicBool::new(false),
            in_use: AtomicUsize::new(0),
            peak: AtomicUsize::new(0),
            served: AtomicU64::new(0),
            system_while_active: AtomicU64::new(0),
        }
    }

    /// Start serving small allocations from the pool (call when start-up is done).
    pub fn activate(&self) {
        self.active.store(true, Ordering::SeqCst);
    }

    /// Stop serving from the pool (blocks already out are still freed correctly).
    pub fn deactivate(&self) {
        self.active.store(false, Ordering::SeqCst);
    }

    /// System-heap allocations made while active (the figure that must stay 0).
    pub fn system_allocations_while_active(&self) -> u64 {
        self.system_while_active.load(Ordering::SeqCst)
    }

    /// Allocations the pool served.
    pub fn served(&self) -> u64 {
        self.served.load(Ordering::SeqCst)
    }

    /// Most blocks in use at once.
    pub fn peak_blocks(&self) -> usize {
        self.peak.load(Ordering::SeqCst)
    }

    fn base(&self) -> usize {
        self.arena.0.get() as usize
    }

    fn take_block(&self) -> Option<*mut u8> {
        for (w, word) in self.used.iter().enumerate() {
            let mut cur = word.load(Ordering::Acquire);
            for _ in 0..64 {
                if cur == u64::MAX {
                    break;
                }
                let bit = (!cur).trailing_zeros() as usize;
                match word.compare_exchange_weak(
                    cur,
                    cur | (1u64 << bit),
                    Ordering::AcqRel,
                    Ordering::Acquire,
                ) {
                    Ok(_) => {
                        let n = self.in_use.fetch_add(1, Ordering::Relaxed) + 1;
                        self.peak.fetch_max(n, Ordering::Relaxed);
                        self.served.fetch_add(1, Ordering::Relaxed);
                        return Some((self.base() + (w * 64 + bit) * BLOCK) as *mut u8);
                    }
                    Err(now) => cur = now,
                }
            }
        }
        None
    }
}

impl Default for PoolAlloc {
    fn default() -> Self {
        Self::new()
    }
}

// SAFETY: `alloc` returns either a block no one else owns (its bit was set by a successful
// compare-exchange) that is BLOCK-aligned and BLOCK bytes long, which satisfies any layout with
// size and align ≤ BLOCK, or the system allocator's result; `dealloc` returns a block to the
// bitmap only for pointers inside the arena (which only `alloc` hands out) and everything else
// to the system allocator with the caller's layout.
unsafe impl GlobalAlloc for PoolAlloc {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if self.active.load(Ordering::Relaxed) {
            if layout.size() <= BLOCK && layout.align() <= BLOCK {
                if let Some(p) = self.take_block() {
                    return p;
                }
            }
            self.system_while_active.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: forwarded with the caller's layout.
        unsafe { System.alloc(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        let p = ptr as usize;
        let base = self.base();
        if p >= base && p < base + BLOCK * BLOCKS {
            let idx = (p - base) / BLOCK;
            if let Some(word) = self.used.get(idx / 64) {
                word.fetch_and(!(1u64 << (idx % 64)), Ordering::AcqRel);
                self.in_use.fetch_sub(1, Ordering::Relaxed);
            }
        } else {
            // SAFETY: not from the arena, so from the system allocator with this layout.
            unsafe { System.dealloc(ptr, layout) }
        }
    }
}
