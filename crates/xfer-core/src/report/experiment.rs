//! What the database holds, sorted into the paper's experiment, per seed:
//! the simulated transfer matrix (direct copy, reverse transfer and learning
//! curves between the five SUMO tasks), and apart from it everything that
//! involves a recording (sim-to-real and real-to-sim curves, real-trained
//! nets evaluated in simulation). A task is simulated when it is one of the
//! five SUMO tasks; a recording can never take one of their names. Also the
//! mean curve over seeds that both report sections draw.
use std::collections::{BTreeMap, BTreeSet};

use super::figures::Series;
use super::verdict::t_interval;
use crate::sim::SumoTask;
use crate::store::{CurveRow, EvaluationRow, RecordingRow};

/// A training seed.
pub type Seed = i64;

/// Outcomes of greedy episodes.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Counts {
    pub episodes: u64,
    pub successes: u64,
    pub collisions: u64,
    pub timeouts: u64,
}

impl Counts {
    pub fn success(self) -> f64 {
        self.successes as f64 / self.episodes.max(1) as f64
    }
    pub fn collision(self) -> f64 {
        self.collisions as f64 / self.episodes.max(1) as f64
    }
    pub fn timeout(self) -> f64 {
        self.timeouts as f64 / self.episodes.max(1) as f64
    }
}

impl std::ops::Add for Counts {
    type Output = Counts;
    fn add(self, o: Counts) -> Counts {
        Counts {
            episodes: self.episodes + o.episodes,
            successes: self.successes + o.successes,
            collisions: self.collisions + o.collisions,
            timeouts: self.timeouts + o.timeouts,
        }
    }
}

/// A learning curve of one run on one task: (iteration, outcomes), ascending.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Curve(pub Vec<(u64, Counts)>);

impl Curve {
    /// (iteration, success rate).
    pub fn success(&self) -> Vec<(u64, f64)> {
        self.0.iter().map(|(i, c)| (*i, c.success())).collect()
    }
    pub fn last_iteration(&self) -> Option<u64> {
        self.0.last().map(|p| p.0)
    }
}

/// A learning curve's role: the run's initialisation (`source`: the task of
/// the run it started from, or `scratch`), its training task, and the task
/// the curve was evaluated on.
#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub struct CurveKey {
    pub source: String,
    pub task: String,
    pub eval: String,
}

/// The name of a run trained from fresh weights.
pub const SCRATCH: &str = "scratch";

/// Whether a task name is one of the five simulated tasks.
pub fn simulated(task: &str) -> bool {
    task.parse::<SumoTask>().is_ok()
}

/// The database, sorted.
#[derive(Debug, Default)]
pub struct Experiment {
    /// Simulated tasks present, in the paper's order.
    pub tasks: Vec<String>,
    /// (source, target) → per seed: the scratch net of `source` evaluated on
    /// `target`; `source == target` is single-task training. Simulated only.
    pub direct: BTreeMap<(String, String), BTreeMap<Seed, Counts>>,
    /// (source, target) → per seed: the net pretrained on `source` and
    /// fine-tuned on `target`, evaluated back on `source`. Simulated only.
    pub reverse: BTreeMap<(String, String), BTreeMap<Seed, Counts>>,
    /// Every other evaluation (a recording on either side): (model source or
    /// `scratch`, model task, evaluated on) → per seed.
    pub cross: BTreeMap<(String, String, String), BTreeMap<Seed, Counts>>,
    /// Every learning curve → per seed.
    pub curves: BTreeMap<CurveKey, BTreeMap<Seed, Curve>>,
    pub recordings: Vec<RecordingRow>,
    /// (baseline policy, task) → its evaluations' outcomes, pooled (a
    /// baseline has no training seed: one evaluation serves every seed).
    pub baselines: BTreeMap<(String, String), Counts>,
    pub seeds: BTreeSet<Seed>,
    /// Jobs left out because another job already filled their role and seed
    /// (several spec files with different settings in one database).
    pub shadowed: usize,
}

/// Orders task names: the five SUMO tasks in the paper's order, then the rest by name.
pub fn order(names: impl IntoIterator<Item = String>) -> Vec<String> {
    let set: BTreeSet<String> = names.into_iter().collect();
    let mut v: Vec<String> = SumoTask::ALL
        .iter()
        .map(|t| t.name().to_owned())
        .filter(|n| set.contains(n))
        .collect();
    v.extend(set.into_iter().filter(|n| !simulated(n)));
    v
}

