//! The Q-network as a tch module: where the initial weights come from
//! (tch's default initialisation, drawn from torch's generator), the dense
//! reference forward pass, and the `tch` backend's gradient (libtorch's
//! autograd on the dense batch).
use tch::nn::{self, Module};
use tch::{Device, Kind, Tensor};

use super::layout;
use super::network::{Params, QNetwork, NAMES, OUTPUTS};
use super::replay::{fill, Transition};
use super::rmsprop::RmsProp;
use crate::sim::observation::{Grid, CHANNELS, COLS, ROWS};

/// The four layers in a tch variable store.
pub struct TchNet {
    vs: nn::VarStore,
    conv1: nn::Conv2D,
    conv2: nn::Conv2D,
    fc: nn::Linear,
    out: nn::Linear,
}

fn conv_out(size: i64, kernel: i64, stride: i64) -> i64 {
    (size - kernel) / stride + 1
}

impl TchNet {
    /// A freshly initialised network on `device`; `seed` fixes the weights.
    pub fn new(seed: u64, device: Device) -> TchNet {
        // torch's generator is global: seeding and drawing the initial
        // weights must not interleave with another thread doing the same.
        static INIT: std::sync::Mutex<()> = std::sync::Mutex::new(());
        let _guard = INIT.lock().unwrap_or_else(|p| p.into_inner());
        tch::manual_seed(seed as i64);
        let vs = nn::VarStore::new(device);
        let root = vs.root();
        let stride2 = nn::ConvConfig { stride: 2, ..Default::default() };
        let conv1 = nn::conv2d(&root / "conv1", CHANNELS as i64, 32, 6, stride2);
        let conv2 = nn::conv2d(&root / "conv2", 32, 64, 3, stride2);
        let (h, w) = (conv_out(conv_out(ROWS as i64, 6, 2), 3, 2), conv_out(conv_out(COLS as i64, 6, 2), 3, 2));
        let fc = nn::linear(&root / "fc", 64 * h * w, 100, Default::default());
        let out = nn::linear(&root / "out", 100, OUTPUTS, Default::default());
        TchNet { vs, conv1, conv2, fc, out }
    }

    /// A network on `device` holding `params`.
    pub fn with_params(params: &Params, device: Device) -> TchNet {
        let mut net = TchNet::new(0, device);
        net.load(params);
        net
    }

    /// Turns the network into f64 (a reference for rounding in tests).
    pub fn double(&mut self) {
        self.vs.double();
    }

    /// The variable store (for a bare tch optimizer in the benches).
    pub fn var_store(&self) -> &nn::VarStore {
        &self.vs
    }

    /// The variables sorted by name (`NAMES` order).
    pub fn variables(&self) -> Vec<Tensor> {
        let mut v: Vec<(String, Tensor)> = self.vs.variables().into_iter().collect();
        v.sort_by(|a, b| a.0.cmp(&b.0));
        debug_assert!(v.iter().map(|(n, _)| n.as_str()).eq(NAMES));
        v.into_iter().map(|(_, t)| t).collect()
    }

    /// Overwrites the weights.
    pub fn load(&mut self, params: &Params) {
        let device = self.vs.device();
        tch::no_grad(|| {
            for (mut t, values) in self.variables().into_iter().zip(&params.0) {
                let src = Tensor::from_slice(values).reshape(t.size()).to_device(device);
                t.copy_(&src);
            }
        });
    }

    /// The weights.
    pub fn params(&self) -> Params {
        let mut out = Params::zeros();
        for (t, dst) in self.variables().iter().zip(out.0.iter_mut()) {
            let n = dst.len();
            t.to_device(Device::Cpu).copy_data(dst, n);
        }
        out
    }

    /// Q-values for a batch `[B, 3, 18, 26]` → `[B, 5]`.
    pub fn forward(&self, x: &Tensor) -> Tensor {
        let h = self.conv1.forward(x).leaky_relu();
        let h = self.conv2.forward(&h).leaky_relu();
        let h = self.fc.forward(&h.flatten(1, -1)).leaky_relu();
        self.out.forward(&h)
    }

