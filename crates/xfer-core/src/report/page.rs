//! `xfer report`: reads the store (read-only, typed rows), sorts it into the
//! paper's experiment (`experiment`), decides each of the paper's findings
//! over seeds (`findings`, `verdict`), and writes a self-contained HTML page,
//! a Markdown summary and the figures as SVG and PNG (`doc` writes both
//! pages from one list of blocks). The findings come first, at a glance
//! (`glance`); then each experiment's section, its figure before its
//! numbers. The simulated transfer matrix and everything involving a
//! recording are kept apart.
use std::collections::BTreeMap;
use std::fmt::Write;
use std::path::{Path, PathBuf};

use super::cells::{self, Cell};
use super::doc::{self, Block, Doc, Figure};
use super::experiment::{mean_series, Counts, Experiment, Seed, SCRATCH};
use super::figures;
use super::findings::{self, pair_metrics, Comparison, Finding, Scale};
use super::glance;
use super::metrics::TransferMetrics;
use super::rliable;
use super::sim_to_real;
use super::verdict::{t_interval, Estimate, Verdict};
use crate::stats::wilson;
use crate::store::{Location, Store, StoreError};

/// Report errors.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    #[error(transparent)]
    Store(#[from] StoreError),
    #[error(
        "the database {0} holds no results yet: no evaluations and no learning curves\n  (hint: run `xfer run experiments/full.yaml` (or smoke.yaml) first)"
    )]
    Empty(String),
    #[error("cannot write {path}: {source}")]
    Write {
        path: PathBuf,
        source: std::io::Error,
    },
}

/// What was written.
pub struct Written {
    pub html: PathBuf,
    pub markdown: PathBuf,
    pub figures: Vec<PathBuf>,
    pub missing: Vec<String>,
}

fn pct(v: f64) -> String {
    format!("{:.1}%", 100.0 * v)
}

/// A value on a comparison's scale.
fn value(scale: Scale, v: f64) -> String {
    match scale {
        Scale::Rate => pct(v),
        Scale::Iterations => format!("{v:.0}"),
    }
}

/// A difference on a comparison's scale, signed, without its unit.
fn signed(scale: Scale, v: f64) -> String {
    match scale {
        Scale::Rate => format!("{:+.1}", 100.0 * v),
        Scale::Iterations => format!("{v:+.0}"),
    }
}

fn unit(scale: Scale) -> &'static str {
    match scale {
        Scale::Rate => "pts",
        Scale::Iterations => "iterations",
    }
}

/// A mean with its 95% t interval over seeds, or the point with one seed.
/// Intervals are cut to the possible range (rates in [0, 100%], differences
/// of rates in ±100 points, iterations from 0).
fn estimate(scale: Scale, e: &Estimate, difference: bool) -> String {
    let clamp = |v: f64| match (scale, difference) {
        (Scale::Rate, false) => v.clamp(0.0, 1.0),
        (Scale::Rate, true) => v.clamp(-1.0, 1.0),
        (Scale::Iterations, false) => v.max(0.0),
        (Scale::Iterations, true) => v,
    };
    if difference {
        match e.interval {
            Some((lo, hi)) => format!(
                "{} [{}, {}] {}",
                signed(scale, e.mean),
                signed(scale, clamp(lo)),
                signed(scale, clamp(hi)),
                unit(scale)
            ),
            None => format!("{} {}", signed(scale, e.mean), unit(scale)),
        }
    } else {
        match e.interval {
            Some((lo, hi)) => format!(
                "{} [{}, {}]",
                value(scale, e.mean),
                value(scale, clamp(lo)),
                value(scale, clamp(hi))
            ),
            None => value(scale, e.mean),
        }
    }
}

/// "single-task 95.0% vs direct copy 60.1%: +34.9 pts [+20.3, +49.5]".
fn comparison(f: &Finding, c: &Comparison) -> String {
    let (Some(a), Some(b), Some(d)) = (&c.a, &c.b, &c.decision.estimate) else {
        return "–".into();
    };
    let sides = if f.sides.1 == "50%" {
        format!("{} {}", f.sides.0, value(f.scale, a.mean))
    } else {
        format!(
            "{} {} vs {} {}",
            f.sides.0,
            value(f.scale, a.mean),
            f.sides.1,
            value(f.scale, b.mean)
        )
    };
    format!("{sides}: {}", estimate(f.scale, d, true))
}

fn seeds_text(n: usize) -> String {
    format!("{n} seed{}", if n == 1 { "" } else { "s" })
}

/// The fewest and most seeds any of `groups` has (a sweep still running
/// has more seeds for some comparisons than for others).
fn seed_range<'a>(groups: impl IntoIterator<Item = &'a BTreeMap<Seed, Counts>>) -> (usize, usize) {
    groups
        .into_iter()
        .map(BTreeMap::len)
        .fold((usize::MAX, 0), |(lo, hi), n| (lo.min(n), hi.max(n)))
}

