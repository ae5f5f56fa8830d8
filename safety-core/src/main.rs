//! safety-core process shell: wires iceoryx2 (detections in, safety status out), the CAN bus
//! (machine state in, brake command + heartbeat out) and the clock to the library's
//! [`SafetyCore::step`]. A cycle runs on every detection notification and at least every
//! 10 ms (WaitSet interval); the brake command and heartbeat leave in the same cycle.

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use core::time::Duration;
use iceoryx2::prelude::*;
use ipc_schema::bus::{self, BusChoice, CanBus, IdFilter};
use ipc_schema::can;
use ipc_schema::clock::monotonic_ns;
use ipc_schema::config::MachineConfig;
use ipc_schema::convert::{MachineFrameError, MachineStateDecoder};
use ipc_schema::e2e::SourceId;
use ipc_schema::msg::{DetectionList, ProcessKind, ProcessState, SafetyStatus};
use ipc_schema::transport::{
    self, Ipc, ProcessHeartbeat, Rejection, TopicPublisher, TopicSubscriber,
};
use safety_core::kinematics::Kinematics;
use safety_core::{CoreConfig, SafetyCore};
use std::path::PathBuf;

#[derive(Parser, Debug)]
#[command(
    name = "safety-core",
    version,
    about = "Deterministic predictive safety for the excavator"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand, Debug)]
enum Cmd {
    /// Run the safety process.
    Run {
        /// iceoryx2 namespace (services are `<namespace>/<topic>`).
        #[arg(long, default_value = "exc")]
        namespace: String,
        /// CAN bus: `auto[:IFACE]`, `shm[:IFACE]` or a SocketCAN interface.
        #[arg(long, default_value = "auto:vcan0")]
        can: String,
        /// Machine configuration (TOML); the built-in thesis machine when omitted.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Stop after this many seconds (default: until SIGINT/SIGTERM).
        #[arg(long)]
        duration_s: Option<f64>,
    },
    /// Run the tracker and safety indices offline on recorded inputs (deterministic).
    Track {
        /// Detections CSV: t_s,x_m,y_m,z_m,l_m,w_m,h_m.
        #[arg(long)]
        detections: PathBuf,
        /// Machine CSV: t_s,boom_stroke_m,arm_stroke_m,bucket_stroke_m,swing_rad,swing_rate_rad_s.
        #[arg(long)]
        machine: PathBuf,
        /// Output CSV.
        #[arg(long)]
        out: PathBuf,
        /// Machine configuration (TOML); the built-in thesis machine when omitted.
        #[arg(long)]
        config: Option<PathBuf>,
    },
}

/// Frames handled per cycle at most (4 machine frames per 10 ms; the rest waits a cycle).
const MAX_FRAMES_PER_CYCLE: usize = 64;
/// Detection messages handled per cycle at most (the topic queue holds 4).
const MAX_DETECTIONS_PER_CYCLE: usize = 8;
const CYCLE: Duration = Duration::from_millis(10);
const HEARTBEAT_EVERY_CYCLES: u64 = 10;

struct Shell {
    core: SafetyCore,
    status: TopicPublisher<SafetyStatus>,
    heartbeat: ProcessHeartbeat,
    bus: Box<dyn CanBus>,
    decoder: MachineStateDecoder,
    can_tx_failed: bool,
}

impl Shell {
    fn cycle(&mut self, detections: &TopicSubscriber<DetectionList>) {
        let start = monotonic_ns();
        let now = start;
        for _ in 0..MAX_DETECTIONS_PER_CYCLE {
            match detections.receive(now) {
                Ok(Some(d)) => match d.accepted() {
                    Ok(m) => self
                        .core
                        .monitor_mut()
                        .detections_ok(m.header.time_of_validity_ns),
                    Err(Rejection::E2e(s)) => {
                        log::warn!("detections rejected: {s}");
                        self.core.monitor_mut().detections_e2e_failed(now);
                    }
                    Err(Rejection::Invalid(e)) => {
                        log::warn!("detections rejected: {e}");
                        self.core.monitor_mut().input_invalid(now);
                    }
                },
                Ok(None) => break,
                Err(e) => {
                    log::error!("{e}");
                    self.core.monitor_mut().detections_e2e_failed(now);
                    break;
                }
            }
        }
        for _ in 0..MAX_FRAMES_PER_CYCLE {
            match self.bus.receive(Duration::ZERO) {
                Ok(Some(frame)) => match self.decoder.push(&frame, now) {
                    Ok(Some(m)) => self
                        .core
                        .monitor_mut()
                        .machine_state_ok(m.header.time_of_validity_ns),
                    Ok(None) => {}
                    Err(e @ MachineFrameError::Invalid(_))
                    | Err(e @ MachineFrameError::Decode(can::CanDecodeError::SignalRange { .. })) =>
                    {
                        log::warn!("machine state: {e}");
                        self.core.monitor_mut().input_invalid(now);
                    }
                    Err(e) => {
                        log::warn!("machine state: {e}");
                        self.core.monitor_mut().machine_state_e2e_failed(now);
                    }
                },
                Ok(None) => break,
                Err(e) => {
                    log::error!("{e}");
                    self.core.monitor_mut().machine_state_e2e_failed(now);
                    break;
                }
            }
        }
        let d = self.core.step(now);
        let mut tx_ok = true;
        for f in [&d.brake_frame, &d.heartbeat_frame] {
            if let Err(e) = self.bus.send(f) {
                tx_ok = false;
                if !self.can_tx_failed {
                    log::error!("{e}; the ECU watchdog will brake");
                }
            }
        }
        self.can_tx_failed = !tx_ok;
        let core = &self.core;
        // Tracks are predicted to the cycle time: that is the status's time of validity.
        let published = self
            .status
            .publish(now, monotonic_ns(), |s| core.fill_status(&d, s));
        if let Err(e) = published {
            log::error!("{e}");
        }
        let end = monotonic_ns();
        self.heartbeat.cycle_done(end.saturating_sub(start));
        if d.cycle.is_multiple_of(HEARTBEAT_EVERY_CYCLES) {
            let state = if d.fault_reasons == 0 {
                ProcessState::Running
            } else {
                ProcessState::Degraded
            };
            if let Err(e) = self.heartbeat.beat(end, state) {
                log::error!("{e}");
            }
        }
    }
}

