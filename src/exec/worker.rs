//! `xfer worker`: one job in (JSON on stdin), messages out (JSON lines on
//! stdout). It dies with its parent (PR_SET_PDEATHSIG), and on SIGINT a
//! training job checkpoints its current iteration and exits 130.
use std::io::{Read, Write};
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

use super::event::EvalResult;
use super::protocol::{WorkerJob, WorkerMessage, EXIT_INTERRUPTED};
use crate::rl::checkpoint;
use crate::rl::dqn::evaluate;
use crate::rl::train::{self, TrainError, TrainEvent, TrainRequest};

fn send(msg: &WorkerMessage) {
    let mut out = std::io::stdout().lock();
    let _ = writeln!(out, "{}", serde_json::to_string(msg).expect("message serialises"));
    let _ = out.flush();
}

fn fail(message: impl std::fmt::Display) -> i32 {
    eprintln!("{message}");
    1
}

/// Runs the worker; returns its exit code.
pub fn main() -> i32 {
    // SAFETY: prctl with PR_SET_PDEATHSIG only sets a flag on this process.
    unsafe {
        libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL);
    }
    let stop = Arc::new(AtomicBool::new(false));
    if let Err(e) = signal_hook::flag::register(signal_hook::consts::SIGINT, Arc::clone(&stop)) {
        return fail(format!("cannot install the SIGINT handler: {e}"));
    }
    let mut text = String::new();
    if let Err(e) = std::io::stdin().read_to_string(&mut text) {
        return fail(format!("cannot read the job from stdin: {e}"));
    }
    let job: WorkerJob = match serde_json::from_str(&text) {
        Ok(j) => j,
        Err(e) => return fail(format!("malformed job: {e}")),
    };
    match job {
        WorkerJob::Train { task, curve_on, sim, dqn, seed, iterations, checkpoint_every, needed, init, out } => {
            let mut env = match task.open(sim.clone()) {
                Ok(e) => e,
                Err(e) => return fail(report(&e)),
            };
            let req = TrainRequest {
                task,
                curve_on,
                sim,
                config: dqn,
                seed,
                iterations,
                out,
                init,
                checkpoint_every,
                extra_checkpoints: needed,
                stop: Some(stop),
            };
            let mut last_progress = std::time::Instant::now();
            let result = train::train(&req, env.as_mut(), |e| match e {
                TrainEvent::Iteration { iteration, total, recent_success, .. } => {
                    if last_progress.elapsed().as_millis() >= 200 || iteration == total {
                        last_progress = std::time::Instant::now();
                        send(&WorkerMessage::Progress { iteration, total, recent_success });
                    }
                }
                TrainEvent::Curve(p) => send(&WorkerMessage::Curve {
                    task: p.task,
                    iteration: p.iteration,
                    episodes: p.episodes,
                    successes: p.successes,
                    collisions: p.collisions,
                    timeouts: p.timeouts,
                    mean_time_to_cross: (!p.mean_time_to_cross.is_nan()).then_some(p.mean_time_to_cross),
                }),
                TrainEvent::Checkpoint { iteration, path, sha256 } => {
                    send(&WorkerMessage::Checkpoint { iteration, path, sha256 })
                }
                TrainEvent::Resumed { .. } => {}
            });
            match result {
                Ok(_) => 0,
                Err(TrainError::Interrupted { .. }) => EXIT_INTERRUPTED,
                Err(e) => fail(report(&e)),
            }
        }
        WorkerJob::Evaluate { checkpoint, task, sim, episodes, seed } => {
            let (trainer, _) = match checkpoint::load(&checkpoint) {
                Ok(t) => t,
                Err(e) => return fail(e),
            };
            let mut env = match task.open(sim) {
                Ok(e) => e,
                Err(e) => return fail(report(&e)),
            };
            match evaluate(&trainer.net, env.as_mut(), episodes, seed) {
                Ok(s) => {
                    let r = s.success();
                    send(&WorkerMessage::Evaluated(EvalResult {
                        episodes: s.episodes,
                        successes: s.successes,
                        collisions: s.collisions,
                        timeouts: s.timeouts,
                        success_low: r.low,
                        success_high: r.high,
                        mean_time_to_cross: s.mean_time_to_cross(),
                    }));
                    0
                }
                Err(e) => fail(report(&e)),
            }
        }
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
