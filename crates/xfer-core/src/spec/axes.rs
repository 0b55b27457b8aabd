//! `for_each` variables over settings: `density: { sim.arrival_probability:
//! [0.1, 0.2, 0.4] }`, `lr: { dqn.learning_rate: [0.001, 0.0003] }`,
//! `length: { iterations: [2000, 10000] }`. Which setting a variable names
//! (`setting_range`), and each of its values checked in the stage as a fixed
//! value there would be (`check_setting_values`): its type, its range, and
//! that the stage does not also fix it. In an evaluate stage, which has no
//! DQN settings or iterations, such a variable only picks the model: it must
//! be passed in `model`'s reference. A variable over `STAGE.SETTING`
//! (`length: { pretrain.iterations: [2000, 10000] }`) is never applied here:
//! it only passes its values to the reference to STAGE (`spec::cross` checks
//! that it does, and that STAGE has a job for each).
use std::collections::HashMap;

use serde_yaml::{Mapping, Value};

use super::checker::*;
use super::hint::did_you_mean;
use super::model::{Range, Setting, SettingValue, Stage, StageJob};
use super::refs::value_text;
use crate::overrides::{self, OverrideError};
use crate::rl::config::DqnConfig;
use crate::sim::params::ParamsError;
use crate::sim::SimParams;

/// DQN settings that are schedules, not values: no axis ranges over them.
const NOT_AXES: &[&str] = &["eval_at", "eval_every"];

