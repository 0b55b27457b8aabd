//! `xfer worker FILE`: runs the one job in `FILE` (`checkpoints/<job id>/job.json`),
//! writing everything it produces to the job's journal next to it, and
//! progress to stdout. On SIGINT or SIGTERM a training job checkpoints its
//! current iteration and exits 130. One worker at a time holds a job (a
//! lock file in its folder); a second one waits for the first.
//!
//! `xfer worker --serve DIR` runs jobs one after another in one process, so
//! that a sweep of short jobs pays libtorch's and CPython's start once per
//! worker rather than once per job: it reads a job id per line on stdin,
//! runs `DIR/<id>/job.json` as above, and after a job that succeeded ends
//! its stderr with `protocol::JOB_END` and says `Done` on stdout. Any other
//! ending (failed, interrupted) ends the process with the one-job exit code,
//! so that a fresh process runs whatever comes next.
//!
//! A worker started by `xfer run` dies with it: the orchestrator sets the
//! parent-death signal between fork and exec, before anything is loaded
//! (see `exec::scheduler`). One started by hand, or by a cluster, runs on alone;
//! either way the journal holds what it did.
use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

use crate::exec::event::EvalResult;
use crate::exec::journal::{self, Entry};
use crate::exec::protocol::{WorkerJob, WorkerMessage, EXIT_INTERRUPTED, JOB_END, JOB_FILE};
use crate::rl::dqn::evaluate;
use crate::rl::numerics::Mixing;
use crate::rl::train::{self, checkpoint_path, TrainError, TrainEvent, TrainRequest};
use crate::rl::{checkpoint, numerics};
use crate::sim::policy::{Go, Policy, Ttc};
use crate::sim::{SimParams, Task};
use xfer_core::sim::Baseline;

/// The largest job file read; real ones are a few kilobytes.
const MAX_JOB_FILE: u64 = 1 << 20;

/// Where `WorkerMessage`s go: the process's stdout as it started, kept apart
/// from file descriptor 1 (see `protocol_apart`).
static PROTOCOL: std::sync::OnceLock<std::sync::Mutex<std::fs::File>> = std::sync::OnceLock::new();

/// Keeps stdout for the protocol alone: the orchestrator's pipe moves to a
/// descriptor of its own, and descriptor 1 becomes stderr, so that what a
/// library prints on stdout (SUMO, CPython), buffered across a serving
/// worker's jobs, lands in the job's stderr instead of among its messages.
fn protocol_apart() {
    use std::os::fd::FromRawFd;
    // SAFETY: fcntl and dup2 on the process's own standard descriptors,
    // before any thread of this process writes to stdout.
    unsafe {
        let fd = libc::fcntl(1, libc::F_DUPFD_CLOEXEC, 3);
        if fd < 0 || libc::dup2(2, 1) < 0 {
            return;
        }
        let _ = PROTOCOL.set(std::sync::Mutex::new(std::fs::File::from_raw_fd(fd)));
    }
}

fn send(msg: &WorkerMessage) {
    let line = format!(
        "{}\n",
        serde_json::to_string(msg).expect("message serialises")
    );
    match PROTOCOL.get() {
        Some(f) => {
            let mut f = f.lock().unwrap_or_else(|p| p.into_inner());
            let _ = f.write_all(line.as_bytes());
        }
        None => {
            let mut out = std::io::stdout().lock();
            let _ = out.write_all(line.as_bytes());
            let _ = out.flush();
        }
    }
}

fn fail(message: impl std::fmt::Display) -> i32 {
    eprintln!("{message}");
    crate::exit::FAILED
}

/// The job's journal, with every append announced on stdout. A journal that
/// cannot be written ends the worker at once: nothing may be published
/// (a checkpoint) that the journal does not account for.
struct Journal(journal::Writer);

impl Journal {
    fn append(&mut self, entry: Entry) {
        if let Err(e) = self.0.append(&entry) {
            std::process::exit(fail(format!("cannot write the journal: {e}")));
        }
        send(&WorkerMessage::Journal { len: self.0.len() });
    }

    fn fail(&mut self, error: String) -> i32 {
        let _ = self.0.append(&Entry::Failed {
            error: error.clone(),
        });
        fail(error)
    }
}

