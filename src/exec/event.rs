//! What execution reports: typed events that the store and the progress
//! display consume. Nothing here knows about either.
use std::path::PathBuf;

use crate::plan::JobId;
use crate::rl::dqn::CurvePoint;

/// Outcome counts of a finished evaluation.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct EvalResult {
    pub episodes: u64,
    pub successes: u64,
    pub collisions: u64,
    pub timeouts: u64,
    pub success_low: f64,
    pub success_high: f64,
    pub mean_time_to_cross: Option<f64>,
}

/// Something that happened to a job.
#[derive(Clone, Debug)]
pub enum JobEvent {
    /// A worker took the job.
    Started { job: JobId, worker: usize, label: String },
    /// A training job advanced.
    Progress { job: JobId, iteration: u64, total: u64, recent_success: Option<f64> },
    /// A learning-curve point.
    Curve { job: JobId, point: CurvePoint },
    /// A checkpoint was written.
    Checkpoint { job: JobId, iteration: u64, path: PathBuf, sha256: String },
    /// An evaluation finished.
    Evaluated { job: JobId, result: EvalResult },
    /// The job completed.
    Finished { job: JobId, seconds: f64 },
    /// The job failed; `stderr` is the worker's.
    Failed { job: JobId, error: String, stderr: String },
    /// The job stopped on Ctrl-C after checkpointing.
    Interrupted { job: JobId },
}

impl JobEvent {
    pub fn job(&self) -> &JobId {
        match self {
            JobEvent::Started { job, .. }
            | JobEvent::Progress { job, .. }
            | JobEvent::Curve { job, .. }
            | JobEvent::Checkpoint { job, .. }
            | JobEvent::Evaluated { job, .. }
            | JobEvent::Finished { job, .. }
            | JobEvent::Failed { job, .. }
            | JobEvent::Interrupted { job } => job,
        }
    }
}
