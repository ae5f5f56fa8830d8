//! Real-time scheduling of the calling thread, for every process of the stack and the HIL's
//! timing threads (safety-core's cycle, the simulated ECU's loop, the pause witnesses): one
//! place that asks the kernel for SCHED_FIFO, so that they all ask the same way.

/// Raises the calling thread to SCHED_FIFO at `priority` (1-99). The error says why not
/// (without CAP_SYS_NICE or an rtprio limit, `EPERM`); the caller decides what a refusal means
/// for it and says so in its log.
pub fn raise_thread_to_fifo(priority: u8) -> Result<(), thread_priority::Error> {
    let value = thread_priority::ThreadPriorityValue::try_from(priority)
        .map_err(|_| thread_priority::Error::Priority("SCHED_FIFO priority outside 1-99"))?;
    thread_priority::set_thread_priority_and_policy(
        thread_priority::thread_native_id(),
        thread_priority::ThreadPriority::Crossplatform(value),
        thread_priority::ThreadSchedulePolicy::Realtime(
            thread_priority::RealtimeThreadSchedulePolicy::Fifo,
        ),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_priority_outside_the_range_is_an_error_not_a_default() {
        // 0 and 100 are not SCHED_FIFO priorities (sched(7): 1-99): refused whatever the
        // process may do (with or without CAP_SYS_NICE), never mapped to another priority
        assert!(raise_thread_to_fifo(100).is_err());
        assert!(raise_thread_to_fifo(0).is_err());
    }
}
