//! Running a set of jobs that depend on each other: ready jobs go to a rayon
//! pool of N threads, each driving one `xfer worker` process at a time; the
//! calling thread receives every `JobEvent` (it alone writes anything), marks
//! jobs done or failed, and releases their dependents. A failed job blocks
//! only what depends on it. The first SIGINT stops new work and asks workers
//! to checkpoint; a second one kills them.
use std::collections::{HashMap, HashSet};
use std::io::{BufRead, BufReader, Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::mpsc::{channel, Sender};
use std::sync::{Arc, Mutex};
use std::time::Instant;

use super::event::JobEvent;
use super::protocol::{WorkerJob, WorkerMessage, EXIT_INTERRUPTED};
use crate::plan::JobId;
use crate::rl::dqn::CurvePoint;

/// One job to run.
#[derive(Clone, Debug)]
pub struct WorkItem {
    pub id: JobId,
    /// Shown in progress lines, e.g. "finetune[source=right,target=left] seed 0".
    pub label: String,
    pub job: WorkerJob,
    /// Jobs in this batch that must finish first.
    pub after: Vec<JobId>,
}

/// How a batch ended.
#[derive(Debug, Default)]
pub struct Outcome {
    pub done: Vec<JobId>,
    pub failed: Vec<(JobId, String)>,
    /// Jobs not run because something they need failed or the run was interrupted.
    pub blocked: Vec<JobId>,
    pub interrupted: bool,
}

enum Msg {
    Event(JobEvent),
    Signal,
}

/// The worker executable: this program, with the `worker` subcommand.
pub fn worker_exe() -> PathBuf {
    std::env::current_exe().unwrap_or_else(|_| PathBuf::from("xfer"))
}

fn drive(item: WorkItem, worker: usize, exe: PathBuf, tx: Sender<Msg>, pids: Arc<Mutex<HashMap<JobId, u32>>>) {
    let id = item.id.clone();
    let event = |e: JobEvent| {
        let _ = tx.send(Msg::Event(e));
    };
    event(JobEvent::Started { job: id.clone(), worker, label: item.label.clone() });
    let start = Instant::now();
    let child = Command::new(&exe)
        .arg("worker")
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn();
    let mut child = match child {
        Ok(c) => c,
        Err(e) => {
            event(JobEvent::Failed { job: id, error: format!("cannot start {}: {e}", exe.display()), stderr: String::new() });
            return;
        }
    };
    pids.lock().unwrap_or_else(|p| p.into_inner()).insert(id.clone(), child.id());
    if let Some(mut stdin) = child.stdin.take() {
        let _ = stdin.write_all(serde_json::to_string(&item.job).expect("job serialises").as_bytes());
    }
    let mut stderr_pipe = child.stderr.take().expect("piped stderr");
    let stderr = std::thread::spawn(move || {
        let mut s = String::new();
        let _ = stderr_pipe.read_to_string(&mut s);
        s
    });
    let stdout = BufReader::new(child.stdout.take().expect("piped stdout"));
    let mut protocol_error = None;
    for line in stdout.lines() {
        let Ok(line) = line else { break };
        match serde_json::from_str::<WorkerMessage>(&line) {
            Ok(WorkerMessage::Progress { iteration, total, recent_success }) => {
                event(JobEvent::Progress { job: id.clone(), iteration, total, recent_success })
            }
            Ok(WorkerMessage::Curve { task, iteration, episodes, successes, collisions, timeouts, mean_time_to_cross }) => {
                event(JobEvent::Curve {
                    job: id.clone(),
                    point: CurvePoint {
                        task,
                        iteration,
                        episodes,
                        successes,
                        collisions,
                        timeouts,
                        mean_time_to_cross: mean_time_to_cross.unwrap_or(f64::NAN),
                    },
                })
            }
            Ok(WorkerMessage::Checkpoint { iteration, path, sha256 }) => {
                event(JobEvent::Checkpoint { job: id.clone(), iteration, path, sha256 })
            }
            Ok(WorkerMessage::Evaluated(result)) => event(JobEvent::Evaluated { job: id.clone(), result }),
            Err(e) => protocol_error = Some(format!("unreadable worker message `{line}`: {e}")),
        }
    }
    let status = child.wait();
    pids.lock().unwrap_or_else(|p| p.into_inner()).remove(&id);
    let stderr = stderr.join().unwrap_or_default();
    match (status, protocol_error) {
        (Ok(s), None) if s.success() => event(JobEvent::Finished { job: id, seconds: start.elapsed().as_secs_f64() }),
        (Ok(s), None) if s.code() == Some(EXIT_INTERRUPTED) => event(JobEvent::Interrupted { job: id }),
        (Ok(s), err) => {
            let error = err.unwrap_or_else(|| match s.code() {
                Some(c) => format!("worker exited with code {c}"),
                None => "worker was killed by a signal".to_owned(),
            });
            event(JobEvent::Failed { job: id, error, stderr })
        }
        (Err(e), _) => event(JobEvent::Failed { job: id, error: format!("cannot wait for the worker: {e}"), stderr }),
    }
}

fn signal_all(pids: &Mutex<HashMap<JobId, u32>>, sig: i32) {
    for pid in pids.lock().unwrap_or_else(|p| p.into_inner()).values() {
        // SAFETY: kill(2) on a child's pid; at worst the process is gone.
        unsafe {
            libc::kill(*pid as i32, sig);
        }
    }
}

/// Runs `items` on `workers` parallel worker processes of `exe`, calling
/// `on_event` on this thread for every event, in arrival order.
pub fn execute(items: Vec<WorkItem>, workers: usize, exe: &Path, mut on_event: impl FnMut(&JobEvent)) -> Outcome {
    let pool = rayon::ThreadPoolBuilder::new().num_threads(workers.max(1)).build().expect("thread pool");
    let (tx, rx) = channel::<Msg>();
    let pids: Arc<Mutex<HashMap<JobId, u32>>> = Arc::default();
    // Ctrl-C and SIGTERM become messages on the same channel.
    let handle = signal_hook::iterator::Signals::new([signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM])
        .ok()
        .map(|mut sig| {
            let handle = sig.handle();
            let tx = tx.clone();
            std::thread::spawn(move || {
                for _ in sig.forever() {
                    if tx.send(Msg::Signal).is_err() {
                        break;
                    }
                }
            });
            handle
        });

    let mut waiting: HashMap<JobId, WorkItem> = items.into_iter().map(|i| (i.id.clone(), i)).collect();
    let batch: HashSet<JobId> = waiting.keys().cloned().collect();
    let mut finished: HashSet<JobId> = HashSet::new();
    let mut running = 0usize;
    let mut outcome = Outcome::default();
    let mut stopping = 0u32;
    let mut next_worker = 0usize;
    loop {
        if stopping == 0 {
            let mut ready: Vec<JobId> = waiting
                .values()
                .filter(|i| i.after.iter().all(|a| !batch.contains(a) || finished.contains(a)))
                .map(|i| i.id.clone())
                .collect();
            ready.sort();
            for id in ready {
                let item = waiting.remove(&id).expect("ready item");
                let (tx, pids, exe) = (tx.clone(), Arc::clone(&pids), exe.to_owned());
                let w = next_worker % workers.max(1);
                next_worker += 1;
                running += 1;
                pool.spawn(move || drive(item, w, exe, tx, pids));
            }
        }
        if running == 0 {
            break;
        }
        match rx.recv() {
            Ok(Msg::Event(e)) => {
                on_event(&e);
                match e {
                    JobEvent::Finished { job, .. } => {
                        running -= 1;
                        finished.insert(job.clone());
                        outcome.done.push(job);
                    }
                    JobEvent::Failed { job, error, .. } => {
                        running -= 1;
                        outcome.failed.push((job, error));
                    }
                    JobEvent::Interrupted { .. } => {
                        running -= 1;
                        outcome.interrupted = true;
                    }
                    _ => {}
                }
            }
            Ok(Msg::Signal) => {
                stopping += 1;
                outcome.interrupted = true;
                signal_all(&pids, if stopping == 1 { libc::SIGINT } else { libc::SIGKILL });
            }
            Err(_) => break,
        }
        // Jobs whose upstream failed can never run.
        let failed: HashSet<&JobId> = outcome.failed.iter().map(|(j, _)| j).collect();
        let doomed: Vec<JobId> = waiting
            .values()
            .filter(|i| i.after.iter().any(|a| failed.contains(a) || outcome.blocked.contains(a)))
            .map(|i| i.id.clone())
            .collect();
        for id in doomed {
            waiting.remove(&id);
            outcome.blocked.push(id);
        }
    }
    outcome.blocked.extend(waiting.into_keys());
    if let Some(h) = handle {
        h.close();
    }
    outcome
}
