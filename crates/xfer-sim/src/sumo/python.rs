//! The CPython that libsumo runs in: where the project's Python packages
//! live, and importing from them with them on `sys.path` and `SUMO_HOME`
//! set. In the `xfer` binary that is the embedded interpreter and the
//! environment it was built against; in the Gymnasium extension (`python/`)
//! it is the interpreter that imported the extension, and its environment.
use std::path::PathBuf;
use std::sync::OnceLock;

use pyo3::prelude::*;

/// Set by a Python extension module built on this crate (`python/`): the
/// site-packages of the running interpreter's own environment, where its
/// `eclipse-sumo` and `libsumo` are installed.
static HOST_SITE_PACKAGES: OnceLock<PathBuf> = OnceLock::new();

/// Inside a Python extension module: libsumo and SUMO's binaries come from
/// `site`, the environment of the interpreter that imported the module, not
/// from the one this crate was built against. Effective before the first
/// simulation starts; a second call with another path is ignored.
pub fn use_host_site_packages(site: PathBuf) {
    let _ = HOST_SITE_PACKAGES.set(site);
}

/// The Python environment's site-packages: in an extension module, the host
/// interpreter's (`use_host_site_packages`); else `XFER_SITE_PACKAGES` at run
/// time if set, else the one the binary was built against (crates/xfer-sim's
/// build script; empty where no Python was found at build time).
pub fn site_packages() -> PathBuf {
    if let Some(site) = HOST_SITE_PACKAGES.get() {
        return site.clone();
    }
    std::env::var_os("XFER_SITE_PACKAGES")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(option_env!("XFER_SITE_PACKAGES").unwrap_or_default()))
}

/// Imports a module from the project's environment, initialising the
/// interpreter on first use.
pub fn import<'py>(py: Python<'py>, module: &str) -> PyResult<Bound<'py, PyModule>> {
    static PREPARED: OnceLock<()> = OnceLock::new();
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

/// libsumo's compiled module alone, `libsumo._libsumo`, without running the
/// `libsumo` package's `__init__`: that imports traci, sumolib and numpy
/// (about 0.2 s of a process's start, more than most evaluation jobs
/// simulate), none of which xfer calls. The module is registered under its
/// own name, so a later `import libsumo` (a Gymnasium user's) gets this
/// same module. Errors raised by its functions are then `RuntimeError`s
/// instead of traci's classes, with the same messages.
pub fn import_libsumo(py: Python<'_>) -> PyResult<Bound<'_, PyModule>> {
    const NAME: &str = "libsumo._libsumo";
    // Puts the environment on `sys.path` and sets SUMO_HOME (the one thing
    // of the package's `__init__` libsumo needs).
    let sys = import(py, "sys")?;
    let modules = sys.getattr("modules")?;
    if let Ok(m) = modules
        .call_method1("get", (NAME,))?
        .cast_into::<PyModule>()
    {
        return Ok(m);
    }
    let util = py.import("importlib.util")?;
    let package = util.call_method1("find_spec", ("libsumo",))?;
    if package.is_none() {
        return Err(pyo3::exceptions::PyImportError::new_err(format!(
            "No module named 'libsumo' (looked in {} and on sys.path)",
            site_packages().display()
        )));
    }
    let locations = package.getattr("submodule_search_locations")?;
    let finder = py.import("importlib.machinery")?.getattr("PathFinder")?;
    let spec = finder.call_method1("find_spec", (NAME, locations))?;
    if spec.is_none() {
        return Err(pyo3::exceptions::PyImportError::new_err(
            "the libsumo package has no compiled module _libsumo",
        ));
    }
    let module = util.call_method1("module_from_spec", (&spec,))?;
    spec.getattr("loader")?
        .call_method1("exec_module", (&module,))?;
    modules.set_item(NAME, &module)?;
    Ok(module.cast_into::<PyModule>()?)
}
