//! One `xfer run`: validate the spec, plan it, reconcile the store with the
//! job folders (journals and checkpoint files are the truth), decide what is
//! already done (checked against the store and the checkpoint hashes) and
//! why the rest runs, execute it, and record every event. Also the read
//! side: what `xfer plan` and `xfer status` show.
use std::collections::{BTreeMap, HashMap, HashSet};
use std::fmt;
use std::path::{Path, PathBuf};

use sha2::{Digest, Sha256};

use crate::exec::journal::{self, JournalError};
use crate::exec::protocol::{TrainRequest, WorkerJob};
use crate::exec::{self, JobEvent, JobGraph, Slurm, SlurmOptions, StallRule, WalkResult, WorkItem};
use crate::plan::job::Evaluated;
use crate::plan::{cost, resume, JobId, JobStatus, Plan, Unit};
use crate::rl::checkpoint_file::{self as checkpoint, path as checkpoint_path};
use crate::spec::{self, Spec, SpecErrors};
use crate::store::{Location, RecordingRow, Store, StoreError};

/// Why a job runs.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Reason {
    New,
    ParametersChanged,
    BudgetRaised,
    FailedBefore,
    Interrupted,
    /// A finished run lacks checkpoints that it or other jobs need.
    Remake(Remake),
    /// A finished run's final checkpoint verifies but is not the one on record.
    CheckpointChanged {
        iteration: u64,
    },
}

/// Checkpoints a finished run makes again, and how (`plan::resume`).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Remake {
    /// Each one: its iteration, whether a file is there (that does not
    /// verify), and who needs it ("for" its first user, or "(final)" for
    /// the run's own last checkpoint).
    pub missing: Vec<(u64, bool, String)>,
    /// Where the run starts (0: from scratch), and the iterations it trains.
    pub from: u64,
    pub trains: u64,
}

impl fmt::Display for Reason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Reason::New => f.write_str("new"),
            Reason::ParametersChanged => f.write_str("parameters changed"),
            Reason::BudgetRaised => f.write_str("budget raised"),
            Reason::FailedBefore => f.write_str("failed before"),
            Reason::Interrupted => f.write_str("interrupted"),
            Reason::CheckpointChanged { iteration } => write!(
                f,
                "final checkpoint @{iteration} is not the one on record: recorded as it is"
            ),
            Reason::Remake(r) => {
                let each: Vec<String> = r
                    .missing
                    .iter()
                    .map(|(it, damaged, by)| {
                        format!(
                            "@{it} {by} {}",
                            if *damaged {
                                "does not verify"
                            } else {
                                "is not on disk"
                            }
                        )
                    })
                    .collect();
                let from = if r.from == 0 {
                    "from scratch".to_owned()
                } else {
                    format!("from @{}", r.from)
                };
                write!(
                    f,
                    "checkpoint {}: made again in {} iteration(s) {from}",
                    each.join(", "),
                    r.trains
                )
            }
        }
    }
}

