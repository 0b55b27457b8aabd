//! The embedded CPython: where the project's Python packages live, and
//! starting the interpreter with them on `sys.path` and `SUMO_HOME` set.
use std::path::PathBuf;

use pyo3::prelude::*;

/// The Python environment's site-packages: `XFER_SITE_PACKAGES` at run time
/// if set, else the one the binary was built against (crates/xfer-sim's
/// build script; empty where no Python was found at build time).
pub fn site_packages() -> PathBuf {
    std::env::var_os("XFER_SITE_PACKAGES")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(option_env!("XFER_SITE_PACKAGES").unwrap_or_default()))
}

/// Imports a module from the project's environment, initialising the
/// interpreter on first use.
pub fn import<'py>(py: Python<'py>, module: &str) -> PyResult<Bound<'py, PyModule>> {
    static PREPARED: std::sync::OnceLock<()> = std::sync::OnceLock::new();
    if PREPARED.get().is_none() {
        let site = site_packages();
        let sys = py.import("sys")?;
        let path = sys.getattr("path")?;
        let site_str = site.to_string_lossy().into_owned();
        if !path.contains(&site_str)? {
            path.call_method1("insert", (0, &site_str))?;
        }
        let environ = py.import("os")?.getattr("environ")?;
        if !environ.contains("SUMO_HOME")? {
            environ.set_item(
                "SUMO_HOME",
                site.join("sumo").to_string_lossy().into_owned(),
            )?;
        }
        let _ = PREPARED.set(());
    }
    py.import(module)
}
