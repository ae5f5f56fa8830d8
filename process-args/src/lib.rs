//! # process-args — the command line every process of the stack shares
//!
//! safety-core, perception and mapping run as processes that all need the same four things:
//! the iceoryx2 namespace, the CAN bus, the machine file and a log filter. They are one
//! [`ProcessArgs`] (a `clap` group each binary flattens into its `run` subcommand), so that
//! the flags, their defaults and their help read the same everywhere, and the launcher can
//! pass one set to every process. Offline tools that only need the machine take
//! [`MachineArgs`].
//!
//! Why a crate of its own: it is neither a message (ipc-schema) nor the machine (machine-model),
//! and the process crates must not depend on each other to share it.
//!
//! It also starts the process's logging ([`init_logging`]: env_logger on stderr) and, with
//! [`forward_logs`], hands a copy of every line to a thread that publishes it on the `log`
//! topic (the recorder's `foxglove.Log` channel), so that a log call never waits on shared
//! memory. [`LogBudget`] keeps a recurring event's lines to a few a second; [`proc_stat`] reads
//! the fields of a `/proc/…/stat` line; [`realtime`] raises a thread to SCHED_FIFO.
//!
//! This crate must never: fall back to the built-in thesis machine without saying so in the log
//! (machine-model's `load_for_process` warns), read anything but the arguments and the
//! environment's `RUST_LOG` and `NOTIFY_SOCKET` ([`notify_ready`]), or be linked into safety-core's no_std library.

use machine_model::config::{ConfigError, MachineConfig};
use std::path::PathBuf;

pub mod proc_stat;
pub mod realtime;

/// The iceoryx2 namespace every process uses unless told otherwise.
pub const DEFAULT_NAMESPACE: &str = "exc";
/// The CAN bus every process uses unless told otherwise (SocketCAN `vcan0`, else the
/// shared-memory stand-in).
pub const DEFAULT_CAN: &str = "auto:vcan0";

/// The machine file (`--config`).
#[derive(clap::Args, Debug, Clone, Default, PartialEq, Eq)]
pub struct MachineArgs {
    /// Machine configuration (TOML). Without it: the built-in thesis machine, with a warning in
    /// the log (never for a real machine).
    #[arg(long)]
    pub config: Option<PathBuf>,
}

impl MachineArgs {
    /// The machine file given, or the built-in thesis machine; the log says which, naming
    /// `process`.
    pub fn load(&self, process: &str) -> Result<MachineConfig, ConfigError> {
        MachineConfig::load_for_process(self.config.as_deref(), process)
    }
}

/// The arguments of every process: namespace, CAN bus, machine file, log filter.
#[derive(clap::Args, Debug, Clone, PartialEq, Eq)]
pub struct ProcessArgs {
    /// iceoryx2 namespace (services are `<namespace>/<topic>`).
    #[arg(long, default_value = DEFAULT_NAMESPACE)]
    pub namespace: String,
    /// CAN bus: `auto[:IFACE]` (SocketCAN, else the shared-memory stand-in, said in the log),
    /// `shm[:IFACE]` or a SocketCAN interface.
    #[arg(long, default_value = DEFAULT_CAN)]
    pub can: String,
    /// The machine file.
    #[command(flatten)]
    pub machine: MachineArgs,
    /// Log filter in env_logger's syntax (`info`, `warn,perception=debug`); `RUST_LOG` when
    /// omitted, else `info`.
    #[arg(long)]
    pub log: Option<String>,
}

impl ProcessArgs {
    /// Starts the process's logging with `--log` (see [`init_logging`]).
    pub fn init_logging(&self) {
        init_logging(self.log.as_deref());
    }

    /// Forwards the process's log lines to the `log` topic of its namespace (see
    /// [`forward_logs`]); keep the result alive until the process ends. When they cannot be,
    /// says so in the log and returns None: the lines still go to stderr.
    pub fn forward_logs(
        &self,
        name: &str,
        process: ipc_schema::msg::ProcessKind,
        source: ipc_schema::e2e::SourceId,
    ) -> Option<LogForwarder> {
        let clock = ipc_schema::clock::monotonic_ns;
        match forward_logs(name, &self.namespace, process, source, clock) {
            Ok(f) => Some(f),
            Err(e) => {
                log::warn!("{e}: the log lines go to stderr only, not to the recorder");
                None
            }
        }
    }

