//! The launch file: which processes, with which arguments, restart policy and criticality
//! (`launch/default.toml` is the stack's, compiled in).

use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::Path;

/// The launch file.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LaunchFile {
    /// Seconds between SIGTERM and SIGKILL at shutdown.
    #[serde(default = "default_grace")]
    pub shutdown_grace_s: f64,
    /// The processes, started in this order.
    pub process: Vec<ProcessSpec>,
}

fn default_grace() -> f64 {
    3.0
}

/// When a process is restarted after it exits.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RestartPolicy {
    /// Never.
    Never,
    /// When it exits with a non-zero status or a signal.
    OnFailure,
    /// Whenever it exits before shutdown.
    Always,
}

/// One process of the stack.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProcessSpec {
    /// Log prefix and identifier.
    pub name: String,
    /// Executable: a path, or a name looked up beside the launcher and then on PATH.
    pub command: String,
    /// Arguments; `{namespace}`, `{can}` and `{config}` are substituted.
    #[serde(default)]
    pub args: Vec<String>,
    /// Extra environment.
    #[serde(default)]
    pub env: BTreeMap<String, String>,
    /// Restart policy.
    #[serde(default = "default_restart")]
    pub restart: RestartPolicy,
    /// Restarts allowed over the run.
    #[serde(default = "default_max_restarts")]
    pub max_restarts: u32,
    /// Delay before a restart, s.
    #[serde(default)]
    pub restart_delay_s: f64,
    /// Whether the stack stops when this process is gone for good.
    #[serde(default)]
    pub critical: bool,
    /// The run ends (the others are stopped) when this process exits successfully: the
    /// simulator, whose scenario is over.
    #[serde(default)]
    pub end_on_exit: bool,
    /// At launch, wait up to this long for the process to say it is ready (`READY=1` by the
    /// `sd_notify` protocol, to the socket the launcher names in its `NOTIFY_SOCKET`) before
    /// starting the next one, s: the recorder, so that it has subscribed before the others
    /// publish. Not at a restart (the others are running then).
    #[serde(default)]
    pub ready_timeout_s: Option<f64>,
    /// The process is hung when its heartbeat (the `heartbeat` topic, matched by pid) has been
    /// silent this long, s (its first beat may take [`STARTUP_GRACE_S`] at least): it is
    /// SIGKILLed, which counts as an exit for its restart policy and budget. None: not watched.
    #[serde(default)]
    pub heartbeat_timeout_s: Option<f64>,
}

/// The longest a watched process may take to beat for the first time after a start, s (or its
/// `heartbeat_timeout_s`, if longer): loading the machine file and opening its ports.
pub const STARTUP_GRACE_S: f64 = 10.0;

fn default_restart() -> RestartPolicy {
    RestartPolicy::OnFailure
}
fn default_max_restarts() -> u32 {
    3
}

/// Launcher errors.
#[derive(Debug, thiserror::Error)]
pub enum LaunchError {
    /// The launch file could not be read.
    #[error("cannot read launch file {path}: {source}")]
    Read {
        /// Path.
        path: String,
        /// OS error.
        source: std::io::Error,
    },
    /// The launch file does not parse or is inconsistent.
    #[error("launch file {path}: {message}")]
    Parse {
        /// Path.
        path: String,
        /// What is wrong.
        message: String,
    },
    /// A process could not be started.
    #[error("cannot start {name} ({command}): {source}; build the workspace first (`cargo build --release`) or give an absolute command")]
    Spawn {
        /// Process name.
        name: String,
        /// Resolved command.
        command: String,
        /// OS error.
        source: std::io::Error,
    },
}

impl LaunchFile {
    /// Parses and checks a launch file's text.
    pub fn parse(text: &str, origin: &str) -> Result<Self, LaunchError> {
        let f: Self = toml::from_str(text).map_err(|e| LaunchError::Parse {
            path: origin.into(),
            message: e.to_string(),
        })?;
        if f.process.is_empty() {
            return Err(LaunchError::Parse {
                path: origin.into(),
                message: "no [[process]] entries".into(),
            });
        }
        let mut names = std::collections::BTreeSet::new();
        for p in &f.process {
            if !names.insert(p.name.as_str()) {
                return Err(LaunchError::Parse {
                    path: origin.into(),
                    message: format!("process name {:?} is used twice", p.name),
                });
            }
            if !(p.restart_delay_s.is_finite() && p.restart_delay_s >= 0.0) {
                return Err(LaunchError::Parse {
                    path: origin.into(),
                    message: format!("{}: restart_delay_s must be >= 0", p.name),
                });
            }
            if let Some(t) = p.heartbeat_timeout_s {
                if !(t.is_finite() && (0.1..=600.0).contains(&t)) {
                    return Err(LaunchError::Parse {
                        path: origin.into(),
                        message: format!(
                            "{}: heartbeat_timeout_s must be a number of seconds in [0.1, 600], not {t}",
                            p.name
                        ),
                    });
                }
            }
            if let Some(t) = p.ready_timeout_s {
                if !(t.is_finite() && t > 0.0 && t <= 600.0) {
                    return Err(LaunchError::Parse {
                        path: origin.into(),
                        message: format!(
                            "{}: ready_timeout_s must be a number of seconds in (0, 600], not {t}",
                            p.name
                        ),
                    });
                }
            }
        }
        if !(f.shutdown_grace_s.is_finite() && f.shutdown_grace_s >= 0.0) {
            return Err(LaunchError::Parse {
                path: origin.into(),
                message: "shutdown_grace_s must be >= 0".into(),
            });
        }
        Ok(f)
    }

    /// Reads and checks a launch file.
    pub fn load(path: &Path) -> Result<Self, LaunchError> {
        let text = std::fs::read_to_string(path).map_err(|source| LaunchError::Read {
            path: path.display().to_string(),
            source,
        })?;
        Self::parse(&text, &path.display().to_string())
    }

    /// The built-in `launcher/launch/default.toml`.
    pub fn builtin_default() -> Result<Self, LaunchError> {
        Self::parse(DEFAULT_LAUNCH, "launcher/launch/default.toml (built in)")
    }
}

/// `launcher/launch/default.toml`, compiled in.
pub const DEFAULT_LAUNCH: &str = include_str!("../launch/default.toml");
