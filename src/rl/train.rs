//! A training run on disk: resume from the newest intact checkpoint in the
//! output folder that its route allows (`plan::resume`), iterate to the
//! budget, evaluate for the learning curve and write checkpoints along the
//! way, jumping ahead over stretches whose end it already has. Progress goes
//! out as `TrainEvent`s.
use std::path::{Path, PathBuf};
use std::sync::atomic::Ordering;

use super::checkpoint::{self, CheckpointError};
use super::config::ConfigError;
use super::dqn::{CurvePoint, Trainer};
use crate::plan::resume::{self, Route};
use crate::sim::{self, Env, EnvError, Outcome, SimError};

/// What to train: `xfer train`'s arguments and a sweep's job file are both one.
pub use crate::exec::protocol::TrainRequest;

/// Progress of a run, for whoever displays it.
#[derive(Clone, Debug)]
pub enum TrainEvent {
    /// Continuing from a checkpoint at this iteration.
    Resumed { iteration: u64 },
    /// One iteration finished.
    Iteration {
        iteration: u64,
        total: u64,
        outcome: Outcome,
        recent_success: Option<f64>,
    },
    /// A learning-curve evaluation finished.
    Curve(CurvePoint),
    /// A checkpoint was written. `stop`: written only because the run was
    /// asked to stop there, off its schedule (for resuming, not a result).
    Checkpoint {
        iteration: u64,
        path: PathBuf,
        sha256: String,
        stop: bool,
    },
}

/// Errors of a training run.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    #[error(transparent)]
    Sim(#[from] SimError),
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error("{dir} holds a different run: its checkpoint has {field} {found}, this command asks for {wanted}\n  (hint: {hint})")]
    Mismatch {
        dir: PathBuf,
        field: &'static str,
        found: String,
        wanted: String,
        hint: String,
    },
    #[error("cannot initialise from {path}: {message}")]
    Init { path: PathBuf, message: String },
    #[error("cannot write {path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("the learning curve of a `{task}` run cannot be evaluated on the SUMO task `{other}`\n  (hint: libsumo runs one simulation per process; evaluate it in an evaluate stage)")]
    CurveTask { task: String, other: String },
    #[error("the run's folder {dir} was deleted or moved while it ran, so its checkpoint at iteration {iteration} was not written\n  (hint: keep the folder in place while the run goes on; run again (`xfer run`, or the same `xfer train`) and it runs again, nothing else touched)")]
    FolderGone { dir: PathBuf, iteration: u64 },
    #[error("interrupted at iteration {iteration}, after writing its checkpoint")]
    Interrupted { iteration: u64 },
}

impl From<EnvError> for TrainError {
    fn from(e: EnvError) -> TrainError {
        TrainError::Sim(SimError::Env(e))
    }
}

pub use crate::rl::checkpoint_file::{list as checkpoints, path as checkpoint_path};

const RESUME_HINT: &str = "use another --out folder, or repeat the original command to resume it";

fn check_same(
    dir: &Path,
    field: &'static str,
    found: String,
    wanted: String,
) -> Result<(), TrainError> {
    if found == wanted {
        Ok(())
    } else {
        Err(TrainError::Mismatch {
            dir: dir.to_owned(),
            field,
            found,
            wanted,
            hint: RESUME_HINT.into(),
        })
    }
}

/// Like `check_same` for a settings struct, naming only the fields that differ.
fn check_same_settings<T: serde::Serialize + PartialEq>(
    dir: &Path,
    field: &'static str,
    found: &T,
    wanted: &T,
) -> Result<(), TrainError> {
    if found == wanted {
        return Ok(());
    }
    let fields = |v: &T| match serde_yaml::to_value(v) {
        Ok(serde_yaml::Value::Mapping(m)) => m,
        _ => serde_yaml::Mapping::new(),
    };
    let (a, b) = (fields(found), fields(wanted));
    let show = |m: &serde_yaml::Mapping, k: &serde_yaml::Value| {
        let value = m.get(k).map_or("(not set)".to_owned(), |v| {
            serde_yaml::to_string(v)
                .unwrap_or_default()
                .trim()
                .replace('\n', " ")
        });
        format!("{}: {value}", k.as_str().unwrap_or("?"))
    };
    let keys: Vec<&serde_yaml::Value> = a
        .keys()
        .chain(b.keys().filter(|k| !a.contains_key(*k)))
        .filter(|k| a.get(*k) != b.get(*k))
        .collect();
    let list = |m: &serde_yaml::Mapping| {
        format!(
            "`{}`",
            keys.iter()
                .map(|k| show(m, k))
                .collect::<Vec<_>>()
                .join(", ")
        )
    };
    let hint = if a.get("backend") != b.get("backend")
        && a.get("backend").and_then(|v| v.as_str()) == Some("tch")
    {
        "this run took its gradient steps on tch (every run of xfer before job format 4 did): add --dqn backend=tch to resume it, or use another --out folder"
            .to_owned()
    } else {
        RESUME_HINT.to_owned()
    };
    Err(TrainError::Mismatch {
        dir: dir.to_owned(),
        field,
        found: list(&a),
        wanted: list(&b),
        hint,
    })
}

