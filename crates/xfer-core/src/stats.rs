//! Statistics for honest reporting: rates with 95% Wilson score intervals.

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
}

/// The 95% Wilson score interval for `successes` out of `trials`.
pub fn wilson(successes: u64, trials: u64) -> Rate {
    if trials == 0 {
        return Rate { successes, trials, estimate: f64::NAN, low: 0.0, high: 1.0 };
    }
    let n = trials as f64;
    let p = successes as f64 / n;
    let z2 = Z95 * Z95;
    let denom = 1.0 + z2 / n;
    let centre = (p + z2 / (2.0 * n)) / denom;
    let half = Z95 * (p * (1.0 - p) / n + z2 / (4.0 * n * n)).sqrt() / denom;
    Rate { successes, trials, estimate: p, low: (centre - half).max(0.0), high: (centre + half).min(1.0) }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_known_values() {
        // 8 of 10: Wilson 95% interval (0.4902, 0.9433).
        let r = wilson(8, 10);
        assert!((r.low - 0.4902).abs() < 1e-4 && (r.high - 0.9433).abs() < 1e-4, "{r:?}");
        let all = wilson(50, 50);
        assert_eq!(all.high, 1.0);
        assert!((all.low - 0.9287).abs() < 1e-4, "{all:?}");
        assert_eq!(wilson(0, 20).low, 0.0);
    }
}