/// Errors of a sweep.
#[derive(Debug, thiserror::Error)]
pub enum SweepError {
    #[error(transparent)]
    Spec(#[from] SpecErrors),
    #[error(transparent)]
    Store(#[from] StoreError),
    #[error("cannot bring the database in line with the job folders")]
    Journal(#[from] JournalError),
    #[error("{} job(s) failed:\n{}", .0.len(), .0.iter().map(|(l, e)| format!("  - {l}: {e}")).collect::<Vec<_>>().join("\n"))]
    Failed(Vec<(String, String)>),
    #[error("interrupted; completed work is stored, and running `xfer run` again carries on")]
    Interrupted,
    #[error("a filesystem is full, so the sweep stopped starting jobs ({failed} failed, {blocked} not started): {error}\n  (hint: free space on the filesystem named above (the checkpoint folder, `checkpoints:` in the spec, or the database's), or point `checkpoints:` at a larger one; then run `xfer run` again: finished jobs and verified checkpoints are kept, the stopped jobs resume from their last checkpoint)")]
    DiskFull {
        error: String,
        failed: usize,
        blocked: usize,
    },
    #[error("the filesystem {mount} that holds the database {db} is full")]
    DatabaseFull {
        db: String,
        mount: String,
        #[source]
        source: StoreError,
    },
    #[error("a folder cannot be written (a read-only filesystem, or no permission), so the sweep stopped starting jobs ({failed} failed, {blocked} not started): {error}\n  (hint: make the folder named above writable (remount its filesystem read-write, or give this user write permission), or point `checkpoints:` in the spec elsewhere; then run `xfer run` again: finished jobs and verified checkpoints are kept, the stopped jobs resume from their last checkpoint)")]
    Unwritable {
        error: String,
        failed: usize,
        blocked: usize,
    },
    #[error(
        "detached: {0} job(s) keep running on the cluster\n  (hint: `xfer status FILE` shows them, `xfer run FILE` reattaches, `xfer cancel FILE` stops them)"
    )]
    Detached(usize),
    #[error("the checkpoint folder `{0}` is not an absolute path; the Slurm executor needs one on a filesystem every node shares\n  (hint: set `checkpoints: /shared/…/checkpoints` in the spec)")]
    RelativeCheckpoints(PathBuf),
    #[error("{}", elsewhere(.recorded, .spec, .here, .ran_in.as_deref()))]
    CheckpointsElsewhere {
        /// The folder the store's checkpoint files of this plan's runs are in.
        recorded: PathBuf,
        /// `checkpoints:` as the spec says it, and the folder it names here.
        spec: PathBuf,
        here: PathBuf,
        /// Where a relative `checkpoints:` names `recorded`.
        ran_in: Option<PathBuf>,
    },
    #[error("cannot use Slurm: {0}")]
    Slurm(String),
    #[error("invalid --seeds: {0}\n  (hint: list each seed once, separated by commas, e.g. --seeds 0,1,2)")]
    Seeds(String),
    #[error("the plan has {jobs} jobs, expected to take {} of one worker: more than {LARGE_PLAN_JOBS}\n  (hint: `xfer plan` shows each stage's product; narrow its axes or seeds, or pass --yes to run it anyway)", hours(*.expected_s))]
    TooLarge { jobs: usize, expected_s: f64 },
}

/// Plans with more jobs than this run only with `--yes` (`check_size`).
pub const LARGE_PLAN_JOBS: usize = 10_000;

/// The message of `SweepError::CheckpointsElsewhere`.
fn elsewhere(recorded: &Path, spec: &Path, here: &Path, ran_in: Option<&Path>) -> String {
    let from = if spec.is_relative() {
        " from the current directory"
    } else {
        ""
    };
    let run_from = ran_in.map_or(String::new(), |d| {
        format!("run from {}, where this plan ran, or ", d.display())
    });
    format!(
        "this plan's runs have their checkpoints recorded under {}, but `checkpoints: {}` in the spec names {}{from}, which holds none of its job folders: run as it is, every finished training run would be made again from scratch\n  (hint: {run_from}set `checkpoints: {}` in the spec, or move that folder to {}; to make the runs again from scratch on purpose, use another database (--db))",
        recorded.display(),
        spec.display(),
        here.display(),
        recorded.display(),
        here.display(),
    )
}

/// "3.2 h" or "41 min".
pub fn hours(seconds: f64) -> String {
    // + 0.0: nothing to run sums to -0.0, which would print "-0 min".
    let seconds = seconds + 0.0;
    if seconds >= 5400.0 {
        format!("{:.1} h", seconds / 3600.0)
    } else {
        format!("{:.0} min", (seconds / 60.0).ceil())
    }
}

/// The expected time of every job of a plan from nothing, seconds of one worker (`plan::cost`).
pub fn expected_s(plan: &crate::plan::Plan) -> f64 {
    plan.order()
        .into_iter()
        .map(|u| crate::plan::cost::unit_s(plan, u, 0))
        .sum()
}

/// Refuses a plan of more than `LARGE_PLAN_JOBS` jobs unless `yes`: a
/// matrix of axes grows as their product, and a typo there should not start
/// a month of work.
pub fn check_size(planned: &Planned, yes: bool) -> Result<(), SweepError> {
    let jobs = planned.plan.runs.len() + planned.plan.evals.len();
    if jobs > LARGE_PLAN_JOBS && !yes {
        return Err(SweepError::TooLarge {
            jobs,
            expected_s: expected_s(&planned.plan),
        });
    }
    Ok(())
}

/// Where a sweep's jobs run.
#[derive(Clone, Debug, Default)]
pub enum Executor {
    /// Worker processes on this machine.
    #[default]
    Local,
    /// One Slurm job each.
    Slurm(SlurmOptions),
}

/// What reconciling the store with the job folders did.
#[derive(Debug, Default, PartialEq)]
pub struct Reconciled {
    /// Jobs whose journal had lines the store had not ingested.
    pub ingested: usize,
    /// Checkpoint files on disk without a journal entry, verified and recorded.
    pub adopted: usize,
    /// Runs recorded as done from their verified final checkpoint.
    pub completed: usize,
    /// Checkpoint files that failed verification, moved aside (`.corrupt`).
    pub discarded: Vec<PathBuf>,
}

impl Reconciled {
    /// One line saying what was recovered, if anything was.
    pub fn summary(&self) -> Option<String> {
        (self.ingested + self.adopted + self.completed > 0).then(|| {
            format!(
                "recovered from the job folders: {} journal(s) with unrecorded results, {} unrecorded checkpoint(s), {} finished run(s)",
                self.ingested, self.adopted, self.completed
            )
        })
    }
}

/// A job about to run, for whoever shows progress.
#[derive(Clone, Debug)]
pub struct PlannedJob {
    pub id: JobId,
    pub label: String,
    /// Expected seconds of work left (`plan::cost`).
    pub cost: f64,
    /// For a training run, the iteration it resumes from.
    pub start: u64,
}

/// What `run` reports as it goes.
pub enum Observed<'a> {
    /// What is about to run (before anything starts).
    Planned(&'a [PlannedJob]),
    /// The store has been brought in line with the job folders.
    Reconciled(&'a Reconciled),
    Job(&'a JobEvent),
}

/// A validated, planned spec and where its runs live.
pub struct Planned {
    pub spec: Spec,
    pub plan: Plan,
    pub spec_file: String,
    pub spec_sha256: String,
    pub checkpoints: PathBuf,
}

/// Validates and plans a spec file; nothing is written. `seeds` (from
/// `--seeds`) replaces the spec's `seeds`: jobs are content-addressed, so a
/// run of fewer seeds and a later run of all of them share every job of the
/// seeds they have in common.
pub fn prepare(file: &Path, seeds: Option<&[u64]>) -> Result<Planned, SweepError> {
    let mut spec = spec::load(file)?;
    if let Some(seeds) = seeds {
        spec.seeds = checked_seeds(seeds)?;
    }
    let text = std::fs::read(file).unwrap_or_default();
    let sha = hex::encode(Sha256::digest(&text));
    let plan = Plan::build(&spec);
    let checkpoints = std::env::current_dir()
        .map(|d| d.join(&spec.checkpoints))
        .unwrap_or_else(|_| spec.checkpoints.clone());
    Ok(Planned {
        spec_file: file.display().to_string(),
        spec_sha256: sha,
        plan,
        spec,
        checkpoints,
    })
}

/// The seeds of `--seeds`, each once.
fn checked_seeds(seeds: &[u64]) -> Result<Vec<u64>, SweepError> {
    if seeds.is_empty() {
        return Err(SweepError::Seeds("no seeds given".into()));
    }
    for (i, s) in seeds.iter().enumerate() {
        if seeds[..i].contains(s) {
            return Err(SweepError::Seeds(format!("seed {s} is given twice")));
        }
    }
    Ok(seeds.to_vec())
}

impl Planned {
    /// The label of a unit: its first stage entry, e.g. `finetune[source=right,target=left] seed 0`.
    pub fn label(&self, unit: Unit) -> String {
        let id = self.plan.unit_id(unit);
        let mut entries = self.plan.entries_of(id);
        match entries.next() {
            Some(e) => {
                let more = entries.count();
                let b = if e.bindings.is_empty() {
                    String::new()
                } else {
                    format!("[{}]", e.bindings)
                };
                let extra = if more > 0 {
                    format!(" (+{more} more)")
                } else {
                    String::new()
                };
                format!("{}{b} seed {}{extra}", e.stage, e.seed)
            }
            None => id.to_string(),
        }
    }

    /// A job's folder: job file, journal and (for runs) checkpoints.
    pub fn job_dir(&self, job: &JobId) -> PathBuf {
        self.checkpoints.join(job)
    }

    /// Refuses a checkpoint folder that holds none of the plan's job folders
    /// while checkpoint files the store records for its runs exist in
    /// another: a run from another directory, with `checkpoints:` relative,
    /// would otherwise make every finished run again (and `reconcile` would
    /// forget where each journal was read to). Reads only: one `stat` when
    /// a job folder is where the spec says, else one query.
    pub fn check_folder(&self, store: &Store) -> Result<(), SweepError> {
        let order = self.plan.order();
        if order
            .iter()
            .any(|u| self.job_dir(self.plan.unit_id(*u)).exists())
        {
            return Ok(());
        }
        // No job folder is here, so a recorded file that exists is in another folder.
        let recorded = store.a_checkpoint_path_per_job()?;
        for unit in order {
            let Some(file) = recorded.get(self.plan.unit_id(unit).as_str()) else {
                continue;
            };
            // <checkpoints>/<job>/<file>
            let Some(root) = file.parent().and_then(Path::parent) else {
                continue;
            };
            if file.is_file() {
                let spec = &self.spec.checkpoints;
                let ran_in = (spec.is_relative() && root.ends_with(spec)).then(|| {
                    root.ancestors()
                        .nth(spec.components().count())
                        .unwrap_or(root)
                        .to_owned()
                });
                return Err(SweepError::CheckpointsElsewhere {
                    recorded: root.to_owned(),
                    spec: spec.clone(),
                    here: self.checkpoints.clone(),
                    ran_in,
                });
            }
        }
        Ok(())
    }

    /// Brings the store in line with the job folders: ingests every journal
    /// from its stored offset; records checkpoint files that have no journal
    /// entry (a kill between publishing one and journaling it) once their own
    /// hash verifies, and moves aside any that do not; and records a run
    /// whose verified final checkpoint exists as done. Jobs the store does
    /// not know yet are left for `record_plan`.
    pub fn reconcile(&self, store: &mut Store) -> Result<Reconciled, SweepError> {
        let mut r = Reconciled::default();
        for unit in self.plan.order() {
            let id = self.plan.unit_id(unit);
            let dir = self.job_dir(id);
            let Some(state) = store.job_state(id)? else {
                continue;
            };
            // A journal being rewritten by a new worker can read torn once; read again.
            let batch = match journal::read(&dir, state.journal_offset) {
                Err(JournalError::Corrupt { .. }) => journal::read(&dir, state.journal_offset)?,
                other => other?,
            };
            let missing = !journal::path(&dir).exists();
            let batch = if missing && state.journal_offset > 0 {
                journal::Batch::default()
            } else {
                batch
            };
            if batch.from != state.journal_offset || batch.to != state.journal_offset {
                store.ingest(id, &batch)?;
                r.ingested += 1;
            }
            let Unit::Run(i) = unit else { continue };
            let mut recorded = store.checkpoints_of(id)?;
            for (iteration, path) in checkpoint::list(&dir) {
                // One written where a run was stopped is for resuming only.
                if recorded.contains_key(&iteration) || !self.plan.runs[i].schedules(iteration) {
                    continue;
                }
                match checkpoint::verify(&path) {
                    Ok(sha) => {
                        // Written by the last attempt the journal names (see `journal::Entry::Started`).
                        store.adopt_checkpoint(
                            id,
                            iteration,
                            &path,
                            &sha,
                            journal::last_signature(&dir).as_deref(),
                        )?;
                        recorded.insert(iteration, sha);
                        r.adopted += 1;
                    }
                    Err(_) => {
                        let aside = path.with_extension("ckpt.corrupt");
                        if std::fs::rename(&path, &aside).is_ok() {
                            r.discarded.push(aside);
                        }
                    }
                }
            }
            let budget = self.plan.runs[i].iterations;
            let state = store.job_state(id)?.expect("known job");
            if state.status != JobStatus::Done || (state.progress as u64) < budget {
                if let Some(sha) = recorded.get(&budget) {
                    if checkpoint::verify(&checkpoint_path(&dir, budget))
                        .ok()
                        .as_ref()
                        == Some(sha)
                    {
                        store.mark_done(id, budget, sha)?;
                        r.completed += 1;
                    }
                }
            }
        }
        Ok(r)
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
                    for e in self.plan.entries_of(&id) {
                        if let Some(prev) = store.previous_entry_job(
                            &self.spec_file,
                            &e.stage,
                            &e.bindings,
                            e.seed,
                        )? {
                            changed |= prev != id;
                        }
                    }
                    Some(if changed {
                        Reason::ParametersChanged
                    } else {
                        Reason::New
                    })
                }
                (Some(s), Unit::Run(i)) if s.status == JobStatus::Done => {
                    let run = &self.plan.runs[i];
                    let dir = self.job_dir(&id);
                    let on_disk = checkpoint::verify(&checkpoint_path(&dir, run.iterations)).ok();
                    if (s.progress as u64) < run.iterations {
                        Some(Reason::BudgetRaised)
                    } else {
                        // What the next attempt would make, and from where: the worker takes the same route.
                        let files: Vec<u64> = checkpoint::list(&dir)
                            .into_iter()
                            .map(|(it, _)| it)
                            .collect();
                        let route = resume::route(run.iterations, &run.needed, &files, |it| {
                            if it == run.iterations {
                                on_disk.is_some()
                            } else {
                                checkpoint::verify(&checkpoint_path(&dir, it)).is_ok()
                            }
                        });
                        if !route.missing.is_empty() {
                            let missing = route
                                .missing
                                .iter()
                                .map(|&it| (it, files.contains(&it), self.needed_by(unit, it)))
                                .collect();
                            Some(Reason::Remake(Remake {
                                missing,
                                from: route.start(),
                                trains: route.trains,
                            }))
                        } else if on_disk != store.checkpoint_sha(&id, run.iterations)? {
                            Some(Reason::CheckpointChanged {
                                iteration: run.iterations,
                            })
                        } else {
                            None
                        }
                    }
                }
                (Some(s), Unit::Eval(_)) if s.status == JobStatus::Done => None,
                (Some(s), _) if s.status == JobStatus::Failed => Some(Reason::FailedBefore),
                (Some(s), _) if matches!(s.status, JobStatus::Interrupted | JobStatus::Running) => {
                    Some(Reason::Interrupted)
                }
                (Some(_), _) => Some(Reason::New),
            };
            out.push((unit, reason));
        }
        Ok(out)
    }

