//! The results store: one schema on SQLite (`migrations/`) or PostgreSQL
//! (`migrations_pg/`), the single writer, the run lock and the read-only
//! query path.
pub mod db;
mod error;
pub mod location;
mod postgres;
pub mod results;
mod sqlite;
pub mod views;

pub use db::{JobState, RecordingRow, StageProgress, Store, StoreError, Table};
pub use location::Location;
pub use results::{BaselineRow, CurveRow, EvaluationRow};
