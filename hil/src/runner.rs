//! `hil run`: the real perception, safety-core and mapping processes and the simulator,
//! started through the launcher on one iceoryx2 namespace and one CAN bus; the safety status
//! recorded with a progress line; then the report (JSON), the tracks (CSV) and the verdicts.

use crate::latency::{DetRecord, LatencyReport, StatusRecord};
use crate::scenario::Scenario;
use crate::sim::run::SimReport;
use crate::status::StatusSummary;
use crate::verdicts::{self, Outcome, Verdict};
use anyhow::{Context, Result};
use launcher::{LaunchEnd, LaunchFile, LaunchOptions, ProcessReport, ProcessSpec, RestartPolicy};
use serde::Serialize;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// How to run.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// The scenario.
    pub scenario: Scenario,
    /// Run length, s.
    pub duration_s: f64,
    /// CAN bus for every process: `auto:vcan0`, `shm:vcan0` or an interface.
    pub can: String,
    /// Output folder.
    pub out: PathBuf,
    /// Perception emits once per revolution (true) or after every packet (the default).
    pub per_revolution: bool,
    /// Fault injection: SIGKILL safety-core at this time, s.
    pub kill_safety_at_s: Option<f64>,
    /// Where the process binaries are.
    pub bin_dir: Option<PathBuf>,
    /// Serve the recorder's Foxglove channels live on this `HOST:PORT` (Foxglove WebSocket).
    pub foxglove: Option<String>,
    /// Watch the run as a soak (`hil soak`): memory and latency per window, `soak.json`.
    pub soak: Option<crate::soak::SoakOptions>,
}

impl RunOptions {
    /// A plain run of `scenario` for `duration_s` on `can` into `out`, the binaries from
    /// `bin_dir` (None: beside this one): perception streamed, no fault, no live view, no soak.
    pub fn new(
        scenario: Scenario,
        duration_s: f64,
        can: String,
        out: PathBuf,
        bin_dir: Option<PathBuf>,
    ) -> Self {
        Self {
            scenario,
            duration_s,
            can,
            out,
            per_revolution: false,
            kill_safety_at_s: None,
            bin_dir,
            foxglove: None,
            soak: None,
        }
    }
}

/// A new folder under `runs/` named by the time.
pub fn default_out() -> PathBuf {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    PathBuf::from("runs").join(format!("run-{secs}-{}", std::process::id()))
}

/// The report `hil run` writes as `report.json`.
#[derive(Debug, Clone, Serialize)]
pub struct RunReport {
    /// Scenario name.
    pub scenario: String,
    /// What it reproduces.
    pub description: String,
    /// Output folder.
    pub out: String,
    /// Perception mode.
    pub perception: &'static str,
    /// The simulator's ground truth and bus figures.
    pub sim: SimReport,
    /// The safety core's status as recorded.
    pub safety: StatusSummary,
    /// Per process.
    pub processes: Vec<ProcessOutcome>,
    /// How the launch ended.
    pub launch_end: String,
    /// Verdicts.
    pub verdicts: Vec<Verdict>,
    /// The tracking evidence from the ground truth (per actor, false tracks, ISO 17757
    /// categories, the brake's holds).
    pub tracking: crate::evidence::Evidence,
    /// The latency chain, stage by stage.
    pub latency: LatencyReport,
    /// PNG plots written.
    pub plots: Vec<String>,
    /// The mapping process's report after each dig.
    pub mapping_digs: Vec<MappingDig>,
    /// The material segments of 6.6 as the 5D map shows them (scenarios with materials).
    pub materials: Option<crate::materials::MaterialsReport>,
    /// Tables 6.1/6.2 from the mapping process beside the truth (scenarios with `planned_m3`).
    pub excavation: Option<crate::excavation::Tables>,
    /// The cells filled from the bucket's path per dig against the truth (scenarios with digs).
    pub occlusion_fill: Option<Vec<crate::fill::DigFill>>,
    /// The detection coverage grid, per position (scenarios with `[coverage]`).
    pub coverage: Option<Vec<crate::coverage::PositionResult>>,
    /// A soak's memory and latency per window (`hil soak`).
    pub soak: Option<crate::soak::SoakReport>,
}

/// The materials experiment from the mapping process's files in `dir`.
fn read_materials(
    sc: &Scenario,
    dir: &std::path::Path,
    sensor_readings: &[Option<f64>],
    sensor_square_on: &[Option<f64>],
) -> Result<crate::materials::MaterialsReport, crate::materials::MaterialsError> {
    use crate::materials::{analyse, read_contacts, read_map, MaterialsError};
    let read = |name: &str| {
        let p = dir.join(name);
        std::fs::read_to_string(&p)
            .map(|t| (t, p.display().to_string()))
            .map_err(|source| MaterialsError::Read {
                path: p.display().to_string(),
                source,
            })
    };
    let (map, mp) = read("map5d.csv")?;
    let (digs, dp) = read("digs.jsonl")?;
    Ok(analyse(
        sc,
        &read_map(&map, &mp)?,
        &read_contacts(&digs, &dp)?,
        sensor_readings,
        sensor_square_on,
    ))
}