/// "3 seeds", or "1–3 seeds" when the groups differ.
fn seed_range_text((lo, hi): (usize, usize)) -> String {
    if lo >= hi {
        seeds_text(hi)
    } else {
        format!("{lo}–{hi} seeds")
    }
}

/// Which interval `rate_summary` gives rows with these seed counts.
fn interval_text((lo, hi): (usize, usize)) -> &'static str {
    if lo > 1 {
        "95% t over seeds"
    } else if hi <= 1 {
        "95% Wilson over the episodes"
    } else {
        "95% t over seeds where a row has several, else 95% Wilson over the episodes"
    }
}

/// Per seed, the mean success over the groups that have the seed; the mean
/// over seeds with a 95% t interval (clamped to [0, 1] for drawing) when
/// there are several seeds, else the Wilson interval of the pooled episodes.
fn rate_summary(groups: &[&BTreeMap<Seed, Counts>]) -> Option<(f64, f64, f64)> {
    let mut per_seed: BTreeMap<Seed, Vec<f64>> = BTreeMap::new();
    let mut total = Counts::default();
    for g in groups {
        for (s, c) in g.iter() {
            per_seed.entry(*s).or_default().push(c.success());
            total = total + *c;
        }
    }
    let means: Vec<f64> = per_seed
        .values()
        .map(|v| v.iter().sum::<f64>() / v.len() as f64)
        .collect();
    let e = t_interval(&means)?;
    Some(match e.interval {
        Some((lo, hi)) => (e.mean, lo.max(0.0), hi.min(1.0)),
        None => {
            let w = wilson(total.successes, total.episodes);
            (e.mean, w.low, w.high)
        }
    })
}

/// The Taylor & Stone metrics of each pair, one table row each.
fn metrics_table(md: &mut String, x: &Experiment, pairs: &[(String, String)]) {
    md.push_str("| source → target | seeds | episodes per evaluation | jumpstart | mean gain over the run | asymptotic gain | area ratio | iterations to 90%: fine-tuned / scratch |\n|---|---|---|---|---|---|---|---|\n");
    for (s, t) in pairs {
        let per = pair_metrics(x, s, t);
        if per.is_empty() {
            continue;
        }
        let ms: Vec<&TransferMetrics> = per.values().map(|v| &v.0).collect();
        let est = |f: &dyn Fn(&TransferMetrics) -> Option<f64>, scale: Scale| {
            let v: Vec<f64> = ms.iter().filter_map(|m| f(m)).collect();
            t_interval(&v).map_or("–".into(), |e| estimate(scale, &e, true))
        };
        let ratio = {
            let v: Vec<f64> = ms.iter().filter_map(|m| m.area_ratio).collect();
            t_interval(&v).map_or("–".into(), |e| match e.interval {
                Some((lo, hi)) => format!("{:+.3} [{lo:+.3}, {hi:+.3}]", e.mean),
                None => format!("{:+.3}", e.mean),
            })
        };
        let thr = |f: &dyn Fn(&TransferMetrics) -> Option<u64>| {
            let v: Vec<f64> = ms.iter().filter_map(|m| f(m)).map(|v| v as f64).collect();
            match t_interval(&v) {
                None => format!("never (0 of {})", ms.len()),
                Some(e) => format!(
                    "{} ({} of {})",
                    estimate(Scale::Iterations, &e, false),
                    v.len(),
                    ms.len()
                ),
            }
        };
        let episodes = Experiment::episodes(
            per.values()
                .flat_map(|v| v.1 .0.iter().chain(v.2 .0.iter()))
                .map(|p| &p.1),
        );
        let _ = writeln!(
            md,
            "| {s} → {t} | {} | {episodes} | {} | {} | {} | {ratio} | {} / {} |",
            per.len(),
            est(&|m| Some(m.jumpstart), Scale::Rate),
            est(&|m| m.mean_gain, Scale::Rate),
            est(&|m| Some(m.asymptotic_gain), Scale::Rate),
            thr(&|m| m.transfer_to_threshold),
            thr(&|m| m.scratch_to_threshold)
        );
    }
}

