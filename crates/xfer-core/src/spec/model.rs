//! The validated experiment spec: what the rest of xfer sees. Every value
//! here has been checked; see `validate` for the file format.
use std::path::PathBuf;

use crate::rl::config::DqnConfig;
use crate::sim::recording::Recording;
use crate::sim::{Baseline, SimParams, Task};

/// A task in a stage: a fixed one, or a `for_each` variable.
#[derive(Clone, Debug, PartialEq)]
pub enum TaskExpr {
    Fixed(Task),
    Var(String),
}

/// A reference to the train jobs of another stage, indexed by variables of
/// this stage: `pretrain[source]`, `finetune[source,target]`, optionally at
/// a checkpoint iteration: `scratch[task]@10000`.
#[derive(Clone, Debug, PartialEq)]
pub struct Ref {
    pub stage: String,
    pub vars: Vec<String>,
    pub iteration: Option<u64>,
}

/// `a != b` or `a == b` over `for_each` variables.
#[derive(Clone, Debug, PartialEq)]
pub struct Filter {
    pub left: String,
    pub right: String,
    pub equal: bool,
}

/// What a train stage does for each binding.
#[derive(Clone, Debug, PartialEq)]
pub struct TrainStage {
    pub task: TaskExpr,
    pub iterations: u64,
    pub init: Option<Ref>,
    pub sim: SimParams,
    pub dqn: DqnConfig,
    pub checkpoint_every: u64,
    /// Tasks the learning curve is evaluated on; empty means the training task.
    pub curve_on: Vec<TaskExpr>,
}

/// What an evaluate stage plays: a trained model (`model:`) or a baseline
/// policy (`policy:`).
#[derive(Clone, Debug, PartialEq)]
pub enum Subject {
    Model(Ref),
    Policy(Baseline),
}

impl Subject {
    /// The model reference, for a model evaluation.
    pub fn model(&self) -> Option<&Ref> {
        match self {
            Subject::Model(r) => Some(r),
            Subject::Policy(_) => None,
        }
    }
}

/// What an evaluate stage does for each binding.
#[derive(Clone, Debug, PartialEq)]
pub struct EvaluateStage {
    pub subject: Subject,
    pub task: TaskExpr,
    pub sim: SimParams,
    pub episodes: u64,
    pub seed: u64,
}

#[derive(Clone, Debug, PartialEq)]
pub enum StageJob {
    Train(TrainStage),
    Evaluate(EvaluateStage),
}

/// A setting that a `for_each` variable can range over.
#[derive(Clone, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Setting {
    /// A simulation parameter, `sim.arrival_probability`.
    Sim(String),
    /// A DQN setting, `dqn.learning_rate`.
    Dqn(String),
    /// A train stage's `iterations`.
    Iterations,
}

impl std::fmt::Display for Setting {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Setting::Sim(k) => write!(f, "sim.{k}"),
            Setting::Dqn(k) => write!(f, "dqn.{k}"),
            Setting::Iterations => f.write_str("iterations"),
        }
    }
}

/// One value of a setting axis: as the YAML gave it, and its canonical text
/// (`0.10` and `0.1` are both `0.1`), which names the jobs, matches
/// references and is stored in `job_axes`.
#[derive(Clone, Debug, PartialEq)]
pub struct SettingValue {
    pub text: String,
    pub value: serde_yaml::Value,
}

/// What one `for_each` variable ranges over.
#[derive(Clone, Debug, PartialEq)]
pub enum Range {
    /// Task names (`tasks`, or a list).
    Tasks(Vec<Task>),
    /// Values of one setting: `{ sim.arrival_probability: [0.1, 0.2, 0.4] }`.
    /// With `of`, the setting of that referenced stage, which the values only
    /// pass to (`length: { pretrain.iterations: [2000, 10000] }`: a fine-tune
    /// over its source's pretraining length that keeps its own iterations);
    /// without, this stage's own, which its jobs take.
    Setting {
        setting: Setting,
        values: Vec<SettingValue>,
        of: Option<String>,
    },
}

/// A `for_each` variable and its range.
#[derive(Clone, Debug, PartialEq)]
pub struct Axis {
    pub var: String,
    pub range: Range,
}

