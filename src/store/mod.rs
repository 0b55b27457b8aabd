//! The results store: schema and migrations (`migrations/`), the single
//! writer, the run lock and the read-only query path.
pub mod db;

pub use db::{JobState, RecordingRow, Store, StoreError, Table};
