//! The YAML experiment format: parsing with serde_yaml, validation that
//! collects every problem with `file:line:col` and a hint, and the
//! validated `Spec` the rest of xfer sees: `validate` (reading a spec file
//! and the walk over its YAML, top to bottom), `checker` (a problem at its
//! place and the checks of one value), `sections` (each section and stage),
//! `executor` (the executor section), `cross` (checks across stages),
//! `error` (a problem with its place), `refs` (references, filters and what
//! `for_each` expands to), `hint` (did-you-mean), `model` (the Spec).
mod axes;
mod checker;
mod cross;
pub mod error;
mod executor;
pub mod hint;
pub mod model;
pub mod refs;
mod sections;
pub mod validate;

pub use model::Spec;
pub use validate::{load, SpecError, SpecErrors};
