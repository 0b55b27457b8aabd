//! Checks across stages, once every stage is read: references name train
//! stages that exist and resolve for every binding, `@N` names a checkpoint
//! the run makes, no stage depends on itself, curve tasks are usable, and a
//! recording is long enough for what a stage asks of it.
use std::collections::{BTreeSet, HashMap};

use petgraph::algo::kosaraju_scc;
use petgraph::graph::DiGraph;

use super::checker::*;
use super::hint::{did_you_mean, listing};
use super::model::{Axis, Range, Stage, StageJob, TaskExpr};
use super::refs::{apply, bindings, resolve};
use crate::sim::SimParams;

pub(super) fn check_curve_tasks(c: &mut Checker<'_>, stage: &Stage) {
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
pub(super) fn check_recording_spans(c: &mut Checker<'_>, stage: &Stage) {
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
            // Under this binding's values of the simulation parameters (each checked where it is given).
            let Ok((sim, _, _)) = apply(&b, sim, &Default::default(), 0) else {
                continue;
            };
            if let Err(e) = recording.fits(&sim) {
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

pub(super) fn check_references(c: &mut Checker<'_>, stages: &[Stage], declared: &[String]) {
    let index: HashMap<&str, usize> = stages
        .iter()
        .enumerate()
        .map(|(i, s)| (s.name.as_str(), i))
        .collect();
    let mut graph = DiGraph::<usize, ()>::new();
    let nodes: Vec<_> = (0..stages.len()).map(|i| graph.add_node(i)).collect();
    for (i, stage) in stages.iter().enumerate() {
        // A variable over another stage's setting only passes values: to that stage's reference.
        let reference = match &stage.job {
            StageJob::Train(t) => t.init.as_ref(),
            StageJob::Evaluate(e) => e.subject.model(),
        };
        for axis in &stage.axes {
            let Range::Setting {
                setting,
                of: Some(of),
                ..
            } = &axis.range
            else {
                continue;
            };
            if !reference.is_some_and(|r| r.stage == *of && r.vars.contains(&axis.var)) {
                c.at_key(
                    &format!("stages.{}.for_each.{}", stage.name, axis.var),
                    format!(
                        "`{}` ranges over `{of}.{setting}`, values it only passes to `{of}`, but stage `{}` does not pass it in a reference to `{of}`",
                        axis.var, stage.name
                    ),
                    Some(format!(
                        "name it in the reference, e.g. init: \"{of}[{}, …]\" (model: in an evaluation), or range over `{setting}` to set this stage's own",
                        axis.var
                    )),
                );
            }
        }
        let (r, path) = match &stage.job {
            StageJob::Train(t) => match &t.init {
                Some(r) => (r, format!("stages.{}.train.init", stage.name)),
                None => continue,
            },
            StageJob::Evaluate(e) => match e.subject.model() {
                Some(r) => (r, format!("stages.{}.evaluate.model", stage.name)),
                None => continue, // a baseline policy needs no stage
            },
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
                        .map(|a| a.var.as_str())
                        .collect::<Vec<_>>()
                        .join(",")
                )),
            );
            continue;
        }
        let vars: Vec<&str> = stage.axes.iter().map(|a| a.var.as_str()).collect();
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
        // A variable passes a task to a task variable there, a setting's value to the same setting's.
        let kind = |a: &Axis| match &a.range {
            Range::Tasks(_) => "tasks".to_owned(),
            Range::Setting { setting, .. } => setting.to_string(),
        };
        let mismatch = r.vars.iter().zip(&target.axes).find_map(|(v, there)| {
            let here = stage.axes.iter().find(|a| a.var == *v)?;
            (kind(here) != kind(there)).then(|| (v, kind(here), there, kind(there)))
        });
        if let Some((v, here, there, wanted)) = mismatch {
            c.at_value(
                &path,
                format!(
                    "`{v}` ranges over {here}, but `{}`'s variable `{}` in its place ranges over {wanted}",
                    r.stage, there.var
                ),
                Some("pass each variable of the referenced stage a variable of the same kind, in its order".into()),
            );
            continue;
        }
        // Every binding here must find its job there.
        let there = bindings(target);
        for b in bindings(stage) {
            let wanted: Vec<String> = r.vars.iter().map(|v| b[v].key()).collect();
            let found = there.iter().any(|tb| {
                target
                    .axes
                    .iter()
                    .zip(&wanted)
                    .all(|(a, t)| tb[&a.var].key() == *t)
            });
            if !found {
                let shown: Vec<String> = target
                    .axes
                    .iter()
                    .zip(r.vars.iter())
                    .map(|(a, v)| format!("{}={}", a.var, b[v]))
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
