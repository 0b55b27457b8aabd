//! Planning: jobs with content-addressed ids, deduplication and prefix
//! reuse, and the petgraph DAG of what waits for what.
pub mod graph;
pub mod job;

pub use graph::{Entry, Evaluation, Plan, Run, Unit};
pub use job::{JobId, ModelRef};
