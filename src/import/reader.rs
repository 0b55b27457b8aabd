//! Reading a lanelet2 map where lanelet2 cannot take xfer down: `read_map`
//! runs the reader (`lanelet2_map.py`, with `osm_repair.py` before it) in a
//! child process, `xfer lanelet2-read MAP` (`child_main`), and reads its
//! answer from the child's stdout. lanelet2's C++ crashes its process on
//! some maps (its routing graph on a lanelet without exactly one border on
//! each side, for one); such a crash is then the child's, and the parent
//! reports it as bad input naming the map, the stage lanelet2 was in and
//! the loader's messages, which the child writes to its stderr before each
//! stage.
use std::ffi::CString;
use std::path::Path;
use std::process::{Command, Stdio};

use pyo3::prelude::*;

use super::ImportError;
use crate::sim::lane_map::LaneMap;
use crate::sim::sumo::python;

/// The reader, run inside the child's embedded interpreter.
const READER: &str = include_str!("lanelet2_map.py");
/// What it runs on the OSM XML before lanelet2 reads it.
const REPAIR: &str = include_str!("osm_repair.py");

/// The child's exit code when the reader refused the map (its message on stdout).
const REFUSED: i32 = 2;
/// The child's exit code when Python itself failed (the error on stdout).
const PYTHON: i32 = 3;

/// Prefixes of the child's progress lines on stderr (`stderr_progress` in the reader).
const STAGE: &str = "xfer-lanelet2 stage: ";
const MESSAGE: &str = "xfer-lanelet2 message: ";

/// Reads `map` through lanelet2 in a child process (see the module docs);
/// `checked` false hands it to lanelet2 as it is (`--unchecked`).
pub fn read_map(map: &Path, checked: bool) -> Result<LaneMap, ImportError> {
    let exe = std::env::current_exe().map_err(|e| {
        ImportError::Python(format!(
            "cannot find xfer's own executable to run the map reader: {e}"
        ))
    })?;
    let mut cmd = Command::new(exe);
    cmd.arg("lanelet2-read").arg(map);
    if !checked {
        cmd.arg("--unchecked");
    }
    let out = cmd
        .stdin(Stdio::null())
        .output()
        .map_err(|e| ImportError::Python(format!("cannot start the map reader: {e}")))?;
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    let stderr = String::from_utf8_lossy(&out.stderr);
    let (mut stage, mut messages, mut other) = (None, Vec::new(), Vec::new());
    for line in stderr.lines() {
        if let Some(s) = line.strip_prefix(STAGE) {
            stage = Some(s.to_owned());
        } else if let Some(m) = line.strip_prefix(MESSAGE) {
            messages.push(m.to_owned());
        } else if !line.trim().is_empty() {
            other.push(line.to_owned());
        }
    }
    match out.status.code() {
        Some(0) => {
            let m: LaneMap =
                serde_json::from_str(&stdout).map_err(|e| ImportError::Schema(e.to_string()))?;
            if !m.errors.is_empty() {
                return Err(ImportError::BadMap(format!(
                    "{}: lanelet2 reported {} problem(s) loading it, so its geometry cannot be trusted:\n  - {}\n  (hint: a broken or hand-edited map; re-download it)",
                    map.display(),
                    m.errors.len(),
                    m.errors.iter().take(8).cloned().collect::<Vec<_>>().join("\n  - ")
                )));
            }
            Ok(m)
        }
        Some(REFUSED) => Err(ImportError::BadMap(stdout.trim_end().to_owned())),
        Some(PYTHON) => Err(ImportError::Python(stdout.trim_end().to_owned())),
        code => Err(ImportError::Crashed {
            map: map.to_owned(),
            how: match code {
                Some(c) => format!("exited with status {c}"),
                None => signal_name(&out.status),
            },
            stage: stage.unwrap_or_else(|| "starting".into()),
            said: messages
                .iter()
                .chain(
                    other
                        .iter()
                        .rev()
                        .take(5)
                        .collect::<Vec<_>>()
                        .into_iter()
                        .rev(),
                )
                .map(|m| format!("\n  - {m}"))
                .collect(),
        }),
    }
}

/// "crashed with signal 11 (SIGSEGV)", from a status that carries no exit code.
fn signal_name(status: &std::process::ExitStatus) -> String {
    use std::os::unix::process::ExitStatusExt;
    match status.signal() {
        Some(s) => {
            // SAFETY: strsignal returns a pointer to a static or thread-local string, read at once.
            let name = unsafe {
                let p = libc::strsignal(s);
                if p.is_null() {
                    String::new()
                } else {
                    std::ffi::CStr::from_ptr(p).to_string_lossy().into_owned()
                }
            };
            format!("crashed with signal {s} ({name})")
        }
        None => "ended without an exit status".into(),
    }
}

/// `xfer lanelet2-read MAP`: the reader in this process, its JSON (exit 0),
/// a refusal (exit 2) or Python's error (exit 3) on stdout, its progress on
/// stderr. Only `read_map` runs it.
pub fn child_main(map: &Path, checked: bool) -> i32 {
    let result = Python::attach(|py| -> Result<String, (i32, String)> {
        let failed = |e: PyErr| {
            if e.is_instance_of::<pyo3::exceptions::PyValueError>(py) {
                (REFUSED, e.value(py).to_string())
            } else {
                (PYTHON, e.to_string())
            }
        };
        python::import(py, "lanelet2").map_err(|e| (PYTHON, e.to_string()))?;
        let repair = CString::new(REPAIR).expect("no NUL in the repair module");
        // Registered in sys.modules under this name, where the reader imports it.
        PyModule::from_code(py, &repair, c"osm_repair.py", c"xfer_osm_repair").map_err(failed)?;
        let code = CString::new(READER).expect("no NUL in the reader");
        let module = PyModule::from_code(py, &code, c"lanelet2_map.py", c"xfer_lanelet2_map")
            .map_err(failed)?;
        let progress = module.getattr("stderr_progress").map_err(failed)?;
        module
            .getattr("load")
            .and_then(|f| f.call1((map.to_string_lossy().into_owned(), progress, checked)))
            .and_then(|out| out.extract::<String>())
            .map_err(failed)
    });
    use std::io::Write;
    let mut stdout = std::io::stdout();
    match result {
        Ok(json) => {
            let _ = stdout.write_all(json.as_bytes());
            0
        }
        Err((code, message)) => {
            let _ = writeln!(stdout, "{message}");
            code
        }
    }
}
