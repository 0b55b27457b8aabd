//! The report's first screen: the findings as one forest plot (each
//! finding's paired difference with its 95% t interval, on its own scale,
//! coloured by verdict), one plain sentence per finding, and one line for
//! the findings this database holds no data for.
use super::figures::{self, ForestRow, Tone, Unit};
use super::findings::{Combine, Comparison, Finding, Scale};
use super::verdict::Verdict;

/// A finding's claim in plain words, the subject of its sentence.
fn claim(name: &str) -> &'static str {
    match name {
        "Direct copy" => "A net copied to another intersection does worse than one trained there",
        "Fine-tuning: jumpstart" => "Fine-tuning gives a jumpstart",
        "Fine-tuning: over the whole run" => "Fine-tuning does better over the whole run",
        "Fine-tuning: asymptote" => "Fine-tuning ends higher in several pairs",
        "Reverse transfer: knowledge retained" => {
            "A fine-tuned net keeps knowledge of its first task (above direct copy)"
        }
        "Reverse transfer: some forgetting" => {
            "A fine-tuned net forgets some of its first task (below single-task)"
        }
        "Sim-to-real" => "Pretraining in simulation saves iterations on the recording",
        "Real-to-sim: fine-tuning" => "A net trained on a recording saves iterations in simulation",
        "Real-to-sim: direct application" => {
            "A net fine-tuned on a recording mostly times out in simulation (timeout rate above 50%)"
        }
        _ => "",
    }
}

pub fn tone(v: Verdict) -> Tone {
    match v {
        Verdict::Supported => Tone::Supported,
        Verdict::NotSupported {
            contradicted: false,
        } => Tone::NotSupported,
        Verdict::NotSupported { contradicted: true } => Tone::Contradicted,
        Verdict::OneSeed { .. } | Verdict::NoData => Tone::NotTestable,
    }
}

/// The verdict in a sentence's words.
fn verdict_words(v: Verdict) -> &'static str {
    match v {
        Verdict::Supported => "supported",
        Verdict::NotSupported {
            contradicted: false,
        } => "not supported (the interval includes zero)",
        Verdict::NotSupported { contradicted: true } => {
            "contradicted (the interval lies on the other side of zero)"
        }
        Verdict::OneSeed { agrees: true } => {
            "not testable with one seed (the point goes the paper's way)"
        }
        Verdict::OneSeed { agrees: false } => {
            "not testable with one seed (the point goes against the paper)"
        }
        Verdict::NoData => "no data",
    }
}

/// A difference on the forest plot's scale: points for rates.
fn on_axis(scale: Scale, v: f64) -> f64 {
    match scale {
        Scale::Rate => 100.0 * v,
        Scale::Iterations => v,
    }
}

/// "+41.0 points [+7.5, +74.5]" (intervals cut to the possible range, as the tables cut them).
fn difference(scale: Scale, c: &Comparison) -> Option<String> {
    let e = c.decision.estimate.as_ref()?;
    let clamp = |v: f64| match scale {
        Scale::Rate => v.clamp(-1.0, 1.0),
        Scale::Iterations => v,
    };
    let fmt = |v: f64| match scale {
        Scale::Rate => format!("{:+.1}", 100.0 * v),
        Scale::Iterations => format!("{v:+.0}"),
    };
    let unit = match scale {
        Scale::Rate => "points",
        Scale::Iterations => "iterations",
    };
    Some(match e.interval {
        Some((lo, hi)) => format!(
            "{} {unit} [{}, {}]",
            fmt(e.mean),
            fmt(clamp(lo)),
            fmt(clamp(hi))
        ),
        None => format!("{} {unit}", fmt(e.mean)),
    })
}

/// A finding's difference(s) as text: the pooled one, or each part's
/// ("right→left +3.0 points [−1.2, +7.2]; …"); `None` without a number.
pub fn differences(f: &Finding) -> Option<String> {
    let comps: Vec<&Comparison> = shown(f)
        .into_iter()
        .filter(|c| c.decision.estimate.is_some())
        .collect();
    let several = comps.len() > 1;
    let parts: Vec<String> = comps
        .iter()
        .filter_map(|c| {
            let d = difference(f.scale, c)?;
            Some(if several {
                format!("{} {d}", c.label)
            } else {
                d
            })
        })
        .collect();
    (!parts.is_empty()).then(|| parts.join("; "))
}

fn seeds(n: usize) -> String {
    format!("{n} seed{}", if n == 1 { "" } else { "s" })
}

/// The comparisons a finding's row and sentence show: the pooled one when
/// the verdict pools (or counts parts against a pooled summary), else each
/// part.
fn shown(f: &Finding) -> Vec<&Comparison> {
    match (f.combine, &f.overall) {
        (Combine::Pooled | Combine::AtLeast(_), Some(o)) => vec![o],
        _ => f.parts.iter().collect(),
    }
}

