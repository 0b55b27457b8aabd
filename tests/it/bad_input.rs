//! Bad input never crashes, hangs, eats memory or slips through (issue 12).
//!
//! A corpus of malformed and hostile specs, recordings and checkpoints, each
//! run through the real binary as a user would: `xfer run SPEC --db X` for
//! specs and recordings, `xfer eval CKPT right` and `xfer train … --init CKPT`
//! for checkpoints. Every case must exit 2 (bad input), print no panic,
//! write nothing (no database, no checkpoint, nothing new in its folder),
//! name the file and line of the problem with a message that says what is
//! wrong, and finish within seconds under an address-space limit
//! (`RLIMIT_AS`): 1 GiB, which SUMO cannot start in, so `xfer train --init`
//! must refuse a bad checkpoint before it opens a simulator; 1.5 GiB for the
//! runs that do start SUMO (libsumo and its embedded Python need about
//! 1.2 GiB of address space just to start).
use crate::common;
use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::time::{Duration, Instant};

use sha2::{Digest, Sha256};

/// The address-space limit of every case that does not start SUMO.
const LIMIT: u64 = 1 << 30;
/// The limit of the cases that start SUMO first (`xfer train`): it needs
/// about 1.2 GiB of address space by itself (measured: 1100 MiB fails, 1200 MiB works).
const LIMIT_SUMO: u64 = 1536 << 20;
/// A case must finish within this long (they take well under a second
/// each; the margin is for a loaded machine).
const DEADLINE: Duration = Duration::from_secs(30);

struct Run {
    code: Option<i32>,
    stderr: String,
    elapsed: Duration,
}

/// Runs the binary in `dir` under `limit` bytes of address space, killing it at `DEADLINE`.
fn limited(dir: &Path, args: &[&str], limit: u64) -> Run {
    limited_with(dir, args, limit, &[])
}

/// `limited` with environment variables set.
fn limited_with(dir: &Path, args: &[&str], limit: u64, envs: &[(&str, &str)]) -> Run {
    let err = dir.join(".stderr");
    let mut cmd = common::xfer(dir);
    cmd.args(args)
        .env_remove("XFER_MAX_SPEC_BYTES")
        .env_remove("XFER_MAX_RECORDING_BYTES")
        .env_remove("XFER_MAX_CHECKPOINT_BYTES")
        .envs(envs.iter().copied())
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(&err).unwrap());
    common::limit_memory(&mut cmd, limit);
    let start = Instant::now();
    let mut child = cmd.spawn().unwrap();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break Some(s);
        }
        if start.elapsed() > DEADLINE {
            let _ = child.kill();
            let _ = child.wait();
            break None;
        }
        std::thread::sleep(Duration::from_millis(10));
    };
    let elapsed = start.elapsed();
    let stderr = std::fs::read_to_string(&err).unwrap_or_default();
    std::fs::remove_file(&err).unwrap();
    Run {
        code: status.and_then(|s| s.code()),
        stderr,
        elapsed,
    }
}

/// Every file under `dir` with its size and content hash (regular files only).
fn listing(dir: &Path) -> BTreeMap<PathBuf, (u64, Vec<u8>)> {
    let mut out = BTreeMap::new();
    let mut todo = vec![dir.to_owned()];
    while let Some(d) = todo.pop() {
        for e in std::fs::read_dir(&d).unwrap().flatten() {
            let t = e.file_type().unwrap();
            let p = e.path();
            if t.is_dir() {
                out.insert(p.clone(), (0, Vec::new()));
                todo.push(p);
            } else if t.is_file() && p.file_name().is_some_and(|n| n != ".stderr") {
                let len = e.metadata().unwrap().len();
                // Sparse "huge" fixtures are not hashed.
                let hash = if len < (64 << 20) {
                    Sha256::digest(std::fs::read(&p).unwrap()).to_vec()
                } else {
                    Vec::new()
                };
                out.insert(p, (len, hash));
            } else {
                out.insert(p, (0, Vec::new()));
            }
        }
    }
    out
}

/// What one case must show.
struct Expect<'a> {
    /// `file:line:` that must start the reported problem (the file's name is enough).
    at: Option<(&'a str, usize)>,
    /// A fragment of the message on that line.
    says: &'a str,
    /// Fragments that must not appear anywhere.
    absent: &'a [&'a str],
}

/// Checks one run; returns what is wrong with it, if anything.
fn judge(
    name: &str,
    run: &Run,
    e: &Expect<'_>,
    before: &BTreeMap<PathBuf, (u64, Vec<u8>)>,
    after: &BTreeMap<PathBuf, (u64, Vec<u8>)>,
) -> Option<String> {
    let mut bad = Vec::new();
    if run.code != Some(2) {
        bad.push(format!("exit code {:?}, expected 2", run.code));
    }
    if run.stderr.contains("panicked") {
        bad.push("it panicked".into());
    }
    if run.elapsed > DEADLINE {
        bad.push(format!("it took {:?}", run.elapsed));
    }
    if before != after {
        let new: Vec<_> = after
            .keys()
            .filter(|k| before.get(*k) != after.get(*k))
            .collect();
        bad.push(format!("it wrote {new:?}"));
    }
    let located = |l: &str| match e.at {
        Some((file, line)) => l.contains(&format!("{file}:{line}:")),
        None => true,
    };
    if !run.stderr.lines().any(|l| located(l) && l.contains(e.says)) {
        bad.push(format!(
            "no line with {} and `{}`",
            e.at.map_or("(any place)".to_owned(), |(f, l)| format!("`{f}:{l}:`")),
            e.says
        ));
    }
    for a in e.absent {
        if run.stderr.contains(a) {
            bad.push(format!("it says `{a}`"));
        }
    }
    if run.stderr.len() > 20_000 {
        bad.push(format!("{} bytes of stderr", run.stderr.len()));
    }
    (!bad.is_empty()).then(|| {
        format!(
            "{name}: {}\n--- stderr ---\n{}",
            bad.join("; "),
            truncate(&run.stderr)
        )
    })
}

fn truncate(s: &str) -> &str {
    &s[..s.char_indices().nth(3000).map_or(s.len(), |(i, _)| i)]
}

fn report(kind: &str, failures: Vec<String>, times: &[(String, Duration)]) {
    let slowest = times.iter().max_by_key(|(_, t)| *t).unwrap();
    eprintln!(
        "{kind}: {} cases, slowest {} in {:?}",
        times.len(),
        slowest.0,
        slowest.1
    );
    assert!(
        failures.is_empty(),
        "{} of {} {kind} cases failed:\n\n{}",
        failures.len(),
        times.len(),
        failures.join("\n\n")
    );
}

// ---------------------------------------------------------------- recordings

/// A small valid intersection file (line by line, so cases can edit one line).
const INTERSECTION: &str = "tracks: rec.csv
synthetic: true
stop_line: { x: 0, y: -8, psi_rad: 1.5708 }
ego_path: [[0, -8], [0, 20]]
conflict_zone: [[-5, -5], [5, -5], [5, 5], [-5, 5]]
bounds: { x: [-100, 100], y: [-100, 100] }
turn_speed: 8
lanes:
  - [[-100, 1.6], [100, 1.6]]
labels: [[100, 3000]]
";

const HEADER: &str = "track_id,frame_id,timestamp_ms,agent_type,x,y,vx,vy,psi_rad,length,width";

