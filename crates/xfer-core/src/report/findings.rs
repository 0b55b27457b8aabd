//! The paper's findings, each as paired comparisons per seed decided by
//! `verdict`: which two numbers of the same seed are compared, per task or
//! pair, pooled over them, and how the parts make the finding's verdict.
//!
//! Pooling: a finding about "the tasks" in general is decided on the pooled
//! comparison — per seed, the mean over the tasks (or pairs) of each side —
//! over the seeds that have every part; the per-task comparisons are shown
//! beside it. A finding about "several pairs" needs that many parts
//! supported on their own.
use std::collections::BTreeMap;

use super::experiment::{simulated, Counts, Curve, Experiment, Seed, SCRATCH};
use super::metrics::{to_threshold, transfer_metrics, TransferMetrics};
use super::rliable::{self, Robust};
use super::verdict::{
    all_of, at_least, decide, seeds_needed, speedup, t_interval, Decision, Estimate, SeedsNeeded,
    Verdict,
};

/// Success rate counted as "reached" (the paper's 90%).
pub const THRESHOLD: f64 = 0.9;
/// "Consistently timed out", read as: most episodes time out.
pub const TIMEOUT_MAJORITY: f64 = 0.5;
/// Pairs that must show an asymptotic gain for "in several pairs".
pub const SEVERAL: usize = 2;

/// How a comparison's numbers read.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Scale {
    /// Rates in [0, 1], shown as percentages and differences in points.
    Rate,
    /// Training iterations.
    Iterations,
}

/// One comparison: side `a` against side `b` (the claim: a − b > 0), per seed.
#[derive(Clone, Debug)]
pub struct Comparison {
    pub label: String,
    /// Per seed: (a, b).
    pub pairs: BTreeMap<Seed, (f64, f64)>,
    /// Means over seeds of each side, with 95% t intervals.
    pub a: Option<Estimate>,
    pub b: Option<Estimate>,
    /// On the per-seed differences a − b.
    pub decision: Decision,
    /// Evaluation episodes behind each number ("200", "100–200").
    pub episodes: String,
    /// Anything the numbers need said (censored times).
    pub note: Option<String>,
}

impl Comparison {
    pub fn new(
        label: impl Into<String>,
        pairs: BTreeMap<Seed, (f64, f64)>,
        episodes: String,
    ) -> Comparison {
        let a: Vec<f64> = pairs.values().map(|p| p.0).collect();
        let b: Vec<f64> = pairs.values().map(|p| p.1).collect();
        let diffs: Vec<f64> = pairs.values().map(|p| p.0 - p.1).collect();
        Comparison {
            label: label.into(),
            a: t_interval(&a),
            b: t_interval(&b),
            decision: decide(&diffs),
            pairs,
            episodes,
            note: None,
        }
    }

    pub fn seeds(&self) -> usize {
        self.pairs.len()
    }
}

/// The pooled comparison of `parts`: per seed that has every part, the mean over the parts of each side.
pub fn pool(label: &str, parts: &[Comparison]) -> Option<Comparison> {
    if parts.is_empty() {
        return None;
    }
    let seeds: Vec<Seed> = parts[0]
        .pairs
        .keys()
        .copied()
        .filter(|s| parts.iter().all(|p| p.pairs.contains_key(s)))
        .collect();
    let n = parts.len() as f64;
    let pairs: BTreeMap<Seed, (f64, f64)> = seeds
        .iter()
        .map(|s| {
            let (a, b) = parts
                .iter()
                .map(|p| p.pairs[s])
                .fold((0.0, 0.0), |acc, x| (acc.0 + x.0, acc.1 + x.1));
            (*s, (a / n, b / n))
        })
        .collect();
    let mut episodes: Vec<String> = parts.iter().map(|p| p.episodes.clone()).collect();
    episodes.sort();
    episodes.dedup();
    let mut c = Comparison::new(label, pairs, episodes.join(", "));
    let notes: Vec<String> = parts.iter().filter_map(|p| p.note.clone()).collect();
    if !notes.is_empty() {
        c.note = Some(notes.join("; "));
    }
    Some(c)
}

