//! `xfer report`: reads the store (read-only), computes the paper's
//! comparisons with their uncertainty, checks the paper's findings against
//! them, and writes a self-contained HTML page, a Markdown summary and the
//! figures as SVG and PNG.
use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write;
use std::path::{Path, PathBuf};

use super::figures;
use super::sim_to_real;
use super::metrics::{bootstrap_mean, transfer_metrics};
use super::stats::wilson;
use crate::sim::SumoTask;
use crate::store::{Location, Store, StoreError, Table};

/// Report errors.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    #[error(transparent)]
    Store(#[from] StoreError),
    #[error("the database {0} holds no results yet: no evaluations and no learning curves\n  (hint: run `xfer run experiments/full.yaml` (or smoke.yaml) first)")]
    Empty(String),
    #[error("cannot write {path}: {source}")]
    Write { path: PathBuf, source: std::io::Error },
}

fn num(t: &Table, row: usize, col: &str) -> Option<f64> {
    let i = t.columns.iter().position(|c| c == col)?;
    t.rows[row][i].as_deref()?.parse().ok()
}

fn text(t: &Table, row: usize, col: &str) -> String {
    t.columns.iter().position(|c| c == col).and_then(|i| t.rows[row][i].clone()).unwrap_or_default()
}

fn order(names: impl IntoIterator<Item = String>) -> Vec<String> {
    let set: BTreeSet<String> = names.into_iter().collect();
    let mut v: Vec<String> = SumoTask::ALL.iter().map(|t| t.name().to_owned()).filter(|n| set.contains(n)).collect();
    v.extend(set.into_iter().filter(|n| n.parse::<SumoTask>().is_err()));
    v
}

fn pct(v: f64) -> String {
    format!("{:.1}%", 100.0 * v)
}

/// One finding of the paper and whether the data support it.
pub struct Finding {
    pub claim: &'static str,
    pub supported: Option<bool>,
    pub evidence: String,
}

/// What was written.
pub struct Written {
    pub html: PathBuf,
    pub markdown: PathBuf,
    pub figures: Vec<PathBuf>,
    pub missing: Vec<String>,
}

