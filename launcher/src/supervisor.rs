//! The supervisor: starts the launch file's processes and keeps them to their policies.
//!
//! Each process of the launch file runs as its own OS process with piped stdout/stderr; a
//! thread per stream forwards each line as `[name] line`. The supervisor polls every 20 ms:
//! an exited process is restarted per its policy (`never`, `on-failure`, `always`, at most
//! `max_restarts` times, after `restart_delay_s`); a critical process that will not be
//! restarted stops the whole stack. A process with a `heartbeat_timeout_s` whose heartbeat
//! (reported by a [`Liveness`], matched by pid) stays silent that long is hung: it is SIGKILLed
//! and handled as an exit, so a hung process is restarted as a dead one is, within the same
//! budget. Shutdown (stop request, duration elapsed or a critical failure) sends SIGTERM to
//! every child, waits `shutdown_grace_s`, then SIGKILLs what is left. Every child is started with
//! the parent-death signal SIGTERM: if the launcher itself is killed, its children stop too
//! (they used to run on as orphans, holding the topics' publisher slots, and the next launch
//! failed).

use crate::launch_file::{LaunchError, LaunchFile, ProcessSpec, RestartPolicy, STARTUP_GRACE_S};
use std::io::{BufRead, BufReader, Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Run-time options of a launch.
#[derive(Debug, Clone)]
pub struct LaunchOptions {
    /// Substituted for `{namespace}`.
    pub namespace: String,
    /// Substituted for `{can}`.
    pub can: String,
    /// The machine file, substituted for `{config}` (every process of the stack runs with the
    /// same one, named explicitly: none falls back to the built-in thesis machine unseen).
    pub config: PathBuf,
    /// Stop after this long (None: until stopped).
    pub duration: Option<Duration>,
    /// Where commands without a slash are looked up first.
    pub bin_dir: Option<PathBuf>,
    /// Set to request shutdown (e.g. by SIGINT/SIGTERM handlers).
    pub stop: Arc<AtomicBool>,
    /// Fault injection: signals sent to named processes at given times after the start.
    pub faults: Vec<Injection>,
}

/// A fault injected into a child: `signal` sent to `process` at `at` after the start.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord)]
pub struct Injection {
    /// When, after the start.
    pub at: Duration,
    /// The launch file's name of the process.
    pub process: String,
    /// What it gets.
    pub signal: InjectedSignal,
}

/// The signals a fault injection sends.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum InjectedSignal {
    /// SIGKILL: the process dies (its restart policy applies).
    Kill,
    /// SIGSTOP: the process hangs, alive and silent (its heartbeat timeout applies).
    Stop,
}

/// What happened to one process.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ProcessReport {
    /// Name.
    pub name: String,
    /// Times started (1 + restarts).
    pub starts: u32,
    /// Exits before shutdown, as text (`exit status: 1`, `signal: 9 (SIGKILL)`).
    pub unexpected_exits: Vec<String>,
    /// Fault injection: times it was killed on purpose (s after the start).
    pub killed_at_s: Vec<f64>,
    /// Fault injection: times it was stopped (SIGSTOP) on purpose (s after the start).
    pub stopped_at_s: Vec<f64>,
    /// Fault injection: when each signal was sent, CLOCK_MONOTONIC ns (the clock every
    /// message's time of validity and the HIL's bus records are on).
    pub injected_monotonic_ns: Vec<u64>,
    /// How it ended at shutdown: `exited 0`, `SIGTERM`, `killed after grace`, or its last exit.
    pub final_status: String,
    /// Times it was found hung (heartbeat silent past its timeout) and killed (s after the
    /// start).
    pub hung_at_s: Vec<f64>,
}

/// What the supervisor learns of its children's heartbeats.
pub trait Liveness {
    /// Calls `beat(pid)` for each heartbeat that arrived since the last call; `children` are
    /// the running children (name, pid).
    fn poll(&mut self, children: &[(&str, u32)], beat: &mut dyn FnMut(u32));
}

/// No heartbeats: processes are supervised by their exits only.
#[derive(Debug, Default, Clone, Copy)]
pub struct NoLiveness;

