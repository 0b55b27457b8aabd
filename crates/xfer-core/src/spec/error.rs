//! A spec's problems: each one with its file, line and column, a message
//! and a hint, and all of them together as the one error a spec load returns.
use std::fmt;
use std::path::PathBuf;

use crate::input::spans::Location;

/// One problem in a spec file.
#[derive(Clone, Debug, PartialEq)]
pub struct SpecError {
    pub file: PathBuf,
    pub at: Location,
    pub message: String,
    pub hint: Option<String>,
}

impl fmt::Display for SpecError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{}:{}:{}: {}",
            self.file.display(),
            self.at.line,
            self.at.col,
            self.message
        )?;
        if let Some(h) = &self.hint {
            write!(f, "\n    (hint: {h})")?;
        }
        Ok(())
    }
}

/// At most this many problems of one spec are printed; the count says how many there are.
pub const MAX_SHOWN: usize = 50;

/// All problems of a spec file, in file order.
#[derive(Debug, thiserror::Error)]
pub struct SpecErrors(pub Vec<SpecError>);

impl fmt::Display for SpecErrors {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let n = self.0.len();
        write!(
            f,
            "invalid spec: {n} problem{}",
            if n == 1 { "" } else { "s" }
        )?;
        for e in self.0.iter().take(MAX_SHOWN) {
            write!(f, "\n  {e}")?;
        }
        if n > MAX_SHOWN {
            write!(
                f,
                "\n  … and {} more problems (fix these first)",
                n - MAX_SHOWN
            )?;
        }
        Ok(())
    }
}
