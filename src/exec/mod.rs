//! Execution: worker processes, their protocol and journals, the scheduler
//! that walks the job DAG in parallel on a backend (local processes or
//! Slurm jobs), and the typed events it emits.
pub mod event;
pub mod journal;
pub mod protocol;
pub mod scheduler;
pub mod slurm;
pub mod worker;

pub use event::{EvalResult, Exit, JobEvent};
pub use scheduler::{execute, walk, Backend, JobGraph, Local, Outcome, WorkItem};
pub use slurm::{OpenSubmission, Slurm, SlurmOptions};