/// Takes the job's lock file, waiting while another worker holds it.
fn lock(dir: &Path) -> Result<std::fs::File, String> {
    use std::os::fd::AsRawFd;
    let path = dir.join("lock");
    let f = std::fs::OpenOptions::new()
        .create(true)
        .truncate(false)
        .write(true)
        .open(&path)
        .map_err(|e| format!("cannot open {}: {e}", path.display()))?;
    // SAFETY: flock on a descriptor we own.
    if unsafe { libc::flock(f.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } != 0 {
        eprintln!("another worker holds {}; waiting for it", path.display());
        // SAFETY: as above, blocking.
        if unsafe { libc::flock(f.as_raw_fd(), libc::LOCK_EX) } != 0 {
            return Err(format!(
                "cannot lock {}: {}",
                path.display(),
                std::io::Error::last_os_error()
            ));
        }
    }
    Ok(f)
}

fn read_job(file: &Path) -> Result<WorkerJob, String> {
    let f = std::fs::File::open(file)
        .map_err(|e| format!("cannot read the job file {}: {e}", file.display()))?;
    let mut text = String::new();
    f.take(MAX_JOB_FILE)
        .read_to_string(&mut text)
        .map_err(|e| format!("cannot read the job file {}: {e}", file.display()))?;
    serde_json::from_str(&text).map_err(|e| format!("malformed job file {}: {e}", file.display()))
}

/// The flag SIGINT and SIGTERM set.
fn stop_flag() -> Result<Arc<AtomicBool>, String> {
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, Arc::clone(&stop))
            .map_err(|e| format!("cannot install the signal handler: {e}"))?;
    }
    Ok(stop)
}

/// Runs the worker on a job file; returns its exit code.
pub fn main(file: &Path) -> i32 {
    protocol_apart();
    match stop_flag() {
        Ok(stop) => run(file, stop),
        Err(e) => fail(e),
    }
}

/// Runs the jobs `DIR/<id>/job.json` whose ids arrive on stdin, one per
/// line, until stdin closes (exit 0) or a job does not succeed (its exit
/// code). SIGINT or SIGTERM while it waits for a job ends it at once (130),
/// so that a signal meant for the job it ran never stops the next one.
pub fn serve(root: &Path) -> i32 {
    use std::io::BufRead;
    protocol_apart();
    let stop = match stop_flag() {
        Ok(s) => s,
        Err(e) => return fail(e),
    };
    let mut line = String::new();
    loop {
        // The orchestrator sends one id and waits for `Done`, so nothing
        // sits in stdin's buffer while this waits on the descriptor.
        let mut ready = libc::pollfd {
            fd: 0,
            events: libc::POLLIN,
            revents: 0,
        };
        // SAFETY: poll(2) on one descriptor we pass by reference.
        let n = unsafe { libc::poll(&mut ready, 1, 200) };
        if stop.load(std::sync::atomic::Ordering::SeqCst) {
            return EXIT_INTERRUPTED;
        }
        if n <= 0 {
            continue; // timed out, or interrupted by a signal
        }
        line.clear();
        match std::io::stdin().lock().read_line(&mut line) {
            Ok(0) | Err(_) => break,
            Ok(_) => {}
        }
        let id = line.trim();
        if id.is_empty() || id.contains('/') || id == "." || id == ".." {
            return fail(format!(
                "`{id}` is not a job id (a folder name in {})",
                root.display()
            ));
        }
        let code = run(&root.join(id).join(JOB_FILE), Arc::clone(&stop));
        if code != crate::exit::OK {
            return code;
        }
        // This job's stderr ends here; then the orchestrator hears it is done.
        let mut err = std::io::stderr().lock();
        let _ = writeln!(err, "{JOB_END}");
        let _ = err.flush();
        drop(err);
        send(&WorkerMessage::Done);
    }
    crate::exit::OK
}

