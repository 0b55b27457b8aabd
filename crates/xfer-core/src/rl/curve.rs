//! A learning-curve point: one greedy evaluation during training, the same
//! value as trained (`xfer::rl::dqn`), kept in a checkpoint, journaled and
//! stored (`curve_points`).
use serde::{Deserialize, Serialize};

/// A greedy evaluation after `iteration` iterations, on the task named `task`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CurvePoint {
    pub task: String,
    pub iteration: u64,
    pub episodes: u64,
    pub successes: u64,
    pub collisions: u64,
    pub timeouts: u64,
    /// Mean seconds to cross over the successes (none without a success).
    pub mean_time_to_cross: Option<f64>,
}
