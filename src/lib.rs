//! xfer: transfer experiments for reinforcement learning at unsignalled
//! intersections (Isele & Cosgun 2017), from YAML spec to SQLite results.
//!
//! This crate is the engine: the simulators (`sim`: the `Env` contract, SUMO
//! through pyo3 + libsumo, recorded-track replay; the `xfer_sim` crate,
//! crates/xfer-sim, re-exported), importing lanelet2 maps
//! (`import`, lanelet2 through pyo3), learning on tch (`rl`),
//! the worker (`worker`), the progress display of a sweep (`progress`) and
//! the top-level error (`error`). Everything that needs neither libtorch nor
//! Python — spec, plan, exec's scheduler and journals, store, report, one
//! `xfer run` without the worker (`sweep`), RNG, exit codes, overrides and
//! the shared value types — is
//! owned by the `xfer_core` crate (crates/xfer-core) and re-exported here
//! under the same names.
pub use xfer_core::{exec, exit, input, overrides, plan, report, rng, spec, stats, store, sweep};

/// The simulators, owned by the `xfer_sim` crate (crates/xfer-sim), which
/// needs Python but not libtorch.
pub use xfer_sim as sim;

pub mod error;
pub mod import;
pub mod progress;
pub mod rl;
pub mod worker;