/// The comparisons of a finding, one table row each.
fn parts_table(md: &mut String, f: &Finding, what: &str) {
    if f.parts.is_empty() {
        return;
    }
    let _ = writeln!(md, "\n**{}** — {}; {}.\n", f.name, f.test, f.rule);
    let _ = writeln!(
        md,
        "| {what} | seeds | episodes per evaluation | {} | {} | difference [95% t] | verdict |\n|---|---|---|---|---|---|---|",
        f.sides.0, f.sides.1
    );
    for c in f.parts.iter().chain(f.overall.iter()) {
        let side = |e: &Option<Estimate>| {
            e.as_ref()
                .map_or("–".into(), |e| estimate(f.scale, e, false))
        };
        let d = c
            .decision
            .estimate
            .as_ref()
            .map_or("–".into(), |e| estimate(f.scale, e, true));
        let label = if f.overall.as_ref().is_some_and(|o| std::ptr::eq(o, c)) {
            format!("**{}**", c.label)
        } else {
            c.label.clone()
        };
        let _ = writeln!(
            md,
            "| {label} | {} | {} | {} | {} | {d} | {} |",
            c.seeds(),
            c.episodes,
            side(&c.a),
            side(&c.b),
            c.decision.verdict.short()
        );
    }
    let notes: Vec<&String> = f.parts.iter().filter_map(|c| c.note.as_ref()).collect();
    for n in notes {
        let _ = writeln!(md, "\nNote: {n}.");
    }
}

/// The xfer column of the paper-vs-xfer table.
fn numbers(f: &Finding) -> String {
    // With several seeds, how many parts are supported on their own; with one, how many point the paper's way.
    let one_seed = f
        .parts
        .iter()
        .any(|c| matches!(c.decision.verdict, Verdict::OneSeed { .. }));
    let count = f
        .parts
        .iter()
        .filter(|c| {
            matches!(
                c.decision.verdict,
                Verdict::Supported | Verdict::OneSeed { agrees: true }
            )
        })
        .count();
    let alone = |n: usize| {
        if one_seed {
            format!("the paper's way on {count} of {n}")
        } else {
            format!("supported alone on {count} of {n}")
        }
    };
    match (&f.overall, f.parts.len()) {
        (_, 0) => "no data".into(),
        (Some(o), n) if f.rule.contains("pooled") => format!("{} ({})", comparison(f, o), alone(n)),
        (_, n) if n > 3 => format!(
            "{}; pooled: {}",
            alone(n),
            f.overall.as_ref().map_or("–".into(), |o| comparison(f, o))
        ),
        _ => f
            .parts
            .iter()
            .map(|c| format!("{}: {}", c.label, comparison(f, c)))
            .collect::<Vec<_>>()
            .join("; "),
    }
}

/// Seeds and episodes behind a finding's numbers.
fn behind(f: &Finding) -> String {
    let c = f.overall.as_ref().or(f.parts.first());
    c.map_or("–".into(), |c| {
        format!(
            "{}; {} episodes per evaluation",
            seeds_text(c.seeds()),
            c.episodes
        )
    })
}

/// For each undecided finding, the seeds its observed spread would need (docs/report.md).
fn seeds_needed(md: &mut String, findings: &[Finding]) {
    let open: Vec<&Finding> = findings.iter().filter(|f| f.undecided()).collect();
    if open.is_empty() {
        return;
    }
    md.push_str(
        "\n## Seeds the open findings would need\n\n\
         For each finding the data leave open: the number of seeds at which, if the mean difference and its per-seed spread were exactly as observed, \
         the same 95% t interval would lie above zero (the rule's comparison, combined as the verdict is). \
         **It is a planning aid for the next run, not a licence to stop when the interval first clears zero**: a run sized this way decides only about half the time, \
         and adding seeds until an interval clears zero makes the 95% rule lie. Plan on about twice as many for an 80% chance (docs/report.md). \
         No stopping rule reads these numbers; the verdicts above come from the data alone.\n\n\
         | finding | verdict | seeds now | seeds needed at the observed effect and spread |\n|---|---|---|---|\n",
    );
    for f in open {
        let now = f
            .overall
            .as_ref()
            .or(f.parts.first())
            .map_or(0, Comparison::seeds);
        let need = f.seeds_needed().map_or("–".into(), |n| n.to_string());
        let _ = writeln!(
            md,
            "| {} | {} | {now} | {need} |",
            f.name,
            f.verdict.short()
        );
    }
}

/// A point estimate with its bootstrap interval on a finding's scale.
fn interval(scale: Scale, i: &rliable::Interval) -> String {
    format!(
        "{} [{}, {}]",
        value(scale, i.point),
        value(scale, i.low),
        value(scale, i.high)
    )
}