pub use crate::status::MappingDig;

/// One process's run.
#[derive(Debug, Clone, Serialize)]
pub struct ProcessOutcome {
    /// Name.
    pub name: String,
    /// Starts.
    pub starts: u32,
    /// Unexpected exits.
    pub unexpected_exits: Vec<String>,
    /// Killed on purpose at, s.
    pub killed_at_s: Vec<f64>,
    /// Stopped (SIGSTOP) on purpose at, s.
    pub stopped_at_s: Vec<f64>,
    /// Found hung (no heartbeat within its timeout) and killed by the launcher at, s.
    pub hung_at_s: Vec<f64>,
    /// Final status.
    pub final_status: String,
}

impl From<&ProcessReport> for ProcessOutcome {
    fn from(p: &ProcessReport) -> Self {
        Self {
            name: p.name.clone(),
            starts: p.starts,
            unexpected_exits: p.unexpected_exits.clone(),
            killed_at_s: p.killed_at_s.clone(),
            stopped_at_s: p.stopped_at_s.clone(),
            hung_at_s: p.hung_at_s.clone(),
            final_status: p.final_status.clone(),
        }
    }
}

impl RunReport {
    /// Whether no verdict failed.
    pub fn passed(&self) -> bool {
        self.verdicts.iter().all(|v| v.outcome != Outcome::Fail)
    }

    /// A few lines for the terminal.
    pub fn summary(&self) -> String {
        let s = &self.sim;
        let mut t = format!(
            "scenario {} ({} s, {}, perception {}): {} ECU cycles, {} VLP-16 packets, {} stereo clouds, {} brake frames ({} EMERGENCY, {} WARNING episodes), {} safety statuses, tracks {:?}\n",
            self.scenario,
            s.duration_s.round(),
            s.can,
            self.perception,
            s.ecu_cycles,
            s.lidar_packets,
            s.stereo_clouds,
            s.brake_frames,
            s.emergency_episodes,
            s.warning_episodes,
            self.safety.statuses,
            self.safety.track_ids,
        );
        t.push_str(&format!(
            "timing: the simulator kept {:.3} of real time{}; its ECU's cycles began at most {:.2} ms late (99 % within {:.2} ms, {} over 1 ms), its work per cycle at most {:.2} ms{}\n",
            s.real_time_factor,
            if s.real_time_factor < crate::sim::run::MIN_REAL_TIME_FACTOR {
                " — BELOW the threshold: the timing verdicts are NOT VALID"
            } else {
                ""
            },
            s.ecu_late_max_ms,
            s.ecu_late_p99_ms,
            s.ecu_cycles_late_over_1ms,
            s.ecu_work_max_ms,
            if s.ecu_fifo { ", SCHED_FIFO" } else { ", SCHED_FIFO not permitted" },
        ));
        if let Some(k) = &self.soak {
            t.push_str(&crate::soak::summary(k));
        }
        t.push_str("tracking (ground truth): actor, first confirmed s, position / velocity error RMS, ids, ISO 17757\n");
        for a in &self.tracking.actors {
            t.push_str(&format!(
                "  {:<28} {:>6} s  {:>6} m  {:>6} m/s  {:?}  {}\n",
                a.name,
                a.first_confirmed_s
                    .map_or("-".into(), |v| format!("{v:.2}")),
                a.position_rmse_m.map_or("-".into(), |v| format!("{v:.3}")),
                a.velocity_rmse_m_s
                    .map_or("-".into(), |v| format!("{v:.3}")),
                a.track_ids,
                a.category
            ));
        }
        t.push_str(&format!(
            "  false tracks: {}\n",
            self.tracking.false_tracks.len()
        ));
        for v in &self.verdicts {
            let o = match v.outcome {
                Outcome::Pass => "PASS",
                Outcome::Fail => "FAIL",
                Outcome::NotChecked => "n/a ",
            };
            t.push_str(&format!("  {o} {}: {}\n", v.name, v.detail));
        }
        t.push_str(&self.latency.table());
        if let Some(m) = &self.materials {
            t.push_str("material segments (5D map, thesis 6.6) beside tables 6.3-6.4:\n");
            t.push_str(&crate::materials::table(m));
        }
        if let Some(x) = &self.excavation {
            t.push_str(&crate::excavation::table(x));
        }
        if let Some(f) = &self.occlusion_fill {
            t.push_str(&crate::fill::table(f));
        }
        t.push_str(&format!("report: {}/report.json\n", self.out));
        t
    }
}

