//! What execution reports: typed events that the store and the progress
//! display consume. Nothing here knows about either.
use super::journal::Batch;
pub use super::journal::EvalResult;
use crate::plan::JobId;

/// How a worker process ended.
#[derive(Clone, Debug, PartialEq)]
pub enum Exit {
    /// It exited 0 and its journal says the job finished.
    Done,
    /// It stopped on SIGINT or SIGTERM after checkpointing.
    Interrupted,
    /// Anything else, with what went wrong.
    Failed(String),
    /// It made no progress for `silent_s` seconds, at least its limit
    /// (`limit_s`), and was killed (see `stall`); `retried` when the
    /// scheduler runs it again at once.
    Stalled {
        silent_s: f64,
        limit_s: f64,
        retried: bool,
    },
}

impl Exit {
    /// What went wrong, in words, for an attempt that did not finish.
    pub fn error(&self) -> Option<String> {
        match self {
            Exit::Done | Exit::Interrupted => None,
            Exit::Failed(e) => Some(e.clone()),
            Exit::Stalled {
                silent_s,
                limit_s,
                retried,
            } => Some(super::stall::attempt_error(*silent_s, *limit_s, *retried)),
        }
    }
}

/// Whether an error (a worker's, or the store's) says a filesystem is full:
/// no space (ENOSPC), the user's quota (EDQUOT), or SQLite's "database or
/// disk is full". Retrying a job into a full filesystem only fails again, so
/// the scheduler stops starting jobs when it sees one.
pub fn disk_full(error: &str) -> bool {
    [
        "(os error 28)",
        "(os error 122)",
        "database or disk is full",
    ]
    .iter()
    .any(|m| error.contains(m))
}

/// Whether an error says a folder cannot be written at all: a read-only
/// filesystem (EROFS) or no permission (EACCES). Like a full filesystem, it
/// would fail every job after it, so the scheduler stops starting jobs.
pub fn unwritable(error: &str) -> bool {
    ["(os error 30)", "(os error 13)"]
        .iter()
        .any(|m| error.contains(m))
}

/// Something that happened to a job.
#[derive(Clone, Debug)]
pub enum JobEvent {
    /// A cluster submission: first with no id (about to be submitted, so a
    /// crash during `sbatch` leaves its name to look up), then with its id.
    Submitted {
        job: JobId,
        name: String,
        slurm_id: Option<u64>,
    },
    /// A worker took the job.
    Started {
        job: JobId,
        worker: usize,
        label: String,
    },
    /// A training job advanced (liveness; not stored as a result).
    Progress {
        job: JobId,
        iteration: u64,
        total: u64,
        recent_success: Option<f64>,
    },
    /// Complete lines read from the job's journal since the last batch: the
    /// job's results. The store applies a batch once, with its end offset.
    Journal { job: JobId, batch: Batch },
    /// The worker process ended; `stderr` is what it printed there.
    Exited {
        job: JobId,
        exit: Exit,
        seconds: f64,
        stderr: String,
    },
}

impl JobEvent {
    pub fn job(&self) -> &JobId {
        match self {
            JobEvent::Submitted { job, .. }
            | JobEvent::Started { job, .. }
            | JobEvent::Progress { job, .. }
            | JobEvent::Journal { job, .. }
            | JobEvent::Exited { job, .. } => job,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::disk_full;

    #[test]
    fn a_full_filesystem_is_told_from_other_failures() {
        let enospc = std::io::Error::from_raw_os_error(28);
        assert!(disk_full(&format!(
            "cannot write checkpoints/x/iter-20.ckpt.tmp: {enospc}"
        )));
        assert!(disk_full(&format!(
            "{}",
            std::io::Error::from_raw_os_error(122)
        )));
        assert!(disk_full(
            "error returned from database: (code: 13) database or disk is full"
        ));
        assert!(!disk_full(&format!(
            "cannot open x: {}",
            std::io::Error::from_raw_os_error(2)
        )));
        assert!(!disk_full("the worker was killed by signal 9"));
        let erofs = std::io::Error::from_raw_os_error(30);
        assert!(super::unwritable(&format!(
            "cannot write the job file in x: {erofs}"
        )));
        assert!(!super::unwritable(&format!(
            "{}",
            std::io::Error::from_raw_os_error(28)
        )));
    }
}