    /// The machine for `process` (see [`MachineArgs::load`]).
    pub fn load_machine(&self, process: &str) -> Result<MachineConfig, ConfigError> {
        self.machine.load(process)
    }
}

/// Longest span a command line may give in seconds (a year): a larger number is a mistake, and
/// `seconds × 1e9` must stay well inside a `u64` of nanoseconds.
pub const MAX_SECONDS: f64 = 365.0 * 86_400.0;

/// A span of seconds from the command line (clap's `value_parser`): finite, 0 or more, at most
/// [`MAX_SECONDS`]. NaN, infinities, negatives and `1e20` are refused with what was given.
pub fn parse_seconds(s: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(v) if v.is_finite() && (0.0..=MAX_SECONDS).contains(&v) => Ok(v),
        Ok(v) => Err(format!(
            "{v} s: give a number of seconds from 0 to {MAX_SECONDS} (a year)"
        )),
        Err(e) => Err(format!("`{s}` is not a number of seconds: {e}")),
    }
}

/// Like [`parse_seconds`], but more than 0.
pub fn parse_positive_seconds(s: &str) -> Result<f64, String> {
    match parse_seconds(s)? {
        v if v > 0.0 => Ok(v),
        v => Err(format!("{v} s: give a number of seconds above 0")),
    }
}

/// The clock reading `seconds` (as [`parse_seconds`] accepts) after `now_ns`, saturating.
pub fn deadline_ns(now_ns: u64, seconds: f64) -> u64 {
    let span = (seconds.clamp(0.0, MAX_SECONDS) * 1e9) as u64;
    now_ns.saturating_add(span)
}

/// A budget of log lines for an event that can recur at any rate (a refused datagram, a failed
/// publish): the first `per_window` occurrences of each window are logged one by one, the rest
/// only counted, and the count is given once the window has passed ([`LogBudget::summary`]), so
/// a flood costs a few lines a second, not a line per occurrence, and nothing goes unreported.
/// The clock is passed in.
#[derive(Debug, Clone, Copy)]
pub struct LogBudget {
    per_window: u32,
    window_ns: u64,
    window_start_ns: Option<u64>,
    used: u32,
    /// Counted and not logged in the window that lasts.
    suppressed: u64,
    /// Counted and not logged in windows that have passed, not yet summed up.
    passed: u64,
}

impl LogBudget {
    /// `per_window` lines per window of `window_ns`.
    pub const fn new(per_window: u32, window_ns: u64) -> Self {
        Self {
            per_window,
            window_ns,
            window_start_ns: None,
            used: 0,
            suppressed: 0,
            passed: 0,
        }
    }

    /// Five lines a second: the budget the processes give each recurring event.
    pub const fn per_second() -> Self {
        Self::new(5, 1_000_000_000)
    }

    /// Ends the window if it has passed at `now_ns`.
    fn roll(&mut self, now_ns: u64) {
        if self
            .window_start_ns
            .is_some_and(|s| now_ns.saturating_sub(s) >= self.window_ns)
        {
            self.window_start_ns = None;
            self.used = 0;
            self.passed += core::mem::take(&mut self.suppressed);
        }
    }

    /// An occurrence at `now_ns`: true when it is to be logged, false when it is only counted.
    pub fn allow(&mut self, now_ns: u64) -> bool {
        self.roll(now_ns);
        self.window_start_ns.get_or_insert(now_ns);
        if self.used < self.per_window {
            self.used += 1;
            true
        } else {
            self.suppressed += 1;
            false
        }
    }

    /// The occurrences counted and not logged in the windows that have passed by `now_ns`
    /// (each is given once); None when there are none. Call it often (each loop pass): a flood
    /// that stops is summed up all the same, a window after it began.
    pub fn summary(&mut self, now_ns: u64) -> Option<u64> {
        self.roll(now_ns);
        Some(core::mem::take(&mut self.passed)).filter(|&n| n > 0)
    }
}