/// Runs one job; returns its exit code.
fn run(file: &Path, stop: Arc<AtomicBool>) -> i32 {
    let job = match read_job(file) {
        Ok(j) => j,
        Err(e) => return fail(e),
    };
    // Portable numerics: pin the instruction sets before libtorch loads, by
    // running this worker again with them set (the same process: exec).
    if let WorkerJob::Train(req) = &job {
        if !req.config.numerics.environment_is_set() {
            use std::os::unix::process::CommandExt;
            let exe = std::env::current_exe().unwrap_or_else(|_| PathBuf::from("xfer"));
            let mut again = std::process::Command::new(exe);
            again.arg("worker").arg(file).envs(numerics::PORTABLE_ENV);
            // Its messages go where this process's went.
            if let Some(Ok(proto)) = PROTOCOL
                .get()
                .map(|f| f.lock().unwrap_or_else(|p| p.into_inner()).try_clone())
            {
                again.stdout(proto);
            }
            let err = again.exec();
            return fail(format!(
                "cannot restart the worker with portable numerics: {err}"
            ));
        }
    }
    let dir: PathBuf = file.parent().map(Path::to_owned).unwrap_or_default();
    let _lock = match lock(&dir) {
        Ok(l) => l,
        Err(e) => return fail(e),
    };
    let journal = match journal::Writer::open(&dir) {
        Ok(w) => Journal(w),
        Err(e) => return fail(e),
    };
    match job {
        WorkerJob::Train(req) => train(journal, &dir, req, stop),
        WorkerJob::Evaluate {
            checkpoint,
            task,
            sim,
            episodes,
            seed,
        } => evaluate_checkpoint(journal, &checkpoint, &task, sim, episodes, seed),
        WorkerJob::Baseline {
            policy,
            task,
            sim,
            episodes,
            seed,
        } => evaluate_baseline(journal, policy, &task, sim, episodes, seed),
    }
}

/// A training run: journaled as it goes, interrupted by `stop` at a
/// checkpoint; returns the exit code.
fn train(mut journal: Journal, dir: &Path, mut req: TrainRequest, stop: Arc<AtomicBool>) -> i32 {
    if let Err(e) = train::check_inputs(&req) {
        return journal.fail(report(&e));
    }
    let mut env = match crate::sim::open(&req.task, req.sim.clone()) {
        Ok(e) => e,
        Err(e) => return journal.fail(report(&e)),
    };
    req.stop = Some(stop);
    // Never resume under other arithmetic than the checkpoint was made with.
    let signature = numerics::signature();
    if let Err(e) = same_numerics(dir, &req, &signature) {
        return journal.fail(e);
    }
    journal.append(Entry::Started {
        numerics: signature.clone(),
    });
    let mut last_progress = std::time::Instant::now();
    let result = train::train(&req, env.as_mut(), |e| match e {
        TrainEvent::Iteration {
            iteration,
            total,
            recent_success,
            ..
        } => {
            if last_progress.elapsed().as_millis() >= 200 || iteration == total {
                last_progress = std::time::Instant::now();
                send(&WorkerMessage::Progress {
                    iteration,
                    total,
                    recent_success,
                });
            }
        }
        TrainEvent::Curve(p) => journal.append(Entry::Curve(p)),
        TrainEvent::Checkpoint {
            iteration,
            path,
            sha256,
            stop: false,
        } => journal.append(Entry::Checkpoint {
            iteration,
            path,
            sha256,
            numerics: Some(signature.clone()),
        }),
        TrainEvent::Checkpoint {
            iteration,
            path,
            sha256,
            stop: true,
        } => journal.append(Entry::StopCheckpoint {
            iteration,
            path,
            sha256,
            numerics: signature.clone(),
        }),
        TrainEvent::Resumed { .. } => {}
    });
    match result {
        Ok(_) => {
            let last = checkpoint_path(&req.out, req.iterations);
            match checkpoint::verify(&last) {
                Ok(sha) => {
                    journal.append(Entry::Finished {
                        checkpoint: Some((req.iterations, sha)),
                    });
                    crate::exit::OK
                }
                Err(e) => journal.fail(format!("the final checkpoint does not verify: {e}")),
            }
        }
        Err(TrainError::Interrupted { .. }) => EXIT_INTERRUPTED,
        Err(e) => journal.fail(report(&e)),
    }
}

/// One evaluation of a checkpoint; returns the exit code.
fn evaluate_checkpoint(
    mut journal: Journal,
    checkpoint: &Path,
    task: &Task,
    sim: SimParams,
    episodes: u64,
    seed: u64,
) -> i32 {
    let (trainer, _) = match checkpoint::load(checkpoint) {
        Ok(t) => t,
        Err(e) => return journal.fail(e.to_string()),
    };
    let mut env = match crate::sim::open(task, sim) {
        Ok(e) => e,
        Err(e) => return journal.fail(report(&e)),
    };
    evaluated(
        journal,
        evaluate(&trainer.net, env.as_mut(), episodes, seed),
    )
}