/// How a finding's verdict is made from its comparisons.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Combine {
    /// From the pooled comparison (`overall`).
    Pooled,
    /// Every part must be supported.
    AllOf,
    /// At least this many parts must be supported.
    AtLeast(usize),
}

/// One finding of the paper, decided.
#[derive(Clone, Debug)]
pub struct Finding {
    /// A short name: "Direct copy".
    pub name: &'static str,
    /// What the paper says, in its words.
    pub paper: &'static str,
    /// Whether `paper` is quoted verbatim (from the abstract) rather than paraphrased.
    pub quoted: bool,
    /// What xfer compares, in words.
    pub test: String,
    /// Names of the two sides (a, b).
    pub sides: (&'static str, &'static str),
    pub scale: Scale,
    /// The comparison the verdict rests on when it pools the parts.
    pub overall: Option<Comparison>,
    /// Per task or pair.
    pub parts: Vec<Comparison>,
    pub verdict: Verdict,
    /// How the verdict is reached.
    pub rule: String,
    pub combine: Combine,
}

/// Orders planning figures from fewest seeds to none would do (unknown
/// before "none would do": one part against the claim settles it).
fn need_rank(s: &SeedsNeeded) -> (u8, usize) {
    match *s {
        SeedsNeeded::Seeds(n) => (0, n),
        SeedsNeeded::MoreThan(n) => (1, n),
        SeedsNeeded::NoSpread => (2, 0),
        SeedsNeeded::NoEffect => (3, 0),
    }
}

impl Finding {
    /// Whether the data leave the finding open (not supported without being
    /// contradicted, or one seed).
    pub fn undecided(&self) -> bool {
        matches!(
            self.verdict,
            Verdict::NotSupported {
                contradicted: false
            } | Verdict::OneSeed { .. }
        )
    }

    /// For an undecided finding, the seeds its observed per-seed spread would
    /// need under the same rule (`verdict::seeds_needed`), combined as the
    /// verdict is: the pooled comparison's; the most any part needs (all
    /// parts); the k-th fewest (at least k parts). `None` when decided.
    pub fn seeds_needed(&self) -> Option<SeedsNeeded> {
        if !self.undecided() {
            return None;
        }
        let mut parts: Vec<SeedsNeeded> = self
            .parts
            .iter()
            .map(|c| seeds_needed(&c.decision.diffs))
            .collect();
        parts.sort_by_key(need_rank);
        match self.combine {
            Combine::Pooled => self
                .overall
                .as_ref()
                .map(|o| seeds_needed(&o.decision.diffs)),
            Combine::AllOf => parts.last().copied(),
            // Fewer parts than needed: no number of seeds can make k of them supported.
            Combine::AtLeast(k) => Some(
                parts
                    .get(k.saturating_sub(1))
                    .copied()
                    .unwrap_or(SeedsNeeded::NoEffect),
            ),
        }
    }

    /// The second analysis (`rliable`): each part is a task, its seeds the runs.
    pub fn robust(&self) -> Option<Robust> {
        let side = |pick: fn(&(f64, f64)) -> f64| {
            self.parts
                .iter()
                .map(|c| c.pairs.values().map(pick).collect())
                .collect::<Vec<Vec<f64>>>()
        };
        rliable::analyse(&side(|p| p.0), &side(|p| p.1))
    }
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len().max(1) as f64
}

