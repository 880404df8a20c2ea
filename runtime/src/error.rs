//! What the runtime returns when it fails: typed, so that a caller can tell a refused task
//! file from a process that would not start or a broken port; the CLI prints the whole chain.

use std::path::PathBuf;

use coi_protocol::payload::InstructionError;
use coi_protocol::{DeploymentError, PortError, WaitError};
use coi_world::PhrasingsError;

/// A task file that cannot run.
#[derive(Debug, thiserror::Error)]
pub enum TaskError {
    /// The file could not be read.
    #[error("reading {}", .0.display())]
    Read(PathBuf, #[source] std::io::Error),
    /// The file is not a task file's TOML.
    #[error("parsing {}", .0.display())]
    Parse(PathBuf, #[source] toml::de::Error),
    /// The file parsed, and its content was refused.
    #[error("checking {}", .0.display())]
    Check(PathBuf, #[source] Box<TaskError>),
    /// Neither instructions nor a random schedule.
    #[error("the task has no instructions (and no random_schedule)")]
    NoInstructions,
    /// The random schedule lists no event.
    #[error("the random schedule names no event")]
    NoEvent,
    /// The random schedule names an event without a train phrasing.
    #[error("random_schedule: event {0:?} has no train phrasing")]
    NoPhrasing(String),
    /// An instruction's text cannot be sent (empty, too long).
    #[error("instruction {index} ({text:?})")]
    Instruction {
        /// 1-based position in the task file.
        index: usize,
        /// The text refused.
        text: String,
        /// Why.
        #[source]
        source: InstructionError,
    },
    /// `producer = "python"` without a `plugin`, or a `plugin` for another producer.
    #[error(
        "imaginator: `plugin = \"module:Class\"` goes with `producer = \"python\"`, and only with it"
    )]
    Plugin,
    /// `imaginator.slowdown` below 1 (or not a number).
    #[error("imaginator.slowdown is {0}; it must be at least 1, and 1 for producer = \"python\"")]
    Slowdown(f64),
    /// `[cpus]` names a CPU this process may not run on, or pins a remote process.
    #[error("cpus.{process}: {detail}")]
    Cpus {
        /// The key (`env_bridge`, `policy`, `imaginator`).
        process: &'static str,
        /// What is wrong with it.
        detail: String,
    },
    /// `[nice]` sets a level out of range, or one for a remote process.
    #[error("nice.{process}: {detail}")]
    Nice {
        /// The key (`env_bridge`, `policy`, `imaginator`).
        process: &'static str,
        /// What is wrong with it.
        detail: String,
    },
    /// `imaginator.adaptive` for a producer without a frame imaginator, or out of range.
    #[error(
        "imaginator.adaptive needs producer = \"coi\", \"latent-diffusion\" or \"oracle\", not continuous, 0 < reach < 1 and stale ≥ 1"
    )]
    Adaptive,
    /// `imaginator.host` names a host the task file does not describe.
    #[error("imaginator.host names {0:?}, which is not in [hosts]")]
    UnknownHost(String),
    /// A host's name or its entry cannot be used.
    #[error(
        "host {0:?}: its name must be 1 to 16 characters of A-Z, a-z, 0-9 or '-', and it needs a launch command and an endpoint"
    )]
    Host(String),
    /// A fault names a process that does not exist.
    #[error("fault names unknown process {0:?}")]
    UnknownProcess(String),
    /// The built-in phrasings could not be read.
    #[error(transparent)]
    Phrasings(#[from] PhrasingsError),
    /// The defaults did not make a task (a bug of the defaults).
    #[error("the task file's defaults")]
    Defaults(#[source] serde_json::Error),
}

/// Why a run could not start or go on.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The task was refused.
    #[error(transparent)]
    Task(#[from] TaskError),
    /// A file or folder of the run could not be made, opened or written.
    #[error("{action} {}", path.display())]
    Io {
        /// What was being done ("creating", "writing", …).
        action: &'static str,
        /// On what.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// A Python process was asked for and no venv was found.
    #[error("{0}")]
    NoPython(String),
    /// Cleaning a remote host's deployment failed there.
    #[error("releasing deployment {0:?} on its host: `coi release` ended with {1}")]
    Remote(String, String),
    /// A process could not be started, or its exit could not be read.
    #[error("starting {}", .0.display())]
    Spawn(PathBuf, #[source] std::io::Error),
    /// A report or a process config could not be serialized.
    #[error(transparent)]
    Json(#[from] serde_json::Error),
    /// The deployment could not be made, registered or swept.
    #[error(transparent)]
    Deployment(#[from] DeploymentError),
    /// A port failed.
    #[error(transparent)]
    Port(#[from] PortError),
    /// The wake-up loop failed.
    #[error(transparent)]
    Wait(#[from] WaitError),
    /// A picture (strip, GIF) could not be written.
    #[error("writing {}", .0.display())]
    Picture(PathBuf, #[source] image::ImageError),
    /// The live view could not listen on its address.
    #[error("serving on {0}: {1}")]
    Serve(std::net::SocketAddr, String),
    /// An instruction of the schedule could not be published.
    #[error("instruction {0:?}")]
    Instruction(String, #[source] InstructionError),
}

impl RunError {
    /// An I/O failure `action` on `path`.
    pub fn io(
        action: &'static str,
        path: impl Into<PathBuf>,
    ) -> impl FnOnce(std::io::Error) -> Self {
        let path = path.into();
        move |source| Self::Io {
            action,
            path,
            source,
        }
    }
}
