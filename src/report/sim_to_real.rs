//! The sim-to-real part of the report (the paper's Fig. 5): for each
//! recording trained on, the learning curves of the sim-pretrained and the
//! scratch network on every recording they were evaluated on, the
//! iterations each needs to reach 90% on the training recording, and the
//! plateau on the others — all from the `sim_to_real_curves` view.
use std::collections::BTreeMap;
use std::fmt::Write;

use super::figures;
use super::metrics::{bootstrap_mean, to_threshold};
use super::page::Finding;
use super::stats::wilson;
use crate::store::{Store, StoreError, Table};

/// Success rate counted as "reached", as in the paper.
pub const THRESHOLD: f64 = 0.9;
/// Evaluation points averaged for a plateau.
pub const PLATEAU_POINTS: usize = 3;

/// What the report shows for the recordings.
pub struct SimToReal {
    /// (file name, title, svg) per training recording.
    pub figures: Vec<(String, String, String)>,
    pub markdown: String,
    pub finding: Finding,
}

fn col(t: &Table, name: &str) -> usize {
    t.columns.iter().position(|c| c == name).unwrap_or(usize::MAX)
}

fn get(t: &Table, row: usize, c: usize) -> String {
    t.rows[row].get(c).cloned().flatten().unwrap_or_default()
}

/// One curve: (source, train task, eval task).
type Key = (String, String, String);
/// Mean iterations to 90% over the seeds that got there, and "k of n seeds".
type ToNinety = (Option<f64>, String);
/// A curve's points per seed: (iteration, success rate, episodes, successes).
type BySeed = BTreeMap<String, Vec<(u64, f64, u64, u64)>>;

/// The other recordings a training recording's runs were evaluated on.
fn tests_of(curves: &BTreeMap<Key, BySeed>, train: &str) -> String {
    let mut v: Vec<&str> = curves.keys().filter(|k| k.1 == train && k.2 != train).map(|k| k.2.as_str()).collect();
    v.dedup();
    v.join(", ")
}

