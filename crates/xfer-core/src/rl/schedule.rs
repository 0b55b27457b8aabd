//! Where a learning curve is evaluated. Either every `eval_every`
//! iterations from 0 (`DqnConfig::eval_every`), or at the iterations the user
//! chooses, `eval_at`: a list of iterations, log-spaced spans, or both, e.g.
//!
//! ```yaml
//! eval_at: [0, 100, 200, 300, 500, 700, 1000, 1500, 2000, 3000, 5000, 10000, 25000]
//! eval_at: [0, { from: 100, to: 25000, per_decade: 4 }]   # 0, 100, 180, 320, 560, 1000, 1800, …, 25000
//! eval_at: { from: 10, to: 5000, per_decade: 3 }
//! ```
//!
//! A span gives `per_decade` points per factor of ten from `from` to `to`,
//! each rounded to two significant digits (whole numbers below 100), and
//! always ends at `to`. The points must come in increasing order, each once.
//!
//! Learning happens early on the single-lane tasks (scratch training reaches
//! ~90% within 1000 iterations), so dense early points are where the curve
//! says something; the transfer metrics integrate the actual points with the
//! trapezoid rule, so uneven spacing is weighted correctly.
use serde::{Deserialize, Serialize};
use serde_yaml::Value;

/// Most points one schedule may give (each costs `eval_episodes` episodes).
pub const MAX_POINTS: usize = 10_000;
/// Largest iteration a point may name (the largest training budget).
pub const MAX_ITERATION: u64 = 100_000_000;
/// Most points per decade a span may ask for.
pub const MAX_PER_DECADE: u64 = 100;
/// The keys of a log-spaced span.
pub const SPAN_KEYS: [&str; 3] = ["from", "to", "per_decade"];

/// The iterations of `eval_at`, ascending and distinct (empty: not used).
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct EvalAt(Vec<u64>);

/// A problem in an `eval_at` value.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ScheduleError {
    /// Where, below `eval_at`: `["3"]` is the fourth item, `["3", "to"]` its `to`,
    /// `[]` the value as a whole.
    pub at: Vec<String>,
    pub message: String,
    pub hint: Option<String>,
    /// For a point listed twice: the index of the item that gave it first.
    pub first: Option<usize>,
}

/// A parsed `eval_at`: the points, and the largest point each item gave.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Parsed {
    pub points: EvalAt,
    /// Per item, in order: where it is (as in `ScheduleError::at`) and its largest point.
    pub items: Vec<(Vec<String>, u64)>,
}

fn err(at: Vec<String>, message: String, hint: Option<&str>) -> ScheduleError {
    ScheduleError {
        at,
        message,
        hint: hint.map(str::to_owned),
        first: None,
    }
}

const FORM_HINT: &str =
    "write a list of iterations, e.g. eval_at: [0, 100, 1000], or a log-spaced span, e.g. eval_at: [0, { from: 100, to: 25000, per_decade: 4 }]";

/// Rounds a span point: whole numbers below 100, two significant digits above.
fn round_point(x: f64) -> u64 {
    if x < 100.0 {
        return x.round() as u64;
    }
    let scale = 10f64.powi(x.log10().floor() as i32 - 1);
    ((x / scale).round() * scale) as u64
}

/// The points of a span `from`..=`to` with `per_decade` points per decade.
pub fn span_points(from: u64, to: u64, per_decade: u64) -> Vec<u64> {
    let mut out: Vec<u64> = Vec::new();
    for k in 0.. {
        let x = from as f64 * 10f64.powf(k as f64 / per_decade as f64);
        if x > to as f64 * (1.0 + 1e-9) || out.len() > MAX_POINTS {
            break;
        }
        let p = round_point(x).min(to);
        if out.last() != Some(&p) {
            out.push(p);
        }
    }
    if out.last() != Some(&to) {
        out.push(to);
    }
    out
}

/// A whole number of iterations, or what is wrong with it.
fn iteration(v: &Value, at: Vec<String>, what: &str) -> Result<u64, ScheduleError> {
    match v {
        Value::Number(n) if n.as_u64().is_some() => {
            let i = n.as_u64().unwrap_or(0);
            if i > MAX_ITERATION {
                Err(err(
                    at,
                    format!("{what} {i} is beyond the largest training budget"),
                    Some("iterations go up to 100000000"),
                ))
            } else {
                Ok(i)
            }
        }
        Value::Number(n) if n.as_i64().is_some() => Err(err(
            at,
            format!("{what} {n} is negative"),
            Some("iterations count from 0"),
        )),
        other => {
            let shown = serde_yaml::to_string(other)
                .unwrap_or_default()
                .trim()
                .to_owned();
            Err(err(
                at,
                format!("{what} must be a whole number of iterations, found `{shown}`"),
                Some(FORM_HINT),
            ))
        }
    }
}

