//! Reading a spec file: serde_yaml parses it, then every value is checked
//! against the format below and *all* problems are collected, each with
//! `file:line:col`, what is wrong and a hint. Nothing runs on an invalid spec.
//!
//! ```yaml
//! recordings:                                        # optional: recorded intersections, usable as tasks
//!   real_train: ../recordings/synthetic-left/train.yaml   # path relative to this file
//! tasks: [right, left, left2, forward, challenge]   # the task list `tasks` refers to (optional)
//! seeds: [0, 1]                                      # every stage runs once per seed
//! workers: 2                                         # optional; default one per core
//! checkpoints: checkpoints                           # optional; where runs keep checkpoints
//! executor:                                          # optional; flags of `xfer run` override it
//!   kind: slurm                                      # local (default) or slurm
//!   partition: batch                                 # slurm: partition, time, cpus, mem, account,
//!   time: "4:00:00"                                  #   sbatch_args (list), signal_before (s),
//!   sbatch_args: ["--qos=long"]                      #   max_requeues, poll (s)
//!   stall_timeout: 600                               # either: seconds without progress before a job
//!   stall_retries: 2                                 #   is killed and retried (default: from the cost model)
//! defaults:
//!   sim: { arrival_probability: 0.2 }                # any simulation parameter
//!   dqn: { eval_every: 1000 }                        # any DQN setting
//!   train: { checkpoint_every: 5000 }
//!   evaluate: { episodes: 200, seed: 0 }
//! stages:
//!   scratch:
//!     for_each: { task: tasks }                      # variable: `tasks` or a list of task names
//!     train: { task: task, iterations: 25000 }       # task: a variable or a task name
//!   finetune:
//!     for_each: { source: tasks, target: tasks }
//!     where: source != target                        # or ==
//!     train: { task: target, iterations: 25000, init: "scratch[source]@10000" }
//!   real:
//!     train: { task: real_train, iterations: 3000, curve_on: [real_train, real_test] }
//!   reverse:
//!     for_each: { source: tasks, target: tasks }
//!     where: source != target
//!     evaluate: { model: "finetune[source,target]", task: source }
//! ```
//!
//! A reference `stage[v1,v2]` names the train job of `stage` whose `for_each`
//! variables take, in order, the values of this stage's `v1`, `v2`, for the
//! same seed (a stage without `for_each` is referred to as plain `stage`); `@N` picks its checkpoint at iteration N (a multiple of its
//! `checkpoint_every`, or its last), default its last.
//!
//! `curve_on` lists the tasks the learning curve is evaluated on (default:
//! the training task). Besides the training task it may name recordings
//! only: libsumo runs one simulation per process, so evaluating another
//! SUMO task belongs in an evaluate stage.
use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

use serde_yaml::{Mapping, Value};

use super::checker::*;
use super::cross::check_references;
pub use super::error::{SpecError, SpecErrors, MAX_SHOWN};
pub use super::executor::{check_stall_timeout, MAX_STALL_TIMEOUT_S};
use super::executor::{executor, stall_settings};
use super::model::{Spec, Stage};
pub use super::refs::{bindings, parse_ref, resolve};
use super::sections::Tasks;
use crate::input::file::{self, FileError};
use crate::input::spans::{Location, Spans};

const TOP_KEYS: &[&str] = &[
    "recordings",
    "tasks",
    "seeds",
    "workers",
    "checkpoints",
    "executor",
    "defaults",
    "stages",
];

/// Reads and validates a spec file: a regular file of at most
/// `file::SPEC` bytes (see `input::file`), in UTF-8.
pub fn load(path: &Path) -> Result<Spec, SpecErrors> {
    let one = |at: Location, message: String, hint: Option<String>| {
        SpecErrors(vec![SpecError {
            file: path.to_owned(),
            at,
            message,
            hint,
        }])
    };
    let top = Location { line: 1, col: 1 };
    match file::read_text(path, file::SPEC) {
        Ok(text) => parse(&text, path),
        Err(FileError::NotUtf8 { line, col, byte, .. }) => {
            Err(one(Location { line, col }, format!("not valid UTF-8: byte 0x{byte:02x} at byte column {col}"), Some("save the spec as UTF-8".into())))
        }
        Err(FileError::NotRegular { kind, .. }) => {
            Err(one(top, format!("cannot read the spec: it is a {kind}, not a regular file"), Some("name a .yaml file, e.g. experiments/full.yaml".into())))
        }
        Err(FileError::TooLarge { size, cap, env, .. }) => Err(one(
            top,
            format!("the spec is {size} bytes, over the limit of {cap} bytes"),
            Some(format!("a spec is a few kB; set {env} to a larger number of bytes if this one is meant to be so big")),
        )),
        Err(FileError::Io { source, .. }) => {
            Err(one(top, format!("cannot read the spec: {source}"), Some("check the path, e.g. experiments/full.yaml".into())))
        }
    }
}

