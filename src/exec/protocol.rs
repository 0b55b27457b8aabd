//! The worker protocol: the orchestrator writes one `WorkerJob` as JSON to
//! `xfer worker`'s stdin; the worker answers with one `WorkerMessage` JSON
//! object per line on stdout and exits 0 (done), 130 (interrupted after a
//! checkpoint) or anything else (failed, reason on stderr).
use std::collections::BTreeSet;
use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use super::event::EvalResult;
use crate::rl::dqn::DqnConfig;
use crate::sim::{SimParams, Task};

/// Exit code of a worker that stopped on SIGINT after checkpointing.
pub const EXIT_INTERRUPTED: i32 = 130;

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum WorkerJob {
    Train {
        task: Task,
        /// Tasks the learning curve is evaluated on.
        curve_on: Vec<Task>,
        sim: SimParams,
        dqn: DqnConfig,
        seed: u64,
        iterations: u64,
        checkpoint_every: u64,
        /// Iterations whose checkpoints other jobs need.
        needed: BTreeSet<u64>,
        /// Checkpoint to initialise from.
        init: Option<PathBuf>,
        /// The run's checkpoint folder.
        out: PathBuf,
    },
    Evaluate {
        checkpoint: PathBuf,
        task: Task,
        sim: SimParams,
        episodes: u64,
        seed: u64,
    },
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum WorkerMessage {
    Progress { iteration: u64, total: u64, recent_success: Option<f64> },
    Curve { task: String, iteration: u64, episodes: u64, successes: u64, collisions: u64, timeouts: u64, mean_time_to_cross: Option<f64> },
    Checkpoint { iteration: u64, path: PathBuf, sha256: String },
    Evaluated(EvalResult),
}
