//! An interrupted sweep loses nothing: `xfer run` killed with SIGKILL at many
//! points (random times, right after checkpoint files appear, right after
//! final checkpoints appear, while journals are being ingested) and single
//! workers killed, each followed by exactly one rerun, which must give the
//! same database as an uninterrupted run. And workers that finish after the
//! orchestrator died are picked up from their journals, rerunning nothing;
//! a worker that hangs (SIGSTOP) is killed as stalled and retried, and the
//! run finishes as if nothing had happened. Real binary, real SUMO,
//! libtorch and SQLite.
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

/// Ten jobs of the paper's shape (scratch, pretrain served by scratch@20,
/// fine-tunes, direct copy, reverse), small enough to kill 27 times, with
/// learning curves at chosen points (`eval_at`), so that a kill between two
/// of them must resume to the same curve.
const SPEC: &str = "\
tasks: [right, left]
seeds: [0]
checkpoints: ck
defaults:
  dqn: { eval_at: [0, 5, 10, 20, 30, 40], eval_episodes: 5, replay_capacity: 1000 }
  train: { checkpoint_every: 20 }
  evaluate: { episodes: 10, seed: 0 }
stages:
  scratch:
    for_each: { task: tasks }
    train: { task: task, iterations: 40 }
  pretrain:
    for_each: { task: tasks }
    train: { task: task, iterations: 20 }
  finetune:
    for_each: { source: tasks, target: tasks }
    where: source != target
    train: { task: target, iterations: 40, init: \"pretrain[source]\" }
  direct:
    for_each: { source: tasks, target: tasks }
    evaluate: { model: \"scratch[source]\", task: target }
  reverse:
    for_each: { source: tasks, target: tasks }
    where: source != target
    evaluate: { model: \"finetune[source,target]\", task: source }
";

fn xfer(dir: &Path) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_xfer"));
    c.current_dir(dir);
    c
}

fn workspace() -> tempfile::TempDir {
    workspace_with(SPEC)
}

fn workspace_with(spec: &str) -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("spec.yaml"), spec).unwrap();
    dir
}

fn run(dir: &Path) -> Output {
    xfer(dir).args(["run", "spec.yaml", "--db", "x.sqlite"]).output().unwrap()
}

fn start(dir: &Path) -> Child {
    xfer(dir).args(["run", "spec.yaml", "--db", "x.sqlite"]).stdout(Stdio::null()).stderr(Stdio::null()).spawn().unwrap()
}

fn kill9(child: &mut Child) {
    let _ = child.kill();
    let _ = child.wait();
}

/// Columns that record when or how often, not what: left out of the comparison.
const VOLATILE: [&str; 5] = ["updated_at", "started_at", "finished_at", "journal_offset", "path"];

/// Every table and view of the database except the sweep and attempt logs,
/// as sorted text rows without the volatile columns.
fn contents(dir: &Path) -> BTreeMap<String, Vec<String>> {
    let store = xfer::store::Store::open_reader(&dir.join("x.sqlite").into()).unwrap();
    let names = store.query("SELECT name FROM sqlite_master WHERE type IN ('table', 'view') AND name NOT IN ('sweeps', 'attempts') AND name NOT LIKE '_sqlx%' AND name NOT LIKE 'sqlite_%' ORDER BY name").unwrap();
    let mut out = BTreeMap::new();
    for row in names.rows {
        let name = row[0].clone().unwrap();
        let t = store.query(&format!("SELECT * FROM \"{name}\"")).unwrap();
        let keep: Vec<usize> = (0..t.columns.len()).filter(|&i| !VOLATILE.contains(&t.columns[i].as_str())).collect();
        let mut rows: Vec<String> = t
            .rows
            .iter()
            .map(|r| keep.iter().map(|&i| format!("{}={}", t.columns[i], r[i].as_deref().unwrap_or("NULL"))).collect::<Vec<_>>().join(" "))
            .collect();
        rows.sort();
        out.insert(name, rows);
    }
    out
}

fn assert_same(got: &BTreeMap<String, Vec<String>>, want: &BTreeMap<String, Vec<String>>, what: &str) {
    assert_eq!(got.keys().collect::<Vec<_>>(), want.keys().collect::<Vec<_>>(), "{what}: tables differ");
    for (name, rows) in want {
        assert_eq!(&got[name], rows, "{what}: `{name}` differs from the uninterrupted run");
    }
}