impl Checker<'_> {
    /// The setting `{ KEY: [values] }` names, and its values (each located, none twice).
    pub(super) fn setting_range(&mut self, m: &Mapping, path: &str, var: &str) -> Option<Range> {
        let example = "e.g. density: { sim.arrival_probability: [0.1, 0.2, 0.4] }, lr: { dqn.learning_rate: [0.001, 0.0003] } or length: { iterations: [2000, 10000] }";
        if m.len() != 1 {
            self.at_value(
                path,
                format!("`{var}` must name one setting and its values"),
                Some(example.into()),
            );
            return None;
        }
        if !crate::store::views::column_name_ok(var) {
            self.at_key(
                path,
                format!("`{var}` cannot name a setting axis: it becomes a column of the result views (`SELECT {var}, … FROM transfer_metrics`)"),
                Some("use a lowercase name of letters, digits and _ that the views do not use already (not seed, source, target, …), e.g. density".into()),
            );
            return None;
        }
        let (k, items) = m.iter().next().expect("one entry");
        let key = key_str(k);
        let p = child(path, &key);
        // `STAGE.SETTING`: a referenced stage's setting, passed to it only.
        let own = |k: &str| k == "iterations" || k.starts_with("sim.") || k.starts_with("dqn.");
        let (of, name) = match key.split_once('.') {
            Some((stage, rest)) if !own(&key) && own(rest) => {
                (Some(stage.to_owned()), rest.to_owned())
            }
            _ => (None, key.clone()),
        };
        let key = name;
        let setting = if key == "iterations" {
            Setting::Iterations
        } else if let Some(name) = key.strip_prefix("sim.") {
            self.known(name, &overrides::keys(&SimParams::default()), &p, "sim.")?;
            Setting::Sim(name.to_owned())
        } else if let Some(name) = key.strip_prefix("dqn.") {
            if NOT_AXES.contains(&name) {
                self.at_key(
                    &p,
                    format!("`dqn.{name}` is a learning-curve schedule, not a setting a for_each variable can range over"),
                    Some("give the schedule in the stage's dqn: settings".into()),
                );
                return None;
            }
            let valid: Vec<String> = overrides::keys(&DqnConfig::default())
                .into_iter()
                .filter(|k| !NOT_AXES.contains(&k.as_str()))
                .collect();
            self.known(name, &valid, &p, "dqn.")?;
            Setting::Dqn(name.to_owned())
        } else {
            self.at_key(
                &p,
                format!("`{key}` is not a setting a for_each variable can range over"),
                Some(format!("name a simulation parameter (sim.NAME), a DQN setting (dqn.NAME) or iterations, or STAGE.iterations (STAGE.sim.NAME, …) to pass values to the stage a reference names; {example}")),
            );
            return None;
        };
        let Some(items) = items.as_sequence() else {
            self.at_value(
                &p,
                format!("`{var}` must list the values of `{key}`"),
                Some(example.into()),
            );
            return None;
        };
        if items.is_empty() {
            self.at_value(
                &p,
                format!("`{var}` ranges over no values of `{key}`, so the stage has no jobs"),
                Some("list at least one value".into()),
            );
            return None;
        }
        let mut values = Vec::new();
        let mut first: HashMap<String, usize> = HashMap::new();
        for (i, v) in items.iter().enumerate() {
            let here = format!("{p}.{i}");
            if let Some(x) = v.as_f64().filter(|x| !x.is_finite()) {
                self.at_value(
                    &here,
                    format!("`{key}` = {x}: must be a finite number"),
                    None,
                );
                continue;
            }
            if matches!(v, Value::Sequence(_) | Value::Mapping(_) | Value::Null) {
                self.at_value(
                    &here,
                    format!(
                        "a value of `{key}` must be a number, a word or true/false, found `{}`",
                        show(v)
                    ),
                    None,
                );
                continue;
            }
            let text = value_text(v);
            if let Some(&j) = first.get(&text) {
                let line = self.spans.value(&format!("{p}.{j}")).line;
                self.at_value(
                    &here,
                    format!("`{key}` = {text} is listed twice, first on line {line}"),
                    Some("list each value once".into()),
                );
                continue;
            }
            first.insert(text.clone(), i);
            values.push(SettingValue {
                text,
                value: v.clone(),
            });
        }
        Some(Range::Setting {
            setting,
            values,
            of,
        })
    }

    /// Whether `name` is one of `valid`, said with a did-you-mean where not.
    fn known(&mut self, name: &str, valid: &[String], path: &str, prefix: &str) -> Option<()> {
        if valid.iter().any(|v| v == name) {
            return Some(());
        }
        let listed: Vec<String> = valid.iter().map(|v| format!("{prefix}{v}")).collect();
        let hint = match did_you_mean(name, valid.iter().map(String::as_str)) {
            Some(s) => format!(
                "did you mean `{prefix}{s}`? valid here: {}",
                listed.join(", ")
            ),
            None => format!("valid here: {}", listed.join(", ")),
        };
        self.at_key(
            path,
            format!("unknown setting `{prefix}{name}`"),
            Some(hint),
        );
        None
    }

    /// Each setting variable's values in `stage`, as the stage's own value
    /// would be checked: its type and range; and that the stage does not fix
    /// the setting as well (`own` is the stage's job mapping).
    pub(super) fn check_setting_values(&mut self, stage: &Stage, path: &str, own: &Mapping) {
        for axis in &stage.axes {
            // A passed value is checked where it is applied: the referenced stage must have a job for it.
            let Range::Setting {
                setting,
                values,
                of: None,
            } = &axis.range
            else {
                continue;
            };
            let key = setting.to_string();
            let p = child(&format!("{path}.for_each.{}", axis.var), &key);
            let (kind, sim, dqn) = match &stage.job {
                StageJob::Train(t) => ("train", &t.sim, Some(&t.dqn)),
                StageJob::Evaluate(e) => ("evaluate", &e.sim, None),
            };
            let fixed = match setting {
                Setting::Sim(k) => own
                    .get("sim")
                    .and_then(Value::as_mapping)
                    .is_some_and(|m| m.contains_key(k.as_str())),
                Setting::Dqn(k) => own
                    .get("dqn")
                    .and_then(Value::as_mapping)
                    .is_some_and(|m| m.contains_key(k.as_str())),
                Setting::Iterations => false, // train_job says so
            };
            if fixed {
                self.at_key(
                    &p,
                    format!("stage `{}` sets `{key}` in its {kind} settings and ranges over it in for_each", stage.name),
                    Some(format!("keep one: the for_each values, or the stage's own {kind}.{key}")),
                );
                continue;
            }
            for (i, v) in values.iter().enumerate() {
                let here = format!("{p}.{i}");
                let problem: Option<(String, Option<String>)> = match (setting, dqn) {
                    (Setting::Sim(k), _) => match overrides::set(sim.clone(), k, v.value.clone()) {
                        Err(e) => Some((override_message(&key, e), None)),
                        Ok(s) => match s.validate() {
                            Err(ParamsError::Invalid(list)) => list
                                .into_iter()
                                .find(|x| x.field == k.as_str())
                                .map(|x| (format!("`{key}` = {}: {}", x.value, x.problem), Some(x.hint.to_owned()))),
                            Err(other) => Some((other.to_string(), None)),
                            Ok(()) => None,
                        },
                    },
                    (Setting::Dqn(k), Some(d)) => match overrides::set(d.clone(), k, v.value.clone()) {
                        Err(e) => Some((override_message(&key, e), None)),
                        Ok(d) => d
                            .validate()
                            .err()
                            .map(|e| (format!("`{key}` = {}: {}", e.value, e.problem), None)),
                    },
                    (Setting::Iterations, Some(_)) => match v.value.as_u64() {
                        Some(n) if (1..=100_000_000).contains(&n) => None,
                        _ => Some((
                            format!("`iterations` = {}: must be a whole number from 1 to 100000000", v.text),
                            Some("e.g. length: { iterations: [2000, 10000, 25000] }".into()),
                        )),
                    },
                    // An evaluation has no DQN settings or iterations: the value picks its model.
                    (_, None) => match &stage.job {
                        StageJob::Evaluate(e)
                            if e.subject.model().is_some_and(|m| m.vars.contains(&axis.var)) =>
                        {
                            None
                        }
                        _ => Some((
                            format!("`{key}` is not a setting of an evaluation: `{}` can only pick the model, and `model` does not pass it", axis.var),
                            Some(format!("pass it in the reference, e.g. model: \"scratch[{}, …]\", or range over sim.NAME here", axis.var)),
                        )),
                    },
                };
                if let Some((message, hint)) = problem {
                    self.at_value(&here, message, hint);
                    if dqn.is_none() {
                        break;
                    }
                }
            }
        }
    }
}