/// Single-task success on each target against the mean direct copy onto it.
pub fn direct_copy(x: &Experiment) -> Finding {
    let mut parts = Vec::new();
    for t in &x.tasks {
        let Some(single) = x.direct.get(&(t.clone(), t.clone())) else {
            continue;
        };
        let copies: Vec<&BTreeMap<Seed, Counts>> = x
            .tasks
            .iter()
            .filter(|u| *u != t)
            .filter_map(|u| x.direct.get(&(u.clone(), t.clone())))
            .collect();
        let mut pairs = BTreeMap::new();
        for (seed, c) in single {
            let rates: Vec<f64> = copies
                .iter()
                .filter_map(|m| m.get(seed))
                .map(|c| c.success())
                .collect();
            if !rates.is_empty() {
                pairs.insert(*seed, (c.success(), mean(&rates)));
            }
        }
        if !pairs.is_empty() {
            let episodes = Experiment::episodes(
                single
                    .values()
                    .chain(copies.iter().flat_map(|m| m.values())),
            );
            parts.push(Comparison::new(t.clone(), pairs, episodes));
        }
    }
    let overall = pool("all targets", &parts);
    let verdict = overall
        .as_ref()
        .map_or(Verdict::NoData, |o| o.decision.verdict);
    Finding {
        name: "Direct copy",
        paper: "a network trained on one type of intersection generally is not able to generalize to other intersections",
        quoted: true,
        test: "greedy success of single-task training on each target minus the mean success of the other tasks' scratch nets copied onto it".into(),
        sides: ("single-task", "direct copy"),
        scale: Scale::Rate,
        overall,
        parts,
        verdict,
        rule: "decided on the difference pooled over the targets (\"generally\")".into(),
        combine: Combine::Pooled,
    }
}

/// The Taylor & Stone metrics of `source` fine-tuned on `task` against scratch on `task`, per seed.
pub fn pair_metrics(
    x: &Experiment,
    source: &str,
    task: &str,
) -> BTreeMap<Seed, (TransferMetrics, Curve, Curve)> {
    let (Some(ft), Some(sc)) = (
        x.training_curve(source, task),
        x.training_curve(SCRATCH, task),
    ) else {
        return BTreeMap::new();
    };
    ft.iter()
        .filter_map(|(seed, f)| {
            let s = sc.get(seed)?;
            let m = transfer_metrics(&f.success(), &s.success(), THRESHOLD, 1)?;
            Some((*seed, (m, f.clone(), s.clone())))
        })
        .collect()
}

fn curve_episodes(x: &Experiment, source: &str, task: &str) -> String {
    let curves = [
        x.training_curve(source, task),
        x.training_curve(SCRATCH, task),
    ];
    Experiment::episodes(
        curves
            .iter()
            .flatten()
            .flat_map(|m| m.values())
            .flat_map(|c| c.0.iter().map(|p| &p.1)),
    )
}

/// A per-pair comparison from the metrics: `side` picks (a, b) from (metrics, fine-tuned curve, scratch curve).
fn metric_parts(
    x: &Experiment,
    pairs: &[(String, String)],
    side: impl Fn(&TransferMetrics, &Curve, &Curve) -> Option<(f64, f64)>,
) -> Vec<Comparison> {
    pairs
        .iter()
        .filter_map(|(s, t)| {
            let per: BTreeMap<Seed, (f64, f64)> = pair_metrics(x, s, t)
                .iter()
                .filter_map(|(seed, (m, f, c))| Some((*seed, side(m, f, c)?)))
                .collect();
            (!per.is_empty())
                .then(|| Comparison::new(format!("{s} → {t}"), per, curve_episodes(x, s, t)))
        })
        .collect()
}

fn first_rate(c: &Curve) -> f64 {
    c.0.first().map_or(f64::NAN, |p| p.1.success())
}

fn last_rate(c: &Curve) -> f64 {
    c.0.last().map_or(f64::NAN, |p| p.1.success())
}

