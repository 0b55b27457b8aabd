//! The second analysis: Agarwal et al. (NeurIPS 2021, "Deep RL at the Edge
//! of the Statistical Precipice") as the `rliable` package computes it — the
//! interquartile mean, the probability of improvement and stratified
//! bootstrap intervals over runs.
//!
//! Scores are a table of runs × tasks, held here as one column per task
//! (`&[Vec<f64>]`, a column's entries one per run, that is per seed), so a
//! task with fewer runs is allowed. The definitions follow `rliable` 1.2.0:
//! - **IQM**: `scipy.stats.trim_mean(scores, 0.25, axis=None)`, the mean of
//!   all run × task scores after dropping ⌊n/4⌋ from each end of the sorted
//!   list;
//! - **probability of improvement** P(X > Y): per task the Mann–Whitney U of X
//!   over Y divided by n_x · n_y (ties count one half; 0.5 when the two
//!   columns are identical), averaged over the tasks;
//! - **stratified bootstrap**: each resample draws, for every task
//!   separately, as many runs with replacement as the task has; the 95%
//!   interval is the 2.5th and 97.5th percentiles (linear interpolation, as
//!   NumPy's default) of the statistic over the resamples. For P(X > Y) the
//!   two algorithms' runs are resampled independently of each other
//!   (`StratifiedIndependentBootstrap`).
//!
//! The resamples come from xfer's own generator with a fixed seed, so the
//! report is reproducible; `rliable` draws from NumPy's, so intervals agree
//! to Monte Carlo error, not to the bit (the tolerance is in
//! `tests/rliable.rs`). The point estimates agree to rounding.
use crate::rng::Rng;

/// Bootstrap resamples per interval (rliable's default is 50 000; 20 000
/// puts the Monte Carlo error of a percentile well below the rounding of the
/// report's tables).
pub const REPS: usize = 20_000;
/// The generator seed of every bootstrap in the report.
pub const SEED: u64 = 2021;

/// A point estimate with its 95% stratified-bootstrap percentile interval.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Interval {
    pub point: f64,
    pub low: f64,
    pub high: f64,
}

/// The 25% trimmed mean of every score in `columns` (scipy's `trim_mean` on the flattened table).
pub fn iqm(columns: &[Vec<f64>]) -> f64 {
    let mut all: Vec<f64> = columns.iter().flatten().copied().collect();
    trimmed_mean(&mut all)
}

fn trimmed_mean(all: &mut [f64]) -> f64 {
    let n = all.len();
    if n == 0 {
        return f64::NAN;
    }
    all.sort_by(f64::total_cmp);
    let cut = n / 4;
    let kept = &all[cut..n - cut];
    kept.iter().sum::<f64>() / kept.len() as f64
}

/// P(X > Y) on one task: the Mann–Whitney U of `x` over `y` divided by the pairs (ties count ½).
pub fn improvement_on_task(x: &[f64], y: &[f64]) -> f64 {
    if x == y || x.is_empty() || y.is_empty() {
        return 0.5;
    }
    let mut u = 0.0;
    for a in x {
        for b in y {
            if a > b {
                u += 1.0;
            } else if a == b {
                u += 0.5;
            }
        }
    }
    u / (x.len() * y.len()) as f64
}

/// P(X > Y) averaged over the tasks (`x` and `y` have the same tasks, in the same order).
pub fn probability_of_improvement(x: &[Vec<f64>], y: &[Vec<f64>]) -> f64 {
    assert_eq!(x.len(), y.len(), "both algorithms need the same tasks");
    if x.is_empty() {
        return f64::NAN;
    }
    x.iter()
        .zip(y)
        .map(|(a, b)| improvement_on_task(a, b))
        .sum::<f64>()
        / x.len() as f64
}

