//! The small languages inside a spec's values: a model reference
//! (`stage[var,…]@iteration`), a `where:` filter (`a != b`), what a
//! stage's `for_each` axes and filters expand to, and the settings one
//! binding gives a job (`apply`).
use std::collections::BTreeMap;

use super::model::{Bound, Filter, Range, Ref, Setting, Stage, TaskExpr};
use crate::overrides::{self, OverrideError};
use crate::rl::config::DqnConfig;
use crate::sim::{SimParams, Task};

/// Parses `stage[v1,v2]@N`.
pub fn parse_ref(s: &str) -> Option<Ref> {
    let (body, iteration) = match s.split_once('@') {
        Some((b, n)) => (b.trim(), Some(n.trim().parse::<u64>().ok()?)),
        None => (s.trim(), None),
    };
    let (stage, vars) = match body.split_once('[') {
        Some((stage, rest)) => {
            let vars: Vec<String> = rest
                .strip_suffix(']')?
                .split(',')
                .map(|v| v.trim().to_owned())
                .filter(|v| !v.is_empty())
                .collect();
            if vars.is_empty() {
                return None;
            }
            (stage.trim(), vars)
        }
        // A stage without for_each variables is named alone.
        None => (body, Vec::new()),
    };
    if stage.is_empty()
        || !stage
            .chars()
            .all(|c| c.is_alphanumeric() || c == '_' || c == '-')
    {
        return None;
    }
    Some(Ref {
        stage: stage.to_owned(),
        vars,
        iteration,
    })
}

/// Parses `a != b` / `a == b`.
pub fn parse_filter(s: &str) -> Option<Filter> {
    let (op, equal) = if s.contains("!=") {
        ("!=", false)
    } else if s.contains("==") {
        ("==", true)
    } else {
        return None;
    };
    let (l, r) = s.split_once(op)?;
    let (l, r) = (l.trim(), r.trim());
    (!l.is_empty() && !r.is_empty()).then(|| Filter {
        left: l.to_owned(),
        right: r.to_owned(),
        equal,
    })
}

/// One binding of a stage's axes: variable → value.
pub type Binding = BTreeMap<String, Bound>;

/// Every binding of a stage's axes (their product, in file order) that passes its filters.
pub fn bindings(stage: &Stage) -> Vec<Binding> {
    let mut out: Vec<Binding> = vec![BTreeMap::new()];
    for axis in &stage.axes {
        let values: Vec<Bound> = match &axis.range {
            Range::Tasks(tasks) => tasks.iter().cloned().map(Bound::Task).collect(),
            Range::Setting {
                setting,
                values,
                of,
            } => values
                .iter()
                .map(|v| match of {
                    None => Bound::Setting(setting.clone(), v.clone()),
                    Some(_) => Bound::Passed(setting.clone(), v.clone()),
                })
                .collect(),
        };
        out = out
            .into_iter()
            .flat_map(|b| {
                values.iter().map(move |v| {
                    let mut b = b.clone();
                    b.insert(axis.var.clone(), v.clone());
                    b
                })
            })
            .collect();
    }
    out.retain(|b| {
        stage
            .filters
            .iter()
            .all(|f| (b.get(&f.left).map(Bound::key) == b.get(&f.right).map(Bound::key)) == f.equal)
    });
    out
}

/// The task an expression names under a binding (validation lets only task
/// variables name tasks).
pub fn resolve(expr: &TaskExpr, b: &Binding) -> Task {
    match expr {
        TaskExpr::Fixed(t) => t.clone(),
        TaskExpr::Var(v) => match &b[v] {
            Bound::Task(t) => t.clone(),
            Bound::Setting(s, _) | Bound::Passed(s, _) => {
                panic!("`{v}` ranges over {s}, not tasks (validated)")
            }
        },
    }
}

/// The settings one binding gives a stage's job: its simulation parameters,
/// DQN settings and iterations with each setting variable's value in place
/// (a passed value, `Bound::Passed`, is the referenced stage's, not these).
pub fn apply(
    b: &Binding,
    sim: &SimParams,
    dqn: &DqnConfig,
    iterations: u64,
) -> Result<(SimParams, DqnConfig, u64), OverrideError> {
    let (mut sim, mut dqn, mut iterations) = (sim.clone(), dqn.clone(), iterations);
    for bound in b.values() {
        if let Bound::Setting(setting, v) = bound {
            match setting {
                Setting::Sim(k) => sim = overrides::set(sim, k, v.value.clone())?,
                Setting::Dqn(k) => dqn = overrides::set(dqn, k, v.value.clone())?,
                Setting::Iterations => {
                    iterations = v.value.as_u64().ok_or_else(|| OverrideError::Invalid {
                        key: "iterations".into(),
                        message: format!("`{}` is not a whole number of iterations", v.text),
                        valid: String::new(),
                    })?
                }
            }
        }
    }
    Ok((sim, dqn, iterations))
}

/// A binding as text, in the axes' order: `source=right,density=0.1`.
pub fn binding_text(stage: &Stage, b: &Binding) -> String {
    stage
        .axes
        .iter()
        .map(|a| format!("{}={}", a.var, b[&a.var]))
        .collect::<Vec<_>>()
        .join(",")
}

/// The canonical text of a setting axis's value.
pub fn value_text(v: &serde_yaml::Value) -> String {
    match v {
        serde_yaml::Value::String(s) => s.clone(),
        other => serde_yaml::to_string(other)
            .unwrap_or_default()
            .trim()
            .to_owned(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_reference_names_a_stage_its_variables_and_an_iteration() {
        let r = parse_ref(" finetune[source, target]@5000 ").unwrap();
        assert_eq!(r.stage, "finetune");
        assert_eq!(r.vars, ["source", "target"]);
        assert_eq!(r.iteration, Some(5000));
        let alone = parse_ref("real_scratch").unwrap();
        assert_eq!((alone.vars.len(), alone.iteration), (0, None));
        for bad in ["", "a[]", "a[b", "a@x", "a b", "@5", "a[b]@-1"] {
            assert!(parse_ref(bad).is_none(), "{bad:?}");
        }
    }

    #[test]
    fn a_filter_is_one_comparison_of_two_names() {
        let f = parse_filter("source != target").unwrap();
        assert_eq!(
            (f.left.as_str(), f.right.as_str(), f.equal),
            ("source", "target", false)
        );
        assert!(parse_filter("a == b").unwrap().equal);
        for bad in ["a < b", "!= b", "a ==", "a"] {
            assert!(parse_filter(bad).is_none(), "{bad:?}");
        }
    }
}
