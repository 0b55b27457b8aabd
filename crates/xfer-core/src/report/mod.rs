//! Reporting: the database sorted into the paper's experiment, transfer
//! metrics, the findings decided over seeds (paired differences, 95% t
//! intervals; Wilson intervals for rates are `crate::stats`), the figures, the real-data
//! section, and the HTML/Markdown report, decided per combination of the
//! setting axes' values where a database has axes. It only reads the store.
pub mod cells;
pub mod doc;
pub mod experiment;
pub mod figures;
pub mod findings;
pub mod glance;
pub mod metrics;
pub mod page;
pub mod rliable;
pub mod sim_to_real;
pub mod verdict;
