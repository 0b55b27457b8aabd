//! `xfer sql` never writes: every statement SQLite does not judge read-only,
//! attaching databases and setting pragmas are refused with exit 2, and the
//! database file is left byte for byte as it was. Also: a closed stdout ends
//! `xfer` quietly. Real binary, real SQLite file.
use crate::common;
use std::path::Path;
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

/// The binary in `dir` under a 1 GiB address space.
fn limited(dir: &Path) -> Command {
    let mut c = common::xfer(dir);
    common::limit_memory(&mut c, 1 << 30);
    c
}

/// The folder's files with a hash of each, leaving out SQLite's own shared-memory and WAL files
/// (a reader opens them).
fn snapshot(dir: &Path) -> Vec<(String, u64)> {
    use std::hash::{Hash, Hasher};
    let mut files: Vec<(String, u64)> = std::fs::read_dir(dir)
        .unwrap()
        .flatten()
        .filter(|e| e.path().is_file())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| !n.ends_with("-shm") && !n.ends_with("-wal"))
        .map(|n| {
            let mut h = std::collections::hash_map::DefaultHasher::new();
            std::fs::read(dir.join(&n)).unwrap().hash(&mut h);
            (n, h.finish())
        })
        .collect();
    files.sort();
    files
}

fn timed_sql(dir: &Path, q: &str) -> (Output, Duration) {
    let t = Instant::now();
    let out = limited(dir)
        .args(["sql", q, "--db", "x.sqlite"])
        .output()
        .unwrap();
    (out, t.elapsed())
}

/// Statements that would write somewhere, each with what the refusal says.
const WRITES: [(&str, &str); 18] = [
    ("VACUUM INTO 'copy.sqlite'", "would write"),
    ("vacuum", "would write"),
    ("ATTACH 'other.sqlite' AS other", "attaches"),
    ("ATTACH DATABASE ':memory:' AS m", "attaches"),
    ("DETACH other", "attaches"),
    ("PRAGMA journal_mode = DELETE", "pragma"),
    ("PRAGMA user_version = 7", "pragma"),
    ("PRAGMA wal_checkpoint(TRUNCATE)", "pragma"),
    ("INSERT INTO sweeps (spec_file, spec_sha256, started_at, status) VALUES ('a', 'b', 'c', 'done')", "would write"),
    ("UPDATE jobs SET status = 'done'", "would write"),
    ("DELETE FROM checkpoints", "would write"),
    ("DROP VIEW direct_copy", "would write"),
    ("CREATE TABLE t (x)", "would write"),
    ("CREATE TEMP VIEW v AS SELECT 1", "would write"),
    ("ALTER TABLE jobs ADD COLUMN y", "would write"),
    ("REINDEX", "would write"),
    ("SELECT 1; DELETE FROM jobs", "DELETE FROM jobs"),
    ("SELECT * FROM jobs;\n  -- a comment\n  DROP TABLE curve_points;", "DROP TABLE curve_points"),
];

#[test]
fn statements_that_would_write_are_refused_and_nothing_changes() {
    let dir = tempfile::tempdir().unwrap();
    drop(xfer::store::Store::open_writer(&dir.path().join("x.sqlite").into()).unwrap());
    std::fs::remove_file(dir.path().join("x.sqlite.lock")).unwrap();
    assert!(timed_sql(dir.path(), "SELECT COUNT(*) FROM jobs")
        .0
        .status
        .success());
    let before = snapshot(dir.path());
    for (q, why) in WRITES {
        let (out, took) = timed_sql(dir.path(), q);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{q}: {err}");
        assert!(!err.contains("panicked"), "{q}: {err}");
        assert!(
            err.contains("read-only statements only") && err.contains(why),
            "{q}: {err}"
        );
        assert!(took < Duration::from_secs(10), "{q} took {took:?}");
        assert_eq!(snapshot(dir.path()), before, "{q} changed the folder");
    }
}

#[test]
fn reading_statements_and_reading_pragmas_run() {
    let dir = tempfile::tempdir().unwrap();
    drop(xfer::store::Store::open_writer(&dir.path().join("x.sqlite").into()).unwrap());
    for q in [
        "SELECT COUNT(*) AS n FROM jobs",
        "PRAGMA table_info(jobs)",
        "PRAGMA integrity_check",
        "PRAGMA user_version",
        "WITH x AS (SELECT 1 AS a) SELECT a FROM x",
        "EXPLAIN SELECT * FROM jobs",
    ] {
        let (out, _) = timed_sql(dir.path(), q);
        assert!(
            out.status.success(),
            "{q}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    let (bad, _) = timed_sql(dir.path(), "SELEC 1");
    assert_eq!(bad.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&bad.stderr).contains("invalid SQL: near \"SELEC\": syntax error")
    );
}

#[test]
fn a_closed_stdout_ends_quietly() {
    // Regression: `xfer plan … | head` panicked on the broken pipe.
    let dir = tempfile::tempdir().unwrap();
    std::fs::copy(
        common::root().join("experiments/full.yaml"),
        dir.path().join("full.yaml"),
    )
    .unwrap();
    std::fs::create_dir(dir.path().join("recordings")).ok();
    let spec = std::fs::read_to_string(dir.path().join("full.yaml"))
        .unwrap()
        .replace(
            "../recordings",
            &format!("{}/recordings", common::root().display()),
        );
    std::fs::write(dir.path().join("full.yaml"), spec).unwrap();
    let mut child = limited(dir.path())
        .args(["plan", "full.yaml", "--db", "none.sqlite"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take()); // the reader goes away at once
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.is_empty(), "{err}");
    use std::os::unix::process::ExitStatusExt;
    assert!(
        out.status.success() || out.status.signal() == Some(libc::SIGPIPE),
        "{:?}",
        out.status
    );
}
