//! The simulation's vocabulary, shared by the spec, the planner and the
//! simulators: what a task is and how it is named (`task`), the simulation
//! parameters (`params`), how an episode ends (`outcome`), plane geometry
//! (`geometry`), the recording format (`recording`), which the spec's
//! validation reads, intersection files derived from lane maps
//! (`lane_map`), and how much of a recording's crossing traffic those
//! files' lanes see (`coverage`). The simulators themselves are the engine's
//! (`xfer::sim`).
pub mod baseline;
pub mod coverage;
pub mod geometry;
pub mod lane_map;
pub mod outcome;
pub mod params;
pub mod recording;
pub mod task;

/// The ego's length, m (the `ego` vType): the engine's vehicle model, the
/// recording checks and the map import share it.
pub const EGO_LENGTH: f64 = 5.0;
/// Half the ego's width, m (the `ego` vType).
pub const EGO_HALF_WIDTH: f64 = 0.9;

pub use baseline::Baseline;
pub use outcome::Outcome;
pub use params::SimParams;
pub use task::{SumoTask, Task};
