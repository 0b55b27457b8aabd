//! Transfer metrics of Taylor & Stone (2009) on learning curves, computed
//! on the curves' actual evaluation points (which `eval_at` may space
//! unevenly). Their uncertainty over seeds is `verdict::t_interval`.
//!
//! For a transferred (fine-tuned) curve `t` and the scratch curve `s` on the
//! same target task, both success rate against iterations:
//! - **jumpstart** = t(first) − s(first): the head start at iteration 0;
//! - **asymptotic gain** = mean of t's last `tail` points − mean of s's;
//! - **area ratio** = (AUC(t) − AUC(s)) / AUC(s), trapezoidal areas over the
//!   iterations both curves cover (the trapezoid rule weights each interval
//!   by its length, so dense early points do not count extra);
//! - **mean gain** = (AUC(t) − AUC(s)) / span: how much higher the
//!   fine-tuned curve's success is on average over that span (bounded, unlike
//!   the ratio, which explodes when the scratch area is small);
//! - **iterations to threshold**: the first iteration each curve reaches the
//!   threshold (e.g. 0.9), `None` when it never does.

/// A learning curve: (iteration, success rate), ascending iterations.
pub type Curve = [(u64, f64)];

/// The metrics of one transfer pair on one seed.
#[derive(Clone, Debug, PartialEq)]
pub struct TransferMetrics {
    pub jumpstart: f64,
    pub asymptotic_gain: f64,
    pub area_ratio: Option<f64>,
    /// Mean success over the common span, fine-tuned minus scratch; `None` when the span is empty.
    pub mean_gain: Option<f64>,
    pub transfer_to_threshold: Option<u64>,
    pub scratch_to_threshold: Option<u64>,
}

/// Trapezoidal area under a curve between iterations `from` and `to` (points inside only).
pub fn area(curve: &Curve, from: u64, to: u64) -> f64 {
    curve
        .windows(2)
        .filter(|w| w[0].0 >= from && w[1].0 <= to)
        .map(|w| (w[1].0 - w[0].0) as f64 * (w[0].1 + w[1].1) / 2.0)
        .sum()
}

/// First iteration at which the curve reaches `threshold`.
pub fn to_threshold(curve: &Curve, threshold: f64) -> Option<u64> {
    curve.iter().find(|p| p.1 >= threshold).map(|p| p.0)
}

fn tail_mean(curve: &Curve, tail: usize) -> f64 {
    let n = tail.clamp(1, curve.len());
    curve[curve.len() - n..].iter().map(|p| p.1).sum::<f64>() / n as f64
}

/// The metrics of `transfer` against `scratch`; `None` if either curve is empty.
pub fn transfer_metrics(
    transfer: &Curve,
    scratch: &Curve,
    threshold: f64,
    tail: usize,
) -> Option<TransferMetrics> {
    let (t0, s0) = (transfer.first()?, scratch.first()?);
    let end = transfer.last()?.0.min(scratch.last()?.0);
    let start = t0.0.max(s0.0);
    let (at, as_) = (area(transfer, start, end), area(scratch, start, end));
    Some(TransferMetrics {
        jumpstart: t0.1 - s0.1,
        asymptotic_gain: tail_mean(transfer, tail) - tail_mean(scratch, tail),
        area_ratio: (as_ > 0.0).then(|| (at - as_) / as_),
        mean_gain: (end > start).then(|| (at - as_) / (end - start) as f64),
        transfer_to_threshold: to_threshold(transfer, threshold),
        scratch_to_threshold: to_threshold(scratch, threshold),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn metrics_match_hand_computed_values() {
        let scratch = [(0, 0.0), (10, 0.5), (20, 0.9), (30, 0.9)];
        let transfer = [(0, 0.4), (10, 0.8), (20, 0.95), (30, 1.0)];
        let m = transfer_metrics(&transfer, &scratch, 0.9, 2).unwrap();
        assert!((m.jumpstart - 0.4).abs() < 1e-12);
        // tails: (0.95 + 1.0)/2 − (0.9 + 0.9)/2
        assert!((m.asymptotic_gain - 0.075).abs() < 1e-12);
        // AUC scratch: 10·0.25 + 10·0.7 + 10·0.9 = 18.5; transfer: 6 + 8.75 + 9.75 = 24.5
        assert!((m.area_ratio.unwrap() - (24.5 - 18.5) / 18.5).abs() < 1e-12);
        assert!((m.mean_gain.unwrap() - (24.5 - 18.5) / 30.0).abs() < 1e-12);
        assert_eq!(
            (m.transfer_to_threshold, m.scratch_to_threshold),
            (Some(20), Some(20))
        );
        let never = transfer_metrics(&[(0, 0.1), (10, 0.2)], &scratch, 0.9, 1).unwrap();
        assert_eq!(never.transfer_to_threshold, None);
        assert!(transfer_metrics(&[], &scratch, 0.9, 1).is_none());
    }

    #[test]
    fn uneven_points_are_integrated_by_the_trapezoid_rule_not_counted() {
        // The same straight line sampled at 0, 1000 and at 0, 100, 200, 300, 500, 700, 1000: the same area.
        let coarse = [(0, 0.0), (1000, 1.0)];
        let fine: Vec<(u64, f64)> = [0, 100, 200, 300, 500, 700, 1000]
            .iter()
            .map(|&i| (i, i as f64 / 1000.0))
            .collect();
        assert!((area(&coarse, 0, 1000) - 500.0).abs() < 1e-9);
        assert!((area(&fine, 0, 1000) - 500.0).abs() < 1e-9);
        // A curve that jumps to 1 at 100 has almost twice that area; the fine grid sees it.
        let fast = [
            (0, 0.0),
            (100, 1.0),
            (200, 1.0),
            (300, 1.0),
            (500, 1.0),
            (700, 1.0),
            (1000, 1.0),
        ];
        let m = transfer_metrics(&fast, &fine, 0.9, 1).unwrap();
        assert!(
            (m.mean_gain.unwrap() - (950.0 - 500.0) / 1000.0).abs() < 1e-9,
            "{m:?}"
        );
        assert_eq!(
            (m.transfer_to_threshold, m.scratch_to_threshold),
            (Some(100), Some(1000))
        );
    }
}