/// Agarwal et al.'s estimators beside the primary rule, never deciding a verdict.
fn second_analysis(md: &mut String, findings: &[Finding]) {
    let rows: Vec<(&Finding, rliable::Robust)> = findings
        .iter()
        .filter_map(|f| Some((f, f.robust()?)))
        .collect();
    if rows.is_empty() {
        return;
    }
    md.push_str(
        "\n## Second analysis: Agarwal et al. (2021)\n\n\
         The estimators RL reviewers expect (\"Deep RL at the Edge of the Statistical Precipice\", as the `rliable` package computes them), shown beside the primary rule; \
         **the verdicts never come from them**. Each finding's tasks or pairs are the tasks, its seeds the runs. \
         IQM: the mean of the middle half of all run × task scores; P(a > b): per task the probability that a random run of side a beats one of side b (ties ½), averaged over the tasks; \
         95% stratified bootstrap intervals (runs resampled within each task; 20 000 resamples, fixed seed).\n\n\
         - *What the primary rule assumes:* the per-seed paired differences are independent and roughly normal; pairing by seed removes what both sides share.\n\
         - *What this one assumes:* runs are exchangeable within a task and the few runs per task stand for their distribution; P(a > b) ignores the pairing by seed, and with 3–5 runs a percentile bootstrap covers less than 95%.\n\n\
         | finding | runs per task | IQM of side a [95% CI] | IQM of side b [95% CI] | P(a > b), over tasks [95% CI] | P(a > b) per task, lowest–highest |\n|---|---|---|---|---|---|\n",
    );
    for (f, r) in rows {
        let runs = if r.runs.0 == r.runs.1 {
            r.runs.0.to_string()
        } else {
            format!("{}–{}", r.runs.0, r.runs.1)
        };
        let lo = r.per_task.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = r.per_task.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let p = &r.improvement;
        let _ = writeln!(
            md,
            "| {} | {runs} | {}: {} | {}: {} | {:.2} [{:.2}, {:.2}] | {lo:.2}–{hi:.2} ({} task{}) |",
            f.name,
            f.sides.0,
            interval(f.scale, &r.iqm_a),
            f.sides.1,
            interval(f.scale, &r.iqm_b),
            p.point,
            p.low,
            p.high,
            r.per_task.len(),
            if r.per_task.len() == 1 { "" } else { "s" }
        );
    }
}

/// Builds the report from `db` into `out`.
pub fn write(db: &Location, out: &Path) -> Result<Written, ReportError> {
    let store = Store::open_reader(db)?;
    let cells = cells::read(&store)?;
    let holds = |x: &Experiment| {
        !(x.direct.is_empty() && x.reverse.is_empty() && x.curves.is_empty() && x.cross.is_empty())
    };
    if !cells.iter().any(|c| holds(&c.experiment)) {
        return Err(ReportError::Empty(db.display_name()));
    }
    let mut missing = Vec::new();
    let blocks = if let [one] = cells.as_slice() {
        let x = &one.experiment;
        let mut d = Doc::default();
        head(&mut d, db, &x.seeds);
        d.extend(build(x, &findings::all(x), &mut missing));
        d.finish()
    } else {
        along_axes(db, &cells, &mut missing)
    };
    let md = doc::markdown(&blocks);
    let html = doc::html(&blocks);

    let write = |path: PathBuf, bytes: &[u8]| match std::fs::write(&path, bytes) {
        Ok(()) => Ok(path),
        Err(source) => Err(ReportError::Write { path, source }),
    };
    std::fs::create_dir_all(out).map_err(|source| ReportError::Write {
        path: out.to_owned(),
        source,
    })?;
    let mut figures_written = Vec::new();
    for (name, _, svg) in doc::figures(&blocks) {
        figures_written.push(write(out.join(format!("{name}.svg")), svg.as_bytes())?);
        let png = figures::png(svg).unwrap_or_default();
        if !png.is_empty() {
            figures_written.push(write(out.join(format!("{name}.png")), &png)?);
        }
    }
    let html = write(out.join("report.html"), html.as_bytes())?;
    let markdown = write(out.join("report.md"), md.as_bytes())?;
    Ok(Written {
        html,
        markdown,
        figures: figures_written,
        missing,
    })
}

/// Per task, as (mean, low, high) over seeds: single-task success, the mean
/// direct copy onto it, and the mean reverse transfer back to it (Fig. 4).
struct PerTask {
    single: Vec<Option<(f64, f64, f64)>>,
    copy: Vec<Option<(f64, f64, f64)>>,
    back: Vec<Option<(f64, f64, f64)>>,
}

impl PerTask {
    fn of(x: &Experiment) -> PerTask {
        let tasks = &x.tasks;
        let single: Vec<Option<(f64, f64, f64)>> = tasks
            .iter()
            .map(|t| {
                x.direct
                    .get(&(t.clone(), t.clone()))
                    .and_then(|m| rate_summary(&[m]))
            })
            .collect();
        let copy: Vec<Option<(f64, f64, f64)>> = tasks
            .iter()
            .map(|t| {
                rate_summary(
                    &tasks
                        .iter()
                        .filter(|u| *u != t)
                        .filter_map(|u| x.direct.get(&(u.clone(), t.clone())))
                        .collect::<Vec<_>>(),
                )
            })
            .collect();
        let back: Vec<Option<(f64, f64, f64)>> = tasks
            .iter()
            .map(|t| {
                rate_summary(
                    &tasks
                        .iter()
                        .filter_map(|u| x.reverse.get(&(t.clone(), u.clone())))
                        .collect::<Vec<_>>(),
                )
            })
            .collect();
        PerTask { single, copy, back }
    }
}

