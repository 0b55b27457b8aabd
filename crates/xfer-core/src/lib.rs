//! xfer's core: everything that needs neither libtorch nor Python. The
//! experiment format (`spec`, on `input`), the planner (`plan`), execution
//! without the worker itself (`exec`: the DAG walk, local and Slurm
//! backends, the worker protocol, journals and events), the results store
//! (`store`), the report (`report`), rates with Wilson intervals (`stats`: the report's and
//! the rollouts'), the RNG (`rng`),
//! exit codes (`exit`), `KEY=VALUE` overrides (`overrides`), and the value
//! types the engine and the planner share (`sim`: tasks, parameters,
//! outcomes, geometry, the recording format; `rl`: the DQN settings,
//! learning-curve schedules, numeric signatures, checkpoint files), and
//! one `xfer run` end to end without the worker (`sweep`: reconcile the
//! store with the job folders, decide what is done and why the rest runs,
//! execute, record; `progress`: how a sweep shows its progress).
//!
//! Without the default feature `engine`, only the simulation's vocabulary
//! is compiled (`sim`, `rng`, `stats`, `overrides`, `input`, `exit`): what
//! the simulators and the Gymnasium package build on, without the store,
//! the planner, the sweep, the report and the progress bar or their
//! dependencies (sqlx, tokio, resvg, petgraph, rayon, indicatif).
//!
//! The engine — the simulators, learning, the worker and the CLI — is the
//! `xfer` crate on top of this one; nothing here depends on it.
#[cfg(feature = "engine")]
pub mod exec;
pub mod exit;
pub mod input;
pub mod overrides;
#[cfg(feature = "engine")]
pub mod plan;
#[cfg(feature = "engine")]
pub mod progress;
#[cfg(feature = "engine")]
pub mod report;
#[cfg(feature = "engine")]
pub mod rl;
pub mod rng;
pub mod sim;
#[cfg(feature = "engine")]
pub mod spec;
pub mod stats;
#[cfg(feature = "engine")]
pub mod store;
#[cfg(feature = "engine")]
pub mod sweep;