/// A log-spaced span `{ from, to, per_decade }` at `at`.
fn span(
    m: &serde_yaml::Mapping,
    at: &[String],
    errors: &mut Vec<ScheduleError>,
) -> Option<Vec<u64>> {
    let here = |k: &str| at.iter().cloned().chain([k.to_owned()]).collect::<Vec<_>>();
    let before = errors.len();
    for k in m.keys() {
        let name = k.as_str().map(str::to_owned).unwrap_or_else(|| {
            serde_yaml::to_string(k)
                .unwrap_or_default()
                .trim()
                .to_owned()
        });
        if !SPAN_KEYS.contains(&name.as_str()) {
            errors.push(err(
                here(&name),
                format!("unknown key `{name}` in a log-spaced span"),
                Some("a span has from, to and per_decade, e.g. { from: 100, to: 25000, per_decade: 4 }"),
            ));
        }
    }
    let get = |k: &str, errors: &mut Vec<ScheduleError>| match m.get(k) {
        Some(v) => iteration(v, here(k), &format!("`{k}`"))
            .map_err(|e| errors.push(e))
            .ok(),
        None => {
            errors.push(err(
                at.to_vec(),
                format!("a log-spaced span needs `{k}`"),
                Some("e.g. { from: 100, to: 25000, per_decade: 4 }"),
            ));
            None
        }
    };
    let (from, to, per) = (
        get("from", errors),
        get("to", errors),
        get("per_decade", errors),
    );
    if let Some(0) = from {
        errors.push(err(
            here("from"),
            "a log-spaced span cannot start at 0".into(),
            Some("start it at 1 or more, and list 0 on its own: eval_at: [0, { from: 100, … }]"),
        ));
    }
    if let (Some(f), Some(t)) = (from, to) {
        if t <= f {
            errors.push(err(
                here("to"),
                format!("`to` = {t} must be above `from` = {f}"),
                None,
            ));
        }
    }
    if let Some(p) = per {
        if !(1..=MAX_PER_DECADE).contains(&p) {
            errors.push(err(
                here("per_decade"),
                format!("`per_decade` = {p} is out of range"),
                Some("use a whole number from 1 to 100"),
            ));
        }
    }
    if errors.len() > before {
        return None;
    }
    Some(span_points(from?, to?, per?))
}

/// Reads an `eval_at` value: a list whose items are iterations or spans, or
/// one span. Collects every problem.
pub fn parse(v: &Value) -> Result<Parsed, Vec<ScheduleError>> {
    let mut errors = Vec::new();
    // Each item: where it is and its points.
    let mut items: Vec<(Vec<String>, Vec<u64>)> = Vec::new();
    match v {
        Value::Sequence(list) => {
            for (i, item) in list.iter().enumerate() {
                let at = vec![i.to_string()];
                match item {
                    Value::Mapping(m) => {
                        if let Some(points) = span(m, &at, &mut errors) {
                            items.push((at, points));
                        }
                    }
                    other => match iteration(other, at.clone(), "an evaluation point") {
                        Ok(p) => items.push((at, vec![p])),
                        Err(e) => errors.push(e),
                    },
                }
            }
        }
        Value::Mapping(m) => {
            if let Some(points) = span(m, &[], &mut errors) {
                items.push((Vec::new(), points));
            }
        }
        Value::Null => {}
        _ => errors.push(err(
            Vec::new(),
            "`eval_at` must be a list of iterations or a log-spaced span".into(),
            Some(FORM_HINT),
        )),
    }
    // Increasing, each point once.
    let mut points: Vec<u64> = Vec::new();
    let mut origin: Vec<usize> = Vec::new();
    for (k, (at, pts)) in items.iter().enumerate() {
        let Some(&first) = pts.first() else { continue };
        if let Some(&last) = points.last() {
            if first == last || points.binary_search(&first).is_ok() {
                let j = origin[points.binary_search(&first).unwrap_or(points.len() - 1)];
                let mut e = err(
                    at.clone(),
                    format!("iteration {first} is listed twice"),
                    Some("list each evaluation point once"),
                );
                e.first = Some(j);
                errors.push(e);
                continue;
            }
            if first < last {
                errors.push(err(
                    at.clone(),
                    format!("iteration {first} comes after {last}: evaluation points must be in increasing order"),
                    Some("sort the list"),
                ));
                continue;
            }
        }
        points.extend(pts);
        origin.extend(std::iter::repeat_n(k, pts.len()));
    }
    if points.len() > MAX_POINTS {
        errors.push(err(
            Vec::new(),
            format!(
                "`eval_at` gives {} evaluation points, more than {MAX_POINTS}",
                points.len()
            ),
            Some("use fewer points or a smaller per_decade"),
        ));
    }
    if !errors.is_empty() {
        return Err(errors);
    }
    let items = items
        .into_iter()
        .filter_map(|(at, pts)| Some((at, *pts.last()?)))
        .collect();
    Ok(Parsed {
        points: EvalAt(points),
        items,
    })
}

