//! The report's Section 5 ("Real Data"), kept apart from the simulated
//! matrix. Sim-to-real (the paper's Fig. 5): for each recording trained on,
//! the learning curves of the sim-pretrained and the scratch network on every
//! recording they were evaluated on, the iterations each needs to reach 90%
//! on the training recording and the plateau on the others. Real-to-sim: the
//! network trained on a recording, fine-tuned on a simulated task against
//! scratch there (curves), and evaluated directly on a simulated task
//! (success, collision and timeout rates).
use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write;

use super::doc::{Block, Doc, Figure};
use super::experiment::{mean_series, simulated, Counts, Curve, Experiment, Seed, SCRATCH};
use super::figures::{self, Reference};
use super::findings::reached;
use super::verdict::t_interval;
use crate::stats::wilson;

/// Evaluation points averaged for a plateau.
pub const PLATEAU_POINTS: usize = 3;

fn pct(v: f64) -> String {
    format!("{:.1}%", 100.0 * v)
}

/// "1200 [800, 1600] (3 of 3 seeds)": iterations to 90% over the seeds that reached it.
fn to_ninety(seeds: &BTreeMap<Seed, Curve>) -> String {
    let reached: Vec<f64> = seeds
        .values()
        .filter_map(reached)
        .map(|v| v as f64)
        .collect();
    let n = seeds.len();
    match t_interval(&reached) {
        None => format!("never (0 of {n} seeds)"),
        Some(e) => match e.interval {
            Some((lo, hi)) => format!(
                "{:.0} [{lo:.0}, {hi:.0}] ({} of {n} seeds)",
                e.mean,
                reached.len()
            ),
            None => format!(
                "{:.0} ({} of {n} seed{})",
                e.mean,
                reached.len(),
                if n == 1 { "" } else { "s" }
            ),
        },
    }
}

/// The last `PLATEAU_POINTS` evaluations of every seed, pooled: rate
/// [interval], and the episodes behind it. Every one of those episodes
/// replays the same recording, so they are not independent: the interval is
/// Wilson's over at most `stretches` trials, the number of independent
/// stretches of one episode's span the recording holds (docs/report.md).
fn plateau(seeds: &BTreeMap<Seed, Curve>, stretches: Option<u64>) -> String {
    let mut total = Counts::default();
    for c in seeds.values() {
        for p in c.0.iter().rev().take(PLATEAU_POINTS) {
            total = total + p.1;
        }
    }
    let n = stretches.map_or(total.episodes, |b| b.min(total.episodes));
    let p = total.successes as f64 / total.episodes.max(1) as f64;
    let w = wilson((p * n as f64).round() as u64, n);
    format!(
        "{} [{}, {}] ({} episodes, {n} independent)",
        pct(p),
        pct(w.low),
        pct(w.high),
        total.episodes
    )
}

/// How many independent stretches of one episode's span (`max_steps ×
/// step_length` at xfer's defaults) the recording `name` holds.
fn stretches(x: &Experiment, name: &str) -> Option<u64> {
    let span = {
        let p = crate::sim::SimParams::default();
        p.max_steps as f64 * p.step_length
    };
    x.recordings
        .iter()
        .find(|r| r.name == name)
        .map(|r| ((r.duration_s / span).floor() as u64).max(1))
}

/// One training recording's curves that the paper's Fig. 5 gives numbers for.
#[derive(Default)]
struct Beside<'a> {
    pretrained: Option<&'a BTreeMap<Seed, Curve>>,
    scratch: Option<&'a BTreeMap<Seed, Curve>>,
    tests: Vec<(String, &'a BTreeMap<Seed, Curve>)>,
}