fn free_udp_port() -> Result<u16> {
    let s = std::net::UdpSocket::bind("127.0.0.1:0").context("finding a free UDP port")?;
    Ok(s.local_addr()?.port())
}

/// The run folder as `hil run` prepares it: the scenario and the machine file every process
/// runs with (the run can be repeated from its folder alone), and the mapping process's output
/// folder and arguments.
struct RunFolder {
    out: PathBuf,
    scenario_file: PathBuf,
    machine: machine_model::config::MachineConfig,
    machine_file: PathBuf,
    mapping_dir: PathBuf,
    mapping_args: Vec<String>,
}

fn prepare_folder(opts: &RunOptions) -> Result<RunFolder> {
    std::fs::create_dir_all(&opts.out)
        .with_context(|| format!("creating the output folder {}", opts.out.display()))?;
    let out = opts.out.canonicalize().unwrap_or_else(|_| opts.out.clone());
    let scenario_file = out.join("scenario.toml");
    std::fs::write(
        &scenario_file,
        toml_of(&opts.scenario).context("writing the scenario into the run folder")?,
    )?;
    // the machine every process runs with (the scenario may place the LiDAR tripod)
    let machine = opts
        .scenario
        .machine(machine_model::config::MachineConfig::thesis_default()?);
    let machine_file = out.join("machine.toml");
    std::fs::write(
        &machine_file,
        toml::to_string(&machine).context("writing the machine file into the run folder")?,
    )
    .with_context(|| format!("writing {}", machine_file.display()))?;
    // the mapping process writes its 5D map and digs here; with a survey, it classifies
    let mapping_dir = out.join("mapping");
    let mut mapping_args = vec!["--out-dir".to_string(), mapping_dir.display().to_string()];
    if let Some(text) = opts
        .scenario
        .train_csv()
        .context("the scenario's labelled survey (`train`)")?
    {
        let f = out.join("train.csv");
        std::fs::write(&f, text).with_context(|| format!("writing {}", f.display()))?;
        mapping_args.extend(["--train".to_string(), f.display().to_string()]);
    }
    if let Some(v) = opts.scenario.planned_m3 {
        mapping_args.extend(["--planned-m3".to_string(), v.to_string()]);
    }
    Ok(RunFolder {
        out,
        scenario_file,
        machine,
        machine_file,
        mapping_dir,
        mapping_args,
    })
}

/// The recorder's account of the run (`recorder.json`, written when it closed `run.mcap`):
/// nothing published missed by its subscribers, nothing dropped by its queue. A recorder that
/// crashed or never closed its file leaves no account, and the verdict fails.
fn recording_verdict(out: &std::path::Path) -> Verdict {
    let name = "the recording is whole (run.mcap: nothing published missed or dropped)";
    let path = out.join("recorder.json");
    let account = std::fs::read_to_string(&path)
        .map_err(|e| {
            format!(
                "no {} ({e}): the recorder did not close its file",
                path.display()
            )
        })
        .and_then(|t| {
            serde_json::from_str::<serde_json::Value>(&t)
                .map_err(|e| format!("{} is not JSON: {e}", path.display()))
        });
    let (outcome, detail) = match account {
        Err(e) => (Outcome::Fail, e),
        Ok(v) => {
            let missed = v["missed"].as_u64();
            let dropped: Option<u64> = v["dropped_by_recorder"]
                .as_array()
                .map(|a| a.iter().filter_map(|d| d[1].as_u64()).sum());
            let written: u64 = v["written"]
                .as_array()
                .map_or(0, |a| a.iter().filter_map(|d| d[1].as_u64()).sum());
            let ok = missed == Some(0) && dropped == Some(0) && written > 0;
            let ms = |key: &str| v["polls"][key].as_u64().map(|ns| ns as f64 / 1e6);
            (
                if ok { Outcome::Pass } else { Outcome::Fail },
                format!(
                    "{written} messages written; missed {missed:?} (sequence gaps), dropped by the recorder's queue {dropped:?}; longest time between two polls {:?} ms, longest poll {:?} ms",
                    ms("gap_max_ns"),
                    ms("poll_max_ns"),
                ),
            )
        }
    };
    Verdict {
        name: name.into(),
        outcome,
        detail,
    }
}

/// Sets option `flag` of `args` to `value`: replaces the value after it, or appends both.
fn set_arg(args: &mut Vec<String>, flag: &str, value: &str) {
    match args.iter().position(|a| a == flag) {
        Some(i) if i + 1 < args.len() => args[i + 1] = value.to_string(),
        _ => args.extend([flag.to_string(), value.to_string()]),
    }
}

/// Where a faulty perception writes when it injected its defect (in the run folder).
const INJECTION_RECORD: &str = "fault-injected.txt";

