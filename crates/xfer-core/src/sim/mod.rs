//! The simulation's vocabulary, shared by the spec, the planner and the
//! simulators: what a task is and how it is named (`task`), the simulation
//! parameters (`params`), how an episode ends (`outcome`), plane geometry
//! (`geometry`) and the recording format (`recording`), which the spec's
//! validation reads. The simulators themselves are the engine's
//! (`xfer::sim`).
pub mod geometry;
pub mod outcome;
pub mod params;
pub mod recording;
pub mod task;

pub use outcome::Outcome;
pub use params::SimParams;
pub use task::{SumoTask, Task};
