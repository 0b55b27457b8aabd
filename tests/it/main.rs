//! The integration tests, one binary: each module tests one part of xfer
//! through its real components (SUMO, libtorch, SQLite, PostgreSQL, Slurm),
//! sharing `common`. One binary links libtorch once, and its tests share the
//! cores instead of waiting for each other binary by binary.
//! Run one part with `cargo test --release --test it -- run::`.
mod common;

mod axes;
mod backprop;
mod bad_input;
mod cli;
mod import;
mod inference;
mod numerics;
mod postgres;
mod recording;
mod resume;
mod rl;
mod rliable;
mod run;
mod sim;
mod slurm;
mod spec;
mod sql;
mod store;