/// Builds the report from `db` into `out`.
pub fn write(db: &Location, out: &Path) -> Result<Written, ReportError> {
    let store = Store::open_reader(db)?;
    let direct = store.query("SELECT source, target, seed, success_rate, success_low, success_high, episodes FROM direct_copy ORDER BY source, target, seed")?;
    let reverse = store.query("SELECT source, target, seed, success_rate, success_low, success_high FROM reverse_transfer ORDER BY source, target, seed")?;
    let curves = store.query("SELECT source, target, seed, iteration, success_rate FROM finetune_curves ORDER BY source, target, seed, iteration")?;
    if direct.rows.is_empty() && reverse.rows.is_empty() && curves.rows.is_empty() {
        return Err(ReportError::Empty(db.display_name()));
    }
    std::fs::create_dir_all(out).map_err(|source| ReportError::Write { path: out.to_owned(), source })?;
    let seeds: BTreeSet<String> = (0..direct.rows.len()).map(|r| text(&direct, r, "seed")).chain((0..curves.rows.len()).map(|r| text(&curves, r, "seed"))).collect();
    let one_seed = seeds.len() <= 1;

    // Direct copy: mean over seeds per (source, target); with one seed, its Wilson interval.
    let mut dc: BTreeMap<(String, String), Vec<(f64, f64, f64)>> = BTreeMap::new();
    // (successes, episodes) per (source, target), for pooled intervals.
    let mut dc_counts: BTreeMap<(String, String), (u64, u64)> = BTreeMap::new();
    for r in 0..direct.rows.len() {
        let key = (text(&direct, r, "source"), text(&direct, r, "target"));
        let rate = num(&direct, r, "success_rate").unwrap_or(f64::NAN);
        let episodes = num(&direct, r, "episodes").unwrap_or(0.0) as u64;
        let c = dc_counts.entry(key.clone()).or_default();
        c.0 += (rate * episodes as f64).round() as u64;
        c.1 += episodes;
        dc.entry(key).or_default().push((rate, num(&direct, r, "success_low").unwrap_or(f64::NAN), num(&direct, r, "success_high").unwrap_or(f64::NAN)));
    }
    let summarise = |v: &[(f64, f64, f64)]| -> (f64, f64, f64) {
        if v.len() == 1 {
            v[0]
        } else {
            let rates: Vec<f64> = v.iter().map(|x| x.0).collect();
            bootstrap_mean(&rates, 2000, 1).unwrap_or((f64::NAN, f64::NAN, f64::NAN))
        }
    };
    // Tasks with learning curves (fine-tuning figures) and tasks of the direct-copy matrix: a
    // recording trained on without direct-copy evaluations has no row or column there.
    let tasks = order(dc.keys().flat_map(|(s, t)| [s.clone(), t.clone()]).chain((0..curves.rows.len()).map(|r| text(&curves, r, "target"))));
    let dc_tasks = order(dc.keys().flat_map(|(s, t)| [s.clone(), t.clone()]));
    let mut missing = Vec::new();
    let mut figures_written = Vec::new();
    let mut svgs: Vec<(String, String, String)> = Vec::new(); // (name, title, svg)

    if !dc.is_empty() {
        let values: Vec<Vec<Option<f64>>> = dc_tasks.iter().map(|s| dc_tasks.iter().map(|t| dc.get(&(s.clone(), t.clone())).map(|v| summarise(v).0)).collect()).collect();
        svgs.push(("direct_copy".into(), "Direct copy".into(), figures::heatmap("Direct copy: greedy success of the net trained on the row task", &dc_tasks, &dc_tasks, &values, "trained on (source)", "evaluated on (target)")));
    } else {
        missing.push("direct-copy evaluations (a stage evaluating scratch models)".to_owned());
    }

    // Fine-tuning curves per target, means over seeds.
    let mut by: BTreeMap<(String, String), BTreeMap<u64, Vec<f64>>> = BTreeMap::new();
    let mut per_seed: BTreeMap<(String, String, String), Vec<(u64, f64)>> = BTreeMap::new();
    for r in 0..curves.rows.len() {
        let (s, t, seed) = (text(&curves, r, "source"), text(&curves, r, "target"), text(&curves, r, "seed"));
        let it = num(&curves, r, "iteration").unwrap_or(0.0) as u64;
        let v = num(&curves, r, "success_rate").unwrap_or(f64::NAN);
        by.entry((s.clone(), t.clone())).or_default().entry(it).or_default().push(v);
        per_seed.entry((s, t, seed)).or_default().push((it, v));
    }
    let mut any_finetune = false;
    for target in &tasks {
        let mut series: Vec<(String, Vec<(u64, f64)>)> = by
            .iter()
            .filter(|((s, t), _)| t == target && s != "scratch")
            .map(|((s, _), pts)| (format!("from {s}"), pts.iter().map(|(i, v)| (*i, v.iter().sum::<f64>() / v.len() as f64)).collect()))
            .collect();
        if series.is_empty() {
            continue;
        }
        any_finetune = true;
        if let Some(pts) = by.get(&("scratch".to_owned(), target.clone())) {
            series.push(("scratch".into(), pts.iter().map(|(i, v)| (*i, v.iter().sum::<f64>() / v.len() as f64)).collect()));
        }
        svgs.push((format!("finetune_{target}"), format!("Fine-tuning on {target}"), figures::curves(&format!("Fine-tuning on {target}: greedy success during training"), &series)));
    }
    if !any_finetune {
        missing.push("fine-tuning learning curves (train stages with init and eval_every > 0)".to_owned());
    }

    // Fig. 4: single-task, mean direct copy, mean reverse transfer, per task.
    let rv_counts = store.query(
        "SELECT src.task AS source, SUM(er.successes) AS successes, SUM(er.episodes) AS episodes
         FROM evaluation_results er JOIN jobs src ON src.id = er.model_init_job
         WHERE er.eval_task = src.task GROUP BY src.task",
    )?;
    let mut rv: BTreeMap<String, (u64, u64)> = BTreeMap::new();
    for r in 0..rv_counts.rows.len() {
        rv.insert(text(&rv_counts, r, "source"), (num(&rv_counts, r, "successes").unwrap_or(0.0) as u64, num(&rv_counts, r, "episodes").unwrap_or(0.0) as u64));
    }
    // Means over several models pool their episodes: a Wilson interval on the pooled counts.
    let pooled = |(k, n): (u64, u64)| (n > 0).then(|| {
        let w = wilson(k, n);
        (w.estimate, w.low, w.high)
    });
    // From here on, `tasks` are the tasks of the transfer matrix.
    let tasks = order(dc_tasks.iter().cloned().chain(rv.keys().cloned()));
    let single: Vec<Option<(f64, f64, f64)>> = tasks.iter().map(|t| dc.get(&(t.clone(), t.clone())).map(|v| summarise(v))).collect();
    let copy: Vec<Option<(f64, f64, f64)>> = tasks
        .iter()
        .map(|t| {
            let counts = dc_counts.iter().filter(|((s, tt), _)| tt == t && s != t).fold((0, 0), |a, (_, c)| (a.0 + c.0, a.1 + c.1));
            pooled(counts)
        })
        .collect();
    let back: Vec<Option<(f64, f64, f64)>> = tasks.iter().map(|t| rv.get(t).and_then(|c| pooled(*c))).collect();
    if rv.is_empty() {
        missing.push("reverse-transfer evaluations (fine-tuned models evaluated on their source)".to_owned());
    }
    if !dc.is_empty() {
        svgs.push((
            "transfer_bars".into(),
            "Direct copy and reverse transfer".into(),
            figures::bars("Single-task, mean direct copy and mean reverse transfer", &tasks, &[("single-task".into(), single.clone()), ("direct copy".into(), copy.clone()), ("reverse transfer".into(), back.clone())]),
        ));
    }

    // Transfer metrics per pair: per-seed metrics, bootstrap over seeds.
    let mut metrics: BTreeMap<(String, String), Vec<super::metrics::TransferMetrics>> = BTreeMap::new();
    for ((s, t, seed), pts) in &per_seed {
        if s == "scratch" {
            continue;
        }
        if let Some(sc) = per_seed.get(&("scratch".to_owned(), t.clone(), seed.clone())) {
            if let Some(m) = transfer_metrics(pts, sc, 0.9, 1) {
                metrics.entry((s.clone(), t.clone())).or_default().push(m);
            }
        }
    }

    // Findings.
    let mut findings = Vec::new();
    let below: Vec<(String, bool, String)> = tasks
        .iter()
        .enumerate()
        .filter_map(|(i, t)| Some((t.clone(), copy[i]?.0 < single[i]?.0, format!("{t}: copy {} vs single {}", pct(copy[i]?.0), pct(single[i]?.0)))))
        .collect();
    findings.push(Finding {
        claim: "Direct copy falls below single-task training on each target.",
        supported: (!below.is_empty()).then(|| below.iter().all(|b| b.1)),
        evidence: below.iter().map(|b| b.2.clone()).collect::<Vec<_>>().join("; "),
    });
    let jumps: Vec<f64> = metrics.values().flat_map(|v| v.iter().map(|m| m.jumpstart)).collect();
    let gains = metrics.values().filter(|v| v.iter().map(|m| m.asymptotic_gain).sum::<f64>() / v.len() as f64 > 0.0).count();
    findings.push(Finding {
        claim: "Fine-tuning gives a jumpstart, and in several pairs an asymptotic gain.",
        supported: (!jumps.is_empty()).then(|| jumps.iter().filter(|j| **j > 0.0).count() * 2 > jumps.len() && gains >= 2),
        evidence: format!(
            "{} of {} pair-seeds start above scratch (mean jumpstart {:+.1} points); {} of {} pairs end above scratch",
            jumps.iter().filter(|j| **j > 0.0).count(),
            jumps.len(),
            100.0 * jumps.iter().sum::<f64>() / jumps.len().max(1) as f64,
            gains,
            metrics.len()
        ),
    });
    let between: Vec<(bool, String)> = tasks
        .iter()
        .enumerate()
        .filter_map(|(i, t)| {
            let (r, c, s) = (back[i]?.0, copy[i]?.0, single[i]?.0);
            Some((c <= r && r <= s, format!("{t}: copy {} ≤ reverse {} ≤ single {}", pct(c), pct(r), pct(s))))
        })
        .collect();
    findings.push(Finding {
        claim: "Reverse transfer lands between direct copy and single-task training.",
        supported: (!between.is_empty()).then(|| between.iter().all(|b| b.0)),
        evidence: between.iter().map(|b| b.1.clone()).collect::<Vec<_>>().join("; "),
    });

    let s2r = sim_to_real::build(&store)?;
    match &s2r {
        Some(x) => svgs.extend(x.figures.iter().cloned()),
        None => missing.push("sim-to-real curves (train stages on a recording; see experiments/real.yaml)".to_owned()),
    }
    let s2r_md = s2r.as_ref().map(|x| x.markdown.clone()).unwrap_or_default();
    findings.extend(s2r.map(|x| x.finding));

    // Markdown summary.
    let mut md = String::from("# xfer report\n\n");
    let _ = writeln!(md, "Database: `{}`. Seeds: {}.", db, seeds.iter().cloned().collect::<Vec<_>>().join(", "));
    if one_seed {
        md.push_str("\nOne seed only: intervals are the evaluation episodes' 95% Wilson intervals and say nothing about seed-to-seed spread.\n");
    } else {
        md.push_str("\nSeveral seeds: means over seeds with 95% bootstrap intervals over seeds.\n");
    }
    md.push_str("\n## Findings of the paper, checked\n\n");
    for f in &findings {
        let verdict = match f.supported {
            Some(true) => "supported",
            Some(false) => "**not supported**",
            None => "not testable (data missing)",
        };
        let _ = writeln!(md, "- {} — {verdict}. {}", f.claim, f.evidence);
    }
    let show = |v: &Option<(f64, f64, f64)>| v.map(|(m, lo, hi)| format!("{} [{}, {}]", pct(m), pct(lo), pct(hi))).unwrap_or_else(|| "–".into());
    let with_data: Vec<usize> = (0..tasks.len()).filter(|&i| single[i].is_some() || copy[i].is_some() || back[i].is_some()).collect();
    if !with_data.is_empty() {
        md.push_str("\n## Per task\n\n| task | single-task | mean direct copy | mean reverse transfer |\n|---|---|---|---|\n");
        for i in with_data {
            let _ = writeln!(md, "| {} | {} | {} | {} |", tasks[i], show(&single[i]), show(&copy[i]), show(&back[i]));
        }
    }
    md.push_str("\n## Transfer metrics (Taylor & Stone 2009)\n\n| source → target | seeds | jumpstart | asymptotic gain | area ratio | iterations to 90%: fine-tuned / scratch |\n|---|---|---|---|---|---|\n");
    for ((s, t), ms) in &metrics {
        let b = |f: &dyn Fn(&super::metrics::TransferMetrics) -> Option<f64>, scale: f64, digits: usize| {
            let v: Vec<f64> = ms.iter().filter_map(f).collect();
            bootstrap_mean(&v, 2000, 3)
                .map(|(m, lo, hi)| format!("{:+.digits$} [{:+.digits$}, {:+.digits$}]", scale * m, scale * lo, scale * hi))
                .unwrap_or_else(|| "–".into())
        };
        // Iterations to 90%: the mean over the seeds that got there, and how many did.
        let thr = |f: &dyn Fn(&super::metrics::TransferMetrics) -> Option<u64>| {
            let v: Vec<u64> = ms.iter().filter_map(f).collect();
            if v.is_empty() {
                "never".to_owned()
            } else {
                format!("{:.0} ({} of {})", v.iter().sum::<u64>() as f64 / v.len() as f64, v.len(), ms.len())
            }
        };
        let _ = writeln!(
            md,
            "| {s} → {t} | {} | {} pts | {} pts | {} | {} / {} |",
            ms.len(),
            b(&|m| Some(m.jumpstart), 100.0, 1),
            b(&|m| Some(m.asymptotic_gain), 100.0, 1),
            b(&|m| m.area_ratio, 1.0, 3),
            thr(&|m| m.transfer_to_threshold),
            thr(&|m| m.scratch_to_threshold)
        );
    }
    md.push_str(&s2r_md);
    if !missing.is_empty() {
        md.push_str("\n## Not in this database\n\n");
        for m in &missing {
            let _ = writeln!(md, "- {m}");
        }
    }

    // Figures and the page.
    let mut html = String::from("<!doctype html>\n<html><head><meta charset=\"utf-8\"><title>xfer report</title><style>body{font-family:sans-serif;max-width:980px;margin:2em auto}table{border-collapse:collapse}td,th{border:1px solid #ccc;padding:3px 8px}figure{margin:1.5em 0}</style></head><body>\n");
    for (name, title, svg) in &svgs {
        for (ext, bytes) in [("svg", svg.as_bytes().to_vec()), ("png", figures::png(svg).unwrap_or_default())] {
            if bytes.is_empty() {
                continue;
            }
            let path = out.join(format!("{name}.{ext}"));
            std::fs::write(&path, bytes).map_err(|source| ReportError::Write { path: path.clone(), source })?;
            figures_written.push(path);
        }
        let _ = writeln!(html, "<figure id=\"{name}\"><figcaption><b>{title}</b></figcaption>\n{svg}</figure>");
    }
    let md_html = markdown_to_html(&md);
    html = html.replacen("<body>\n", &format!("<body>\n{md_html}\n"), 1);
    html.push_str("</body></html>\n");
    let html_path = out.join("report.html");
    let md_path = out.join("report.md");
    std::fs::write(&html_path, html).map_err(|source| ReportError::Write { path: html_path.clone(), source })?;
    std::fs::write(&md_path, &md).map_err(|source| ReportError::Write { path: md_path.clone(), source })?;
    Ok(Written { html: html_path, markdown: md_path, figures: figures_written, missing })
}

