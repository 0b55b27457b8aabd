//! Execution: worker processes, their protocol and journals, the scheduler
//! that walks the job DAG in parallel, and the typed events it emits.
pub mod event;
pub mod journal;
pub mod protocol;
pub mod scheduler;
pub mod worker;

pub use event::{EvalResult, Exit, JobEvent};
pub use scheduler::{execute, JobGraph, Outcome, WorkItem};