/// Builds the section, or `None` when no run trained on a recording.
pub fn build(store: &Store) -> Result<Option<SimToReal>, StoreError> {
    let t = store.query(
        "SELECT c.source, c.train_task, c.eval_task, c.seed, c.iteration, c.success_rate, c.episodes, c.successes
         FROM curves c WHERE c.recorded = 1 ORDER BY c.train_task, c.source, c.eval_task, c.seed, c.iteration",
    )?;
    if t.rows.is_empty() {
        return Ok(None);
    }
    let recs = store.query("SELECT name, synthetic, source, tracks, rows, duration_s FROM recordings ORDER BY name")?;
    let (cs, ctr, cev, cseed, cit, crate_, cep, csucc) =
        (col(&t, "source"), col(&t, "train_task"), col(&t, "eval_task"), col(&t, "seed"), col(&t, "iteration"), col(&t, "success_rate"), col(&t, "episodes"), col(&t, "successes"));
    let mut curves: BTreeMap<Key, BySeed> = BTreeMap::new();
    for r in 0..t.rows.len() {
        let key = (get(&t, r, cs), get(&t, r, ctr), get(&t, r, cev));
        let p = (
            get(&t, r, cit).parse().unwrap_or(0),
            get(&t, r, crate_).parse().unwrap_or(f64::NAN),
            get(&t, r, cep).parse().unwrap_or(0),
            get(&t, r, csucc).parse().unwrap_or(0),
        );
        curves.entry(key).or_default().entry(get(&t, r, cseed)).or_default().push(p);
    }
    let mut md = String::from("\n## Sim-to-real (the paper's Fig. 5)\n\n");
    let synthetic: Vec<String> = (0..recs.rows.len()).filter(|&r| get(&recs, r, col(&recs, "synthetic")) == "1").map(|r| get(&recs, r, 0)).collect();
    for r in 0..recs.rows.len() {
        let _ = writeln!(
            md,
            "- recording `{}`: {} tracks, {} rows, {:.0} s{}",
            get(&recs, r, 0),
            get(&recs, r, col(&recs, "tracks")),
            get(&recs, r, col(&recs, "rows")),
            get(&recs, r, col(&recs, "duration_s")).parse::<f64>().unwrap_or(f64::NAN),
            if get(&recs, r, col(&recs, "synthetic")) == "1" { " — **synthetic** (made by `xfer record` from SUMO)" } else { "" }
        );
    }
    if !synthetic.is_empty() {
        let _ = writeln!(md, "\nThe recordings {} are synthetic, not real-world data: these numbers check the pipeline, they do not reproduce the paper's real-world result.", synthetic.join(", "));
    }
    md.push_str("\n| trained on | network | evaluated on | iterations to 90%: mean over the seeds reaching it [95% bootstrap] | plateau: last 3 evaluations [95% Wilson] |\n|---|---|---|---|---|\n");

    let mut figs = Vec::new();
    let mut speedups: Vec<(String, ToNinety, ToNinety)> = Vec::new();
    let trains: Vec<String> = {
        let mut v: Vec<String> = curves.keys().map(|k| k.1.clone()).collect();
        v.dedup();
        v
    };
    for train in &trains {
        let mut series = Vec::new();
        // Per network, on the train recording.
        let mut to90: BTreeMap<String, ToNinety> = BTreeMap::new();
        for ((source, tr, eval), seeds) in curves.iter().filter(|(k, _)| &k.1 == train) {
            // Mean curve over seeds.
            let mut by_it: BTreeMap<u64, Vec<f64>> = BTreeMap::new();
            for pts in seeds.values() {
                for p in pts {
                    by_it.entry(p.0).or_default().push(p.1);
                }
            }
            let mean: Vec<(u64, f64)> = by_it.iter().map(|(i, v)| (*i, v.iter().sum::<f64>() / v.len() as f64)).collect();
            let network = if source == "scratch" { "scratch".to_owned() } else { format!("pretrained on {source}") };
            let role = if eval == tr { "train" } else { "test" };
            let short = if source == "scratch" { "scratch".to_owned() } else { format!("from {source}") };
            series.push((format!("{short}, {role}"), mean));
            let reached: Vec<u64> = seeds.values().filter_map(|pts| to_threshold(&pts.iter().map(|p| (p.0, p.1)).collect::<Vec<_>>(), THRESHOLD)).collect();
            let iters = (!reached.is_empty()).then(|| reached.iter().sum::<u64>() as f64 / reached.len() as f64);
            if eval == tr {
                to90.insert(source.clone(), (iters, format!("{} of {} seeds", reached.len(), seeds.len())));
            }
            let (mut k, mut n) = (0, 0);
            for pts in seeds.values() {
                for p in pts.iter().rev().take(PLATEAU_POINTS) {
                    k += p.3;
                    n += p.2;
                }
            }
            let w = wilson(k, n);
            let _ = writeln!(
                md,
                "| {tr} | {network} | {eval} ({role}) | {} | {:.1}% [{:.1}, {:.1}] |",
                match iters {
                    // With several seeds reaching it: a 95% bootstrap interval over those seeds.
                    Some(v) if reached.len() > 1 => {
                        let r: Vec<f64> = reached.iter().map(|&x| x as f64).collect();
                        let (_, lo, hi) = bootstrap_mean(&r, 2000, 5).unwrap_or((v, v, v));
                        format!("{v:.0} [{lo:.0}, {hi:.0}] ({} of {})", reached.len(), seeds.len())
                    }
                    Some(v) => format!("{v:.0} ({} of {})", reached.len(), seeds.len()),
                    None => format!("never (0 of {})", seeds.len()),
                },
                100.0 * w.estimate,
                100.0 * w.low,
                100.0 * w.high
            );
        }
        let scratch = to90.get("scratch").cloned().unwrap_or((None, "no scratch run".into()));
        for (source, v) in &to90 {
            if source != "scratch" {
                speedups.push((format!("{source} → {train}"), v.clone(), scratch.clone()));
            }
        }
        figs.push((
            format!("sim_to_real_{train}"),
            format!("Sim-to-real on {train}"),
            figures::curves(&format!("Sim-to-real on {train} (test: {})", tests_of(&curves, train)), &series),
        ));
    }
    // The paper: pretraining roughly halves the iterations to 90% on the train recording.
    let checks: Vec<(bool, String)> = speedups
        .iter()
        .map(|(pair, (ft, fn_), (sc, sn))| match (ft, sc) {
            (Some(f), Some(s)) => (*f < *s, format!("{pair}: {f:.0} ({fn_}) vs {s:.0} ({sn}) iterations from scratch ({:.2}×)", f / s)),
            (Some(f), None) => (true, format!("{pair}: {f:.0} iterations ({fn_}); scratch never reached 90% ({sn})")),
            (None, Some(s)) => (false, format!("{pair}: never reached 90% ({fn_}); scratch took {s:.0} ({sn})")),
            (None, None) => (false, format!("{pair}: neither reached 90%")),
        })
        .collect();
    let finding = Finding {
        claim: "Pretraining in simulation cuts the iterations to 90% success on the training recording (the paper: roughly halves).",
        supported: (!checks.is_empty()).then(|| checks.iter().all(|c| c.0)),
        evidence: checks.iter().map(|c| c.1.clone()).collect::<Vec<_>>().join("; ")
            + if synthetic.is_empty() { "" } else { " (on synthetic recordings)" },
    };
    Ok(Some(SimToReal { figures: figs, markdown: md, finding }))
}