/// Mean iterations to 90% over the seeds that reached it.
fn mean_reached(seeds: &BTreeMap<Seed, Curve>) -> Option<f64> {
    let v: Vec<f64> = seeds
        .values()
        .filter_map(reached)
        .map(|v| v as f64)
        .collect();
    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

/// The paper's Fig. 5 numbers (read off its figure and text: pretraining
/// needs about half the iterations; the pretrained net's test plateau is
/// about 80%) beside xfer's.
fn paper_beside(md: &mut Doc, x: &Experiment, besides: &[(String, Beside)]) {
    md.push_str("\n#### Beside the paper's Fig. 5\n\nThe paper's values are read off its Fig. 5 and its text, so they are approximate.\n\n| trained on | quantity | the paper (read off the paper's figure) | xfer |\n|---|---|---|---|\n");
    for (train, b) in besides {
        let ratio = match (
            b.pretrained.and_then(mean_reached),
            b.scratch.and_then(mean_reached),
        ) {
            (Some(p), Some(s)) if s > 0.0 => format!(
                "{:.2} ({p:.0} / {s:.0}; means over the seeds reaching 90%)",
                p / s
            ),
            _ => "– (a network never reached 90%)".into(),
        };
        let _ = writeln!(md, "| {train} | iterations to 90% on the training recording, pretrained ÷ scratch | about 0.5 | {ratio} |");
        for (test, seeds) in &b.tests {
            let _ = writeln!(
                md,
                "| {train} | pretrained net's success plateau on the test recording `{test}` | about 80% | {} |",
                plateau(seeds, stretches(x, test))
            );
        }
    }
}

/// The baselines' success on `rec` as reference lines: "blind go on real_test: 79.0%".
fn references(x: &Experiment, recs: &[&String]) -> Vec<Reference> {
    let mut out = Vec::new();
    for policy in crate::sim::Baseline::ALL {
        for rec in recs {
            if let Some(c) = x.baselines.get(&(policy.name().to_owned(), (*rec).clone())) {
                out.push(Reference {
                    name: format!("{} on {rec}: {}", policy.label(), pct(c.success())),
                    value: c.success(),
                });
            }
        }
    }
    out
}

/// Each baseline evaluation: success [95% Wilson over the recording's
/// independent stretches, as for a plateau], collision and timeout rates.
fn baselines_table(md: &mut Doc, x: &Experiment) {
    if x.baselines.is_empty() {
        return;
    }
    md.push_str("
### Baselines (drawn as reference lines in Fig. 5)

Blind go goes at the first decision; TTC goes when every car's time-to-collision margin is clear (`xfer sim --policy ttc`). Success [95% Wilson over the recording's independent stretches, or over the episodes on a simulated task].

| policy | evaluated on | episodes | success [95% Wilson] | collision | timeout |
|---|---|---|---|---|---|
");
    for ((policy, task), c) in &x.baselines {
        let label = crate::sim::Baseline::parse(policy).map_or(policy.as_str(), |b| b.label());
        let n = if simulated(task) {
            c.episodes
        } else {
            stretches(x, task).map_or(c.episodes, |b| b.min(c.episodes))
        };
        let w = wilson((c.success() * n as f64).round() as u64, n);
        let _ = writeln!(
            md,
            "| {label} | {task} | {} | {} [{}, {}] | {} | {} |",
            c.episodes,
            pct(c.success()),
            pct(w.low),
            pct(w.high),
            pct(c.collision()),
            pct(c.timeout())
        );
    }
}

/// Builds the section, or `None` when nothing involves a recording.
pub fn build(x: &Experiment) -> Option<Doc> {
    let recorded_runs: BTreeSet<String> = x
        .curves
        .keys()
        .filter(|k| !simulated(&k.task))
        .map(|k| k.task.clone())
        .collect();
    let real_sources: BTreeSet<(String, String)> = x
        .curves
        .keys()
        .filter(|k| !simulated(&k.source) && k.source != SCRATCH && simulated(&k.task))
        .map(|k| (k.source.clone(), k.task.clone()))
        .collect();
    let direct: Vec<_> = x
        .cross
        .iter()
        .filter(|((_, model, task), _)| !simulated(model) && simulated(task))
        .collect();
    if recorded_runs.is_empty() && real_sources.is_empty() && direct.is_empty() {
        return None;
    }
    let mut md = Doc::default();
    md.push_str("\n## Real data (the paper's Section 5)\n\n");
    for r in &x.recordings {
        let _ = writeln!(
            md,
            "- recording `{}`: {} tracks, {} rows, {:.0} s{}",
            r.name,
            r.tracks,
            r.rows,
            r.duration_s,
            if r.synthetic {
                " — **synthetic** (made by `xfer record` from SUMO)"
            } else {
                ""
            }
        );
    }
    let synthetic: Vec<&str> = x
        .recordings
        .iter()
        .filter(|r| r.synthetic)
        .map(|r| r.name.as_str())
        .collect();
    if !synthetic.is_empty() {
        let _ = writeln!(
            md,
            "\nThe recordings {} are synthetic, not real-world data: these numbers check the pipeline, they do not reproduce the paper's real-world result.",
            synthetic.join(", ")
        );
    }
    // Sim-to-real (Fig. 5).
    if !recorded_runs.is_empty() {
        let mut figs: Vec<Figure> = Vec::new();
        let mut table = String::from("\n| trained on | network | evaluated on | seeds | episodes per evaluation | iterations to 90%: mean over the seeds reaching it [95% t] | plateau: last 3 evaluations of every seed, pooled [95% Wilson over the recording's independent stretches] |\n|---|---|---|---|---|---|---|\n");
        let mut besides = Vec::new();
        for train in &recorded_runs {
            let mut beside = Beside::default();
            let mut series = Vec::new();
            let mut tests = BTreeSet::new();
            for (k, seeds) in x.curves.iter().filter(|(k, _)| &k.task == train) {
                let network = if k.source == SCRATCH {
                    "scratch".to_owned()
                } else {
                    format!("pretrained on {}", k.source)
                };
                let role = if k.eval == k.task { "train" } else { "test" };
                if role == "test" {
                    tests.insert(k.eval.clone());
                }
                let short = if k.source == SCRATCH {
                    "scratch".to_owned()
                } else {
                    format!("from {}", k.source)
                };
                series.push(mean_series(format!("{short}, {role}"), seeds));
                let episodes =
                    Experiment::episodes(seeds.values().flat_map(|c| c.0.iter().map(|p| &p.1)));
                let iters = if role == "train" {
                    to_ninety(seeds)
                } else {
                    "–".into()
                };
                let _ = writeln!(
                    table,
                    "| {train} | {network} | {} ({role}) | {} | {episodes} | {iters} | {} |",
                    k.eval,
                    seeds.len(),
                    plateau(seeds, stretches(x, &k.eval))
                );
                match (k.source == SCRATCH, role) {
                    (true, "train") => beside.scratch = Some(seeds),
                    (false, "train") => beside.pretrained = Some(seeds),
                    (false, _) => beside.tests.push((k.eval.clone(), seeds)),
                    _ => {}
                }
            }
            besides.push((train.clone(), beside));
            let tests: Vec<String> = tests.into_iter().collect();
            let on: Vec<&String> = std::iter::once(train).chain(&tests).collect();
            figs.push((
                format!("sim_to_real_{train}"),
                format!("Sim-to-real on {train}"),
                figures::curves(
                    &format!("Sim-to-real on {train} (test: {})", tests.join(", ")),
                    &series,
                    &[],
                    &references(x, &on),
                    None,
                ),
            ));
        }
        md.push_str("\n### Sim-to-real (Fig. 5)\n");
        md.block(Block::Row(figs));
        md.push_str(&table);
        paper_beside(&mut md, x, &besides);
    }
    baselines_table(&mut md, x);

    // Real-to-sim: fine-tuning in simulation from the recording's net.
    let targets: BTreeSet<&String> = real_sources.iter().map(|(_, t)| t).collect();
    if !targets.is_empty() {
        let mut figs: Vec<Figure> = Vec::new();
        let mut table = String::from("\n| network | trained on | seeds | episodes per evaluation | iterations to 90% [95% t] | first evaluation (iteration 0) | last evaluation |\n|---|---|---|---|---|---|---|\n");
        for target in targets {
            let mut series = Vec::new();
            let mut rows = Vec::new();
            for (source, _) in real_sources.iter().filter(|(_, t)| t == target) {
                if let Some(seeds) = x.training_curve(source, target) {
                    series.push(mean_series(format!("from {source}"), seeds));
                    rows.push((format!("from {source}"), seeds));
                }
            }
            if let Some(seeds) = x.training_curve(SCRATCH, target) {
                series.push(mean_series("scratch".into(), seeds));
                rows.push(("scratch".into(), seeds));
            }
            for (name, seeds) in rows {
                let episodes =
                    Experiment::episodes(seeds.values().flat_map(|c| c.0.iter().map(|p| &p.1)));
                let at = |last: bool| {
                    let v: Vec<f64> = seeds
                        .values()
                        .filter_map(|c| if last { c.0.last() } else { c.0.first() })
                        .map(|p| p.1.success())
                        .collect();
                    t_interval(&v).map_or("–".into(), |e| match e.interval {
                        Some((lo, hi)) => format!("{} [{}, {}]", pct(e.mean), pct(lo), pct(hi)),
                        None => pct(e.mean),
                    })
                };
                let _ = writeln!(
                    table,
                    "| {name} | {target} | {} | {episodes} | {} | {} | {} |",
                    seeds.len(),
                    to_ninety(seeds),
                    at(false),
                    at(true)
                );
            }
            figs.push((
                format!("real_to_sim_{target}"),
                format!("Real-to-sim on {target}"),
                figures::curves(
                    &format!("Real-to-sim: training on {target} from a recording's net vs scratch"),
                    &series,
                    &[],
                    &[],
                    None,
                ),
            ));
        }
        md.push_str(
            "\n### Real-to-sim: fine-tuning in simulation from a net trained on a recording\n",
        );
        md.block(Block::Row(figs));
        md.push_str(&table);
    }

    // Real-to-sim: the recording-trained nets applied directly in simulation.
    if !direct.is_empty() {
        md.push_str("\n### Real-to-sim: direct application in simulation\n\n| network | evaluated on | seed | episodes | success [95% Wilson] | collision | timeout |\n|---|---|---|---|---|---|---|\n");
        for ((source, model, task), seeds) in direct {
            let network = if source == SCRATCH {
                format!("trained on {model} from scratch")
            } else {
                format!("pretrained on {source}, fine-tuned on {model}")
            };
            let mut total = Counts::default();
            let row = |md: &mut Doc, seed: &str, c: Counts| {
                let (s, k, t) = (
                    wilson(c.successes, c.episodes),
                    wilson(c.collisions, c.episodes),
                    wilson(c.timeouts, c.episodes),
                );
                let f = |r: crate::stats::Rate| {
                    format!("{} [{}, {}]", pct(r.estimate), pct(r.low), pct(r.high))
                };
                let _ = writeln!(
                    md,
                    "| {network} | {task} | {seed} | {} | {} | {} | {} |",
                    c.episodes,
                    f(s),
                    f(k),
                    f(t)
                );
            };
            for (seed, c) in seeds {
                total = total + *c;
                row(&mut md, &seed.to_string(), *c);
            }
            if seeds.len() > 1 {
                row(&mut md, "all, pooled", total);
            }
        }
    }
    Some(md)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_plateau_on_a_recording_counts_its_stretches_not_its_episodes() {
        let c = Counts {
            episodes: 100,
            successes: 80,
            collisions: 20,
            timeouts: 0,
        };
        let seeds: BTreeMap<Seed, Curve> = (0..3)
            .map(|s| (s, Curve(vec![(1000, c), (2000, c), (3000, c)])))
            .collect();
        // 900 episodes, but a 150 s recording holds 7 stretches of 20 s.
        let few = plateau(&seeds, Some(7));
        let w = wilson(6, 7);
        assert_eq!(
            few,
            format!(
                "80.0% [{}, {}] (900 episodes, 7 independent)",
                pct(w.low),
                pct(w.high)
            )
        );
        let all = plateau(&seeds, None);
        assert!(all.ends_with("(900 episodes, 900 independent)"), "{all}");
    }
}
