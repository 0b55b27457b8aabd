//! RMSProp (as in PyTorch, uncentred, no momentum) over the network's
//! weights in plain vectors, with its state in vectors that checkpoints
//! store, so a resumed run continues bit for bit. The `rust` backend's
//! update: `sq·α + (g·(1−α))·g`, `p − g / (√sq + ε) · lr` in f32, without
//! fused multiply-adds, in lane-independent loops, so any vector width gives
//! the same bits. (`backend: tch` updates with tensor ops instead, whose
//! rounding differs in the last bit: see `TchNet::step`.)
use super::network::Params;

/// The optimizer and its per-parameter running averages of squared gradients.
pub struct RmsProp {
    pub lr: f64,
    pub alpha: f64,
    pub eps: f64,
    /// One buffer per parameter tensor, in `network::NAMES` order.
    pub square_avg: Params,
}

impl RmsProp {
    /// Fresh state (zeros).
    pub fn new(lr: f64, alpha: f64, eps: f64) -> RmsProp {
        RmsProp { lr, alpha, eps, square_avg: Params::zeros() }
    }

    /// One update of `params` from `grads`.
    pub fn step(&mut self, params: &mut Params, grads: &Params) {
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