/// The `q`-th percentile (0–100) of sorted values, interpolated linearly as NumPy's default.
pub fn percentile(sorted: &[f64], q: f64) -> f64 {
    let n = sorted.len();
    if n == 0 {
        return f64::NAN;
    }
    let pos = q / 100.0 * (n - 1) as f64;
    let (lo, frac) = (pos.floor() as usize, pos - pos.floor());
    if lo + 1 >= n {
        return sorted[n - 1];
    }
    sorted[lo] + frac * (sorted[lo + 1] - sorted[lo])
}

/// One stratified resample of `columns` into `out` (same shape): each task's runs drawn with replacement.
fn resample_into(rng: &mut Rng, columns: &[Vec<f64>], out: &mut [Vec<f64>]) {
    for (col, dst) in columns.iter().zip(out.iter_mut()) {
        for slot in dst.iter_mut() {
            *slot = col[rng.below(col.len() as u64) as usize];
        }
    }
}

fn interval_of(point: f64, mut stats: Vec<f64>) -> Interval {
    stats.retain(|v| !v.is_nan());
    stats.sort_by(f64::total_cmp);
    Interval {
        point,
        low: percentile(&stats, 2.5),
        high: percentile(&stats, 97.5),
    }
}

/// `stat` of `columns` with its 95% stratified-bootstrap interval (`reps` resamples from `seed`).
pub fn bootstrap(
    columns: &[Vec<f64>],
    stat: impl Fn(&[Vec<f64>]) -> f64,
    reps: usize,
    seed: u64,
) -> Interval {
    let columns: Vec<Vec<f64>> = columns.iter().filter(|c| !c.is_empty()).cloned().collect();
    let mut rng = Rng::new(seed);
    let mut buf = columns.clone();
    let stats = (0..reps)
        .map(|_| {
            resample_into(&mut rng, &columns, &mut buf);
            stat(&buf)
        })
        .collect();
    interval_of(stat(&columns), stats)
}

/// `stat(x, y)` with its 95% interval, `x` and `y` resampled independently, each stratified by task.
pub fn bootstrap_pair(
    x: &[Vec<f64>],
    y: &[Vec<f64>],
    stat: impl Fn(&[Vec<f64>], &[Vec<f64>]) -> f64,
    reps: usize,
    seed: u64,
) -> Interval {
    let mut rng = Rng::new(seed);
    let (mut bx, mut by) = (x.to_vec(), y.to_vec());
    let stats = (0..reps)
        .map(|_| {
            resample_into(&mut rng, x, &mut bx);
            resample_into(&mut rng, y, &mut by);
            stat(&bx, &by)
        })
        .collect();
    interval_of(stat(x, y), stats)
}

/// The second analysis of one comparison of two sides over tasks.
#[derive(Clone, Debug, PartialEq)]
pub struct Robust {
    /// IQM of side a's and side b's run × task scores, with intervals.
    pub iqm_a: Interval,
    pub iqm_b: Interval,
    /// P(a > b), averaged over the tasks, with its interval.
    pub improvement: Interval,
    /// P(a > b) per task, in the order given.
    pub per_task: Vec<f64>,
    /// Runs (seeds) per task, smallest and largest.
    pub runs: (usize, usize),
}

