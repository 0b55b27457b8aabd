//! The Slurm executor against a real private cluster (`scripts/slurm_cluster.sh`:
//! slurmctld and two simulated slurmd nodes, accounting disabled): a sweep
//! gives the same results as the local executor; a killed orchestrator
//! reattaches and submits nothing twice; a job warned of its time limit
//! checkpoints, requeues under the same id and finishes identically; a
//! cancelled job is recorded as interrupted and rerun; a failed job's
//! dependants are blocked, not left pending; a stopped job is killed as
//! stalled, submitted again and finishes identically; a controller that
//! restarts mid-sweep is waited for and nothing is submitted twice; a lost
//! node's job is requeued, resumes from its last checkpoint, and a job
//! requeued more than `max_requeues` times is failed saying so.
use crate::common;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::Duration;

/// A private cluster, stopped (exactly its own daemons) when dropped.
struct Cluster {
    dir: tempfile::TempDir,
    conf: PathBuf,
}

impl Cluster {
    fn start() -> Cluster {
        Cluster::start_with(30)
    }

    /// With this SlurmdTimeout: how soon a node whose slurmd is gone is
    /// marked down and its jobs requeued.
    fn start_with(slurmd_timeout: u32) -> Cluster {
        let dir = tempfile::tempdir().unwrap();
        let script = common::root().join("scripts/slurm_cluster.sh");
        let out = Command::new(&script)
            .arg("start")
            .arg(dir.path())
            .env("XFER_SLURMD_TIMEOUT", slurmd_timeout.to_string())
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "the test cluster did not start: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let conf = dir.path().join("slurm.conf");
        Cluster { dir, conf }
    }

    fn cmd(&self, program: &str) -> Command {
        let mut c = Command::new(program);
        c.env("SLURM_CONF", &self.conf);
        c
    }

    fn pid(&self, daemon: &str) -> i32 {
        std::fs::read_to_string(self.dir.path().join(format!("{daemon}.pid")))
            .unwrap()
            .trim()
            .parse()
            .unwrap()
    }

    /// Stops slurmctld as an administrator's restart does (SIGTERM: it saves
    /// its state) and waits until it is gone.
    fn stop_controller(&self) {
        let pid = self.pid("slurmctld");
        unsafe { libc::kill(pid, libc::SIGTERM) };
        assert!(
            common::poll_every(
                Duration::from_millis(100),
                || !alive(pid as u32),
                Duration::from_secs(60)
            ),
            "slurmctld did not stop"
        );
    }

    fn start_controller(&self) {
        assert!(self
            .cmd("slurmctld")
            .arg("-f")
            .arg(&self.conf)
            .status()
            .unwrap()
            .success());
    }

    /// Loses the node that runs Slurm job `id`, as a power cut would: its
    /// slurmd, the job's slurmstepd and everything under it, all at once.
    fn lose_node_of(&self, id: u64) -> String {
        let out = self
            .cmd("squeue")
            .args(["-h", "-j", &id.to_string(), "-o", "%N"])
            .output()
            .unwrap();
        let node = String::from_utf8_lossy(&out.stdout).trim().to_owned();
        assert!(node == "n1" || node == "n2", "job {id} runs on {node:?}");
        let slurmd = self.pid(&format!("slurmd-{node}"));
        let stepd = processes()
            .into_iter()
            .find(|(_, cmd)| cmd.contains(&format!("slurmstepd: [{id}.batch]")))
            .map(|(pid, _)| pid)
            .expect("the job's slurmstepd");
        let mut doomed = vec![slurmd as u32];
        doomed.extend(descendants(stepd));
        doomed.push(stepd);
        for sig in [libc::SIGSTOP, libc::SIGKILL] {
            for &pid in &doomed {
                unsafe { libc::kill(pid as i32, sig) };
            }
        }
        // `stop` must not signal a pid that may be reused.
        let _ = std::fs::remove_file(self.dir.path().join(format!("slurmd-{node}.pid")));
        node
    }

