//! What a job is expected to cost, in seconds of one worker: training
//! iterations and evaluation episodes at per-task rates, plus the worker's
//! start-up. The scheduler orders ready jobs by it and the sweep's bar draws
//! its ETA from it (scaled by the rates measured as the sweep goes), so only
//! the ratios between jobs need to be right, not the machine's speed.
//!
//! It also gives the longest expected gap between two of a job's progress
//! notifications, from which the default stall limit is derived (`exec::stall`).
use crate::sim::{SumoTask, Task};

use super::graph::{Plan, Unit};

/// Seconds to start a worker (CPython, libsumo, libtorch) and open its task.
pub const STARTUP_S: f64 = 0.6;

/// Seconds per training iteration: one ε-greedy episode and one gradient
/// step. Measured on a 2-core EPYC VM (2026-12-12, README "DQN and sweep
/// benchmarks": 157, 150, 103, 149, 70 iterations/s); a recording replays in
/// microseconds, so its iteration is the gradient step alone.
pub fn iteration_s(task: &Task) -> f64 {
    match task {
        Task::Sumo(SumoTask::Right) => 1.0 / 157.0,
        Task::Sumo(SumoTask::Left) => 1.0 / 150.0,
        Task::Sumo(SumoTask::Left2) => 1.0 / 103.0,
        Task::Sumo(SumoTask::Forward) => 1.0 / 149.0,
        Task::Sumo(SumoTask::Challenge) => 1.0 / 70.0,
        Task::Recorded(_) => 1.0 / 147.0,
    }
}

/// Seconds per greedy evaluation episode: the episode without the gradient
/// step (about 1.7 ms of each iteration's 6–14 ms), so a fraction of an iteration.
pub fn episode_s(task: &Task) -> f64 {
    match task {
        Task::Recorded(_) => 0.0005,
        sumo => (iteration_s(sumo) - 0.0045).max(0.001),
    }
}

/// Expected seconds of a unit of the plan, `done` iterations of it already made.
pub fn unit_s(plan: &Plan, unit: Unit, done: u64) -> f64 {
    match unit {
        Unit::Run(i) => {
            let r = &plan.runs[i];
            let left = r.iterations.saturating_sub(done);
            let curve_points = r.spec.dqn.evaluations_between(done, r.iterations);
            let curve_tasks: f64 = if r.spec.curve_on.is_empty() {
                episode_s(&r.spec.task)
            } else {
                r.spec.curve_on.iter().map(episode_s).sum()
            };
            STARTUP_S
                + left as f64 * iteration_s(&r.spec.task)
                + curve_points as f64 * r.spec.dqn.eval_episodes as f64 * curve_tasks
        }
        Unit::Eval(i) => {
            let e = &plan.evals[i];
            STARTUP_S + e.spec.episodes as f64 * episode_s(&e.spec.task)
        }
    }
}

/// A training worker reports progress at most this often (`xfer worker`).
pub const PROGRESS_EVERY_S: f64 = 0.2;

/// The longest expected gap, in seconds, between two progress notifications
/// of a unit: for a training run, start-up, one progress interval, one
/// iteration and one learning-curve evaluation (nothing is reported while
/// it evaluates); for an evaluation, the whole job, which reports only when
/// it is done.
pub fn progress_gap_s(plan: &Plan, unit: Unit) -> f64 {
    match unit {
        Unit::Run(i) => {
            let r = &plan.runs[i];
            let curve = if r.spec.dqn.evaluations_between(0, r.iterations) == 0 {
                0.0
            } else {
                let tasks: f64 = if r.spec.curve_on.is_empty() {
                    episode_s(&r.spec.task)
                } else {
                    r.spec.curve_on.iter().map(episode_s).sum()
                };
                r.spec.dqn.eval_episodes as f64 * tasks
            };
            STARTUP_S + PROGRESS_EVERY_S + iteration_s(&r.spec.task) + curve
        }
        Unit::Eval(_) => unit_s(plan, unit, 0),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::exec::stall::default_limit;
    use std::time::Duration;

    #[test]
    fn the_progress_gap_is_one_curve_evaluation_for_a_run_and_the_whole_job_for_an_evaluation() {
        let text = "stages:
  quiet:
    train: { task: right, iterations: 100, dqn: { eval_every: 0 } }
  curve:
    train: { task: challenge, iterations: 100, dqn: { eval_every: 50, eval_episodes: 1000 } }
  long:
    evaluate: { model: quiet, task: right, episodes: 100000 }
";
        let spec = crate::spec::validate::parse(text, std::path::Path::new("s.yaml")).unwrap();
        let plan = Plan::build(&spec);
        let run = |task: SumoTask| {
            (0..plan.runs.len())
                .find(|&i| plan.runs[i].spec.task == Task::Sumo(task))
                .map(Unit::Run)
                .unwrap()
        };
        let quiet = progress_gap_s(&plan, run(SumoTask::Right));
        assert!(
            (quiet - (STARTUP_S + PROGRESS_EVERY_S + 1.0 / 157.0)).abs() < 1e-12,
            "{quiet}"
        );
        let curve = progress_gap_s(&plan, run(SumoTask::Challenge));
        assert!(
            (curve - (STARTUP_S + PROGRESS_EVERY_S + 1.0 / 70.0 + 1000.0 * (1.0 / 70.0 - 0.0045)))
                .abs()
                < 1e-9,
            "{curve}"
        );
        let long = progress_gap_s(&plan, Unit::Eval(0));
        assert!(
            (long - unit_s(&plan, Unit::Eval(0), 0)).abs() < 1e-12 && long > 100.0,
            "{long}"
        );
        // The default limits: the floor for the runs, ten gaps for the long evaluation.
        assert_eq!(default_limit(quiet), Duration::from_secs(60));
        assert_eq!(
            default_limit(curve),
            Duration::from_secs_f64(10.0 * curve).max(Duration::from_secs(60))
        );
        assert!(
            default_limit(curve) > Duration::from_secs(60),
            "1000 curve episodes of challenge take ~10 s"
        );
        assert_eq!(default_limit(long), Duration::from_secs_f64(10.0 * long));
    }
}
