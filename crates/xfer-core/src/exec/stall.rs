//! Stalled jobs: a worker that has made no progress for too long (stopped
//! with SIGSTOP, or a simulation that never returns) is killed, its attempt
//! recorded as `stalled`, and the job retried from its last checkpoint, so
//! that a sweep never waits forever. Progress is anything the worker says:
//! a line on its stdout (training progress, at most every 200 ms, and every
//! journal append) or, on a cluster, growth of its journal or output file.
//!
//! The limit for a job is `executor.stall_timeout` when the spec (or
//! `xfer run --stall-timeout`) sets it, else derived from the cost model:
//! `max(STALL_FLOOR_S, STALL_FACTOR × the longest expected gap between two
//! of the job's progress notifications)` (`plan::cost::progress_gap_s`).
//! The floor keeps a slow or loaded machine from tripping it. A stalled job
//! is retried at once, at most `executor.stall_retries` times in one run;
//! after that it fails like a crashed job, and the next `xfer run` retries it.
use std::time::{Duration, Instant};

/// The default limit is this many times the expected gap between two progress notifications.
pub const STALL_FACTOR: f64 = 10.0;

/// The default limit is never below this many seconds.
pub const STALL_FLOOR_S: f64 = 60.0;

/// How many times a stalled job is retried in one run, unless the spec says otherwise.
pub const DEFAULT_RETRIES: u32 = 2;

/// The default limit for a job whose progress notifications are expected
/// at most `gap_s` seconds apart.
pub fn default_limit(gap_s: f64) -> Duration {
    let gap = if gap_s.is_finite() {
        gap_s.max(0.0)
    } else {
        0.0
    };
    Duration::from_secs_f64((STALL_FACTOR * gap).max(STALL_FLOOR_S))
}

/// How a job is watched: the time without progress after which it counts as
/// stalled, and how many times a stalled job is retried in one run.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StallRule {
    pub limit: Duration,
    pub retries: u32,
}

impl Default for StallRule {
    fn default() -> Self {
        StallRule {
            limit: default_limit(0.0),
            retries: DEFAULT_RETRIES,
        }
    }
}

/// The stall decision: how long the job has been silent, when that is at
/// least `limit` (`None`: it is not stalled).
pub fn stalled(last_progress: Instant, now: Instant, limit: Duration) -> Option<Duration> {
    let silent = now.saturating_duration_since(last_progress);
    (silent >= limit).then_some(silent)
}

/// A job's progress clock.
#[derive(Clone, Copy, Debug)]
pub struct Watch {
    pub last_progress: Instant,
    pub limit: Duration,
}

impl Watch {
    /// Starts the clock: the job has made no progress yet.
    pub fn start(limit: Duration, now: Instant) -> Watch {
        Watch {
            last_progress: now,
            limit,
        }
    }

    /// The job made progress at `now`.
    pub fn progress(&mut self, now: Instant) {
        self.last_progress = self.last_progress.max(now);
    }

    /// How long the job has been silent, once it counts as stalled.
    pub fn stalled(&self, now: Instant) -> Option<Duration> {
        stalled(self.last_progress, now, self.limit)
    }

    /// How long from `now` until the job would count as stalled.
    pub fn remaining(&self, now: Instant) -> Duration {
        (self.last_progress + self.limit).saturating_duration_since(now)
    }
}

/// Whole seconds, for messages.
fn secs(d: f64) -> u64 {
    d.max(0.0).round() as u64
}

/// What a stalled attempt's record says.
pub fn attempt_error(silent_s: f64, limit_s: f64, retried: bool) -> String {
    let what = if retried {
        "killed and retried"
    } else {
        "killed; no retries left"
    };
    format!(
        "no progress for {} s (limit {} s); {what}",
        secs(silent_s),
        secs(limit_s)
    )
}

/// Why a job that stalled `stalls` times is given up in this run, and what to do.
pub fn gave_up(silent_s: f64, limit_s: f64, stalls: u32) -> String {
    format!(
        "no progress for {} s (limit {} s); killed; it stalled {stalls} time(s) in this run, so it is not retried again\n    (hint: a simulation that hangs again and again is stuck: see the attempts' stderr with `xfer sql \"SELECT error, stderr FROM attempts WHERE status = 'stalled'\"`; if the job is only slow, raise `executor.stall_timeout` (seconds) or pass --stall-timeout; `xfer run` again retries it from its last checkpoint)",
        secs(silent_s),
        secs(limit_s)
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_job_is_stalled_once_it_has_been_silent_for_its_limit() {
        let t0 = Instant::now();
        let limit = Duration::from_secs(60);
        assert_eq!(stalled(t0, t0, limit), None);
        assert_eq!(stalled(t0, t0 + Duration::from_millis(59_999), limit), None);
        assert_eq!(
            stalled(t0, t0 + limit, limit),
            Some(limit),
            "the limit itself is a stall"
        );
        assert_eq!(
            stalled(t0, t0 + Duration::from_secs(61), limit),
            Some(Duration::from_secs(61))
        );
        // A clock read before the last progress is no stall.
        assert_eq!(stalled(t0 + Duration::from_secs(5), t0, limit), None);
    }

    #[test]
    fn progress_restarts_the_clock() {
        let t0 = Instant::now();
        let mut w = Watch::start(Duration::from_secs(3), t0);
        assert_eq!(
            w.remaining(t0 + Duration::from_secs(1)),
            Duration::from_secs(2)
        );
        w.progress(t0 + Duration::from_secs(2));
        assert_eq!(w.stalled(t0 + Duration::from_secs(4)), None);
        assert_eq!(
            w.remaining(t0 + Duration::from_secs(4)),
            Duration::from_secs(1)
        );
        assert_eq!(
            w.stalled(t0 + Duration::from_secs(5)),
            Some(Duration::from_secs(3))
        );
        assert_eq!(w.remaining(t0 + Duration::from_secs(9)), Duration::ZERO);
        // Progress reported out of order never moves the clock back.
        w.progress(t0);
        assert_eq!(w.last_progress, t0 + Duration::from_secs(2));
    }

    #[test]
    fn the_default_limit_is_ten_gaps_and_at_least_a_minute() {
        assert_eq!(
            default_limit(0.2),
            Duration::from_secs(60),
            "a training run reporting every 200 ms gets the floor"
        );
        assert_eq!(default_limit(6.0), Duration::from_secs(60));
        assert_eq!(default_limit(6.5), Duration::from_secs(65));
        assert_eq!(default_limit(120.0), Duration::from_secs(1200));
        assert_eq!(default_limit(f64::NAN), Duration::from_secs(60));
        assert_eq!(default_limit(-1.0), Duration::from_secs(60));
        assert_eq!(
            StallRule::default(),
            StallRule {
                limit: Duration::from_secs(60),
                retries: 2
            }
        );
    }

    #[test]
    fn the_messages_name_the_stall_and_what_to_do() {
        assert_eq!(
            attempt_error(60.4, 60.0, true),
            "no progress for 60 s (limit 60 s); killed and retried"
        );
        assert_eq!(
            attempt_error(3.0, 3.0, false),
            "no progress for 3 s (limit 3 s); killed; no retries left"
        );
        let m = gave_up(61.0, 60.0, 3);
        assert!(
            m.starts_with("no progress for 61 s (limit 60 s); killed; it stalled 3 time(s)"),
            "{m}"
        );
        assert!(
            m.contains("executor.stall_timeout")
                && m.contains("--stall-timeout")
                && m.contains("`xfer run` again"),
            "{m}"
        );
    }
}