impl Experiment {
    /// Sorts typed rows (no database needed; `cells::read` reads them, per
    /// combination of axis values). The first job in a role and seed wins.
    pub fn sort(
        evaluations: Vec<EvaluationRow>,
        curves: Vec<CurveRow>,
        recordings: Vec<RecordingRow>,
    ) -> Experiment {
        let mut x = Experiment {
            recordings,
            ..Experiment::default()
        };
        for e in evaluations {
            let counts = Counts {
                episodes: e.episodes.max(0) as u64,
                successes: e.successes.max(0) as u64,
                collisions: e.collisions.max(0) as u64,
                timeouts: e.timeouts.max(0) as u64,
            };
            let all_sim = simulated(&e.task)
                && simulated(&e.model_task)
                && e.model_source.as_deref().is_none_or(simulated);
            let slot = match &e.model_source {
                None if all_sim => x
                    .direct
                    .entry((e.model_task.clone(), e.task.clone()))
                    .or_default(),
                Some(src) if all_sim && *src == e.task => x
                    .reverse
                    .entry((src.clone(), e.model_task.clone()))
                    .or_default(),
                src => x
                    .cross
                    .entry((
                        src.clone().unwrap_or_else(|| SCRATCH.into()),
                        e.model_task.clone(),
                        e.task.clone(),
                    ))
                    .or_default(),
            };
            if slot.contains_key(&e.seed) {
                x.shadowed += 1;
                continue;
            }
            slot.insert(e.seed, counts);
            x.seeds.insert(e.seed);
        }
        // Curves: one job per (key, seed); a second job in the same role is shadowed.
        let mut owner: BTreeMap<(CurveKey, Seed), String> = BTreeMap::new();
        let mut shadowed_jobs: BTreeSet<String> = BTreeSet::new();
        for c in curves {
            let key = CurveKey {
                source: c.source.clone().unwrap_or_else(|| SCRATCH.into()),
                task: c.task.clone(),
                eval: c.eval_task.clone(),
            };
            let job = owner
                .entry((key.clone(), c.seed))
                .or_insert_with(|| c.job_id.clone());
            if *job != c.job_id {
                shadowed_jobs.insert(c.job_id);
                continue;
            }
            let counts = Counts {
                episodes: c.episodes.max(0) as u64,
                successes: c.successes.max(0) as u64,
                collisions: c.collisions.max(0) as u64,
                timeouts: c.timeouts.max(0) as u64,
            };
            x.curves
                .entry(key)
                .or_default()
                .entry(c.seed)
                .or_default()
                .0
                .push((c.iteration.max(0) as u64, counts));
            x.seeds.insert(c.seed);
        }
        x.shadowed += shadowed_jobs.len();
        for seeds in x.curves.values_mut() {
            for curve in seeds.values_mut() {
                curve.0.sort_by_key(|p| p.0);
            }
        }
        let names = x
            .direct
            .keys()
            .chain(x.reverse.keys())
            .flat_map(|(a, b)| [a.clone(), b.clone()])
            .chain(
                x.curves
                    .keys()
                    .filter(|k| simulated(&k.task))
                    .map(|k| k.task.clone()),
            );
        x.tasks = order(names).into_iter().filter(|t| simulated(t)).collect();
        x
    }

    /// The curve of `source` (a task or `scratch`) trained and evaluated on `task`, per seed.
    pub fn training_curve(&self, source: &str, task: &str) -> Option<&BTreeMap<Seed, Curve>> {
        self.curves.get(&CurveKey {
            source: source.into(),
            task: task.into(),
            eval: task.into(),
        })
    }

    /// Ordered pairs (source, target) with fine-tuning curves on the target
    /// and a scratch curve there: `simulated` selects the 20 simulated pairs
    /// (both tasks SUMO), or else the pairs with a recording on either side.
    pub fn transfer_pairs(&self, simulated_pairs: bool) -> Vec<(String, String)> {
        let mut out: Vec<(String, String)> = self
            .curves
            .keys()
            .filter(|k| k.source != SCRATCH && k.eval == k.task)
            .filter(|k| (simulated(&k.source) && simulated(&k.task)) == simulated_pairs)
            .filter(|k| self.training_curve(SCRATCH, &k.task).is_some())
            .map(|k| (k.source.clone(), k.task.clone()))
            .collect();
        let rank = |t: &str| {
            SumoTask::ALL
                .iter()
                .position(|s| s.name() == t)
                .unwrap_or(usize::MAX)
        };
        out.sort_by(|a, b| {
            (rank(&a.1), &a.1, rank(&a.0), &a.0).cmp(&(rank(&b.1), &b.1, rank(&b.0), &b.0))
        });
        out.dedup();
        out
    }

