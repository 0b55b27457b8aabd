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
use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::path::{Path, PathBuf};

use petgraph::algo::kosaraju_scc;
use petgraph::graph::DiGraph;
use serde_yaml::{Mapping, Value};

pub use super::error::{SpecError, SpecErrors, MAX_SHOWN};
use super::hint::{did_you_mean, listing};
use super::model::{
    EvaluateStage, Filter, Ref, SlurmOptions, Spec, Stage, StageJob, StallSettings, TaskExpr,
    TrainStage,
};
use super::refs::parse_filter;
pub use super::refs::{bindings, parse_ref, resolve};
use crate::input::file::{self, FileError};
use crate::input::spans::{Location, Spans};
use crate::overrides;
use crate::rl::config::DqnConfig;
use crate::rl::schedule::{self, EvalAt};
use crate::sim::params::ParamsError;
use crate::sim::recording::Recording;
use crate::sim::{SimParams, SumoTask, Task};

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
const EXECUTOR_KEYS: &[&str] = &[
    "kind",
    "partition",
    "time",
    "cpus",
    "mem",
    "account",
    "sbatch_args",
    "signal_before",
    "max_requeues",
    "poll",
    "stall_timeout",
    "stall_retries",
];
const DEFAULT_KEYS: &[&str] = &["sim", "dqn", "train", "evaluate"];
const STAGE_KEYS: &[&str] = &["for_each", "where", "train", "evaluate"];
const TRAIN_KEYS: &[&str] = &[
    "task",
    "iterations",
    "init",
    "sim",
    "dqn",
    "checkpoint_every",
    "curve_on",
];
const TRAIN_DEFAULT_KEYS: &[&str] = &["checkpoint_every"];
const EVALUATE_KEYS: &[&str] = &["model", "task", "sim", "episodes", "seed"];
const EVALUATE_DEFAULT_KEYS: &[&str] = &["episodes", "seed"];

/// The items of an `eval_at`: where each is (below `eval_at`) and its largest point.
type EvalAtItems = Vec<(Vec<String>, u64)>;

struct Checker<'a> {
    file: PathBuf,
    spans: &'a Spans,
    errors: Vec<SpecError>,
    /// Recordings declared under `recordings`, by name.
    recordings: BTreeMap<String, Task>,
    loaded: Vec<(Task, Recording)>,
    /// Recordings declared but unusable: their own error says why, and uses
    /// of their names are not reported again.
    broken: BTreeSet<String>,
}

fn child(path: &str, key: &str) -> String {
    if path.is_empty() {
        key.to_owned()
    } else {
        format!("{path}.{key}")
    }
}

fn key_str(k: &Value) -> String {
    match k {
        Value::String(s) => s.clone(),
        other => serde_yaml::to_string(other)
            .unwrap_or_default()
            .trim()
            .to_owned(),
    }
}

