//! Reporting: statistics (Wilson intervals, bootstrap), transfer metrics,
//! the figures, the sim-to-real section, and the HTML/Markdown report. It
//! only reads the store.
pub mod figures;
pub mod metrics;
pub mod page;
pub mod sim_to_real;
pub mod stats;
