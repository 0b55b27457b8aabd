//! Makes the built binaries find libtorch, libpython and the Python packages
//! by themselves: rpaths for the two shared libraries. (The environment's
//! site-packages is baked in by crates/xfer-sim's build script.)
use std::process::Command;

fn python_says(python: &str, code: &str) -> String {
    let out = Command::new(python)
        .args(["-c", code])
        .output()
        .unwrap_or_else(|e| {
            panic!("cannot run {python}: {e} (run ./test.sh or ./xfer, which install .venv)")
        });
    assert!(
        out.status.success(),
        "{python} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout)
        .expect("utf-8")
        .trim()
        .to_owned()
}

fn main() {
    println!("cargo:rerun-if-env-changed=PYO3_PYTHON");
    println!("cargo:rerun-if-env-changed=DEP_TCH_LIBTORCH_LIB");
    let python = std::env::var("PYO3_PYTHON").unwrap_or_else(|_| "python3".into());
    let libdir = python_says(
        &python,
        "import sysconfig; print(sysconfig.get_config_var('LIBDIR'))",
    );
    println!("cargo:rustc-link-arg=-Wl,-rpath,{libdir}");
    // `xfer` calls nothing of libtorch (it hands those commands to
    // `xfer-engine`, src/main.rs), but tch's C++ wrapper is linked into it
    // all the same, and its inline vtables, exported so that libtorch could
    // interpose them, would keep it and libtorch alive. Hidden, they are
    // dropped with the rest of the unused code, and so is libtorch.
    println!("cargo:rustc-link-arg-bin=xfer=-Wl,--exclude-libs,ALL");
    if let Ok(torch_lib) = std::env::var("DEP_TCH_LIBTORCH_LIB") {
        println!("cargo:rustc-link-arg=-Wl,-rpath,{torch_lib}");
    }
}
