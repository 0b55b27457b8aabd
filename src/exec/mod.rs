//! Execution: worker processes and their protocol, the scheduler that
//! drives them in parallel, and the typed events it emits.
pub mod event;
pub mod protocol;
pub mod scheduler;
pub mod worker;

pub use event::{EvalResult, JobEvent};
pub use scheduler::{execute, Outcome, WorkItem};