/// Writes the learning curve as CSV.
pub fn write_curve(path: &Path, curve: &[CurvePoint]) -> Result<(), TrainError> {
    let mut w = csv::Writer::from_writer(Vec::new());
    let mut write = |fields: &[String]| w.write_record(fields).expect("writing to memory");
    write(
        &[
            "task",
            "iteration",
            "episodes",
            "success_rate",
            "collision_rate",
            "timeout_rate",
            "mean_time_to_cross_s",
        ]
        .map(str::to_owned),
    );
    for p in curve {
        let n = p.episodes.max(1) as f64;
        let [s, c, t] =
            [p.successes, p.collisions, p.timeouts].map(|k| format!("{:.4}", k as f64 / n));
        write(&[
            p.task.clone(),
            p.iteration.to_string(),
            p.episodes.to_string(),
            s,
            c,
            t,
            p.mean_time_to_cross
                .map_or("NaN".into(), |v| format!("{v:.3}")),
        ]);
    }
    let bytes = w.into_inner().expect("writing to memory");
    let tmp = path.with_extension("csv.tmp");
    std::fs::write(&tmp, bytes)
        .and_then(|_| std::fs::rename(&tmp, path))
        .map_err(|source| TrainError::Io {
            path: path.to_owned(),
            source,
        })
}

/// The checkpoints a run loads, and when: `plan::resume::route_in` over
/// the run's folder.
pub fn route(req: &TrainRequest) -> Route {
    resume::route_in(&req.out, req.iterations, &req.extra_checkpoints)
}

/// Checks what a run reads before anything opens a simulator: the settings,
/// and the initial checkpoint (read and verified), so that a bad `--init` is
/// reported at once and SUMO is never started for it.
pub fn check_inputs(req: &TrainRequest) -> Result<(), TrainError> {
    req.config.validate()?;
    if let Some(path) = &req.init {
        checkpoint::load(path)?;
    }
    Ok(())
}

