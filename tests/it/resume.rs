//! An interrupted sweep loses nothing: `xfer run` killed with SIGKILL at many
//! points (random times, right after checkpoint files appear, right after
//! final checkpoints appear, while journals are being ingested) and single
//! workers killed, each followed by exactly one rerun, which must give the
//! same database as an uninterrupted run. And workers that finish after the
//! orchestrator died are picked up from their journals, rerunning nothing;
//! a worker that hangs (SIGSTOP) is killed as stalled and retried, and the
//! run finishes as if nothing had happened. The edge cases of resuming: a
//! spec edit that asks for checkpoints a finished (or killed) run never
//! wrote, a damaged checkpoint on record, and a prefix made under another
//! numeric signature. Real binary, real SUMO, libtorch and SQLite.
use crate::common;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Output, Stdio};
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

fn workspace() -> tempfile::TempDir {
    workspace_with(SPEC)
}

fn workspace_with(spec: &str) -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("spec.yaml"), spec).unwrap();
    dir
}

fn start(dir: &Path) -> Child {
    common::xfer(dir)
        .args(["run", "spec.yaml", "--db", "x.sqlite"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap()
}

/// Columns that record when or how often, not what: left out of the comparison.
const VOLATILE: [&str; 5] = [
    "updated_at",
    "started_at",
    "finished_at",
    "journal_offset",
    "path",
];

/// Every table and view of the database except the sweep and attempt logs,
/// as sorted text rows without the volatile columns.
fn contents(dir: &Path) -> BTreeMap<String, Vec<String>> {
    let store = xfer::store::Store::open_reader(&dir.join("x.sqlite").into()).unwrap();
    let names = store.query("SELECT name FROM sqlite_master WHERE type IN ('table', 'view') AND name NOT IN ('sweeps', 'attempts') AND name NOT LIKE '_sqlx%' AND name NOT LIKE 'sqlite_%' ORDER BY name").unwrap();
    let mut out = BTreeMap::new();
    for row in names.rows {
        let name = row[0].clone().unwrap();
        let t = store.query(&format!("SELECT * FROM \"{name}\"")).unwrap();
        let keep: Vec<usize> = (0..t.columns.len())
            .filter(|&i| !VOLATILE.contains(&t.columns[i].as_str()))
            .collect();
        let mut rows: Vec<String> = t
            .rows
            .iter()
            .map(|r| {
                keep.iter()
                    .map(|&i| format!("{}={}", t.columns[i], r[i].as_deref().unwrap_or("NULL")))
                    .collect::<Vec<_>>()
                    .join(" ")
            })
            .collect();
        rows.sort();
        out.insert(name, rows);
    }
    out
}

fn assert_same(
    got: &BTreeMap<String, Vec<String>>,
    want: &BTreeMap<String, Vec<String>>,
    what: &str,
) {
    assert_eq!(
        got.keys().collect::<Vec<_>>(),
        want.keys().collect::<Vec<_>>(),
        "{what}: tables differ"
    );
    for (name, rows) in want {
        assert_eq!(
            &got[name], rows,
            "{what}: `{name}` differs from the uninterrupted run"
        );
    }
}

fn files(dir: &Path, pred: impl Fn(&Path) -> bool) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for job in std::fs::read_dir(dir.join("ck"))
        .into_iter()
        .flatten()
        .flatten()
    {
        for f in std::fs::read_dir(job.path())
            .into_iter()
            .flatten()
            .flatten()
        {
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
    files(dir, |p| p.file_name().is_some_and(|n| n == "events.jsonl"))
        .iter()
        .map(|p| std::fs::metadata(p).map(|m| m.len()).unwrap_or(0))
        .sum()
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
    let out = common::run_spec(clean.path(), "x.sqlite");
    let clean_s = t0.elapsed();
    common::succeeded(&out);
    let want = contents(clean.path());
    assert!(
        want["curve_points"].len() >= 12 && want["evaluations"].len() == 6,
        "{want:#?}"
    );
    let total_checkpoints = files(clean.path(), is_checkpoint).len();
    assert_eq!(total_checkpoints, 8);

    // Random times from a fixed seed (an LCG), spread over the clean run's length.
    let mut x: u64 = 0x9e3779b97f4a7c15;
    let mut points: Vec<KillAt> = (0..6)
        .map(|_| {
            x = x
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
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
                common::poll_every(
                    Duration::from_millis(1),
                    || files(dir.path(), is_checkpoint).len() >= n,
                    limit,
                );
            }
            KillAt::Final(n) => {
                common::poll_every(
                    Duration::from_millis(1),
                    || {
                        files(dir.path(), |p| {
                            p.to_string_lossy().ends_with("iter-000000040.ckpt")
                        })
                        .len()
                            >= n
                    },
                    limit,
                );
            }
            KillAt::Journal(n) => {
                let (mut seen, mut last) = (0, 0);
                common::poll_every(
                    Duration::from_millis(1),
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
                common::poll_every(
                    Duration::from_millis(1),
                    || files(dir.path(), is_checkpoint).len() >= n,
                    limit,
                );
                if let Some(&w) = common::children(pid).first() {
                    unsafe { libc::kill(w as i32, libc::SIGKILL) };
                }
            }
        }
        if matches!(at, KillAt::Worker(_)) {
            let _ = child.wait();
        } else {
            common::kill9(&mut child);
            // The workers die with the orchestrator (parent-death signal).
            assert!(
                common::poll(
                    || common::workers_in(&dir.path().to_string_lossy()).is_empty(),
                    Duration::from_secs(5)
                ),
                "{at:?}: workers outlived the orchestrator"
            );
        }
        let out = common::run_spec(dir.path(), "x.sqlite");
        assert!(
            out.status.success(),
            "{at:?}: the rerun failed: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        if !String::from_utf8_lossy(&out.stdout).contains(" 0 job(s) ran") {
            interrupted += 1;
        }
        assert_same(&contents(dir.path()), &want, &format!("{at:?}"));
        let plan = common::xfer(dir.path())
            .args(["plan", "spec.yaml", "--db", "x.sqlite"])
            .output()
            .unwrap();
        let plan = String::from_utf8_lossy(&plan.stdout);
        assert!(plan.contains("to run: 0"), "{at:?}: {plan}");
        assert_eq!(
            common::integrity(&dir.path().join("x.sqlite")),
            "ok",
            "{at:?}"
        );
    }
    // The kills landed mid-sweep: most reruns had work left (a kill can land
    // just as the last evaluations finish, so not every one).
    assert!(
        interrupted >= points.len() * 3 / 4,
        "only {interrupted} of {} kills left work to do",
        points.len()
    );
}

/// `xfer run` on `workers` slots, what it prints collected as it comes.
fn start_with_workers(dir: &Path, workers: u32) -> (Child, common::Said) {
    let mut child = common::xfer(dir)
        .args(["run", "spec.yaml", "--db", "x.sqlite", "--workers"])
        .arg(workers.to_string())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let said = common::Said::collect(&mut child);
    (child, said)
}

/// A local sweep's slot runs its jobs one after another in one serving
/// worker process; which jobs share a process changes nothing they produce.
#[test]
fn one_worker_process_serves_a_slots_jobs_and_sharing_changes_no_result() {
    let one = workspace();
    let (mut child, said) = start_with_workers(one.path(), 1);
    let needle = one.path().to_string_lossy().into_owned();
    let mut seen = std::collections::BTreeSet::new();
    while child.try_wait().unwrap().is_none() {
        seen.extend(common::workers_in(&needle));
        std::thread::sleep(Duration::from_millis(2));
    }
    let status = child.wait().unwrap();
    let out = said.finish();
    assert!(status.success(), "{out}");
    assert_eq!(
        seen.len(),
        1,
        "10 jobs on one slot ran in processes {seen:?}"
    );

    let three = workspace();
    let out = common::xfer(three.path())
        .args(["run", "spec.yaml", "--db", "x.sqlite", "--workers", "3"])
        .output()
        .unwrap();
    common::succeeded(&out);
    assert_same(&contents(three.path()), &contents(one.path()), "3 workers");
}

/// A training run beside a baseline evaluation: the second slot's worker
/// sits idle while the first trains, then both slots take an evaluation.
const IDLE_SPEC: &str = "\
tasks: [right, left]
seeds: [0]
checkpoints: ck
defaults:
  dqn: { eval_at: [0, 3000], eval_episodes: 2, replay_capacity: 1000 }
  evaluate: { episodes: 5, seed: 0 }
stages:
  scratch:
    train: { task: right, iterations: 3000 }
  go:
    evaluate: { policy: go, task: right }
  copy:
    for_each: { task: tasks }
    evaluate: { model: scratch, task: task }
";

/// SIGTERM to a serving worker between its jobs ends that process; it never
/// stops the job the slot is given next, which runs in a fresh one.
#[test]
fn sigterm_to_an_idle_worker_ends_it_and_never_stops_the_next_job() {
    let dir = workspace_with(IDLE_SPEC);
    let (mut child, said) = start_with_workers(dir.path(), 2);
    let needle = dir.path().to_string_lossy().into_owned();
    // The baseline is done, the training runs on, and the other worker holds no job.
    let mut idle = None;
    common::wait_until(
        || {
            let workers = common::workers_in(&needle);
            let busy: Vec<bool> = workers.iter().map(|&p| job_of(p).is_some()).collect();
            let baseline_done = common::journals(&dir.path().join("ck"))
                .iter()
                .any(|j| j.contains("\"evaluated\""));
            idle = workers
                .iter()
                .zip(&busy)
                .find(|(_, b)| !**b)
                .map(|(p, _)| *p);
            baseline_done && workers.len() == 2 && busy.iter().filter(|b| **b).count() == 1
        },
        Duration::from_secs(120),
    );
    let idle = idle.unwrap();
    unsafe { libc::kill(idle as i32, libc::SIGTERM) };
    let status = child.wait().unwrap();
    let out = said.finish();
    assert!(status.success(), "{out}");
    assert!(out.contains("4 job(s) ran"), "{out}");
    assert!(
        !Path::new(&format!("/proc/{idle}")).exists(),
        "the idle worker is still there"
    );
    let c = contents(dir.path());
    assert_eq!(c["evaluations"].len(), 3, "{:#?}", c["evaluations"]);
}

#[test]
fn workers_that_finish_after_the_orchestrator_died_are_ingested_and_nothing_reruns() {
    let clean = workspace();
    assert!(common::run_spec(clean.path(), "x.sqlite").status.success());
    let want = contents(clean.path());

    let dir = workspace();
    let mut child = start(dir.path());
    assert!(common::poll(
        || files(dir.path(), is_checkpoint).len() >= 3,
        Duration::from_secs(120)
    ));
    common::kill9(&mut child);
    assert!(common::poll(
        || common::workers_in(&dir.path().to_string_lossy()).is_empty(),
        Duration::from_secs(5)
    ));
    // Finish every started job by hand, as a worker that outlived its
    // orchestrator (or a cluster job) would, then plan and run again.
    let mut started = files(dir.path(), |p| {
        p.file_name().is_some_and(|n| n == "job.json")
    });
    started.sort();
    assert!(!started.is_empty());
    for job in &started {
        let out = common::xfer(dir.path())
            .arg("worker")
            .arg(job)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}: {}",
            job.display(),
            String::from_utf8_lossy(&out.stderr)
        );
    }
    let rerun = common::run_spec(dir.path(), "x.sqlite");
    common::succeeded(&rerun);
    let stderr = String::from_utf8_lossy(&rerun.stderr);
    assert!(
        stderr.contains("recovered from the job folders"),
        "{stderr}"
    );
    // The hand-run jobs are not run again: one attempt each (the killed one).
    let store = xfer::store::Store::open_reader(&dir.path().join("x.sqlite").into()).unwrap();
    for job in &started {
        let id = job
            .parent()
            .unwrap()
            .file_name()
            .unwrap()
            .to_string_lossy()
            .into_owned();
        let n = store
            .query(&format!(
                "SELECT COUNT(*) FROM attempts WHERE job_id = '{id}'"
            ))
            .unwrap();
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

/// The folder of the job a worker process runs: the one whose lock file it
/// holds open (a serving worker's command line names only the folder of all jobs).
fn job_of(pid: u32) -> Option<PathBuf> {
    std::fs::read_dir(format!("/proc/{pid}/fd"))
        .ok()?
        .flatten()
        .filter_map(|fd| std::fs::read_link(fd.path()).ok())
        .find(|target| target.file_name().is_some_and(|n| n == "lock"))
        .and_then(|lock| lock.parent().map(Path::to_owned))
}

fn journal_of(job: &Path) -> String {
    std::fs::read_to_string(job.join("events.jsonl")).unwrap_or_default()
}

#[test]
fn a_stopped_worker_is_killed_as_stalled_retried_and_the_run_equals_an_uninterrupted_one() {
    let clean = workspace_with(STALL_SPEC);
    let out = common::run_spec(clean.path(), "x.sqlite");
    common::succeeded(&out);
    let want = contents(clean.path());

    let dir = workspace_with(&format!("{STALL_SPEC}executor: {{ stall_timeout: 5 }}\n"));
    let mut child = common::xfer(dir.path())
        .args(["run", "spec.yaml", "--db", "x.sqlite"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // The first worker to journal that it started: stop it, as a hung simulation would stop.
    let mut victim = None;
    let found = common::poll(
        || {
            victim = common::workers_in(&dir.path().to_string_lossy())
                .into_iter()
                .find_map(|pid| {
                    job_of(pid)
                        .filter(|job| journal_of(job).contains('\n'))
                        .map(|job| (pid, job))
                });
            victim.is_some()
        },
        Duration::from_secs(120),
    );
    assert!(found, "no worker journaled its start");
    let (pid, job) = victim.unwrap();
    unsafe { libc::kill(pid as i32, libc::SIGSTOP) };
    assert!(
        !journal_of(&job).contains("\"finished\""),
        "the job finished before it could be stopped: {}",
        journal_of(&job)
    );

    if !common::poll(
        || child.try_wait().unwrap().is_some(),
        Duration::from_secs(300),
    ) {
        common::kill9(&mut child);
        panic!("the run still waits on the stopped worker after 300 s");
    }
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success(),
        "the run did not get past the stall: {stderr}"
    );
    assert!(
        !Path::new(&format!("/proc/{pid}")).exists(),
        "the stopped worker is still there"
    );
    // One clear line when it happened, naming the fault. (On a loaded
    // machine another job can also go quiet for this test's short 5 s limit:
    // it is killed and retried the same way, so only the stopped job's
    // record is counted.)
    let said: Vec<&str> = stderr.lines().filter(|l| l.contains("STALLED")).collect();
    assert!(
        said.iter().any(|l| l.contains("scratch[task=")
            && l.contains("(limit 5 s); killed and retried")
            && l.contains("last checkpoint")),
        "{stderr}"
    );
    // Recorded: one stalled attempt for that job, then the one that finished it.
    let id = job.file_name().unwrap().to_string_lossy().into_owned();
    let store = xfer::store::Store::open_reader(&dir.path().join("x.sqlite").into()).unwrap();
    let attempts = store
        .query(&format!(
            "SELECT job_id, status, error FROM attempts WHERE status <> 'done' AND job_id = '{id}' ORDER BY id"
        ))
        .unwrap();
    assert_eq!(attempts.rows.len(), 1, "{:?}", attempts.rows);
    let row = &attempts.rows[0];
    assert_eq!(
        (row[0].as_deref(), row[1].as_deref()),
        (Some(id.as_str()), Some("stalled"))
    );
    let error = row[2].clone().unwrap_or_default();
    assert!(
        error.starts_with("no progress for ")
            && error.ends_with(" s (limit 5 s); killed and retried"),
        "{error}"
    );
    let theirs = store
        .query(&format!(
            "SELECT status FROM attempts WHERE job_id = '{id}' ORDER BY id"
        ))
        .unwrap();
    assert_eq!(
        theirs.rows,
        [[Some("stalled".to_owned())], [Some("done".to_owned())]]
    );
    // Nothing lost or doubled: every table and view as in the uninterrupted run.
    assert_same(&contents(dir.path()), &want, "a stalled worker");
    let plan = common::xfer(dir.path())
        .args(["plan", "spec.yaml", "--db", "x.sqlite"])
        .output()
        .unwrap();
    assert!(
        String::from_utf8_lossy(&plan.stdout).contains("to run: 0"),
        "{}",
        String::from_utf8_lossy(&plan.stdout)
    );
}

/// What every edge-case test below starts from: one run with checkpoints at
/// 20 and 40 and an evaluation of its final net.
const EDGE_SPEC: &str = "\
tasks: [right]
seeds: [0]
checkpoints: ck
defaults:
  dqn: { eval_at: [0, 10, 20, 30, 40], eval_episodes: 5, replay_capacity: 1000 }
  train: { checkpoint_every: 20 }
  evaluate: { episodes: 10, seed: 0 }
stages:
  scratch:
    train: { task: right, iterations: 40 }
  direct:
    evaluate: { model: scratch, task: right }
";

/// `EDGE_SPEC` edited to use checkpoints its run never wrote: @10 evaluated,
/// @30 fine-tuned from (the run is the same run: its id leaves out its
/// checkpoint cadence).
fn edge_spec_asking_for_10_and_30() -> String {
    let edited = EDGE_SPEC.replace(
        "train: { task: right, iterations: 40 }",
        "train: { task: right, iterations: 40, checkpoint_every: 10 }",
    );
    assert_ne!(edited, EDGE_SPEC);
    format!("{edited}  early:\n    evaluate: {{ model: scratch@10, task: right }}\n  tuned:\n    train: {{ task: left, iterations: 20, init: scratch@30 }}\n")
}

/// Every result stored before is still there, unchanged (jobs' states and
/// the views over them move on; what was measured must not).
fn assert_kept(
    before: &BTreeMap<String, Vec<String>>,
    after: &BTreeMap<String, Vec<String>>,
    what: &str,
) {
    for name in ["checkpoints", "curve_points", "evaluations"] {
        for row in &before[name] {
            assert!(after[name].contains(row), "{what}: `{name}` lost `{row}`");
        }
    }
}

/// `xfer plan`'s line for the job labelled `label` (with its reason in parentheses).
fn plan_line(dir: &Path, label: &str) -> String {
    let plan = common::xfer(dir)
        .args(["plan", "spec.yaml", "--db", "x.sqlite"])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&plan.stdout).into_owned();
    assert!(
        plan.status.success(),
        "{text}{}",
        String::from_utf8_lossy(&plan.stderr)
    );
    text.lines()
        .find(|l| l.trim_start().starts_with(label))
        .unwrap_or_else(|| panic!("no `{label}` in the plan:\n{text}"))
        .to_owned()
}

/// The run's folder (the only job folder holding an iteration-40 checkpoint).
fn scratch_dir(dir: &Path) -> PathBuf {
    let found = files(dir, |p| {
        p.to_string_lossy().ends_with("iter-000000040.ckpt")
    });
    assert_eq!(found.len(), 1, "{found:?}");
    found[0].parent().unwrap().to_owned()
}

fn inode(p: &Path) -> u64 {
    use std::os::unix::fs::MetadataExt;
    std::fs::metadata(p).unwrap().ino()
}

#[test]
fn a_spec_edit_asking_for_checkpoints_a_finished_run_never_wrote_makes_only_those_stretches() {
    let clean = workspace_with(&edge_spec_asking_for_10_and_30());
    assert!(common::run_spec(clean.path(), "x.sqlite").status.success());
    let want = contents(clean.path());

    let dir = workspace_with(EDGE_SPEC);
    assert!(common::run_spec(dir.path(), "x.sqlite").status.success());
    let before = contents(dir.path());
    let run_dir = scratch_dir(dir.path());
    let kept: Vec<(PathBuf, u64)> = [20, 40]
        .map(|i| run_dir.join(format!("iter-{i:09}.ckpt")))
        .into_iter()
        .map(|p| (p.clone(), inode(&p)))
        .collect();
    std::fs::write(
        dir.path().join("spec.yaml"),
        edge_spec_asking_for_10_and_30(),
    )
    .unwrap();
    // Why the finished run runs again, and what it will do: 0→10, then 20→30, then nothing.
    let line = plan_line(dir.path(), "scratch seed 0");
    assert!(
        line.ends_with("(checkpoint @10 for early seed 0 is not on disk, @30 for tuned seed 0 is not on disk: made again in 20 iteration(s) from scratch)"),
        "{line}"
    );
    let out = common::run_spec(dir.path(), "x.sqlite");
    common::succeeded(&out);
    // It jumped over what it had: the checkpoints others were made from are the same files.
    for (p, ino) in &kept {
        assert_eq!(inode(p), *ino, "{} was rewritten", p.display());
    }
    assert_kept(&before, &contents(dir.path()), "edited spec");
    assert_same(&contents(dir.path()), &want, "edited spec");
    assert_eq!(
        std::fs::read(run_dir.join("curve.csv")).unwrap(),
        std::fs::read(scratch_dir(clean.path()).join("curve.csv")).unwrap()
    );
    assert!(plan_line(dir.path(), "to run:").ends_with("to run: 0"));
}

#[test]
fn a_spec_edit_asking_for_a_checkpoint_below_where_a_killed_run_got_makes_it_and_goes_on() {
    let clean = workspace_with(&edge_spec_asking_for_10_and_30());
    assert!(common::run_spec(clean.path(), "x.sqlite").status.success());
    let want = contents(clean.path());

    let dir = workspace_with(EDGE_SPEC);
    let mut child = start(dir.path());
    assert!(common::poll(
        || !files(dir.path(), |p| p
            .to_string_lossy()
            .ends_with("iter-000000020.ckpt"))
        .is_empty(),
        Duration::from_secs(120)
    ));
    common::kill9(&mut child);
    assert!(common::poll(
        || common::workers_in(&dir.path().to_string_lossy()).is_empty(),
        Duration::from_secs(5)
    ));
    let before = contents(dir.path());
    std::fs::write(
        dir.path().join("spec.yaml"),
        edge_spec_asking_for_10_and_30(),
    )
    .unwrap();
    // Killed past 20 (maybe finished): from scratch to 10, on from 20.
    let line = plan_line(dir.path(), "scratch seed 0");
    assert!(
        line.ends_with("(interrupted)") || line.contains("@10 for early seed 0 is not on disk"),
        "{line}"
    );
    let out = common::run_spec(dir.path(), "x.sqlite");
    common::succeeded(&out);
    assert_kept(&before, &contents(dir.path()), "killed, then edited");
    assert_same(&contents(dir.path()), &want, "killed, then edited");
}

/// Flips one byte in the body of a checkpoint file, in place.
fn damage(p: &Path) {
    let mut bytes = std::fs::read(p).unwrap();
    let at = bytes.len() - 100;
    bytes[at] ^= 0x55;
    std::fs::write(p, bytes).unwrap();
}

#[test]
fn a_damaged_checkpoint_on_record_is_made_again_from_the_newest_one_that_verifies() {
    let spec = format!(
        "{EDGE_SPEC}  tuned:\n    train: {{ task: left, iterations: 20, init: scratch@20 }}\n"
    );
    let dir = workspace_with(&spec);
    assert!(common::run_spec(dir.path(), "x.sqlite").status.success());
    let want = contents(dir.path());
    let run_dir = scratch_dir(dir.path());
    let (at20, at40) = (
        run_dir.join("iter-000000020.ckpt"),
        run_dir.join("iter-000000040.ckpt"),
    );

    // The final checkpoint: before, the rerun resumed from it and failed on every run.
    damage(&at40);
    let line = plan_line(dir.path(), "scratch seed 0");
    assert!(line.ends_with("(checkpoint @40 for direct seed 0 does not verify: made again in 20 iteration(s) from @20)"), "{line}");
    let ino20 = inode(&at20);
    let out = common::run_spec(dir.path(), "x.sqlite");
    common::succeeded(&out);
    assert!(
        String::from_utf8_lossy(&out.stdout).contains("1 job(s) ran"),
        "only the run: {}",
        String::from_utf8_lossy(&out.stdout)
    );
    assert_eq!(inode(&at20), ino20, "what it resumed from is untouched");
    assert_same(&contents(dir.path()), &want, "a damaged final checkpoint");

    // A checkpoint another job was made from: made again, the final one kept.
    damage(&at20);
    let line = plan_line(dir.path(), "scratch seed 0");
    assert!(line.ends_with("(checkpoint @20 for tuned seed 0 does not verify: made again in 20 iteration(s) from scratch)"), "{line}");
    let ino40 = inode(&at40);
    let out = common::run_spec(dir.path(), "x.sqlite");
    common::succeeded(&out);
    assert_eq!(
        inode(&at40),
        ino40,
        "the intact final checkpoint is not rewritten"
    );
    assert_same(&contents(dir.path()), &want, "a damaged needed checkpoint");
    assert!(plan_line(dir.path(), "to run:").ends_with("to run: 0"));
}

/// What a newer node, or a user's shell, might set (as in tests/numerics.rs):
/// another numeric signature than this machine's own.
const PINNED: [(&str, &str); 3] = [
    ("ATEN_CPU_CAPABILITY", "avx2"),
    ("ONEDNN_MAX_CPU_ISA", "AVX2"),
    ("MKL_CBWR", "AVX2"),
];

fn run_under(dir: &Path, env: &[(&str, &str)]) -> Output {
    let mut c = common::xfer(dir);
    c.args(["run", "spec.yaml", "--db", "x.sqlite"]);
    for k in [
        "ATEN_CPU_CAPABILITY",
        "ONEDNN_MAX_CPU_ISA",
        "MKL_CBWR",
        "XFER_ALLOW_MIXED_NUMERICS",
    ] {
        c.env_remove(k);
    }
    c.envs(env.iter().copied()).output().unwrap()
}

fn query(dir: &Path, q: &str) -> Vec<Vec<Option<String>>> {
    xfer::store::Store::open_reader(&dir.join("x.sqlite").into())
        .unwrap()
        .query(q)
        .unwrap()
        .rows
}

/// `EDGE_SPEC` with a fine-tune from the run's 20 checkpoint and an
/// evaluation of that checkpoint: two prefixes served to new jobs.
fn edge_spec_with_prefixes() -> String {
    format!("{EDGE_SPEC}  tuned:\n    train: {{ task: left, iterations: 20, init: scratch@20 }}\n  early:\n    evaluate: {{ model: scratch@20, task: left }}\n")
}

#[test]
fn a_prefix_made_under_another_numeric_signature_is_refused_to_a_fine_tune_unless_allowed() {
    let clean = workspace_with(&edge_spec_with_prefixes());
    assert!(run_under(clean.path(), &[]).status.success());
    let want = contents(clean.path());

    // The run is made here; the edited spec's new jobs run on "another node".
    let dir = workspace_with(EDGE_SPEC);
    assert!(run_under(dir.path(), &[]).status.success());
    let before = contents(dir.path());
    let native = query(dir.path(), "SELECT DISTINCT numerics FROM checkpoints")[0][0]
        .clone()
        .unwrap();
    std::fs::write(dir.path().join("spec.yaml"), edge_spec_with_prefixes()).unwrap();
    let out = run_under(dir.path(), &PINNED);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    let (torch, cpu) = (
        native.split(", aten ").next().unwrap(),
        native.split(", cpu ").nth(1).unwrap(),
    );
    let pinned = format!("{torch}, aten avx2, onednn avx2, mkl avx2, cpu {cpu}");
    assert_ne!(pinned, native);
    assert!(
        err.contains("1 job(s) failed") && err.contains("tuned seed 0: the initial weights "),
        "{err}"
    );
    assert!(
        err.contains(&format!(
            "iter-000000020.ckpt were written under `{native}`; this worker runs under `{pinned}`"
        )),
        "{err}"
    );
    assert!(
        err.contains("numerics: portable") && err.contains("XFER_ALLOW_MIXED_NUMERICS=1"),
        "{err}"
    );
    // The evaluation of the same checkpoint ran: its decisions are xfer's own arithmetic, the same bits under any signature.
    let after = contents(dir.path());
    assert_kept(&before, &after, "a refused prefix");
    assert_eq!(
        after["evaluations"], want["evaluations"],
        "the evaluation under the other signature equals the one made here"
    );
    assert!(query(dir.path(), "SELECT COUNT(*) FROM checkpoints WHERE numerics <> (SELECT MIN(numerics) FROM checkpoints)")[0][0].as_deref() == Some("0"));
    // Here again, it runs and the sweep equals an uninterrupted one of the edited spec.
    let out = run_under(dir.path(), &[]);
    common::succeeded(&out);
    assert_same(
        &contents(dir.path()),
        &want,
        "a refused prefix, then run where it was made",
    );

    // Allowed: it goes on, says so in the attempt's stderr, and each checkpoint keeps its signature.
    let allowed = workspace_with(EDGE_SPEC);
    assert!(run_under(allowed.path(), &[]).status.success());
    std::fs::write(allowed.path().join("spec.yaml"), edge_spec_with_prefixes()).unwrap();
    let out = run_under(
        allowed.path(),
        &[
            PINNED[0],
            PINNED[1],
            PINNED[2],
            ("XFER_ALLOW_MIXED_NUMERICS", "1"),
        ],
    );
    common::succeeded(&out);
    let said = query(
        allowed.path(),
        "SELECT stderr FROM attempts WHERE stderr LIKE '%though it was written under%'",
    );
    assert_eq!(said.len(), 1, "{said:?}");
    let sigs = query(
        allowed.path(),
        "SELECT DISTINCT numerics FROM checkpoints ORDER BY numerics",
    );
    let mut both = [native, pinned];
    both.sort();
    assert_eq!(sigs, both.map(|s| [Some(s)]));
    // The bits are those of the uninterrupted run all the same: the default
    // `rust` backend's arithmetic is xfer's own; the check is stricter than it needs.
    let shas = "SELECT job_id, iteration, sha256 FROM checkpoints ORDER BY job_id, iteration";
    assert_eq!(query(allowed.path(), shas), query(clean.path(), shas));
}
