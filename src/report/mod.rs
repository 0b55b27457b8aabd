//! Reporting: statistics (Wilson intervals, bootstrap), transfer metrics,
//! the figures, and the HTML/Markdown report. It only reads the store.
pub mod figures;
pub mod metrics;
pub mod page;
pub mod stats;
