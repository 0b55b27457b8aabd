//! Simulation: the `Env` contract, the five SUMO intersection tasks through
//! pyo3 + libsumo, recorded intersections (format, replay, synthetic
//! recording), the observation grid, the TTC baseline, and rendering.
pub mod env;
pub mod geometry;
pub mod intersection;
pub mod network;
pub mod observation;
pub mod params;
pub mod policy;
pub mod python;
pub mod record;
pub mod recording;
pub mod render;
pub mod replay;
pub mod rollout;
pub mod sumo;
pub mod task;
pub mod traffic;

pub use env::{Action, Env, Outcome, SimError, Step};
pub use intersection::Intersection;
pub use params::SimParams;
pub use task::{SumoTask, Task};
