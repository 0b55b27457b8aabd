//! Execution: the scheduler that walks the job DAG in parallel on a backend
//! (local `xfer worker` processes or Slurm jobs), the worker protocol and
//! journals, the rule for stalled jobs, and the typed events it emits. The
//! worker itself, which trains and evaluates, is the engine's
//! (`xfer::worker`); this side only starts it, reads what it journals and
//! knows how it exits.
pub mod event;
pub mod journal;
pub mod protocol;
pub mod scheduler;
pub mod slurm;
pub mod stall;

pub use event::{EvalResult, Exit, JobEvent};
pub use scheduler::{execute, walk, Backend, JobGraph, Local, WalkResult, WorkItem};
pub use slurm::{OpenSubmission, Slurm, SlurmOptions};
pub use stall::StallRule;
