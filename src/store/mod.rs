//! The results store: schema and migrations (`migrations/`), the single
//! writer, the run lock and the read-only query path.
pub mod db;
pub mod results;

pub use db::{JobState, RecordingRow, Store, StoreError, Table};
pub use results::{CurveRow, EvaluationRow};