/// 30 s of one car crossing, 100 ms frames: rows on lines 2..=301.
fn tracks() -> String {
    let mut s = format!("{HEADER}\n");
    for i in 1..=300 {
        s.push_str(&format!(
            "1,{i},{},car,{:.1},1.6,10,0,0,4.5,1.8\n",
            i * 100,
            -90.0 + i as f64 * 0.5
        ));
    }
    s
}

/// Replaces line `n` (1-based) of `text`.
fn with_line(text: &str, n: usize, new: &str) -> String {
    let mut lines: Vec<String> = text.lines().map(str::to_owned).collect();
    lines[n - 1] = new.to_owned();
    lines.join("\n") + "\n"
}

/// A spec that trains on the recording `rec` (its line 2 names the file).
fn spec_using(recording: &str) -> String {
    format!("recordings:\n  rec: {recording}\nseeds: [0]\nstages:\n  a:\n    train: {{ task: rec, iterations: 5 }}\n")
}

/// A recording case: its name, its files, where the problem is, what the message says.
type RecordingCase = (
    &'static str,
    Files,
    Option<(&'static str, usize)>,
    &'static str,
);

/// What a recording case puts in its folder.
enum Files {
    Yaml(String),
    Csv(String),
    Both(String, Vec<u8>),
    /// Intersection-file bytes that need not be UTF-8.
    RawYaml(Vec<u8>),
    /// `tracks:` names a special file, made in the case's folder.
    Special(fn(&Path) -> PathBuf),
}

#[test]
fn the_valid_fixtures_are_valid() {
    // The baseline every corpus case mutates: accepted, so each case tests its own mutation.
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("rec.yaml"), INTERSECTION).unwrap();
    std::fs::write(dir.path().join("rec.csv"), tracks()).unwrap();
    std::fs::write(dir.path().join("spec.yaml"), spec_using("rec.yaml")).unwrap();
    // A byte-order mark directly followed by a key is accepted.
    std::fs::write(
        dir.path().join("bom.yaml"),
        format!("\u{feff}{}", spec_using("rec.yaml")),
    )
    .unwrap();
    for f in ["spec.yaml", "bom.yaml"] {
        let r = limited(dir.path(), &["plan", f, "--db", "x.sqlite"], LIMIT);
        assert_eq!(r.code, Some(0), "{f}: {}", r.stderr);
    }
}

fn mkfifo(p: &Path) {
    let c = std::ffi::CString::new(p.as_os_str().as_encoded_bytes()).unwrap();
    assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o644) }, 0);
}

fn sparse(p: &Path, len: u64) {
    std::fs::File::create(p).unwrap().set_len(len).unwrap();
}

#[test]
fn bad_recordings_are_refused_with_their_line() {
    let base = tracks();
    let inter = INTERSECTION;
    let bad_utf8_csv = {
        let mut b = base.clone().into_bytes();
        let at = b
            .iter()
            .enumerate()
            .filter(|(_, c)| **c == b'\n')
            .nth(2)
            .unwrap()
            .0
            + 3; // line 4, byte column 3
        b[at] = 0xff;
        b
    };
    #[rustfmt::skip]
    let cases: Vec<RecordingCase> = vec![
        ("timestamp of 10^15 ms", Files::Csv(with_line(&base, 5, "1,4,1000000000000000,car,-88,1.6,10,0,0,4.5,1.8")), Some(("rec.csv", 5)), "after the latest timestamp allowed"),
        ("duration over a day", Files::Csv(format!("{base}2,1,100000000,car,0,50,0,0,0,4.5,1.8\n")), Some(("rec.csv", 302)), "over the limit of 86400 s"),
        ("ego path of 10^11 m", Files::Yaml(with_line(inter, 4, "ego_path: [[0, -8], [0, 100000000000]]")), Some(("rec.yaml", 4)), "not a finite coordinate within"),
        ("ego path of 50 km inside wide bounds", Files::Yaml(with_line(&with_line(inter, 4, "ego_path: [[0, -8], [0, 50000]]"), 6, "bounds: { x: [-60000, 60000], y: [-60000, 60000] }")), Some(("rec.yaml", 4)), "over the limit of 1000 m"),
        ("map bounds of 10^9 m", Files::Yaml(with_line(inter, 6, "bounds: { x: [-1e9, 1e9], y: [-100, 100] }")), Some(("rec.yaml", 6)), "within ±100000 m"),
        ("conflict zone of 2000 points", Files::Yaml(with_line(inter, 5, &format!("conflict_zone: [{}]", (0..2000).map(|i| format!("[{}, {}]", (i as f64 * 0.1).cos() * 5.0, (i as f64 * 0.1).sin() * 5.0)).collect::<Vec<_>>().join(", ")))), Some(("rec.yaml", 5)), "needs 3 to 1000"),
        ("100 lanes", Files::Yaml(with_line(inter, 9, &vec!["  - [[-100, 1.6], [100, 1.6]]"; 100].join("\n"))), Some(("rec.yaml", 73)), "over the limit of 64"),
        ("turn speed of 10^9 m/s", Files::Yaml(with_line(inter, 7, "turn_speed: 1e9")), Some(("rec.yaml", 7)), "at most 100 m/s"),
        ("label past the last timestamp", Files::Yaml(with_line(inter, 10, "labels: [[100, 1000000000000000]]")), Some(("rec.yaml", 10)), "after the latest timestamp allowed"),
        ("stop line heading of 1e300 rad", Files::Yaml(with_line(inter, 3, "stop_line: { x: 0, y: -8, psi_rad: 1e300 }")), Some(("rec.yaml", 3)), "psi_rad in radians"),
        ("ego path point not a number", Files::Yaml(with_line(inter, 4, "ego_path: [[0, -8], [0, .nan]]")), Some(("rec.yaml", 4)), "not a finite coordinate"),
        ("speed of 1e300 m/s", Files::Csv(with_line(&base, 7, "1,6,600,car,-87,1.6,1e300,0,0,4.5,1.8")), Some(("rec.csv", 7)), "over the limit of 100 m/s"),
        ("car 10^9 m long", Files::Csv(with_line(&base, 8, "1,7,700,car,-86.5,1.6,10,0,0,1e9,1.8")), Some(("rec.csv", 8)), "at most 50 m"),
        ("x not a number", Files::Csv(with_line(&base, 9, "1,8,800,car,NaN,1.6,10,0,0,4.5,1.8")), Some(("rec.csv", 9)), "is not a finite number"),
        ("car outside the map", Files::Csv(with_line(&base, 10, "1,9,900,car,-5000,1.6,10,0,0,4.5,1.8")), Some(("rec.csv", 10)), "outside the map bounds"),
        ("time going backwards", Files::Csv(with_line(&base, 11, "1,10,50,car,-85,1.6,10,0,0,4.5,1.8")), Some(("rec.csv", 11)), "time goes backwards"),
        ("a header of 1000 columns", Files::Csv(format!("{HEADER}{}\n1,1,100,car,0,1.6,10,0,0,4.5,1.8\n", ",extra".repeat(1000))), Some(("rec.csv", 1)), "over the limit of 256"),
        ("a missing column", Files::Csv(base.replace(",psi_rad", ",heading")), Some(("rec.csv", 1)), "missing column `psi_rad`"),
        ("too few fields", Files::Csv(with_line(&base, 12, "1,11,1100")), Some(("rec.csv", 12)), "fields where the header has 11"),
        ("negative frame id", Files::Csv(with_line(&base, 13, "1,-12,1200,car,-84,1.6,10,0,0,4.5,1.8")), Some(("rec.csv", 13)), "is not a whole number"),
        ("a track id of 65 bytes", Files::Csv(with_line(&base, 13, &format!("{},12,1200,car,-84,1.6,10,0,0,4.5,1.8", "x".repeat(65)))), Some(("rec.csv", 13)), "must be 1 to 64 bytes"),
        ("an empty tracks file", Files::Csv(String::new()), Some(("rec.csv", 1)), "the file is empty"),
        ("only a header", Files::Csv(format!("{HEADER}\n")), Some(("rec.csv", 1)), "no rows"),
        ("invalid UTF-8 in the tracks", Files::Both(inter.to_owned(), bad_utf8_csv), Some(("rec.csv", 4)), "not valid UTF-8: byte 0xff at byte column 3"),
        ("invalid UTF-8 in the intersection file", Files::RawYaml(inter.replacen("synthetic: true", "synthetic: tr\u{1}e", 1).replace('\u{1}', "\u{ff}").chars().map(|c| c as u32 as u8).collect()), Some(("rec.yaml", 2)), "not valid UTF-8: byte 0xff at byte column 14"),
        ("a recording shorter than one episode", Files::Csv(base.lines().take(51).collect::<Vec<_>>().join("\n") + "\n"), Some(("spec.yaml", 6)), "shorter than one episode"),
        ("an unknown key in the intersection file", Files::Yaml(format!("{inter}colour: red\n")), Some(("rec.yaml", 11)), "unknown field `colour`"),
        ("a missing tracks file", Files::Yaml(with_line(inter, 1, "tracks: nowhere.csv")), Some(("spec.yaml", 2)), "No such file"),
        ("tracks that are /dev/zero", Files::Special(|_| PathBuf::from("/dev/zero")), Some(("spec.yaml", 2)), "is a character device, not a regular file"),
        ("tracks that are a FIFO", Files::Special(|d| { let p = d.join("fifo.csv"); mkfifo(&p); p }), Some(("spec.yaml", 2)), "is a FIFO (named pipe), not a regular file"),
        ("tracks that are a directory", Files::Special(|d| { let p = d.join("dir.csv"); std::fs::create_dir(&p).unwrap(); p }), Some(("spec.yaml", 2)), "is a directory, not a regular file"),
        ("tracks of 300 MiB", Files::Special(|d| { let p = d.join("huge.csv"); sparse(&p, 300 << 20); p }), Some(("spec.yaml", 2)), "over the 268435456-byte limit for a recording"),
    ];
    let mut failures = Vec::new();
    let mut times = Vec::new();
    for (name, files, at, says) in cases {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        let (yaml, csv): (Vec<u8>, Vec<u8>) = match files {
            Files::Yaml(y) => (y.into_bytes(), base.clone().into_bytes()),
            Files::Csv(c) => (inter.as_bytes().to_vec(), c.into_bytes()),
            Files::Both(y, c) => (y.into_bytes(), c),
            Files::RawYaml(y) => (y, base.clone().into_bytes()),
            Files::Special(make) => (
                with_line(inter, 1, &format!("tracks: {}", make(d).display())).into_bytes(),
                Vec::new(),
            ),
        };
        std::fs::write(d.join("rec.yaml"), &yaml).unwrap();
        if !csv.is_empty() || name == "an empty tracks file" {
            std::fs::write(d.join("rec.csv"), &csv).unwrap();
        }
        std::fs::write(d.join("spec.yaml"), spec_using("rec.yaml")).unwrap();
        let before = listing(d);
        let run = limited(d, &["run", "spec.yaml", "--db", "db/x.sqlite"], LIMIT);
        let after = listing(d);
        let expect = Expect {
            at,
            says,
            absent: &["unknown task"],
        };
        failures.extend(judge(name, &run, &expect, &before, &after));
        times.push((name.to_owned(), run.elapsed));
    }
    // `xfer sim` reads an intersection file named on the command line the same way.
    for (name, path) in [
        ("sim on /dev/zero", "/dev/zero"),
        ("sim on a directory", "/tmp"),
    ] {
        let dir = tempfile::tempdir().unwrap();
        let before = listing(dir.path());
        let run = limited(dir.path(), &["sim", path, "--episodes", "1"], LIMIT);
        let after = listing(dir.path());
        failures.extend(judge(
            name,
            &run,
            &Expect {
                at: None,
                says: "not a regular file",
                absent: &[],
            },
            &before,
            &after,
        ));
        times.push((name.to_owned(), run.elapsed));
    }
    report("recording", failures, &times);
}