/// Enough Markdown for the summary: headings, bullets, tables, paragraphs.
fn markdown_to_html(md: &str) -> String {
    let esc = |s: &str| s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;");
    let inline = |s: &str| {
        let mut out = String::new();
        let mut bold = false;
        for (i, part) in esc(s).split("**").enumerate() {
            if i > 0 {
                out.push_str(if bold { "</b>" } else { "<b>" });
                bold = !bold;
            }
            out.push_str(part);
        }
        out
    };
    let mut html = String::new();
    let mut in_list = false;
    let mut in_table = false;
    for line in md.lines() {
        if in_list && !line.starts_with("- ") {
            html.push_str("</ul>\n");
            in_list = false;
        }
        if in_table && !line.starts_with('|') {
            html.push_str("</table>\n");
            in_table = false;
        }
        if let Some(h) = line.strip_prefix("## ") {
            let _ = writeln!(html, "<h2>{}</h2>", inline(h));
        } else if let Some(h) = line.strip_prefix("# ") {
            let _ = writeln!(html, "<h1>{}</h1>", inline(h));
        } else if let Some(item) = line.strip_prefix("- ") {
            if !in_list {
                html.push_str("<ul>\n");
                in_list = true;
            }
            let _ = writeln!(html, "<li>{}</li>", inline(item));
        } else if line.starts_with('|') {
            if line.contains("---") {
                continue;
            }
            let cells: Vec<&str> = line.trim_matches('|').split('|').map(str::trim).collect();
            let tag = if in_table { "td" } else { "th" };
            if !in_table {
                html.push_str("<table>\n");
                in_table = true;
            }
            let _ = writeln!(html, "<tr>{}</tr>", cells.iter().map(|c| format!("<{tag}>{}</{tag}>", inline(c))).collect::<String>());
        } else if !line.trim().is_empty() {
            let _ = writeln!(html, "<p>{}</p>", inline(line));
        }
    }
    if in_list {
        html.push_str("</ul>\n");
    }
    if in_table {
        html.push_str("</table>\n");
    }
    html
}