/// The spec's YAML as one document of unique keys, or why it is not.
fn read_yaml(text: &str, file: &Path) -> Result<(Value, Spans), SpecErrors> {
    let spans = Spans::index(text);
    let located = |at: Location, message: String, hint: Option<String>| SpecError {
        file: file.to_owned(),
        at,
        message,
        hint,
    };
    if !spans.duplicates.is_empty() {
        let errors = spans
            .duplicates
            .iter()
            .map(|d| {
                let within = if d.path.is_empty() {
                    "at the top level".to_owned()
                } else {
                    format!("in `{}`", d.path)
                };
                located(
                    d.again,
                    format!(
                        "duplicate key `{}` {within}, first given on line {}",
                        d.key, d.first.line
                    ),
                    Some("give each key once; remove or rename one of them".into()),
                )
            })
            .collect();
        return Err(SpecErrors(errors));
    }
    if let Some(&at) = spans.documents.get(1) {
        return Err(SpecErrors(vec![located(
            at,
            "a second YAML document starts here".into(),
            Some("a spec is one document: remove the `---` line and what follows, or merge it into the first".into()),
        )]));
    }
    let root: Value = match serde_yaml::from_str(text) {
        Ok(v) => v,
        Err(e) => {
            let at = e
                .location()
                .map(|l| Location {
                    line: l.line(),
                    col: l.column(),
                })
                .unwrap_or(Location { line: 1, col: 1 });
            return Err(SpecErrors(vec![SpecError {
                file: file.to_owned(),
                at,
                message: format!("not valid YAML: {e}"),
                hint: None,
            }]));
        }
    };
    Ok((root, spans))
}