// ---------------------------------------------------------------- specs

/// A valid stage, to put next to a bad one.
const OK_STAGE: &str = "  ok:\n    train: { task: right, iterations: 5 }\n";

#[test]
fn bad_specs_are_refused_with_their_line() {
    let many_stages: String = (0..3000)
        .map(|i| format!("  s{i}:\n    train: {{ task: right, iterations: 5 }}\n"))
        .collect();
    let many_bad: String = (0..3000)
        .map(|i| format!("  s{i}:\n    train: {{ task: rihgt, iterations: 5 }}\n"))
        .collect();
    let deep = format!("stages: {}{}\n", "[".repeat(5000), "]".repeat(5000));
    let laughs = {
        let mut s = String::from("a0: &a0 [x, x, x, x, x, x, x, x, x, x]\n");
        for i in 1..12 {
            s.push_str(&format!(
                "a{i}: &a{i} [{}]\n",
                vec![format!("*a{}", i - 1); 10].join(", ")
            ));
        }
        s + "stages: *a11\n"
    };
    let mut bad_utf8 = b"seeds: [0]\nstages:\n  a:\n    train: { task: ri".to_vec();
    bad_utf8.extend([0xc3, 0x28]);
    bad_utf8.extend(b"ght, iterations: 5 }\n");
    #[rustfmt::skip]
    let cases: Vec<(&str, String, usize, &str)> = vec![
        // Wrong locations.
        ("byte-order mark then a bad key", "\u{feff}seeds: [0]\nstages:\n  a:\n    train: { task: right, iteratons: 5 }\n".to_owned(), 4, "unknown key `iteratons`"),
        ("duplicate top-level key", "seeds: [0]\nstages:\n".to_owned() + OK_STAGE + "seeds: [1]\n", 5, "duplicate key `seeds` at the top level, first given on line 1"),
        ("duplicate stage", format!("stages:\n{OK_STAGE}  b:\n    train: {{ task: left, iterations: 5 }}\n{OK_STAGE}"), 6, "duplicate key `ok` in `stages`, first given on line 2"),
        ("duplicate key in a flow mapping", "stages:\n  a:\n    train: { task: right, iterations: 5,\n             task: left }\n".into(), 4, "duplicate key `task` in `stages.a.train`, first given on line 3"),
        ("second document", format!("stages:\n{OK_STAGE}---\nstages: {{}}\n"), 4, "a second YAML document starts here"),
        ("second document after an end marker", format!("stages:\n{OK_STAGE}...\n---\nx: 1\n"), 5, "a second YAML document"),
        ("invalid UTF-8", String::new(), 4, "not valid UTF-8: byte 0xc3 at byte column 22"),
        ("YAML syntax error", "seeds: [0]\nstages:\n  a:\n    train: { task: right, iterations: 5\n".into(), 5, "not valid YAML"),
        ("tab indentation", "seeds: [0]\nstages:\n\ta: 1\n".into(), 3, "not valid YAML"),
        // Nothing to run.
        ("empty stages mapping", "seeds: [0]\nstages: {}\n".into(), 2, "`stages` is empty"),
        ("null stages", "seeds: [0]\nstages:\n".into(), 2, "`stages` is empty"),
        ("no stages", "seeds: [0]\n".into(), 1, "the spec has no `stages`"),
        ("an empty file", String::new(), 1, "the spec has no `stages`"),
        ("stages as a list", "stages: [a, b]\n".into(), 1, "`stages` must be a mapping"),
        ("empty for_each list", "stages:\n  a:\n    for_each: { task: [] }\n    train: { task: task, iterations: 5 }\n".into(), 3, "ranges over an empty list, so stage `a` has no jobs"),
        ("where never true (!=)", "stages:\n  a:\n    for_each: { x: [right], y: [right] }\n    where: x != y\n    train: { task: x, iterations: 5 }\n".into(), 4, "never true, so stage `a` has no jobs"),
        ("where never true (==)", "stages:\n  a:\n    for_each: { x: [right], y: [left] }\n    where: x == y\n    train: { task: x, iterations: 5 }\n".into(), 4, "never true"),
        ("for_each over tasks with no tasks", "stages:\n  a:\n    for_each: { task: tasks }\n    train: { task: task, iterations: 5 }\n".into(), 3, "the spec lists no tasks"),
        ("an empty stage", "stages:\n  a:\n".into(), 2, "stage `a` is empty"),
        ("a stage with neither job", "stages:\n  a: { for_each: { t: [right] } }\n".into(), 2, "neither train nor evaluate"),
        ("a stage with both jobs", format!("stages:\n{OK_STAGE}  a:\n    train: {{ task: right, iterations: 5 }}\n    evaluate: {{ model: ok, task: right }}\n"), 4, "has both train and evaluate"),
        // Wrong types and duplicates in lists.
        ("a number in for_each", "stages:\n  a:\n    for_each: { task: [1, right] }\n    train: { task: task, iterations: 5 }\n".into(), 3, "a task must be a name, found `1`"),
        ("a mapping in for_each", "stages:\n  a:\n    for_each:\n      task:\n        - right\n        - { x: 1 }\n    train: { task: task, iterations: 5 }\n".into(), 6, "a task must be a name"),
        ("a duplicate in for_each", "stages:\n  a:\n    for_each:\n      task:\n        - right\n        - right\n    train: { task: task, iterations: 5 }\n".into(), 6, "task `right` is listed twice in `task`, first on line 5"),
        ("a duplicate task", format!("tasks:\n  - right\n  - left\n  - right\nstages:\n{OK_STAGE}"), 4, "task `right` is listed twice in the task list, first on line 2"),
        ("a number in tasks", format!("tasks: [right, 3]\nstages:\n{OK_STAGE}"), 1, "a task must be a name, found `3`"),
        ("a duplicate seed", format!("seeds:\n  - 0\n  - 1\n  - 0\nstages:\n{OK_STAGE}"), 4, "seed 0 is listed twice, first on line 2"),
        ("an unknown executor", format!("executor:\n  kind: slurmm\nstages:\n{OK_STAGE}"), 2, "unknown executor `slurmm`"),
        ("a misspelt executor key", format!("executor:\n  kind: slurm\n  partiton: x\nstages:\n{OK_STAGE}"), 3, "unknown key `partiton`"),
        ("executor sbatch_args not a list", format!("executor:\n  sbatch_args: --qos=x\nstages:\n{OK_STAGE}"), 2, "must be a list of sbatch arguments"),
        ("a stall timeout of 0", format!("executor:\n  stall_timeout: 0\nstages:\n{OK_STAGE}"), 2, "`executor.stall_timeout` = 0: must be a positive number of seconds"),
        ("an infinite stall timeout", format!("executor: {{ kind: local, stall_timeout: .inf }}\nstages:\n{OK_STAGE}"), 1, "= inf: must be a finite number of seconds"),
        ("a stall timeout as text", format!("executor:\n  kind: slurm\n  stall_timeout: 5m\nstages:\n{OK_STAGE}"), 3, "must be a number of seconds, found 5m"),
        ("negative stall retries", format!("executor:\n  stall_retries: -1\nstages:\n{OK_STAGE}"), 2, "`executor.stall_retries` must be a whole number"),
        ("a negative seed", format!("seeds: [-1]\nstages:\n{OK_STAGE}"), 1, "must be a whole number"),
        ("an infinite seed", format!("seeds: [.inf]\nstages:\n{OK_STAGE}"), 1, "must be a whole number"),
        ("no seeds", format!("seeds: []\nstages:\n{OK_STAGE}"), 1, "non-empty list"),
        ("a task that is a number", "stages:\n  a:\n    train: { task: 5, iterations: 5 }\n".into(), 3, "must be a task name"),
        // Checkpoints that are never written.
        ("init at iteration 0", format!("stages:\n{OK_STAGE}  b:\n    train: {{ task: left, iterations: 5, init: \"ok@0\" }}\n"), 5, "`ok` has no checkpoint at iteration 0"),
        ("init between checkpoints", "stages:\n  a:\n    train: { task: right, iterations: 10, checkpoint_every: 5 }\n  b:\n    train: { task: left, iterations: 5, init: \"a@7\" }\n".into(), 5, "`a` has no checkpoint at iteration 7"),
        ("init past the end", format!("stages:\n{OK_STAGE}  b:\n    train: {{ task: left, iterations: 5, init: \"ok@6\" }}\n"), 5, "no checkpoint at iteration 6"),
        ("evaluate a model at iteration 0", format!("stages:\n{OK_STAGE}  b:\n    evaluate: {{ model: \"ok@0\", task: left }}\n"), 5, "no checkpoint at iteration 0"),
        ("checkpoint_every above iterations", "stages:\n  a:\n    train:\n      task: right\n      iterations: 100\n      checkpoint_every: 500\n".into(), 6, "checkpoint_every` = 500 is above `iterations` = 100"),
        ("checkpoint_every 0", "stages:\n  a:\n    train: { task: right, iterations: 5, checkpoint_every: 0 }\n".into(), 3, "out of range"),
        // Counts of zero and absurd sizes.
        ("evaluation episodes 0", format!("stages:\n{OK_STAGE}  b:\n    evaluate: {{ model: ok, task: left, episodes: 0 }}\n"), 5, "out of range"),
        ("a baseline policy misspelt", format!("stages:\n{OK_STAGE}  b:\n    evaluate: {{ policy: tcc, task: left }}\n"), 5, "no baseline policy named `tcc`"),
        ("a model and a baseline policy in one stage", format!("stages:\n{OK_STAGE}  b:\n    evaluate: {{ model: ok, policy: go, task: left }}\n"), 5, "names both a model and a policy"),
        ("default evaluation episodes 0", format!("defaults:\n  evaluate: {{ episodes: 0 }}\nstages:\n{OK_STAGE}"), 2, "out of range"),
        ("curve episodes 0", "stages:\n  a:\n    train:\n      task: right\n      iterations: 5\n      dqn: { eval_every: 5, eval_episodes: 0 }\n".into(), 6, "eval_episodes` = 0: must be at least 1 when eval_every is set"),
        ("default curve episodes 0", format!("defaults:\n  dqn:\n    eval_every: 100\n    eval_episodes: 0\nstages:\n{OK_STAGE}"), 4, "must be at least 1 when eval_every is set"),
        // Learning-curve points (eval_at), each located at its item.
        ("eval_at unsorted", "defaults:\n  dqn:\n    eval_at:\n      - 0\n      - 300\n      - 100\nstages:\n  a:\n    train: { task: right, iterations: 1000 }\n".into(), 6, "iteration 100 comes after 300: evaluation points must be in increasing order"),
        ("eval_at duplicate", "defaults:\n  dqn:\n    eval_at:\n      - 0\n      - 100\n      - 100\nstages:\n  a:\n    train: { task: right, iterations: 1000 }\n".into(), 6, "iteration 100 is listed twice, first on line 5"),
        ("eval_at beyond the stage", "stages:\n  a:\n    train:\n      task: right\n      iterations: 100\n      dqn:\n        eval_at: [0, 50, 200]\n".into(), 7, "asks for iteration 200, beyond this stage's training (100 iterations)"),
        ("default eval_at beyond every run", "defaults:\n  dqn:\n    eval_at: [0, 50, 20000]\nstages:\n  a:\n    train: { task: right, iterations: 100 }\n  b:\n    train: { task: left, iterations: 300 }\n".into(), 3, "beyond the longest training run that uses it (300 iterations)"),
        ("eval_at negative", "defaults:\n  dqn:\n    eval_at: [0, -5]\nstages:\n  a:\n    train: { task: right, iterations: 100 }\n".into(), 3, "an evaluation point -5 is negative"),
        ("eval_at not a number", "defaults:\n  dqn:\n    eval_at:\n      - 0\n      - soon\nstages:\n  a:\n    train: { task: right, iterations: 100 }\n".into(), 5, "must be a whole number of iterations, found `soon`"),
        ("eval_at a fraction", "defaults:\n  dqn:\n    eval_at: [0, 2.5]\nstages:\n  a:\n    train: { task: right, iterations: 100 }\n".into(), 3, "must be a whole number of iterations, found `2.5`"),
        ("eval_at text", "defaults:\n  dqn:\n    eval_at: every 100\nstages:\n  a:\n    train: { task: right, iterations: 100 }\n".into(), 3, "must be a list of iterations or a log-spaced span"),
        ("eval_at and eval_every together", "stages:\n  a:\n    train:\n      task: right\n      iterations: 100\n      dqn: { eval_every: 10, eval_at: [0, 50] }\n".into(), 6, "two ways to give one schedule"),
        ("eval_at span from 0", "defaults:\n  dqn:\n    eval_at:\n      - { from: 0, to: 1000, per_decade: 4 }\nstages:\n  a:\n    train: { task: right, iterations: 1000 }\n".into(), 4, "a log-spaced span cannot start at 0"),
        ("eval_at span misspelt", "defaults:\n  dqn:\n    eval_at:\n      from: 10\n      to: 1000\n      per_decde: 4\nstages:\n  a:\n    train: { task: right, iterations: 1000 }\n".into(), 6, "unknown key `per_decde`"),
        ("eval_at span backwards", "defaults:\n  dqn:\n    eval_at: [0, { from: 500, to: 100, per_decade: 4 }]\nstages:\n  a:\n    train: { task: right, iterations: 1000 }\n".into(), 3, "`to` = 100 must be above `from` = 500"),
        ("eval_at span before a smaller point", "defaults:\n  dqn:\n    eval_at:\n      - { from: 10, to: 1000, per_decade: 2 }\n      - 500\nstages:\n  a:\n    train: { task: right, iterations: 1000 }\n".into(), 5, "iteration 500 comes after 1000"),
        ("eval_at with no curve episodes", "stages:\n  a:\n    train:\n      task: right\n      iterations: 100\n      dqn: { eval_at: [0, 50], eval_episodes: 0 }\n".into(), 6, "must be at least 1 when eval_at lists evaluation points"),
        ("100 000 threads", format!("defaults:\n  dqn:\n    threads: 100000\nstages:\n{OK_STAGE}"), 3, "must be from 1 to 256"),
        ("0 threads in a stage", "stages:\n  a:\n    train:\n      task: right\n      iterations: 5\n      dqn: { threads: 0 }\n".into(), 6, "must be from 1 to 256"),
        ("100 000 workers", format!("workers: 100000\nstages:\n{OK_STAGE}"), 1, "out of range"),
        ("a batch of 10^9", format!("defaults:\n  dqn: {{ batch_size: 1000000000, replay_capacity: 1000000000 }}\nstages:\n{OK_STAGE}"), 2, "batch_size"),
        ("a replay of 10^12", format!("defaults:\n  dqn:\n    replay_capacity: 1000000000000\nstages:\n{OK_STAGE}"), 3, "must be at most 10000000"),
        ("iterations 0", "stages:\n  a:\n    train: { task: right, iterations: 0 }\n".into(), 3, "out of range"),
        ("iterations 10^12", "stages:\n  a:\n    train: { task: right, iterations: 1000000000000 }\n".into(), 3, "out of range"),
        ("missing iterations", "stages:\n  a:\n    train: { task: right }\n".into(), 3, "`stages.a.train.iterations` is missing"),
        ("max_steps 0", "stages:\n  a:\n    train: { task: right, iterations: 5, sim: { max_steps: 0 } }\n".into(), 3, "must be at least 1"),
        // Numbers that are not finite.
        ("learning rate .inf", "stages:\n  a:\n    train:\n      task: right\n      iterations: 5\n      dqn: { learning_rate: .inf }\n".into(), 6, "= inf: must be a finite number"),
        ("learning rate .nan", format!("defaults:\n  dqn:\n    learning_rate: .nan\nstages:\n{OK_STAGE}"), 3, "= NaN: must be a finite number"),
        ("rms_eps .inf", format!("defaults:\n  dqn:\n    rms_eps: .inf\nstages:\n{OK_STAGE}"), 3, "must be a finite number"),
        ("gamma -.inf", format!("defaults:\n  dqn:\n    gamma: -.inf\nstages:\n{OK_STAGE}"), 3, "= -inf: must be a finite number"),
        ("epsilon .NaN", format!("defaults:\n  dqn:\n    epsilon: .NaN\nstages:\n{OK_STAGE}"), 3, "must be a finite number"),
        ("arrival probability .nan", format!("defaults:\n  sim:\n    arrival_probability: .nan\nstages:\n{OK_STAGE}"), 3, "must be a finite number"),
        ("step length .inf in a stage", "stages:\n  a:\n    train:\n      task: right\n      iterations: 5\n      sim: { step_length: .inf }\n".into(), 6, "must be a finite number"),
        ("reward -.inf in an evaluate stage", format!("stages:\n{OK_STAGE}  b:\n    evaluate:\n      model: ok\n      task: left\n      sim: {{ reward_step: -.inf }}\n"), 8, "must be a finite number"),
        ("iterations .inf", "stages:\n  a:\n    train: { task: right, iterations: .inf }\n".into(), 3, "must be a whole number"),
        ("episodes .nan", format!("stages:\n{OK_STAGE}  b:\n    evaluate: {{ model: ok, task: left, episodes: .nan }}\n"), 5, "must be a whole number"),
        // References and names.
        ("an unknown task", "stages:\n  a:\n    train: { task: lefty, iterations: 5 }\n".into(), 3, "unknown task or variable `lefty`"),
        ("no empty variable hint", "stages:\n  a:\n    train: { task: tsk, iterations: 5 }\n".into(), 3, "unknown task or variable `tsk`"),
        ("a missing stage", format!("stages:\n{OK_STAGE}  b:\n    evaluate: {{ model: nosuch, task: left }}\n"), 5, "no stage named `nosuch`"),
        ("a cycle", "stages:\n  a:\n    train: { task: right, iterations: 5, init: b }\n  b:\n    train: { task: left, iterations: 5, init: a }\n".into(), 2, "cycle"),
        ("evaluating an evaluate stage", format!("stages:\n{OK_STAGE}  e:\n    evaluate: {{ model: ok, task: left }}\n  f:\n    evaluate: {{ model: e, task: left }}\n"), 7, "is an evaluate stage"),
        ("an unreadable reference", "stages:\n  a:\n    for_each: { s: [right] }\n    train: { task: s, iterations: 5, init: \"b[s\" }\n".into(), 4, "cannot read the reference"),
        ("where over an unknown variable", "stages:\n  a:\n    for_each: { x: [right, left] }\n    where: x != y\n    train: { task: x, iterations: 5 }\n".into(), 4, "`y` is not a for_each variable"),
        ("seed as a for_each variable", "stages:\n  a:\n    for_each: { seed: [right] }\n    train: { task: right, iterations: 5 }\n".into(), 3, "`seed` is not a for_each variable"),
        ("an unknown top-level key", format!("stagse: {{}}\nstages:\n{OK_STAGE}"), 1, "unknown key `stagse`"),
        ("a curve on another SUMO task", "stages:\n  a:\n    train: { task: right, iterations: 5, curve_on: [right, left] }\n".into(), 3, "cannot be evaluated on the SUMO task `left`"),
        ("lanes 9", "stages:\n  a:\n    train: { task: right, iterations: 5, sim: { lanes: 9 } }\n".into(), 3, "between 1 and 4 lanes"),
        // Recordings, as a spec sees them.
        ("a missing recording used three times", "recordings:\n  real: nowhere.yaml\ntasks: [real, right]\nstages:\n  a:\n    for_each: { t: [real] }\n    train: { task: t, iterations: 5, curve_on: [real] }\n  b:\n    train: { task: real, iterations: 5 }\n".into(), 2, "recording `real` cannot be used"),
        ("a recording that is /dev/zero", spec_using("/dev/zero"), 2, "is a character device, not a regular file"),
        ("a recording that is a directory", spec_using("/tmp"), 2, "is a directory, not a regular file"),
        ("a recording named like a task", "recordings:\n  left: x.yaml\nstages:\n  a:\n    train: { task: left, iterations: 5 }\n".into(), 2, "cannot name a recording"),
        // Size and shape bombs.
        ("a hint over 3000 stages", format!("stages:\n{many_stages}  bad:\n    evaluate: {{ model: nosuhc, task: right }}\n"), 6003, "no stage named `nosuhc`"),
        ("3000 bad stages", format!("stages:\n{many_bad}"), 3, "unknown task or variable `rihgt`"),
        ("deep nesting", deep, 1, "not valid YAML"),
        ("an alias bomb", laughs, 1, ""),
    ];
    let mut failures = Vec::new();
    let mut times = Vec::new();
    let n_cases = cases.len();
    for (name, yaml, line, says) in cases {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        if name == "invalid UTF-8" {
            std::fs::write(d.join("spec.yaml"), &bad_utf8).unwrap();
        } else {
            std::fs::write(d.join("spec.yaml"), &yaml).unwrap();
        }
        let before = listing(d);
        let run = limited(d, &["run", "spec.yaml", "--db", "db/x.sqlite"], LIMIT);
        let after = listing(d);
        let absent: &[&str] = match name {
            "no empty variable hint" => &["for_each variable ()"],
            "a missing recording used three times" => &["unknown task", "\n    spec.yaml:3"],
            _ => &["panicked"],
        };
        let at = if name == "an alias bomb" {
            None
        } else {
            Some(("spec.yaml", line))
        };
        failures.extend(judge(
            name,
            &run,
            &Expect { at, says, absent },
            &before,
            &after,
        ));
        if name == "a hint over 3000 stages" && !run.stderr.contains("… and 2993 more") {
            failures.push(format!(
                "{name}: the hint is not cut to a few names:\n{}",
                truncate(&run.stderr)
            ));
        }
        if name == "3000 bad stages" && !run.stderr.contains("… and 2950 more problems") {
            failures.push(format!(
                "{name}: the problems are not cut to a few:\n{}",
                truncate(&run.stderr)
            ));
        }
        times.push((name.to_owned(), run.elapsed));
    }
    // Paths that are not regular files, or are too big, are refused before reading.
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    mkfifo(&d.join("fifo.yaml"));
    std::fs::create_dir(d.join("dir.yaml")).unwrap();
    sparse(&d.join("huge.yaml"), 10 << 30);
    for (name, path, says) in [
        (
            "spec /dev/zero",
            "/dev/zero",
            "it is a character device, not a regular file",
        ),
        (
            "spec FIFO",
            "fifo.yaml",
            "it is a FIFO (named pipe), not a regular file",
        ),
        (
            "spec directory",
            "dir.yaml",
            "it is a directory, not a regular file",
        ),
        (
            "spec of 10 GiB",
            "huge.yaml",
            "the spec is 10737418240 bytes, over the limit of 8388608 bytes",
        ),
        (
            "spec missing",
            "nowhere.yaml",
            "cannot read the spec: No such file",
        ),
    ] {
        let before = listing(d);
        for cmd in ["run", "plan", "status"] {
            let run = limited(d, &[cmd, path, "--db", "db/x.sqlite"], LIMIT);
            let after = listing(d);
            failures.extend(judge(
                &format!("{name} ({cmd})"),
                &run,
                &Expect {
                    at: Some((path, 1)),
                    says,
                    absent: &[],
                },
                &before,
                &after,
            ));
            times.push((format!("{name} ({cmd})"), run.elapsed));
        }
    }
    assert!(n_cases >= 60, "{n_cases} spec cases");
    report("spec", failures, &times);
}