impl Checker<'_> {
    fn error(&mut self, at: Location, message: impl Into<String>, hint: Option<String>) {
        self.errors.push(SpecError {
            file: self.file.clone(),
            at,
            message: message.into(),
            hint,
        });
    }
    fn at_value(&mut self, path: &str, message: impl Into<String>, hint: Option<String>) {
        let at = self.spans.value(path);
        self.error(at, message, hint);
    }
    fn at_key(&mut self, path: &str, message: impl Into<String>, hint: Option<String>) {
        let at = self.spans.key(path);
        self.error(at, message, hint);
    }

    fn mapping<'v>(&mut self, v: &'v Value, path: &str, what: &str) -> Option<&'v Mapping> {
        match v {
            Value::Mapping(m) => Some(m),
            Value::Null => None,
            _ => {
                self.at_value(path, format!("`{path}` must be a mapping of {what}"), None);
                None
            }
        }
    }

    fn keys(&mut self, m: &Mapping, path: &str, allowed: &[&str]) {
        for k in m.keys() {
            let k = key_str(k);
            if !allowed.contains(&k.as_str()) {
                let hint = match did_you_mean(&k, allowed.iter().copied()) {
                    Some(s) => format!(
                        "did you mean `{s}`? valid keys here: {}",
                        allowed.join(", ")
                    ),
                    None => format!("valid keys here: {}", allowed.join(", ")),
                };
                self.at_key(&child(path, &k), format!("unknown key `{k}`"), Some(hint));
            }
        }
    }

    fn uint(&mut self, v: &Value, path: &str, min: u64, max: u64) -> Option<u64> {
        match v.as_u64() {
            Some(n) if (min..=max).contains(&n) => Some(n),
            Some(n) => {
                self.at_value(
                    path,
                    format!("`{path}` = {n} is out of range"),
                    Some(format!("use a whole number from {min} to {max}")),
                );
                None
            }
            None => {
                self.at_value(
                    path,
                    format!("`{path}` must be a whole number, found {}", show(v)),
                    Some(format!("use a whole number from {min} to {max}")),
                );
                None
            }
        }
    }

    /// A task by name: one of the five, or a declared recording.
    fn lookup(&self, name: &str) -> Option<Task> {
        match name.parse::<SumoTask>() {
            Ok(t) => Some(Task::Sumo(t)),
            Err(_) => self.recordings.get(name).cloned(),
        }
    }

    /// Every valid task name, for hints.
    fn task_names(&self) -> Vec<String> {
        SumoTask::ALL
            .iter()
            .map(|t| t.name().to_owned())
            .chain(self.recordings.keys().cloned())
            .collect()
    }

    fn task(&mut self, name: &str, path: &str) -> Option<Task> {
        if let Some(t) = self.lookup(name) {
            return Some(t);
        }
        if self.broken.contains(name) {
            return None;
        }
        let names = self.task_names();
        let hint = match did_you_mean(name, names.iter().map(String::as_str)) {
            Some(s) => format!("did you mean `{s}`? valid tasks are {}", listing(&names)),
            None => format!(
                "valid tasks are {} (recordings are declared under `recordings:`)",
                listing(&names)
            ),
        };
        self.at_value(path, format!("unknown task `{name}`"), Some(hint));
        None
    }

    /// Applies a mapping of settings on top of `base`, one key at a time, so
    /// every bad key or value is reported at its own place.
    fn settings<T: serde::Serialize + serde::de::DeserializeOwned + Clone>(
        &mut self,
        base: T,
        v: Option<&Value>,
        path: &str,
    ) -> T {
        let Some(v) = v else { return base };
        let Some(m) = self.mapping(v, path, "settings") else {
            return base;
        };
        let valid = overrides::keys(&base);
        let mut out = base;
        for (k, val) in m {
            let k = key_str(k);
            let p = child(path, &k);
            if let Some(x) = val.as_f64().filter(|x| !x.is_finite()) {
                self.at_value(&p, format!("`{p}` = {x}: must be a finite number"), None);
                continue;
            }
            if !valid.contains(&k) {
                let hint = match did_you_mean(&k, valid.iter().map(String::as_str)) {
                    Some(s) => format!("did you mean `{s}`? valid keys here: {}", valid.join(", ")),
                    None => format!("valid keys here: {}", valid.join(", ")),
                };
                self.at_key(&p, format!("unknown key `{k}`"), Some(hint));
                continue;
            }
            match overrides::set(out.clone(), &k, val.clone()) {
                Ok(next) => out = next,
                Err(overrides::OverrideError::Invalid { message, .. }) => {
                    self.at_value(&p, format!("`{p}`: {message}"), None);
                }
                Err(e) => self.at_value(&p, e.to_string(), None),
            }
        }
        out
    }

    /// DQN settings over `base`: as `settings`, with `eval_at` read here so
    /// that each of its points is located, and with the two schedule keys
    /// replacing each other: a mapping that sets `eval_every` drops an
    /// inherited `eval_at`, one that sets `eval_at` sets `eval_every` to 0.
    /// Returns the settings and, when this mapping gives `eval_at`, its items.
    fn dqn_settings(
        &mut self,
        base: DqnConfig,
        v: Option<&Value>,
        path: &str,
    ) -> (DqnConfig, Option<EvalAtItems>) {
        let Some(Value::Mapping(m)) = v else {
            return (self.settings(base, v, path), None);
        };
        let mut rest = m.clone();
        let eval_at = rest.remove("eval_at");
        let sets_every = rest.contains_key("eval_every");
        let mut out = self.settings(base, Some(&Value::Mapping(rest)), path);
        let Some(at) = eval_at else {
            if sets_every {
                out.eval_at = EvalAt::default();
            }
            return (out, None);
        };
        let p = child(path, "eval_at");
        if sets_every {
            self.at_key(
                &p,
                "`eval_at` and `eval_every` are two ways to give one schedule: give one of them",
                Some("eval_every: N evaluates every N iterations from 0; eval_at lists the iterations".into()),
            );
            return (out, None);
        }
        match schedule::parse(&at) {
            Ok(parsed) => {
                out.eval_at = parsed.points;
                out.eval_every = 0;
                (out, Some(parsed.items))
            }
            Err(errors) => {
                for e in errors {
                    let here = if e.at.is_empty() {
                        p.clone()
                    } else {
                        format!("{p}.{}", e.at.join("."))
                    };
                    let mut message = format!("`{here}`: {}", e.message);
                    if let Some(j) = e.first {
                        let line = self.spans.value(&format!("{p}.{j}")).line;
                        message.push_str(&format!(", first on line {line}"));
                    }
                    if e.at
                        .last()
                        .is_some_and(|k| !k.chars().all(|c| c.is_ascii_digit()))
                        && e.message.starts_with("unknown key")
                    {
                        self.at_key(&here, message, e.hint);
                    } else {
                        self.at_value(&here, message, e.hint);
                    }
                }
                (out, None)
            }
        }
    }

    /// Points of `eval_at` (items as `dqn_settings` returns them) beyond `iterations`.
    fn eval_at_within(
        &mut self,
        items: &[(Vec<String>, u64)],
        path: &str,
        iterations: u64,
        why: &str,
    ) {
        if let Some((at, last)) = items.iter().find(|(_, last)| *last > iterations) {
            let here = if at.is_empty() {
                path.to_owned()
            } else {
                format!("{path}.{}", at.join("."))
            };
            self.at_value(
                &here,
                format!(
                    "`{path}` asks for iteration {last}, beyond {why} ({iterations} iterations)"
                ),
                Some(format!(
                    "evaluate at most at iteration {iterations}, or raise `iterations`"
                )),
            );
        }
    }

    /// Range errors of `sim`, reported for the fields `only` names (all when `None`).
    fn sim_ranges(&mut self, sim: &SimParams, path: &str, only: Option<&Value>) {
        if let Err(ParamsError::Invalid(list)) = sim.validate() {
            for e in list {
                if let Some(Value::Mapping(m)) = only {
                    if !m.contains_key(e.field) {
                        continue; // inherited from defaults, reported there
                    }
                } else if only.is_some() {
                    continue;
                }
                let p = child(path, e.field);
                self.at_value(
                    &p,
                    format!("`{p}` = {}: {}", e.value, e.problem),
                    Some(e.hint.to_owned()),
                );
            }
        }
    }

    fn dqn_ranges(&mut self, dqn: &DqnConfig, path: &str, only: Option<&Value>) {
        if let Err(e) = dqn.validate() {
            if let Some(m) = only {
                if !m.as_mapping().is_some_and(|m| m.contains_key(e.field)) {
                    return; // inherited from defaults, reported there
                }
            }
            let p = child(path, e.field);
            self.at_value(&p, format!("`{p}` = {}: {}", e.value, e.problem), None);
        }
    }

    /// A list of task names at `path`: each item a known task, none twice.
    fn task_list(&mut self, items: &[Value], path: &str, what: &str) -> Vec<Task> {
        let mut out = Vec::new();
        let mut first: HashMap<String, usize> = HashMap::new();
        for (i, v) in items.iter().enumerate() {
            let p = format!("{path}.{i}");
            let Some(name) = v.as_str() else {
                self.at_value(
                    &p,
                    format!("a task must be a name, found `{}`", show(v)),
                    Some(format!("valid tasks are {}", listing(&self.task_names()))),
                );
                continue;
            };
            if let Some(&j) = first.get(name) {
                let line = self.spans.value(&format!("{path}.{j}")).line;
                self.at_value(
                    &p,
                    format!("task `{name}` is listed twice in {what}, first on line {line}"),
                    Some("list each task once".into()),
                );
                continue;
            }
            first.insert(name.to_owned(), i);
            out.extend(self.task(name, &p));
        }
        out
    }

    fn task_expr(&mut self, v: Option<&Value>, path: &str, vars: &[String]) -> Option<TaskExpr> {
        let Some(v) = v else {
            self.at_value(
                path,
                format!("`{path}` is missing"),
                Some("name a task, or a for_each variable such as `task`".into()),
            );
            return None;
        };
        let Some(s) = v.as_str() else {
            self.at_value(
                path,
                format!("`{path}` must be a task name or a for_each variable"),
                None,
            );
            return None;
        };
        if vars.iter().any(|x| x == s) {
            return Some(TaskExpr::Var(s.to_owned()));
        }
        if let Some(t) = self.lookup(s) {
            return Some(TaskExpr::Fixed(t));
        }
        if self.broken.contains(s) {
            return None;
        }
        let tasks = listing(&self.task_names());
        let mut names = self.task_names();
        names.extend(vars.iter().cloned());
        let choices = if vars.is_empty() {
            format!("use a task ({tasks})")
        } else {
            format!(
                "use a for_each variable ({}) or a task ({tasks})",
                listing(vars)
            )
        };
        let hint = match did_you_mean(s, names.iter().map(String::as_str)) {
            Some(x) => format!("did you mean `{x}`? {choices}"),
            None => choices,
        };
        self.at_value(path, format!("unknown task or variable `{s}`"), Some(hint));
        None
    }

    fn reference(&mut self, v: Option<&Value>, path: &str) -> Option<Ref> {
        let v = v?;
        let Some(s) = v.as_str() else {
            self.at_value(
                path,
                format!("`{path}` must be a reference like \"pretrain[source]\""),
                None,
            );
            return None;
        };
        match parse_ref(s) {
            Some(r) => Some(r),
            None => {
                self.at_value(
                    path,
                    format!("cannot read the reference `{s}`"),
                    Some(
                        "write stage[var] or stage[var1,var2] (or just stage, when it has no for_each), optionally @ITERATION, e.g. \"scratch[source]@10000\""
                            .into(),
                    ),
                );
                None
            }
        }
    }
}

