//! The database split by the values of its setting axes (`job_axes`): one
//! [`Experiment`] per combination of values (a *cell*), so that every finding
//! is decided within one combination and paired by seed there, never across
//! values. A job belongs to each cell its own values agree with: a job
//! without a value for an axis (a scratch run under a fine-tune's
//! learning-rate sweep) serves every value of it. Where two jobs fill one
//! role and seed in a cell, the one with more axis values is read first and
//! wins. A database without axes is one cell holding everything.
use std::collections::{BTreeMap, BTreeSet};

use super::experiment::{Counts, Experiment};
use crate::store::{BaselineRow, CurveRow, EvaluationRow, RecordingRow, Store, StoreError};

/// A combination of axis values: axis → value.
pub type Values = BTreeMap<String, String>;

/// One combination and what the database holds for it.
pub struct Cell {
    pub values: Values,
    pub experiment: Experiment,
}

impl Cell {
    /// "density 0.1 · lr 0.001"; empty without axes.
    pub fn label(&self) -> String {
        label(&self.values)
    }

    /// A file-name suffix for the cell's figures: "density0.1-lr0.001".
    pub fn slug(&self) -> String {
        self.values
            .iter()
            .map(|(a, v)| {
                let v: String = v
                    .chars()
                    .map(|c| {
                        if c.is_ascii_alphanumeric() || c == '.' || c == '_' {
                            c
                        } else {
                            '_'
                        }
                    })
                    .collect();
                format!("{a}{v}")
            })
            .collect::<Vec<_>>()
            .join("-")
    }
}

/// "density 0.1 · lr 0.001".
pub fn label(values: &Values) -> String {
    values
        .iter()
        .map(|(a, v)| format!("{a} {v}"))
        .collect::<Vec<_>>()
        .join(" · ")
}

/// Reads the store and splits it into cells.
pub fn read(store: &Store) -> Result<Vec<Cell>, StoreError> {
    Ok(split(
        &store.job_axes()?,
        store.evaluation_rows()?,
        store.curve_rows()?,
        store.baseline_rows()?,
        store.recording_rows()?,
    ))
}

/// Orders values: numerically where both are numbers, else as text.
fn value_order(a: &str, b: &str) -> std::cmp::Ordering {
    match (a.parse::<f64>(), b.parse::<f64>()) {
        (Ok(x), Ok(y)) => x.total_cmp(&y),
        _ => a.cmp(b),
    }
}

fn values_order(a: &Values, b: &Values) -> std::cmp::Ordering {
    let keys: BTreeSet<&String> = a.keys().chain(b.keys()).collect();
    for k in keys {
        let o = match (a.get(k), b.get(k)) {
            (Some(x), Some(y)) => value_order(x, y),
            (None, Some(_)) => std::cmp::Ordering::Less,
            (Some(_), None) => std::cmp::Ordering::Greater,
            (None, None) => std::cmp::Ordering::Equal,
        };
        if o.is_ne() {
            return o;
        }
    }
    std::cmp::Ordering::Equal
}

/// Whether a job's `own` values agree with the cell's: every axis it has, at the cell's value.
fn agrees(own: &Values, cell: &Values) -> bool {
    own.iter().all(|(a, v)| cell.get(a) == Some(v))
}

