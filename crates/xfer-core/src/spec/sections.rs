//! The checks of a spec's sections, top to bottom: `recordings`, `tasks`,
//! `seeds`, `checkpoints`, `defaults` and each stage (`for_each`, `where`,
//! its train or evaluate job), each turning its YAML into the model's types.
use std::collections::HashMap;
use std::path::{Path, PathBuf};

use serde_yaml::{Mapping, Value};

use super::checker::*;
use super::cross::{check_curve_tasks, check_recording_spans};
use super::hint::did_you_mean;
use super::model::{
    Axis, EvaluateStage, Filter, Range, Setting, Stage, StageJob, Subject, TrainStage,
};
use super::refs::bindings;
use super::refs::parse_filter;
use crate::rl::config::DqnConfig;
use crate::sim::{Baseline, SimParams, SumoTask, Task};

pub(super) const DEFAULT_KEYS: &[&str] = &["sim", "dqn", "train", "evaluate"];
pub(super) const STAGE_KEYS: &[&str] = &["for_each", "where", "train", "evaluate"];
pub(super) const TRAIN_KEYS: &[&str] = &[
    "task",
    "iterations",
    "init",
    "sim",
    "dqn",
    "checkpoint_every",
    "curve_on",
];
pub(super) const TRAIN_DEFAULT_KEYS: &[&str] = &["checkpoint_every"];
pub(super) const EVALUATE_KEYS: &[&str] = &["model", "policy", "task", "sim", "episodes", "seed"];
pub(super) const EVALUATE_DEFAULT_KEYS: &[&str] = &["episodes", "seed"];

/// The `defaults` section, as stages inherit it.
pub(super) struct Defaults {
    pub(super) sim: SimParams,
    pub(super) dqn: DqnConfig,
    /// The default `eval_at`, if given,
    pub(super) eval_at: Option<EvalAtItems>,
    /// and the longest training stage that inherits it.
    pub(super) longest_inheriting: Option<u64>,
    pub(super) checkpoint_every: u64,
    pub(super) episodes: u64,
    pub(super) eval_seed: u64,
}

/// The top-level `tasks`, and whether it lost items to errors already reported.
pub(super) struct Tasks {
    pub(super) list: Vec<Task>,
    pub(super) short: bool,
}

