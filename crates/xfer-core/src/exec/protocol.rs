//! The worker protocol: the orchestrator writes one `WorkerJob` as JSON to
//! `checkpoints/<job id>/job.json` and runs `xfer worker` on that file. The
//! worker writes what the job produces to the journal next to it (see
//! `journal`), and on stdout only says how far it got: one `WorkerMessage`
//! JSON object per line, for liveness and progress. It exits 0 (done),
//! 130 (stopped by SIGINT or SIGTERM after a checkpoint) or anything else
//! (failed, reason on stderr and in the journal). A serving worker
//! (`xfer worker --serve DIR`, one per slot of a local sweep) reads job ids
//! on stdin instead and says `Done` after each job that exited 0; it ends
//! with the exit code of any job that did not. Because the job file and
//! the journal are all there is, anyone can run a job (`xfer worker FILE`)
//! and the next `xfer run` picks up what it wrote.
use std::collections::BTreeSet;
use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

use serde::{Deserialize, Serialize};

use crate::rl::config::DqnConfig;
use crate::sim::{SimParams, Task};

/// Exit code of a worker that stopped on SIGINT or SIGTERM after checkpointing.
pub const EXIT_INTERRUPTED: i32 = crate::exit::INTERRUPTED;

/// The job file's name inside a job's folder.
pub const JOB_FILE: &str = "job.json";

/// The line a serving worker (`xfer worker --serve`) writes on stderr after
/// each job that succeeded, before it says `Done`: what it printed before
/// this line belongs to that job.
pub const JOB_END: &str = "--- xfer worker: end of job ---";

/// One training run, as `xfer train` asks for it and as a sweep's job file
/// (`WorkerJob::Train`) holds it.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TrainRequest {
    pub task: Task,
    /// Tasks the learning curve is evaluated on, in order (empty: the
    /// training task). Other than the training task, only recordings.
    pub curve_on: Vec<Task>,
    pub sim: SimParams,
    #[serde(rename = "dqn")]
    pub config: DqnConfig,
    pub seed: u64,
    /// The budget, in iterations.
    pub iterations: u64,
    /// The run's folder: checkpoints `iter-NNNNNNNNN.ckpt` and `curve.csv`.
    pub out: PathBuf,
    /// Initialise the weights from this checkpoint (fine-tuning).
    pub init: Option<PathBuf>,
    /// Write a checkpoint every this many iterations (and at the end).
    pub checkpoint_every: u64,
    /// Further iterations to checkpoint at (other jobs use those models).
    #[serde(rename = "needed")]
    pub extra_checkpoints: BTreeSet<u64>,
    /// When set (e.g. by SIGINT), checkpoint at the current iteration and
    /// stop. The process's own, never in a job file.
    #[serde(skip)]
    pub stop: Option<Arc<AtomicBool>>,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum WorkerJob {
    Train(TrainRequest),
    Evaluate {
        checkpoint: PathBuf,
        task: Task,
        sim: SimParams,
        episodes: u64,
        seed: u64,
    },
    /// A baseline policy played on the episodes an evaluation plays.
    Baseline {
        policy: crate::sim::Baseline,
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
    Progress {
        iteration: u64,
        total: u64,
        recent_success: Option<f64>,
    },
    /// The journal now holds `len` bytes, all synced to disk.
    Journal { len: u64 },
    /// A serving worker finished its job (exit code 0) and waits for the next.
    Done,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::SumoTask;

    #[test]
    fn a_train_job_file_keeps_its_fields_and_never_holds_the_stop_flag() {
        let req = TrainRequest {
            task: Task::Sumo(SumoTask::Left),
            curve_on: Vec::new(),
            sim: SimParams::default(),
            config: DqnConfig::default(),
            seed: 2,
            iterations: 100,
            out: PathBuf::from("checkpoints/abc"),
            init: None,
            checkpoint_every: 50,
            extra_checkpoints: [30].into(),
            stop: Some(Arc::new(AtomicBool::new(true))),
        };
        let text = serde_json::to_string(&WorkerJob::Train(req)).unwrap();
        assert!(text.starts_with(r#"{"kind":"train","task":"#), "{text}");
        assert!(
            text.contains(r#""dqn":{"#)
                && text.contains(r#""needed":[30]"#)
                && !text.contains("stop"),
            "{text}"
        );
        let WorkerJob::Train(back) = serde_json::from_str(&text).unwrap() else {
            panic!("not a train job")
        };
        assert_eq!(
            (back.seed, back.iterations, back.extra_checkpoints.len()),
            (2, 100, 1)
        );
        assert!(back.stop.is_none());
    }
}
