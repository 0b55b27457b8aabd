//! Jobs and their content-addressed ids. A training *run* is identified by
//! everything that determines its weights (task, simulation parameters, DQN
//! settings, seed, initial weights, format version) but not its budget:
//! because training is exactly prefix-consistent, a 10k job and a 25k job of
//! the same run are one run, and the 10k result is its 10k checkpoint.
use sha2::{Digest, Sha256};

use crate::rl::config::DqnConfig;
#[cfg(test)]
use crate::sim::SumoTask;
use crate::sim::{Baseline, SimParams, Task};

/// Bumped whenever a change to xfer would change a job's results, or its id.
/// 3: ids hashed from the canonical JSON encoding below.
/// 4: the gradient step's backend is a setting, and `rust` its default.
/// 5: the `rust` step takes the unmoved conv2 outputs' input gradient from
///    batch sums (rounding differs).
pub const FORMAT_VERSION: u32 = 5;

/// A content hash naming a run or an evaluation (16 hex digits); also the
/// name of the job's folder under `checkpoints/`.
#[derive(
    Clone, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize, serde::Deserialize,
)]
#[serde(transparent)]
pub struct JobId(String);

impl JobId {
    /// Wraps a stored id (from the database or a folder name).
    pub fn new(id: impl Into<String>) -> JobId {
        JobId(id.into())
    }

    pub fn as_str(&self) -> &str {
        &self.0
    }
}

impl std::fmt::Display for JobId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl AsRef<std::path::Path> for JobId {
    fn as_ref(&self) -> &std::path::Path {
        std::path::Path::new(&self.0)
    }
}

/// Where a job stands, as the store records it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum JobStatus {
    /// Planned, never started.
    Pending,
    /// A worker holds it (or held it when the orchestrator died).
    Running,
    /// Its journal says it finished.
    Done,
    /// Its last attempt failed.
    Failed,
    /// Its last attempt stopped on a signal after checkpointing.
    Interrupted,
}

impl JobStatus {
    pub fn as_str(self) -> &'static str {
        match self {
            JobStatus::Pending => "pending",
            JobStatus::Running => "running",
            JobStatus::Done => "done",
            JobStatus::Failed => "failed",
            JobStatus::Interrupted => "interrupted",
        }
    }

    /// Reads a stored status.
    pub fn parse(s: &str) -> Option<JobStatus> {
        [
            JobStatus::Pending,
            JobStatus::Running,
            JobStatus::Done,
            JobStatus::Failed,
            JobStatus::Interrupted,
        ]
        .into_iter()
        .find(|j| j.as_str() == s)
    }
}

impl std::fmt::Display for JobStatus {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// The id of a job: the first 8 bytes of the SHA-256 of its canonical
/// encoding, in hex. The encoding is the JSON of a key struct: its fields in
/// declaration order, settings as their serde fields in declaration order,
/// numbers as JSON writes them (integers exactly, floats as the shortest
/// text that reads back the same), tasks by their stable keys. No Debug
/// output (unstable across Rust versions) and no YAML (a presentation
/// format) goes into it.
fn hash(key: &impl serde::Serialize) -> JobId {
    let text = serde_json::to_vec(key).expect("job keys serialise");
    JobId(hex::encode(&Sha256::digest(&text)[..8]))
}

/// What names a run (see `RunSpec::id`).
#[derive(serde::Serialize)]
struct RunKey<'a> {
    kind: &'static str,
    format: u32,
    task: String,
    seed: u64,
    init: Option<(&'a str, u64)>,
    curve_on: Vec<String>,
    sim: &'a SimParams,
    dqn: &'a DqnConfig,
}

/// What names an evaluation (see `EvalSpec::id`).
#[derive(serde::Serialize)]
struct EvalKey<'a> {
    kind: &'static str,
    format: u32,
    model: (&'a str, u64),
    task: String,
    episodes: u64,
    seed: u64,
    sim: &'a SimParams,
}

/// What names a baseline evaluation: its own kind, so that a model
/// evaluation's key (and id) stays as it was.
#[derive(serde::Serialize)]
struct BaselineKey<'a> {
    kind: &'static str,
    format: u32,
    policy: Baseline,
    task: String,
    episodes: u64,
    seed: u64,
    sim: &'a SimParams,
}

fn indent(text: &str) -> String {
    text.lines().map(|l| format!("  {l}\n")).collect()
}

/// A run's checkpoint at an iteration: a model.
#[derive(Clone, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct ModelRef {
    pub run: JobId,
    pub iteration: u64,
}

