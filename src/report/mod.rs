//! Reporting: statistics (Wilson intervals, bootstrap) and transfer
//! metrics now; figures and the HTML report later.
pub mod metrics;
pub mod stats;
