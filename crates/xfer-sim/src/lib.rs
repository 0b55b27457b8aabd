//! Simulation. Here: the `Env` contract, the observation grid, the vehicles
//! and the ego's driving profile, the policies (TTC baseline), playing
//! episodes, pictures, and opening a task. The simulators have a room each:
//! `sumo/` (the five SUMO tasks through pyo3 + libsumo) and `recorded/`
//! (replay of recorded tracks, synthetic recordings). The vocabulary — task
//! names, parameters, outcomes, geometry and the recording format — is owned
//! by `xfer_core::sim` and re-exported here.
//!
//! This crate needs Python (libsumo through pyo3) but not libtorch: the
//! engine (`xfer`) re-exports it as `xfer::sim`, and the Gymnasium package
//! (`python/`) is built on it alone.
pub use xfer_core::sim::{coverage, geometry, lane_map, outcome, params, recording, task};
use xfer_core::{rng, stats};

pub mod env;
pub mod observation;
pub mod open;
pub mod policy;
pub mod recorded;
pub mod render;
pub mod rollout;
pub mod sumo;
pub mod vehicle;

pub use env::{Action, Env, EnvError, Step};
pub use open::{open, open_recorded, SimError};
pub use sumo::Intersection;
pub use xfer_core::sim::{Outcome, SimParams, SumoTask, Task};