/// Fine-tuning on the 20 simulated pairs: jumpstart, mean gain over the run, asymptote.
pub fn fine_tuning(x: &Experiment) -> Vec<Finding> {
    let pairs = x.transfer_pairs(true);
    let paper = "a network that is pre-trained on one intersection and fine-tuned on another performs better on the new task compared to training in isolation";
    let jump = metric_parts(x, &pairs, |_, f, s| Some((first_rate(f), first_rate(s))));
    let gain = metric_parts(x, &pairs, |m, f, s| {
        let g = m.mean_gain?;
        // Express it as two means over the common span, fine-tuned and scratch.
        let span_mean = |c: &Curve, other: &Curve| {
            let end = c.last_iteration()?.min(other.last_iteration()?);
            let start = c.0.first()?.0.max(other.0.first()?.0);
            (end > start)
                .then(|| super::metrics::area(&c.success(), start, end) / (end - start) as f64)
        };
        let sc = span_mean(s, f)?;
        Some((sc + g, sc))
    });
    let asym = metric_parts(x, &pairs, |_, f, s| Some((last_rate(f), last_rate(s))));
    let decided = |parts: Vec<Comparison>, name, test: &str, rule: &str| {
        let overall = pool("all pairs", &parts);
        let verdict = overall
            .as_ref()
            .map_or(Verdict::NoData, |o| o.decision.verdict);
        Finding {
            name,
            paper,
            quoted: true,
            test: test.into(),
            sides: ("fine-tuned", "scratch"),
            scale: Scale::Rate,
            overall,
            parts,
            verdict,
            rule: rule.into(),
            combine: Combine::Pooled,
        }
    };
    let mut out = vec![
        decided(
            jump,
            "Fine-tuning: jumpstart",
            "success at the first evaluation (iteration 0) of the fine-tuned run minus that of the scratch run on the same target and seed",
            "decided on the difference pooled over the pairs",
        ),
        decided(
            gain,
            "Fine-tuning: over the whole run",
            "mean success over the run (trapezoid area under the learning curve on its evaluation points, divided by the iterations), fine-tuned minus scratch",
            "decided on the difference pooled over the pairs",
        ),
    ];
    let verdicts: Vec<Verdict> = asym.iter().map(|c| c.decision.verdict).collect();
    out.push(Finding {
        name: "Fine-tuning: asymptote",
        paper: "fine-tuning gives a jumpstart, and in several pairs an asymptotic gain (Fig. 3; paraphrased)",
        quoted: false,
        test: "success at the last evaluation, fine-tuned minus scratch, per pair".into(),
        sides: ("fine-tuned", "scratch"),
        scale: Scale::Rate,
        overall: pool("all pairs", &asym),
        verdict: at_least(SEVERAL, &verdicts),
        parts: asym,
        rule: format!("supported when at least {SEVERAL} pairs are supported on their own (each at 95%, so about one pair in 40 can be supported by chance)"),
        combine: Combine::AtLeast(SEVERAL),
    });
    out
}