/// Fig. 2: the direct-copy matrix, means over seeds.
fn direct_copy_figure(x: &Experiment) -> Figure {
    let tasks = &x.tasks;
    let values: Vec<Vec<Option<f64>>> = tasks
        .iter()
        .map(|s| {
            tasks
                .iter()
                .map(|t| {
                    x.direct
                        .get(&(s.clone(), t.clone()))
                        .map(|m| m.values().map(|c| c.success()).sum::<f64>() / m.len() as f64)
                })
                .collect()
        })
        .collect();
    (
        "direct_copy".into(),
        "Direct copy".into(),
        figures::heatmap(
            "Direct copy: greedy success of the net trained on the row task",
            tasks,
            tasks,
            &values,
            "trained on (source)",
            "evaluated on (target)",
        ),
    )
}

/// Fig. 3: the fine-tuning curves per simulated target, means over seeds
/// with 95% t bands, as small multiples: one x axis for all, each source
/// task in its own colour in every panel.
fn finetune_figures(x: &Experiment) -> Vec<Figure> {
    let tasks = &x.tasks;
    let sim_pairs = x.transfer_pairs(true);
    let colour_of = |name: &str| tasks.iter().position(|t| t == name).unwrap_or(6);
    let panels: Vec<(&String, Vec<figures::Series>, Vec<usize>)> = tasks
        .iter()
        .filter_map(|target| {
            let mut series = Vec::new();
            let mut colours = Vec::new();
            for (s, _) in sim_pairs.iter().filter(|(_, t)| t == target) {
                if let Some(c) = x.training_curve(s, target) {
                    series.push(mean_series(format!("from {s}"), c));
                    colours.push(colour_of(s));
                }
            }
            if series.is_empty() {
                return None;
            }
            if let Some(sc) = x.training_curve(SCRATCH, target) {
                series.push(mean_series("scratch".into(), sc));
                colours.push(6);
            }
            Some((target, series, colours))
        })
        .collect();
    let axis = figures::XAxis::fitting(panels.iter().flat_map(|p| p.1.iter()));
    panels
        .iter()
        .map(|(target, series, colours)| {
            (
                format!("finetune_{target}"),
                format!("Fine-tuning on {target}"),
                figures::curves(
                    &format!("Fine-tuning on {target}: greedy success during training"),
                    series,
                    colours,
                    &[],
                    Some(axis),
                ),
            )
        })
        .collect()
}

/// Fig. 4: single-task, mean direct copy and mean reverse transfer per task.
fn transfer_bars_figure(x: &Experiment, per_task: &PerTask) -> Figure {
    (
        "transfer_bars".into(),
        "Direct copy and reverse transfer".into(),
        figures::bars(
            "Single-task, mean direct copy and mean reverse transfer",
            &x.tasks,
            &[
                ("single-task".into(), per_task.single.clone()),
                ("direct copy".into(), per_task.copy.clone()),
                ("reverse transfer".into(), per_task.back.clone()),
            ],
        ),
    )
}

/// A per-pair table, folded in the page under its finding's pooled number.
fn folded_parts(d: &mut Doc, f: &Finding, what: &str) {
    let mut md = String::new();
    parts_table(&mut md, f, what);
    let pooled = f
        .overall
        .as_ref()
        .and_then(|o| o.decision.estimate.as_ref())
        .map_or(String::new(), |e| {
            format!(": pooled {}", estimate(f.scale, e, true))
        });
    d.fold(
        format!(
            "**{}**{pooled} — {}; the table of all {} {what}s",
            f.name,
            f.verdict.short(),
            f.parts.len()
        ),
        md,
    );
}

/// The page's title and what it was read from.
fn head(d: &mut Doc, db: &Location, seeds: &std::collections::BTreeSet<Seed>) {
    d.push_str("# xfer report\n\n");
    let _ = writeln!(
        d,
        "Database: `{}`. Seeds: {} ({}).",
        db,
        seeds
            .iter()
            .map(i64::to_string)
            .collect::<Vec<_>>()
            .join(", "),
        seeds_text(seeds.len())
    );
}

/// A figure's file name for a finding: "along_fine_tuning_jumpstart".
fn along_name(finding: &str) -> String {
    let mut out = String::from("along_");
    for w in finding
        .split(|c: char| !c.is_ascii_alphanumeric())
        .filter(|w| !w.is_empty())
    {
        if !out.ends_with('_') {
            out.push('_');
        }
        out.push_str(&w.to_ascii_lowercase());
    }
    out
}