// ---------------------------------------------------------------- checkpoints

/// Where the parts of a checkpoint's body are (see `src/rl/checkpoint.rs`).
struct Layout {
    meta: std::ops::Range<usize>,
    /// Per tensor of the weights, then the optimizer: its name, the offset of
    /// its dimension count, and of its first value.
    weights: Vec<(String, usize, usize)>,
    optimizer: Vec<(String, usize, usize)>,
    rngs: usize,
    capacity: usize,
    next: usize,
    /// Offset of the first transition's action.
    first_transition: usize,
    /// Offset of the first cell index of the first transition that has cells.
    first_cell: Option<usize>,
    recent: usize,
}

fn u64_at(b: &[u8], at: usize) -> u64 {
    u64::from_le_bytes(b[at..at + 8].try_into().unwrap())
}

fn layout(body: &[u8]) -> Layout {
    let mut at = 0;
    let n = u64_at(body, at) as usize;
    let meta = 8..8 + n;
    at = 8 + n;
    let tensors = |at: &mut usize| {
        let count = u64_at(body, *at) as usize;
        *at += 8;
        let mut out = Vec::new();
        for _ in 0..count {
            let len = u64_at(body, *at) as usize;
            let name = String::from_utf8(body[*at + 8..*at + 8 + len].to_vec()).unwrap();
            *at += 8 + len;
            let dims_at = *at;
            let dims = u64_at(body, *at) as usize;
            *at += 8 + 8 * dims;
            let values = u64_at(body, *at) as usize;
            *at += 8;
            out.push((name, dims_at, *at));
            *at += 4 * values;
        }
        out
    };
    let weights = tensors(&mut at);
    let optimizer = tensors(&mut at);
    let rngs = at;
    at += 64;
    let capacity = at;
    let next = at + 8;
    let items = u64_at(body, at + 16) as usize;
    at += 24;
    let first_transition = at;
    let mut first_cell = None;
    for _ in 0..items {
        let cells = u16::from_le_bytes(body[at + 5..at + 7].try_into().unwrap()) as usize;
        if first_cell.is_none() && cells > 0 {
            first_cell = Some(at + 7);
        }
        at += 7 + 10 * cells;
    }
    Layout {
        meta,
        weights,
        optimizer,
        rngs,
        capacity,
        next,
        first_transition,
        first_cell,
        recent: at,
    }
}