/// Validates spec text; `file` is used in messages and to resolve paths.
/// One checker per section; every problem found is reported together.
pub fn parse(text: &str, file: &Path) -> Result<Spec, SpecErrors> {
    // A byte-order mark is not part of the YAML (and would hide the first key).
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let (root, spans) = read_yaml(text, file)?;
    let mut c = Checker {
        file: file.to_owned(),
        spans: &spans,
        errors: Vec::new(),
        recordings: BTreeMap::new(),
        loaded: Vec::new(),
        broken: BTreeSet::new(),
    };
    let empty = Mapping::new();
    let top = c
        .mapping(&root, "", "tasks, seeds, defaults and stages")
        .unwrap_or(&empty)
        .clone();
    c.keys(&top, "", TOP_KEYS);
    c.recordings(&top, file.parent().unwrap_or(Path::new(".")));
    let (list, short) = c.tasks(&top);
    let tasks = Tasks { list, short };
    let seeds = c.seeds(&top);
    let workers = top
        .get("workers")
        .and_then(|v| c.uint(v, "workers", 1, 256))
        .map(|n| n as usize);
    let checkpoints = c.checkpoints(&top);
    let executor = top.get("executor").and_then(|v| executor(&mut c, v));
    let stall = top
        .get("executor")
        .map(|v| stall_settings(&mut c, v))
        .unwrap_or_default();
    let mut defaults = c.defaults(&top);
    let stage_map = c.stage_map(&top);
    let stages: Vec<Stage> = stage_map
        .iter()
        .filter_map(|(name, body)| c.stage(&key_str(name), body, &tasks, &mut defaults))
        .collect();
    if let (Some(items), Some(longest)) = (&defaults.eval_at, defaults.longest_inheriting) {
        c.eval_at_within(
            items,
            "defaults.dqn.eval_at",
            longest,
            "the longest training run that uses it",
        );
    }
    let declared: Vec<String> = stage_map.keys().map(key_str).collect();
    check_references(&mut c, &stages, &declared);
    if c.errors.is_empty() {
        Ok(Spec {
            file: file.to_owned(),
            recordings: c.loaded,
            tasks: tasks.list,
            seeds,
            workers,
            checkpoints,
            executor,
            stall,
            stages,
        })
    } else {
        let mut errors = c.errors;
        errors.sort_by_key(|e| e.at);
        errors.dedup();
        Err(SpecErrors(errors))
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// Every problem of `text`, one per line, as the user sees them.
    /// Every problem of the spec `text` (as `s.yaml`), one per line.
    pub(crate) fn problems(text: &str) -> Vec<String> {
        parse(text, Path::new("s.yaml"))
            .unwrap_err()
            .0
            .iter()
            .map(|e| e.to_string())
            .collect()
    }

    #[test]
    fn a_good_spec_expands_to_its_stages() {
        let s = parse(
            "tasks: [right, left]\nseeds: [0, 1]\nstages:\n  scratch:\n    for_each: { task: tasks }\n    train: { task: task, iterations: 200 }\n  copy:\n    for_each: { source: tasks, target: tasks }\n    where: source != target\n    evaluate: { model: \"scratch[source]\", task: target }\n",
            Path::new("s.yaml"),
        )
        .unwrap();
        assert_eq!(s.seeds, vec![0, 1]);
        assert_eq!(s.stages.len(), 2);
        assert_eq!(bindings(&s.stages[1]).len(), 2, "left→right and right→left");
    }

    #[test]
    fn every_problem_is_reported_at_its_place_in_file_order() {
        let p = problems(
            "seeds: [0]\nworkrs: 2\nstages:\n  a:\n    train: { task: rigth, iterations: 0 }\n",
        );
        assert_eq!(p.len(), 3, "{p:#?}");
        assert!(
            p[0].starts_with("s.yaml:2:1: unknown key `workrs`"),
            "{}",
            p[0]
        );
        assert!(p[0].contains("workers"), "a did-you-mean: {}", p[0]);
        assert!(
            p[1].starts_with("s.yaml:5:20: ") && p[1].contains("right"),
            "{}",
            p[1]
        );
        assert!(p[2].starts_with("s.yaml:5:39: "), "{}", p[2]);
    }

    #[test]
    fn duplicate_keys_and_second_documents_are_refused_before_anything_else() {
        let p = problems("seeds: [0]\nseeds: [1]\nstages: {}\n");
        assert!(
            p[0].starts_with(
                "s.yaml:2:1: duplicate key `seeds` at the top level, first given on line 1"
            ),
            "{p:?}"
        );
        let p = problems("stages: {}\n---\nseeds: [1]\n");
        assert!(
            p[0].starts_with("s.yaml:2:1: a second YAML document starts here"),
            "{p:?}"
        );
        let p = problems("stages: [\n");
        assert!(p[0].contains("not valid YAML"), "{p:?}");
    }

    #[test]
    fn references_must_name_a_train_stage_and_a_checkpoint_it_makes() {
        let base = "defaults:\n  train: { checkpoint_every: 100 }\nstages:\n  base:\n    train: { task: right, iterations: 300 }\n";
        let p = problems(&format!(
            "{base}  check:\n    evaluate: {{ model: bsae, task: right }}\n"
        ));
        assert!(
            p[0].starts_with("s.yaml:7:24: no stage named `bsae`") && p[0].contains("base"),
            "{p:?}"
        );
        let p = problems(&format!(
            "{base}  check:\n    evaluate: {{ model: \"base@150\", task: right }}\n"
        ));
        assert_eq!(p.len(), 1, "{p:?}");
        assert!(
            p[0].starts_with("s.yaml:7:24: ") && p[0].contains("150"),
            "{p:?}"
        );
        assert!(parse(
            &format!("{base}  check:\n    evaluate: {{ model: \"base@200\", task: right }}\n"),
            Path::new("s.yaml")
        )
        .is_ok());
    }

    #[test]
    fn an_evaluate_stage_plays_a_model_or_a_baseline_policy() {
        use super::super::model::{StageJob, Subject};
        use crate::sim::Baseline;
        let base = "stages:\n  base:\n    train: { task: right, iterations: 300 }\n";
        let s = parse(
            &format!("{base}  go:\n    evaluate: {{ policy: go, task: right }}\n  ttc:\n    evaluate: {{ policy: ttc, task: left }}\n"),
            Path::new("s.yaml"),
        )
        .unwrap();
        let policies: Vec<Subject> = s.stages[1..]
            .iter()
            .map(|st| match &st.job {
                StageJob::Evaluate(e) => e.subject.clone(),
                StageJob::Train(_) => panic!("an evaluate stage"),
            })
            .collect();
        assert_eq!(
            policies,
            [
                Subject::Policy(Baseline::Go),
                Subject::Policy(Baseline::Ttc)
            ]
        );
        let p = problems(&format!(
            "{base}  go:\n    evaluate: {{ policy: tcc, task: right }}\n"
        ));
        assert!(
            p[0].starts_with("s.yaml:5:25: no baseline policy named `tcc`")
                && p[0].contains("did you mean `ttc`?"),
            "{p:?}"
        );
        let p = problems(&format!(
            "{base}  go:\n    evaluate: {{ model: base, policy: go, task: right }}\n"
        ));
        assert!(
            p.len() == 1
                && p[0].starts_with("s.yaml:5:30: ")
                && p[0].contains("both a model and a policy"),
            "{p:?}"
        );
    }

    #[test]
    fn stages_that_need_each_other_are_a_cycle() {
        let p = problems("stages:\n  a:\n    train: { task: right, iterations: 10, init: b }\n  b:\n    train: { task: left, iterations: 10, init: a }\n");
        assert!(
            p.iter()
                .any(|e| e.contains("stages depend on each other in a cycle")),
            "{p:?}"
        );
    }
}