/// A database with setting axes: first how each finding moves along them
/// (one forest figure per finding with numbers at several combinations, and
/// its table), then each combination's whole report as a section of its own.
fn along_axes(db: &Location, cells: &[Cell], missing: &mut Vec<String>) -> Vec<Block> {
    let decided: Vec<Vec<Finding>> = cells.iter().map(|c| findings::all(&c.experiment)).collect();
    let seeds: std::collections::BTreeSet<Seed> = cells
        .iter()
        .flat_map(|c| c.experiment.seeds.iter().copied())
        .collect();
    let mut axes: BTreeMap<&String, Vec<&String>> = BTreeMap::new();
    for c in cells {
        for (a, v) in &c.values {
            let vs = axes.entry(a).or_default();
            if !vs.contains(&v) {
                vs.push(v);
            }
        }
    }
    let mut d = Doc::default();
    head(&mut d, db, &seeds);
    let _ = writeln!(
        d,
        "\nSetting axes: {}. The report has {} combinations of their values, each decided on its own: \
         a finding's seeds are paired within one combination, never across values. \
         A run without a value for an axis (a scratch run under a fine-tune's sweep) serves each of its values.",
        axes.iter()
            .map(|(a, vs)| format!("{a} ({})", vs.iter().map(|v| v.as_str()).collect::<Vec<_>>().join(", ")))
            .collect::<Vec<_>>()
            .join("; "),
        cells.len()
    );
    d.push_str("\n## Findings along the axes\n");
    let names: Vec<&'static str> = decided
        .first()
        .map_or(Vec::new(), |fs| fs.iter().map(|f| f.name).collect());
    let mut single = Vec::new();
    for (i, name) in names.iter().enumerate() {
        let at: Vec<(&Cell, &Finding)> = cells
            .iter()
            .zip(&decided)
            .map(|(c, fs)| (c, &fs[i]))
            .filter(|(_, f)| !glance::forest_rows(f, "").is_empty())
            .collect();
        match at.len() {
            0 => continue,
            1 => {
                single.push(format!("{name} ({})", at[0].0.label()));
                continue;
            }
            _ => {}
        }
        let rows: Vec<figures::ForestRow> = at
            .iter()
            .flat_map(|(c, f)| glance::forest_rows(f, &c.label()))
            .collect();
        d.figure((
            along_name(name),
            String::new(),
            figures::forest(
                &format!("{name}: paired difference at each combination, mean and 95% t interval; paper's side shaded"),
                &rows,
            ),
        ));
        let axis_names: Vec<&&String> = axes.keys().collect();
        let mut md = format!(
            "\n| {} | seeds | {} − {}: mean [95% t] | verdict |\n|{}---|---|---|\n",
            axis_names
                .iter()
                .map(|a| a.as_str())
                .collect::<Vec<_>>()
                .join(" | "),
            at[0].1.sides.0,
            at[0].1.sides.1,
            "---|".repeat(axis_names.len())
        );
        for (c, f) in &at {
            let n = f.overall.as_ref().map_or_else(
                || f.parts.iter().map(Comparison::seeds).max().unwrap_or(0),
                Comparison::seeds,
            );
            let _ = writeln!(
                md,
                "| {} | {n} | {} | {} |",
                axis_names
                    .iter()
                    .map(|a| c.values.get(**a).map_or("–", String::as_str))
                    .collect::<Vec<_>>()
                    .join(" | "),
                glance::differences(f).unwrap_or_else(|| "–".into()),
                f.verdict.short()
            );
        }
        d.fold(format!("**{name}** at each combination: the table"), md);
    }
    if !single.is_empty() {
        let _ = writeln!(
            d,
            "\nWith numbers at one combination only (in its section below): {}.",
            single.join(", ")
        );
    }
    for (c, fs) in cells.iter().zip(&decided) {
        let _ = writeln!(d, "\n## {}\n", c.label());
        let mut here = Vec::new();
        let blocks = build(&c.experiment, fs, &mut here);
        d.extend(doc::nested(blocks, &c.slug()));
        for m in here {
            if !missing.contains(&m) {
                missing.push(m);
            }
        }
    }
    d.finish()
}