impl EvalAt {
    /// Points given directly (checked as `parse` checks a list).
    pub fn from_points(points: &[u64]) -> Result<EvalAt, String> {
        let v = Value::Sequence(points.iter().map(|p| Value::from(*p)).collect());
        parse(&v).map(|p| p.points).map_err(|e| describe(&e))
    }

    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }

    pub fn points(&self) -> &[u64] {
        &self.0
    }

    pub fn contains(&self, iteration: u64) -> bool {
        self.0.binary_search(&iteration).is_ok()
    }
}

/// The problems as one line each, items named by index (for messages outside a spec file).
pub fn describe(errors: &[ScheduleError]) -> String {
    errors
        .iter()
        .map(|e| {
            let at = if e.at.is_empty() {
                String::new()
            } else {
                format!("eval_at.{}: ", e.at.join("."))
            };
            let first = e
                .first
                .map(|j| format!(", first as item {j}"))
                .unwrap_or_default();
            let hint = e
                .hint
                .as_ref()
                .map(|h| format!(" (hint: {h})"))
                .unwrap_or_default();
            format!("{at}{}{first}{hint}", e.message)
        })
        .collect::<Vec<_>>()
        .join("; ")
}

impl Serialize for EvalAt {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        self.0.serialize(s)
    }
}

impl<'de> Deserialize<'de> for EvalAt {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<EvalAt, D::Error> {
        let v = Value::deserialize(d)?;
        parse(&v)
            .map(|p| p.points)
            .map_err(|e| serde::de::Error::custom(describe(&e)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn yaml(s: &str) -> Value {
        serde_yaml::from_str(s).unwrap()
    }

    #[test]
    fn lists_and_spans_expand_to_increasing_points() {
        let p = parse(&yaml("[0, 100, 200, 300, 500, 700, 1000]")).unwrap();
        assert_eq!(p.points.points(), &[0, 100, 200, 300, 500, 700, 1000]);
        let p = parse(&yaml("[0, { from: 100, to: 25000, per_decade: 4 }]")).unwrap();
        assert_eq!(
            p.points.points(),
            &[0, 100, 180, 320, 560, 1000, 1800, 3200, 5600, 10000, 18000, 25000]
        );
        assert_eq!(
            p.items,
            vec![(vec!["0".to_owned()], 0), (vec!["1".to_owned()], 25000)]
        );
        let p = parse(&yaml("{ from: 1, to: 10, per_decade: 4 }")).unwrap();
        assert_eq!(p.points.points(), &[1, 2, 3, 6, 10]);
        assert!(parse(&yaml("[]")).unwrap().points.is_empty());
    }

    #[test]
    fn bad_points_are_each_located() {
        let e = parse(&yaml("[0, 500, 300, 300, -5, 1.5, x]")).unwrap_err();
        let at: Vec<String> = e.iter().map(|e| e.at.join(".")).collect();
        assert_eq!(at, ["4", "5", "6", "2", "3"], "{e:?}");
        assert!(
            e[0].message.contains("negative") && e[3].message.contains("increasing order"),
            "{e:?}"
        );
        let e = parse(&yaml("[0, 100, 100]")).unwrap_err();
        assert_eq!(
            (e[0].at.clone(), e[0].first),
            (vec!["2".to_owned()], Some(1))
        );
        let e = parse(&yaml("[{ from: 0, to: 10, per_decade: 0, step: 2 }]")).unwrap_err();
        let at: Vec<String> = e.iter().map(|e| e.at.join(".")).collect();
        assert_eq!(at, ["0.step", "0.from", "0.per_decade"], "{e:?}");
        assert!(
            parse(&yaml("{ from: 10, to: 5 , per_decade: 3 }")).unwrap_err()[0]
                .message
                .contains("above `from`")
        );
        assert!(
            parse(&yaml("[{ from: 10, per_decade: 3 }]")).unwrap_err()[0]
                .message
                .contains("needs `to`")
        );
        assert!(parse(&yaml("7")).is_err());
    }

    #[test]
    fn serde_round_trips_through_the_points() {
        let a: EvalAt = serde_yaml::from_str("[0, { from: 10, to: 100, per_decade: 2 }]").unwrap();
        assert_eq!(a.points(), &[0, 10, 32, 100]);
        let text = serde_json::to_string(&a).unwrap();
        assert_eq!(text, "[0,10,32,100]");
        let back: EvalAt = serde_json::from_str(&text).unwrap();
        assert_eq!(back, a);
        let bad = serde_yaml::from_str::<EvalAt>("[5, 1]")
            .unwrap_err()
            .to_string();
        assert!(bad.contains("increasing order"), "{bad}");
    }
}