/// Reverse transfer per task: retained knowledge (above direct copy) and forgetting (below single-task).
pub fn reverse_transfer(x: &Experiment) -> Vec<Finding> {
    let mut retain = Vec::new();
    let mut forget = Vec::new();
    for u in &x.tasks {
        let others: Vec<&String> = x.tasks.iter().filter(|t| *t != u).collect();
        let single = x.direct.get(&(u.clone(), u.clone()));
        let (mut r_pairs, mut f_pairs) = (BTreeMap::new(), BTreeMap::new());
        let mut used: Vec<Counts> = Vec::new();
        for seed in &x.seeds {
            // The same fine-tune targets t on both sides: reverse(u, t) against the copy of t's net onto u.
            let (mut rev, mut copy) = (Vec::new(), Vec::new());
            let mut all_rev = Vec::new();
            for t in &others {
                let r = x
                    .reverse
                    .get(&(u.clone(), (*t).clone()))
                    .and_then(|m| m.get(seed));
                let c = x
                    .direct
                    .get(&((*t).clone(), u.clone()))
                    .and_then(|m| m.get(seed));
                if let Some(r) = r {
                    all_rev.push(r.success());
                    used.push(*r);
                }
                if let (Some(r), Some(c)) = (r, c) {
                    rev.push(r.success());
                    copy.push(c.success());
                    used.push(*c);
                }
            }
            if !rev.is_empty() {
                r_pairs.insert(*seed, (mean(&rev), mean(&copy)));
            }
            if let (Some(s), false) = (single.and_then(|m| m.get(seed)), all_rev.is_empty()) {
                f_pairs.insert(*seed, (s.success(), mean(&all_rev)));
                used.push(*s);
            }
        }
        let episodes = Experiment::episodes(used.iter());
        if !r_pairs.is_empty() {
            retain.push(Comparison::new(u.clone(), r_pairs, episodes.clone()));
        }
        if !f_pairs.is_empty() {
            forget.push(Comparison::new(u.clone(), f_pairs, episodes));
        }
    }
    let paper = "This network also retains knowledge of the prior task, even though some forgetting occurs.";
    let make = |parts: Vec<Comparison>, name, test: &str, sides| {
        let overall = pool("all tasks", &parts);
        let verdict = overall
            .as_ref()
            .map_or(Verdict::NoData, |o| o.decision.verdict);
        Finding {
            name,
            paper,
            quoted: true,
            test: test.into(),
            sides,
            scale: Scale::Rate,
            overall,
            parts,
            verdict,
            rule: "decided on the difference pooled over the tasks".into(),
            combine: Combine::Pooled,
        }
    };
    vec![
        make(
            retain,
            "Reverse transfer: knowledge retained",
            "on each task, the success of the nets pretrained on it and fine-tuned elsewhere, minus that of the same other tasks' scratch nets copied onto it",
            ("reverse transfer", "direct copy"),
        ),
        make(
            forget,
            "Reverse transfer: some forgetting",
            "on each task, single-task success minus the mean success of the nets pretrained on it and fine-tuned elsewhere",
            ("single-task", "reverse transfer"),
        ),
    ]
}

/// Iterations to 90% of `source` fine-tuned on `task` against scratch, as a comparison (scratch − pretrained).
fn speedup_part(x: &Experiment, source: &str, task: &str) -> Option<Comparison> {
    let per = pair_metrics(x, source, task);
    let mut pairs = BTreeMap::new();
    let (mut censored_sc, mut censored_ft) = (0, 0);
    for (seed, (m, f, s)) in &per {
        censored_sc += usize::from(m.scratch_to_threshold.is_none());
        censored_ft += usize::from(m.transfer_to_threshold.is_none());
        let d = speedup(
            m.transfer_to_threshold,
            f.last_iteration(),
            m.scratch_to_threshold,
            s.last_iteration(),
        )?;
        let p = m.transfer_to_threshold.or(f.last_iteration())? as f64;
        pairs.insert(*seed, (p + d, p));
    }
    if pairs.is_empty() {
        return None;
    }
    let mut c = Comparison::new(
        format!("{source} → {task}"),
        pairs,
        curve_episodes(x, source, task),
    );
    let mut notes = Vec::new();
    if censored_sc > 0 {
        notes.push(format!("{source} → {task}: scratch never reached 90% on {censored_sc} seed(s), counted at its last evaluation (a lower bound)"));
    }
    if censored_ft > 0 {
        notes.push(format!("{source} → {task}: the pretrained run never reached 90% on {censored_ft} seed(s), counted at its last evaluation"));
    }
    c.note = (!notes.is_empty()).then(|| notes.join("; "));
    Some(c)
}

