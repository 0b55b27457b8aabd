//! The YAML experiment format: parsing with serde_yaml, validation that
//! collects every problem with `file:line:col` and a hint, and the
//! validated `Spec` the rest of xfer sees.
pub mod hint;
pub mod model;
pub mod validate;

pub use model::Spec;
pub use validate::{load, SpecError, SpecErrors};