impl Liveness for NoLiveness {
    fn poll(&mut self, _: &[(&str, u32)], _: &mut dyn FnMut(u32)) {}
}

/// Why the launch ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum LaunchEnd {
    /// Stop was requested.
    Stopped,
    /// The duration elapsed.
    DurationElapsed,
    /// A critical process is gone for good.
    CriticalFailure(String),
    /// Every process ended by itself and none is to be restarted.
    AllExited,
    /// A process marked `end_on_exit` finished successfully.
    Finished(String),
}

/// Result of a launch.
#[derive(Debug, Clone)]
pub struct LaunchReport {
    /// Why it ended.
    pub end: LaunchEnd,
    /// Per process, in launch-file order.
    pub processes: Vec<ProcessReport>,
}

struct Running {
    spec: ProcessSpec,
    child: Option<Child>,
    report: ProcessReport,
    restart_at: Option<Instant>,
    done: bool,
    /// When the running child was started.
    started_at: Instant,
    /// Its last heartbeat.
    last_beat: Option<Instant>,
}

impl Running {
    /// Whether the running child is hung at `now`: watched, and its heartbeat silent past its
    /// timeout (or, before its first beat, past the start-up grace).
    fn hung(&self, now: Instant) -> Option<Duration> {
        let t = self.spec.heartbeat_timeout_s?;
        self.child.as_ref()?;
        let (since, allowed) = match self.last_beat {
            Some(b) => (b, t),
            None => (self.started_at, t.max(STARTUP_GRACE_S)),
        };
        let silent = now.saturating_duration_since(since);
        (silent > Duration::from_secs_f64(allowed)).then_some(silent)
    }
}

fn resolve(command: &str, bin_dir: Option<&Path>) -> PathBuf {
    if command.contains('/') {
        return PathBuf::from(command);
    }
    if let Some(dir) = bin_dir {
        let p = dir.join(command);
        if p.is_file() {
            return p;
        }
    }
    PathBuf::from(command)
}

fn forward(name: String, stream: impl Read + Send + 'static, to_stderr: bool) {
    std::thread::spawn(move || {
        let reader = BufReader::new(stream);
        for line in reader.split(b'\n') {
            let Ok(line) = line else { break };
            let text = String::from_utf8_lossy(&line);
            if to_stderr {
                let _ = writeln!(std::io::stderr().lock(), "[{name}] {text}");
            } else {
                let _ = writeln!(std::io::stdout().lock(), "[{name}] {text}");
            }
        }
    });
}

/// A socket for one child's `READY=1` (the `sd_notify` protocol), removed when dropped.
struct ReadySocket {
    socket: std::os::unix::net::UnixDatagram,
    path: PathBuf,
}

impl ReadySocket {
    fn bind(name: &str) -> std::io::Result<Self> {
        let path = std::env::temp_dir().join(format!(
            "launcher-{}-{}.notify",
            std::process::id(),
            name.replace(|c: char| !c.is_ascii_alphanumeric(), "_")
        ));
        let _ = std::fs::remove_file(&path);
        let socket = std::os::unix::net::UnixDatagram::bind(&path)?;
        socket.set_read_timeout(Some(Duration::from_millis(50)))?;
        Ok(Self { socket, path })
    }

    /// Waits until `READY=1` arrives, the child exits or `timeout` passes.
    fn wait(&self, name: &str, child: &mut Child, timeout: Duration) {
        let start = Instant::now();
        let mut buf = [0u8; 4096];
        while start.elapsed() < timeout {
            if let Ok(n) = self.socket.recv(&mut buf) {
                let text = String::from_utf8_lossy(buf.get(..n).unwrap_or(&[]));
                if text.lines().any(|l| l == "READY=1") {
                    let status = text
                        .lines()
                        .find_map(|l| l.strip_prefix("STATUS="))
                        .unwrap_or("");
                    log::info!(
                        "{name} ready after {} ms: {status}",
                        start.elapsed().as_millis()
                    );
                    return;
                }
            }
            if matches!(child.try_wait(), Ok(Some(_))) {
                return;
            }
        }
        log::warn!(
            "{name} did not say it was ready within {timeout:?}: starting the next processes anyway (it may miss their first messages)"
        );
    }
}