fn override_message(key: &str, e: OverrideError) -> String {
    match e {
        OverrideError::Invalid { message, .. } => format!("`{key}`: {message}"),
        other => other.to_string(),
    }
}

#[cfg(test)]
mod tests {
    use std::path::Path;

    use crate::plan::Plan;
    use crate::spec::validate::parse;

    /// Every problem of a spec whose stages are `stages`, one per line.
    fn problems(stages: &str) -> Vec<String> {
        crate::spec::validate::tests::problems(&format!("tasks: [right, left]\nstages:\n{stages}"))
    }

    fn plan(stages: &str) -> Plan {
        let spec = parse(
            &format!("tasks: [right, left]\nseeds: [0, 1]\nstages:\n{stages}"),
            Path::new("s.yaml"),
        )
        .unwrap_or_else(|e| panic!("{e}"));
        Plan::build(&spec)
    }

    #[test]
    fn a_setting_axis_is_checked_as_a_fixed_value_is() {
        let p = problems("  s:\n    for_each: { d: { sim.arrival_probabilty: [0.1] }, task: tasks }\n    train: { task: task, iterations: 10 }\n");
        assert!(
            p[0].starts_with("s.yaml:4:22: unknown setting `sim.arrival_probabilty`")
                && p[0].contains("did you mean `sim.arrival_probability`"),
            "{p:?}"
        );
        let p = problems("  s:\n    for_each: { d: { sim.arrival_probability: [0.1, 1.5, x, 0.10] }, task: tasks }\n    train: { task: task, iterations: 10 }\n");
        assert_eq!(p.len(), 3, "{p:?}");
        assert!(
            p[0].starts_with("s.yaml:4:53: `sim.arrival_probability` = 1.5: must be a probability"),
            "{p:?}"
        );
        assert!(
            p[1].starts_with("s.yaml:4:58: `sim.arrival_probability`: invalid type"),
            "{p:?}"
        );
        assert!(
            p[2].starts_with(
                "s.yaml:4:61: `sim.arrival_probability` = 0.1 is listed twice, first on line 4"
            ),
            "{p:?}"
        );
        let p = problems("  s:\n    for_each: { d: { dqn.learning_rate: [] } }\n    train: { task: right, iterations: 10 }\n");
        assert!(
            p[0].contains("ranges over no values of `dqn.learning_rate`"),
            "{p:?}"
        );
        let p = problems("  s:\n    for_each: { d: { dqn.eval_every: [10] } }\n    train: { task: right, iterations: 10 }\n");
        assert!(p[0].contains("is a learning-curve schedule"), "{p:?}");
        let p = problems("  s:\n    for_each: { seeds: { dqn.learning_rate: [0.1] } }\n    train: { task: right, iterations: 10 }\n");
        assert!(p[0].contains("cannot name a setting axis"), "{p:?}");
        // A setting variable is no task, and the stage cannot fix what it ranges over.
        let p = problems("  s:\n    for_each: { d: { sim.arrival_probability: [0.1] } }\n    train: { task: d, iterations: 10 }\n");
        assert!(
            p.iter().any(|e| e.contains("unknown task or variable `d`")),
            "{p:?}"
        );
        let p = problems("  s:\n    for_each: { d: { sim.arrival_probability: [0.1] } }\n    train: { task: right, iterations: 10, sim: { arrival_probability: 0.3 } }\n");
        assert!(
            p.iter().any(|e| e.contains(
                "sets `sim.arrival_probability` in its train settings and ranges over it"
            )),
            "{p:?}"
        );
        let p = problems("  s:\n    for_each: { n: { iterations: [10, 20] } }\n    train: { task: right, iterations: 10 }\n");
        assert!(
            p[0].contains("ranges over `iterations` in for_each and sets it here too"),
            "{p:?}"
        );
        // An evaluation has no DQN settings: such a variable must pick the model.
        let p = problems("  s:\n    for_each: { lr: { dqn.learning_rate: [0.1, 0.01] } }\n    train: { task: right, iterations: 10 }\n  e:\n    for_each: { lr: { dqn.learning_rate: [0.1] } }\n    evaluate: { model: s, task: right }\n");
        assert!(
            p.iter().any(|e| e.contains("`lr` can only pick the model")),
            "{p:?}"
        );
        // A reference passes a setting's value to the same setting's variable.
        let p = problems("  s:\n    for_each: { lr: { dqn.learning_rate: [0.1] } }\n    train: { task: right, iterations: 10 }\n  f:\n    for_each: { d: { sim.arrival_probability: [0.1] } }\n    train: { task: left, iterations: 10, init: \"s[d]\" }\n");
        assert!(p.iter().any(|e| e.contains("`d` ranges over sim.arrival_probability, but `s`'s variable `lr` in its place ranges over dqn.learning_rate")), "{p:?}");
    }

