//! Process exit codes, in one place: what `xfer` and `xfer worker` exit with
//! and what the orchestrator and the Slurm wrapper read back.

/// Done.
pub const OK: i32 = 0;
/// A failure while running (simulation, training, store, report).
pub const FAILED: i32 = 1;
/// Bad input: a spec, task, recording, setting, checkpoint or SQL that
/// cannot be used. Nothing was changed.
pub const BAD_INPUT: i32 = 2;
/// Another `xfer run` holds the database.
pub const BUSY: i32 = 4;
/// Stopped by SIGINT or SIGTERM (a worker after checkpointing), or
/// detached from cluster jobs that keep running.
pub const INTERRUPTED: i32 = 130;