    /// Who needs a run's checkpoint at `iteration`: the first job that
    /// waits on it (with how many more), else the shorter stage entry it
    /// serves, else "(final)" (the run's own last checkpoint).
    fn needed_by(&self, unit: Unit, iteration: u64) -> String {
        let id = self.plan.unit_id(unit);
        let budget = match unit {
            Unit::Run(i) => Some(self.plan.runs[i].iterations),
            Unit::Eval(_) => None,
        };
        let users: Vec<String> = self
            .plan
            .graph
            .edge_indices()
            .filter(|&e| {
                let (up, _) = self.plan.graph.edge_endpoints(e).expect("edge");
                self.plan.graph[up] == unit && self.plan.graph[e].iteration == iteration
            })
            .map(|e| {
                self.label(self.plan.graph[self.plan.graph.edge_endpoints(e).expect("edge").1])
            })
            .chain(
                self.plan
                    .entries
                    .iter()
                    .filter(|e| {
                        &e.job == id && e.iteration == Some(iteration) && Some(iteration) != budget
                    })
                    .map(|e| {
                        let b = if e.bindings.is_empty() {
                            String::new()
                        } else {
                            format!("[{}]", e.bindings)
                        };
                        format!("{}{b} seed {}", e.stage, e.seed)
                    }),
            )
            .collect();
        match users.len() {
            0 => "(final)".to_owned(),
            1 => format!("for {}", users[0]),
            n => format!("for {} and {} more", users[0], n - 1),
        }
    }