    #[test]
    fn a_value_equal_to_the_default_is_the_job_without_the_axis() {
        let without = plan(
            "  s:\n    for_each: { task: tasks }\n    train: { task: task, iterations: 10 }\n",
        );
        let with = plan("  s:\n    for_each: { d: { sim.arrival_probability: [0.2, 0.4] }, task: tasks }\n    train: { task: task, iterations: 10 }\n");
        let ids = |p: &Plan| -> std::collections::BTreeSet<String> {
            p.runs.iter().map(|r| r.id.to_string()).collect()
        };
        assert_eq!(with.runs.len(), 8);
        assert!(ids(&without).is_subset(&ids(&with)), "0.2 is the default");
        let at_default: Vec<_> = with
            .entries
            .iter()
            .filter(|e| e.bindings.starts_with("d=0.2,"))
            .collect();
        assert_eq!(at_default.len(), 4);
        assert!(at_default
            .iter()
            .all(|e| e.axes == [("d".to_owned(), "0.2".to_owned())]));
        let at_04 = with
            .runs
            .iter()
            .find(|r| !ids(&without).contains(&r.id.to_string()))
            .unwrap();
        assert_eq!(at_04.spec.sim.arrival_probability, 0.4);
    }

    #[test]
    fn iteration_values_are_checkpoints_of_one_run_and_a_model_is_picked_by_value() {
        let p = plan("  scratch:\n    for_each: { task: tasks }\n    train: { task: task, iterations: 250 }\n  pre:\n    for_each: { n: { iterations: [20, 100] }, task: tasks }\n    train: { task: task }\n  copy:\n    for_each: { n: { iterations: [20, 100] }, source: tasks }\n    evaluate: { model: \"pre[n, source]\", task: left }\n");
        // One run per task and seed: 250 iterations, with the 20 and 100 checkpoints asked for.
        assert_eq!(p.runs.len(), 4);
        for r in &p.runs {
            assert_eq!(r.iterations, 250);
            assert_eq!(r.needed.iter().copied().collect::<Vec<_>>(), [20, 100, 250]);
        }
        let models: std::collections::BTreeSet<u64> = p
            .evals
            .iter()
            .filter_map(|e| e.spec.of.model())
            .map(|m| m.iteration)
            .collect();
        assert_eq!(models.into_iter().collect::<Vec<_>>(), [20, 100]);
        assert_eq!(p.evals.len(), 8);
    }