/// Starts logging to stderr with `filter`, or `RUST_LOG`, or `info`; a second call does nothing
/// (a process logs through one logger).
pub fn init_logging(filter: Option<&str>) {
    let env = env_logger::Env::default().default_filter_or("info");
    let mut b = env_logger::Builder::from_env(env);
    if let Some(f) = filter {
        b.parse_filters(f);
    }
    let inner = b.build();
    let max = inner.filter();
    let logger: &'static TeeLogger = Box::leak(Box::new(TeeLogger {
        inner,
        tee: std::sync::OnceLock::new(),
        dropped: std::sync::atomic::AtomicU64::new(0),
    }));
    if log::set_logger(logger).is_ok() {
        log::set_max_level(max);
        let _ = LOGGER.set(logger);
    }
}

// ---------------------------------------------------------------------------------------------
// Log lines to the `log` topic

/// A log line handed from the logger to the forwarding thread.
#[derive(Debug, Clone)]
struct LogEntry {
    time_ns: u64,
    level: log::Level,
    target: String,
    text: String,
}

/// Lines queued for the forwarding thread at most; more are counted as dropped (a log call
/// never waits).
pub const LOG_QUEUE_LINES: usize = 256;

/// Where a line's copy goes: the forwarding thread's queue, and the clock that stamps it.
type Tee = (std::sync::mpsc::SyncSender<LogEntry>, fn() -> u64);

/// env_logger's logger, with a copy of each line it prints handed to the forwarding thread
/// once [`forward_logs`] has started one.
struct TeeLogger {
    inner: env_logger::Logger,
    tee: std::sync::OnceLock<Tee>,
    dropped: std::sync::atomic::AtomicU64,
}

static LOGGER: std::sync::OnceLock<&'static TeeLogger> = std::sync::OnceLock::new();

std::thread_local! {
    /// Set on the forwarding thread: what it logs (the transport may warn while it publishes)
    /// goes to stderr only, never back into its own queue.
    static ON_FORWARDER: core::cell::Cell<bool> = const { core::cell::Cell::new(false) };
}

impl log::Log for TeeLogger {
    fn enabled(&self, metadata: &log::Metadata<'_>) -> bool {
        self.inner.enabled(metadata)
    }
    fn log(&self, record: &log::Record<'_>) {
        if !self.inner.matches(record) {
            return;
        }
        self.inner.log(record);
        if ON_FORWARDER.with(|f| f.get()) {
            return;
        }
        if let Some((tx, clock)) = self.tee.get() {
            let e = LogEntry {
                time_ns: clock(),
                level: record.level(),
                target: record.target().to_string(),
                text: record.args().to_string(),
            };
            if tx.try_send(e).is_err() {
                self.dropped
                    .fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            }
        }
    }
    fn flush(&self) {
        self.inner.flush();
    }
}

/// Why the process's log lines are not forwarded.
#[derive(Debug, thiserror::Error)]
pub enum ForwardLogsError {
    /// [`init_logging`] has not installed the logger (or another logger was installed first).
    #[error("the process's logger is not process-args' (call init_logging first)")]
    NoLogger,
    /// Lines are forwarded already.
    #[error("the process's log lines are forwarded already")]
    AlreadyForwarded,
    /// The forwarding thread could not open its iceoryx2 node or the `log` publisher.
    #[error("forwarding the log lines: {0}")]
    Ipc(String),
}