/// The checkers of the spec's sections, top to bottom.
impl Checker<'_> {
    /// `recordings`: each name's intersection file, loaded.
    fn recordings(&mut self, top: &Mapping, base: &Path) {
        if let Some(v) = top.get("recordings") {
            for (name, path) in self
                .mapping(v, "recordings", "names to intersection files")
                .cloned()
                .unwrap_or_default()
            {
                let name = key_str(&name);
                let p = format!("recordings.{name}");
                if name.parse::<SumoTask>().is_ok()
                    || name.is_empty()
                    || name.contains(['[', ']', ',', '@', ' '])
                {
                    self.at_key(
                        &p,
                        format!("`{name}` cannot name a recording"),
                        Some(format!(
                            "use a plain name that is not one of the SUMO tasks ({})",
                            SumoTask::valid_names()
                        )),
                    );
                    continue;
                }
                let Some(rel) = path.as_str() else {
                    self.at_value(
                        &p,
                        format!("`{p}` must be the path of an intersection .yaml file"),
                        None,
                    );
                    continue;
                };
                let file = base.join(rel);
                let file = std::fs::canonicalize(&file).unwrap_or(file);
                match Task::recording(&name, &file) {
                    Ok((task, recording)) => {
                        self.recordings.insert(name, task.clone());
                        self.loaded.push((task, recording));
                    }
                    Err(e) => {
                        self.at_value(
                            &p,
                            format!(
                                "recording `{name}` cannot be used: {}",
                                e.to_string().replace('\n', "\n      ")
                            ),
                            None,
                        );
                        self.broken.insert(name);
                    }
                }
            }
        }
    }

    /// `tasks`, and whether it lost items to errors already reported.
    fn tasks(&mut self, top: &Mapping) -> (Vec<Task>, bool) {
        let mut tasks = Vec::new();
        let mut tasks_short = false;
        match top.get("tasks") {
            Some(Value::Sequence(items)) => {
                tasks = self.task_list(items, "tasks", "the task list");
                tasks_short = tasks.len() < items.len();
            }
            None => {}
            _ => self.at_value(
                "tasks",
                "`tasks` must be a list of task names",
                Some(format!("e.g. tasks: [{}]", SumoTask::valid_names())),
            ),
        }
        (tasks, tasks_short)
    }

    /// `seeds` (0 when absent), each once.
    fn seeds(&mut self, top: &Mapping) -> Vec<u64> {
        let mut seeds = Vec::new();
        match top.get("seeds") {
            Some(Value::Sequence(items)) if !items.is_empty() => {
                let mut first: HashMap<u64, usize> = HashMap::new();
                for (i, v) in items.iter().enumerate() {
                    let p = format!("seeds.{i}");
                    let Some(n) = self.uint(v, &p, 0, u64::MAX) else {
                        continue;
                    };
                    if let Some(&j) = first.get(&n) {
                        let line = self.spans.value(&format!("seeds.{j}")).line;
                        self.at_value(
                            &p,
                            format!("seed {n} is listed twice, first on line {line}"),
                            Some("every seed runs every stage once; list each seed once".into()),
                        );
                        continue;
                    }
                    first.insert(n, i);
                    seeds.push(n);
                }
            }
            None => seeds.push(0),
            _ => self.at_value(
                "seeds",
                "`seeds` must be a non-empty list of whole numbers",
                Some("e.g. seeds: [0, 1, 2]".into()),
            ),
        }
        seeds
    }

    /// `checkpoints`: the folder the job folders go in.
    fn checkpoints(&mut self, top: &Mapping) -> PathBuf {
        match top.get("checkpoints") {
            Some(Value::String(s)) => PathBuf::from(s),
            Some(_) => {
                self.at_value("checkpoints", "`checkpoints` must be a folder path", None);
                PathBuf::from("checkpoints")
            }
            None => PathBuf::from("checkpoints"),
        }
    }

    /// A stage's `for_each`: each variable's tasks, and whether an axis lost
    /// tasks to errors reported elsewhere (a broken recording).
    fn for_each(
        &mut self,
        body: &Mapping,
        path: &str,
        name: &str,
        tasks: &Tasks,
    ) -> (Vec<(String, Vec<Task>)>, bool) {
        let mut axes = Vec::new();
        let mut short_axis = false;
        if let Some(fe) = body.get("for_each") {
            if let Some(m) = self
                .mapping(fe, &format!("{path}.for_each"), "variables")
                .cloned()
            {
                for (var, range) in &m {
                    let var = key_str(var);
                    let p = format!("{path}.for_each.{var}");
                    if var == "seed" {
                        self.at_key(&p, "`seed` is not a for_each variable: every stage runs once per seed in `seeds`", None);
                        continue;
                    }
                    let list = match range {
                        Value::String(s) if s == "tasks" && tasks.short => {
                            short_axis = true;
                            tasks.list.clone()
                        }
                        Value::String(s) if s == "tasks" && tasks.list.is_empty() => {
                            self.at_value(
                                &p,
                                format!("`{var}` ranges over `tasks`, but the spec lists no tasks"),
                                Some("add e.g. tasks: [right, left] at the top".into()),
                            );
                            Vec::new()
                        }
                        Value::String(s) if s == "tasks" => tasks.list.clone(),
                        Value::Sequence(items) if items.is_empty() => {
                            self.at_value(
                                &p,
                                format!("`{var}` ranges over an empty list, so stage `{name}` has no jobs"),
                                Some("list at least one task, or write `tasks`".into()),
                            );
                            Vec::new()
                        }
                        Value::Sequence(items) => {
                            let list = self.task_list(items, &p, &format!("`{var}`"));
                            short_axis |= list.len() < items.len();
                            list
                        }
                        _ => {
                            self.at_value(
                                &p,
                                format!("`{var}` must range over `tasks` or a list of task names"),
                                None,
                            );
                            Vec::new()
                        }
                    };
                    axes.push((var, list));
                }
            }
        }
        (axes, short_axis)
    }

    /// A stage's `where`: conditions over its variables.
    fn filters(&mut self, body: &Mapping, path: &str, vars: &[String]) -> Vec<Filter> {
        let mut filters = Vec::new();
        if let Some(w) = body.get("where") {
            let p = format!("{path}.where");
            match w.as_str().and_then(parse_filter) {
                Some(f) => {
                    for side in [&f.left, &f.right] {
                        if !vars.contains(side) {
                            self.at_value(
                                &p,
                                format!("`{side}` is not a for_each variable of this stage"),
                                Some(variables_here(vars)),
                            );
                        }
                    }
                    filters.push(f);
                }
                None => self.at_value(
                    &p,
                    "cannot read this condition",
                    Some("write `a != b` or `a == b` over for_each variables".into()),
                ),
            }
        }
        filters
    }

    /// A stage's `train` job.
    fn train_job(
        &mut self,
        t: &Value,
        path: &str,
        vars: &[String],
        defaults: &mut Defaults,
    ) -> Option<StageJob> {
        let p = format!("{path}.train");
        let m = self
            .mapping(t, &p, "train settings")
            .cloned()
            .unwrap_or_default();
        self.keys(&m, &p, TRAIN_KEYS);
        let task = self.task_expr(m.get("task"), &format!("{p}.task"), vars);
        let iterations = match m.get("iterations") {
            Some(v) => self.uint(v, &format!("{p}.iterations"), 1, 100_000_000),
            None => {
                self.at_value(
                    &p,
                    format!("`{p}.iterations` is missing"),
                    Some("e.g. iterations: 25000".into()),
                );
                None
            }
        };
        let init = self.reference(m.get("init"), &format!("{p}.init"));
        let sim = self.settings(defaults.sim.clone(), m.get("sim"), &format!("{p}.sim"));
        self.sim_ranges(
            &sim,
            &format!("{p}.sim"),
            Some(m.get("sim").unwrap_or(&Value::Null)),
        );
        let (dqn, own_eval_at) =
            self.dqn_settings(defaults.dqn.clone(), m.get("dqn"), &format!("{p}.dqn"));
        let sets_schedule = m
            .get("dqn")
            .and_then(Value::as_mapping)
            .is_some_and(|d| d.contains_key("eval_at") || d.contains_key("eval_every"));
        if let Some(n) = iterations {
            match &own_eval_at {
                Some(items) => self.eval_at_within(
                    items,
                    &format!("{p}.dqn.eval_at"),
                    n,
                    "this stage's training",
                ),
                None if !sets_schedule => {
                    defaults.longest_inheriting = defaults.longest_inheriting.max(Some(n))
                }
                None => {}
            }
        }
        self.dqn_ranges(
            &dqn,
            &format!("{p}.dqn"),
            Some(m.get("dqn").unwrap_or(&Value::Null)),
        );
        let own_every = m
            .get("checkpoint_every")
            .and_then(|v| self.uint(v, &format!("{p}.checkpoint_every"), 1, u64::MAX));
        if let (Some(every), Some(n)) = (own_every, iterations) {
            if every > n {
                self.at_value(
                    &format!("{p}.checkpoint_every"),
                    format!("`{p}.checkpoint_every` = {every} is above `iterations` = {n}"),
                    Some("checkpoint at most every `iterations`; the last iteration is always checkpointed".into()),
                );
            }
        }
        let checkpoint_every = own_every.unwrap_or(defaults.checkpoint_every);
        let mut curve_on = Vec::new();
        match m.get("curve_on") {
            None => {}
            Some(Value::Sequence(items)) if !items.is_empty() => {
                for i in 0..items.len() {
                    curve_on.extend(self.task_expr(
                        items.get(i),
                        &format!("{p}.curve_on.{i}"),
                        vars,
                    ));
                }
            }
            Some(_) => self.at_value(
                &format!("{p}.curve_on"),
                format!("`{p}.curve_on` must be a non-empty list of tasks"),
                Some("e.g. curve_on: [real_train, real_test]".into()),
            ),
        }
        match (task, iterations) {
            (Some(task), Some(iterations)) => Some(StageJob::Train(TrainStage {
                task,
                iterations,
                init,
                sim,
                dqn,
                checkpoint_every,
                curve_on,
            })),
            _ => None,
        }
    }

    /// A stage's `evaluate` job.
    fn evaluate_job(
        &mut self,
        e: &Value,
        path: &str,
        vars: &[String],
        defaults: &Defaults,
    ) -> Option<StageJob> {
        let p = format!("{path}.evaluate");
        let m = self
            .mapping(e, &p, "evaluate settings")
            .cloned()
            .unwrap_or_default();
        self.keys(&m, &p, EVALUATE_KEYS);
        let model = match m.get("model") {
            Some(v) => self.reference(Some(v), &format!("{p}.model")),
            None => {
                self.at_value(
                    &p,
                    format!("`{p}.model` is missing"),
                    Some("name the trained model, e.g. model: \"scratch[source]\"".into()),
                );
                None
            }
        };
        let task = self.task_expr(m.get("task"), &format!("{p}.task"), vars);
        let sim = self.settings(defaults.sim.clone(), m.get("sim"), &format!("{p}.sim"));
        self.sim_ranges(
            &sim,
            &format!("{p}.sim"),
            Some(m.get("sim").unwrap_or(&Value::Null)),
        );
        let episodes = m
            .get("episodes")
            .and_then(|v| self.uint(v, &format!("{p}.episodes"), 1, 1_000_000))
            .unwrap_or(defaults.episodes);
        let seed = m
            .get("seed")
            .and_then(|v| self.uint(v, &format!("{p}.seed"), 0, u64::MAX))
            .unwrap_or(defaults.eval_seed);
        match (model, task) {
            (Some(model), Some(task)) => Some(StageJob::Evaluate(EvaluateStage {
                model,
                task,
                sim,
                episodes,
                seed,
            })),
            _ => None,
        }
    }

    /// `defaults`, as every stage inherits them.
    fn defaults(&mut self, top: &Mapping) -> Defaults {
        let defaults = top
            .get("defaults")
            .and_then(|v| self.mapping(v, "defaults", "sim, dqn, train and evaluate"))
            .cloned()
            .unwrap_or_default();
        self.keys(&defaults, "defaults", DEFAULT_KEYS);
        let sim = self.settings(SimParams::default(), defaults.get("sim"), "defaults.sim");
        let (dqn, eval_at) =
            self.dqn_settings(DqnConfig::default(), defaults.get("dqn"), "defaults.dqn");
        self.sim_ranges(&sim, "defaults.sim", None);
        self.dqn_ranges(&dqn, "defaults.dqn", None);
        let train = defaults
            .get("train")
            .and_then(|v| self.mapping(v, "defaults.train", "train settings"))
            .cloned()
            .unwrap_or_default();
        self.keys(&train, "defaults.train", TRAIN_DEFAULT_KEYS);
        let checkpoint_every = train
            .get("checkpoint_every")
            .and_then(|v| self.uint(v, "defaults.train.checkpoint_every", 1, u64::MAX))
            .unwrap_or(5000);
        let eval = defaults
            .get("evaluate")
            .and_then(|v| self.mapping(v, "defaults.evaluate", "evaluate settings"))
            .cloned()
            .unwrap_or_default();
        self.keys(&eval, "defaults.evaluate", EVALUATE_DEFAULT_KEYS);
        let episodes = eval
            .get("episodes")
            .and_then(|v| self.uint(v, "defaults.evaluate.episodes", 1, 1_000_000))
            .unwrap_or(200);
        let eval_seed = eval
            .get("seed")
            .and_then(|v| self.uint(v, "defaults.evaluate.seed", 0, u64::MAX))
            .unwrap_or(0);
        Defaults {
            sim,
            dqn,
            eval_at,
            longest_inheriting: None,
            checkpoint_every,
            episodes,
            eval_seed,
        }
    }

    /// `stages` (empty, with the error said, when missing or empty).
    fn stage_map(&mut self, top: &Mapping) -> Mapping {
        let stages = match top.get("stages") {
            Some(v) => self
                .mapping(v, "stages", "named stages")
                .cloned()
                .unwrap_or_default(),
            None => {
                self.at_value(
                    "",
                    "the spec has no `stages`",
                    Some("add stages: with at least one train stage".into()),
                );
                Mapping::new()
            }
        };
        if stages.is_empty() && top.contains_key("stages") {
            self.at_key(
                "stages",
                "`stages` is empty: the spec has nothing to run",
                Some("add at least one stage, e.g. scratch: { train: { task: right, iterations: 1000 } }".into()),
            );
        }
        stages
    }

    /// One stage; `None` when it cannot be built (the errors are recorded).
    fn stage(
        &mut self,
        name: &str,
        body: &Value,
        tasks: &Tasks,
        defaults: &mut Defaults,
    ) -> Option<Stage> {
        let errors_before = self.errors.len();
        let path = format!("stages.{name}");
        let Some(body) = self
            .mapping(body, &path, "for_each, where and train or evaluate")
            .cloned()
        else {
            self.at_key(
                &path,
                format!("stage `{name}` is empty"),
                Some("give it a train: or evaluate: job".into()),
            );
            return None;
        };
        self.keys(&body, &path, STAGE_KEYS);
        let (axes, short_axis) = self.for_each(&body, &path, name, tasks);
        let vars: Vec<String> = axes.iter().map(|(v, _)| v.clone()).collect();
        let filters = self.filters(&body, &path, &vars);
        let job = match (body.get("train"), body.get("evaluate")) {
            (Some(t), None) => self.train_job(t, &path, &vars, defaults),
            (None, Some(e)) => self.evaluate_job(e, &path, &vars, defaults),
            (Some(_), Some(_)) => {
                self.at_key(
                    &path,
                    format!("stage `{name}` has both train and evaluate"),
                    Some("split it into two stages".into()),
                );
                None
            }
            (None, None) => {
                self.at_key(
                    &path,
                    format!("stage `{name}` has neither train nor evaluate"),
                    Some("add train: { task: task, iterations: 25000 } or evaluate: { model: ..., task: ... }".into()),
                );
                None
            }
        }?;
        let stage = Stage {
            name: name.to_owned(),
            axes,
            filters,
            job,
        };
        if self.errors.len() == errors_before && !short_axis && bindings(&stage).is_empty() {
            match stage.axes.iter().find(|(_, tasks)| tasks.is_empty()) {
                Some((var, _)) => self.at_value(
                    &format!("{path}.for_each.{var}"),
                    format!("`{var}` ranges over no tasks, so stage `{}` has no jobs", stage.name),
                    Some("list at least one task".into()),
                ),
                None => self.at_value(
                    &format!("{path}.where"),
                    format!("this condition is never true, so stage `{}` has no jobs", stage.name),
                    Some("with == or != over two variables, check that their task lists overlap (==) or that one has two tasks or more (!=)".into()),
                ),
            }
        }
        check_curve_tasks(self, &stage);
        check_recording_spans(self, &stage);
        Some(stage)
    }
}