/// IQM of each side and P(a > b), each with its stratified-bootstrap
/// interval; `None` without runs, or when a score is NaN (scipy would give
/// NaN for all of it).
pub fn analyse(a: &[Vec<f64>], b: &[Vec<f64>]) -> Option<Robust> {
    assert_eq!(a.len(), b.len(), "both sides need the same tasks");
    if a.iter().chain(b).flatten().any(|v| v.is_nan()) {
        return None;
    }
    let keep: Vec<usize> = (0..a.len())
        .filter(|&i| !a[i].is_empty() && !b[i].is_empty())
        .collect();
    if keep.is_empty() {
        return None;
    }
    let a: Vec<Vec<f64>> = keep.iter().map(|&i| a[i].clone()).collect();
    let b: Vec<Vec<f64>> = keep.iter().map(|&i| b[i].clone()).collect();
    let lens = a.iter().chain(&b).map(Vec::len);
    let runs = (lens.clone().min().unwrap_or(0), lens.max().unwrap_or(0));
    Some(Robust {
        iqm_a: bootstrap(&a, iqm, REPS, SEED),
        iqm_b: bootstrap(&b, iqm, REPS, SEED ^ 1),
        improvement: bootstrap_pair(&a, &b, probability_of_improvement, REPS, SEED ^ 2),
        per_task: a
            .iter()
            .zip(&b)
            .map(|(x, y)| improvement_on_task(x, y))
            .collect(),
        runs,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_iqm_drops_a_quarter_from_each_end_as_scipy_does() {
        // 8 scores: drop 2 from each end, mean of 3, 4, 5, 6.
        assert_eq!(
            iqm(&[vec![1.0, 8.0, 3.0, 4.0], vec![100.0, 6.0, 5.0, -50.0]]),
            4.5
        );
        // 5 scores: ⌊5/4⌋ = 1 from each end.
        assert_eq!(iqm(&[vec![0.0, 1.0, 2.0, 3.0, 10.0]]), 2.0);
        // 3 scores: nothing dropped (a plain mean).
        assert_eq!(iqm(&[vec![1.0, 2.0, 6.0]]), 3.0);
    }

    #[test]
    fn the_probability_of_improvement_counts_pairs_and_half_ties() {
        assert_eq!(improvement_on_task(&[3.0, 4.0], &[1.0, 2.0]), 1.0);
        assert_eq!(improvement_on_task(&[1.0, 2.0], &[3.0, 4.0]), 0.0);
        // 3 > 2 wins, 3 vs 3 ties, 1 loses to both: (1 + 0.5) / 4.
        assert_eq!(improvement_on_task(&[3.0, 1.0], &[2.0, 3.0]), 0.375);
        assert_eq!(improvement_on_task(&[1.0, 1.0], &[1.0, 1.0]), 0.5);
        assert_eq!(
            probability_of_improvement(
                &[vec![3.0, 4.0], vec![1.0, 2.0]],
                &[vec![1.0, 2.0], vec![3.0, 4.0]]
            ),
            0.5
        );
    }

    #[test]
    fn percentiles_interpolate_like_numpy() {
        let v = [1.0, 2.0, 3.0, 4.0];
        assert_eq!(percentile(&v, 0.0), 1.0);
        assert_eq!(percentile(&v, 100.0), 4.0);
        assert_eq!(percentile(&v, 50.0), 2.5);
        assert!((percentile(&v, 2.5) - 1.075).abs() < 1e-12);
    }

    #[test]
    fn bootstrap_intervals_hold_the_point_and_are_reproducible() {
        let a = vec![
            vec![0.9, 0.8, 0.95, 0.7, 0.85],
            vec![0.5, 0.6, 0.4, 0.55, 0.65],
        ];
        let i = bootstrap(&a, iqm, 2000, 7);
        assert!(i.low <= i.point && i.point <= i.high, "{i:?}");
        assert!(i.high - i.low > 0.01);
        assert_eq!(i, bootstrap(&a, iqm, 2000, 7));
        // A constant table has no spread to resample.
        let c = bootstrap(&[vec![0.5; 4]], iqm, 100, 1);
        assert_eq!((c.low, c.point, c.high), (0.5, 0.5, 0.5));
    }

    #[test]
    fn analysis_of_a_clear_improvement() {
        let a = vec![vec![0.9, 0.92, 0.95], vec![0.8, 0.85, 0.9]];
        let b = vec![vec![0.1, 0.2, 0.3], vec![0.0, 0.05, 0.4]];
        let r = analyse(&a, &b).unwrap();
        assert_eq!(r.improvement.point, 1.0);
        assert_eq!(r.per_task, vec![1.0, 1.0]);
        assert_eq!(r.runs, (3, 3));
        assert!(r.iqm_a.point > r.iqm_b.point);
        assert!(analyse(&[vec![]], &[vec![1.0]]).is_none());
        assert!(
            analyse(&[vec![f64::NAN, 1.0]], &[vec![0.5, 2.0]]).is_none(),
            "NaN is not ranked"
        );
    }
}
