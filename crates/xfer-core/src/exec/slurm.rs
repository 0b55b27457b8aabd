//! The Slurm executor: each job is one `sbatch` of a small wrapper that runs
//! `xfer worker` on the job's file, on a shared filesystem; what the job
//! produces reaches the orchestrator through its journal, never through a
//! connection to the node. Status comes from `squeue` (one call for all jobs,
//! at most every `poll_s` seconds), so it works with accounting disabled;
//! the wrapper also writes its exit code next to the journal for when the
//! cluster has already forgotten the job.
//!
//! Only ready jobs are submitted (as Snakemake's executor does), rather than
//! the whole DAG with `--dependency=afterok:`: readiness here is "the
//! upstream run has journaled the checkpoint I need", which happens in the
//! middle of the upstream's Slurm job and which `afterok` cannot express; and
//! it avoids the traps of dependencies (an unknown or purged id counts as
//! satisfied; a failed parent leaves children pending forever without
//! `--kill-on-invalid-dep`). The price is that the orchestrator must be
//! running for new jobs to start; it can die or detach at any time, and the
//! next `xfer run` reattaches.
//!
//! Every submission is stored before `sbatch` runs (by name) and again with
//! its id after, so a crash in between is found by name; reattaching checks
//! the name, since ids are reused. Time limits: jobs are submitted with
//! `--signal=B:USR2@signal_s`; the wrapper forwards it to the worker as
//! SIGINT, the worker checkpoints and exits 130, and the wrapper requeues
//! the job (same id, `--open-mode=append` keeps its output) at most
//! `max_requeues` times; the requeued job resumes from its checkpoint exactly
//! as a local resume does. `scancel` sends SIGTERM, which the worker handles
//! like SIGINT; such a job is recorded as interrupted and rerun next time.
//!
//! Stalls: while Slurm says a job is RUNNING, growth of its journal or of its
//! output file (the worker's progress lines) is its progress. One that shows
//! none for its stall limit plus the poll interval is killed, recorded as
//! stalled and submitted again by the scheduler, counted against its
//! `stall.retries`. Time spent pending or suspended does not count. The kill
//! is SIGKILL to the batch shell (`scancel --signal=KILL --batch`), after
//! which Slurm kills the rest: a plain `scancel` would send SIGCONT and
//! SIGTERM first, and a stopped worker would wake and checkpoint where it
//! hung, leaving a checkpoint an uninterrupted run does not have.
//!
//! A controller that does not answer (restarting, or overloaded) is waited
//! for: `squeue` is polled again with a growing pause (at most 30 s),
//! journals are still read meanwhile, and a job whose state is unknown is
//! neither failed nor blamed for silence; `sbatch` is retried for up to
//! `CONTROLLER_WAIT`, looking the submission up by name before each new try,
//! so a submission that went through before the error is not made twice.
//! A lost node: Slurm requeues the job (`--requeue`), which resumes from its
//! last checkpoint under the same id; the wrapper counts it
//! (`SLURM_RESTART_COUNT`) against `max_requeues` like a time-limit requeue.
use std::collections::HashMap;
use std::io::{Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::Sender;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use super::event::{Exit, JobEvent};
use super::journal::{self, Entry};
use super::scheduler::{write_job_file, Backend, Msg, WorkItem};
use super::stall::Watch;
use crate::plan::JobId;

/// How jobs are submitted: the spec's `executor` section (or the command line's).
pub use crate::spec::model::SlurmOptions;

/// A submission the store knows of and has not seen end.
#[derive(Clone, Debug, PartialEq)]
pub struct OpenSubmission {
    pub job: JobId,
    pub name: String,
    pub slurm_id: Option<u64>,
}

/// A job the poller watches.
struct Tracked {
    item: WorkItem,
    /// The submission's name: an id Slurm reuses for another job is not ours.
    name: String,
    slot: usize,
    slurm_id: u64,
    running: bool,
    finished: bool,
    missing: u32,
    since: Instant,
    /// The progress clock, running while Slurm says RUNNING.
    watch: Option<Watch>,
    /// The output file's length at the last poll.
    output_len: u64,
    /// How long it had been silent when it was killed for it, and its limit.
    stalled: Option<(Duration, Duration)>,
    /// Slurm's state at the last poll that answered.
    state: String,
}

impl Tracked {
    fn new(item: WorkItem, name: String, slot: usize, slurm_id: u64) -> Tracked {
        Tracked {
            item,
            name,
            slot,
            slurm_id,
            running: false,
            finished: false,
            missing: 0,
            since: Instant::now(),
            watch: None,
            output_len: 0,
            stalled: None,
            state: String::new(),
        }
    }
}

/// Slurm's view of one job.
#[derive(Clone, Debug, PartialEq)]
struct Seen {
    name: String,
    state: String,
}

/// Runs a Slurm client command with the environment as given (SLURM_CONF).
fn slurm(cmd: &str, args: &[String]) -> Result<String, String> {
    // sbatch exports our environment to the job; the store's URL stays here.
    let out = Command::new(cmd)
        .args(args)
        .env_remove("DATABASE_URL")
        .output()
        .map_err(|e| {
            format!("cannot run `{cmd}`: {e} (hint: is Slurm's client installed and on PATH?)")
        })?;
    if out.status.success() {
        Ok(String::from_utf8_lossy(&out.stdout).into_owned())
    } else {
        Err(format!(
            "`{cmd} {}` failed: {}",
            args.join(" "),
            String::from_utf8_lossy(&out.stderr).trim()
        ))
    }
}

/// How long a controller that does not answer is waited for, by `sbatch`
/// and by reattaching, before the job (or the run) fails saying so.
pub const CONTROLLER_WAIT: Duration = Duration::from_secs(600);

/// The longest pause between two tries while the controller does not answer.
const MAX_PAUSE: Duration = Duration::from_secs(30);

/// The exit code of a wrapper that refuses to run a job requeued more than
/// `max_requeues` times (EX_TEMPFAIL).
const REQUEUED_TOO_OFTEN: &str = "75";

/// Whether a Slurm client's failure says the controller did not answer
/// (restarting, down, overloaded) rather than that the request was wrong.
fn unreachable(error: &str) -> bool {
    [
        "Unable to contact slurm controller",
        "Socket timed out",
        "Connection refused",
        "Connection reset",
        "connect failure",
        "Communication connection failure",
        "Zero Bytes were transmitted",
        "Slurm backup controller in standby mode",
        "Resource temporarily unavailable",
        "Slurmctld not responding",
    ]
    .iter()
    .any(|m| error.contains(m))
}

/// Runs `call` until it succeeds, fails for another reason than an
/// unreachable controller, `stop` is set, or `CONTROLLER_WAIT` has passed;
/// says once that it waits and, if it did, when the controller answered.
fn patiently<T>(
    what: &str,
    stop: &AtomicBool,
    mut call: impl FnMut() -> Result<T, String>,
) -> Result<T, String> {
    let start = Instant::now();
    let mut pause = Duration::from_secs(1);
    let mut said = false;
    loop {
        match call() {
            Ok(v) => {
                if said {
                    eprintln!(
                        "xfer: the Slurm controller answers again after {:.0} s ({what}); carrying on",
                        start.elapsed().as_secs_f64()
                    );
                }
                return Ok(v);
            }
            Err(e) if !unreachable(&e) => return Err(e),
            Err(e) => {
                if start.elapsed() >= CONTROLLER_WAIT {
                    return Err(format!(
                        "the Slurm controller did not answer for {} min ({what}): {e}\n  (hint: check `sinfo` and the controller's log; once it answers, `xfer run` again carries on and submits nothing twice)",
                        CONTROLLER_WAIT.as_secs() / 60
                    ));
                }
                if stop.load(Ordering::SeqCst) {
                    return Err(format!(
                        "interrupted while waiting for the Slurm controller ({what}): {e}"
                    ));
                }
                if !said {
                    said = true;
                    eprintln!(
                        "xfer: the Slurm controller does not answer ({what}): {e}; waiting, and trying again for up to {} min",
                        CONTROLLER_WAIT.as_secs() / 60
                    );
                }
                // Sleep in short steps, so a Ctrl-C is not kept waiting.
                let until = Instant::now() + pause;
                while Instant::now() < until && !stop.load(Ordering::SeqCst) {
                    std::thread::sleep(Duration::from_millis(100));
                }
                pause = (pause * 2).min(MAX_PAUSE);
            }
        }
    }
}

/// `squeue` for these ids: id → (name, state). Ids Slurm no longer knows are absent.
fn squeue(ids: &[u64]) -> Result<HashMap<u64, Seen>, String> {
    if ids.is_empty() {
        return Ok(HashMap::new());
    }
    let list = ids.iter().map(u64::to_string).collect::<Vec<_>>().join(",");
    let args = vec![
        "-h".into(),
        "-t".into(),
        "all".into(),
        "-j".into(),
        list,
        "-o".into(),
        "%i|%j|%T".into(),
    ];
    let text = match slurm("squeue", &args) {
        Ok(t) => t,
        // `squeue -j` fails when none of the ids is known any more.
        Err(e) if e.contains("Invalid job id") => String::new(),
        Err(e) => return Err(e),
    };
    Ok(parse_squeue(&text))
}

fn parse_squeue(text: &str) -> HashMap<u64, Seen> {
    text.lines()
        .filter_map(|l| {
            let mut f = l.trim().splitn(3, '|');
            let id = f.next()?.parse().ok()?;
            Some((
                id,
                Seen {
                    name: f.next()?.to_owned(),
                    state: f.next()?.trim().to_owned(),
                },
            ))
        })
        .collect()
}

/// Ids of live jobs with this name.
fn by_name(name: &str) -> Result<Vec<u64>, String> {
    let text = slurm(
        "squeue",
        &[
            "-h".into(),
            "-t".into(),
            "all".into(),
            "-n".into(),
            name.into(),
            "-o".into(),
            "%i".into(),
        ],
    )?;
    Ok(text.lines().filter_map(|l| l.trim().parse().ok()).collect())
}

fn terminal(state: &str) -> bool {
    matches!(
        state,
        "COMPLETED"
            | "CANCELLED"
            | "FAILED"
            | "TIMEOUT"
            | "NODE_FAIL"
            | "PREEMPTED"
            | "BOOT_FAIL"
            | "DEADLINE"
            | "OUT_OF_MEMORY"
            | "SPECIAL_EXIT"
            | "REVOKED"
    )
}

/// The wrapper script: runs the worker, forwards the time-limit warning to
/// it as SIGINT (`--signal=B:` reaches only this shell) and requeues after
/// its checkpoint, forwards SIGTERM, and writes its exit code.
fn wrapper(exe: &Path, job_file: &Path, dir: &Path, max_requeues: u32) -> String {
    let q = |p: &Path| format!("'{}'", p.display().to_string().replace('\'', "'\\''"));
    format!(
        r#"#!/bin/bash
# Written by xfer for one job: runs its worker under Slurm.
exe={exe}
job={job}
dir={dir}
warned=0
pid=
# Traps first, so a signal during start-up is not lost. The warning is
# forwarded as SIGTERM (background jobs of a script ignore SIGINT until the
# worker installs its handler; the worker treats both alike).
trap 'warned=1; [ -n "$pid" ] && kill -TERM $pid 2>/dev/null' USR2
trap '[ -n "$pid" ] && kill -TERM $pid 2>/dev/null' TERM INT
# Requeued (a lost node, preemption, a time limit) more often than allowed.
if [ "${{SLURM_RESTART_COUNT:-0}}" -gt {max} ]; then
  echo "xfer: Slurm requeued this job ${{SLURM_RESTART_COUNT}} times, more than max_requeues ({max}); not running it again" >&2
  echo {too_often} > "$dir/slurm-$SLURM_JOB_ID.exit.tmp" && mv "$dir/slurm-$SLURM_JOB_ID.exit.tmp" "$dir/slurm-$SLURM_JOB_ID.exit"
  exit {too_often}
fi
"$exe" worker "$job" &
pid=$!
# `wait` returns early when a trapped signal arrives; a zombie still answers
# kill -0; bash keeps a reaped child's status for the last `wait`.
while kill -0 $pid 2>/dev/null; do wait $pid; done
wait $pid; rc=$?
if [ $warned = 1 ] && [ $rc = {interrupted} ] && [ "${{SLURM_RESTART_COUNT:-0}}" -lt {max} ]; then
  echo "xfer: time limit near; checkpointed; requeueing" >&2
  scontrol requeue "$SLURM_JOB_ID" && exit 0
fi
echo $rc > "$dir/slurm-$SLURM_JOB_ID.exit.tmp" && mv "$dir/slurm-$SLURM_JOB_ID.exit.tmp" "$dir/slurm-$SLURM_JOB_ID.exit"
exit $rc
"#,
        exe = q(exe),
        job = q(job_file),
        dir = q(dir),
        max = max_requeues,
        interrupted = crate::exit::INTERRUPTED,
        too_often = REQUEUED_TOO_OFTEN,
    )
}

/// The last few kilobytes of a job's Slurm output file.
fn output_tail(dir: &Path, id: u64) -> String {
    let Ok(mut f) = std::fs::File::open(dir.join(format!("slurm-{id}.out"))) else {
        return String::new();
    };
    let len = f.metadata().map(|m| m.len()).unwrap_or(0);
    let _ = f.seek(SeekFrom::Start(len.saturating_sub(8192)));
    let mut s = String::new();
    let _ = f.take(8192).read_to_string(&mut s);
    // Progress lines are for liveness; keep what a person would read.
    s.lines()
        .filter(|l| !l.starts_with('{'))
        .collect::<Vec<_>>()
        .join("\n")
}

/// The Slurm backend.
pub struct Slurm {
    opts: SlurmOptions,
    exe: PathBuf,
    /// Distinguishes this database's jobs from other sweeps on the cluster.
    tag: String,
    /// Submissions each job had before this sweep (names count them).
    previous: HashMap<JobId, usize>,
    tracked: Arc<Mutex<HashMap<JobId, Tracked>>>,
    attached: Vec<JobId>,
    /// Set by `interrupt`, and by Ctrl-C or SIGTERM directly, so that a
    /// wait for an unanswering controller ends at once.
    stop: Arc<AtomicBool>,
    signals: Vec<signal_hook::SigId>,
    poller: Option<std::thread::JoinHandle<()>>,
}

impl Slurm {
    pub fn new(
        opts: SlurmOptions,
        exe: &Path,
        tag: &str,
        previous: HashMap<JobId, usize>,
    ) -> Slurm {
        let stop = Arc::new(AtomicBool::new(false));
        let signals = [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM]
            .into_iter()
            .filter_map(|sig| signal_hook::flag::register(sig, Arc::clone(&stop)).ok())
            .collect();
        Slurm {
            opts,
            exe: exe.to_owned(),
            tag: tag.to_owned(),
            previous,
            tracked: Arc::default(),
            attached: Vec::new(),
            stop,
            signals,
            poller: None,
        }
    }

    /// Reattaches to submissions still alive on the cluster: an unrecorded id
    /// is looked up by name; a recorded one is checked against its name
    /// (ids are reused). Returns the updates to store (ids found by name) and
    /// the submissions that are gone.
    pub fn reattach(
        &mut self,
        open: &[OpenSubmission],
        items: &HashMap<JobId, WorkItem>,
    ) -> Result<(Vec<OpenSubmission>, Vec<OpenSubmission>), String> {
        let mut found = Vec::new();
        let mut gone = Vec::new();
        let mut alive = Vec::new();
        let stop = Arc::clone(&self.stop);
        for s in open {
            let id = match s.slurm_id {
                Some(id) => Some(id),
                None => {
                    let ids = patiently("looking up a submission", &stop, || by_name(&s.name))?;
                    let id = ids.into_iter().max();
                    if let Some(id) = id {
                        found.push(OpenSubmission {
                            slurm_id: Some(id),
                            ..s.clone()
                        });
                    }
                    id
                }
            };
            match id {
                Some(id) => alive.push((s.clone(), id)),
                None => gone.push(s.clone()),
            }
        }
        let ids = alive.iter().map(|(_, id)| *id).collect::<Vec<_>>();
        let seen = patiently("reattaching", &stop, || squeue(&ids))?;
        let mut tracked = self.tracked.lock().unwrap_or_else(|p| p.into_inner());
        for (s, id) in alive {
            let ours = seen
                .get(&id)
                .filter(|v| v.name == s.name && !terminal(&v.state));
            match (ours, items.get(&s.job)) {
                (Some(v), Some(item)) if !tracked.contains_key(&s.job) => {
                    let _ = v;
                    // `running: false`, so the poller records the attempt when it sees it run.
                    tracked.insert(
                        s.job.clone(),
                        Tracked::new(item.clone(), s.name.clone(), usize::MAX, id),
                    );
                    self.attached.push(s.job.clone());
                }
                // Alive but not wanted by this plan (e.g. already done): leave it running.
                (Some(_), None) => {}
                _ => gone.push(OpenSubmission {
                    slurm_id: Some(id),
                    ..s
                }),
            }
        }
        Ok((found, gone))
    }

    fn submit(&self, item: &WorkItem, name: &str) -> Result<u64, String> {
        let file = write_job_file(&item.dir, &item.job)
            .map_err(|e| format!("cannot write the job file in {}: {e}", item.dir.display()))?;
        let script = item.dir.join("slurm.sh");
        std::fs::write(
            &script,
            wrapper(&self.exe, &file, &item.dir, self.opts.max_requeues),
        )
        .map_err(|e| format!("cannot write {}: {e}", script.display()))?;
        let o = &self.opts;
        let mut args: Vec<String> = vec![
            "--parsable".into(),
            format!("--job-name={name}"),
            format!("--chdir={}", item.dir.display()),
            format!("--output={}/slurm-%j.out", item.dir.display()),
            "--open-mode=append".into(),
            "--requeue".into(),
            format!("--signal=B:USR2@{}", o.signal_s),
            format!("--cpus-per-task={}", o.cpus),
        ];
        for (flag, v) in [
            ("--partition", &o.partition),
            ("--time", &o.time),
            ("--mem", &o.mem),
            ("--account", &o.account),
        ] {
            if let Some(v) = v {
                args.push(format!("{flag}={v}"));
            }
        }
        args.extend(o.extra.iter().cloned());
        args.push(script.display().to_string());
        // sbatch may report a failure for a job it did submit ("Socket timed
        // out"), so after a failure the name is looked up before any new try.
        let mut tried = false;
        patiently("submitting", &self.stop, || {
            if tried {
                if let Some(id) = by_name(name)?.into_iter().max() {
                    return Ok(id);
                }
            }
            tried = true;
            match slurm("sbatch", &args) {
                Ok(out) => out
                    .trim()
                    .split(';')
                    .next()
                    .and_then(|s| s.parse().ok())
                    .ok_or_else(|| format!("sbatch printed no job id: `{}`", out.trim())),
                Err(e) if unreachable(&e) => Err(e),
                Err(e) => by_name(name)
                    .ok()
                    .and_then(|ids| ids.into_iter().max())
                    .ok_or(e),
            }
        })
    }

    fn start_poller(&mut self, tx: &Sender<Msg>) {
        if self.poller.is_some() {
            return;
        }
        let (tracked, stop, tx, every, max_requeues) = (
            Arc::clone(&self.tracked),
            Arc::clone(&self.stop),
            tx.clone(),
            Duration::from_secs_f64(self.opts.poll_s.max(1.0)),
            self.opts.max_requeues,
        );
        self.poller = Some(std::thread::spawn(move || {
            let mut last = Instant::now() - every;
            // While squeue fails: since when, and the pause before the next try.
            let mut outage: Option<Instant> = None;
            let mut pause = every;
            while !stop.load(Ordering::SeqCst) {
                if last.elapsed() < pause {
                    std::thread::sleep(Duration::from_millis(50));
                    continue;
                }
                last = Instant::now();
                let ids: Vec<u64> = tracked
                    .lock()
                    .unwrap_or_else(|p| p.into_inner())
                    .values()
                    .map(|t| t.slurm_id)
                    .collect();
                // Unknown while the controller does not answer: journals are
                // still read, and no job is failed or blamed for silence.
                let seen = match squeue(&ids) {
                    // Nothing asked: says nothing of the controller.
                    Ok(s) if ids.is_empty() => Some(s),
                    Ok(s) => {
                        if let Some(since) = outage.take() {
                            eprintln!(
                                "xfer: the Slurm controller answers again after {:.0} s (polling); carrying on",
                                since.elapsed().as_secs_f64()
                            );
                        }
                        pause = every;
                        Some(s)
                    }
                    Err(e) => {
                        if outage.is_none() {
                            outage = Some(Instant::now());
                            eprintln!(
                                "xfer: cannot poll Slurm: {e}; cluster jobs keep running, and their journals are still read; polling again with a growing pause (at most {} s)",
                                MAX_PAUSE.as_secs()
                            );
                        }
                        pause = (pause * 2).min(MAX_PAUSE);
                        None
                    }
                };
                let mut events = Vec::new();
                let mut tracked = tracked.lock().unwrap_or_else(|p| p.into_inner());
                let mut ended = Vec::new();
                for (job, t) in tracked.iter_mut() {
                    let mut progressed = false;
                    match journal::read(&t.item.dir, t.item.offset) {
                        Ok(batch) if batch.to != t.item.offset || batch.from != t.item.offset => {
                            t.finished |= batch
                                .entries
                                .iter()
                                .any(|e| matches!(e, Entry::Finished { .. }));
                            t.item.offset = batch.to;
                            events.push(JobEvent::Journal {
                                job: job.clone(),
                                batch,
                            });
                            progressed = true;
                        }
                        Ok(_) => {}
                        Err(e) => eprintln!("xfer: {e}"),
                    }
                    let output_len =
                        std::fs::metadata(t.item.dir.join(format!("slurm-{}.out", t.slurm_id)))
                            .map_or(0, |m| m.len());
                    progressed |= output_len != t.output_len;
                    t.output_len = output_len;
                    // The wrapper's exit file, when there is one, says how it ended;
                    // else Slurm's state, for a job that still has our name.
                    let exit = std::fs::read_to_string(
                        t.item.dir.join(format!("slurm-{}.exit", t.slurm_id)),
                    )
                    .ok()
                    .map(|s| s.trim().to_owned());
                    if exit.is_none() && seen.is_none() {
                        // State unknown: the stall clock starts again once it is known.
                        t.watch = None;
                        continue;
                    }
                    let slurm_says = seen
                        .as_ref()
                        .and_then(|s| s.get(&t.slurm_id))
                        .filter(|v| v.name == t.name);
                    let state = match (exit, slurm_says) {
                        (Some(rc), _) if rc == "0" => Some("COMPLETED".to_owned()),
                        (Some(rc), _) if rc == "130" || rc == "143" => Some("CANCELLED".to_owned()),
                        (Some(rc), _) if rc == REQUEUED_TOO_OFTEN => {
                            Some("REQUEUED_TOO_OFTEN".to_owned())
                        }
                        (Some(_), _) => Some("FAILED".to_owned()),
                        (None, Some(v)) => {
                            t.missing = 0;
                            // Killed before its wrapper could write: Slurm's word, once final.
                            Some(v.state.clone())
                        }
                        (None, None) => {
                            t.missing += 1;
                            (t.missing >= 3).then(|| "VANISHED".to_owned())
                        }
                    };
                    let Some(state) = state else { continue };
                    if t.state == "RUNNING"
                        && matches!(state.as_str(), "PENDING" | "REQUEUED" | "REQUEUE_HOLD")
                    {
                        // Slurm put it back (its node was lost, or it was preempted).
                        eprintln!(
                            "xfer: Slurm job {} ({}) was requeued by Slurm (its node was lost, or it was preempted); it resumes from its last checkpoint (at most max_requeues = {max_requeues} times)",
                            t.slurm_id, t.item.label
                        );
                    }
                    t.state = state.clone();
                    if (state == "RUNNING" || state == "COMPLETING" || terminal(&state))
                        && !t.running
                    {
                        t.running = true;
                        events.push(JobEvent::Started {
                            job: job.clone(),
                            worker: t.slot,
                            label: t.item.label.clone(),
                        });
                    }
                    // The stall clock runs only while the job runs (not pending, requeued or suspended).
                    let now = Instant::now();
                    match (&mut t.watch, state.as_str()) {
                        (None, "RUNNING") => {
                            t.watch = Some(Watch::start(t.item.stall.limit + every, now))
                        }
                        (Some(w), "RUNNING") if progressed => w.progress(now),
                        (Some(_), "RUNNING") => {}
                        _ => t.watch = None,
                    }
                    if let (Some(w), None) = (&t.watch, t.stalled) {
                        if let Some(silent) = w.stalled(now) {
                            let args = vec![
                                "--signal=KILL".to_owned(),
                                "--batch".to_owned(),
                                t.slurm_id.to_string(),
                            ];
                            match slurm("scancel", &args) {
                                Ok(_) => t.stalled = Some((silent, w.limit)),
                                Err(e) => eprintln!(
                                    "xfer: cannot kill stalled Slurm job {} (will retry): {e}",
                                    t.slurm_id
                                ),
                            }
                        }
                    }
                    if terminal(&state) || state == "VANISHED" || state == "REQUEUED_TOO_OFTEN" {
                        // Whatever it journaled last.
                        if let Ok(batch) = journal::read(&t.item.dir, t.item.offset) {
                            if batch.to != t.item.offset || batch.from != t.item.offset {
                                t.finished |= batch
                                    .entries
                                    .iter()
                                    .any(|e| matches!(e, Entry::Finished { .. }));
                                t.item.offset = batch.to;
                                events.push(JobEvent::Journal {
                                    job: job.clone(),
                                    batch,
                                });
                            }
                        }
                        let exit = if t.finished {
                            Exit::Done
                        } else if let Some((silent, limit)) = t.stalled {
                            Exit::Stalled {
                                silent_s: silent.as_secs_f64(),
                                limit_s: limit.as_secs_f64(),
                                retried: false,
                            }
                        } else if matches!(
                            state.as_str(),
                            "CANCELLED" | "PREEMPTED" | "TIMEOUT" | "DEADLINE"
                        ) {
                            Exit::Interrupted
                        } else if state == "REQUEUED_TOO_OFTEN" {
                            Exit::Failed(format!(
                                "Slurm job {} was requeued more than max_requeues ({max_requeues}) times (a lost node, preemption or a time limit each time), so it was not run again\n  (hint: `xfer run` again submits it anew and it resumes from its last checkpoint; raise --max-requeues to allow more)",
                                t.slurm_id
                            ))
                        } else if state == "NODE_FAIL" {
                            Exit::Failed(format!(
                                "Slurm job {} lost its node (NODE_FAIL) and Slurm did not requeue it\n  (hint: `xfer run` again submits it anew and it resumes from its last checkpoint)",
                                t.slurm_id
                            ))
                        } else {
                            Exit::Failed(format!(
                                "Slurm job {} ended {state} without finishing",
                                t.slurm_id
                            ))
                        };
                        let stderr = output_tail(&t.item.dir, t.slurm_id);
                        events.push(JobEvent::Exited {
                            job: job.clone(),
                            exit,
                            seconds: t.since.elapsed().as_secs_f64(),
                            stderr,
                        });
                        ended.push(job.clone());
                    }
                }
                for j in ended {
                    tracked.remove(&j);
                }
                drop(tracked);
                for e in events {
                    if tx.send(Msg::Event(e)).is_err() {
                        return;
                    }
                }
            }
        }));
    }
}

impl Drop for Slurm {
    fn drop(&mut self) {
        for sig in self.signals.drain(..) {
            signal_hook::low_level::unregister(sig);
        }
        self.stop.store(true, Ordering::SeqCst);
        if let Some(p) = self.poller.take() {
            let _ = p.join();
        }
    }
}

impl Backend for Slurm {
    fn slots(&self) -> usize {
        self.opts.max_jobs.max(1)
    }

    fn attached(&self) -> Vec<JobId> {
        self.attached.clone()
    }

    fn begin(&mut self, tx: &Sender<Msg>) {
        // A Ctrl-C before the walk listened for signals (while reattaching).
        if self.stop.load(Ordering::SeqCst) {
            let _ = tx.send(Msg::Signal);
        }
        self.start_poller(tx);
    }

    fn launch(
        &mut self,
        item: WorkItem,
        slot: usize,
        tx: &Sender<Msg>,
        on_event: &mut dyn FnMut(&JobEvent) -> bool,
    ) {
        let n = self.previous.entry(item.id.clone()).or_insert(0);
        let name = format!("xfer-{}-{}-{}", item.id, self.tag, *n);
        *n += 1;
        if !on_event(&JobEvent::Submitted {
            job: item.id.clone(),
            name: name.clone(),
            slurm_id: None,
        }) {
            let error =
                "the submission could not be recorded in the database; nothing was submitted"
                    .to_owned();
            let _ = tx.send(Msg::Event(JobEvent::Exited {
                job: item.id,
                exit: Exit::Failed(error),
                seconds: 0.0,
                stderr: String::new(),
            }));
            return;
        }
        match self.submit(&item, &name) {
            Ok(id) => {
                on_event(&JobEvent::Submitted {
                    job: item.id.clone(),
                    name: name.clone(),
                    slurm_id: Some(id),
                });
                let t = Tracked::new(item.clone(), name, slot, id);
                self.tracked
                    .lock()
                    .unwrap_or_else(|p| p.into_inner())
                    .insert(item.id.clone(), t);
            }
            Err(e) => {
                // Interrupted while the controller did not answer: not the job's failure.
                let exit = if self.stop.load(Ordering::SeqCst) {
                    Exit::Interrupted
                } else {
                    Exit::Failed(e)
                };
                let _ = tx.send(Msg::Event(JobEvent::Exited {
                    job: item.id,
                    exit,
                    seconds: 0.0,
                    stderr: String::new(),
                }));
            }
        }
    }

    /// Ctrl-C detaches: the jobs keep running, and `xfer run` reattaches.
    fn interrupt(&mut self, _: u32) -> bool {
        self.stop.store(true, Ordering::SeqCst);
        true
    }
}

/// Cancels these submissions (`scancel`), after checking each id still has
/// its name; a submission whose id was never recorded is looked up by name.
/// Returns the ids cancelled and the names now known to have ended
/// (cancelled, or gone from the cluster).
pub fn cancel(open: &[OpenSubmission]) -> Result<(Vec<u64>, Vec<String>), String> {
    let never = AtomicBool::new(false);
    let mut with_ids = Vec::new();
    for s in open {
        match s.slurm_id {
            Some(id) => with_ids.push((s, id)),
            None => with_ids.extend(
                patiently("looking up a submission", &never, || by_name(&s.name))?
                    .into_iter()
                    .map(|id| (s, id)),
            ),
        }
    }
    let ids = with_ids.iter().map(|(_, id)| *id).collect::<Vec<_>>();
    let seen = patiently("listing the sweep's jobs", &never, || squeue(&ids))?;
    let mine: Vec<(&OpenSubmission, u64)> = with_ids
        .iter()
        .filter(|(s, id)| {
            seen.get(id)
                .is_some_and(|v| v.name == s.name && !terminal(&v.state))
        })
        .copied()
        .collect();
    if !mine.is_empty() {
        slurm(
            "scancel",
            &mine
                .iter()
                .map(|(_, id)| id.to_string())
                .collect::<Vec<_>>(),
        )?;
    }
    let alive: Vec<&str> = mine.iter().map(|(s, _)| s.name.as_str()).collect();
    // Cancelled ones end when the running sweep (or the next) sees them go;
    // the rest are gone already.
    let ended = open
        .iter()
        .filter(|s| !alive.contains(&s.name.as_str()))
        .map(|s| s.name.clone())
        .chain(alive.iter().map(|n| n.to_string()))
        .collect();
    Ok((mine.iter().map(|(_, id)| *id).collect(), ended))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn squeue_lines_parse_and_terminal_states_are_known() {
        let seen = parse_squeue("12|xfer-ab-1-0|RUNNING\n13|other|COMPLETED\n\ngarbage\n");
        assert_eq!(seen.len(), 2);
        assert_eq!(
            seen[&12],
            Seen {
                name: "xfer-ab-1-0".into(),
                state: "RUNNING".into()
            }
        );
        assert!(
            terminal("COMPLETED")
                && terminal("CANCELLED")
                && !terminal("PENDING")
                && !terminal("COMPLETING")
        );
    }

    #[test]
    fn the_wrapper_quotes_paths_and_bounds_requeues() {
        let w = wrapper(
            Path::new("/opt/x fer/xfer"),
            Path::new("/s/it's/job.json"),
            Path::new("/s/it's"),
            2,
        );
        assert!(w.contains("exe='/opt/x fer/xfer'"));
        assert!(w.contains("job='/s/it'\\''s/job.json'"));
        assert!(w.contains("-lt 2 ]"));
        // A job Slurm requeued past the limit (a lost node each time) does not run.
        assert!(w.contains("-gt 2 ]; then") && w.contains("echo 75 >"));
    }

    #[test]
    fn an_unanswering_controller_is_told_from_a_wrong_request() {
        assert!(unreachable(
            "`sbatch …` failed: sbatch: error: Batch job submission failed: Unable to contact slurm controller (connect failure)"
        ));
        assert!(unreachable(
            "slurm_load_jobs error: Socket timed out on send/recv operation"
        ));
        assert!(!unreachable(
            "sbatch: error: Batch job submission failed: Invalid partition name specified"
        ));
        let stop = AtomicBool::new(false);
        let mut tries = 0;
        let r: Result<(), String> = patiently("testing", &stop, || {
            tries += 1;
            Err("Invalid job id specified".into())
        });
        assert_eq!(
            (r.unwrap_err().as_str(), tries),
            ("Invalid job id specified", 1)
        );
    }
}