/// The thread that publishes this process's log lines; dropping it publishes what is queued and
/// stops the thread.
#[derive(Debug)]
pub struct LogForwarder {
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Drop for LogForwarder {
    fn drop(&mut self) {
        self.stop.store(true, std::sync::atomic::Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Publishes every line this process logs (as filtered by `--log`) on the `log` topic of
/// `namespace`, from a thread with an iceoryx2 node of its own (`NAME-log`), so that a log call
/// only formats the line and queues it ([`LOG_QUEUE_LINES`]; a full queue counts the line, and
/// the next line published says how many were dropped). Lines are stamped with `clock` when
/// logged. Nothing logged on the thread itself is forwarded (that would feed itself): its own
/// failures go to stderr.
pub fn forward_logs(
    name: &str,
    namespace: &str,
    process: ipc_schema::msg::ProcessKind,
    source: ipc_schema::e2e::SourceId,
    clock: fn() -> u64,
) -> Result<LogForwarder, ForwardLogsError> {
    use ipc_schema::msg::LogLevel;
    use std::sync::atomic::Ordering;
    let logger = *LOGGER.get().ok_or(ForwardLogsError::NoLogger)?;
    let (tx, rx) = std::sync::mpsc::sync_channel::<LogEntry>(LOG_QUEUE_LINES);
    let (ready_tx, ready_rx) = std::sync::mpsc::channel::<Result<(), String>>();
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let (node, ns, stopping) = (format!("{name}-log"), namespace.to_string(), stop.clone());
    let thread = std::thread::Builder::new()
        .name(node.clone())
        .spawn(move || {
            ON_FORWARDER.with(|f| f.set(true));
            let opened = ipc_schema::transport::Ipc::open(&node, &ns)
                .and_then(|ipc| {
                    let p = ipc_schema::transport::log_lines(&ipc)?.publisher(source)?;
                    Ok((ipc, p))
                })
                .map_err(|e| e.to_string());
            let (_ipc, mut publisher) = match opened {
                Ok(v) => {
                    let _ = ready_tx.send(Ok(()));
                    v
                }
                Err(e) => {
                    let _ = ready_tx.send(Err(e));
                    return;
                }
            };
            let mut failed = 0u64;
            loop {
                let e = match rx.recv_timeout(std::time::Duration::from_millis(100)) {
                    Ok(e) => e,
                    Err(std::sync::mpsc::RecvTimeoutError::Timeout) => {
                        if stopping.load(Ordering::Relaxed) {
                            break;
                        }
                        continue;
                    }
                    Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => break,
                };
                let level = match e.level {
                    log::Level::Error => LogLevel::Error,
                    log::Level::Warn => LogLevel::Warn,
                    log::Level::Info => LogLevel::Info,
                    log::Level::Debug => LogLevel::Debug,
                    log::Level::Trace => LogLevel::Trace,
                };
                let dropped = logger.dropped.load(Ordering::Relaxed) + failed;
                let r = publisher.publish(e.time_ns, clock(), |m| {
                    m.fill(process, level, &e.target, &e.text, dropped)
                });
                if let Err(err) = r {
                    failed += 1;
                    eprintln!("log line not published on `log` (counted as dropped): {err}");
                }
            }
        })
        .map_err(|e| ForwardLogsError::Ipc(e.to_string()))?;
    match ready_rx.recv() {
        Ok(Ok(())) => {}
        Ok(Err(e)) => return Err(ForwardLogsError::Ipc(e)),
        Err(_) => return Err(ForwardLogsError::Ipc("the thread ended".into())),
    }
    logger
        .tee
        .set((tx, clock))
        .map_err(|_| ForwardLogsError::AlreadyForwarded)?;
    Ok(LogForwarder {
        stop,
        thread: Some(thread),
    })
}

#[cfg(test)]
mod tests {
    /// 20,000 occurrences in a second, then quiet (hand count: 5 logged per window of 1 s; the
    /// rest summed up once the window has passed).
    #[test]
    fn a_flood_costs_a_few_lines_and_is_counted_whole() {
        let mut b = super::LogBudget::per_second();
        let (mut logged, mut counted) = (0u64, 0u64);
        for k in 0..20_000u64 {
            let now = k * 50_000; // 20,000 in 1 s
            if b.allow(now) {
                logged += 1;
            }
            if let Some(n) = b.summary(now) {
                counted += n;
            }
        }
        // the flood fits in one window
        assert_eq!(logged, 5);
        assert_eq!(
            b.summary(999_950_000),
            None,
            "the window has not passed yet"
        );
        counted += b
            .summary(1_000_000_000)
            .expect("summed up after the window");
        assert_eq!(logged + counted, 20_000);
        assert_eq!(b.summary(5_000_000_000), None, "nothing left");
        // a new flood later is logged again from its start
        assert!(b.allow(9_000_000_000));
    }

    /// A flood over three windows, summed up by the caller only at the end: each window's
    /// count is kept (hand count: 1,000 a second for 3 s, 5 logged a window).
    #[test]
    fn windows_that_pass_between_summaries_are_all_counted() {
        let mut b = super::LogBudget::per_second();
        let logged = (0..3_000u64).filter(|k| b.allow(k * 1_000_000)).count();
        assert_eq!(logged, 15);
        assert_eq!(b.summary(u64::MAX), Some(3_000 - 15));
        assert_eq!(b.summary(u64::MAX), None);
    }

    #[test]
    fn occurrences_a_second_apart_are_all_logged() {
        let mut b = super::LogBudget::per_second();
        for k in 0..10u64 {
            assert!(b.allow(k * 1_000_000_000));
            assert_eq!(b.summary(k * 1_000_000_000 + 1), None);
        }
    }

    use super::*;
    use clap::Parser;

    #[derive(Parser, Debug)]
    struct Cli {
        #[command(flatten)]
        p: ProcessArgs,
    }

    #[test]
    fn defaults_and_flags() {
        let c = Cli::try_parse_from(["x"]).expect("defaults");
        assert_eq!(c.p.namespace, "exc");
        assert_eq!(c.p.can, "auto:vcan0");
        assert_eq!(c.p.machine.config, None);
        assert_eq!(c.p.log, None);
        let c = Cli::try_parse_from([
            "x",
            "--namespace",
            "t1",
            "--can",
            "shm:can9",
            "--config",
            "m.toml",
            "--log",
            "debug",
        ])
        .expect("flags");
        assert_eq!(c.p.namespace, "t1");
        assert_eq!(c.p.can, "shm:can9");
        assert_eq!(c.p.machine.config, Some(PathBuf::from("m.toml")));
        assert_eq!(c.p.log.as_deref(), Some("debug"));
    }

    /// A file that is not there is an error naming it, never the built-in machine instead.
    #[test]
    fn seconds_are_finite_in_range_and_refused_with_what_was_given() {
        assert_eq!(parse_seconds("2.5"), Ok(2.5));
        assert_eq!(parse_seconds("0"), Ok(0.0));
        for bad in ["nan", "inf", "-1", "1e20", "-0.001", "ten", ""] {
            let e = parse_seconds(bad).expect_err(bad);
            assert!(e.contains("seconds"), "{bad}: {e}");
        }
        assert!(parse_positive_seconds("0").is_err());
        assert_eq!(parse_positive_seconds("0.1"), Ok(0.1));
        assert_eq!(deadline_ns(5, 1.0), 1_000_000_005);
        assert_eq!(deadline_ns(u64::MAX - 1, MAX_SECONDS), u64::MAX);
    }

    #[test]
    fn a_missing_machine_file_is_an_error() {
        let a = MachineArgs {
            config: Some(PathBuf::from("/nonexistent/machine.toml")),
        };
        let e = a.load("test").expect_err("missing file");
        assert!(e.to_string().contains("/nonexistent/machine.toml"), "{e}");
        let builtin = MachineArgs::default().load("test").expect("built in");
        assert_eq!(builtin, MachineConfig::thesis_default().expect("built in"));
    }
}

/// Tells the supervisor that the process is ready (its subscriptions are open), by the
/// `sd_notify` protocol: `READY=1` and a `STATUS=` line as one datagram to the Unix socket in
/// `NOTIFY_SOCKET` (a path, or `@name` in the abstract namespace). systemd (`Type=notify`) and
/// the launcher (`ready_timeout_s`) both wait for it before starting what comes after. Without
/// `NOTIFY_SOCKET` it does nothing (`Ok(false)`).
pub fn notify_ready(status: &str) -> std::io::Result<bool> {
    ipc_schema::transport::sd_notify(&format!("READY=1\nSTATUS={status}\n"))
}

#[cfg(test)]
mod notify_tests {
    /// The datagram arrives as systemd expects it (one test: it sets the process's
    /// environment).
    #[test]
    fn ready_reaches_the_socket_named_in_the_environment() {
        let dir = std::env::temp_dir().join(format!("notify-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        let path = dir.join("n.sock");
        let _ = std::fs::remove_file(&path);
        let rx = std::os::unix::net::UnixDatagram::bind(&path).expect("bind");
        // (edition 2021: set_var is safe; no other test of this crate reads the environment)
        std::env::set_var("NOTIFY_SOCKET", &path);
        assert!(super::notify_ready("subscribed to 7 topics").expect("send"));
        let mut buf = [0u8; 256];
        let n = rx.recv(&mut buf).expect("recv");
        assert_eq!(
            std::str::from_utf8(&buf[..n]).expect("utf-8"),
            "READY=1\nSTATUS=subscribed to 7 topics\n"
        );
        std::env::remove_var("NOTIFY_SOCKET");
        assert!(!super::notify_ready("x").expect("no socket: nothing"));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
