//! xfer: transfer experiments for reinforcement learning at unsignalled
//! intersections (Isele & Cosgun 2017), from YAML spec to SQLite results.
pub mod error;
pub mod exec;
pub mod exit;
pub mod overrides;
pub mod plan;
pub mod progress;
pub mod report;
pub mod rl;
pub mod rng;
pub mod sim;
pub mod spec;
pub mod store;
pub mod sweep;