/// The report as blocks: the findings at a glance first, then each
/// experiment's section with its figure before its numbers.
fn build(x: &Experiment, findings: &[Finding], missing: &mut Vec<String>) -> Vec<Block> {
    let per_task = &PerTask::of(x);
    let tasks = &x.tasks;
    let sim_pairs = x.transfer_pairs(true);
    let n = x.seeds.len();
    let mut d = Doc::default();
    let g = glance::of(findings);
    d.push_str("\n## Findings at a glance\n");
    if let Some(svg) = glance::forest(&g) {
        d.figure(("findings".into(), String::new(), svg));
    }
    if !g.sentences.is_empty() {
        d.block(Block::Verdicts(g.sentences.clone()));
    }
    if let Some(m) = &g.missing {
        let _ = writeln!(d, "\n{m}");
    }

    if n <= 1 {
        d.push_str("\nOne seed only: no finding can be tested, because one seed cannot tell the method from the seed. Each finding shows its point comparison; intervals in the per-task tables are the evaluation episodes' 95% Wilson intervals and say nothing about seed-to-seed spread. Run more seeds (`xfer run FILE --seeds 0,1,2`) to test them.\n");
    }
    d.push_str(
        "\nHow a finding is decided: for each seed, the paired difference between the two numbers the paper compares (same training seed, same evaluation episodes); \
         over the seeds, its mean and a 95% Student t interval (t with n−1 degrees of freedom: with 3 seeds the bootstrap has only 10 distinct resamples and covers far less than 95%). \
         **Supported** only when the interval lies on the paper's side of 0; **not supported** when it includes 0 or lies on the other side (contradicted); with one seed, not testable. \
         Rates are greedy success rates; intervals are cut to the possible range; every number states the seeds and evaluation episodes behind it.\n",
    );
    if x.shadowed > 0 {
        let _ = writeln!(d, "\n{} job(s) were left out because another job fills the same role and seed (several spec files or settings in one database); use one database per spec to compare them.", x.shadowed);
    }
    d.push_str("\n## Paper vs xfer\n");
    let mut table = String::from("\n| finding | the paper | xfer's test | xfer's numbers: mean over seeds [95% t] | seeds and episodes | verdict |\n|---|---|---|---|---|---|\n");
    let with_data: Vec<&Finding> = findings
        .iter()
        .filter(|f| f.verdict != Verdict::NoData)
        .collect();
    for f in &with_data {
        let paper = if f.quoted {
            format!("\"{}\"", f.paper)
        } else {
            f.paper.to_owned()
        };
        let _ = writeln!(
            table,
            "| {} | {paper} | {} | {} | {} | {} |",
            f.name,
            f.test,
            numbers(f),
            behind(f),
            f.verdict.label()
        );
    }
    if !with_data.is_empty() {
        d.fold(
            format!(
                "The {} finding(s) in full: the paper's words, xfer's test, its numbers, the seeds and episodes behind them",
                with_data.len()
            ),
            table,
        );
    }

    let mut text = String::new();
    seeds_needed(&mut text, findings);
    second_analysis(&mut text, findings);
    d.push_str(&text);

    let by_name = |name: &str| findings.iter().find(|f| f.name == name);
    if !x.direct.is_empty() {
        let _ = writeln!(
            d,
            "\n## Direct copy (Fig. 2)\n\nGreedy success of each source's scratch net on each target, mean over {} ({} episodes per evaluation):",
            seed_range_text(seed_range(x.direct.values())),
            Experiment::episodes(x.direct.values().flat_map(|m| m.values()))
        );
        d.figure(direct_copy_figure(x));
        let _ = writeln!(
            d,
            "\n| trained on \\ evaluated on | {} |\n|---|{}",
            tasks.join(" | "),
            "---|".repeat(tasks.len())
        );
        for s in tasks {
            let cells: Vec<String> = tasks
                .iter()
                .map(|t| {
                    x.direct
                        .get(&(s.clone(), t.clone()))
                        .map_or("–".into(), |m| {
                            pct(m.values().map(|c| c.success()).sum::<f64>() / m.len() as f64)
                        })
                })
                .collect();
            let _ = writeln!(d, "| {s} | {} |", cells.join(" | "));
        }
        if let Some(f) = by_name("Direct copy") {
            let mut md = String::new();
            parts_table(&mut md, f, "target");
            d.push_str(&md);
        }
    } else {
        missing.push("direct-copy evaluations (a stage evaluating scratch models)".to_owned());
    }
    if !sim_pairs.is_empty() {
        let _ = writeln!(d, "\n## Fine-tuning (Fig. 3): transfer metrics of the simulated pairs\n\nTaylor & Stone (2009), per ordered pair, on the curves' actual evaluation points (trapezoid areas): jumpstart (first evaluation), mean gain over the run (area difference / iterations), asymptotic gain (last evaluation), area ratio, and iterations to 90% (mean over the seeds reaching it, and how many did). Mean over seeds [95% t].");
        let figs = finetune_figures(x);
        if !figs.is_empty() {
            d.block(Block::Row(figs));
        }
        let mut md = String::from("\n");
        metrics_table(&mut md, x, &sim_pairs);
        d.fold(
            format!(
                "Transfer metrics of the {} simulated pair(s): the table",
                sim_pairs.len()
            ),
            md,
        );
        for name in [
            "Fine-tuning: jumpstart",
            "Fine-tuning: over the whole run",
            "Fine-tuning: asymptote",
        ] {
            if let Some(f) = by_name(name) {
                folded_parts(&mut d, f, "pair");
            }
        }
    } else {
        missing.push("fine-tuning learning curves between simulated tasks (train stages with init, and eval_every or eval_at)".to_owned());
    }
    if x.reverse.is_empty() {
        missing.push(
            "reverse-transfer evaluations (fine-tuned models evaluated on their source)".to_owned(),
        );
    }
    let with_data: Vec<usize> = (0..tasks.len())
        .filter(|&i| {
            per_task.single[i].is_some() || per_task.copy[i].is_some() || per_task.back[i].is_some()
        })
        .collect();
    if !with_data.is_empty() {
        let range = seed_range(x.direct.values().chain(x.reverse.values()));
        let interval = interval_text(range);
        let episodes = Experiment::episodes(
            x.direct
                .values()
                .chain(x.reverse.values())
                .flat_map(|m| m.values()),
        );
        let _ = writeln!(
            d,
            "\n## Reverse transfer (Fig. 4): per task\n\nMean over {} [{interval}]; {episodes} episodes per evaluation.",
            seed_range_text(range)
        );
        if !x.direct.is_empty() {
            d.figure(transfer_bars_figure(x, per_task));
        }
        d.push_str("\n| task | single-task | mean direct copy | mean reverse transfer |\n|---|---|---|---|\n");
        let show = |v: &Option<(f64, f64, f64)>| {
            v.map(|(m, lo, hi)| format!("{} [{}, {}]", pct(m), pct(lo), pct(hi)))
                .unwrap_or_else(|| "–".into())
        };
        for i in with_data {
            let _ = writeln!(
                d,
                "| {} | {} | {} | {} |",
                tasks[i],
                show(&per_task.single[i]),
                show(&per_task.copy[i]),
                show(&per_task.back[i])
            );
        }
        for name in [
            "Reverse transfer: knowledge retained",
            "Reverse transfer: some forgetting",
        ] {
            if let Some(f) = by_name(name) {
                let mut md = String::new();
                parts_table(&mut md, f, "task");
                d.push_str(&md);
            }
        }
    }
    match sim_to_real::build(x) {
        Some(real) => {
            d.append(real);
            let real_pairs = x.transfer_pairs(false);
            if !real_pairs.is_empty() {
                d.push_str("\n### Transfer metrics of the pairs with a recording\n\nKept apart from the simulated pairs above; same definitions.\n");
                let mut md = String::from("\n");
                metrics_table(&mut md, x, &real_pairs);
                d.fold(
                    format!(
                        "Transfer metrics of the {} pair(s) with a recording: the table",
                        real_pairs.len()
                    ),
                    md,
                );
            }
            for name in [
                "Sim-to-real",
                "Real-to-sim: fine-tuning",
                "Real-to-sim: direct application",
            ] {
                if let Some(f) = by_name(name) {
                    let mut md = String::new();
                    parts_table(&mut md, f, "networks");
                    d.push_str(&md);
                }
            }
        }
        None => missing.push("the real-data arm (train stages on a recording; see the real_* stages of experiments/full.yaml)".to_owned()),
    }
    if !missing.is_empty() {
        d.push_str("\n## Not in this database\n\n");
        for m in missing.iter() {
            let _ = writeln!(d, "- {m}");
        }
    }
    d.finish()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn group(seeds: &[Seed]) -> BTreeMap<Seed, Counts> {
        seeds.iter().map(|&s| (s, Counts::default())).collect()
    }

    /// A report made while a sweep runs: seed 0 has every comparison, seeds
    /// 1 and 2 only some. Tables say so instead of "mean over 3 seeds".
    #[test]
    fn tables_state_the_seeds_their_own_rows_have() {
        let (all, first) = (group(&[0, 1, 2]), group(&[0]));
        assert_eq!(seed_range([&all, &first]), (1, 3));
        assert_eq!(seed_range_text(seed_range([&all, &first])), "1–3 seeds");
        assert_eq!(seed_range_text(seed_range([&all, &all])), "3 seeds");
        assert_eq!(seed_range_text(seed_range([&first])), "1 seed");
        assert_eq!(interval_text(seed_range([&all])), "95% t over seeds");
        assert_eq!(
            interval_text(seed_range([&first])),
            "95% Wilson over the episodes"
        );
        assert!(interval_text(seed_range([&all, &first])).contains("else 95% Wilson"));
    }
}
