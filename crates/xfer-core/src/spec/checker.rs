//! The checker every section's validation goes through: problems collected
//! at their YAML place (`file:line:col`) with a hint, and the checks of one
//! value (mappings and their keys, integers in range, task names and lists,
//! simulation and DQN settings, `eval_at`, references).
use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::path::PathBuf;

use serde_yaml::{Mapping, Value};

use super::error::SpecError;
use super::hint::{did_you_mean, listing};
use super::model::{Ref, TaskExpr};
use super::refs::parse_ref;
use crate::input::spans::{Location, Spans};
use crate::overrides;
use crate::rl::config::DqnConfig;
use crate::rl::schedule::{self, EvalAt};
use crate::sim::params::ParamsError;
use crate::sim::recording::Recording;
use crate::sim::{SimParams, SumoTask, Task};

/// The items of an `eval_at`: where each is (below `eval_at`) and its largest point.
pub(super) type EvalAtItems = Vec<(Vec<String>, u64)>;

pub(super) struct Checker<'a> {
    pub(super) file: PathBuf,
    pub(super) spans: &'a Spans,
    pub(super) errors: Vec<SpecError>,
    /// Recordings declared under `recordings`, by name.
    pub(super) recordings: BTreeMap<String, Task>,
    pub(super) loaded: Vec<(Task, Recording)>,
    /// Recordings declared but unusable: their own error says why, and uses
    /// of their names are not reported again.
    pub(super) broken: BTreeSet<String>,
}

pub(super) fn child(path: &str, key: &str) -> String {
    if path.is_empty() {
        key.to_owned()
    } else {
        format!("{path}.{key}")
    }
}

pub(super) fn key_str(k: &Value) -> String {
    match k {
        Value::String(s) => s.clone(),
        other => serde_yaml::to_string(other)
            .unwrap_or_default()
            .trim()
            .to_owned(),
    }
}

pub(super) fn show(v: &Value) -> String {
    serde_yaml::to_string(v)
        .unwrap_or_default()
        .trim()
        .to_owned()
}

/// The hint naming a stage's `for_each` variables.
pub(super) fn variables_here<S: AsRef<str>>(vars: &[S]) -> String {
    if vars.is_empty() {
        "this stage has no for_each variables".into()
    } else {
        format!("variables here: {}", listing(vars))
    }
}

impl Checker<'_> {
    pub(super) fn error(&mut self, at: Location, message: impl Into<String>, hint: Option<String>) {
        self.errors.push(SpecError {
            file: self.file.clone(),
            at,
            message: message.into(),
            hint,
        });
    }
    pub(super) fn at_value(
        &mut self,
        path: &str,
        message: impl Into<String>,
        hint: Option<String>,
    ) {
        let at = self.spans.value(path);
        self.error(at, message, hint);
    }
    pub(super) fn at_key(&mut self, path: &str, message: impl Into<String>, hint: Option<String>) {
        let at = self.spans.key(path);
        self.error(at, message, hint);
    }

    pub(super) fn mapping<'v>(
        &mut self,
        v: &'v Value,
        path: &str,
        what: &str,
    ) -> Option<&'v Mapping> {
        match v {
            Value::Mapping(m) => Some(m),
            Value::Null => None,
            _ => {
                self.at_value(path, format!("`{path}` must be a mapping of {what}"), None);
                None
            }
        }
    }

    pub(super) fn keys(&mut self, m: &Mapping, path: &str, allowed: &[&str]) {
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

    pub(super) fn uint(&mut self, v: &Value, path: &str, min: u64, max: u64) -> Option<u64> {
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
    pub(super) fn lookup(&self, name: &str) -> Option<Task> {
        match name.parse::<SumoTask>() {
            Ok(t) => Some(Task::Sumo(t)),
            Err(_) => self.recordings.get(name).cloned(),
        }
    }

    /// Every valid task name, for hints.
    pub(super) fn task_names(&self) -> Vec<String> {
        SumoTask::ALL
            .iter()
            .map(|t| t.name().to_owned())
            .chain(self.recordings.keys().cloned())
            .collect()
    }

    pub(super) fn task(&mut self, name: &str, path: &str) -> Option<Task> {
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
    pub(super) fn settings<T: serde::Serialize + serde::de::DeserializeOwned + Clone>(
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
    pub(super) fn dqn_settings(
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
    pub(super) fn eval_at_within(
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
    pub(super) fn sim_ranges(&mut self, sim: &SimParams, path: &str, only: Option<&Value>) {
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

    pub(super) fn dqn_ranges(&mut self, dqn: &DqnConfig, path: &str, only: Option<&Value>) {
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
    pub(super) fn task_list(&mut self, items: &[Value], path: &str, what: &str) -> Vec<Task> {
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

    pub(super) fn task_expr(
        &mut self,
        v: Option<&Value>,
        path: &str,
        vars: &[String],
    ) -> Option<TaskExpr> {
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

    pub(super) fn reference(&mut self, v: Option<&Value>, path: &str) -> Option<Ref> {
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