    /// Distinct episode counts of a set of evaluations, as text ("200", "100–200").
    pub fn episodes<'a>(counts: impl IntoIterator<Item = &'a Counts>) -> String {
        let set: BTreeSet<u64> = counts.into_iter().map(|c| c.episodes).collect();
        match (set.first(), set.last()) {
            (Some(a), Some(b)) if a == b => a.to_string(),
            (Some(a), Some(b)) => format!("{a}–{b}"),
            _ => "–".into(),
        }
    }
}

/// The mean curve over seeds with a 95% t band where there are several seeds.
pub fn mean_series(name: String, seeds: &BTreeMap<Seed, Curve>) -> Series {
    let mut by_it: BTreeMap<u64, Vec<f64>> = BTreeMap::new();
    for c in seeds.values() {
        for (i, counts) in &c.0 {
            by_it.entry(*i).or_default().push(counts.success());
        }
    }
    let points = by_it
        .into_iter()
        .filter_map(|(i, v)| {
            let e = t_interval(&v)?;
            Some((i, e.mean, e.interval))
        })
        .collect();
    Series { name, points }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn eval(
        task: &str,
        model: &str,
        source: Option<&str>,
        seed: i64,
        successes: i64,
    ) -> EvaluationRow {
        EvaluationRow {
            job_id: format!("{model}-{task}-{seed}"),
            task: task.into(),
            seed,
            model_task: model.into(),
            model_iteration: 10,
            model_source: source.map(str::to_owned),
            episodes: 10,
            successes,
            collisions: 0,
            timeouts: 10 - successes,
        }
    }

    fn point(
        job: &str,
        task: &str,
        source: Option<&str>,
        eval: &str,
        seed: i64,
        iteration: i64,
    ) -> CurveRow {
        CurveRow {
            job_id: job.into(),
            task: task.into(),
            source: source.map(str::to_owned),
            eval_task: eval.into(),
            seed,
            iteration,
            episodes: 10,
            successes: 5,
            collisions: 0,
            timeouts: 5,
        }
    }

    #[test]
    fn rows_with_a_recording_are_kept_apart_from_the_simulated_matrix() {
        let x = Experiment::sort(
            vec![
                eval("left", "right", None, 0, 3),
                eval("right", "right", None, 0, 9),
                eval("right", "left", Some("right"), 0, 7),
                // The net fine-tuned on the recording, back on its simulated source.
                eval("left", "real_train", Some("left"), 0, 0),
                // The recording-only net on simulated left.
                eval("left", "real_train", None, 0, 1),
            ],
            vec![
                point("a", "left", None, "left", 0, 0),
                point("b", "left", Some("right"), "left", 0, 0),
                point("c", "left", Some("real_train"), "left", 0, 0),
                point("d", "real_train", Some("left"), "real_train", 0, 0),
                point("e", "real_train", None, "real_train", 0, 0),
                // A second job in the same role and seed (another spec's settings) is left out.
                point("z", "left", None, "left", 0, 0),
            ],
            Vec::new(),
        );
        assert_eq!(
            x.direct.keys().cloned().collect::<Vec<_>>(),
            [
                ("right".to_owned(), "left".to_owned()),
                ("right".to_owned(), "right".to_owned())
            ]
        );
        assert_eq!(
            x.reverse.keys().cloned().collect::<Vec<_>>(),
            [("right".to_owned(), "left".to_owned())]
        );
        assert_eq!(x.cross.len(), 2);
        assert_eq!(
            x.transfer_pairs(true),
            [("right".to_owned(), "left".to_owned())]
        );
        assert_eq!(
            x.transfer_pairs(false),
            [
                ("real_train".to_owned(), "left".to_owned()),
                ("left".to_owned(), "real_train".to_owned())
            ]
        );
        assert_eq!(
            (x.tasks.clone(), x.shadowed),
            (vec!["right".to_owned(), "left".to_owned()], 1)
        );
    }
}
