//! The environment contract every task implements (SUMO intersections and
//! recorded-track replay): actions, the `Step` at the boundary, the
//! ground-truth `Scene` that rule-based policies and the renderer read, and
//! `EnvError`, which carries each implementation's own error without the
//! contract naming any of them. Episode outcomes are core vocabulary
//! (`xfer_core::sim::outcome`).
use std::fmt;

use super::geometry::Vec2;
use super::observation::{Car, Grid};
use super::outcome::Outcome;

/// One decision: go now, or wait a number of steps.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Action {
    Go,
    Wait(u32),
}

impl Action {
    /// The five actions of the paper, in Q-network output order:
    /// go, wait 1, wait 2, wait 4, wait 8.
    pub const ALL: [Action; 5] = [
        Action::Go,
        Action::Wait(1),
        Action::Wait(2),
        Action::Wait(4),
        Action::Wait(8),
    ];

    /// The action at a Q-network output index.
    pub fn from_index(i: usize) -> Option<Action> {
        Action::ALL.get(i).copied()
    }

    /// This action's Q-network output index, if it is one of the five.
    pub fn index(self) -> Option<usize> {
        Action::ALL.iter().position(|a| *a == self)
    }
}

/// What one decision led to.
#[derive(Clone, Debug)]
pub struct Step {
    /// The observation at the next decision (after a terminal step: the last one seen).
    pub obs: Grid,
    /// Reward collected over the simulated steps of this decision.
    pub reward: f64,
    /// SUMO steps this decision took (a wait of k takes k, fewer at the cap).
    pub steps: u32,
    /// Set when the episode ended.
    pub outcome: Option<Outcome>,
}

/// Ground truth at the current decision, in the ego frame.
#[derive(Clone, Debug, Default)]
pub struct Scene {
    /// Traffic cars in range.
    pub cars: Vec<Car>,
    /// Steps elapsed in the episode.
    pub step: u32,
}

/// Where the ego's path first meets one traffic lane.
#[derive(Clone, Debug, PartialEq)]
pub struct Conflict {
    /// Index into `Layout::lanes`.
    pub lane: usize,
    /// The point on the lane's centre line, ego frame.
    pub point: Vec2,
    /// The lane's direction of travel there, ego frame (unit vector).
    pub direction: Vec2,
    /// Distance along the lane's centre line to that point, m.
    pub lane_distance: f64,
    /// Distance along the ego's path to that point, m.
    pub path_distance: f64,
    /// Seconds from *go* until the ego's front enters this lane, on its fixed
    /// acceleration profile.
    pub ego_enter_time: f64,
    /// Seconds from *go* until the ego's rear has cleared this lane.
    pub ego_clear_time: f64,
}

/// A traffic lane's centre line, ego frame.
#[derive(Clone, Debug, PartialEq)]
pub struct LaneShape {
    pub id: String,
    pub shape: Vec<Vec2>,
}

/// The fixed geometry of a task, ego frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Layout {
    /// The ego's path from the stop line onwards.
    pub ego_path: Vec<Vec2>,
    /// The traffic lanes (in-lane, junction, out-lane joined).
    pub lanes: Vec<LaneShape>,
    /// The ego's conflict points, ordered along its path.
    pub conflicts: Vec<Conflict>,
    /// Lane width, m.
    pub lane_width: f64,
    /// The junction outline.
    pub junction: Vec<Vec2>,
}

/// What went wrong inside an environment. Each implementation has its own
/// error type (`sumo::IntersectionError`, `recorded::RecordedError`); this
/// boxes it, so the contract names none of them, and the message and cause
/// chain stay the implementation's own.
#[derive(Debug)]
pub struct EnvError(Box<dyn std::error::Error + Send + Sync + 'static>);

impl EnvError {
    pub fn new(error: impl std::error::Error + Send + Sync + 'static) -> EnvError {
        EnvError(Box::new(error))
    }
}

impl fmt::Display for EnvError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        fmt::Display::fmt(&self.0, f)
    }
}

impl std::error::Error for EnvError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        self.0.source()
    }
}

/// `step` called after the episode ended: a caller's mistake under the
/// contract, the same for every implementation.
#[derive(Debug, thiserror::Error)]
#[error("step called on a finished episode\n  (hint: call reset first)")]
pub struct EpisodeOver;

impl From<EpisodeOver> for EnvError {
    fn from(e: EpisodeOver) -> EnvError {
        EnvError::new(e)
    }
}

/// An intersection task: episodes of decisions until an `Outcome`.
pub trait Env {
    /// Starts the episode whose traffic comes from `episode_seed`, and returns
    /// the first observation.
    fn reset(&mut self, episode_seed: u64) -> Result<Grid, EnvError>;
    /// Plays one decision.
    fn step(&mut self, action: Action) -> Result<Step, EnvError>;
    /// Ground truth at the current decision.
    fn scene(&self) -> &Scene;
    /// The task's fixed geometry.
    fn layout(&self) -> &Layout;
    /// Seconds from *go* to clearing the junction, once the episode succeeded.
    fn time_to_cross(&self) -> Option<f64>;
    /// Which independent stretch of traffic the current episode replays:
    /// episodes of one block may see the same cars, episodes of different
    /// blocks do not share a car's whole passage. `None` (the default):
    /// every episode's traffic is its own, as in the simulator.
    fn traffic_block(&self) -> Option<u64> {
        None
    }
}