/// A finding's rows in a forest plot, labelled `title` (its name on the
/// first screen, a combination of axis values in a figure along the axes):
/// the pooled comparison, or each part where the verdict is made of them.
pub fn forest_rows(f: &Finding, title: &str) -> Vec<ForestRow> {
    let comps: Vec<&Comparison> = shown(f)
        .into_iter()
        .filter(|c| c.decision.estimate.is_some())
        .collect();
    if f.verdict == Verdict::NoData {
        return Vec::new();
    }
    let mut rows = Vec::new();
    let unit = match f.scale {
        Scale::Rate => Unit::Points,
        Scale::Iterations => Unit::Iterations,
    };
    let several = comps.len() > 1;
    for c in &comps {
        let e = c.decision.estimate.as_ref().expect("filtered");
        let label = if several {
            format!("{}: {} ({})", title, c.label, seeds(c.seeds()))
        } else {
            format!("{} ({})", title, seeds(c.seeds()))
        };
        rows.push(ForestRow {
            label,
            unit,
            mean: on_axis(f.scale, e.mean),
            interval: e
                .interval
                .map(|(lo, hi)| (on_axis(f.scale, lo), on_axis(f.scale, hi))),
            tone: if several {
                tone(c.decision.verdict)
            } else {
                tone(f.verdict)
            },
        });
    }
    rows
}

/// What the first screen shows.
pub struct Glance {
    pub rows: Vec<ForestRow>,
    pub sentences: Vec<(Tone, String)>,
    /// One line for the findings without data, if any.
    pub missing: Option<String>,
}

pub fn of(findings: &[Finding]) -> Glance {
    let mut rows = Vec::new();
    let mut sentences = Vec::new();
    let mut none: Vec<&Finding> = Vec::new();
    for f in findings {
        let comps: Vec<&Comparison> = shown(f)
            .into_iter()
            .filter(|c| c.decision.estimate.is_some())
            .collect();
        if f.verdict == Verdict::NoData || comps.is_empty() {
            none.push(f);
            continue;
        }
        rows.extend(forest_rows(f, f.name));
        let numbers = differences(f).unwrap_or_default();
        let n = comps.iter().map(|c| c.seeds()).max().unwrap_or(0);
        let alone = match f.combine {
            Combine::AtLeast(k) => {
                let ok = f
                    .parts
                    .iter()
                    .filter(|c| c.decision.verdict == Verdict::Supported)
                    .count();
                format!(
                    " pooled over {} pairs, {ok} of them supported alone (the rule needs {k})",
                    f.parts.len()
                )
            }
            _ => String::new(),
        };
        let what = match claim(f.name) {
            "" => f.name,
            c => c,
        };
        sentences.push((
            tone(f.verdict),
            format!(
                "{what}: {}{alone}, {}: **{}**.",
                numbers,
                seeds(n),
                verdict_words(f.verdict)
            ),
        ));
    }
    Glance {
        rows,
        sentences,
        missing: missing_line(findings, &none),
    }
}

/// "This database holds the Section 5 stages only; …", or the names.
fn missing_line(all: &[Finding], none: &[&Finding]) -> Option<String> {
    if none.is_empty() {
        return None;
    }
    let real = |f: &Finding| f.name.starts_with("Sim-to-real") || f.name.starts_with("Real-to-sim");
    let sim_missing = none.iter().filter(|f| !real(f)).count();
    let sim_all = all.iter().filter(|f| !real(f)).count();
    let real_missing = none.iter().filter(|f| real(f)).count();
    let real_all = all.iter().filter(|f| real(f)).count();
    let names = |pick: &dyn Fn(&Finding) -> bool| {
        none.iter()
            .filter(|f| pick(f))
            .map(|f| f.name)
            .collect::<Vec<_>>()
            .join(", ")
    };
    let mut parts = Vec::new();
    if sim_missing > 0 {
        parts.push(if sim_missing == sim_all && real_missing < real_all {
            format!("This database holds the Section 5 stages only; the {sim_all} simulated findings need `experiments/full.yaml`.")
        } else {
            format!("No data for {} (they need the simulated stages of `experiments/full.yaml`).", names(&|f| !real(f)))
        });
    }
    if real_missing > 0 {
        parts.push(if real_missing == real_all && sim_missing < sim_all {
            format!("This database holds no real-data stages; the {real_all} Section 5 findings need the real_* stages of `experiments/full.yaml` or the spec `xfer import interaction --spec` writes.")
        } else {
            format!("No data for {} (they need the real_* stages of `experiments/full.yaml` or the spec `xfer import interaction --spec` writes).", names(&|f| real(f)))
        });
    }
    Some(parts.join(" "))
}

/// The forest plot, or `None` when no finding has a number.
pub fn forest(g: &Glance) -> Option<String> {
    (!g.rows.is_empty()).then(|| {
        figures::forest(
            "The paper's findings: paired difference per seed, mean and 95% t interval; paper's side shaded",
            &g.rows,
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::report::experiment::Experiment;
    use crate::report::findings;

    #[test]
    fn findings_without_data_are_one_line_naming_what_would_give_them() {
        let all = findings::all(&Experiment::default());
        let real =
            |f: &&Finding| f.name.starts_with("Sim-to-real") || f.name.starts_with("Real-to-sim");
        let sim: Vec<&Finding> = all.iter().filter(|f| !real(f)).collect();
        assert_eq!(
            missing_line(&all, &sim).unwrap(),
            "This database holds the Section 5 stages only; the 6 simulated findings need `experiments/full.yaml`."
        );
        let reals: Vec<&Finding> = all.iter().filter(real).collect();
        assert!(missing_line(&all, &reals)
            .unwrap()
            .starts_with("This database holds no real-data stages; the 3 Section 5 findings"));
        assert_eq!(missing_line(&all, &[]), None);
        // A database without data has no rows and no sentences, only the line.
        let g = of(&all);
        assert!(g.rows.is_empty() && g.sentences.is_empty() && g.missing.is_some());
        assert!(forest(&g).is_none());
    }
}