fn files(dir: &Path, pred: impl Fn(&Path) -> bool) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for job in std::fs::read_dir(dir.join("ck")).into_iter().flatten().flatten() {
        for f in std::fs::read_dir(job.path()).into_iter().flatten().flatten() {
            if pred(&f.path()) {
                out.push(f.path());
            }
        }
    }
    out
}

fn is_checkpoint(p: &Path) -> bool {
    p.extension().is_some_and(|e| e == "ckpt")
}

/// Total bytes in the journals: grows with every journaled event.
fn journal_bytes(dir: &Path) -> u64 {
    files(dir, |p| p.file_name().is_some_and(|n| n == "events.jsonl")).iter().map(|p| std::fs::metadata(p).map(|m| m.len()).unwrap_or(0)).sum()
}

fn children(pid: u32) -> Vec<u32> {
    let mut out = Vec::new();
    for task in std::fs::read_dir(format!("/proc/{pid}/task")).into_iter().flatten().flatten() {
        if let Ok(s) = std::fs::read_to_string(task.path().join("children")) {
            out.extend(s.split_whitespace().filter_map(|p| p.parse::<u32>().ok()));
        }
    }
    out
}

/// `xfer worker` processes working in `dir` (by their job file's path).
fn workers_in(dir: &Path) -> Vec<u32> {
    let needle = dir.to_string_lossy().into_owned();
    std::fs::read_dir("/proc")
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| e.file_name().to_str()?.parse::<u32>().ok())
        .filter(|pid| {
            let cmd = std::fs::read(format!("/proc/{pid}/cmdline")).unwrap_or_default();
            let cmd = String::from_utf8_lossy(&cmd);
            cmd.contains("\0worker\0") && cmd.contains(&needle)
        })
        .collect()
}