/// A checkpoint file of `body`, with a correct header and hash.
fn seal(body: &[u8]) -> Vec<u8> {
    let mut f = b"XFERCKPT".to_vec();
    f.extend(3u32.to_le_bytes());
    f.extend((body.len() as u64).to_le_bytes());
    f.extend(Sha256::digest(body));
    f.extend(body);
    f
}

/// `body` with its metadata YAML edited (and its length prefix fixed).
fn edit_meta(body: &[u8], l: &Layout, from: &str, to: &str) -> Vec<u8> {
    let meta = std::str::from_utf8(&body[l.meta.clone()]).unwrap();
    assert!(meta.contains(from), "no `{from}` in the metadata:\n{meta}");
    let meta = meta.replacen(from, to, 1);
    let mut out = (meta.len() as u64).to_le_bytes().to_vec();
    out.extend(meta.as_bytes());
    out.extend(&body[l.meta.end..]);
    out
}

fn set_u64(mut b: Vec<u8>, at: usize, v: u64) -> Vec<u8> {
    b[at..at + 8].copy_from_slice(&v.to_le_bytes());
    b
}

#[test]
fn bad_checkpoints_are_refused_with_what_is_wrong() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let made = common::xfer(common::root())
        .args([
            "train",
            "right",
            "--iterations",
            "3",
            "--checkpoint-every",
            "3",
            "--eval-every",
            "0",
            "--out",
        ])
        .arg(d.join("run"))
        .output()
        .unwrap();
    common::succeeded(&made);
    let good = std::fs::read(d.join("run/iter-000000003.ckpt")).unwrap();
    let body = good[52..].to_vec();
    let l = layout(&body);
    assert_eq!(
        seal(&body),
        good,
        "the test's idea of the format is out of date"
    );
    assert_eq!(
        l.recent + 8 + 3 + 8,
        body.len(),
        "the test's idea of the body layout is out of date"
    );
    let first_cell = l.first_cell.expect("a transition with cells");

    let mut flipped_version = good.clone();
    flipped_version[8] ^= 4; // 3 → 7 (3 → 2 would be a format still read)
    let mut flipped_length = good.clone();
    flipped_length[12 + 3] ^= 0x10;
    let mut flipped_body = good.clone();
    flipped_body[52 + body.len() / 2] ^= 0x01;
    let mut bad_magic = good.clone();
    bad_magic[0] = b'Y';
    let conv1 = |tensors: &[(String, usize, usize)]| {
        tensors
            .iter()
            .find(|t| t.0 == "conv1.weight")
            .expect("conv1.weight")
            .1
    };
    let swapped_shape = |tensors: &[(String, usize, usize)]| {
        // conv1.weight [32, 3, 6, 6] → [3, 32, 6, 6]: the same number of values.
        let dims = conv1(tensors);
        let (a, b) = (u64_at(&body, dims + 8), u64_at(&body, dims + 16));
        set_u64(set_u64(body.clone(), dims + 8, b), dims + 16, a)
    };
    let nan_weight = {
        let mut b = body.clone();
        let at = l.weights[1].2;
        b[at..at + 4].copy_from_slice(&f32::NAN.to_le_bytes());
        b
    };
    let negative_square = {
        let mut b = body.clone();
        let at = l.optimizer[2].2;
        b[at..at + 4].copy_from_slice(&(-1.0f32).to_le_bytes());
        b
    };
    let zero_rng = {
        let mut b = body.clone();
        b[l.rngs..l.rngs + 32].fill(0);
        b
    };
    let with_byte = |at: usize, v: u8| {
        let mut b = body.clone();
        b[at] = v;
        b
    };
    let cell_index = {
        let mut b = body.clone();
        b[first_cell..first_cell + 2].copy_from_slice(&60000u16.to_le_bytes());
        b
    };
    let overflowing_shape = {
        let dims = conv1(&l.weights);
        set_u64(set_u64(body.clone(), dims + 8, 1 << 62), dims + 16, 1 << 62)
    };
    let mut extra_in_body = body.clone();
    extra_in_body.extend([0u8; 16]);
    let capacity = u64_at(&body, l.capacity);

    #[rustfmt::skip]
    let cases: Vec<(&str, Vec<u8>, &str)> = vec![
        // The file and its header.
        ("trailing garbage", [good.clone(), b"garbage\n".to_vec()].concat(), "has 8 bytes of trailing data after its"),
        ("a flipped length bit", flipped_length, "has a damaged length field"),
        ("a flipped version bit", flipped_version, "unknown checkpoint format version 7"),
        ("format version 1", { let mut g = good.clone(); g[8..12].copy_from_slice(&1u32.to_le_bytes()); g }, "has checkpoint format 1, an older format"),
        ("cut in half", good[..good.len() / 2].to_vec(), "is truncated"),
        ("cut in the header", good[..30].to_vec(), "is truncated"),
        ("cut and padded to length", { let mut g = good[..good.len() - 100].to_vec(); g.extend([0u8; 200]); g }, "has a length mismatch"),
        ("a flipped body bit", flipped_body, "its content hash does not match"),
        ("bad magic bytes", bad_magic, "is not an xfer checkpoint"),
        ("an empty file", Vec::new(), "is not an xfer checkpoint"),
        // A valid hash over inconsistent content.
        ("optimizer tensor of the wrong shape", seal(&swapped_shape(&l.optimizer)), "optimizer tensor `conv1.weight` [3, 32, 6, 6] does not fit the network's `conv1.weight` [32, 3, 6, 6]"),
        ("weight tensor of the wrong shape", seal(&swapped_shape(&l.weights)), "weight tensor `conv1.weight` [3, 32, 6, 6] does not fit"),
        ("a shape that overflows", seal(&overflowing_shape), "tensor `conv1.weight` has 3456 values for shape [4611686018427387904, 4611686018427387904, 6, 6]"),
        ("a weight that is NaN", seal(&nan_weight), "holds values that are not finite"),
        ("a negative squared-gradient average", seal(&negative_square), "negative squared-gradient averages"),
        ("replay index beyond its length", seal(&set_u64(body.clone(), l.next, 1000)), "next index 1000 is beyond its"),
        ("replay capacity 0", seal(&set_u64(body.clone(), l.capacity, 0)), "replay capacity 0 differs from its `replay_capacity` setting"),
        ("replay capacity 0 in the settings", seal(&edit_meta(&body, &l, &format!("replay_capacity: {capacity}\n"), "replay_capacity: 0\n")), "its DQN settings are invalid"),
        ("100 000 threads in the settings", seal(&edit_meta(&body, &l, "threads: 1\n", "threads: 100000\n")), "its DQN settings are invalid: invalid DQN setting `threads` = 100000"),
        ("episodes that disagree with the iteration", seal(&edit_meta(&body, &l, "\nepisodes: 3\n", "\nepisodes: 7\n")), "its counters disagree"),
        ("metadata that is not YAML", seal(&edit_meta(&body, &l, "task:", "task: [")), "metadata"),
        ("an action that does not exist", seal(&with_byte(l.first_transition, 9)), "replay transition 0 has action 9"),
        ("a cell outside the grid", seal(&cell_index), "has a cell 60000 outside the 468-cell grid"),
        ("an all-zero random-number state", seal(&zero_rng), "random-number generator state is all zeros"),
        ("an unknown outcome code", seal(&with_byte(l.recent + 8, 7)), "unknown outcome code 7"),
        ("bytes left over in the body", seal(&extra_in_body), "16 bytes left over after the last field"),
    ];
    let specials: Vec<(&str, PathBuf, &str)> = {
        let fifo = d.join("fifo.ckpt");
        mkfifo(&fifo);
        let folder = d.join("folder.ckpt");
        std::fs::create_dir(&folder).unwrap();
        let huge = d.join("huge.ckpt");
        sparse(&huge, 600 << 20);
        vec![
            (
                "/dev/zero",
                PathBuf::from("/dev/zero"),
                "is a character device, not a regular file",
            ),
            ("a FIFO", fifo, "is a FIFO (named pipe), not a regular file"),
            ("a directory", folder, "is a directory, not a regular file"),
            (
                "600 MiB",
                huge,
                "over the 536870912-byte limit for a checkpoint",
            ),
            (
                "a missing file",
                d.join("nowhere.ckpt"),
                "cannot read checkpoint",
            ),
        ]
    };
    let mut failures = Vec::new();
    let mut times = Vec::new();
    let n_cases = cases.len() + specials.len();
    let mut all: Vec<(String, PathBuf, &str)> = Vec::new();
    for (i, (name, bytes, says)) in cases.into_iter().enumerate() {
        let p = d.join(format!("case{i}.ckpt"));
        std::fs::write(&p, bytes).unwrap();
        all.push((name.to_owned(), p, says));
    }
    all.extend(specials.into_iter().map(|(n, p, s)| (n.to_owned(), p, s)));
    for (name, path, says) in &all {
        let p = path.to_str().unwrap();
        // Consumer 1: evaluation (reads the checkpoint before starting SUMO).
        let before = listing(d);
        let run = limited(d, &["eval", p, "right", "--episodes", "1"], LIMIT);
        failures.extend(judge(
            &format!("{name} (eval)"),
            &run,
            &Expect {
                at: None,
                says,
                absent: &[],
            },
            &before,
            &listing(d),
        ));
        times.push((format!("{name} (eval)"), run.elapsed));
        // Consumer 2: fine-tuning from it (starts SUMO first: the larger limit).
        // Under the limit that SUMO cannot start in: the checkpoint is read and refused before any simulator opens.
        let run = limited(
            d,
            &[
                "train",
                "right",
                "--iterations",
                "3",
                "--checkpoint-every",
                "3",
                "--eval-every",
                "0",
                "--out",
                "out",
                "--init",
                p,
            ],
            LIMIT,
        );
        let _ = std::fs::remove_dir(d.join("out")); // an empty folder may be made; a checkpoint in it would fail the listing
        failures.extend(judge(
            &format!("{name} (train --init)"),
            &run,
            &Expect {
                at: None,
                says,
                absent: &[],
            },
            &before,
            &listing(d),
        ));
        times.push((format!("{name} (train --init)"), run.elapsed));
    }
    // Consumer 3: resuming a run whose newest checkpoint is bad.
    for (name, path, says) in all.iter().filter(|(n, ..)| {
        [
            "trailing garbage",
            "replay index beyond its length",
            "optimizer tensor of the wrong shape",
        ]
        .contains(&n.as_str())
    }) {
        let out = d.join("resume");
        std::fs::create_dir_all(&out).unwrap();
        std::fs::copy(path, out.join("iter-000000003.ckpt")).unwrap();
        let before = listing(d);
        let run = limited(
            d,
            &[
                "train",
                "right",
                "--iterations",
                "6",
                "--checkpoint-every",
                "3",
                "--eval-every",
                "0",
                "--out",
                "resume",
            ],
            LIMIT_SUMO,
        );
        failures.extend(judge(
            &format!("{name} (resume)"),
            &run,
            &Expect {
                at: None,
                says,
                absent: &[],
            },
            &before,
            &listing(d),
        ));
        times.push((format!("{name} (resume)"), run.elapsed));
        std::fs::remove_dir_all(&out).unwrap();
    }
    assert!(n_cases >= 15, "{n_cases} checkpoint cases");
    report("checkpoint", failures, &times);
}

