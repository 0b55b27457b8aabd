//! The decision rule behind every finding the report checks, on numbers
//! alone (no database, no figures), so that it can be tested on hand-made
//! data.
//!
//! A finding says that some quantity is larger under one condition than
//! under another (single-task training above direct copy, a fine-tuned
//! curve above the scratch curve, …). For each seed, the report computes the
//! **paired difference** `d_s` in the direction the paper claims, between
//! two numbers of the same seed (the same training seed, the same evaluation
//! episodes), so that seed-to-seed variation that both conditions share
//! cancels. Over the seeds it takes the mean `d̄` and a **95% Student t
//! interval** `d̄ ± t(0.975, n−1) · s / √n`.
//!
//! Why t and not the bootstrap: a run of this protocol has few seeds (3 in
//! `experiments/full.yaml`). With 3 values the percentile bootstrap has only
//! 10 distinct resampled means, and its interval is roughly the range of the
//! values: it ignores that the spread itself is estimated from 3 numbers and
//! covers far less than 95%. The t interval with n−1 degrees of freedom
//! accounts for that (it is exact for normally distributed differences, and
//! t(0.975, 2) = 4.30 makes it honestly wide); Colas, Sigaud & Oudeyer (2018,
//! "How many random seeds?") recommend t-based tests for RL seeds for the
//! same reason.
//!
//! The verdict:
//! - **supported**: n ≥ 2 and the interval lies above 0 (it excludes the
//!   opposite of the claim and no difference at all);
//! - **not supported**: n ≥ 2 and the interval includes 0, or lies below 0
//!   (then it *contradicts* the claim);
//! - **not testable with one seed**: n = 1; the point comparison is shown, and
//!   whether it goes the paper's way, but one seed cannot tell the method
//!   from the seed;
//! - **no data**: n = 0.
//!
//! A finding made of several comparisons (one per task or pair) combines
//! their verdicts with `all_of` or `at_least`.
use std::fmt;

/// z for a two-sided 95% interval.
const Z95: f64 = 1.959_963_984_540_054;

/// t(0.975, ν) for ν = 1..=30 degrees of freedom.
const T975: [f64; 30] = [
    12.706_205, 4.302_653, 3.182_446, 2.776_445, 2.570_582, 2.446_912, 2.364_624, 2.306_004,
    2.262_157, 2.228_139, 2.200_985, 2.178_813, 2.160_369, 2.144_787, 2.131_450, 2.119_905,
    2.109_816, 2.100_922, 2.093_024, 2.085_963, 2.079_614, 2.073_873, 2.068_658, 2.063_899,
    2.059_539, 2.055_529, 2.051_831, 2.048_407, 2.045_230, 2.042_272,
];

/// The 0.975 quantile of Student's t with `df` degrees of freedom (`df` ≥ 1):
/// a table up to 30, then the Cornish–Fisher expansion (Abramowitz & Stegun
/// 26.7.5), within 1e-6 of the exact value there.
pub fn t975(df: usize) -> f64 {
    assert!(df >= 1, "t quantile needs at least one degree of freedom");
    if df <= T975.len() {
        return T975[df - 1];
    }
    let (z, v) = (Z95, df as f64);
    let g1 = (z.powi(3) + z) / 4.0;
    let g2 = (5.0 * z.powi(5) + 16.0 * z.powi(3) + 3.0 * z) / 96.0;
    let g3 = (3.0 * z.powi(7) + 19.0 * z.powi(5) + 17.0 * z.powi(3) - 15.0 * z) / 384.0;
    let g4 = (79.0 * z.powi(9) + 776.0 * z.powi(7) + 1482.0 * z.powi(5)
        - 1920.0 * z.powi(3)
        - 945.0 * z)
        / 92160.0;
    z + g1 / v + g2 / v.powi(2) + g3 / v.powi(3) + g4 / v.powi(4)
}

/// A mean over seeds with its 95% t interval (`None` with one value).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Estimate {
    pub mean: f64,
    pub interval: Option<(f64, f64)>,
    /// Seeds behind it.
    pub n: usize,
}

/// The mean of `values` (one per seed) and its 95% t interval; `None` when empty.
pub fn t_interval(values: &[f64]) -> Option<Estimate> {
    let n = values.len();
    if n == 0 {
        return None;
    }
    let mean = values.iter().sum::<f64>() / n as f64;
    if n == 1 {
        return Some(Estimate {
            mean,
            interval: None,
            n,
        });
    }
    let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
    let half = t975(n - 1) * (var / n as f64).sqrt();
    Some(Estimate {
        mean,
        interval: Some((mean - half, mean + half)),
        n,
    })
}

