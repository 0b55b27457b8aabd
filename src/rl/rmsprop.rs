//! RMSProp (PyTorch's formula, uncentred, no momentum, no weight decay) over
//! the network's weights in plain vectors, with its state in vectors that
//! checkpoints store, so a resumed run continues bit for bit. The `rust`
//! backend's update: `sq·α + (g·(1−α))·g`, `p − g / (√sq + ε) · lr` in f32,
//! without fused multiply-adds, in lane-independent loops, so any vector
//! width gives the same bits. torch's `RMSprop` rounds the same formula
//! differently (a fused multiply-add, `p + (−lr·g) / avg`, a square root that
//! is not correctly rounded): `tests/backprop.rs` pins where the two agree
//! to the bit and how far apart they may be elsewhere. (`backend: tch`
//! updates with tensor ops of its own: see `backend::TchStep`.)
use super::arch::{Own, Params};
use super::isa::{multiversion, Isa};

/// The optimizer and its per-parameter running averages of squared gradients.
pub struct RmsProp {
    pub lr: f64,
    pub alpha: f64,
    pub eps: f64,
    /// One buffer per parameter tensor, in `arch::NAMES` order and in
    /// the weights' layout (the network's own, `layout.rs`): the update is
    /// element-wise, so any layout shared by weights, gradients and state
    /// gives the same bits.
    pub square_avg: Params<Own>,
}

impl RmsProp {
    /// Fresh state (zeros).
    pub fn new(lr: f64, alpha: f64, eps: f64) -> RmsProp {
        RmsProp {
            lr,
            alpha,
            eps,
            square_avg: Params::zeros(),
        }
    }

    /// One update of `params` from `grads`, on the widest vectors the CPU
    /// has (every variant gives the same bits: each lane is independent, and
    /// IEEE square roots and divisions are exact in any width).
    pub fn step(&mut self, params: &mut Params<Own>, grads: &Params<Own>) {
        self.step_on_isa(params, grads, Isa::Best)
    }

    multiversion!(
        /// `step`, on the instruction sets `isa` allows.
        pub fn step_on_isa(&mut self: RmsProp, params: &mut Params<Own>, grads: &Params<Own>) = step_on
    );

    #[inline(always)]
    fn step_on(&mut self, params: &mut Params<Own>, grads: &Params<Own>) {
        let (alpha, keep, eps, lr) = (
            self.alpha as f32,
            (1.0 - self.alpha) as f32,
            self.eps as f32,
            self.lr as f32,
        );
        for ((p, g), sq) in params
            .tensors_mut()
            .into_iter()
            .zip(grads.tensors())
            .zip(self.square_avg.tensors_mut())
        {
            for ((p, &g), sq) in p.iter_mut().zip(g).zip(sq.iter_mut()) {
                let s = *sq * alpha + (g * keep) * g;
                *sq = s;
                *p -= g / (s.sqrt() + eps) * lr;
            }
        }
    }
}