/// The hint naming a stage's `for_each` variables.
fn variables_here<S: AsRef<str>>(vars: &[S]) -> String {
    if vars.is_empty() {
        "this stage has no for_each variables".into()
    } else {
        format!("variables here: {}", listing(vars))
    }
}

/// The most `executor.stall_timeout` may be: a week.
pub const MAX_STALL_TIMEOUT_S: f64 = 7.0 * 86_400.0;

/// Checks a stall timeout given in seconds (the spec's or `--stall-timeout`'s):
/// a positive, finite number of at most a week.
pub fn check_stall_timeout(seconds: f64) -> Result<f64, String> {
    if !seconds.is_finite() {
        Err(format!("{seconds}: must be a finite number of seconds"))
    } else if seconds <= 0.0 {
        Err(format!("{seconds}: must be a positive number of seconds"))
    } else if seconds > MAX_STALL_TIMEOUT_S {
        Err(format!("{seconds}: is more than a week"))
    } else {
        Ok(seconds)
    }
}

/// The `executor` section's stall settings (for either executor).
fn stall_settings(c: &mut Checker<'_>, v: &Value) -> StallSettings {
    let mut out = StallSettings::default();
    let Value::Mapping(m) = v else { return out };
    let hint = || {
        Some("give the seconds without progress after which a job is killed and retried, e.g. stall_timeout: 600; leave it out for the default from the cost model".to_owned())
    };
    if let Some(v) = m.get("stall_timeout") {
        let p = "executor.stall_timeout";
        match v.as_f64() {
            Some(x) => match check_stall_timeout(x) {
                Ok(x) => out.timeout_s = Some(x),
                Err(e) => c.at_value(p, format!("`{p}` = {e}"), hint()),
            },
            None => c.at_value(
                p,
                format!("`{p}` must be a number of seconds, found {}", show(v)),
                hint(),
            ),
        }
    }
    if let Some(v) = m.get("stall_retries") {
        out.retries = c
            .uint(v, "executor.stall_retries", 0, 100)
            .unwrap_or(out.retries as u64) as u32;
    }
    out
}