    /// A unit's work item, the iteration it starts from (for a run) and the
    /// needed checkpoints it will make again (`plan::resume::route_in`: the worker
    /// takes the same route).
    fn work_item(
        &self,
        unit: Unit,
        store: &Store,
    ) -> Result<(WorkItem, u64, Vec<u64>), StoreError> {
        let id = self.plan.unit_id(unit).clone();
        let state = store.job_state(&id)?;
        let offset = state.as_ref().map_or(0, |s| s.journal_offset);
        let (job, start, left, remade) = match unit {
            Unit::Run(i) => {
                let r = &self.plan.runs[i];
                let init = r
                    .spec
                    .init
                    .as_ref()
                    .map(|m| checkpoint_path(&self.job_dir(&m.run), m.iteration));
                let req = TrainRequest {
                    task: r.spec.task.clone(),
                    curve_on: r.spec.curve_on.clone(),
                    sim: r.spec.sim.clone(),
                    config: r.spec.dqn.clone(),
                    seed: r.spec.seed,
                    iterations: r.iterations,
                    checkpoint_every: r.checkpoint_every,
                    extra_checkpoints: r.needed.clone(),
                    init,
                    out: self.job_dir(&id),
                    stop: None,
                };
                let route = resume::route_in(&req.out, req.iterations, &req.extra_checkpoints);
                (
                    WorkerJob::Train(req),
                    route.start(),
                    route.trains,
                    route.missing,
                )
            }
            Unit::Eval(i) => {
                let e = &self.plan.evals[i];
                let job = match &e.spec.of {
                    Evaluated::Model(model) => WorkerJob::Evaluate {
                        checkpoint: checkpoint_path(&self.job_dir(&model.run), model.iteration),
                        task: e.spec.task.clone(),
                        sim: e.spec.sim.clone(),
                        episodes: e.spec.episodes,
                        seed: e.spec.seed,
                    },
                    Evaluated::Policy(policy) => WorkerJob::Baseline {
                        policy: *policy,
                        task: e.spec.task.clone(),
                        sim: e.spec.sim.clone(),
                        episodes: e.spec.episodes,
                        seed: e.spec.seed,
                    },
                };
                (job, 0, 0, Vec::new())
            }
        };
        // A run costs what it trains (a jump skips what it has), counted from the end.
        let done = match unit {
            Unit::Run(i) => self.plan.runs[i].iterations.saturating_sub(left),
            Unit::Eval(_) => 0,
        };
        let cost = cost::unit_s(&self.plan, unit, done);
        Ok((
            WorkItem {
                dir: self.job_dir(&id),
                id,
                label: self.label(unit),
                job,
                offset,
                cost,
                stall: self.stall_rule(unit),
            },
            start,
            remade,
        ))
    }