impl Drop for ReadySocket {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.path);
    }
}

fn spawn(spec: &ProcessSpec, opts: &LaunchOptions) -> Result<Child, LaunchError> {
    spawn_waiting(spec, opts, false)
}

/// Spawns `spec`; with `wait_ready` and the spec's `ready_timeout_s`, returns once it said it
/// is ready (or the timeout passed).
fn spawn_waiting(
    spec: &ProcessSpec,
    opts: &LaunchOptions,
    wait_ready: bool,
) -> Result<Child, LaunchError> {
    let ready = match spec.ready_timeout_s.filter(|_| wait_ready) {
        Some(t) => match ReadySocket::bind(&spec.name) {
            Ok(r) => Some((r, Duration::from_secs_f64(t))),
            Err(e) => {
                log::warn!(
                    "cannot open a readiness socket for {} ({e}): not waiting for it",
                    spec.name
                );
                None
            }
        },
        None => None,
    };
    let cmd = resolve(&spec.command, opts.bin_dir.as_deref());
    let args: Vec<String> = spec
        .args
        .iter()
        .map(|a| {
            a.replace("{namespace}", &opts.namespace)
                .replace("{can}", &opts.can)
                .replace("{config}", &opts.config.display().to_string())
        })
        .collect();
    let mut command = Command::new(&cmd);
    if let Some((r, _)) = &ready {
        command.env("NOTIFY_SOCKET", &r.path);
    }
    die_with_parent(&mut command);
    let mut child = command
        .args(&args)
        .envs(&spec.env)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .map_err(|source| LaunchError::Spawn {
            name: spec.name.clone(),
            command: cmd.display().to_string(),
            source,
        })?;
    if let Some(out) = child.stdout.take() {
        forward(spec.name.clone(), out, false);
    }
    if let Some(err) = child.stderr.take() {
        forward(spec.name.clone(), err, true);
    }
    log::info!("started {} (pid {})", spec.name, child.id());
    if let Some((r, timeout)) = &ready {
        r.wait(&spec.name, &mut child, *timeout);
    }
    Ok(child)
}

/// Makes the child receive SIGTERM when the launcher dies (Linux `PR_SET_PDEATHSIG`), and not
/// start at all if the launcher died before that took effect.
fn die_with_parent(command: &mut Command) {
    use std::os::unix::process::CommandExt;
    let parent = rustix::process::getpid();
    // SAFETY: the closure runs in the forked child before exec; it makes two system calls
    // (prctl, getppid) and allocates nothing, which is what `pre_exec` requires.
    unsafe {
        command.pre_exec(move || {
            rustix::process::set_parent_process_death_signal(Some(rustix::process::Signal::TERM))?;
            if rustix::process::getppid() != Some(parent) {
                return Err(std::io::Error::other("the launcher died while starting it"));
            }
            Ok(())
        });
    }
}

fn describe(status: ExitStatus) -> String {
    use std::os::unix::process::ExitStatusExt;
    match (status.code(), status.signal()) {
        (Some(c), _) => format!("exit status {c}"),
        (None, Some(s)) => format!("signal {s}"),
        _ => "unknown".into(),
    }
}

fn terminate(child: &Child) {
    if let Some(pid) = rustix::process::Pid::from_raw(child.id() as i32) {
        if let Err(e) = rustix::process::kill_process(pid, rustix::process::Signal::TERM) {
            log::warn!("SIGTERM to pid {} not delivered ({e})", child.id());
        }
    }
}

/// Starts the processes and supervises them until stop, duration, critical failure or all
/// exited; always leaves no child running. Heartbeats are not watched ([`launch_watched`]).
pub fn launch(file: &LaunchFile, opts: &LaunchOptions) -> Result<LaunchReport, LaunchError> {
    launch_watched(file, opts, &mut NoLiveness)
}