    /// Starts a lost node's slurmd again (ReturnToService=2 brings it back).
    fn restore_node(&self, node: &str) {
        assert!(self
            .cmd("slurmd")
            .arg("-f")
            .arg(&self.conf)
            .args(["-N", node])
            .status()
            .unwrap()
            .success());
    }
}

/// Whether a process is there and not a zombie.
fn alive(pid: u32) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/stat")).is_ok_and(|s| {
        !s.rsplit(')')
            .next()
            .unwrap_or("")
            .trim_start()
            .starts_with('Z')
    })
}

/// Every process: pid and command line (NULs as spaces).
fn processes() -> Vec<(u32, String)> {
    std::fs::read_dir("/proc")
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| {
            let pid = e.file_name().to_str()?.parse::<u32>().ok()?;
            let cmd = std::fs::read(format!("/proc/{pid}/cmdline")).ok()?;
            Some((pid, String::from_utf8_lossy(&cmd).replace('\0', " ")))
        })
        .collect()
}

fn descendants(pid: u32) -> Vec<u32> {
    let mut out = Vec::new();
    let mut todo = vec![pid];
    while let Some(p) = todo.pop() {
        for task in std::fs::read_dir(format!("/proc/{p}/task"))
            .into_iter()
            .flatten()
            .flatten()
        {
            if let Ok(s) = std::fs::read_to_string(task.path().join("children")) {
                for c in s.split_whitespace().filter_map(|c| c.parse::<u32>().ok()) {
                    out.push(c);
                    todo.push(c);
                }
            }
        }
    }
    out
}

impl Drop for Cluster {
    fn drop(&mut self) {
        let script = common::root().join("scripts/slurm_cluster.sh");
        let _ = Command::new(script)
            .arg("stop")
            .arg(self.dir.path())
            .status();
    }
}

const SPEC: &str = "\
tasks: [right, left]
checkpoints: CK
defaults:
  dqn: { eval_every: 100, eval_episodes: 5, replay_capacity: 1000 }
  train: { checkpoint_every: 100 }
  evaluate: { episodes: 10, seed: 0 }
stages:
  scratch:
    for_each: { task: tasks }
    train: { task: task, iterations: 1500 }
  finetune:
    for_each: { source: tasks, target: tasks }
    where: source != target
    train: { task: target, iterations: 1500, init: \"scratch[source]@100\" }
  direct:
    for_each: { source: tasks, target: tasks }
    evaluate: { model: \"scratch[source]\", task: target }
";

fn workspace(spec: &str) -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    let text = spec.replace("CK", &dir.path().join("ck").display().to_string());
    std::fs::write(dir.path().join("spec.yaml"), text).unwrap();
    dir
}

fn xfer(c: &Cluster, dir: &Path) -> Command {
    let mut cmd = c.cmd(env!("CARGO_BIN_EXE_xfer"));
    cmd.current_dir(dir);
    cmd
}

const SLURM: [&str; 4] = ["--executor", "slurm", "--poll", "1"];

fn run_slurm(c: &Cluster, dir: &Path) -> Output {
    xfer(c, dir)
        .args(["run", "spec.yaml", "--db", "x.sqlite"])
        .args(SLURM)
        .output()
        .unwrap()
}

fn start_slurm(c: &Cluster, dir: &Path) -> Child {
    xfer(c, dir)
        .args(["run", "spec.yaml", "--db", "x.sqlite"])
        .args(SLURM)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

fn sql(c: &Cluster, dir: &Path, q: &str) -> String {
    let out = xfer(c, dir)
        .args(["sql", q, "--db", "x.sqlite", "--csv"])
        .output()
        .unwrap();
    common::succeeded(&out);
    String::from_utf8(out.stdout).unwrap()
}

/// The results, without paths or times.
fn results(c: &Cluster, dir: &Path) -> BTreeMap<&'static str, String> {
    [
        (
            "checkpoints",
            "SELECT job_id, iteration, sha256 FROM checkpoints ORDER BY 1, 2",
        ),
        (
            "curve_points",
            "SELECT * FROM curve_points ORDER BY 1, 2, 3",
        ),
        ("evaluations", "SELECT * FROM evaluations ORDER BY 1"),
        ("direct_copy", "SELECT * FROM direct_copy ORDER BY 1, 2, 3"),
        (
            "transfer_metrics",
            "SELECT * FROM transfer_metrics ORDER BY 1, 2, 3",
        ),
        (
            "jobs",
            "SELECT id, status, progress, checkpoint_sha256 FROM jobs ORDER BY 1",
        ),
    ]
    .into_iter()
    .map(|(k, q)| (k, sql(c, dir, q)))
    .collect()
}

fn local_results(c: &Cluster) -> BTreeMap<&'static str, String> {
    let dir = workspace(SPEC);
    let out = xfer(c, dir.path())
        .args(["run", "spec.yaml", "--db", "x.sqlite"])
        .output()
        .unwrap();
    common::succeeded(&out);
    results(c, dir.path())
}

