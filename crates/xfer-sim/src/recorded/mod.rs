//! Recorded intersections as an `Env`: the replay of recorded tracks
//! (`intersection`), and `xfer record`'s synthetic recordings made from a
//! SUMO run (`synthetic`). The recording format itself, which the spec's
//! validation reads too, is core vocabulary (`sim::recording`).
pub mod intersection;
pub mod synthetic;

pub use intersection::{RecordedError, RecordedIntersection};
