//! The worker protocol: the orchestrator writes one `WorkerJob` as JSON to
//! `checkpoints/<job id>/job.json` and runs `xfer worker` on that file. The
//! worker writes what the job produces to the journal next to it (see
//! `journal`), and on stdout only says how far it got: one `WorkerMessage`
//! JSON object per line, for liveness and progress. It exits 0 (done),
//! 130 (stopped by SIGINT or SIGTERM after a checkpoint) or anything else
//! (failed, reason on stderr and in the journal). Because the job file and
//! the journal are all there is, anyone can run a job (`xfer worker FILE`)
//! and the next `xfer run` picks up what it wrote.
use std::collections::BTreeSet;
use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use crate::rl::config::DqnConfig;
use crate::sim::{SimParams, Task};

/// Exit code of a worker that stopped on SIGINT or SIGTERM after checkpointing.
pub const EXIT_INTERRUPTED: i32 = crate::exit::INTERRUPTED;

/// The job file's name inside a job's folder.
pub const JOB_FILE: &str = "job.json";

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

/// A line on the worker's stdout.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum WorkerMessage {
    /// A training iteration finished (at most every 200 ms).
    Progress { iteration: u64, total: u64, recent_success: Option<f64> },
    /// The journal now holds `len` bytes, all synced to disk.
    Journal { len: u64 },
}