/// Slurm ids of this sweep's jobs in a state, from `squeue`.
fn squeue(c: &Cluster, state: &str) -> Vec<u64> {
    let out = c
        .cmd("squeue")
        .args(["-h", "-t", state, "-o", "%i"])
        .output()
        .unwrap();
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter_map(|l| l.trim().parse().ok())
        .collect()
}

/// Each job was submitted exactly once.
fn submitted_once(c: &Cluster, dir: &Path) {
    let twice = sql(
        c,
        dir,
        "SELECT job_id, COUNT(*) FROM submissions GROUP BY job_id HAVING COUNT(*) > 1",
    );
    assert_eq!(twice.lines().count(), 1, "submitted twice: {twice}");
}

#[test]
fn a_sweep_through_slurm_equals_the_local_one_and_a_killed_orchestrator_reattaches() {
    let c = Cluster::start();
    let want = local_results(&c);

    let dir = workspace(SPEC);
    let out = run_slurm(&c, dir.path());
    common::succeeded(&out);
    assert_eq!(results(&c, dir.path()), want);
    let nodes = c
        .cmd("squeue")
        .args(["-h", "-t", "all", "-o", "%N"])
        .output()
        .unwrap();
    let nodes = String::from_utf8_lossy(&nodes.stdout);
    assert!(
        nodes.contains("n1") && nodes.contains("n2"),
        "both simulated nodes ran jobs: {nodes}"
    );
    submitted_once(&c, dir.path());

    // kill -9 the orchestrator while cluster jobs run, then run again; this
    // time the spec's `executor` section chooses Slurm.
    let dir =
        workspace(&SPEC.replace("defaults:", "executor: { kind: slurm, poll: 1 }\ndefaults:"));
    let mut child = xfer(&c, dir.path())
        .args(["run", "spec.yaml", "--db", "x.sqlite"])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    assert!(
        common::poll_every(
            Duration::from_millis(100),
            || !squeue(&c, "running").is_empty(),
            Duration::from_secs(60)
        ),
        "no job started"
    );
    // Killed once a job has begun (its journal says so), well before it ends.
    common::wait_until(
        || common::journals_with(dir.path(), "\"started\"") > 0,
        Duration::from_secs(60),
    );
    let _ = child.kill();
    let _ = child.wait();
    let alive = squeue(&c, "pending,running");
    assert!(
        !alive.is_empty(),
        "the cluster jobs outlive the orchestrator"
    );
    let out = run_slurm(&c, dir.path());
    common::succeeded(&out);
    submitted_once(&c, dir.path());
    assert_eq!(results(&c, dir.path()), want);
    let plan = xfer(&c, dir.path())
        .args(["plan", "spec.yaml", "--db", "x.sqlite"])
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&plan.stdout).contains("to run: 0"));
}