/// The stack's own launch file, with this run's arguments, and the simulator as a critical
/// process whose exit ends the run.
fn launch_file(opts: &RunOptions, folder: &RunFolder, udp: &str) -> Result<LaunchFile> {
    let mut file = LaunchFile::builtin_default()?;
    for p in file.process.iter_mut() {
        // a restart within the 50 ms watchdog would hide the watchdog from the fault test:
        // hold the restarted safety core back long enough for the ECU to act alone
        if p.name == "safety-core" && safety_core_faulted(opts) {
            p.restart_delay_s = p.restart_delay_s.max(0.2);
        }
        if p.name == "mapping" {
            p.args.extend(folder.mapping_args.iter().cloned());
        }
        if p.name == "recorder" {
            set_arg(
                &mut p.args,
                "--out",
                &folder.out.join("run.mcap").display().to_string(),
            );
            set_arg(
                &mut p.args,
                "--report",
                &folder.out.join("recorder.json").display().to_string(),
            );
            if let Some(addr) = &opts.foxglove {
                set_arg(&mut p.args, "--foxglove", addr);
            }
        }
        if p.name == "perception" {
            // a detection-list fault: the faulty perception in its place, the same arguments
            if let Some((defect, at_s)) =
                opts.scenario.fault.and_then(|f| match f.kind.injector() {
                    crate::faults::Injector::Perception(d) => Some((d, f.at_s)),
                    _ => None,
                })
            {
                p.command = "hil-faulty-perception".into();
                let defect = clap::ValueEnum::to_possible_value(&defect)
                    .map(|v| v.get_name().to_string())
                    .unwrap_or_default();
                let record = folder.out.join(INJECTION_RECORD).display().to_string();
                let mut args = vec!["--defect".to_string(), defect, "--at-s".to_string()];
                args.extend([at_s.to_string(), "--injection-record".to_string(), record]);
                // perception's own arguments, after its subcommand `run`
                let own = match p.args.first() {
                    Some(first) if first == "run" => p.args.get(1..).unwrap_or_default(),
                    _ => &p.args[..],
                };
                args.extend(own.iter().cloned());
                p.args = args;
            }
            p.args.extend(["--udp".to_string(), udp.to_string()]);
            // the simulated sensor sends from the loopback address
            p.args
                .extend(["--lidar-source".to_string(), "127.0.0.1".to_string()]);
            if opts.per_revolution {
                p.args
                    .extend(["--emit".to_string(), "revolution".to_string()]);
            }
        }
    }
    let args = [
        "sim",
        "--scenario",
        &folder.scenario_file.display().to_string(),
        "--namespace",
        "{namespace}",
        "--can",
        "{can}",
        "--udp",
        udp,
        "--duration",
        &opts.duration_s.to_string(),
        "--out",
        &folder.out.display().to_string(),
        "--config",
        "{config}",
    ]
    .map(String::from);
    file.process.push(ProcessSpec {
        name: "sim".into(),
        command: "hil".into(),
        args: args.to_vec(),
        env: Default::default(),
        restart: RestartPolicy::Never,
        max_restarts: 0,
        restart_delay_s: 0.0,
        critical: true,
        end_on_exit: true,
        ready_timeout_s: None,
        // the simulator is the machine, not a process of the stack: no heartbeat
        heartbeat_timeout_s: None,
    });
    Ok(file)
}

/// The verdicts of a run: the launch's, the scenario's (bus, ground truth, status), the
/// tracking evidence's and the material segments'.
struct Judged {
    verdicts: Vec<Verdict>,
    tracking: crate::evidence::Evidence,
    materials: Option<crate::materials::MaterialsReport>,
}