    /// Q-values of one observation.
    pub fn q_values(&self, grid: &Grid) -> [f32; OUTPUTS as usize] {
        let x = Tensor::from_slice(&grid.values).reshape([1, CHANNELS as i64, ROWS as i64, COLS as i64]).to_device(self.vs.device());
        let q = tch::no_grad(|| self.forward(&x)).to_device(Device::Cpu);
        let v: Vec<f32> = Vec::try_from(&q.reshape([OUTPUTS])).expect("q values");
        [v[0], v[1], v[2], v[3], v[4]]
    }

    /// A batch as dense tensors: observations `[n, 3, 18, 26]`, actions
    /// `[n, 1]` (int64), returns `[n, 1]`.
    pub fn batch(items: &[&Transition]) -> (Tensor, Tensor, Tensor) {
        let (n, size) = (items.len(), CHANNELS * ROWS * COLS);
        let mut obs = vec![0.0f32; n * size];
        for (b, t) in items.iter().enumerate() {
            fill(&t.cells, &mut obs[b * size..(b + 1) * size]);
        }
        let actions: Vec<i64> = items.iter().map(|t| t.action as i64).collect();
        let returns: Vec<f32> = items.iter().map(|t| t.ret).collect();
        (
            Tensor::from_slice(&obs).reshape([n as i64, CHANNELS as i64, ROWS as i64, COLS as i64]),
            Tensor::from_slice(&actions).reshape([n as i64, 1]),
            Tensor::from_slice(&returns).reshape([n as i64, 1]),
        )
    }

    /// The gradient of `mean((Q(s, a) − G)²)` over the batch (observations
    /// `[B, 3, 18, 26]`, actions `[B, 1]` int64, returns `[B, 1]`) at
    /// `params`, into `grads`; returns the loss.
    pub fn gradient(&mut self, params: &Params, batch: &(Tensor, Tensor, Tensor), grads: &mut Params) -> f64 {
        let loss = self.gradient_only(params, batch);
        for (mut t, dst) in self.variables().into_iter().zip(grads.0.iter_mut()) {
            let n = dst.len();
            t.grad().to_device(Device::Cpu).to_kind(Kind::Float).copy_data(dst, n);
            t.zero_grad();
        }
        loss
    }

    /// Loads `params` and leaves the batch's gradient in the variables' grads.
    fn gradient_only(&mut self, params: &Params, batch: &(Tensor, Tensor, Tensor)) -> f64 {
        self.load(params);
        let device = self.vs.device();
        let kind = self.variables()[0].kind();
        let (obs, actions, targets) = (batch.0.to_device(device).to_kind(kind), batch.1.to_device(device), batch.2.to_device(device).to_kind(kind));
        let q = self.forward(&obs).gather(1, &actions, false);
        let loss = (q - targets).square().mean(kind);
        loss.backward();
        loss.double_value(&[])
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
        let scratch = net.variables().iter().map(|p| [p.zeros_like(), p.zeros_like()]).collect();
        TchStep { net, square_avg: Vec::new(), scratch, synced: None }
    }

    /// One step on `batch`; returns the loss.
    pub fn step(&mut self, net: &mut QNetwork, opt: &mut RmsProp, batch: &[&Transition]) -> f64 {
        let device = self.net.vs.device();
        if self.synced != Some(net.version()) {
            self.net.load(&net.tch_params());
            let square_avg = layout::to_tch(&opt.square_avg);
            self.square_avg =
                self.net.variables().iter().zip(&square_avg.0).map(|(p, sq)| Tensor::from_slice(sq).reshape(p.size()).to_device(device)).collect();
        }
        let (obs, actions, targets) = TchNet::batch(batch);
        let q = self.net.forward(&obs.to_device(device)).gather(1, &actions.to_device(device), false);
        let loss = (q - targets.to_device(device)).square().mean(Kind::Float);
        loss.backward();
        let variables = self.net.variables();
        tch::no_grad(|| {
            // sq·α + (g·(1−α))·g, then p − g / (√sq + ε) · lr: the same
            // operations in the same order as out-of-place tensor
            // arithmetic, each written into a scratch tensor instead.
            for ((mut p, sq), [a, b]) in variables.iter().map(Tensor::shallow_clone).zip(self.square_avg.iter_mut()).zip(self.scratch.iter_mut()) {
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
            layout::copy_own(i, p, &mut weights.0[i]);
            layout::copy_own(i, sq, &mut opt.square_avg.0[i]);
        }
        self.synced = Some(net.version());
        loss.double_value(&[])
    }
}