/// Trains to `req.iterations`, resuming and jumping ahead as `route` says.
/// The weights at iteration N do not depend on where the run was stopped
/// and resumed, nor on the evaluations in between.
pub fn train(
    req: &TrainRequest,
    env: &mut dyn Env,
    mut on_event: impl FnMut(TrainEvent),
) -> Result<Trainer, TrainError> {
    req.config.validate()?;
    let init = match &req.init {
        Some(path) => {
            let (source, hash) = checkpoint::load(path)?;
            Some((source.net.export(), hash, path.clone()))
        }
        None => None,
    };
    let route = route(req);
    let wanted_init = init
        .as_ref()
        .map(|i| i.1.clone())
        .unwrap_or_else(|| "none".into());
    let resume =
        |iteration: u64, on_event: &mut dyn FnMut(TrainEvent)| -> Result<Trainer, TrainError> {
            let (t, _) = checkpoint::load(&checkpoint_path(&req.out, iteration))?;
            let dir = &req.out;
            check_same(dir, "task", t.task.clone(), req.task.key())?;
            check_same(dir, "seed", t.seed.to_string(), req.seed.to_string())?;
            check_same_settings(dir, "simulation parameters", &t.sim, &req.sim)?;
            check_same_settings(dir, "DQN settings", &t.config, &req.config)?;
            check_same(
                dir,
                "initial weights",
                t.init.clone().unwrap_or_else(|| "none".into()),
                wanted_init.clone(),
            )?;
            tch::set_num_threads(t.config.threads);
            on_event(TrainEvent::Resumed {
                iteration: t.iteration,
            });
            Ok(t)
        };
    let mut t = match route.jumps.first().filter(|j| j.after.is_none()) {
        Some(j) => resume(j.load, &mut on_event)?,
        None => {
            let mut t = Trainer::new(
                req.task.key(),
                req.sim.clone(),
                req.config.clone(),
                req.seed,
            );
            if let Some((weights, hash, path)) = &init {
                t.init_from(weights, hash.clone())
                    .map_err(|message| TrainError::Init {
                        path: path.clone(),
                        message,
                    })?;
            }
            t
        }
    };
    let curve_path = req.out.join("curve.csv");
    let curve_on = if req.curve_on.is_empty() {
        std::slice::from_ref(&req.task)
    } else {
        &req.curve_on[..]
    };
    let mut others: Vec<Option<Box<dyn Env>>> = Vec::new();
    for task in curve_on {
        if *task == req.task {
            others.push(None);
        } else if task.sumo().is_some() {
            return Err(TrainError::CurveTask {
                task: req.task.to_string(),
                other: task.to_string(),
            });
        } else {
            others.push(Some(sim::open(task, req.sim.clone())?));
        }
    }
    let mut record = |t: &mut Trainer,
                      env: &mut dyn Env,
                      on_event: &mut dyn FnMut(TrainEvent)|
     -> Result<(), TrainError> {
        for (task, other) in curve_on.iter().zip(others.iter_mut()) {
            let env: &mut dyn Env = match other {
                Some(e) => e.as_mut(),
                None => &mut *env,
            };
            on_event(TrainEvent::Curve(t.record_curve_point(task.name(), env)?));
        }
        Ok(())
    };
    if t.iteration == 0 && t.config.evaluates_at(0) && t.curve.is_empty() {
        record(&mut t, env, &mut on_event)?;
    }
    // `curve.csv` is the curve of the newest checkpoint: not rewritten while
    // the run makes one below a checkpoint it will jump to.
    let last_jump = route.jumps.last().map_or(0, |j| j.load);
    // A folder that was there and is gone was deleted under the run: a
    // checkpoint must not appear in a new one that its journal never sees.
    let folder_was_there = std::cell::Cell::new(req.out.is_dir());
    let save =
        |t: &Trainer, stop: bool, on_event: &mut dyn FnMut(TrainEvent)| -> Result<(), TrainError> {
            if folder_was_there.get() && !req.out.is_dir() {
                return Err(TrainError::FolderGone {
                    dir: req.out.clone(),
                    iteration: t.iteration,
                });
            }
            let path = checkpoint_path(&req.out, t.iteration);
            let sha256 = checkpoint::save(t, &path)?;
            folder_was_there.set(true);
            if t.iteration >= last_jump {
                write_curve(&curve_path, &t.curve)?;
            }
            on_event(TrainEvent::Checkpoint {
                iteration: t.iteration,
                path,
                sha256,
                stop,
            });
            Ok(())
        };
    while t.iteration < req.iterations {
        let outcome = t.iterate(env)?;
        on_event(TrainEvent::Iteration {
            iteration: t.iteration,
            total: req.iterations,
            outcome,
            recent_success: t.recent_success(),
        });
        if t.config.evaluates_at(t.iteration) {
            record(&mut t, env, &mut on_event)?;
        }
        let every = req.checkpoint_every.max(1);
        let stopping = req.stop.as_ref().is_some_and(|s| s.load(Ordering::SeqCst));
        let scheduled = t.iteration % every == 0
            || t.iteration == req.iterations
            || req.extra_checkpoints.contains(&t.iteration);
        if scheduled || stopping {
            save(&t, !scheduled, &mut on_event)?;
        }
        if stopping {
            return Err(TrainError::Interrupted {
                iteration: t.iteration,
            });
        }
        // Made a checkpoint it lacked: on from the newest one it has below the next.
        if let Some(next) = route.after(t.iteration).filter(|&n| n > t.iteration) {
            t = resume(next, &mut on_event)?;
            write_curve(&curve_path, &t.curve)?;
        }
    }
    if !checkpoint_path(&req.out, t.iteration).exists() {
        save(&t, false, &mut on_event)?;
    }
    Ok(t)
}