/// The `executor` section: `Some` Slurm options when `kind: slurm`.
fn executor(c: &mut Checker<'_>, v: &Value) -> Option<SlurmOptions> {
    let m = c.mapping(v, "executor", "kind and Slurm settings")?.clone();
    c.keys(&m, "executor", EXECUTOR_KEYS);
    let mut o = SlurmOptions::default();
    let text = |c: &mut Checker<'_>, k: &str| -> Option<String> {
        let v = m.get(k)?;
        match v {
            Value::String(s) => Some(s.clone()),
            Value::Number(n) => Some(n.to_string()),
            _ => {
                c.at_value(
                    &format!("executor.{k}"),
                    format!("`executor.{k}` must be text, found {}", show(v)),
                    None,
                );
                None
            }
        }
    };
    let slurm = match text(c, "kind").as_deref() {
        None | Some("local") => false,
        Some("slurm") => true,
        Some(other) => {
            c.at_value(
                "executor.kind",
                format!("unknown executor `{other}`"),
                Some("use local or slurm".into()),
            );
            false
        }
    };
    o.partition = text(c, "partition");
    o.time = text(c, "time");
    o.mem = text(c, "mem");
    o.account = text(c, "account");
    if let Some(v) = m.get("cpus") {
        o.cpus = c.uint(v, "executor.cpus", 1, 1024).unwrap_or(1) as u32;
    }
    if let Some(v) = m.get("signal_before") {
        o.signal_s = c
            .uint(v, "executor.signal_before", 0, 86_400)
            .unwrap_or(300) as u32;
    }
    if let Some(v) = m.get("max_requeues") {
        o.max_requeues = c.uint(v, "executor.max_requeues", 0, 100).unwrap_or(3) as u32;
    }
    if let Some(v) = m.get("poll") {
        o.poll_s = c.uint(v, "executor.poll", 1, 3600).unwrap_or(5) as f64;
    }
    if let Some(v) = m.get("sbatch_args") {
        match v.as_sequence() {
            Some(list) if list.iter().all(|a| a.is_string()) => {
                o.extra = list
                    .iter()
                    .filter_map(|a| a.as_str().map(str::to_owned))
                    .collect()
            }
            _ => c.at_value(
                "executor.sbatch_args",
                "`executor.sbatch_args` must be a list of sbatch arguments",
                Some("e.g. sbatch_args: [\"--qos=long\"]".into()),
            ),
        }
    }
    slurm.then_some(o)
}

