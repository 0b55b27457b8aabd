//! The SUMO simulator: the five intersection tasks as an `Env`, the
//! networks generated for them, the traffic process, and the libsumo
//! bindings through pyo3 with the embedded CPython. Everything in xfer that
//! needs Python is in this folder.
pub mod intersection;
pub mod libsumo;
pub mod network;
pub mod python;
pub mod traffic;

pub use intersection::{Intersection, IntersectionError};