/// What the data say about a claim.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Verdict {
    /// The 95% interval lies on the paper's side of 0.
    Supported,
    /// The interval includes 0 (`contradicted: false`) or lies on the other side (`true`).
    NotSupported { contradicted: bool },
    /// One seed: `agrees` says whether the point difference goes the paper's way.
    OneSeed { agrees: bool },
    /// Nothing to compare.
    NoData,
}

impl Verdict {
    /// How the report writes it.
    pub fn label(self) -> &'static str {
        match self {
            Verdict::Supported => "supported",
            Verdict::NotSupported {
                contradicted: false,
            } => "**not supported** (the 95% interval includes zero)",
            Verdict::NotSupported { contradicted: true } => {
                "**not supported** (contradicted: the interval lies on the other side)"
            }
            Verdict::OneSeed { agrees: true } => {
                "not testable with one seed (the point comparison goes the paper's way)"
            }
            Verdict::OneSeed { agrees: false } => {
                "not testable with one seed (the point comparison goes against the paper)"
            }
            Verdict::NoData => "not testable (data missing)",
        }
    }

    /// The label without its explanation, for table cells.
    pub fn short(self) -> &'static str {
        match self {
            Verdict::Supported => "supported",
            Verdict::NotSupported {
                contradicted: false,
            } => "**not supported**",
            Verdict::NotSupported { contradicted: true } => "**not supported** (contradicted)",
            Verdict::OneSeed { .. } => "not testable with one seed",
            Verdict::NoData => "no data",
        }
    }
}

impl fmt::Display for Verdict {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.label())
    }
}

/// One comparison decided over seeds.
#[derive(Clone, Debug, PartialEq)]
pub struct Decision {
    /// The per-seed paired differences, in the claim's direction (> 0 agrees).
    pub diffs: Vec<f64>,
    /// Their mean and interval; `None` when there are none.
    pub estimate: Option<Estimate>,
    pub verdict: Verdict,
}

/// Decides the claim "the difference is positive" from one paired difference per seed.
pub fn decide(diffs: &[f64]) -> Decision {
    let estimate = t_interval(diffs);
    let verdict = match estimate {
        None => Verdict::NoData,
        Some(Estimate {
            mean,
            interval: None,
            ..
        }) => Verdict::OneSeed { agrees: mean > 0.0 },
        Some(Estimate {
            interval: Some((low, high)),
            ..
        }) => {
            if low > 0.0 {
                Verdict::Supported
            } else {
                Verdict::NotSupported {
                    contradicted: high < 0.0,
                }
            }
        }
    };
    Decision {
        diffs: diffs.to_vec(),
        estimate,
        verdict,
    }
}

/// A finding that holds only if every one of its comparisons does: supported
/// when all are; not supported when any is not (contradicted if any is);
/// with one seed, not testable, agreeing when every point comparison does.
pub fn all_of(verdicts: &[Verdict]) -> Verdict {
    if verdicts.is_empty() || verdicts.iter().all(|v| *v == Verdict::NoData) {
        return Verdict::NoData;
    }
    let known: Vec<Verdict> = verdicts
        .iter()
        .copied()
        .filter(|v| *v != Verdict::NoData)
        .collect();
    if known
        .iter()
        .any(|v| matches!(v, Verdict::NotSupported { .. }))
    {
        return Verdict::NotSupported {
            contradicted: known
                .iter()
                .any(|v| matches!(v, Verdict::NotSupported { contradicted: true })),
        };
    }
    if known.iter().any(|v| matches!(v, Verdict::OneSeed { .. })) {
        return Verdict::OneSeed {
            agrees: known
                .iter()
                .all(|v| matches!(v, Verdict::Supported | Verdict::OneSeed { agrees: true })),
        };
    }
    Verdict::Supported
}

/// A finding that holds when at least `k` of its comparisons do ("in several
/// pairs"): supported when `k` are; with one seed, not testable, agreeing when
/// `k` point comparisons do; otherwise not supported.
pub fn at_least(k: usize, verdicts: &[Verdict]) -> Verdict {
    let known: Vec<Verdict> = verdicts
        .iter()
        .copied()
        .filter(|v| *v != Verdict::NoData)
        .collect();
    if known.is_empty() {
        return Verdict::NoData;
    }
    if known.iter().any(|v| matches!(v, Verdict::OneSeed { .. })) {
        return Verdict::OneSeed {
            agrees: known
                .iter()
                .filter(|v| matches!(v, Verdict::Supported | Verdict::OneSeed { agrees: true }))
                .count()
                >= k,
        };
    }
    if known.iter().filter(|v| **v == Verdict::Supported).count() >= k {
        Verdict::Supported
    } else {
        Verdict::NotSupported {
            contradicted: false,
        }
    }
}

/// The most seeds `seeds_needed` looks for.
pub const MAX_SEEDS: usize = 1000;