fn judge(
    opts: &RunOptions,
    folder: &RunFolder,
    sim: &SimReport,
    recorded: &crate::status::Recorded,
    launched: &launcher::LaunchReport,
    pauses: &[(u64, u64)],
) -> Result<Judged> {
    let (out, machine, status) = (&folder.out, &folder.machine, &recorded.summary);
    let can_log = std::fs::read_to_string(out.join("can.log")).context("reading can.log")?;
    let mut verdicts = verdicts::verdicts(&verdicts::Evidence {
        scenario: &opts.scenario,
        sim,
        status,
        mapping_digs: &recorded.digs,
        can_log: &can_log,
        killed: safety_core_faulted(opts),
        d_min_m: machine.safety.working_area.d_min_m,
        max_reach_m: machine_model::kinematics::Kinematics::new(machine)
            .map(|k| k.max_reach_m())
            .context("the machine file's kinematics")?,
        pauses_ns: pauses,
    });
    // the tracking evidence from the ground truth
    let tracking = {
        use crate::evidence::{self, Bounds, RestartPhysics};
        let p = &machine.safety;
        let mut ev = evidence::tracking(
            &opts.scenario,
            status,
            sim.start_monotonic_ns,
            Bounds {
                late_after_s: f64::from(p.tracking.confirm_window_s) + 0.3,
            },
        );
        let timeline = evidence::read_timeline(
            &std::fs::read_to_string(out.join("timeline.csv")).context("reading timeline.csv")?,
        )
        .map_err(|e| anyhow::anyhow!(e))?;
        ev.holds = evidence::holds(
            &opts.scenario,
            &timeline,
            sim.released_s.unwrap_or(0.0),
            &RestartPhysics {
                accel_max_rad_s2: p.working_area.swing_accel_max_rad_s2,
                rate_max_rad_s: p.working_area.swing_rate_max_rad_s,
                emergency_ttc_s: p.levels.emergency_ttc_s,
                bucket_clearance_m: p.working_area.bucket_clearance_m,
                predict_ahead_s: p.levels.predict_ahead_s,
            },
        );
        let on_machine = evidence::tracks_on_machine(
            &ev,
            status,
            sim.start_monotonic_ns,
            &timeline,
            machine.geometry.body_radius_m,
        );
        verdicts.push(crate::verdicts::verdict(
            "no confirmed track on the machine's own body",
            on_machine.is_empty(),
            format!(
                "{} false tracks within {} m of the machine's outline: {:?}",
                on_machine.len(),
                evidence::ON_MACHINE_M,
                on_machine
                    .iter()
                    .map(|(id, t, p)| format!("T{id} at {t:.1} s at ({:.2}, {:.2})", p[0], p[1]))
                    .collect::<Vec<_>>()
            ),
        ));
        let hazard_episodes = sim.emergency.iter().filter(|e| !e.fault_only()).count() as u64;
        verdicts.extend(evidence::verdicts(&opts.scenario, &ev, hazard_episodes));
        ev
    };
    let materials = if opts.scenario.material.is_empty() {
        None
    } else {
        match read_materials(
            &opts.scenario,
            &folder.mapping_dir,
            &sim.lidar_reading_by_material,
            &sim.lidar_square_on_by_material,
        ) {
            Ok(r) => {
                verdicts.extend(crate::materials::verdicts(&r));
                Some(r)
            }
            Err(e) => {
                verdicts.push(Verdict {
                    name: "the 5D map of the material segments was written".into(),
                    outcome: Outcome::Fail,
                    detail: format!("{e}"),
                });
                None
            }
        }
    };
    verdicts.push(recording_verdict(&folder.out));
    if let Some(f) = &opts.scenario.fault {
        let injected_ns = match f.kind.injector() {
            crate::faults::Injector::Launcher { process, .. } => launched
                .processes
                .iter()
                .find(|p| p.name == process)
                .and_then(|p| p.injected_monotonic_ns.first().copied()),
            crate::faults::Injector::Perception(_) => {
                crate::faulty_perception::read_injection(&out.join(INJECTION_RECORD))
            }
            _ => sim.fault_injected_ns,
        };
        verdicts.extend(crate::faults::verdicts(
            f,
            injected_ns,
            machine,
            sim,
            &read_brake_rx(out)?,
            pauses,
        ));
    }
    verdicts.insert(
        0,
        Verdict {
            name: "every process ran to the end".into(),
            outcome: if matches!(launched.end, LaunchEnd::Finished(_)) {
                Outcome::Pass
            } else {
                Outcome::Fail
            },
            detail: format!("launch ended {:?}", launched.end),
        },
    );
    crate::verdicts::invalidate_timing(
        &mut verdicts,
        sim.real_time_factor,
        crate::sim::run::MIN_REAL_TIME_FACTOR,
    );
    Ok(Judged {
        verdicts,
        tracking,
        materials,
    })
}

/// Draws the run's PNGs into `out`; returns the names of those drawn (a plot that fails is
/// logged, never fatal).
fn draw_plots(
    out: &std::path::Path,
    latency: &LatencyReport,
    status: &StatusSummary,
    scenario: &Scenario,
    cut_per_dig_m3: &[f64],
) -> Vec<String> {
    let mut plots = Vec::new();
    let mut plot = |name: &str, r: Result<(), Box<dyn std::error::Error>>| match r {
        Ok(()) => plots.push(name.to_string()),
        Err(e) => log::warn!("plot {name} not drawn: {e}"),
    };
    plot(
        "latency.png",
        crate::plots::latency_histogram(
            &out.join("latency.png"),
            &latency.scan_to_brake_ms,
            latency.target_ms,
        ),
    );
    plot(
        "tracks.png",
        crate::plots::tracks_over_time(&out.join("tracks.png"), &status.tracks, &status.levels),
    );
    plot(
        "top_view.png",
        crate::plots::top_view(&out.join("top_view.png"), status, scenario),
    );
    if !cut_per_dig_m3.is_empty() {
        plot(
            "volume.png",
            crate::plots::volume_per_dig(&out.join("volume.png"), cut_per_dig_m3),
        );
    }
    plots
}

