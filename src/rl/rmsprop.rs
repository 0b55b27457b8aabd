//! RMSProp (as in PyTorch, uncentred, no momentum) with its state in plain
//! tensors that checkpoints store, so a resumed run continues bit for bit.
use tch::Tensor;

/// The optimizer and its per-parameter running averages of squared gradients.
pub struct RmsProp {
    pub lr: f64,
    pub alpha: f64,
    pub eps: f64,
    /// One buffer per parameter, in the network's sorted parameter order.
    pub square_avg: Vec<Tensor>,
}

impl RmsProp {
    /// Fresh state (zeros) for `params`.
    pub fn new(params: &[(String, Tensor)], lr: f64, alpha: f64, eps: f64) -> RmsProp {
        let square_avg = params.iter().map(|(_, p)| p.zeros_like()).collect();
        RmsProp { lr, alpha, eps, square_avg }
    }

    /// One update from the gradients in `params`, which it then zeroes.
    pub fn step(&mut self, params: &mut [(String, Tensor)]) {
        tch::no_grad(|| {
            for ((_, p), sq) in params.iter_mut().zip(self.square_avg.iter_mut()) {
                let g = p.grad();
                if !g.defined() {
                    continue;
                }
                let _ = sq.g_mul_scalar_(self.alpha);
                let _ = sq.addcmul_(&(&g * (1.0 - self.alpha)), &g);
                let denom = sq.sqrt() + self.eps;
                let _ = p.g_sub_(&(&g / denom * self.lr));
                p.zero_grad();
            }
        });
    }
}
