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
//! This crate must never: fall back to the built-in thesis machine without saying so in the log
//! (machine-model's `load_for_process` warns), read anything but the arguments and the
//! environment's `RUST_LOG` and `NOTIFY_SOCKET` ([`notify_ready`]), or be linked into safety-core's no_std library.

use machine_model::config::{ConfigError, MachineConfig};
use std::path::PathBuf;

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

    /// The machine for `process` (see [`MachineArgs::load`]).
    pub fn load_machine(&self, process: &str) -> Result<MachineConfig, ConfigError> {
        self.machine.load(process)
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
    let _ = b.try_init();
}

#[cfg(test)]
mod tests {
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
    let Some(target) = std::env::var_os("NOTIFY_SOCKET") else {
        return Ok(false);
    };
    let socket = std::os::unix::net::UnixDatagram::unbound()?;
    let message = format!("READY=1\nSTATUS={status}\n");
    let bytes = target.as_encoded_bytes();
    match bytes.strip_prefix(b"@") {
        Some(name) => {
            use std::os::linux::net::SocketAddrExt;
            let addr = std::os::unix::net::SocketAddr::from_abstract_name(name)?;
            socket.send_to_addr(message.as_bytes(), &addr)?;
        }
        None => {
            socket.send_to(message.as_bytes(), std::path::Path::new(&target))?;
        }
    }
    Ok(true)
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