#[test]
fn a_job_warned_of_its_time_limit_checkpoints_requeues_and_finishes_identically() {
    let c = Cluster::start();
    let spec = "tasks: [right]\ncheckpoints: CK\ndefaults:\n  dqn: { eval_every: 100, eval_episodes: 5, replay_capacity: 2000 }\n  train: { checkpoint_every: 10000 }\nstages:\n  scratch:\n    train: { task: right, iterations: 5000 }\n";
    let clean = workspace(spec);
    assert!(xfer(&c, clean.path())
        .args(["run", "spec.yaml", "--db", "x.sqlite"])
        .output()
        .unwrap()
        .status
        .success());
    let want = results(&c, clean.path());

    let dir = workspace(spec);
    let child = start_slurm(&c, dir.path());
    assert!(common::poll_every(
        Duration::from_millis(100),
        || !squeue(&c, "running").is_empty(),
        Duration::from_secs(60)
    ));
    let id = squeue(&c, "running")[0];
    // What Slurm sends `--signal=B:USR2@N` before the limit, sent once the
    // run is 100 of its 5000 iterations in (its first curve point).
    common::wait_until(
        || common::journals_with(dir.path(), "\"iteration\":100,") > 0,
        Duration::from_secs(60),
    );
    assert!(c
        .cmd("scancel")
        .args(["-b", "-s", "USR2", &id.to_string()])
        .status()
        .unwrap()
        .success());
    let out = child.wait_with_output().unwrap();
    common::succeeded(&out);
    let log = std::fs::read_to_string(
        std::fs::read_dir(dir.path().join("ck"))
            .unwrap()
            .flatten()
            .next()
            .unwrap()
            .path()
            .join(format!("slurm-{id}.out")),
    )
    .unwrap();
    assert!(log.contains("requeueing"), "{log}");
    // It checkpointed where it was warned: a stop checkpoint, journaled as
    // its own kind, which the results tables do not hold.
    assert_eq!(
        common::journals_with(dir.path(), "\"stop_checkpoint\""),
        1,
        "{log}"
    );
    submitted_once(&c, dir.path());
    assert_eq!(
        sql(&c, dir.path(), "SELECT slurm_id FROM submissions")
            .lines()
            .nth(1),
        Some(id.to_string().as_str()),
        "requeued under the same id"
    );
    assert_eq!(results(&c, dir.path()), want);
}

