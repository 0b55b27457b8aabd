//! The gradient step of each backend (`backend:` in a spec or `--dqn`):
//! `rust`, xfer's own forward and backward pass over the occupied cells
//! (`backprop.rs`) and its RMSProp (`rmsprop.rs`), on the weights the
//! decision path holds; or `tch`, libtorch's autograd on the dense batch
//! and RMSProp in tensor ops, on a tch copy of the weights.
use tch::{Device, Kind, Tensor};

use super::arch::{Own, Params};
use super::backprop::Backprop;
use super::config::Backend;
use super::layout;
use super::network::QNetwork;
use super::replay::Transition;
use super::rmsprop::RmsProp;
use super::tch_net::TchNet;

/// A backend's working state, kept between steps so that a step allocates
/// no parameter-sized memory.
pub enum BackendStep {
    /// `backend: rust`: the gradient's buffers, and the gradient (own layout).
    Rust {
        backprop: Box<Backprop>,
        grads: Box<Params<Own>>,
    },
    /// `backend: tch`.
    Tch(Box<TchStep>),
}

impl BackendStep {
    pub fn new(backend: Backend) -> BackendStep {
        match backend {
            Backend::Rust => BackendStep::Rust {
                backprop: Box::default(),
                grads: Box::new(Params::zeros()),
            },
            Backend::Tch => BackendStep::Tch(Box::new(TchStep::new(Device::Cpu))),
        }
    }

    /// One RMSProp step of `net` (and `opt`'s state) on `batch`; returns the loss.
    pub fn step(&mut self, net: &mut QNetwork, opt: &mut RmsProp, batch: &[&Transition]) -> f64 {
        match self {
            BackendStep::Rust { backprop, grads } => {
                let loss = backprop.gradient(&mut net.inference(), batch, grads);
                opt.step(net.params_mut(), grads);
                loss
            }
            BackendStep::Tch(t) => t.step(net, opt, batch),
        }
    }
}

/// The `backend: tch` step: autograd on a `TchNet`, then RMSProp in tensor
/// ops (PyTorch's, whose f32 rounding, fused multiply-adds included,
/// `rmsprop.rs` does not reproduce) on the optimizer state held as tensors.
/// The tensors are the working copy: after each step the weights and state
/// are copied straight into the run's vectors (for decisions and
/// checkpoints, which hold them in the network's own layout: the copy reads
/// through `layout::own_view`), and they are reloaded from them only when the
/// weights changed elsewhere (an import, a resumed checkpoint). RMSProp's
/// temporaries live in buffers made once, so a step allocates no
/// parameter-sized memory.
pub struct TchStep {
    net: TchNet,
    square_avg: Vec<Tensor>,
    /// Two scratch tensors per parameter, shaped like it.
    scratch: Vec<[Tensor; 2]>,
    /// `QNetwork::version` of the weights the tensors hold.
    synced: Option<u64>,
}

impl TchStep {
    pub fn new(device: Device) -> TchStep {
        let net = TchNet::new(0, device);
        let scratch = net
            .variables()
            .iter()
            .map(|p| [p.zeros_like(), p.zeros_like()])
            .collect();
        TchStep {
            net,
            square_avg: Vec::new(),
            scratch,
            synced: None,
        }
    }

    /// One step on `batch`; returns the loss.
    pub fn step(&mut self, net: &mut QNetwork, opt: &mut RmsProp, batch: &[&Transition]) -> f64 {
        let device = self.net.var_store().device();
        if self.synced != Some(net.version()) {
            self.net.load(&net.tch_params());
            let square_avg = layout::to_tch(&opt.square_avg);
            self.square_avg = self
                .net
                .variables()
                .iter()
                .zip(square_avg.tensors())
                .map(|(p, sq)| Tensor::from_slice(sq).reshape(p.size()).to_device(device))
                .collect();
        }
        let (obs, actions, targets) = TchNet::batch(batch);
        let q =
            self.net
                .forward(&obs.to_device(device))
                .gather(1, &actions.to_device(device), false);
        let loss = (q - targets.to_device(device)).square().mean(Kind::Float);
        loss.backward();
        let variables = self.net.variables();
        tch::no_grad(|| {
            // sq·α + (g·(1−α))·g, then p − g / (√sq + ε) · lr: the same
            // operations in the same order as out-of-place tensor
            // arithmetic, each written into a scratch tensor instead.
            for ((mut p, sq), [a, b]) in variables
                .iter()
                .map(Tensor::shallow_clone)
                .zip(self.square_avg.iter_mut())
                .zip(self.scratch.iter_mut())
            {
                let g = p.grad();
                let _ = sq.g_mul_scalar_(opt.alpha);
                a.copy_(&g);
                let _ = a.g_mul_scalar_(1.0 - opt.alpha);
                let _ = sq.addcmul_(a, &g);
                let _ = sq.sqrt_out(b);
                let _ = b.g_add_scalar_(opt.eps);
                let _ = g.div_out(a, b);
                let _ = a.g_mul_scalar_(opt.lr);
                let _ = p.g_sub_(a);
                p.zero_grad();
            }
        });
        let weights = net.params_mut();
        for (i, (p, sq)) in variables.iter().zip(&self.square_avg).enumerate() {
            layout::copy_own(i, p, weights);
            layout::copy_own(i, sq, &mut opt.square_avg);
        }
        self.synced = Some(net.version());
        loss.double_value(&[])
    }
}