/// The cells of typed rows: every combination some job holds that no other
/// job's combination extends, in value order (numbers numerically).
pub fn split(
    axes: &BTreeMap<String, Values>,
    evaluations: Vec<EvaluationRow>,
    curves: Vec<CurveRow>,
    baselines: Vec<BaselineRow>,
    recordings: Vec<RecordingRow>,
) -> Vec<Cell> {
    let none = Values::new();
    let of = |job: &str| axes.get(job).unwrap_or(&none);
    let held: BTreeSet<&Values> = evaluations
        .iter()
        .map(|e| of(&e.job_id))
        .chain(curves.iter().map(|c| of(&c.job_id)))
        .collect();
    let mut combos: Vec<Values> = held
        .iter()
        .filter(|v| !held.iter().any(|w| w.len() > v.len() && agrees(v, w)))
        .map(|v| (*v).clone())
        .collect();
    combos.sort_by(values_order);
    if combos.is_empty() {
        combos.push(Values::new());
    }
    // The most specific job first in each role (a stable sort keeps the
    // store's order otherwise, so that a database without axes reads as before).
    let mut evaluations = evaluations;
    evaluations.sort_by_key(|e| std::cmp::Reverse(of(&e.job_id).len()));
    let mut curves = curves;
    curves.sort_by_key(|c| std::cmp::Reverse(of(&c.job_id).len()));
    combos
        .into_iter()
        .map(|values| {
            let mut experiment = Experiment::sort(
                evaluations
                    .iter()
                    .filter(|e| agrees(of(&e.job_id), &values))
                    .cloned()
                    .collect(),
                curves
                    .iter()
                    .filter(|c| agrees(of(&c.job_id), &values))
                    .cloned()
                    .collect(),
                recordings.clone(),
            );
            for b in baselines.iter().filter(|b| agrees(of(&b.job_id), &values)) {
                let counts = Counts {
                    episodes: b.episodes.max(0) as u64,
                    successes: b.successes.max(0) as u64,
                    collisions: b.collisions.max(0) as u64,
                    timeouts: b.timeouts.max(0) as u64,
                };
                let slot = experiment
                    .baselines
                    .entry((b.policy.clone(), b.task.clone()))
                    .or_default();
                *slot = *slot + counts;
            }
            Cell { values, experiment }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn eval(job: &str, model: &str, task: &str, seed: i64, successes: i64) -> EvaluationRow {
        EvaluationRow {
            job_id: job.into(),
            task: task.into(),
            seed,
            model_task: model.into(),
            model_iteration: 10,
            model_source: None,
            episodes: 10,
            successes,
            collisions: 0,
            timeouts: 10 - successes,
        }
    }

    fn point(job: &str, task: &str, source: Option<&str>, seed: i64) -> CurveRow {
        CurveRow {
            job_id: job.into(),
            task: task.into(),
            source: source.map(str::to_owned),
            eval_task: task.into(),
            seed,
            iteration: 0,
            episodes: 10,
            successes: 5,
            collisions: 0,
            timeouts: 5,
        }
    }

    fn values(pairs: &[(&str, &str)]) -> Values {
        pairs
            .iter()
            .map(|(a, v)| (a.to_string(), v.to_string()))
            .collect()
    }

    #[test]
    fn without_axes_everything_is_one_cell() {
        let cells = split(
            &BTreeMap::new(),
            vec![eval("e", "right", "left", 0, 3)],
            vec![point("a", "left", None, 0)],
            Vec::new(),
            Vec::new(),
        );
        assert_eq!(cells.len(), 1);
        assert!(cells[0].values.is_empty() && cells[0].label().is_empty());
        assert_eq!(cells[0].experiment.direct.len(), 1);
        assert_eq!(cells[0].experiment.curves.len(), 1);
    }

    /// Densities 0.4, 0.1 and 0.2 (in numeric order: 0.1 < 0.2 < 0.4, where
    /// text order would agree, and 10 after 2, where it would not); a
    /// fine-tune over a learning rate the scratch run does not have.
    #[test]
    fn each_job_serves_every_combination_its_values_agree_with() {
        let mut axes = BTreeMap::new();
        for (job, d) in [("s04", "0.4"), ("s01", "0.1"), ("s10", "10"), ("s2", "2")] {
            axes.insert(job.to_string(), values(&[("density", d)]));
        }
        axes.insert("f1".into(), values(&[("density", "0.1"), ("lr", "0.001")]));
        axes.insert("f2".into(), values(&[("density", "0.1"), ("lr", "0.0003")]));
        let cells = split(
            &axes,
            vec![
                eval("s04", "right", "left", 0, 4),
                eval("s01", "right", "left", 0, 1),
            ],
            vec![
                point("s01", "left", None, 0),
                point("s10", "left", None, 0),
                point("s2", "left", None, 0),
                point("f1", "left", Some("right"), 0),
                point("f2", "left", Some("right"), 0),
            ],
            Vec::new(),
            Vec::new(),
        );
        let labels: Vec<String> = cells.iter().map(Cell::label).collect();
        // s01's {density 0.1} is extended by the fine-tunes' combinations: not a cell of its own.
        assert_eq!(
            labels,
            [
                "density 0.1 · lr 0.0003",
                "density 0.1 · lr 0.001",
                "density 0.4",
                "density 2",
                "density 10"
            ]
        );
        // The scratch run at 0.1 serves both learning rates; its evaluation too.
        for c in &cells[..2] {
            assert_eq!(c.experiment.curves.len(), 2, "{}", c.label());
            assert_eq!(
                c.experiment.direct[&("right".into(), "left".into())][&0].successes,
                1
            );
        }
        assert_eq!(
            cells[2].experiment.direct[&("right".into(), "left".into())][&0].successes,
            4
        );
        assert_eq!(cells[2].experiment.curves.len(), 0);
        assert_eq!(cells[1].slug(), "density0.1-lr0.001");
    }

    /// A job with fewer values is shadowed in a cell by the one with more.
    #[test]
    fn the_most_specific_job_fills_a_role() {
        let mut axes = BTreeMap::new();
        axes.insert("b".to_string(), values(&[("density", "0.1")]));
        let cells = split(
            &axes,
            vec![
                eval("a", "right", "left", 0, 2),
                eval("b", "right", "left", 0, 7),
            ],
            Vec::new(),
            Vec::new(),
            Vec::new(),
        );
        assert_eq!(cells.len(), 1);
        let x = &cells[0].experiment;
        assert_eq!(x.direct[&("right".into(), "left".into())][&0].successes, 7);
        assert_eq!(x.shadowed, 1);
    }
}