/// As [`launch`], with the children's heartbeats from `liveness`: a process whose
/// `heartbeat_timeout_s` passes without a beat is killed as hung and restarted by its policy.
pub fn launch_watched(
    file: &LaunchFile,
    opts: &LaunchOptions,
    liveness: &mut dyn Liveness,
) -> Result<LaunchReport, LaunchError> {
    let mut procs: Vec<Running> = Vec::new();
    for spec in &file.process {
        let child = match spawn_waiting(spec, opts, true) {
            Ok(c) => c,
            Err(e) => {
                shutdown(&mut procs, file.shutdown_grace_s);
                return Err(e);
            }
        };
        procs.push(Running {
            spec: spec.clone(),
            child: Some(child),
            report: ProcessReport {
                name: spec.name.clone(),
                starts: 1,
                ..Default::default()
            },
            restart_at: None,
            done: false,
            started_at: Instant::now(),
            last_beat: None,
        });
    }
    let started = Instant::now();
    let mut faults = opts.faults.clone();
    faults.sort();
    let mut faults = faults.into_iter().peekable();
    let end = loop {
        while let Some(f) = faults.peek() {
            if started.elapsed() < f.at {
                break;
            }
            let Some(f) = faults.next() else { break };
            inject(&mut procs, &f, started);
        }
        if opts.stop.load(Ordering::SeqCst) {
            break LaunchEnd::Stopped;
        }
        if matches!(opts.duration, Some(d) if started.elapsed() >= d) {
            break LaunchEnd::DurationElapsed;
        }
        watch_heartbeats(&mut procs, liveness, started);
        let mut critical = None;
        let mut finished = None;
        for p in procs.iter_mut() {
            if let Some(child) = p.child.as_mut() {
                match child.try_wait() {
                    Ok(Some(status)) if p.spec.end_on_exit && status.success() => {
                        log::info!("{} finished", p.spec.name);
                        p.report.final_status = describe(status);
                        p.child = None;
                        p.done = true;
                        finished = Some(p.spec.name.clone());
                    }
                    Ok(Some(status)) => {
                        let text = describe(status);
                        log::warn!("{} exited unexpectedly: {text}", p.spec.name);
                        p.report.unexpected_exits.push(text.clone());
                        p.report.final_status = text;
                        p.child = None;
                        let wanted = match p.spec.restart {
                            RestartPolicy::Never => false,
                            RestartPolicy::OnFailure => !status.success(),
                            RestartPolicy::Always => true,
                        };
                        if wanted && p.report.starts <= p.spec.max_restarts {
                            p.restart_at = Some(
                                Instant::now() + Duration::from_secs_f64(p.spec.restart_delay_s),
                            );
                        } else {
                            if wanted {
                                log::error!(
                                    "{}: restart limit ({}) reached, not restarting",
                                    p.spec.name,
                                    p.spec.max_restarts
                                );
                            }
                            p.done = true;
                            if p.spec.critical {
                                critical = Some(p.spec.name.clone());
                            }
                        }
                    }
                    Ok(None) => {}
                    Err(e) => log::error!("cannot poll {}: {e}", p.spec.name),
                }
            } else if let Some(t) = p.restart_at {
                if Instant::now() >= t {
                    p.restart_at = None;
                    match spawn(&p.spec, opts) {
                        Ok(c) => {
                            p.report.starts += 1;
                            log::info!("restarted {} (start {})", p.spec.name, p.report.starts);
                            p.child = Some(c);
                            p.started_at = Instant::now();
                            p.last_beat = None;
                        }
                        Err(e) => {
                            log::error!("{e}");
                            p.done = true;
                            if p.spec.critical {
                                critical = Some(p.spec.name.clone());
                            }
                        }
                    }
                }
            }
        }
        if let Some(name) = critical {
            break LaunchEnd::CriticalFailure(name);
        }
        if let Some(name) = finished {
            break LaunchEnd::Finished(name);
        }
        if procs.iter().all(|p| p.done) {
            break LaunchEnd::AllExited;
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    log::info!("shutting down ({end:?})");
    shutdown(&mut procs, file.shutdown_grace_s);
    Ok(LaunchReport {
        end,
        processes: procs.into_iter().map(|p| p.report).collect(),
    })
}

/// Sends `f`'s signal to its process, and notes when.
fn inject(procs: &mut [Running], f: &Injection, started: Instant) {
    let Some(p) = procs.iter_mut().find(|p| p.spec.name == f.process) else {
        log::error!("fault injection: no process named {:?}", f.process);
        return;
    };
    let Some(c) = &p.child else {
        log::error!("fault injection: {} is not running", f.process);
        return;
    };
    let (signal, name) = match f.signal {
        InjectedSignal::Kill => (rustix::process::Signal::KILL, "SIGKILL"),
        InjectedSignal::Stop => (rustix::process::Signal::STOP, "SIGSTOP"),
    };
    log::warn!("fault injection: {name} {} (pid {})", f.process, c.id());
    if let Some(pid) = rustix::process::Pid::from_raw(c.id() as i32) {
        if let Err(e) = rustix::process::kill_process(pid, signal) {
            log::error!("fault injection: {name} {} failed: {e}", f.process);
            return;
        }
    }
    let at_s = started.elapsed().as_secs_f64();
    p.report
        .injected_monotonic_ns
        .push(ipc_schema::clock::monotonic_ns());
    match f.signal {
        InjectedSignal::Kill => p.report.killed_at_s.push(at_s),
        InjectedSignal::Stop => p.report.stopped_at_s.push(at_s),
    }
}

/// Takes the heartbeats that arrived, and kills the children found hung.
fn watch_heartbeats(procs: &mut [Running], liveness: &mut dyn Liveness, started: Instant) {
    let children: Vec<(String, u32)> = procs
        .iter()
        .filter_map(|p| Some((p.spec.name.clone(), p.child.as_ref()?.id())))
        .collect();
    let named: Vec<(&str, u32)> = children.iter().map(|(n, p)| (n.as_str(), *p)).collect();
    let now = Instant::now();
    liveness.poll(&named, &mut |pid| {
        if let Some(p) = procs
            .iter_mut()
            .find(|p| p.child.as_ref().is_some_and(|c| c.id() == pid))
        {
            p.last_beat = Some(now);
        }
    });
    for p in procs.iter_mut() {
        let Some(silent) = p.hung(now) else { continue };
        let Some(c) = p.child.as_mut() else { continue };
        log::error!(
            "{} (pid {}) is hung: no heartbeat for {:.2} s (its timeout {} s); SIGKILL, then its restart policy",
            p.spec.name,
            c.id(),
            silent.as_secs_f64(),
            p.spec.heartbeat_timeout_s.unwrap_or_default()
        );
        // either way the next poll reaps its exit (or finds it still running and hung)
        if let Err(e) = c.kill() {
            log::warn!("{}: SIGKILL not delivered ({e})", p.spec.name);
        }
        p.report.hung_at_s.push(started.elapsed().as_secs_f64());
        // judged once: the exit is handled by the next poll
        p.last_beat = Some(now);
    }
}

fn shutdown(procs: &mut [Running], grace_s: f64) {
    for p in procs.iter() {
        if let Some(c) = &p.child {
            terminate(c);
        }
    }
    let deadline = Instant::now() + Duration::from_secs_f64(grace_s);
    loop {
        let mut alive = false;
        for p in procs.iter_mut() {
            if let Some(c) = p.child.as_mut() {
                match c.try_wait() {
                    Ok(Some(status)) => {
                        p.report.final_status = describe(status);
                        p.child = None;
                    }
                    _ => alive = true,
                }
            }
        }
        if !alive {
            return;
        }
        if Instant::now() >= deadline {
            break;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    for p in procs.iter_mut() {
        if let Some(mut c) = p.child.take() {
            log::warn!("{} did not stop within {grace_s} s: SIGKILL", p.spec.name);
            if let Err(e) = c.kill().and_then(|()| c.wait().map(|_| ())) {
                log::error!("{}: SIGKILL or its reaping failed ({e})", p.spec.name);
            }
            p.report.final_status = "killed after grace".into();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn opts(duration_s: f64) -> LaunchOptions {
        LaunchOptions {
            namespace: "ns".into(),
            can: "shm".into(),
            config: PathBuf::from("machine.toml"),
            duration: Some(Duration::from_secs_f64(duration_s)),
            bin_dir: None,
            stop: Arc::new(AtomicBool::new(false)),
            faults: Vec::new(),
        }
    }

    #[test]
    fn builtin_default_parses() {
        let f = LaunchFile::builtin_default().expect("default launch file");
        let names: Vec<_> = f.process.iter().map(|p| p.name.as_str()).collect();
        assert_eq!(names, ["recorder", "safety-core", "perception", "mapping"]);
        // every process is given the machine file explicitly
        for p in &f.process {
            let at = p.args.iter().position(|a| a == "--config");
            assert_eq!(
                at.and_then(|i| p.args.get(i + 1)).map(String::as_str),
                Some("{config}"),
                "{}: {:?}",
                p.name,
                p.args
            );
        }
    }

    #[test]
    fn bad_files_are_refused_with_reason() {
        let e = LaunchFile::parse("process = []", "t").unwrap_err();
        assert!(e.to_string().contains("no [[process]]"), "{e}");
        let two = "[[process]]\nname='a'\ncommand='true'\n[[process]]\nname='a'\ncommand='true'\n";
        assert!(LaunchFile::parse(two, "t")
            .unwrap_err()
            .to_string()
            .contains("twice"));
        let unknown = "[[process]]\nname='a'\ncommand='true'\nrestrat='always'\n";
        assert!(LaunchFile::parse(unknown, "t")
            .unwrap_err()
            .to_string()
            .contains("restrat"));
    }

    #[test]
    fn restarts_on_failure_up_to_the_limit_then_stops_the_stack() {
        let f = LaunchFile::parse(
            "[[process]]\nname='flaky'\ncommand='/bin/sh'\nargs=['-c','exit 3']\nrestart='on-failure'\nmax_restarts=2\ncritical=true\n\
             [[process]]\nname='steady'\ncommand='/bin/sleep'\nargs=['30']\n",
            "t",
        )
        .expect("parse");
        let r = launch(&f, &opts(20.0)).expect("launch");
        assert_eq!(r.end, LaunchEnd::CriticalFailure("flaky".into()));
        assert_eq!(r.processes[0].starts, 3);
        assert_eq!(r.processes[0].unexpected_exits, vec!["exit status 3"; 3]);
        // the steady one was stopped by SIGTERM at shutdown
        assert_eq!(r.processes[1].final_status, "signal 15");
    }

    /// The next process starts only once the first has said READY=1: the first writes its
    /// ready time after a 0.4 s start-up, the second its start time, both in nanoseconds of the
    /// same clock (`date +%s%N`), read back by the test.
    #[test]
    fn the_next_process_waits_for_ready() {
        let dir = std::env::temp_dir().join(format!("launcher-ready-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        let (a, b) = (dir.join("a"), dir.join("b"));
        let script = dir.join("ready.py");
        std::fs::write(
            &script,
            "import os, socket\ns = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)\ns.sendto(b'READY=1\\nSTATUS=up\\n', os.environ['NOTIFY_SOCKET'])\n",
        )
        .expect("script");
        let f = LaunchFile::parse(
            &format!(
                "[[process]]\nname='slow'\ncommand='/bin/sh'\nargs=['-c','sleep 0.4; date +%s%N > {}; python3 {}; sleep 30']\nready_timeout_s=5.0\n\
                 [[process]]\nname='next'\ncommand='/bin/sh'\nargs=['-c','date +%s%N > {}; sleep 30']\n",
                a.display(),
                script.display(),
                b.display()
            ),
            "t",
        )
        .expect("parse");
        let r = launch(&f, &opts(1.0)).expect("launch");
        assert_eq!(r.end, LaunchEnd::DurationElapsed);
        let read = |p: &Path| -> u128 {
            std::fs::read_to_string(p)
                .unwrap_or_else(|e| panic!("{}: {e}", p.display()))
                .trim()
                .parse()
                .expect("ns")
        };
        let (ready, next) = (read(&a), read(&b));
        assert!(
            next >= ready,
            "next started {} ms before ready",
            (ready - next) / 1_000_000
        );
        let _ = std::fs::remove_dir_all(&dir);
        // a bad timeout is refused at parse
        let bad = "[[process]]\nname='a'\ncommand='true'\nready_timeout_s=-1\n";
        let e = LaunchFile::parse(bad, "t").unwrap_err();
        assert!(e.to_string().contains("ready_timeout_s"), "{e}");
    }

    #[test]
    fn sigkill_after_grace_and_substitution() {
        let f = LaunchFile::parse(
            "shutdown_grace_s = 0.3\n[[process]]\nname='stubborn'\ncommand='/bin/sh'\nargs=['-c','trap \"\" TERM; echo {namespace}; while true; do sleep 0.05; done']\n",
            "t",
        )
        .expect("parse");
        let r = launch(&f, &opts(0.5)).expect("launch");
        assert_eq!(r.end, LaunchEnd::DurationElapsed);
        assert_eq!(r.processes[0].final_status, "killed after grace");
    }

    /// Heartbeats as a test decides: every child beats, except the first `freezing` child
    /// after 0.3 s (it hangs, as a SIGSTOPped process would).
    struct Freezes {
        start: Instant,
        first: Option<u32>,
    }

    impl Liveness for Freezes {
        fn poll(&mut self, children: &[(&str, u32)], beat: &mut dyn FnMut(u32)) {
            for (name, pid) in children {
                if *name == "freezing" {
                    let first = *self.first.get_or_insert(*pid);
                    if first == *pid && self.start.elapsed() > Duration::from_millis(300) {
                        continue;
                    }
                }
                beat(*pid);
            }
        }
    }

    /// A process whose heartbeat stops (hung, not dead: it never exits by itself) is killed
    /// after its timeout and restarted by its policy; one that keeps beating is left alone.
    #[test]
    fn a_hung_process_is_killed_and_restarted() {
        let f = LaunchFile::parse(
            "[[process]]\nname='freezing'\ncommand='/bin/sleep'\nargs=['30']\nrestart='always'\nheartbeat_timeout_s=0.2\n\
             [[process]]\nname='steady'\ncommand='/bin/sleep'\nargs=['30']\nheartbeat_timeout_s=0.2\n",
            "t",
        )
        .expect("parse");
        let mut beats = Freezes {
            start: Instant::now(),
            first: None,
        };
        let r = launch_watched(&f, &opts(1.5), &mut beats).expect("launch");
        assert_eq!(r.end, LaunchEnd::DurationElapsed);
        let (freezing, steady) = (&r.processes[0], &r.processes[1]);
        assert_eq!(freezing.hung_at_s.len(), 1, "{freezing:?}");
        // silent from 0.3 s, hung past 0.2 s more (20 ms polls)
        let at = freezing.hung_at_s[0];
        assert!((0.45..1.0).contains(&at), "hung at {at} s");
        assert_eq!(freezing.starts, 2, "{freezing:?}");
        assert_eq!(freezing.unexpected_exits, vec!["signal 9"]);
        assert!(
            steady.hung_at_s.is_empty() && steady.starts == 1,
            "{steady:?}"
        );
        // a bad timeout is refused at parse
        let bad = "[[process]]\nname='a'\ncommand='true'\nheartbeat_timeout_s=0\n";
        let e = LaunchFile::parse(bad, "t").unwrap_err();
        assert!(e.to_string().contains("heartbeat_timeout_s"), "{e}");
    }

    #[test]
    fn missing_binary_is_a_clear_error() {
        let f = LaunchFile::parse("[[process]]\nname='x'\ncommand='/nonexistent/bin'\n", "t")
            .expect("parse");
        let e = launch(&f, &opts(1.0)).unwrap_err();
        assert!(e.to_string().contains("cannot start x"), "{e}");
    }
}