    /// When a unit counts as stalled: the spec's (or `--stall-timeout`'s)
    /// limit, else ten times its longest expected gap between two progress
    /// notifications, at least a minute (`exec::stall`).
    pub fn stall_rule(&self, unit: Unit) -> StallRule {
        let limit = match self.spec.stall.timeout_s {
            Some(s) => std::time::Duration::from_secs_f64(s),
            None => exec::stall::default_limit(cost::progress_gap_s(&self.plan, unit)),
        };
        StallRule {
            limit,
            retries: self.spec.stall.retries,
        }
    }

    /// The plan's graph restricted to the jobs in `todo`, without the edges
    /// whose checkpoint is already recorded and on disk, and not about to
    /// be made again (it does not verify).
    fn job_graph(
        &self,
        todo: &HashSet<Unit>,
        store: &Store,
    ) -> Result<(JobGraph, Vec<PlannedJob>), StoreError> {
        let mut items = HashMap::new();
        let mut planned = Vec::new();
        let mut remade: HashSet<(JobId, u64)> = HashSet::new();
        for &u in todo {
            let (item, start, remakes) = self.work_item(u, store)?;
            planned.push(PlannedJob {
                id: item.id.clone(),
                label: item.label.clone(),
                cost: item.cost,
                start,
            });
            remade.extend(remakes.into_iter().map(|it| (item.id.clone(), it)));
            items.insert(u, item);
        }
        let mut graph = self
            .plan
            .graph
            .filter_map(|_, u| items.remove(u), |_, n| Some(*n));
        let mut have = HashSet::new();
        for e in graph.edge_indices() {
            let (up, _) = graph.edge_endpoints(e).expect("edge");
            let (id, needs) = (&graph[up].id, graph[e].iteration);
            if store.checkpoint_sha(id, needs)?.is_some()
                && checkpoint_path(&self.job_dir(id), needs).exists()
                && !remade.contains(&(id.clone(), needs))
            {
                have.insert(e);
            }
        }
        graph.retain_edges(|_, e| !have.contains(&e));
        planned.sort_by(|a, b| b.cost.total_cmp(&a.cost));
        Ok((graph, planned))
    }
}

/// Opens the store for `xfer plan` and `xfer status`, reconciled with the
/// job folders when no `xfer run` holds it (one that does keeps it in line
/// itself); `None` when there is no database yet.
pub fn open_reconciled(
    planned: &Planned,
    db: &Location,
) -> Result<Option<(Store, Reconciled)>, SweepError> {
    if !Store::exists(db)? {
        return Ok(None);
    }
    match Store::open_writer(db) {
        Ok(mut store) => {
            planned.check_folder(&store)?;
            let r = planned.reconcile(&mut store)?;
            Ok(Some((store, r)))
        }
        // A running `xfer run` keeps the store in line; a read-only role cannot.
        Err(StoreError::Busy { .. } | StoreError::NoWriteAccess { .. }) => {
            Ok(Some((Store::open_reader(db)?, Reconciled::default())))
        }
        Err(e) => Err(e.into()),
    }
}

/// A short tag naming a database on a cluster, in its jobs' names: from
/// the file's absolute path, or the server URL without its password.
fn db_tag(db: &Location) -> String {
    let name = match db {
        Location::Sqlite(p) => p
            .canonicalize()
            .unwrap_or_else(|_| p.to_owned())
            .to_string_lossy()
            .into_owned(),
        Location::Postgres(_) => db.display_name(),
    };
    hex::encode(&Sha256::digest(name.as_bytes())[..3])
}

/// Cancels the cluster jobs of a spec's sweep that are still alive (`xfer cancel`).
pub fn cancel(file: &Path, db: &Location) -> Result<Vec<u64>, SweepError> {
    let planned = prepare(file, None)?;
    // While a run holds the database it sees the jobs end and records them.
    let (mut store, writer) = match Store::open_writer(db) {
        Ok(s) => (s, true),
        Err(StoreError::Busy { .. }) => (Store::open_reader(db)?, false),
        Err(e) => return Err(e.into()),
    };
    let jobs: HashSet<&JobId> = planned
        .plan
        .runs
        .iter()
        .map(|r| &r.id)
        .chain(planned.plan.evals.iter().map(|e| &e.id))
        .collect();
    let open: Vec<_> = store
        .open_submissions()?
        .into_iter()
        .filter(|s| jobs.contains(&s.job))
        .collect();
    let (cancelled, ended) = exec::slurm::cancel(&open).map_err(SweepError::Slurm)?;
    if writer {
        store.end_submissions(&ended)?;
    }
    Ok(cancelled)
}

