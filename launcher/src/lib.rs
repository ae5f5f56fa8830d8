//! # launcher — starts, supervises and stops the stack's processes
//!
//! A product part: on the machine's controller it starts safety-core, perception and mapping
//! from a launch file ([`launch_file`]; the stack's own is `launcher/launch/default.toml`),
//! gives every process the same namespace, CAN bus and machine file, forwards their logs with
//! a `[name]` prefix, restarts them by policy and stops the whole stack when a critical process
//! fails for good ([`supervisor`]). hil's runner uses it to start the stack under test exactly
//! as the controller would.
//!
//! Why a crate of its own: it runs on the controller, while hil (the simulator, scenarios and
//! verdicts) must never be linked into a machine process; the launcher depends on neither. It
//! reads the `heartbeat` topic ([`heartbeats`]) to tell a hung process from a live one.
//!
//! This crate must never: leave a child running when it returns (stop, duration, critical
//! failure or an error while starting: every child gets SIGTERM, then SIGKILL after the grace
//! time) or when it dies (every child is started with the parent-death signal SIGTERM), let a
//! watched process run on hung (its heartbeat silent past its `heartbeat_timeout_s`), start a
//! process without the machine file it was given, or restart a process beyond its
//! `max_restarts` silently (the report counts every start, exit and hang).

pub mod heartbeats;
pub mod launch_file;
pub mod supervisor;

pub use launch_file::{LaunchError, LaunchFile, ProcessSpec, RestartPolicy, DEFAULT_LAUNCH};
pub use supervisor::{
    launch, launch_watched, InjectedSignal, Injection, LaunchEnd, LaunchOptions, LaunchReport,
    Liveness, NoLiveness, ProcessReport,
};
