//! The YAML experiment format: parsing with serde_yaml, validation that
//! collects every problem with `file:line:col` and a hint, and the
//! validated `Spec` the rest of xfer sees: `validate` (the walk over the
//! YAML), `error` (a problem with its place), `refs` (references, filters
//! and what `for_each` expands to), `hint` (did-you-mean), `model` (the Spec).
pub mod error;
pub mod hint;
pub mod model;
pub mod refs;
pub mod validate;

pub use model::Spec;
pub use validate::{load, SpecError, SpecErrors};