/// How many seeds an undecided comparison would need: a planning aid for the
/// next run, never a stopping rule.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SeedsNeeded {
    /// With this many seeds, an interval at the observed mean and spread
    /// would just exclude zero (the same 95% t rule).
    Seeds(usize),
    /// More than `MAX_SEEDS`.
    MoreThan(usize),
    /// The observed mean difference is zero or goes against the claim: no
    /// number of seeds is expected to support it.
    NoEffect,
    /// One seed: there is no spread to plan from.
    NoSpread,
}

impl fmt::Display for SeedsNeeded {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SeedsNeeded::Seeds(n) => write!(f, "{n} seeds"),
            SeedsNeeded::MoreThan(n) => write!(f, "more than {n} seeds"),
            SeedsNeeded::NoEffect => f.write_str(
                "none would do: the observed difference is not in the claimed direction",
            ),
            SeedsNeeded::NoSpread => f.write_str("unknown: one seed has no spread to plan from"),
        }
    }
}

/// The fewest seeds n ≥ 2 for which `t(0.975, n−1) · s / √n < d̄`, with the
/// mean `d̄` and standard deviation `s` of `diffs` taken as the truth: the run
/// size at which an interval like the observed one would lie above zero.
/// About half of such runs would decide (the mean of a new run falls either
/// side of the observed one); see docs/report.md for what to plan on.
pub fn seeds_needed(diffs: &[f64]) -> SeedsNeeded {
    let n = diffs.len();
    if n < 2 {
        return SeedsNeeded::NoSpread;
    }
    let mean = diffs.iter().sum::<f64>() / n as f64;
    if mean <= 0.0 {
        return SeedsNeeded::NoEffect;
    }
    let sd = (diffs.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt();
    (2..=MAX_SEEDS)
        .find(|&k| t975(k - 1) * sd / (k as f64).sqrt() < mean)
        .map_or(SeedsNeeded::MoreThan(MAX_SEEDS), SeedsNeeded::Seeds)
}

/// Iterations to a threshold with censoring: a curve that never reaches it
/// counts as reaching it at its last evaluation, a lower bound on its true
/// time. The paired difference (scratch − pretrained, > 0: pretraining is
/// faster) is then conservative whenever the scratch curve is censored, and
/// at most 0 when the pretrained one is (the seed cannot support the claim).
/// `None` when either curve is empty.
pub fn speedup(
    pretrained: Option<u64>,
    pretrained_last: Option<u64>,
    scratch: Option<u64>,
    scratch_last: Option<u64>,
) -> Option<f64> {
    let p = pretrained.or(pretrained_last)?;
    let s = scratch.or(scratch_last)?;
    Some(s as f64 - p as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn t_quantiles_match_the_tables() {
        for (df, t) in [
            (1, 12.706_205),
            (2, 4.302_653),
            (10, 2.228_139),
            (30, 2.042_272),
            (40, 2.021_075),
            (60, 2.000_298),
            (100, 1.983_972),
            (1000, 1.962_339),
        ] {
            assert!((t975(df) - t).abs() < 2e-6, "df {df}: {} vs {t}", t975(df));
        }
    }

    #[test]
    fn the_t_interval_of_three_seeds_is_hand_computable() {
        // mean 0.1, s = 0.01, half-width 4.302653 · 0.01 / √3.
        let e = t_interval(&[0.09, 0.10, 0.11]).unwrap();
        let half = 4.302_653 * 0.01 / 3f64.sqrt();
        let (lo, hi) = e.interval.unwrap();
        assert!(
            (e.mean - 0.1).abs() < 1e-12
                && (lo - (0.1 - half)).abs() < 1e-9
                && (hi - (0.1 + half)).abs() < 1e-9,
            "{e:?}"
        );
        assert_eq!(e.n, 3);
        assert_eq!(
            t_interval(&[0.4]),
            Some(Estimate {
                mean: 0.4,
                interval: None,
                n: 1
            })
        );
        assert_eq!(t_interval(&[]), None);
    }

    #[test]
    fn a_consistent_difference_over_seeds_is_supported() {
        // Direct copy 30 points below single-task on each of three seeds.
        let d = decide(&[0.31, 0.28, 0.33]);
        assert_eq!(d.verdict, Verdict::Supported);
        assert!(d.estimate.unwrap().interval.unwrap().0 > 0.0);
    }

    #[test]
    fn a_difference_whose_interval_includes_zero_is_not_supported() {
        // Positive on average, but one seed goes the other way: t(2) makes the interval wide.
        let d = decide(&[0.10, -0.05, 0.20]);
        assert!(d.estimate.unwrap().mean > 0.0);
        assert_eq!(
            d.verdict,
            Verdict::NotSupported {
                contradicted: false
            }
        );
        // Even three positive seeds are not enough when they scatter widely.
        assert_eq!(
            decide(&[0.01, 0.30, 0.02]).verdict,
            Verdict::NotSupported {
                contradicted: false
            }
        );
    }

    #[test]
    fn a_difference_the_other_way_contradicts_the_claim() {
        assert_eq!(
            decide(&[-0.10, -0.12, -0.09]).verdict,
            Verdict::NotSupported { contradicted: true }
        );
    }

    #[test]
    fn one_seed_is_not_testable_but_keeps_its_point_comparison() {
        let d = decide(&[0.25]);
        assert_eq!(d.verdict, Verdict::OneSeed { agrees: true });
        assert_eq!(d.estimate.unwrap().interval, None);
        assert_eq!(decide(&[-0.25]).verdict, Verdict::OneSeed { agrees: false });
        assert_eq!(decide(&[]).verdict, Verdict::NoData);
        assert!(Verdict::OneSeed { agrees: true }
            .label()
            .contains("not testable with one seed"));
    }

    #[test]
    fn findings_of_several_comparisons_combine_their_verdicts() {
        let (yes, no, against) = (
            Verdict::Supported,
            Verdict::NotSupported {
                contradicted: false,
            },
            Verdict::NotSupported { contradicted: true },
        );
        assert_eq!(all_of(&[yes, yes, Verdict::NoData]), yes);
        assert_eq!(all_of(&[yes, no]), no);
        assert_eq!(all_of(&[yes, no, against]), against);
        assert_eq!(all_of(&[]), Verdict::NoData);
        assert_eq!(
            all_of(&[
                Verdict::OneSeed { agrees: true },
                Verdict::OneSeed { agrees: false }
            ]),
            Verdict::OneSeed { agrees: false }
        );
        assert_eq!(at_least(2, &[yes, no, yes, no]), yes);
        assert_eq!(at_least(2, &[yes, no, against]), no);
        assert_eq!(
            at_least(
                2,
                &[
                    Verdict::OneSeed { agrees: true },
                    Verdict::OneSeed { agrees: true }
                ]
            ),
            Verdict::OneSeed { agrees: true }
        );
        assert_eq!(at_least(1, &[Verdict::NoData]), Verdict::NoData);
    }

    #[test]
    fn seeds_needed_is_where_the_observed_interval_clears_zero() {
        // The jumpstart: mean +52.9 points, per-seed sd about 32 points.
        // n = 5: t(4) = 2.776 · 32 / √5 = 39.7 < 52.9; n = 4: 3.182 · 32 / 2 = 50.9 < 52.9 too;
        // n = 3: 4.303 · 32 / √3 = 79.5 > 52.9. So 4 seeds.
        let d = [52.9 - 32.0, 52.9, 52.9 + 32.0];
        assert_eq!(seeds_needed(&d), SeedsNeeded::Seeds(4));
        // Checked against the rule itself: the interval of n seeds with this mean and sd.
        let (mean, sd) = (52.9, 32.0);
        assert!(t975(3) * sd / 2.0 < mean && t975(2) * sd / 3f64.sqrt() >= mean);
        // A tiny effect in a wide spread needs many; 0 or negative needs "none would do".
        assert!(matches!(seeds_needed(&[0.05, -0.3, 0.45]), SeedsNeeded::Seeds(n) if n > 100));
        assert_eq!(seeds_needed(&[0.1, -0.2, 0.05]), SeedsNeeded::NoEffect);
        assert_eq!(seeds_needed(&[0.1]), SeedsNeeded::NoSpread);
        assert_eq!(
            seeds_needed(&[1e-6, -1.0, 1.0]),
            SeedsNeeded::MoreThan(MAX_SEEDS)
        );
        // A supported comparison needs no more than it has.
        let ok = [0.31, 0.28, 0.33];
        assert_eq!(decide(&ok).verdict, Verdict::Supported);
        assert!(matches!(seeds_needed(&ok), SeedsNeeded::Seeds(n) if n <= 3));
    }

    #[test]
    fn censored_times_to_threshold_are_conservative() {
        // Both reach 90%: scratch 1500, pretrained 500.
        assert_eq!(
            speedup(Some(500), Some(5000), Some(1500), Some(5000)),
            Some(1000.0)
        );
        // Scratch never does: counted at its last evaluation, a lower bound.
        assert_eq!(
            speedup(Some(500), Some(5000), None, Some(5000)),
            Some(4500.0)
        );
        // Pretrained never does: the seed cannot support the claim.
        assert!(speedup(None, Some(5000), Some(1500), Some(5000)).unwrap() <= 0.0);
        assert_eq!(speedup(None, None, Some(1), Some(1)), None);
    }
}