/// Runs a spec to completion (or interruption), recording into `db`;
/// `seeds` replaces the spec's seeds (see `prepare`), `stall_timeout` its
/// `executor.stall_timeout` (seconds, checked by the caller).
///
/// `executor` chooses where jobs run from the spec's `executor` section
/// (its Slurm options when it says `kind: slurm`), e.g. with flags over it.
pub fn run(
    file: &Path,
    db: &Location,
    seeds: Option<&[u64]>,
    workers: Option<usize>,
    stall_timeout: Option<f64>,
    executor: impl FnOnce(Option<&SlurmOptions>) -> Executor,
    mut observe: impl FnMut(&Planned, Observed<'_>),
) -> Result<WalkResult, SweepError> {
    let mut planned = prepare(file, seeds)?;
    if stall_timeout.is_some() {
        planned.spec.stall.timeout_s = stall_timeout;
    }
    let executor = &executor(planned.spec.executor.as_ref());
    if matches!(executor, Executor::Slurm(_)) && !planned.spec.checkpoints.is_absolute() {
        return Err(SweepError::RelativeCheckpoints(
            planned.spec.checkpoints.clone(),
        ));
    }
    let mut store = Store::open_writer(db)?;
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
    planned.check_folder(&store)?;
    store.record_plan(&planned.spec_file, &recordings, &planned.plan)?;
    store.begin_sweep(&planned.spec_file, &planned.spec_sha256)?;
    let reconciled = planned.reconcile(&mut store)?;
    observe(&planned, Observed::Reconciled(&reconciled));
    let decisions = planned.decide(Some(&store))?;
    let todo: HashSet<Unit> = decisions
        .iter()
        .filter(|(_, r)| r.is_some())
        .map(|(u, _)| *u)
        .collect();
    let (graph, jobs) = planned.job_graph(&todo, &store)?;
    observe(&planned, Observed::Planned(&jobs));
    let workers = workers.or(planned.spec.workers).unwrap_or_else(|| {
        std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1)
    });
    let mut store_error = None;
    let exe = exec::scheduler::worker_exe();
    let mut backend: Box<dyn exec::Backend> = match executor {
        Executor::Local => Box::new(exec::Local::new(workers, &exe)),
        Executor::Slurm(opts) => {
            let mut slurm = Slurm::new(opts.clone(), &exe, &db_tag(db), store.submission_counts()?);
            let items: HashMap<JobId, WorkItem> = graph
                .node_weights()
                .map(|w| (w.id.clone(), w.clone()))
                .collect();
            let (found, gone) = slurm
                .reattach(&store.open_submissions()?, &items)
                .map_err(SweepError::Slurm)?;
            for s in found {
                store.apply(&JobEvent::Submitted {
                    job: s.job,
                    name: s.name,
                    slurm_id: s.slurm_id,
                })?;
            }
            store.end_submissions(&gone.iter().map(|s| s.name.clone()).collect::<Vec<_>>())?;
            Box::new(slurm)
        }
    };
    let outcome = exec::walk(graph, backend.as_mut(), |e| {
        if store_error.is_none() {
            if let Err(err) = store.apply(e) {
                store_error = Some(err);
            }
        }
        observe(&planned, Observed::Job(e));
        store_error.is_none()
    });
    drop(backend);
    if let Some(e) = store_error {
        return Err(e.into());
    }
    if !outcome.detached.is_empty() {
        store.finish_sweep("interrupted")?;
        return Err(SweepError::Detached(outcome.detached.len()));
    }
    let status = if outcome.interrupted {
        "interrupted"
    } else if outcome.failed.is_empty() {
        "done"
    } else {
        "failed"
    };
    store.finish_sweep(status)?;
    if let Some((_, error)) = outcome
        .disk_full
        .as_ref()
        .filter(|(_, e)| crate::exec::event::unwritable(e))
    {
        return Err(SweepError::Unwritable {
            error: error.clone(),
            failed: outcome.failed.len(),
            blocked: outcome.blocked.len(),
        });
    }
    if let Some((_, error)) = &outcome.disk_full {
        return Err(SweepError::DiskFull {
            error: error.clone(),
            failed: outcome.failed.len(),
            blocked: outcome.blocked.len(),
        });
    }
    if !outcome.failed.is_empty() {
        let labels: BTreeMap<&JobId, String> = decisions
            .iter()
            .map(|(u, _)| (planned.plan.unit_id(*u), planned.label(*u)))
            .collect();
        return Err(SweepError::Failed(
            outcome
                .failed
                .iter()
                .map(|(j, e)| {
                    (
                        labels.get(j).cloned().unwrap_or_else(|| j.to_string()),
                        e.clone(),
                    )
                })
                .collect(),
        ));
    }
    if outcome.interrupted {
        return Err(SweepError::Interrupted);
    }
    Ok(outcome)
}