    /// A fine-tune over its source's pretraining length keeps its own 50
    /// iterations: `pretrain.iterations` only picks the source checkpoint.
    #[test]
    fn a_variable_over_another_stages_setting_only_passes_its_values() {
        let stages = "  scratch:\n    for_each: { task: tasks }\n    train: { task: task, iterations: 250 }\n  pre:\n    for_each: { n: { iterations: [20, 100] }, task: tasks }\n    train: { task: task }\n  ft:\n    for_each: { n: { pre.iterations: [20, 100] }, source: tasks, target: tasks }\n    where: source != target\n    train: { task: target, iterations: 50, init: \"pre[n, source]\" }\n";
        let p = plan(stages);
        let ft: Vec<_> = p.runs.iter().filter(|r| r.spec.init.is_some()).collect();
        assert_eq!(ft.len(), 8, "2 lengths × 2 pairs × 2 seeds");
        assert!(ft.iter().all(|r| r.iterations == 50));
        let from: std::collections::BTreeSet<u64> = ft
            .iter()
            .map(|r| r.spec.init.as_ref().unwrap().iteration)
            .collect();
        assert_eq!(from.into_iter().collect::<Vec<_>>(), [20, 100]);
        // The fine-tunes hold their length; the scratch runs, serving both lengths, none.
        let axes = p.job_axes();
        assert_eq!(axes.len(), 8);
        assert!(ft.iter().all(|r| axes[&r.id][0].0 == "n"));

        // Not passed in the reference, or passed to another stage: an error at the variable.
        let p = problems("  pre:\n    for_each: { task: tasks }\n    train: { task: task, iterations: 100 }\n  ft:\n    for_each: { n: { pre.iterations: [20] }, target: tasks }\n    train: { task: target, iterations: 50, init: \"pre[target]\" }\n");
        assert!(
            p.iter().any(|e| e.starts_with("s.yaml:7:17: `n` ranges over `pre.iterations`, values it only passes to `pre`, but stage `ft` does not pass it")),
            "{p:?}"
        );
        // A passed value the stage there does not have.
        let p = problems("  pre:\n    for_each: { n: { iterations: [20, 100] }, task: tasks }\n    train: { task: task }\n  ft:\n    for_each: { n: { pre.iterations: [30] }, source: tasks }\n    train: { task: left, iterations: 50, init: \"pre[n, source]\" }\n");
        assert!(
            p.iter().any(|e| e.contains("`pre` has no job for n=30")),
            "{p:?}"
        );
    }
}