/// A training run: what determines its weights.
#[derive(Clone, Debug, PartialEq)]
pub struct RunSpec {
    pub task: Task,
    pub sim: SimParams,
    pub dqn: DqnConfig,
    pub seed: u64,
    pub init: Option<ModelRef>,
    /// Tasks the learning curve is evaluated on.
    pub curve_on: Vec<Task>,
}

impl RunSpec {
    /// Every setting, as text for the store.
    pub fn params_text(&self) -> String {
        format!(
            "sim:\n{}dqn:\n{}",
            indent(&serde_yaml::to_string(&self.sim).unwrap_or_default()),
            indent(&serde_yaml::to_string(&self.dqn).unwrap_or_default())
        )
    }

    pub fn id(&self) -> JobId {
        hash(&RunKey {
            kind: "run",
            format: FORMAT_VERSION,
            task: self.task.key(),
            seed: self.seed,
            init: self.init.as_ref().map(|m| (m.run.as_str(), m.iteration)),
            curve_on: self.curve_on.iter().map(Task::key).collect(),
            sim: &self.sim,
            dqn: &self.dqn,
        })
    }
}

/// What an evaluation plays: a model's checkpoint, or a baseline policy.
#[derive(Clone, Debug, PartialEq)]
pub enum Evaluated {
    Model(ModelRef),
    Policy(Baseline),
}

impl Evaluated {
    /// The checkpoint it needs, for a model evaluation.
    pub fn model(&self) -> Option<&ModelRef> {
        match self {
            Evaluated::Model(m) => Some(m),
            Evaluated::Policy(_) => None,
        }
    }
}

/// A greedy evaluation of a model (or a baseline policy) on a task.
#[derive(Clone, Debug, PartialEq)]
pub struct EvalSpec {
    pub of: Evaluated,
    pub task: Task,
    pub sim: SimParams,
    pub episodes: u64,
    pub seed: u64,
}

impl EvalSpec {
    /// Every setting, as text for the store.
    pub fn params_text(&self) -> String {
        format!(
            "sim:\n{}",
            indent(&serde_yaml::to_string(&self.sim).unwrap_or_default())
        )
    }

    pub fn id(&self) -> JobId {
        match &self.of {
            Evaluated::Model(model) => hash(&EvalKey {
                kind: "evaluate",
                format: FORMAT_VERSION,
                model: (model.run.as_str(), model.iteration),
                task: self.task.key(),
                episodes: self.episodes,
                seed: self.seed,
                sim: &self.sim,
            }),
            Evaluated::Policy(policy) => hash(&BaselineKey {
                kind: "baseline",
                format: FORMAT_VERSION,
                policy: *policy,
                task: self.task.key(),
                episodes: self.episodes,
                seed: self.seed,
                sim: &self.sim,
            }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(seed: u64) -> RunSpec {
        let task = Task::Sumo(SumoTask::Left);
        RunSpec {
            curve_on: vec![task.clone()],
            task,
            sim: SimParams::default(),
            dqn: DqnConfig::default(),
            seed,
            init: None,
        }
    }

    #[test]
    fn ids_depend_on_every_input_and_nothing_else() {
        assert_eq!(run(1).id(), run(1).id());
        assert_ne!(run(1).id(), run(2).id());
        let mut other = run(1);
        other.sim.sigma = 0.4;
        assert_ne!(run(1).id(), other.id());
        let mut init = run(1);
        init.init = Some(ModelRef {
            run: run(3).id(),
            iteration: 10,
        });
        assert_ne!(run(1).id(), init.id());
        assert_eq!(run(1).id().as_str().len(), 16);
    }

    /// The id of a default run is pinned: a change here changes every
    /// stored job's id, and must come with a FORMAT_VERSION bump.
    #[test]
    fn a_known_run_and_evaluation_keep_their_ids() {
        let r = run(0);
        let e = EvalSpec {
            of: Evaluated::Model(ModelRef {
                run: r.id(),
                iteration: 1000,
            }),
            task: Task::Sumo(SumoTask::Right),
            sim: SimParams::default(),
            episodes: 100,
            seed: 7,
        };
        assert_eq!(
            (r.id().as_str(), e.id().as_str()),
            ("67e49cf40642844f", "670cef7a536c5aae")
        );
        // A baseline on the same episodes is another job.
        let go = EvalSpec {
            of: Evaluated::Policy(Baseline::Go),
            ..e.clone()
        };
        let ttc = EvalSpec {
            of: Evaluated::Policy(Baseline::Ttc),
            ..e.clone()
        };
        assert!(go.id() != e.id() && go.id() != ttc.id());
    }
}
