//! One `xfer run`: validate the spec, plan it, decide what is already done
//! (checked against the store and the checkpoint hashes) and why the rest
//! runs, execute it, and record every event. Also the read side: what
//! `xfer plan` and `xfer status` show.
use std::collections::{BTreeMap, HashSet};
use std::fmt;
use std::path::{Path, PathBuf};

use sha2::{Digest, Sha256};

use crate::exec::protocol::WorkerJob;
use crate::exec::{self, JobEvent, Outcome, WorkItem};
use crate::plan::{Plan, Unit};
use crate::rl::checkpoint;
use crate::rl::train::checkpoint_path;
use crate::spec::{self, Spec, SpecErrors};
use crate::store::{RecordingRow, Store, StoreError};

/// Why a job runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Reason {
    New,
    ParametersChanged,
    BudgetRaised,
    FailedBefore,
    Interrupted,
    CheckpointMissing,
}

impl fmt::Display for Reason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Reason::New => "new",
            Reason::ParametersChanged => "parameters changed",
            Reason::BudgetRaised => "budget raised",
            Reason::FailedBefore => "failed before",
            Reason::Interrupted => "interrupted",
            Reason::CheckpointMissing => "checkpoint missing or changed",
        })
    }
}

/// Errors of a sweep.
#[derive(Debug, thiserror::Error)]
pub enum SweepError {
    #[error(transparent)]
    Spec(#[from] SpecErrors),
    #[error(transparent)]
    Store(#[from] StoreError),
    #[error("{} job(s) failed:\n{}", .0.len(), .0.iter().map(|(l, e)| format!("  - {l}: {e}")).collect::<Vec<_>>().join("\n"))]
    Failed(Vec<(String, String)>),
    #[error("interrupted; completed work is stored, and running `xfer run` again carries on")]
    Interrupted,
}

/// A validated, planned spec and where its runs live.
pub struct Planned {
    pub spec: Spec,
    pub plan: Plan,
    pub spec_file: String,
    pub spec_sha256: String,
    pub checkpoints: PathBuf,
}

/// Validates and plans a spec file; nothing is written.
pub fn prepare(file: &Path) -> Result<Planned, SweepError> {
    let spec = spec::load(file)?;
    let text = std::fs::read(file).unwrap_or_default();
    let sha: String = Sha256::digest(&text).iter().map(|b| format!("{b:02x}")).collect();
    let plan = Plan::build(&spec);
    let checkpoints = std::env::current_dir().map(|d| d.join(&spec.checkpoints)).unwrap_or_else(|_| spec.checkpoints.clone());
    Ok(Planned { spec_file: file.display().to_string(), spec_sha256: sha, plan, spec, checkpoints })
}

impl Planned {
    /// The label of a unit: its first stage entry, e.g. `finetune[source=right,target=left] seed 0`.
    pub fn label(&self, unit: Unit) -> String {
        let id = self.plan.unit_id(unit);
        let mut entries = self.plan.entries.iter().filter(|e| &e.job == id);
        match entries.next() {
            Some(e) => {
                let more = entries.count();
                let b = if e.bindings.is_empty() { String::new() } else { format!("[{}]", e.bindings) };
                let extra = if more > 0 { format!(" (+{more} more)") } else { String::new() };
                format!("{}{b} seed {}{extra}", e.stage, e.seed)
            }
            None => id.clone(),
        }
    }

    fn run_dir(&self, run: &str) -> PathBuf {
        self.checkpoints.join(run)
    }

    /// Whether each unit is done, or why it runs. Without a store, everything is new.
    pub fn decide(&self, store: Option<&Store>) -> Result<Vec<(Unit, Option<Reason>)>, StoreError> {
        let mut out = Vec::new();
        for unit in self.plan.order() {
            let id = self.plan.unit_id(unit).clone();
            let Some(store) = store else {
                out.push((unit, Some(Reason::New)));
                continue;
            };
            let state = store.job_state(&id)?;
            let reason = match (&state, unit) {
                (None, _) => {
                    let mut changed = false;
                    for e in self.plan.entries.iter().filter(|e| e.job == id) {
                        if let Some(prev) = store.previous_entry_job(&self.spec_file, &e.stage, &e.bindings, e.seed)? {
                            changed |= prev != id;
                        }
                    }
                    Some(if changed { Reason::ParametersChanged } else { Reason::New })
                }
                (Some(s), Unit::Run(i)) if s.status == "done" => {
                    let run = &self.plan.runs[i];
                    let path = checkpoint_path(&self.run_dir(&id), run.iterations);
                    let on_disk = checkpoint::verify(&path).ok();
                    let recorded = store.checkpoint_sha(&id, run.iterations)?;
                    if (s.progress as u64) < run.iterations {
                        Some(Reason::BudgetRaised)
                    } else if on_disk.is_none() || on_disk != recorded {
                        Some(Reason::CheckpointMissing)
                    } else {
                        None
                    }
                }
                (Some(s), Unit::Eval(_)) if s.status == "done" => None,
                (Some(s), _) if s.status == "failed" => Some(Reason::FailedBefore),
                (Some(s), _) if s.status == "interrupted" || s.status == "running" => Some(Reason::Interrupted),
                (Some(_), _) => Some(Reason::New),
            };
            out.push((unit, reason));
        }
        Ok(out)
    }

    fn work_item(&self, unit: Unit, todo: &HashSet<String>) -> WorkItem {
        let id = self.plan.unit_id(unit).clone();
        let (job, upstream) = match unit {
            Unit::Run(i) => {
                let r = &self.plan.runs[i];
                let init = r.spec.init.as_ref().map(|m| checkpoint_path(&self.run_dir(&m.run), m.iteration));
                (
                    WorkerJob::Train {
                        task: r.spec.task.clone(),
                        curve_on: r.spec.curve_on.clone(),
                        sim: r.spec.sim.clone(),
                        dqn: r.spec.dqn.clone(),
                        seed: r.spec.seed,
                        iterations: r.iterations,
                        checkpoint_every: r.checkpoint_every,
                        needed: r.needed.clone(),
                        init,
                        out: self.run_dir(&id),
                    },
                    r.spec.init.as_ref().map(|m| m.run.clone()),
                )
            }
            Unit::Eval(i) => {
                let e = &self.plan.evals[i];
                (
                    WorkerJob::Evaluate {
                        checkpoint: checkpoint_path(&self.run_dir(&e.spec.model.run), e.spec.model.iteration),
                        task: e.spec.task.clone(),
                        sim: e.spec.sim.clone(),
                        episodes: e.spec.episodes,
                        seed: e.spec.seed,
                    },
                    Some(e.spec.model.run.clone()),
                )
            }
        };
        let after = upstream.into_iter().filter(|u| todo.contains(u)).collect();
        WorkItem { id, label: self.label(unit), job, after }
    }
}

/// Runs a spec to completion (or interruption), recording into `db`.
pub fn run(file: &Path, db: &Path, workers: Option<usize>, mut on_event: impl FnMut(&Planned, &JobEvent, usize)) -> Result<Outcome, SweepError> {
    let planned = prepare(file)?;
    let mut store = Store::open_writer(db)?;
    let decisions = planned.decide(Some(&store))?;
    let recordings: Vec<RecordingRow> = planned
        .spec
        .recordings
        .iter()
        .map(|(task, r)| RecordingRow {
            sha256: r.sha256.clone(),
            name: task.name().to_owned(),
            file: r.file.display().to_string(),
            synthetic: r.info.synthetic,
            source: r.info.source.clone(),
            tracks: r.tracks.len(),
            rows: r.rows(),
            duration_s: r.end - r.start,
        })
        .collect();
    store.record_plan(&planned.spec_file, &recordings, &planned.plan)?;
    store.begin_sweep(&planned.spec_file, &planned.spec_sha256)?;
    let todo: HashSet<String> = decisions.iter().filter(|(_, r)| r.is_some()).map(|(u, _)| planned.plan.unit_id(*u).clone()).collect();
    let items: Vec<WorkItem> = decisions.iter().filter(|(_, r)| r.is_some()).map(|(u, _)| planned.work_item(*u, &todo)).collect();
    let total = items.len();
    let workers = workers.or(planned.spec.workers).unwrap_or_else(|| std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1));
    let mut store_error = None;
    let outcome = exec::execute(items, workers, &exec::scheduler::worker_exe(), |e| {
        if store_error.is_none() {
            if let Err(err) = store.apply(e) {
                store_error = Some(err);
            }
        }
        on_event(&planned, e, total);
    });
    if let Some(e) = store_error {
        return Err(e.into());
    }
    let status = if outcome.interrupted { "interrupted" } else if outcome.failed.is_empty() { "done" } else { "failed" };
    store.finish_sweep(status)?;
    if !outcome.failed.is_empty() {
        let labels: BTreeMap<&String, String> = decisions.iter().map(|(u, _)| (planned.plan.unit_id(*u), planned.label(*u))).collect();
        return Err(SweepError::Failed(outcome.failed.iter().map(|(j, e)| (labels.get(j).cloned().unwrap_or_else(|| j.clone()), e.clone())).collect()));
    }
    if outcome.interrupted {
        return Err(SweepError::Interrupted);
    }
    Ok(outcome)
}
