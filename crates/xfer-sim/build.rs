//! Bakes in the Python environment's site-packages as `XFER_SITE_PACKAGES`,
//! where the embedded interpreter of the `xfer` binary finds libsumo and
//! SUMO's `netconvert` (`sumo::python`). The Python extension (`python/`)
//! does not use it: there the running interpreter's environment is the one.
use std::process::Command;

fn main() {
    println!("cargo:rerun-if-env-changed=PYO3_PYTHON");
    println!("cargo:rerun-if-env-changed=VIRTUAL_ENV");
    let python = std::env::var("PYO3_PYTHON").unwrap_or_else(|_| "python3".into());
    let out = Command::new(&python)
        .args([
            "-c",
            "import sysconfig; print(sysconfig.get_paths()['purelib'])",
        ])
        .output();
    // Without a Python to ask, nothing is baked in; `sumo::python` then says
    // so when the embedded interpreter first needs it.
    if let Ok(out) = out {
        if out.status.success() {
            let site = String::from_utf8_lossy(&out.stdout).trim().to_owned();
            println!("cargo:rustc-env=XFER_SITE_PACKAGES={site}");
        }
    }
}