fn main() -> Result<()> {
    env_logger::Builder::from_env(env_logger::Env::default().default_filter_or("info")).init();
    let (namespace, can, config, duration_s) = match Cli::parse().cmd {
        Cmd::Run {
            namespace,
            can,
            config,
            duration_s,
        } => (namespace, can, config, duration_s),
        Cmd::Track {
            detections,
            machine,
            out,
            config,
        } => {
            let cfg = match &config {
                Some(p) => MachineConfig::load(p)?,
                None => MachineConfig::thesis_default()?,
            };
            let kin = Kinematics::new(&cfg).context("machine geometry")?;
            let read = |p: &PathBuf| {
                std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))
            };
            let text = safety_core::offline::track(
                &read(&detections)?,
                &read(&machine)?,
                kin,
                CoreConfig::default(),
            )?;
            std::fs::write(&out, text).with_context(|| format!("writing {}", out.display()))?;
            return Ok(());
        }
    };
    let machine = match &config {
        Some(p) => MachineConfig::load(p)?,
        None => MachineConfig::thesis_default()?,
    };
    let ipc = Ipc::open("safety-core", &namespace)?;
    let detections = transport::detections(&ipc)?.subscriber()?;
    let status = transport::safety_status(&ipc)?.publisher(SourceId::SafetyCore)?;
    let heartbeat = ProcessHeartbeat::open(&ipc, ProcessKind::SafetyCore, SourceId::SafetyCore)?;
    let mut bus = bus::open(&BusChoice::parse(&can), &namespace).context("opening the CAN bus")?;
    bus.set_filters(&[
        IdFilter::exact(can::id::MACHINE_LVDT),
        IdFilter::exact(can::id::MACHINE_PRESSURE_HEAD),
        IdFilter::exact(can::id::MACHINE_PRESSURE_ROD),
        IdFilter::exact(can::id::MACHINE_SWING),
    ])?;
    let core_cfg = CoreConfig::default();
    let kin = Kinematics::new(&machine).context("machine geometry")?;
    let mut shell = Shell {
        core: SafetyCore::new(core_cfg, kin),
        status,
        heartbeat,
        bus,
        decoder: MachineStateDecoder::new(machine, 2),
        can_tx_failed: false,
    };

    let waitset = WaitSetBuilder::new()
        .create::<ipc::Service>()
        .map_err(|e| anyhow::anyhow!("cannot create WaitSet: {e:?}"))?;
    let tick = waitset
        .attach_interval(CYCLE)
        .map_err(|e| anyhow::anyhow!("cannot attach the 10 ms interval: {e:?}"))?;
    let detection_deadline = Duration::from_nanos(core_cfg.monitor.detections_max_age_ns);
    let det_guard = waitset
        .attach_deadline(detections.listener(), detection_deadline)
        .map_err(|e| anyhow::anyhow!("cannot attach the detections listener: {e:?}"))?;
    let stop_at = duration_s.map(|s| monotonic_ns() + (s * 1e9) as u64);
    log::info!("running: cycle {CYCLE:?}, detections deadline {detection_deadline:?}");
    let mut missed_logged = false;
    let on_event = |id: WaitSetAttachmentId<ipc::Service>| {
        if id.has_event_from(&det_guard) {
            detections.drain_events();
            missed_logged = false;
            shell.cycle(&detections);
        } else if id.has_missed_deadline(&det_guard) {
            if !missed_logged {
                log::warn!("no detections for {detection_deadline:?}: braking (DETECTIONS_STALE)");
                missed_logged = true;
            }
            shell.cycle(&detections);
        } else if id.has_event_from(&tick) {
            shell.cycle(&detections);
        }
        match stop_at {
            Some(t) if monotonic_ns() >= t => CallbackProgression::Stop,
            _ => CallbackProgression::Continue,
        }
    };
    let result = waitset
        .wait_and_process(on_event)
        .map_err(|e| anyhow::anyhow!("WaitSet failed: {e:?}"))?;
    log::info!("stopping ({result:?})");
    drop(det_guard);
    drop(tick);
    let _ = shell.heartbeat.beat(monotonic_ns(), ProcessState::Stopping);
    Ok(())
}
