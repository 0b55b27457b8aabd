//! The Q-network (`arch.rs`) as a tch module, in tch's layout: where the
//! initial weights come from (tch's default initialisation, drawn from
//! torch's generator), the dense reference forward pass, and libtorch's
//! autograd on the dense batch (the reference for `backprop.rs`, and the
//! network the `tch` backend steps: `backend.rs`).
use tch::nn::{self, Module};
use tch::{Device, Kind, Tensor};

use super::arch::{shapes, Params, Tch, A, C1, C2, FC_IN, H, K1, K2, NAMES, STRIDE};
use super::replay::{fill, Transition};
use crate::sim::observation::{Grid, CHANNELS, COLS, ROWS};

/// The four layers in a tch variable store.
pub struct TchNet {
    vs: nn::VarStore,
    conv1: nn::Conv2D,
    conv2: nn::Conv2D,
    fc: nn::Linear,
    out: nn::Linear,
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
        let stride = nn::ConvConfig {
            stride: STRIDE as i64,
            ..Default::default()
        };
        let conv1 = nn::conv2d(
            &root / "conv1",
            CHANNELS as i64,
            C1 as i64,
            K1 as i64,
            stride,
        );
        let conv2 = nn::conv2d(&root / "conv2", C1 as i64, C2 as i64, K2 as i64, stride);
        let fc = nn::linear(&root / "fc", FC_IN as i64, H as i64, Default::default());
        let out = nn::linear(&root / "out", H as i64, A as i64, Default::default());
        let net = TchNet {
            vs,
            conv1,
            conv2,
            fc,
            out,
        };
        debug_assert!(
            net.variables().iter().map(Tensor::size).eq(shapes()),
            "the tch module's shapes are `arch::SHAPES`"
        );
        net
    }

    /// A network on `device` holding `params`.
    pub fn with_params(params: &Params<Tch>, device: Device) -> TchNet {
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
    pub fn load(&mut self, params: &Params<Tch>) {
        let device = self.vs.device();
        tch::no_grad(|| {
            for (mut t, values) in self.variables().into_iter().zip(params.tensors()) {
                let src = Tensor::from_slice(values)
                    .reshape(t.size())
                    .to_device(device);
                t.copy_(&src);
            }
        });
    }

    /// The weights.
    pub fn params(&self) -> Params<Tch> {
        let mut out = Params::zeros();
        for (t, dst) in self.variables().iter().zip(out.tensors_mut()) {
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
    pub fn q_values(&self, grid: &Grid) -> [f32; A] {
        let x = Tensor::from_slice(&grid.values)
            .reshape([1, CHANNELS as i64, ROWS as i64, COLS as i64])
            .to_device(self.vs.device());
        let q = tch::no_grad(|| self.forward(&x)).to_device(Device::Cpu);
        let mut out = [0.0; A];
        q.reshape([A as i64]).copy_data(&mut out, A);
        out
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
    pub fn gradient(
        &mut self,
        params: &Params<Tch>,
        batch: &(Tensor, Tensor, Tensor),
        grads: &mut Params<Tch>,
    ) -> f64 {
        let loss = self.gradient_only(params, batch);
        for (mut t, dst) in self.variables().into_iter().zip(grads.tensors_mut()) {
            let n = dst.len();
            t.grad()
                .to_device(Device::Cpu)
                .to_kind(Kind::Float)
                .copy_data(dst, n);
            t.zero_grad();
        }
        loss
    }

    /// Loads `params` and leaves the batch's gradient in the variables' grads.
    fn gradient_only(&mut self, params: &Params<Tch>, batch: &(Tensor, Tensor, Tensor)) -> f64 {
        self.load(params);
        let device = self.vs.device();
        let kind = self.variables()[0].kind();
        let (obs, actions, targets) = (
            batch.0.to_device(device).to_kind(kind),
            batch.1.to_device(device),
            batch.2.to_device(device).to_kind(kind),
        );
        let q = self.forward(&obs).gather(1, &actions, false);
        let loss = (q - targets).square().mean(kind);
        loss.backward();
        loss.double_value(&[])
    }
}
