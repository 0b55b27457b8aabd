//! Statistics for honest reporting: rates with 95% intervals — Wilson score
//! intervals for independent episodes, and a block bootstrap for episodes
//! that replay overlapping stretches of one recording.
use crate::rng::Rng;

/// z for a two-sided 95% interval.
pub const Z95: f64 = 1.959_963_984_540_054;

/// A proportion with its 95% Wilson score interval.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rate {
    pub successes: u64,
    pub trials: u64,
    pub estimate: f64,
    pub low: f64,
    pub high: f64,
    /// `None`: a Wilson interval over independent trials; `Some(b)`: a block
    /// bootstrap over `b` independent blocks of trials.
    pub blocks: Option<u64>,
}

impl Rate {
    /// How the intervals were made, for a table's caption.
    pub fn method(&self) -> String {
        match self.blocks {
            None => "95% Wilson intervals".into(),
            Some(b) => format!(
                "95% block-bootstrap intervals over {b} independent stretch{} of the recording",
                if b == 1 { "" } else { "es" }
            ),
        }
    }
}

/// Bootstrap resamples for `block_bootstrap`.
pub const BOOTSTRAP_REPS: usize = 10_000;
/// Seed of `block_bootstrap`'s resampling, so that an interval is reproducible.
pub const BOOTSTRAP_SEED: u64 = 2017;

/// The rate over blocks of trials, `(hits, trials)` per block, with a 95%
/// percentile interval from resampling whole blocks with replacement
/// (`BOOTSTRAP_REPS` resamples, fixed seed): the non-overlapping block
/// bootstrap (Carlstein 1986; Künsch 1989). Trials within a block may depend
/// on each other — episodes that replay the same stretch of a recording see
/// the same cars — so it is the blocks that count as independent, not the
/// trials. With fewer than two blocks nothing is known of the spread, and
/// the interval is [0, 1].
pub fn block_bootstrap(blocks: &[(u64, u64)]) -> Rate {
    let (hits, trials) = blocks.iter().fold((0, 0), |(h, n), b| (h + b.0, n + b.1));
    let estimate = if trials == 0 {
        f64::NAN
    } else {
        hits as f64 / trials as f64
    };
    let b = blocks.len() as u64;
    let mut rate = Rate {
        successes: hits,
        trials,
        estimate,
        low: 0.0,
        high: 1.0,
        blocks: Some(b),
    };
    if blocks.len() < 2 {
        return rate;
    }
    let mut rng = Rng::new(BOOTSTRAP_SEED);
    let mut draws: Vec<f64> = (0..BOOTSTRAP_REPS)
        .map(|_| {
            let (h, n) = (0..blocks.len())
                .map(|_| blocks[rng.below(b) as usize])
                .fold((0, 0), |(h, n), x| (h + x.0, n + x.1));
            h as f64 / n.max(1) as f64
        })
        .collect();
    draws.sort_by(f64::total_cmp);
    // The 2.5th and 97.5th percentiles, linearly interpolated (numpy's default).
    let q = |p: f64| {
        let x = p * (draws.len() - 1) as f64;
        let (i, f) = (x.floor() as usize, x - x.floor());
        draws[i] + (draws[(i + 1).min(draws.len() - 1)] - draws[i]) * f
    };
    rate.low = q(0.025);
    rate.high = q(0.975);
    rate
}

/// The 95% Wilson score interval for `successes` out of `trials`.
pub fn wilson(successes: u64, trials: u64) -> Rate {
    if trials == 0 {
        return Rate {
            successes,
            trials,
            estimate: f64::NAN,
            low: 0.0,
            high: 1.0,
            blocks: None,
        };
    }
    let n = trials as f64;
    let p = successes as f64 / n;
    let z2 = Z95 * Z95;
    let denom = 1.0 + z2 / n;
    let centre = (p + z2 / (2.0 * n)) / denom;
    let half = Z95 * (p * (1.0 - p) / n + z2 / (4.0 * n * n)).sqrt() / denom;
    Rate {
        successes,
        trials,
        estimate: p,
        low: (centre - half).max(0.0),
        high: (centre + half).min(1.0),
        blocks: None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_known_values() {
        // 8 of 10: Wilson 95% interval (0.4902, 0.9433).
        let r = wilson(8, 10);
        assert!(
            (r.low - 0.4902).abs() < 1e-4 && (r.high - 0.9433).abs() < 1e-4,
            "{r:?}"
        );
        let all = wilson(50, 50);
        assert_eq!(all.high, 1.0);
        assert!((all.low - 0.9287).abs() < 1e-4, "{all:?}");
        assert_eq!(wilson(0, 20).low, 0.0);
    }

    #[test]
    fn the_block_bootstrap_counts_blocks_not_trials() {
        // 20 blocks of 10 trials; the blocks are all-or-nothing: 12 all hits, 8 all misses.
        let blocks: Vec<(u64, u64)> = (0..20).map(|i| (if i < 12 { 10 } else { 0 }, 10)).collect();
        let r = block_bootstrap(&blocks);
        assert_eq!((r.successes, r.trials, r.blocks), (120, 200, Some(20)));
        assert!((r.estimate - 0.6).abs() < 1e-12);
        // As wide as 12 of 20 independent trials (Wilson 0.39–0.78), far wider than 120 of 200.
        let w = wilson(120, 200);
        assert!(r.high - r.low > 2.5 * (w.high - w.low), "{r:?} vs {w:?}");
        assert!(
            r.low > 0.3 && r.low < 0.45 && r.high > 0.75 && r.high < 0.9,
            "{r:?}"
        );
        // Independent trials in many small blocks: close to Wilson.
        let many: Vec<(u64, u64)> = (0..200).map(|i| (u64::from(i % 5 < 3), 1)).collect();
        let m = block_bootstrap(&many);
        assert!(
            (m.low - w.low).abs() < 0.02 && (m.high - w.high).abs() < 0.02,
            "{m:?} vs {w:?}"
        );
        // The same blocks, the same interval.
        assert_eq!(block_bootstrap(&blocks), r);
        // One block: nothing is known of the spread.
        let one = block_bootstrap(&[(7, 10)]);
        assert_eq!((one.low, one.high, one.blocks), (0.0, 1.0, Some(1)));
    }
}
