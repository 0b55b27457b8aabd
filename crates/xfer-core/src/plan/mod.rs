//! Planning: jobs with content-addressed ids, deduplication and prefix
//! reuse, the petgraph DAG of what waits for what, and where a run's next
//! attempt resumes (`resume`).
pub mod cost;
pub mod graph;
pub mod job;
pub mod resume;

pub use graph::{Entry, Evaluation, Needs, Plan, Run, Unit};
pub use job::{JobId, JobStatus, ModelRef};
