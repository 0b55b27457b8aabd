//! The small languages inside a spec's values: a model reference
//! (`stage[var,…]@iteration`), a `where:` filter (`a != b`), and what a
//! stage's `for_each` axes and filters expand to.
use std::collections::BTreeMap;

use super::model::{Filter, Ref, Stage, TaskExpr};
use crate::sim::Task;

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

/// Every binding of a stage's axes that passes its filters, as var → task.
pub fn bindings(stage: &Stage) -> Vec<BTreeMap<String, Task>> {
    let mut out: Vec<BTreeMap<String, Task>> = vec![BTreeMap::new()];
    for (var, tasks) in &stage.axes {
        out = out
            .into_iter()
            .flat_map(|b| {
                tasks.iter().map(move |t| {
                    let mut b = b.clone();
                    b.insert(var.clone(), t.clone());
                    b
                })
            })
            .collect();
    }
    out.retain(|b| {
        stage
            .filters
            .iter()
            .all(|f| (b.get(&f.left) == b.get(&f.right)) == f.equal)
    });
    out
}

/// The task an expression names under a binding.
pub fn resolve(expr: &TaskExpr, b: &BTreeMap<String, Task>) -> Task {
    match expr {
        TaskExpr::Fixed(t) => t.clone(),
        TaskExpr::Var(v) => b[v].clone(),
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