impl SweepError {
    /// Names the filesystem when the database's is full: SQLite's error
    /// says only "database or disk is full".
    pub fn naming_the_database(self, db: &Location) -> SweepError {
        match (self, db) {
            (SweepError::Store(source @ StoreError::Full(_)), Location::Sqlite(path)) => {
                SweepError::DatabaseFull {
                    db: path.display().to_string(),
                    mount: mount_point(path).map_or_else(
                        || "(unknown)".to_owned(),
                        |m| format!("mounted at {}", m.display()),
                    ),
                    source,
                }
            }
            (e, _) => e,
        }
    }
}

/// The mount point of the filesystem that holds `path`: the longest
/// mount point in /proc/mounts that is a prefix of its absolute folder.
fn mount_point(path: &Path) -> Option<PathBuf> {
    let dir = path
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let dir = dir.canonicalize().ok()?;
    let mounts = std::fs::read_to_string("/proc/mounts").ok()?;
    mounts
        .lines()
        .filter_map(|l| l.split_whitespace().nth(1))
        // /proc/mounts writes a space in a mount point as \040.
        .map(|m| PathBuf::from(m.replace("\\040", " ")))
        .filter(|m| dir.starts_with(m))
        .max_by_key(|m| m.as_os_str().len())
}

#[cfg(test)]
mod tests {
    //! The resume decisions on a real SQLite store and real job folders,
    //! without a worker: checkpoint files are envelopes around any body
    //! (`rl::checkpoint_file`), and journals are written as a worker would.
    use super::*;
    use crate::exec::journal::{Entry, Writer};
    use crate::rl::checkpoint_file;

    /// One 20-iteration run checkpointing every 10, and an evaluation of its
    /// checkpoint at 10: so its schedule is 10 and 20, and 10 is needed.
    const SPEC: &str = "checkpoints: CK\ntasks: [right]\ndefaults:\n  train: { checkpoint_every: 10 }\nstages:\n  scratch:\n    train: { task: right, iterations: BUDGET }\n  early:\n    evaluate: { model: scratch@10, task: right }\n";

    struct Sweep {
        dir: tempfile::TempDir,
        planned: Planned,
        store: Store,
    }

    fn sweep(budget: u64) -> Sweep {
        let dir = tempfile::tempdir().unwrap();
        let spec = SPEC
            .replace("BUDGET", &budget.to_string())
            .replace("CK", &dir.path().join("ck").display().to_string());
        std::fs::write(dir.path().join("spec.yaml"), spec).unwrap();
        let planned = prepare(&dir.path().join("spec.yaml"), None).unwrap();
        let mut store = Store::open_writer(&Location::Sqlite(dir.path().join("x.sqlite"))).unwrap();
        store
            .record_plan(&planned.spec_file, &[], &planned.plan)
            .unwrap();
        Sweep {
            dir,
            planned,
            store,
        }
    }

    impl Sweep {
        /// The same folder and store under a spec with another budget.
        fn with_budget(self, budget: u64) -> Sweep {
            let spec = SPEC
                .replace("BUDGET", &budget.to_string())
                .replace("CK", &self.dir.path().join("ck").display().to_string());
            std::fs::write(self.dir.path().join("spec.yaml"), spec).unwrap();
            let planned = prepare(&self.dir.path().join("spec.yaml"), None).unwrap();
            let mut store = self.store;
            store
                .record_plan(&planned.spec_file, &[], &planned.plan)
                .unwrap();
            Sweep {
                dir: self.dir,
                planned,
                store,
            }
        }

        fn run(&self) -> (Unit, PathBuf) {
            let unit = Unit::Run(0);
            (unit, self.planned.job_dir(self.planned.plan.unit_id(unit)))
        }

        /// A checkpoint file at `iteration` in the run's folder; its hash.
        fn checkpoint(&self, iteration: u64) -> String {
            let dir = self.run().1;
            let body = format!("the run's state at {iteration}");
            checkpoint_file::write(body.as_bytes(), &checkpoint_file::path(&dir, iteration))
                .unwrap()
        }

        fn decisions(&self) -> Vec<Option<Reason>> {
            self.planned
                .decide(Some(&self.store))
                .unwrap()
                .into_iter()
                .map(|(_, r)| r)
                .collect()
        }

        fn recorded(&self) -> Vec<u64> {
            let id = self.planned.plan.unit_id(self.run().0);
            self.store.checkpoints_of(id).unwrap().into_keys().collect()
        }
    }

    #[test]
    fn nothing_to_run_is_zero_minutes_never_minus_zero() {
        let nothing: f64 = std::iter::empty::<f64>().sum();
        assert_eq!(hours(nothing), "0 min");
        assert_eq!(
            (hours(59.0), hours(5400.0)),
            ("1 min".into(), "1.5 h".into())
        );
    }

    #[test]
    fn without_a_store_everything_is_new() {
        let s = sweep(20);
        let all = s.planned.decide(None).unwrap();
        assert_eq!(all.len(), 2);
        assert!(all.iter().all(|(_, r)| *r == Some(Reason::New)));
    }

    #[test]
    fn checkpoints_left_without_a_journal_entry_are_adopted_and_a_verified_final_one_completes_the_run(
    ) {
        let mut s = sweep(20);
        s.checkpoint(10);
        s.checkpoint(20);
        let r = s.planned.reconcile(&mut s.store).unwrap();
        assert_eq!((r.adopted, r.completed, r.discarded.len()), (2, 1, 0));
        assert_eq!(s.recorded(), [10, 20]);
        // The run is done; the evaluation waiting on it is not.
        assert_eq!(s.decisions(), [None, Some(Reason::New)]);
        // Reconciling again finds nothing more to do.
        let again = s.planned.reconcile(&mut s.store).unwrap();
        assert_eq!(again, Reconciled::default());
    }

