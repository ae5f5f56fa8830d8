//! The process clock. Only process shells (`main.rs`) read it; libraries take time as an
//! argument. CLOCK_MONOTONIC is shared by every process on the machine, so stamps of two
//! processes compare directly (the E2E freshness check relies on that).

/// Nanoseconds of CLOCK_MONOTONIC.
pub fn monotonic_ns() -> u64 {
    let t = rustix::time::clock_gettime(rustix::time::ClockId::Monotonic);
    (t.tv_sec as u64)
        .saturating_mul(1_000_000_000)
        .saturating_add(t.tv_nsec as u64)
}
