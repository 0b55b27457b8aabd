//! The one top-level error: what failed, its cause chain, and the exit code.
use std::error::Error as _;

use crate::import::ImportError;
use crate::overrides::OverrideError;
use crate::report::page::ReportError;
use crate::rl::config::ConfigError;
use crate::rl::train::TrainError;
use crate::sim::params::ParamsError;
use crate::spec::SpecErrors;
use crate::store::StoreError;
use crate::sweep::SweepError;

impl From<SweepError> for Error {
    /// Spec problems read as bad input, whatever step found them.
    fn from(e: SweepError) -> Error {
        match e {
            SweepError::Spec(s) => Error::Spec(s),
            other => Error::Sweep(other),
        }
    }
}
use crate::sim::task::TaskError;
use crate::sim::{EnvError, SimError};

/// Everything a command can fail with.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error("failed to read the task")]
    Task(#[from] TaskError),
    #[error("failed to set up the simulation")]
    Params(#[from] ParamsError),
    #[error("failed to simulate")]
    Sim(#[from] SimError),
    #[error("failed to read the DQN settings")]
    Settings(#[from] OverrideError),
    #[error("failed to read the DQN settings")]
    Config(#[from] ConfigError),
    #[error("failed to train or load a checkpoint")]
    Train(#[from] TrainError),
    #[error("failed to read the experiment spec")]
    Spec(#[from] SpecErrors),
    #[error("failed to run the sweep")]
    Sweep(#[source] SweepError),
    #[error("failed to use the results database")]
    Store(#[from] StoreError),
    #[error("failed to write the report")]
    Report(#[from] ReportError),
    #[error("failed to write {path}")]
    Write {
        path: std::path::PathBuf,
        source: std::io::Error,
    },
    #[error("failed to import the map")]
    Import(#[from] ImportError),
    #[error("failed to read the command line")]
    Usage(#[from] UsageError),
}

/// Options that cannot be used with the rest of the command line.
#[derive(Debug, thiserror::Error)]
pub enum UsageError {
    #[error("--render-tracks draws a recording's tracks, and `{task}` is a SUMO task, which has none\n  (hint: give a recording's intersection .yaml file as the task, or leave --render-tracks out)")]
    TracksOfSumoTask { task: String },
}

impl From<EnvError> for Error {
    /// An environment's failure while playing is a simulation failure.
    fn from(e: EnvError) -> Error {
        Error::Sim(SimError::Env(e))
    }
}

impl Error {
    /// Process exit code: 2 for bad input — a spec, task, recording, option,
    /// setting or checkpoint that cannot be used (a missing, unreadable,
    /// non-regular, oversized, truncated, corrupt, unknown-format or
    /// inconsistent checkpoint included) —, 4 when another run holds the
    /// database, 130 when interrupted, 1 for a failure while running.
    pub fn exit_code(&self) -> i32 {
        use crate::exit::{BAD_INPUT, BUSY, FAILED, INTERRUPTED};
        match self {
            Error::Task(_)
            | Error::Params(_)
            | Error::Settings(_)
            | Error::Config(_)
            | Error::Usage(_) => BAD_INPUT,
            Error::Train(
                TrainError::Config(_)
                | TrainError::CurveTask { .. }
                | TrainError::Init { .. }
                | TrainError::Mismatch { .. },
            ) => BAD_INPUT,
            Error::Train(TrainError::Checkpoint(c)) if c.is_bad_input() => BAD_INPUT,
            Error::Train(TrainError::Sim(e)) if e.is_bad_input() => BAD_INPUT,
            Error::Train(_) => FAILED,
            Error::Spec(_) | Error::Sweep(SweepError::Spec(_)) => BAD_INPUT,
            Error::Sweep(SweepError::Store(StoreError::Busy { .. } | StoreError::Locked(_)))
            | Error::Store(StoreError::Busy { .. } | StoreError::Locked(_)) => BUSY,
            Error::Store(StoreError::NotReadOnly { .. } | StoreError::BadSql(_)) => BAD_INPUT,
            Error::Sweep(SweepError::Interrupted | SweepError::Detached(_)) => INTERRUPTED,
            Error::Sweep(
                SweepError::RelativeCheckpoints(_)
                | SweepError::CheckpointsElsewhere { .. }
                | SweepError::Seeds(_)
                | SweepError::TooLarge { .. },
            ) => BAD_INPUT,
            Error::Sweep(_) | Error::Store(_) | Error::Report(_) => FAILED,
            Error::Sim(e) if e.is_bad_input() => BAD_INPUT,
            Error::Import(e) if e.is_bad_input() => BAD_INPUT,
            Error::Import(_) => FAILED,
            Error::Sim(_) | Error::Write { .. } => FAILED,
        }
    }

    /// The message with its cause chain, one cause per line. A cause whose
    /// text its parent's message already shows (`"cannot read X: {source}"`)
    /// is not printed again.
    pub fn report(&self) -> String {
        let mut out = format!("error: {self}");
        let mut shown = self.to_string();
        let mut cause = self.source();
        while let Some(c) = cause {
            let text = c.to_string();
            if !shown.contains(&text) {
                out.push_str(&format!("\n  caused by: {}", text.replace('\n', "\n  ")));
            }
            shown = text;
            cause = c.source();
        }
        out
    }
}