    #[test]
    fn a_checkpoint_folder_without_the_sweeps_job_folders_is_refused_while_its_files_are_elsewhere()
    {
        let mut s = sweep(20);
        s.checkpoint(10);
        s.checkpoint(20);
        s.planned.reconcile(&mut s.store).unwrap();
        let ck = s.dir.path().join("ck");
        // The same store with `checkpoints:` naming another folder (the
        // relative case, from another directory: `run::a_sweep_run_from_another_directory_…`).
        s.planned.checkpoints = s.dir.path().join("elsewhere");
        let err = s.planned.check_folder(&s.store).unwrap_err();
        let SweepError::CheckpointsElsewhere {
            recorded, ran_in, ..
        } = &err
        else {
            panic!("{err}")
        };
        assert_eq!(recorded.canonicalize().unwrap(), ck.canonicalize().unwrap());
        assert_eq!(
            *ran_in, None,
            "an absolute `checkpoints:` is not fixed by a directory"
        );
        assert!(
            err.to_string()
                .contains(&format!("set `checkpoints: {}`", recorded.display()))
                && !err.to_string().contains("run from"),
            "{err}"
        );
        // One job folder there is enough: the folder is the sweep's (a run deleted to remake it).
        let id = s.planned.plan.unit_id(s.run().0).clone();
        std::fs::create_dir_all(s.planned.job_dir(&id)).unwrap();
        s.planned.check_folder(&s.store).unwrap();
        // And with the recorded files gone too, the runs are made again, as before.
        std::fs::remove_dir_all(s.planned.job_dir(&id)).unwrap();
        std::fs::remove_dir_all(&ck).unwrap();
        s.planned.check_folder(&s.store).unwrap();
        s.planned.reconcile(&mut s.store).unwrap();
        assert!(
            matches!(s.decisions()[0], Some(Reason::Remake(_))),
            "{:?}",
            s.decisions()
        );
    }

    #[test]
    fn a_checkpoint_that_does_not_verify_is_moved_aside_never_adopted() {
        let mut s = sweep(20);
        s.checkpoint(10);
        let dir = s.run().1;
        std::fs::write(checkpoint_file::path(&dir, 20), b"XFERCKPT torn").unwrap();
        let r = s.planned.reconcile(&mut s.store).unwrap();
        assert_eq!((r.adopted, r.completed), (1, 0));
        assert_eq!(r.discarded, [dir.join("iter-000000020.ckpt.corrupt")]);
        assert_eq!(s.recorded(), [10]);
        assert_eq!(s.decisions()[0], Some(Reason::New));
    }

    #[test]
    fn a_stop_checkpoint_resumes_a_run_but_is_never_a_result() {
        let mut s = sweep(20);
        let dir = s.run().1;
        s.checkpoint(10);
        let sha = s.checkpoint(15);
        let mut journal = Writer::open(&dir).unwrap();
        journal
            .append(&Entry::StopCheckpoint {
                iteration: 15,
                path: checkpoint_file::path(&dir, 15),
                sha256: sha,
                numerics: "n".into(),
            })
            .unwrap();
        let r = s.planned.reconcile(&mut s.store).unwrap();
        assert_eq!((r.ingested, r.adopted), (1, 1));
        assert_eq!(s.recorded(), [10], "15 is off the schedule (10, 20)");
        // The next attempt starts from the stop checkpoint.
        let route = resume::route_in(&dir, 20, &[10].into());
        assert_eq!(route.start(), 15);
    }

    #[test]
    fn a_finished_run_remakes_a_damaged_final_or_a_deleted_needed_checkpoint_from_what_verifies() {
        let mut s = sweep(20);
        s.checkpoint(10);
        s.checkpoint(20);
        s.planned.reconcile(&mut s.store).unwrap();
        let dir = s.run().1;
        std::fs::write(checkpoint_file::path(&dir, 20), b"damaged").unwrap();
        let Some(Reason::Remake(m)) = s.decisions()[0].clone() else {
            panic!("{:?}", s.decisions())
        };
        assert_eq!(m.missing, [(20, true, "(final)".to_owned())]);
        assert_eq!((m.from, m.trains), (10, 10));
        s.checkpoint(20);
        std::fs::remove_file(checkpoint_file::path(&dir, 10)).unwrap();
        let Some(Reason::Remake(m)) = s.decisions()[0].clone() else {
            panic!("{:?}", s.decisions())
        };
        assert_eq!(m.missing.len(), 1);
        assert_eq!((m.missing[0].0, m.missing[0].1), (10, false));
        assert!(m.missing[0].2.contains("early"), "{:?}", m.missing);
        assert_eq!((m.from, m.trains), (0, 10));
    }

    #[test]
    fn a_raised_budget_extends_a_finished_run_and_a_replaced_final_checkpoint_is_noticed() {
        let mut s = sweep(20);
        s.checkpoint(10);
        s.checkpoint(20);
        s.planned.reconcile(&mut s.store).unwrap();
        // Another file at 20 that verifies but is not the one on record.
        let dir = s.run().1;
        checkpoint_file::write(b"another state", &checkpoint_file::path(&dir, 20)).unwrap();
        assert_eq!(
            s.decisions()[0],
            Some(Reason::CheckpointChanged { iteration: 20 })
        );
        s.checkpoint(20);
        let s = s.with_budget(30);
        assert_eq!(s.decisions()[0], Some(Reason::BudgetRaised));
    }
}
