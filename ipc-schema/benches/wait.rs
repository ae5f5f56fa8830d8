//! How late a timed wait for an iceoryx2 notification returns (figures printed, not asserted).
//!
//! `cargo bench -p ipc-schema --features transport --bench wait` compares, in the same run,
//! `transport::wait_for_notification` (`select` on the listener's descriptor) with the peer,
//! iceoryx2 0.10's own `Listener::timed_wait` (the socket's `SO_RCVTIMEO`, counted by the
//! kernel in scheduler ticks), in two cases:
//! - silence: 400 waits of 0.5–9.5 ms with nothing sent; overshoot = woken − timeout;
//! - the simulated ECU's loop: 300 cycles on absolute 10 ms ticks, each waiting for frames
//!   until its tick while another thread notifies every 3 ms (as the safety core's frames
//!   arrive); lateness = when the wait for the tick returned − the tick.
//!
//! Median, p99 and max in µs, and the peer's p99 over ours.
use core::time::Duration;
use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::*;
use ipc_schema::transport::{wait_for_notification, Svc};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Instant;

type Wait = fn(&Listener<Svc>, Duration);

fn ours(l: &Listener<Svc>, t: Duration) {
    let _ = wait_for_notification(l, t);
}

fn peer(l: &Listener<Svc>, t: Duration) {
    let _ = l.timed_wait(|_| {}, t);
}

fn summary(us: &mut [f64]) -> (f64, f64, f64) {
    us.sort_by(f64::total_cmp);
    let at = |q: f64| us[((us.len() as f64 * q) as usize).min(us.len() - 1)];
    (at(0.5), at(0.99), us[us.len() - 1])
}

fn silence(l: &Listener<Svc>, wait: Wait) -> Vec<f64> {
    (0..400u64)
        .map(|k| {
            let t = Duration::from_micros(500 + (k * 7_919) % 9_000);
            let t0 = Instant::now();
            wait(l, t);
            (t0.elapsed().as_secs_f64() - t.as_secs_f64()) * 1e6
        })
        .collect()
}

fn ecu_loop(l: &Listener<Svc>, wait: Wait) -> Vec<f64> {
    let start = Instant::now();
    (1..=300u32)
        .map(|c| {
            let tick = start + Duration::from_millis(10) * c;
            loop {
                let now = Instant::now();
                if now >= tick {
                    break (now - tick).as_secs_f64() * 1e6;
                }
                wait(l, tick - now);
                let _ = l.try_wait(|_| {});
            }
        })
        .collect()
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    set_log_level_from_env_or(LogLevel::Error);
    let name = format!("bench-wait-{}/event", std::process::id());
    let node = NodeBuilder::new().create::<Svc>()?;
    let svc = node
        .service_builder(&name.as_str().try_into()?)
        .event()
        .open_or_create()?;
    let listener = svc.listener_builder().create()?;
    println!("timed wait for a notification: how late it returns, µs (median / p99 / max)");
    for (case, run) in [
        (
            "silence, 0.5-9.5 ms waits",
            silence as fn(&Listener<Svc>, Wait) -> Vec<f64>,
        ),
        ("ECU loop, 10 ms ticks, notified every 3 ms", ecu_loop),
    ] {
        let stop = Arc::new(AtomicBool::new(false));
        let notifier = case.starts_with("ECU").then(|| {
            let (stop, name) = (Arc::clone(&stop), name.clone());
            std::thread::spawn(move || -> Result<(), String> {
                let node = NodeBuilder::new()
                    .create::<Svc>()
                    .map_err(|e| format!("{e:?}"))?;
                let sname: ServiceName = name.as_str().try_into().map_err(|e| format!("{e:?}"))?;
                let svc = node
                    .service_builder(&sname)
                    .event()
                    .open_or_create()
                    .map_err(|e| format!("{e:?}"))?;
                let n = svc
                    .notifier_builder()
                    .create()
                    .map_err(|e| format!("{e:?}"))?;
                while !stop.load(Ordering::Relaxed) {
                    std::thread::sleep(Duration::from_millis(3));
                    let _ = n.notify();
                }
                Ok(())
            })
        });
        let mut peer_us = run(&listener, peer);
        let mut ours_us = run(&listener, ours);
        stop.store(true, Ordering::Relaxed);
        if let Some(h) = notifier {
            h.join().map_err(|_| "notifier thread panicked")??;
        }
        let (p, o) = (summary(&mut peer_us), summary(&mut ours_us));
        println!("  {case}");
        println!(
            "    iceoryx2 Listener::timed_wait (peer) {:>8.0} {:>8.0} {:>8.0}",
            p.0, p.1, p.2
        );
        println!(
            "    transport::wait_for_notification     {:>8.0} {:>8.0} {:>8.0}   peer p99 / ours: {:.1}",
            o.0,
            o.1,
            o.2,
            p.1 / o.1.max(1.0)
        );
    }
    Ok(())
}
