//! The counter against allocations known by construction: a `Vec` of 1,000 pushes from empty
//! with no capacity reserved allocates once and grows by doubling (std's documented amortised
//! growth: capacities 4, 8, …, 1024 → 1 allocation and 8 reallocations); another thread's
//! allocations are not counted.

#[global_allocator]
static A: alloc_count::Counting = alloc_count::Counting;

#[test]
fn counts_the_watched_thread_only() {
    alloc_count::watch_this_thread(true);
    let before = alloc_count::allocations();
    let mut v: Vec<u64> = Vec::new();
    for k in 0..1_000 {
        v.push(k);
    }
    let grown = alloc_count::allocations() - before;
    // nothing allocates in a loop over existing storage
    let before = alloc_count::allocations();
    let s: u64 = v.iter().sum();
    assert_eq!(alloc_count::allocations() - before, 0);
    alloc_count::watch_this_thread(false);
    assert_eq!(s, 499_500);
    assert!(
        (1..=12).contains(&grown),
        "1,000 pushes: {grown} allocations (one, then a doubling per growth)"
    );
    // another thread's allocations are not counted, while this one is watched (the other
    // is started before, and this one spins on atomics meanwhile: neither allocates here)
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::sync::Arc;
    let (go, done) = (
        Arc::new(AtomicBool::new(false)),
        Arc::new(AtomicBool::new(false)),
    );
    let (g, d) = (go.clone(), done.clone());
    let other = std::thread::spawn(move || {
        while !g.load(Ordering::SeqCst) {
            std::hint::spin_loop();
        }
        for k in 0..100u64 {
            std::hint::black_box(Box::new(k));
        }
        d.store(true, Ordering::SeqCst);
    });
    alloc_count::watch_this_thread(true);
    let before = alloc_count::allocations();
    go.store(true, Ordering::SeqCst);
    while !done.load(Ordering::SeqCst) {
        std::hint::spin_loop();
    }
    let counted = alloc_count::allocations() - before;
    alloc_count::watch_this_thread(false);
    other.join().expect("thread");
    assert_eq!(counted, 0, "the other thread's 100 boxes");
}