/// The launcher's fault injections: `--kill-safety-at`, and the scenario's fault when it is a
/// process's.
fn injections(opts: &RunOptions) -> Vec<launcher::Injection> {
    let mut v: Vec<launcher::Injection> = opts
        .kill_safety_at_s
        .map(|t| launcher::Injection {
            at: Duration::from_secs_f64(t),
            process: "safety-core".into(),
            signal: launcher::InjectedSignal::Kill,
        })
        .into_iter()
        .collect();
    if let Some(f) = &opts.scenario.fault {
        if let crate::faults::Injector::Launcher { process, signal } = f.kind.injector() {
            v.push(launcher::Injection {
                at: Duration::from_secs_f64(f.at_s),
                process: process.into(),
                signal,
            });
        }
    }
    v
}

/// Whether the run kills or hangs the safety core on purpose (the ECU's watchdog must brake).
fn safety_core_faulted(opts: &RunOptions) -> bool {
    opts.kill_safety_at_s.is_some()
        || opts.scenario.fault.is_some_and(|f| {
            matches!(
                f.kind.injector(),
                crate::faults::Injector::Launcher {
                    process: "safety-core",
                    ..
                }
            )
        })
}

/// Runs the scenario and writes the report: the run folder, the stack and the simulator
/// through the launcher with the status recorded meanwhile, then the verdicts, the latency
/// chain, the plots and `report.json`.
pub fn run(opts: &RunOptions, stop: Arc<AtomicBool>) -> Result<RunReport> {
    let folder = prepare_folder(opts)?;
    let out = &folder.out;
    let namespace = format!(
        "hil{}x{}",
        std::process::id(),
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.subsec_micros())
            .unwrap_or(0)
    );
    let udp = format!("127.0.0.1:{}", free_udp_port()?);
    let file = launch_file(opts, &folder, &udp)?;
    let lo = LaunchOptions {
        namespace: namespace.clone(),
        can: opts.can.clone(),
        config: folder.machine_file.clone(),
        duration: Some(Duration::from_secs_f64(opts.duration_s + 10.0)),
        bin_dir: opts.bin_dir.clone(),
        stop,
        faults: injections(opts),
    };
    let done = Arc::new(AtomicBool::new(false));
    let rec = {
        let (ns, done, d) = (namespace.clone(), Arc::clone(&done), opts.duration_s);
        std::thread::spawn(move || crate::status::record(&ns, &done, d))
    };
    // the stack's processes are supervised by their heartbeats, as on the controller
    let beats_node = ipc_schema::transport::Ipc::open("hil-launcher", &namespace)?;
    let mut beats = launcher::heartbeats::Heartbeats::open(&beats_node)?;
    let rss = opts.soak.map(|o| {
        crate::soak::spawn_rss_sampler(Duration::from_secs_f64(o.rss_every_s), Arc::clone(&done))
    });
    let launched = launcher::launch_watched(&file, &lo, &mut beats);
    done.store(true, Ordering::Relaxed);
    let rss = match rss {
        Some(h) => h
            .join()
            .map_err(|_| anyhow::anyhow!("the memory sampler panicked"))?,
        None => Vec::new(),
    };
    let recorded = rec
        .join()
        .map_err(|_| anyhow::anyhow!("status recorder panicked"))?
        .context("recording the safety status")?;
    let launched = launched?;
    let sim_path = out.join("sim.json");
    let sim: SimReport =
        serde_json::from_str(&std::fs::read_to_string(&sim_path).with_context(|| {
            format!(
                "the simulator wrote no {} (see its log above; launch ended {:?})",
                sim_path.display(),
                launched.end
            )
        })?)
        .context("reading sim.json")?;
    let pauses = read_pauses(out)?;
    let judged = judge(opts, &folder, &sim, &recorded, &launched, &pauses)?;
    let status = &recorded.summary;
    status.write_tracks_csv(&out.join("tracks.csv"))?;
    let stamps = ChainStamps::read(out, opts.per_revolution)?;
    let latency = latency_of(
        out,
        &stamps,
        &recorded.dets,
        &recorded.statuses,
        &opts.scenario,
        sim.start_monotonic_ns,
        &pauses,
    )?;
    let mut judged = judged;
    let soak = if let Some(o) = opts.soak {
        let analyse = |d: &[DetRecord]| stamps.analyse(d, &recorded.statuses);
        let soak = crate::soak::SoakReport {
            window_s: o.window_s,
            memory: crate::soak::memory(&rss, o.window_s),
            latency: crate::soak::window_latency(
                &analyse,
                &recorded.dets,
                sim.start_monotonic_ns,
                sim.duration_s,
                o.window_s,
            ),
            rss,
        };
        judged.verdicts.extend(crate::soak::verdicts(&soak));
        Some(soak)
    } else {
        None
    };
    let mut plots = draw_plots(out, &latency, status, &opts.scenario, &sim.cut_per_dig_m3);
    let coverage = match &opts.scenario.coverage {
        Some(g) => {
            let size = g.test_body().size();
            let rows = crate::coverage::evaluate(
                g,
                status,
                sim.start_monotonic_ns,
                crate::evidence::match_radius_m(size),
            );
            std::fs::write(out.join("coverage.csv"), crate::coverage::to_csv(&rows))
                .context("writing coverage.csv")?;
            match crate::plots::coverage(&out.join("coverage.png"), &rows, &opts.scenario) {
                Ok(()) => plots.push("coverage.png".into()),
                Err(e) => log::warn!("plot coverage.png not drawn: {e}"),
            }
            Some(rows)
        }
        None => None,
    };
    let excavation = opts.scenario.planned_m3.and_then(|_| {
        let f = out.join("mapping").join("progress.json");
        crate::excavation::read(&f, &sim.cut_per_dig_m3, &sim.carried_per_dig_m3)
            .map_err(|e| log::warn!("tables 6.1/6.2 not read: {e}"))
            .ok()
    });
    let occlusion_fill = (!opts.scenario.machine.dig.is_empty())
        .then(|| {
            crate::fill::judge(&opts.scenario, out)
                .map_err(|e| log::warn!("occlusion filling not judged: {e}"))
                .ok()
        })
        .flatten();
    let rep = RunReport {
        scenario: opts.scenario.name.clone(),
        description: opts.scenario.description.clone(),
        out: out.display().to_string(),
        perception: if opts.per_revolution {
            "per revolution"
        } else {
            "streamed, after every packet"
        },
        sim,
        safety: recorded.summary.clone(),
        processes: launched
            .processes
            .iter()
            .map(ProcessOutcome::from)
            .collect(),
        launch_end: format!("{:?}", launched.end),
        verdicts: judged.verdicts,
        tracking: judged.tracking,
        latency,
        plots,
        materials: judged.materials,
        coverage,
        mapping_digs: recorded.digs.clone(),
        excavation,
        occlusion_fill,
        soak,
    };
    std::fs::write(out.join("report.json"), serde_json::to_string_pretty(&rep)?)
        .context("writing report.json")?;
    Ok(rep)
}

