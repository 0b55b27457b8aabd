//! Planning: jobs with content-addressed ids, deduplication and prefix
//! reuse, and the petgraph DAG of what waits for what.
pub mod cost;
pub mod graph;
pub mod job;

pub use graph::{Entry, Evaluation, Needs, Plan, Run, Unit};
pub use job::{JobId, JobStatus, ModelRef};