fn show(v: &Value) -> String {
    serde_yaml::to_string(v)
        .unwrap_or_default()
        .trim()
        .to_owned()
}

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

/// The `defaults` section, as stages inherit it.
struct Defaults {
    sim: SimParams,
    dqn: DqnConfig,
    /// The default `eval_at`, if given,
    eval_at: Option<EvalAtItems>,
    /// and the longest training stage that inherits it.
    longest_inheriting: Option<u64>,
    checkpoint_every: u64,
    episodes: u64,
    eval_seed: u64,
}

/// The top-level `tasks`, and whether it lost items to errors already reported.
struct Tasks {
    list: Vec<Task>,
    short: bool,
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

fn check_curve_tasks(c: &mut Checker<'_>, stage: &Stage) {
    let StageJob::Train(t) = &stage.job else {
        return;
    };
    for b in bindings(stage) {
        let own = resolve(&t.task, &b);
        for (i, expr) in t.curve_on.iter().enumerate() {
            let task = resolve(expr, &b);
            if task.sumo().is_some() && task != own {
                c.at_value(
                    &format!("stages.{}.train.curve_on.{i}", stage.name),
                    format!("the learning curve of a `{own}` run cannot be evaluated on the SUMO task `{task}`"),
                    Some("libsumo runs one simulation per process: list the training task and recordings here, and evaluate other SUMO tasks in an evaluate stage".into()),
                );
                return;
            }
        }
    }
}

/// Every recording a stage uses must be long enough for one episode under
/// the stage's simulation parameters (as `xfer sim` and the replay require).
fn check_recording_spans(c: &mut Checker<'_>, stage: &Stage) {
    let (uses, sim): (Vec<(String, &TaskExpr)>, &SimParams) = match &stage.job {
        StageJob::Train(t) => {
            let mut uses = vec![(format!("stages.{}.train.task", stage.name), &t.task)];
            uses.extend(
                t.curve_on
                    .iter()
                    .enumerate()
                    .map(|(i, e)| (format!("stages.{}.train.curve_on.{i}", stage.name), e)),
            );
            (uses, &t.sim)
        }
        StageJob::Evaluate(e) => (
            vec![(format!("stages.{}.evaluate.task", stage.name), &e.task)],
            &e.sim,
        ),
    };
    if sim.validate().is_err() {
        return; // reported where the parameters are
    }
    let mut reported = BTreeSet::new();
    for b in bindings(stage) {
        for (path, expr) in &uses {
            let task = resolve(expr, &b);
            let Some((_, recording)) = c.loaded.iter().find(|(t, _)| *t == task) else {
                continue;
            };
            if let Err(e) = recording.fits(sim) {
                if reported.insert(task.name().to_owned()) {
                    let message = format!(
                        "recording `{}` cannot be replayed here: {}",
                        task.name(),
                        e.to_string().replace('\n', "\n      ")
                    );
                    c.at_value(path, message, None);
                }
            }
        }
    }
}

fn check_references(c: &mut Checker<'_>, stages: &[Stage], declared: &[String]) {
    let index: HashMap<&str, usize> = stages
        .iter()
        .enumerate()
        .map(|(i, s)| (s.name.as_str(), i))
        .collect();
    let mut graph = DiGraph::<usize, ()>::new();
    let nodes: Vec<_> = (0..stages.len()).map(|i| graph.add_node(i)).collect();
    for (i, stage) in stages.iter().enumerate() {
        let (r, path) = match &stage.job {
            StageJob::Train(t) => match &t.init {
                Some(r) => (r, format!("stages.{}.train.init", stage.name)),
                None => continue,
            },
            StageJob::Evaluate(e) => (&e.model, format!("stages.{}.evaluate.model", stage.name)),
        };
        let Some(&j) = index.get(r.stage.as_str()) else {
            if declared.contains(&r.stage) {
                continue; // the stage is there but invalid; its own errors say why
            }
            let hint = match did_you_mean(&r.stage, declared.iter().map(String::as_str)) {
                Some(s) => format!("did you mean `{s}`? stages: {}", listing(declared)),
                None => format!("stages: {}", listing(declared)),
            };
            c.at_value(&path, format!("no stage named `{}`", r.stage), Some(hint));
            continue;
        };
        graph.add_edge(nodes[i], nodes[j], ());
        let target = &stages[j];
        let StageJob::Train(tt) = &target.job else {
            c.at_value(
                &path,
                format!(
                    "`{}` is an evaluate stage; only train stages have models",
                    r.stage
                ),
                None,
            );
            continue;
        };
        if r.vars.len() != target.axes.len() {
            c.at_value(
                &path,
                format!(
                    "`{}` has {} for_each variable(s), the reference gives {}",
                    r.stage,
                    target.axes.len(),
                    r.vars.len()
                ),
                Some(format!(
                    "write {}[{}]",
                    r.stage,
                    target
                        .axes
                        .iter()
                        .map(|(v, _)| v.as_str())
                        .collect::<Vec<_>>()
                        .join(",")
                )),
            );
            continue;
        }
        let vars: Vec<&str> = stage.axes.iter().map(|(v, _)| v.as_str()).collect();
        if let Some(bad) = r.vars.iter().find(|v| !vars.contains(&v.as_str())) {
            c.at_value(
                &path,
                format!(
                    "`{bad}` is not a for_each variable of stage `{}`",
                    stage.name
                ),
                Some(variables_here(&vars)),
            );
            continue;
        }
        if let Some(n) = r.iteration {
            if n == 0 || n > tt.iterations || (n % tt.checkpoint_every != 0 && n != tt.iterations) {
                c.at_value(
                    &path,
                    format!("`{}` has no checkpoint at iteration {n}", r.stage),
                    Some(if n == 0 {
                        "no checkpoint is written at iteration 0: to start from fresh weights, leave out `init`".to_owned()
                    } else {
                        format!("it trains {} iterations with a checkpoint every {}", tt.iterations, tt.checkpoint_every)
                    }),
                );
                continue;
            }
        }
        // Every binding here must find its job there.
        let there = bindings(target);
        for b in bindings(stage) {
            let wanted: Vec<Task> = r.vars.iter().map(|v| b[v].clone()).collect();
            let found = there.iter().any(|tb| {
                target
                    .axes
                    .iter()
                    .zip(&wanted)
                    .all(|((var, _), t)| tb[var] == *t)
            });
            if !found {
                let shown: Vec<String> = target
                    .axes
                    .iter()
                    .zip(&wanted)
                    .map(|((v, _), t)| format!("{v}={t}"))
                    .collect();
                c.at_value(
                    &path,
                    format!("`{}` has no job for {}", r.stage, shown.join(", ")),
                    Some(format!(
                        "widen `{}`'s for_each, or narrow this stage's",
                        r.stage
                    )),
                );
                break;
            }
        }
    }
    for scc in kosaraju_scc(&graph) {
        let cyclic = scc.len() > 1 || graph.contains_edge(scc[0], scc[0]);
        if cyclic {
            let mut names: Vec<&str> = scc
                .iter()
                .map(|n| stages[graph[*n]].name.as_str())
                .collect();
            names.sort();
            let first = names[0];
            c.at_key(
                &format!("stages.{first}"),
                format!(
                    "stages depend on each other in a cycle: {}",
                    names.join(" → ")
                ),
                Some("a stage can only use models of stages that do not depend on it".into()),
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(executor: &str) -> Result<Spec, SpecErrors> {
        parse(&format!("executor: {executor}\nstages:\n  a:\n    train: {{ task: right, iterations: 5 }}\n"), Path::new("s.yaml"))
    }

    #[test]
    fn stall_settings_apply_to_either_executor_and_default_to_the_cost_model() {
        let s = spec("{ kind: local }").unwrap();
        assert_eq!(
            s.stall,
            StallSettings {
                timeout_s: None,
                retries: 2
            }
        );
        assert!(s.executor.is_none());
        let s = spec("{ stall_timeout: 2.5, stall_retries: 0 }").unwrap();
        assert_eq!(
            s.stall,
            StallSettings {
                timeout_s: Some(2.5),
                retries: 0
            }
        );
        let s = spec("{ kind: slurm, stall_timeout: 600 }").unwrap();
        assert_eq!(
            (s.stall.timeout_s, s.executor.is_some()),
            (Some(600.0), true)
        );
    }

    #[test]
    fn a_stall_timeout_must_be_a_positive_finite_number_of_seconds() {
        for (given, says) in [
            (
                "0",
                "`executor.stall_timeout` = 0: must be a positive number of seconds",
            ),
            ("-3", "= -3: must be a positive"),
            (".inf", "= inf: must be a finite number of seconds"),
            (".nan", "= NaN: must be a finite number"),
            ("1000000000", "is more than a week"),
            ("soon", "must be a number of seconds, found soon"),
            ("[5]", "must be a number of seconds"),
        ] {
            let errors = spec(&format!("{{ stall_timeout: {given} }}"))
                .unwrap_err()
                .0;
            assert_eq!(errors.len(), 1, "{given}: {errors:?}");
            let text = errors[0].to_string();
            assert!(
                text.starts_with("s.yaml:1:28: ")
                    && text.contains(says)
                    && text.contains("hint: give the seconds"),
                "{given}: {text}"
            );
        }
        let errors = spec("{ stall_retries: -1 }").unwrap_err().0;
        assert!(
            errors[0]
                .to_string()
                .contains("`executor.stall_retries` must be a whole number"),
            "{errors:?}"
        );
        assert_eq!(check_stall_timeout(0.5), Ok(0.5));
    }
}