#[test]
fn a_cancelled_job_is_interrupted_and_rerun_and_a_failed_jobs_dependants_are_blocked() {
    let c = Cluster::start();
    // Long enough (~10 s) to be cancelled, or killed, while it runs.
    let spec = "tasks: [right]\ncheckpoints: CK\ndefaults:\n  dqn: { eval_every: 0, replay_capacity: 2000 }\n  train: { checkpoint_every: 100 }\n  evaluate: { episodes: 5 }\nstages:\n  scratch:\n    train: { task: right, iterations: 3000 }\n  check:\n    evaluate: { model: scratch, task: right }\n";
    let dir = workspace(spec);
    let child = start_slurm(&c, dir.path());
    assert!(common::poll_every(
        Duration::from_millis(100),
        || !squeue(&c, "running").is_empty(),
        Duration::from_secs(60)
    ));
    // Cancelled once the run has begun and made its first checkpoint.
    common::wait_until(
        || common::journals_with(dir.path(), "\"iteration\":100,") > 0,
        Duration::from_secs(60),
    );
    let out = xfer(&c, dir.path())
        .args(["cancel", "spec.yaml", "--db", "x.sqlite"])
        .output()
        .unwrap();
    common::succeeded(&out);
    assert!(String::from_utf8_lossy(&out.stdout).contains("cancelled 1 Slurm job(s)"));
    let out = child.wait_with_output().unwrap();
    assert_eq!(
        out.status.code(),
        Some(130),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let states = sql(
        &c,
        dir.path(),
        "SELECT kind, status FROM jobs ORDER BY kind",
    );
    assert_eq!(states, "kind,status\nevaluate,pending\ntrain,interrupted\n");
    let plan = xfer(&c, dir.path())
        .args(["plan", "spec.yaml", "--db", "x.sqlite"])
        .output()
        .unwrap();
    assert!(
        String::from_utf8_lossy(&plan.stdout).contains("(interrupted)"),
        "{}",
        String::from_utf8_lossy(&plan.stdout)
    );
    let out = run_slurm(&c, dir.path());
    common::succeeded(&out);
    assert_eq!(
        sql(&c, dir.path(), "SELECT COUNT(*) FROM evaluations")
            .lines()
            .nth(1),
        Some("1")
    );

    // A job that fails: its dependant is blocked, not left pending on the cluster.
    // (The worker crashes: killed by SIGKILL, as by the OOM killer.)
    let bad = workspace(spec);
    let child = start_slurm(&c, bad.path());
    let needle = bad.path().display().to_string();
    let mut worker = None;
    assert!(common::poll_every(
        Duration::from_millis(100),
        || {
            worker = common::workers_in(&needle).first().copied();
            worker.is_some()
        },
        Duration::from_secs(60)
    ));
    common::wait_until(
        || common::journals_with(bad.path(), "\"started\"") > 0,
        Duration::from_secs(60),
    );
    unsafe { libc::kill(worker.unwrap() as i32, libc::SIGKILL) };
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains("1 job(s) failed") && err.contains("ended FAILED"),
        "{err}"
    );
    assert!(
        squeue(&c, "pending").is_empty(),
        "nothing is left pending on the cluster"
    );
    assert_eq!(
        sql(&c, bad.path(), "SELECT COUNT(*) FROM submissions")
            .lines()
            .nth(1),
        Some("1"),
        "the dependant was never submitted"
    );
}

#[test]
fn a_stopped_cluster_job_is_killed_as_stalled_submitted_again_and_finishes_identically() {
    let c = Cluster::start();
    // Long enough (~10 s) to be stopped after its first journal line.
    let spec = "tasks: [right]\ncheckpoints: CK\ndefaults:\n  dqn: { eval_every: 500, eval_episodes: 5, replay_capacity: 2000 }\n  train: { checkpoint_every: 500 }\nstages:\n  scratch:\n    train: { task: right, iterations: 1500 }\n";
    let clean = workspace(spec);
    assert!(xfer(&c, clean.path())
        .args(["run", "spec.yaml", "--db", "x.sqlite"])
        .output()
        .unwrap()
        .status
        .success());
    let want = results(&c, clean.path());

    let dir = workspace(&format!("{spec}executor: {{ stall_timeout: 5 }}\n"));
    let mut child = start_slurm(&c, dir.path());
    let needle = dir.path().display().to_string();
    let journaled = |d: &Path| {
        std::fs::read_dir(d.join("ck"))
            .into_iter()
            .flatten()
            .flatten()
            .any(|j| {
                std::fs::read_to_string(j.path().join("events.jsonl"))
                    .is_ok_and(|t| t.contains('\n'))
            })
    };
    let mut worker = None;
    assert!(common::poll_every(
        Duration::from_millis(100),
        || {
            worker = common::workers_in(&needle)
                .first()
                .copied()
                .filter(|_| journaled(dir.path()));
            worker.is_some()
        },
        Duration::from_secs(60)
    ));
    let pid = worker.unwrap();
    // As a simulation that never returns: alive, silent.
    unsafe { libc::kill(pid as i32, libc::SIGSTOP) };
    if !common::poll_every(
        Duration::from_millis(100),
        || child.try_wait().unwrap().is_some(),
        Duration::from_secs(300),
    ) {
        let _ = child.kill();
        panic!("the run still waits on the stopped cluster job after 300 s");
    }
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(
        err.contains("STALLED") && err.contains("(limit 6 s); killed and retried"),
        "the limit is 5 s plus the 1 s poll: {err}"
    );
    assert!(
        !Path::new(&format!("/proc/{pid}")).exists(),
        "the stopped worker is still there"
    );
    assert_eq!(
        sql(&c, dir.path(), "SELECT status FROM attempts ORDER BY id"),
        "status\nstalled\ndone\n"
    );
    assert_eq!(
        sql(&c, dir.path(), "SELECT COUNT(*) FROM submissions")
            .lines()
            .nth(1),
        Some("2"),
        "submitted again under a new name"
    );
    assert_eq!(results(&c, dir.path()), want);
}