/// Section 5: sim-to-real (pretrained in simulation, fine-tuned on a recording) and real-to-sim.
pub fn real_data(x: &Experiment) -> Vec<Finding> {
    let pairs = x.transfer_pairs(false);
    let s2r: Vec<Comparison> = pairs
        .iter()
        .filter(|(s, t)| simulated(s) && !simulated(t))
        .filter_map(|(s, t)| speedup_part(x, s, t))
        .collect();
    let r2s: Vec<Comparison> = pairs
        .iter()
        .filter(|(s, t)| !simulated(s) && simulated(t))
        .filter_map(|(s, t)| speedup_part(x, s, t))
        .collect();
    // The net fine-tuned on a recording, evaluated directly on its simulated source task.
    let mut direct = Vec::new();
    for ((source, model, task), seeds) in &x.cross {
        if simulated(source) && !simulated(model) && source == task {
            let pairs: BTreeMap<Seed, (f64, f64)> = seeds
                .iter()
                .map(|(s, c)| (*s, (c.timeout(), TIMEOUT_MAJORITY)))
                .collect();
            direct.push(Comparison::new(
                format!("{source} → {model}, on {task}"),
                pairs,
                Experiment::episodes(seeds.values()),
            ));
        }
    }
    let synthetic = x.recordings.iter().any(|r| r.synthetic);
    let on = if synthetic {
        " (on synthetic recordings)"
    } else {
        ""
    };
    let all = |parts: &[Comparison]| {
        all_of(&parts.iter().map(|c| c.decision.verdict).collect::<Vec<_>>())
    };
    vec![
        Finding {
            name: "Sim-to-real",
            paper: "the benefits of fine-tuning hold when transferring simulated intersection handling knowledge to a real autonomous vehicle",
            quoted: true,
            test: format!(
                "iterations to 90% success on the training recording, scratch minus pretrained in simulation (the paper: pretraining roughly halves them){on}"
            ),
            sides: ("scratch", "pretrained"),
            scale: Scale::Iterations,
            overall: None,
            verdict: all(&s2r),
            parts: s2r,
            rule: "supported when every pretrained network is supported".into(),
            combine: Combine::AllOf,
        },
        Finding {
            name: "Real-to-sim: fine-tuning",
            paper: "a network initialised on the real left turn speeds up training a simulated left turn (Section 5; paraphrased)",
            quoted: false,
            test: format!(
                "iterations to 90% success on the simulated task, its scratch run minus the run initialised from the net trained on the recording{on}"
            ),
            sides: ("scratch", "from the recording"),
            scale: Scale::Iterations,
            overall: None,
            verdict: all(&r2s),
            parts: r2s,
            rule: "supported when every recording-initialised run is supported".into(),
            combine: Combine::AllOf,
        },
        Finding {
            name: "Real-to-sim: direct application",
            paper: "directly applying the network fine-tuned on real data to the simulated left turn \"consistently timed out\" (Section 5)",
            quoted: false,
            test: format!(
                "timeout rate of the net fine-tuned on the recording, evaluated on its simulated source task, above {:.0}% (most episodes time out){on}",
                100.0 * TIMEOUT_MAJORITY
            ),
            sides: ("timeout rate", "50%"),
            scale: Scale::Rate,
            overall: None,
            verdict: all(&direct),
            parts: direct,
            rule: "supported when the timeout rate is above 50% for every such net".into(),
            combine: Combine::AllOf,
        },
    ]
}

/// Every finding, in the paper's order.
pub fn all(x: &Experiment) -> Vec<Finding> {
    let mut out = vec![direct_copy(x)];
    out.extend(fine_tuning(x));
    out.extend(reverse_transfer(x));
    out.extend(real_data(x));
    out
}

