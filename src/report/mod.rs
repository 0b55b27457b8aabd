//! Reporting: statistics now; figures, transfer metrics and HTML later.
pub mod stats;