#[test]
fn each_cause_is_printed_once() {
    let dir = tempfile::tempdir().unwrap();
    let run = limited(dir.path(), &["eval", "nowhere.ckpt", "right"], LIMIT);
    assert_eq!(run.code, Some(2), "{}", run.stderr);
    assert_eq!(
        run.stderr.matches("No such file or directory").count(),
        1,
        "{}",
        run.stderr
    );
    let mut f = std::fs::File::create(dir.path().join("r.yaml")).unwrap();
    writeln!(f, "tracks: nowhere.csv").unwrap();
    let run = limited(dir.path(), &["sim", "r.yaml"], LIMIT);
    assert_eq!(run.code, Some(2), "{}", run.stderr);
    assert!(
        run.stderr.matches("missing field").count() <= 1,
        "{}",
        run.stderr
    );
    for line in run.stderr.lines().filter(|l| l.contains("caused by")) {
        assert_eq!(
            run.stderr.matches(line.trim_start_matches(' ')).count(),
            1,
            "{}",
            run.stderr
        );
    }
}

#[test]
fn size_caps_are_overridable() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(d.join("rec.yaml"), INTERSECTION).unwrap();
    std::fs::write(d.join("rec.csv"), tracks()).unwrap();
    std::fs::write(d.join("spec.yaml"), spec_using("rec.yaml")).unwrap();
    let plan = |envs: &[(&str, &str)]| {
        limited_with(d, &["plan", "spec.yaml", "--db", "x.sqlite"], LIMIT, envs)
    };
    let r = plan(&[("XFER_MAX_SPEC_BYTES", "20")]);
    assert_eq!(r.code, Some(2), "{}", r.stderr);
    assert!(
        r.stderr.contains("spec.yaml:1:1: the spec is")
            && r.stderr.contains("over the limit of 20 bytes")
            && r.stderr.contains("set XFER_MAX_SPEC_BYTES"),
        "{}",
        r.stderr
    );
    let r = plan(&[("XFER_MAX_RECORDING_BYTES", "1000")]);
    assert_eq!(r.code, Some(2), "{}", r.stderr);
    assert!(
        r.stderr
            .contains("over the 1000-byte limit for a recording")
            && r.stderr.contains("set XFER_MAX_RECORDING_BYTES"),
        "{}",
        r.stderr
    );
    let r = plan(&[
        ("XFER_MAX_SPEC_BYTES", "100000"),
        ("XFER_MAX_RECORDING_BYTES", "100000"),
    ]);
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    let r = limited_with(
        d,
        &["eval", "/dev/null", "right"],
        LIMIT,
        &[("XFER_MAX_CHECKPOINT_BYTES", "0")],
    );
    assert_eq!(r.code, Some(2), "{}", r.stderr);
    assert!(r.stderr.contains("is a character device"), "{}", r.stderr);
}