/// Iterations to 90% of a curve, for tables.
pub fn reached(c: &Curve) -> Option<u64> {
    to_threshold(&c.success(), THRESHOLD)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::store::{CurveRow, EvaluationRow};

    fn eval(
        task: &str,
        model: &str,
        source: Option<&str>,
        seed: i64,
        successes: i64,
        timeouts: i64,
    ) -> EvaluationRow {
        EvaluationRow {
            job_id: format!("{model}-{task}-{seed}-{source:?}"),
            task: task.into(),
            seed,
            model_task: model.into(),
            model_iteration: 100,
            model_source: source.map(str::to_owned),
            episodes: 100,
            successes,
            collisions: 100 - successes - timeouts,
            timeouts,
        }
    }

    /// Direct copy on two tasks, hand-made: single-task 90–95%, copies 40–60%.
    fn matrix(seeds: &[i64], copy_right: &[i64]) -> Vec<EvaluationRow> {
        let mut v = Vec::new();
        for (i, &s) in seeds.iter().enumerate() {
            v.push(eval("right", "right", None, s, 95, 0));
            v.push(eval("left", "left", None, s, 90 + i as i64, 0));
            v.push(eval("right", "left", None, s, copy_right[i], 0));
            v.push(eval("left", "right", None, s, 50 + i as i64, 0));
        }
        v
    }

    #[test]
    fn direct_copy_is_supported_over_three_consistent_seeds() {
        let x = Experiment::sort(matrix(&[0, 1, 2], &[40, 45, 42]), Vec::new(), Vec::new());
        let f = direct_copy(&x);
        assert_eq!(f.verdict, Verdict::Supported);
        assert_eq!(f.parts.len(), 2);
        let o = f.overall.unwrap();
        assert_eq!(o.seeds(), 3);
        assert_eq!(o.episodes, "100");
        assert!(o.decision.estimate.unwrap().mean > 0.3);
    }

    #[test]
    fn direct_copy_is_not_supported_when_a_seed_reverses_it() {
        // On seed 2 the copy onto right beats single-task training there: pooled, the interval includes 0.
        let rows = matrix(&[0, 1, 2], &[40, 45, 100]);
        let f = direct_copy(&Experiment::sort(rows, Vec::new(), Vec::new()));
        assert!(
            matches!(f.verdict, Verdict::NotSupported { .. }),
            "{:?}",
            f.verdict
        );
    }

    #[test]
    fn one_seed_gives_the_point_comparison_only() {
        let f = direct_copy(&Experiment::sort(
            matrix(&[0], &[40]),
            Vec::new(),
            Vec::new(),
        ));
        assert_eq!(f.verdict, Verdict::OneSeed { agrees: true });
        assert_eq!(f.overall.unwrap().decision.estimate.unwrap().interval, None);
    }

    fn curve(
        job: &str,
        task: &str,
        source: Option<&str>,
        seed: i64,
        points: &[(i64, i64)],
    ) -> Vec<CurveRow> {
        points
            .iter()
            .map(|&(iteration, successes)| CurveRow {
                job_id: job.into(),
                task: task.into(),
                source: source.map(str::to_owned),
                eval_task: task.into(),
                seed,
                iteration,
                episodes: 100,
                successes,
                collisions: 0,
                timeouts: 100 - successes,
            })
            .collect()
    }

    #[test]
    fn real_to_sim_speedup_and_timeouts_are_decided_per_seed() {
        let mut rows = Vec::new();
        for s in 0..3 {
            rows.extend(curve(
                &format!("sc{s}"),
                "left",
                None,
                s,
                &[(0, 0), (100, 30), (300, 80), (1000, 95)],
            ));
            rows.extend(curve(
                &format!("ft{s}"),
                "left",
                Some("real_train"),
                s,
                &[(0, 20), (100, 91), (300, 95), (1000, 96)],
            ));
        }
        let evals: Vec<EvaluationRow> = (0..3)
            .map(|s| eval("left", "real_train", Some("left"), s, 5, 90 + s))
            .collect();
        let x = Experiment::sort(evals, rows, Vec::new());
        let f = real_data(&x);
        assert_eq!(f[0].verdict, Verdict::NoData, "no sim-to-real curves here");
        // 1000 − 100 iterations on every seed: zero spread, supported.
        assert_eq!(f[1].verdict, Verdict::Supported);
        assert_eq!(f[1].parts[0].decision.estimate.unwrap().mean, 900.0);
        assert_eq!(f[2].verdict, Verdict::Supported, "{:?}", f[2].parts);
        // The jumpstart of the same pair is not among the 20 simulated pairs.
        assert!(fine_tuning(&x)[0].parts.is_empty());
    }
}