/// The journal of the only job in `dir`'s checkpoint folder.
fn only_journal(dir: &Path) -> String {
    let jobs: Vec<_> = std::fs::read_dir(dir.join("ck"))
        .into_iter()
        .flatten()
        .flatten()
        .collect();
    assert!(jobs.len() <= 1, "one job");
    jobs.first()
        .and_then(|j| std::fs::read_to_string(j.path().join("events.jsonl")).ok())
        .unwrap_or_default()
}

/// Iterations of the checkpoints a journal records, in order.
fn journaled_checkpoints(journal: &str) -> Vec<u64> {
    journal
        .lines()
        .filter_map(|l| l.strip_prefix("{\"checkpoint\":{\"iteration\":"))
        .filter_map(|l| l.split(',').next()?.parse().ok())
        .collect()
}

#[test]
fn a_restarted_slurm_controller_is_waited_for_and_nothing_is_submitted_twice() {
    let c = Cluster::start();
    let want = local_results(&c);

    let dir = workspace(SPEC);
    let mut child = xfer(&c, dir.path())
        .args(["run", "spec.yaml", "--db", "x.sqlite"])
        .args(SLURM)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let said = common::Said::collect(&mut child);
    assert!(
        common::poll_every(
            Duration::from_millis(100),
            || !squeue(&c, "running").is_empty(),
            Duration::from_secs(60)
        ),
        "no job started"
    );
    // The scratch runs go on without a controller; their 100-iteration
    // checkpoints make the fine-tunes ready, and those cannot be submitted.
    c.stop_controller();
    said.wait_for("cannot poll Slurm", Duration::from_secs(120));
    said.wait_for(
        "the Slurm controller does not answer (submitting)",
        Duration::from_secs(180),
    );
    assert!(
        child.try_wait().unwrap().is_none(),
        "the run must wait, not end:\n{}",
        said.text()
    );
    c.start_controller();
    let status = child.wait().unwrap();
    let err = said.finish();
    assert!(status.success(), "{err}");
    assert!(
        err.contains("answers again after") && !err.contains("job(s) failed"),
        "{err}"
    );
    submitted_once(&c, dir.path());
    assert_eq!(
        sql(
            &c,
            dir.path(),
            "SELECT status, COUNT(*) FROM attempts GROUP BY status"
        ),
        "status,COUNT(*)\ndone,8\n",
        "no attempt was failed or made twice"
    );
    assert_eq!(results(&c, dir.path()), want);
}

