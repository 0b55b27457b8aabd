//! The report's second analysis (`xfer_core::report::rliable`) against the
//! `rliable` package itself (scripts/requirements-test.txt) on the same
//! score tables: point estimates to 1e-9; 95% stratified-bootstrap
//! intervals to `CI_TOLERANCE`, since the two draw their resamples from
//! different generators (xfer's xoshiro256++, NumPy's Mersenne Twister).
use crate::common;
use std::process::Command;

use xfer_core::report::rliable::{
    bootstrap, bootstrap_pair, iqm, probability_of_improvement, Interval,
};

/// Both sides use 4 000 resamples. The Monte Carlo standard error of a
/// bootstrap's 2.5th percentile is then about 0.05 σ, σ the statistic's
/// spread (0.03–0.1 here), so at most 0.005 on each side and 0.007 for
/// their difference: 0.025 is more than three and a half of those;
/// P(a > b) also moves in steps of 1/(n_a n_b) per task.
const CI_TOLERANCE: f64 = 0.025;
const REPS: usize = 4_000;

/// Score tables (runs × tasks) with ties, skew and a constant column, like the report's.
/// Scores as tasks × runs, one column per task.
type Table = Vec<Vec<f64>>;

fn tables() -> Vec<(Table, Table)> {
    let mut rng = xfer_core::rng::Rng::new(11);
    let mut out = Vec::new();
    for (runs, tasks) in [(5, 4), (10, 3)] {
        let mut a = vec![vec![0.0; runs]; tasks];
        let mut b = vec![vec![0.0; runs]; tasks];
        for t in 0..tasks {
            for r in 0..runs {
                // Rates on a 200-episode grid, so that ties happen.
                a[t][r] = (rng.below(201) as f64 / 200.0).max(0.5);
                b[t][r] = rng.below(201) as f64 / 200.0;
            }
        }
        a[0] = vec![0.9; runs];
        b[0] = vec![0.9; runs];
        out.push((a, b));
    }
    out
}

/// rliable's numbers for one pair of tables: [iqm_a, iqm_b, poi, iqm_a_lo, iqm_a_hi, poi_lo, poi_hi].
fn reference(a: &[Vec<f64>], b: &[Vec<f64>]) -> Vec<f64> {
    // rliable wants runs × tasks; xfer holds tasks × runs.
    let rows = |t: &[Vec<f64>]| {
        format!(
            "{:?}",
            (0..t[0].len())
                .map(|r| t.iter().map(|c| c[r]).collect::<Vec<f64>>())
                .collect::<Vec<_>>()
        )
    };
    let script = format!(
        r#"
import numpy as np
from rliable import library as rly, metrics
a = np.array({a}); b = np.array({b})
iqm = lambda x: np.array([metrics.aggregate_iqm(x)])
poi = lambda x, y: np.array([metrics.probability_of_improvement(x, y)])
# rliable's resamples come from np.random.choice, NumPy's global generator.
np.random.seed(0)
_, ci_iqm = rly.get_interval_estimates({{"a": a}}, iqm, reps={REPS})
np.random.seed(1)
_, ci_poi = rly.get_interval_estimates({{"ab": [a, b]}}, poi, reps={REPS})
vals = [metrics.aggregate_iqm(a), metrics.aggregate_iqm(b), metrics.probability_of_improvement(a, b),
        ci_iqm["a"][0][0], ci_iqm["a"][1][0], ci_poi["ab"][0][0], ci_poi["ab"][1][0]]
print(" ".join(repr(float(v)) for v in vals))
"#,
        a = rows(a),
        b = rows(b)
    );
    let out = Command::new(common::python())
        .args(["-c", &script])
        .output()
        .expect("run python");
    assert!(
        out.status.success(),
        "rliable failed (is scripts/requirements-test.txt installed? ./test.sh does it):\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout)
        .unwrap()
        .split_whitespace()
        .map(|v| v.parse().unwrap())
        .collect()
}

#[test]
fn the_second_analysis_matches_rliable() {
    for (a, b) in tables() {
        let r = reference(&a, &b);
        let (ia, ib, p) = (iqm(&a), iqm(&b), probability_of_improvement(&a, &b));
        assert!(
            (ia - r[0]).abs() < 1e-9 && (ib - r[1]).abs() < 1e-9,
            "IQM {ia} {ib} vs rliable {} {}",
            r[0],
            r[1]
        );
        assert!((p - r[2]).abs() < 1e-9, "P(a > b) {p} vs rliable {}", r[2]);
        let close = |mine: Interval, lo: f64, hi: f64, what: &str| {
            assert!(
                (mine.low - lo).abs() < CI_TOLERANCE && (mine.high - hi).abs() < CI_TOLERANCE,
                "{what}: xfer {mine:?} vs rliable [{lo}, {hi}]"
            );
            // And the interval is not degenerate: the tolerance is far below its width.
            assert!(
                hi - lo > 2.0 * CI_TOLERANCE,
                "{what}: [{lo}, {hi}] is too narrow to check anything"
            );
        };
        close(bootstrap(&a, iqm, REPS, 3), r[3], r[4], "IQM interval");
        close(
            bootstrap_pair(&a, &b, probability_of_improvement, REPS, 4),
            r[5],
            r[6],
            "P(a > b) interval",
        );
    }
}