impl Axis {
    /// How many values it takes.
    pub fn len(&self) -> usize {
        match &self.range {
            Range::Tasks(t) => t.len(),
            Range::Setting { values, .. } => values.len(),
        }
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// A variable's value in one binding of a stage's axes.
#[derive(Clone, Debug, PartialEq)]
pub enum Bound {
    Task(Task),
    /// A value this stage's jobs take.
    Setting(Setting, SettingValue),
    /// A value only passed to the reference (`Range::Setting` with `of`).
    Passed(Setting, SettingValue),
}

impl Bound {
    /// What identifies it among its axis's values: the task's key, the value's text.
    pub fn key(&self) -> String {
        match self {
            Bound::Task(t) => t.key(),
            Bound::Setting(_, v) | Bound::Passed(_, v) => v.text.clone(),
        }
    }
}

impl std::fmt::Display for Bound {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Bound::Task(t) => write!(f, "{t}"),
            Bound::Setting(_, v) | Bound::Passed(_, v) => f.write_str(&v.text),
        }
    }
}

/// A named stage, expanded over its `for_each` axes and every seed.
#[derive(Clone, Debug, PartialEq)]
pub struct Stage {
    pub name: String,
    /// Variables and what each ranges over, in file order.
    pub axes: Vec<Axis>,
    pub filters: Vec<Filter>,
    pub job: StageJob,
}

/// A whole experiment.
#[derive(Clone, Debug, PartialEq)]
pub struct Spec {
    pub file: PathBuf,
    /// The recordings the spec declares: each as a task, and as loaded.
    pub recordings: Vec<(Task, Recording)>,
    pub tasks: Vec<Task>,
    pub seeds: Vec<u64>,
    /// Parallel workers; `None` means one per core.
    pub workers: Option<usize>,
    /// Where runs keep their checkpoints (default `checkpoints/`).
    pub checkpoints: PathBuf,
    /// The `executor` section: Slurm options when it says `kind: slurm`.
    pub executor: Option<SlurmOptions>,
    /// The `executor` section's stall settings, for either executor.
    pub stall: StallSettings,
    pub stages: Vec<Stage>,
}

impl Spec {
    pub fn stage(&self, name: &str) -> Option<&Stage> {
        self.stages.iter().find(|s| s.name == name)
    }
}

/// When a job counts as stalled, and how often it is then retried
/// (`executor: { stall_timeout, stall_retries }`, local or Slurm; `exec::stall`
/// has the rule and the default).
#[derive(Clone, Debug, PartialEq)]
pub struct StallSettings {
    /// Seconds without progress after which a job is killed and retried;
    /// `None`: derived from the cost model (`exec::stall::default_limit`).
    pub timeout_s: Option<f64>,
    /// How many times a stalled job is retried in one run.
    pub retries: u32,
}

impl Default for StallSettings {
    fn default() -> Self {
        StallSettings {
            timeout_s: None,
            retries: crate::exec::stall::DEFAULT_RETRIES,
        }
    }
}

/// How Slurm jobs are submitted (`executor: { kind: slurm, … }`; `exec::slurm` runs them).
#[derive(Clone, Debug, PartialEq)]
pub struct SlurmOptions {
    /// `--partition`.
    pub partition: Option<String>,
    /// `--time`, in any form sbatch takes (e.g. `4:00:00`).
    pub time: Option<String>,
    /// `--cpus-per-task` (a worker uses one thread by default).
    pub cpus: u32,
    /// `--mem`, e.g. `2G`.
    pub mem: Option<String>,
    /// `--account`.
    pub account: Option<String>,
    /// Further `sbatch` arguments, passed as given.
    pub extra: Vec<String>,
    /// Seconds before the time limit at which the job is told to checkpoint.
    pub signal_s: u32,
    /// How many times a job that hit its time limit requeues itself.
    pub max_requeues: u32,
    /// Seconds between two status polls (`squeue`); at least 1.
    pub poll_s: f64,
    /// At most this many jobs submitted at once.
    pub max_jobs: usize,
}

impl Default for SlurmOptions {
    fn default() -> Self {
        SlurmOptions {
            partition: None,
            time: None,
            cpus: 1,
            mem: None,
            account: None,
            extra: Vec::new(),
            signal_s: 300,
            max_requeues: 3,
            poll_s: 5.0,
            max_jobs: 500,
        }
    }
}