/// The checkers of the spec's sections, top to bottom.
impl Checker<'_> {
    /// `recordings`: each name's intersection file, loaded.
    pub(super) fn recordings(&mut self, top: &Mapping, base: &Path) {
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
    pub(super) fn tasks(&mut self, top: &Mapping) -> (Vec<Task>, bool) {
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
    pub(super) fn seeds(&mut self, top: &Mapping) -> Vec<u64> {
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
    pub(super) fn checkpoints(&mut self, top: &Mapping) -> PathBuf {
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
    pub(super) fn for_each(
        &mut self,
        body: &Mapping,
        path: &str,
        name: &str,
        tasks: &Tasks,
    ) -> (Vec<Axis>, bool) {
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
                        Value::Mapping(setting) => {
                            match self.setting_range(setting, &p, &var) {
                                Some(range) => {
                                    if let Range::Setting { values, .. } = &range {
                                        short_axis |= values.len()
                                            < setting
                                                .values()
                                                .next()
                                                .and_then(Value::as_sequence)
                                                .map_or(0, Vec::len);
                                    }
                                    axes.push(Axis { var, range });
                                }
                                None => short_axis = true,
                            }
                            continue;
                        }
                        _ => {
                            self.at_value(
                                &p,
                                format!("`{var}` must range over `tasks`, a list of task names, or the values of a setting"),
                                Some("e.g. task: tasks, source: [right, left] or density: { sim.arrival_probability: [0.1, 0.2, 0.4] }".into()),
                            );
                            Vec::new()
                        }
                    };
                    axes.push(Axis {
                        var,
                        range: Range::Tasks(list),
                    });
                }
            }
        }
        (axes, short_axis)
    }

    /// A stage's `where`: conditions over its variables.
    pub(super) fn filters(&mut self, body: &Mapping, path: &str, vars: &[String]) -> Vec<Filter> {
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
    pub(super) fn train_job(
        &mut self,
        t: &Value,
        path: &str,
        vars: &[String],
        iterations_axis: Option<u64>,
        defaults: &mut Defaults,
    ) -> Option<StageJob> {
        let p = format!("{path}.train");
        let m = self
            .mapping(t, &p, "train settings")
            .cloned()
            .unwrap_or_default();
        self.keys(&m, &p, TRAIN_KEYS);
        let task = self.task_expr(m.get("task"), &format!("{p}.task"), vars);
        let iterations = match (m.get("iterations"), iterations_axis) {
            (Some(_), Some(_)) => {
                self.at_key(
                    &format!("{p}.iterations"),
                    "this stage ranges over `iterations` in for_each and sets it here too",
                    Some("keep one: the for_each values, or train.iterations".into()),
                );
                None
            }
            (None, Some(longest)) => Some(longest),
            (Some(v), None) => self.uint(v, &format!("{p}.iterations"), 1, 100_000_000),
            (None, None) => {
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
    pub(super) fn evaluate_job(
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
        let model = match (m.get("model"), m.get("policy")) {
            (Some(v), None) => self
                .reference(Some(v), &format!("{p}.model"))
                .map(Subject::Model),
            (None, Some(v)) => self
                .baseline(v, &format!("{p}.policy"))
                .map(Subject::Policy),
            (Some(_), Some(_)) => {
                self.at_key(
                    &format!("{p}.policy"),
                    format!("`{p}` names both a model and a policy"),
                    Some("an evaluate stage plays one of them: keep model: or policy:, and put the other in a stage of its own".into()),
                );
                None
            }
            (None, None) => {
                self.at_value(
                    &p,
                    format!("`{p}.model` is missing"),
                    Some("name the trained model, e.g. model: \"scratch[source]\", or a baseline policy: policy: go (or ttc)".into()),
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
            (Some(subject), Some(task)) => Some(StageJob::Evaluate(EvaluateStage {
                subject,
                task,
                sim,
                episodes,
                seed,
            })),
            _ => None,
        }
    }

    /// An evaluate stage's `policy`: a baseline's name.
    fn baseline(&mut self, v: &Value, path: &str) -> Option<Baseline> {
        let names: Vec<&str> = Baseline::ALL.iter().map(|b| b.name()).collect();
        let given = v.as_str().unwrap_or_default();
        if let Some(b) = Baseline::parse(given) {
            return Some(b);
        }
        let hint = match did_you_mean(given, names.iter().copied()) {
            Some(s) => format!("did you mean `{s}`? policies: {}", names.join(", ")),
            None => format!(
                "policies: {} (go: go at once; ttc: go when every time-to-collision margin is clear)",
                names.join(", ")
            ),
        };
        let message = match v.as_str() {
            Some(s) => format!("no baseline policy named `{s}`"),
            None => format!("`{path}` must be a policy's name"),
        };
        self.at_value(path, message, Some(hint));
        None
    }

    /// `defaults`, as every stage inherits them.
    pub(super) fn defaults(&mut self, top: &Mapping) -> Defaults {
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
    pub(super) fn stage_map(&mut self, top: &Mapping) -> Mapping {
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
    pub(super) fn stage(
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
        let vars: Vec<String> = axes.iter().map(|a| a.var.clone()).collect();
        // Only task variables can stand where a task is named.
        let task_vars: Vec<String> = axes
            .iter()
            .filter(|a| matches!(a.range, Range::Tasks(_)))
            .map(|a| a.var.clone())
            .collect();
        let iterations_axis = axes.iter().find_map(|a| match &a.range {
            Range::Setting {
                setting: Setting::Iterations,
                values,
                of: None,
            } => values.iter().filter_map(|v| v.value.as_u64()).max(),
            _ => None,
        });
        let filters = self.filters(&body, &path, &vars);
        let job = match (body.get("train"), body.get("evaluate")) {
            (Some(t), None) => self.train_job(t, &path, &task_vars, iterations_axis, defaults),
            (None, Some(e)) => self.evaluate_job(e, &path, &task_vars, defaults),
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
        let own = body
            .get("train")
            .or(body.get("evaluate"))
            .and_then(Value::as_mapping)
            .cloned()
            .unwrap_or_default();
        self.check_setting_values(&stage, &path, &own);
        if self.errors.len() == errors_before && !short_axis && bindings(&stage).is_empty() {
            match stage.axes.iter().find(|a| a.is_empty()) {
                Some(a) => self.at_value(
                    &format!("{path}.for_each.{}", a.var),
                    format!("`{}` ranges over no tasks, so stage `{}` has no jobs", a.var, stage.name),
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