/// A baseline policy on the episodes a model evaluation of the same seed plays.
fn evaluate_baseline(
    mut journal: Journal,
    policy: Baseline,
    task: &Task,
    sim: SimParams,
    episodes: u64,
    seed: u64,
) -> i32 {
    let mut env = match crate::sim::open(task, sim) {
        Ok(e) => e,
        Err(e) => return journal.fail(report(&e)),
    };
    let mut player: Box<dyn Policy> = match policy {
        Baseline::Go => Box::new(Go),
        Baseline::Ttc => Box::new(Ttc {
            threshold: Ttc::DEFAULT_THRESHOLD,
        }),
    };
    let summary = crate::sim::rollout::run(env.as_mut(), player.as_mut(), episodes, seed);
    evaluated(journal, summary)
}

/// Journals an evaluation's outcome counts; returns the exit code.
fn evaluated(
    mut journal: Journal,
    summary: Result<crate::sim::rollout::Summary, crate::sim::EnvError>,
) -> i32 {
    match summary {
        Ok(s) => {
            let r = s.success();
            journal.append(Entry::Evaluated(EvalResult {
                episodes: s.episodes,
                successes: s.successes,
                collisions: s.collisions,
                timeouts: s.timeouts,
                success_low: r.low,
                success_high: r.high,
                mean_time_to_cross: s.mean_time_to_cross(),
            }));
            journal.append(Entry::Finished { checkpoint: None });
            crate::exit::OK
        }
        Err(e) => journal.fail(report(&e)),
    }
}

/// Refuses to build on a checkpoint journaled under another numeric
/// signature — one the run resumes from or jumps to (`train::route`), or
/// the `init` weights of a fine-tune, the same way — unless
/// `XFER_ALLOW_MIXED_NUMERICS=1` (then each checkpoint's signature stays on
/// record in the journal and the store). Rerunning the upstream run under
/// this signature instead would rewrite checkpoints that finished jobs were
/// made from, under an id that does not change.
fn same_numerics(dir: &Path, req: &TrainRequest, signature: &str) -> Result<(), String> {
    let mode = req.config.numerics;
    let allow = numerics::mixing_allowed();
    for jump in train::route(req).jumps {
        let iteration = jump.load;
        let Some(recorded) = journal::signature_of(dir, |i, _| i == iteration) else {
            continue;
        };
        match numerics::judge(&recorded, signature, mode, allow) {
            Mixing::Same => {}
            Mixing::Allowed => eprintln!(
                "resuming from iteration {iteration} under `{signature}`, though it was written under `{recorded}` ({}=1)",
                numerics::ALLOW_MIXED_ENV
            ),
            Mixing::Refused => return Err(format!(
                "the checkpoint at iteration {iteration} was written under `{recorded}`; this worker runs under `{signature}`, and resuming would mix two kinds of arithmetic in one run\n  (hint: resume it on the kind of machine that started it; start runs that must move between machines with `dqn: {{ numerics: portable }}`; or set {}=1 to resume anyway, with each checkpoint's signature kept in the `checkpoints` table)",
                numerics::ALLOW_MIXED_ENV
            )),
        }
    }
    let Some(init) = &req.init else { return Ok(()) };
    // The weights a fine-tune starts from: that checkpoint's own entry in its run's journal.
    let Some(source) = init.parent() else {
        return Ok(());
    };
    let sha = checkpoint::verify(init).map_err(|e| e.to_string())?;
    let Some(recorded) = journal::signature_of(source, |_, s| s == sha) else {
        return Ok(());
    };
    match numerics::judge(&recorded, signature, mode, allow) {
        Mixing::Same => Ok(()),
        Mixing::Allowed => {
            eprintln!("starting from {} under `{signature}`, though it was written under `{recorded}` ({}=1)", init.display(), numerics::ALLOW_MIXED_ENV);
            Ok(())
        }
        Mixing::Refused => Err(format!(
            "the initial weights {} were written under `{recorded}`; this worker runs under `{signature}`, and fine-tuning from them would mix two kinds of arithmetic in one chain of runs\n  (hint: run it on the kind of machine that trained its source; give the source and this stage `dqn: {{ numerics: portable }}` to move between machines; or set {}=1 to go on anyway, with each checkpoint's signature kept in the `checkpoints` table)",
            init.display(),
            numerics::ALLOW_MIXED_ENV
        )),
    }
}

fn report(e: &dyn std::error::Error) -> String {
    let mut out = e.to_string();
    let mut cause = e.source();
    while let Some(c) = cause {
        out.push_str(&format!("\n  caused by: {c}"));
        cause = c.source();
    }
    out
}