/// Polls `cond` every millisecond; false if `limit` passed first.
fn poll(mut cond: impl FnMut() -> bool, limit: Duration) -> bool {
    let start = Instant::now();
    while start.elapsed() < limit {
        if cond() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    false
}

#[derive(Debug, Clone, Copy)]
enum KillAt {
    /// This long after the start.
    Time(Duration),
    /// As soon as the n-th checkpoint file exists.
    Checkpoint(usize),
    /// As soon as the n-th final (iteration 40) checkpoint exists.
    Final(usize),
    /// As soon as the journals have grown n times: the orchestrator is ingesting.
    Journal(usize),
    /// Kill one worker (not the orchestrator) once n checkpoints exist.
    Worker(usize),
}

#[test]
fn a_sweep_killed_at_27_points_resumes_identically_with_one_rerun() {
    let clean = workspace();
    let t0 = Instant::now();
    let out = run(clean.path());
    let clean_s = t0.elapsed();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let want = contents(clean.path());
    assert!(want["curve_points"].len() >= 12 && want["evaluations"].len() == 6, "{want:#?}");
    let total_checkpoints = files(clean.path(), is_checkpoint).len();
    assert_eq!(total_checkpoints, 8);

    // Random times from a fixed seed (an LCG), spread over the clean run's length.
    let mut x: u64 = 0x9e3779b97f4a7c15;
    let mut points: Vec<KillAt> = (0..6)
        .map(|_| {
            x = x.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            KillAt::Time(clean_s.mul_f64(0.9 * (x >> 11) as f64 / (1u64 << 53) as f64))
        })
        .collect();
    points.extend((1..=total_checkpoints).map(KillAt::Checkpoint));
    points.extend((1..=4).map(KillAt::Final));
    points.extend([2, 5, 9, 14, 19, 25].map(KillAt::Journal));
    points.extend([1, 3, 5].map(KillAt::Worker));
    assert!(points.len() >= 24);

    let mut interrupted = 0;
    for at in points.iter().copied() {
        let dir = workspace();
        let mut child = start(dir.path());
        let pid = child.id();
        let limit = Duration::from_secs(120);
        match at {
            KillAt::Time(d) => std::thread::sleep(d),
            KillAt::Checkpoint(n) => {
                poll(|| files(dir.path(), is_checkpoint).len() >= n, limit);
            }
            KillAt::Final(n) => {
                poll(|| files(dir.path(), |p| p.to_string_lossy().ends_with("iter-000000040.ckpt")).len() >= n, limit);
            }
            KillAt::Journal(n) => {
                let (mut seen, mut last) = (0, 0);
                poll(
                    || {
                        let b = journal_bytes(dir.path());
                        if b != last {
                            last = b;
                            seen += 1;
                        }
                        seen >= n
                    },
                    limit,
                );
            }
            KillAt::Worker(n) => {
                poll(|| files(dir.path(), is_checkpoint).len() >= n, limit);
                if let Some(&w) = children(pid).first() {
                    unsafe { libc::kill(w as i32, libc::SIGKILL) };
                }
            }
        }
        if matches!(at, KillAt::Worker(_)) {
            let _ = child.wait();
        } else {
            kill9(&mut child);
            // The workers die with the orchestrator (parent-death signal).
            assert!(poll(|| workers_in(dir.path()).is_empty(), Duration::from_secs(5)), "{at:?}: workers outlived the orchestrator");
        }
        let out = run(dir.path());
        assert!(out.status.success(), "{at:?}: the rerun failed: {}", String::from_utf8_lossy(&out.stderr));
        if !String::from_utf8_lossy(&out.stdout).contains(" 0 job(s) ran") {
            interrupted += 1;
        }
        assert_same(&contents(dir.path()), &want, &format!("{at:?}"));
        let plan = xfer(dir.path()).args(["plan", "spec.yaml", "--db", "x.sqlite"]).output().unwrap();
        let plan = String::from_utf8_lossy(&plan.stdout);
        assert!(plan.contains("to run: 0"), "{at:?}: {plan}");
        let check = xfer(dir.path()).args(["sql", "PRAGMA integrity_check", "--db", "x.sqlite", "--csv"]).output().unwrap();
        assert_eq!(String::from_utf8_lossy(&check.stdout), "integrity_check\nok\n", "{at:?}");
    }
    // The kills landed mid-sweep: most reruns had work left (a kill can land
    // just as the last evaluations finish, so not every one).
    assert!(interrupted >= points.len() * 3 / 4, "only {interrupted} of {} kills left work to do", points.len());
}

#[test]
fn workers_that_finish_after_the_orchestrator_died_are_ingested_and_nothing_reruns() {
    let clean = workspace();
    assert!(run(clean.path()).status.success());
    let want = contents(clean.path());

    let dir = workspace();
    let mut child = start(dir.path());
    assert!(poll(|| files(dir.path(), is_checkpoint).len() >= 3, Duration::from_secs(120)));
    kill9(&mut child);
    assert!(poll(|| workers_in(dir.path()).is_empty(), Duration::from_secs(5)));
    // Finish every started job by hand, as a worker that outlived its
    // orchestrator (or a cluster job) would, then plan and run again.
    let mut started = files(dir.path(), |p| p.file_name().is_some_and(|n| n == "job.json"));
    started.sort();
    assert!(!started.is_empty());
    for job in &started {
        let out = xfer(dir.path()).arg("worker").arg(job).output().unwrap();
        assert!(out.status.success(), "{}: {}", job.display(), String::from_utf8_lossy(&out.stderr));
    }
    let rerun = run(dir.path());
    assert!(rerun.status.success(), "{}", String::from_utf8_lossy(&rerun.stderr));
    let stderr = String::from_utf8_lossy(&rerun.stderr);
    assert!(stderr.contains("recovered from the job folders"), "{stderr}");
    // The hand-run jobs are not run again: one attempt each (the killed one).
    let store = xfer::store::Store::open_reader(&dir.path().join("x.sqlite").into()).unwrap();
    for job in &started {
        let id = job.parent().unwrap().file_name().unwrap().to_string_lossy().into_owned();
        let n = store.query(&format!("SELECT COUNT(*) FROM attempts WHERE job_id = '{id}'")).unwrap();
        assert_eq!(n.rows[0][0].as_deref(), Some("1"), "{id} ran again");
    }
    assert_same(&contents(dir.path()), &want, "orphaned workers");
}

/// Two runs long enough (600 iterations, a few seconds each) to be stopped
/// between their first journal line and their last, and the evaluations of
/// their nets.
const STALL_SPEC: &str = "\
tasks: [right, left]
seeds: [0]
workers: 2
checkpoints: ck
defaults:
  dqn: { eval_at: [0, 100, 200, 400, 600], eval_episodes: 5, replay_capacity: 1000 }
  train: { checkpoint_every: 200 }
  evaluate: { episodes: 10, seed: 0 }
stages:
  scratch:
    for_each: { task: tasks }
    train: { task: task, iterations: 600 }
  direct:
    for_each: { source: tasks, target: tasks }
    evaluate: { model: \"scratch[source]\", task: target }
";

/// The folder of the job a worker process runs (its job file's parent).
fn job_of(pid: u32) -> Option<PathBuf> {
    let cmd = std::fs::read(format!("/proc/{pid}/cmdline")).ok()?;
    let args: Vec<String> = cmd.split(|&b| b == 0).map(|a| String::from_utf8_lossy(a).into_owned()).collect();
    let file = args.iter().skip_while(|a| *a != "worker").nth(1)?;
    Path::new(file).parent().map(Path::to_owned)
}

fn journal_of(job: &Path) -> String {
    std::fs::read_to_string(job.join("events.jsonl")).unwrap_or_default()
}

#[test]
fn a_stopped_worker_is_killed_as_stalled_retried_and_the_run_equals_an_uninterrupted_one() {
    let clean = workspace_with(STALL_SPEC);
    let out = run(clean.path());
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let want = contents(clean.path());

    let dir = workspace_with(&format!("{STALL_SPEC}executor: {{ stall_timeout: 5 }}\n"));
    let mut child = xfer(dir.path()).args(["run", "spec.yaml", "--db", "x.sqlite"]).stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap();
    // The first worker to journal that it started: stop it, as a hung simulation would stop.
    let mut victim = None;
    let found = poll(
        || {
            victim = workers_in(dir.path()).into_iter().find_map(|pid| job_of(pid).filter(|job| journal_of(job).contains('\n')).map(|job| (pid, job)));
            victim.is_some()
        },
        Duration::from_secs(120),
    );
    assert!(found, "no worker journaled its start");
    let (pid, job) = victim.unwrap();
    unsafe { libc::kill(pid as i32, libc::SIGSTOP) };
    assert!(!journal_of(&job).contains("\"finished\""), "the job finished before it could be stopped: {}", journal_of(&job));

    if !poll(|| child.try_wait().unwrap().is_some(), Duration::from_secs(300)) {
        kill9(&mut child);
        panic!("the run still waits on the stopped worker after 300 s");
    }
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "the run did not get past the stall: {stderr}");
    assert!(!Path::new(&format!("/proc/{pid}")).exists(), "the stopped worker is still there");
    // One clear line when it happened, naming the fault.
    let said: Vec<&str> = stderr.lines().filter(|l| l.contains("STALLED")).collect();
    assert_eq!(said.len(), 1, "{stderr}");
    assert!(said[0].contains("scratch[task=") && said[0].contains("(limit 5 s); killed and retried") && said[0].contains("last checkpoint"), "{stderr}");
    // Recorded: one stalled attempt for that job, then the one that finished it.
    let id = job.file_name().unwrap().to_string_lossy().into_owned();
    let store = xfer::store::Store::open_reader(&dir.path().join("x.sqlite").into()).unwrap();
    let attempts = store.query("SELECT job_id, status, error FROM attempts WHERE status <> 'done' ORDER BY id").unwrap();
    assert_eq!(attempts.rows.len(), 1, "{:?}", attempts.rows);
    let row = &attempts.rows[0];
    assert_eq!((row[0].as_deref(), row[1].as_deref()), (Some(id.as_str()), Some("stalled")));
    let error = row[2].clone().unwrap_or_default();
    assert!(error.starts_with("no progress for ") && error.ends_with(" s (limit 5 s); killed and retried"), "{error}");
    let theirs = store.query(&format!("SELECT status FROM attempts WHERE job_id = '{id}' ORDER BY id")).unwrap();
    assert_eq!(theirs.rows, [[Some("stalled".to_owned())], [Some("done".to_owned())]]);
    // Nothing lost or doubled: every table and view as in the uninterrupted run.
    assert_same(&contents(dir.path()), &want, "a stalled worker");
    let plan = xfer(dir.path()).args(["plan", "spec.yaml", "--db", "x.sqlite"]).output().unwrap();
    assert!(String::from_utf8_lossy(&plan.stdout).contains("to run: 0"), "{}", String::from_utf8_lossy(&plan.stdout));
}
