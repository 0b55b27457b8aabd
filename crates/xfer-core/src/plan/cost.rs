//! What a job is expected to cost, in seconds of one worker: training
//! iterations and evaluation episodes at per-task rates, plus the worker's
//! start-up. The scheduler orders ready jobs by it and the sweep's bar draws
//! its ETA from it (scaled by the rates measured as the sweep goes), so only
//! the ratios between jobs need to be right, not the machine's speed.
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
            let curve_tasks: f64 = if r.spec.curve_on.is_empty() { episode_s(&r.spec.task) } else { r.spec.curve_on.iter().map(episode_s).sum() };
            STARTUP_S + left as f64 * iteration_s(&r.spec.task) + curve_points as f64 * r.spec.dqn.eval_episodes as f64 * curve_tasks
        }
        Unit::Eval(i) => {
            let e = &plan.evals[i];
            STARTUP_S + e.spec.episodes as f64 * episode_s(&e.spec.task)
        }
    }
}