/// The VLP-16 packets' send times (monotonic ns), sorted.
fn read_tx(out: &std::path::Path) -> Result<Vec<u64>> {
    let raw = std::fs::read(out.join(crate::sim::run::LIDAR_TX_FILE))
        .context("reading the packet send times")?;
    let mut tx: Vec<u64> = raw
        .chunks_exact(8)
        .map(|c| u64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]))
        .collect();
    tx.sort_unstable();
    Ok(tx)
}

/// Perception's emission window (ns) and the scan-to-brake target (ms): a revolution and
/// 105 ms per revolution, a packet and 15 ms streamed.
fn latency_window(per_revolution: bool) -> (u64, f64) {
    if per_revolution {
        (100_000_000, 105.0)
    } else {
        ((crate::sim::lidar::PACKET_PERIOD_US * 1000.0) as u64, 15.0)
    }
}

/// The brake commands as the ECU received them (`brake_rx.csv`: rx ns, the cycle's low 8 bits,
/// level), in reception order.
fn read_brake_rx(out: &std::path::Path) -> Result<Vec<(u64, u8, u8)>> {
    let text = std::fs::read_to_string(out.join(crate::sim::run::BRAKE_RX_FILE))
        .context("reading brake_rx.csv")?;
    let mut rx = Vec::new();
    for (k, line) in text.lines().enumerate().skip(1) {
        let at = || {
            format!(
                "brake_rx.csv line {}: {line:?} is not rx_ns,cycle8,level",
                k + 1
            )
        };
        let mut it = line.split(',');
        let (Some(t), Some(c), Some(l)) = (it.next(), it.next(), it.next()) else {
            anyhow::bail!(at());
        };
        rx.push((
            t.parse::<u64>().with_context(at)?,
            c.parse::<u8>().with_context(at)?,
            l.parse::<u8>().with_context(at)?,
        ));
    }
    Ok(rx)
}

/// What the latency chains are built from, read once a run: the simulator's packet send stamps,
/// the ECU's brake receptions (ns, the cycle's low 8 bits), and the emission window and target.
struct ChainStamps {
    per_revolution: bool,
    tx_ns: Vec<u64>,
    brake_rx: Vec<(u64, u8)>,
    window_ns: u64,
    target_ms: f64,
}

impl ChainStamps {
    fn read(out: &std::path::Path, per_revolution: bool) -> Result<Self> {
        let (window_ns, target_ms) = latency_window(per_revolution);
        Ok(Self {
            per_revolution,
            tx_ns: read_tx(out)?,
            brake_rx: read_brake_rx(out)?
                .into_iter()
                .map(|(t, c, _)| (t, c))
                .collect(),
            window_ns,
            target_ms,
        })
    }