#[test]
fn a_lost_node_requeues_its_job_which_resumes_from_its_last_checkpoint_and_finishes_identically() {
    // A node whose slurmd is silent for 5 s is marked down, and its jobs requeued.
    let c = Cluster::start_with(5);
    let spec = "tasks: [right]\ncheckpoints: CK\ndefaults:\n  dqn: { eval_every: 500, eval_episodes: 5, replay_capacity: 2000 }\n  train: { checkpoint_every: 500 }\nstages:\n  scratch:\n    train: { task: right, iterations: 2000 }\n";
    let clean = workspace(spec);
    assert!(xfer(&c, clean.path())
        .args(["run", "spec.yaml", "--db", "x.sqlite"])
        .output()
        .unwrap()
        .status
        .success());
    let want = results(&c, clean.path());

    let dir = workspace(spec);
    // The stall limit well above the time Slurm takes to declare the node
    // lost, so that it is the node's loss this test sees.
    let mut child = xfer(&c, dir.path())
        .args([
            "run",
            "spec.yaml",
            "--db",
            "x.sqlite",
            "--stall-timeout",
            "600",
        ])
        .args(SLURM)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let said = common::Said::collect(&mut child);
    // Frozen the moment its first checkpoint is journaled, so that it cannot
    // finish before the node is lost (a fast machine trains the rest in a second).
    let needle = dir.path().display().to_string();
    assert!(
        common::poll(
            || {
                let seen = !journaled_checkpoints(&only_journal(dir.path())).is_empty();
                if seen {
                    for pid in common::workers_in(&needle) {
                        unsafe { libc::kill(pid as i32, libc::SIGSTOP) };
                    }
                }
                seen
            },
            Duration::from_secs(120)
        ),
        "no checkpoint was journaled:\n{}",
        said.text()
    );
    let id = squeue(&c, "running")[0];
    let lost = c.lose_node_of(id);
    let before = journaled_checkpoints(&only_journal(dir.path()));
    let status = child.wait().unwrap();
    let err = said.finish();
    assert!(status.success(), "{err}");
    assert!(
        err.contains(&format!("Slurm job {id} (scratch")) && err.contains("was requeued by Slurm"),
        "{err}"
    );
    let nodes = c
        .cmd("squeue")
        .args(["-h", "-t", "all", "-j", &id.to_string(), "-o", "%N"])
        .output()
        .unwrap();
    let node = String::from_utf8_lossy(&nodes.stdout).trim().to_owned();
    assert!(
        !node.is_empty() && node != lost,
        "it ran again on another node: {node}"
    );
    // It resumed from its last checkpoint: none of those was written twice.
    let journal = only_journal(dir.path());
    assert_eq!(journal.matches("{\"started\":").count(), 2, "{journal}");
    let after = journaled_checkpoints(&journal);
    assert_eq!(after[..before.len()], before[..], "{journal}");
    assert!(
        after[before.len()..]
            .iter()
            .all(|i| i > before.last().unwrap()),
        "it resumed after @{}: {after:?}",
        before.last().unwrap()
    );
    assert_eq!(
        sql(&c, dir.path(), "SELECT COUNT(*) FROM submissions")
            .lines()
            .nth(1),
        Some("1"),
        "requeued under the same id, not submitted again"
    );
    assert_eq!(results(&c, dir.path()), want);

    // With no requeue allowed, the same loss fails the job, saying why and what to do.
    c.restore_node(&lost);
    let strict = workspace(spec);
    let mut child = xfer(&c, strict.path())
        .args([
            "run",
            "spec.yaml",
            "--db",
            "x.sqlite",
            "--max-requeues",
            "0",
        ])
        .args(SLURM)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let said = common::Said::collect(&mut child);
    assert!(
        common::poll_every(
            Duration::from_millis(100),
            || !journaled_checkpoints(&only_journal(strict.path())).is_empty(),
            Duration::from_secs(120)
        ),
        "no checkpoint was journaled:\n{}",
        said.text()
    );
    let id = squeue(&c, "running")[0];
    c.lose_node_of(id);
    let status = child.wait().unwrap();
    let err = said.finish();
    assert_eq!(status.code(), Some(1), "{err}");
    assert!(
        err.contains("was requeued more than max_requeues (0) times")
            && err.contains("raise --max-requeues"),
        "{err}"
    );
    // Once allowed, one run resumes it and finishes identically.
    let out = run_slurm(&c, strict.path());
    common::succeeded(&out);
    assert_eq!(results(&c, strict.path()), want);
}
