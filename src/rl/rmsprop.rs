//! RMSProp (as in PyTorch, uncentred, no momentum) over the network's
//! weights in plain vectors, with its state in vectors that checkpoints
//! store, so a resumed run continues bit for bit. The `rust` backend's
//! update: `sq·α + (g·(1−α))·g`, `p − g / (√sq + ε) · lr` in f32, without
//! fused multiply-adds, in lane-independent loops, so any vector width gives
//! the same bits. (`backend: tch` updates with tensor ops instead, whose
//! rounding differs in the last bit: see `TchStep`.)
use super::isa::{multiversion, Isa};
use super::network::Params;

/// The optimizer and its per-parameter running averages of squared gradients.
pub struct RmsProp {
    pub lr: f64,
    pub alpha: f64,
    pub eps: f64,
    /// One buffer per parameter tensor, in `network::NAMES` order and in
    /// the weights' layout (the network's own, `layout.rs`): the update is
    /// element-wise, so any layout shared by weights, gradients and state
    /// gives the same bits.
    pub square_avg: Params,
}

impl RmsProp {
    /// Fresh state (zeros).
    pub fn new(lr: f64, alpha: f64, eps: f64) -> RmsProp {
        RmsProp { lr, alpha, eps, square_avg: Params::zeros() }
    }

    /// One update of `params` from `grads`, on the widest vectors the CPU
    /// has (every variant gives the same bits: each lane is independent, and
    /// IEEE square roots and divisions are exact in any width).
    pub fn step(&mut self, params: &mut Params, grads: &Params) {
        self.step_on_isa(params, grads, Isa::Best)
    }

    multiversion!(
        /// `step`, on the instruction sets `isa` allows.
        pub fn step_on_isa(&mut self: RmsProp, params: &mut Params, grads: &Params) = step_on
    );

    #[inline(always)]
    fn step_on(&mut self, params: &mut Params, grads: &Params) {
        let (alpha, keep, eps, lr) = (self.alpha as f32, (1.0 - self.alpha) as f32, self.eps as f32, self.lr as f32);
        for ((p, g), sq) in params.0.iter_mut().zip(&grads.0).zip(self.square_avg.0.iter_mut()) {
            for ((p, &g), sq) in p.iter_mut().zip(g).zip(sq.iter_mut()) {
                let s = *sq * alpha + (g * keep) * g;
                *sq = s;
                *p -= g / (s.sqrt() + eps) * lr;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    #[test]
    fn every_vector_width_gives_the_same_bits() {
        let mut rng = Rng::new(4);
        let mut fill = |scale: f64| {
            let mut p = Params::zeros();
            for v in p.0.iter_mut().flatten() {
                *v = (rng.normal() * scale) as f32;
            }
            p
        };
        let (mut wide, grads) = (fill(0.1), fill(0.01));
        let mut narrow = wide.clone();
        let (mut a, mut b) = (RmsProp::new(5e-4, 0.95, 0.01), RmsProp::new(5e-4, 0.95, 0.01));
        for _ in 0..3 {
            a.step(&mut wide, &grads);
            b.step_on_isa(&mut narrow, &grads, Isa::Baseline);
        }
        assert_ne!(wide, fill(0.0), "the update moved nothing");
        let bits = |p: &Params| p.0.iter().flatten().map(|v| v.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&wide), bits(&narrow));
        assert_eq!(bits(&a.square_avg), bits(&b.square_avg));
    }
}