    /// The chains of `dets` (the run's, or a window's).
    fn analyse(&self, dets: &[DetRecord], statuses: &[StatusRecord]) -> LatencyReport {
        let packet_ns = (crate::sim::lidar::PACKET_PERIOD_US * 1000.0) as u64;
        crate::latency::analyse(
            &self.tx_ns,
            dets,
            statuses,
            &self.brake_rx,
            self.window_ns,
            packet_ns,
            self.target_ms,
        )
    }
}

/// The latency report from the run's stamps and the simulator's passes over the actors: the
/// chain per detection list, scan-to-brake for the worst placement in the emission window (a
/// packet, or a revolution), and the last return of each object to the brake frame.
fn latency_of(
    out: &std::path::Path,
    stamps: &ChainStamps,
    dets: &[DetRecord],
    statuses: &[StatusRecord],
    sc: &Scenario,
    start_ns: u64,
    pauses: &[(u64, u64)],
) -> Result<LatencyReport> {
    let mut rep = stamps.analyse(dets, statuses);
    let passes_path = out.join(crate::sim::run::LIDAR_PASSES_FILE);
    let text = std::fs::read_to_string(&passes_path)
        .with_context(|| format!("reading {}", passes_path.display()))?;
    let mut passes = Vec::new();
    for (k, line) in text.lines().enumerate().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let num = |i: usize| -> Result<u64> {
            f.get(i)
                .and_then(|v| v.parse::<u64>().ok())
                .with_context(|| format!("{} line {}: {line:?}", passes_path.display(), k + 1))
        };
        passes.push(crate::latency::Pass {
            actor: num(0)? as usize,
            first_tx_ns: num(1)?,
            last_tx_ns: num(2)?,
            members: 1,
        });
    }
    let sim_s = |t_ns: u64| ((t_ns as f64 - start_ns as f64) * 1e-9) as f32;
    let truth = |a: usize, tov: u64| {
        sc.actor
            .get(a)
            .map_or([f32::NAN; 2], |x| x.at(sim_s(tov)).0)
    };
    let radius = |a: usize| {
        sc.actor
            .get(a)
            .map_or(0.0, |x| crate::evidence::match_radius_m(x.size()))
    };
    // actors closer than perception's clustering tolerance (plus the simulated range noise on
    // both surfaces) are one object to it
    let tolerance_m = perception::detect::DetectConfig::default().cluster_tolerance_m
        + 2.0 * crate::sim::lidar::RANGE_NOISE_MAX_M;
    let mut scene = crate::sim::scene::Scene::new(sc);
    let objects = crate::latency::object_passes(
        &passes,
        |a, b, t_ns| {
            scene.set_time(sim_s(t_ns));
            match (scene.boxes().get(a), scene.boxes().get(b)) {
                (Some(x), Some(y)) => x.gap_m(y),
                _ => f32::INFINITY,
            }
        },
        tolerance_m,
    );
    let mut object = crate::latency::object_latency(
        "last return of an object → brake frame written",
        &objects,
        dets,
        statuses,
        truth,
        radius,
        pauses,
    );
    if stamps.per_revolution {
        object.judged = false;
        object.target_met = false;
    }
    rep.object = Some(object);
    rep.per_actor = Some(crate::latency::object_latency(
        "  the same from each actor's own last return",
        &passes,
        dets,
        statuses,
        truth,
        radius,
        pauses,
    ));
    Ok(rep)
}

/// The simulator's witnessed pauses (`pauses.csv`), sorted.
fn read_pauses(out: &std::path::Path) -> Result<Vec<(u64, u64)>> {
    let path = out.join(crate::sim::witness::PAUSES_FILE);
    crate::sim::witness::from_csv(
        &std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?,
    )
    .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))
}

/// The scenario as TOML, so that the simulator process reads exactly what was chosen.
/// The scenario as the run folder's `scenario.toml`, which the simulator parses again: written
/// expanded (the coverage grid's test body is already among the actors, so the grid itself is
/// left out; written with it, parsing would add the body a second time).
fn toml_of(s: &Scenario) -> Result<String> {
    let expanded = Scenario {
        coverage: None,
        ..s.clone()
    };
    Ok(toml::to_string(&expanded)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The run folder's scenario, parsed again by the simulator, holds the coverage grid's test
    /// body once (the first coverage run had it twice, at the same place).
    #[test]
    fn the_run_folders_scenario_has_the_test_body_once() {
        let sc = Scenario::load("coverage-grid").expect("shipped");
        let count = |s: &Scenario| {
            s.actor
                .iter()
                .filter(|a| a.name == crate::coverage::TEST_BODY)
                .count()
        };
        assert_eq!(count(&sc), 1);
        let again = Scenario::parse(&toml_of(&sc).expect("toml"), "run folder").expect("parse");
        assert_eq!(count(&again), 1);
        assert_eq!(again.actor, sc.actor);
    }
}
