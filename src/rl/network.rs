//! The Q-network of the paper (Section 4.1): conv 32×6×6 stride 2 → conv
//! 64×3×3 stride 2 → fully connected 100 → 5 linear outputs (go; wait 1, 2,
//! 4, 8), leaky ReLU throughout, on the 3×18×26 observation grid.
//!
//! tch runs the batches of the gradient step; a decision (batch 1) runs on
//! `inference::Inference`, a copy of the weights refreshed lazily at the
//! first decision after they change (`weights_changed`, `import`).
use std::cell::RefCell;

use tch::nn::{self, Module};
use tch::{Device, Kind, Tensor};

use super::inference::{argmax, Inference, TchWeights};
use crate::sim::observation::{Grid, CHANNELS, COLS, ROWS};

/// Outputs: one Q-value per action of `sim::Action::ALL`.
pub const OUTPUTS: i64 = 5;

/// The Q-network and the variables it owns.
pub struct QNetwork {
    pub vs: nn::VarStore,
    conv1: nn::Conv2D,
    conv2: nn::Conv2D,
    fc: nn::Linear,
    out: nn::Linear,
    decision: RefCell<Decision>,
}

/// The batch-1 path's copy of the weights and whether it is out of date.
struct Decision {
    net: Box<Inference>,
    /// The eight tensors as tch lays them out, reused on every refresh.
    raw: [Vec<f32>; 8],
    stale: bool,
}

fn conv_out(size: i64, kernel: i64, stride: i64) -> i64 {
    (size - kernel) / stride + 1
}

impl QNetwork {
    /// A freshly initialised network; `seed` fixes the initial weights.
    pub fn new(seed: u64) -> QNetwork {
        // torch's generator is global: seeding and drawing the initial
        // weights must not interleave with another thread doing the same.
        static INIT: std::sync::Mutex<()> = std::sync::Mutex::new(());
        let _guard = INIT.lock().unwrap_or_else(|p| p.into_inner());
        tch::manual_seed(seed as i64);
        let vs = nn::VarStore::new(Device::Cpu);
        let root = vs.root();
        let stride2 = nn::ConvConfig { stride: 2, ..Default::default() };
        let conv1 = nn::conv2d(&root / "conv1", CHANNELS as i64, 32, 6, stride2);
        let conv2 = nn::conv2d(&root / "conv2", 32, 64, 3, stride2);
        let (h, w) = (conv_out(conv_out(ROWS as i64, 6, 2), 3, 2), conv_out(conv_out(COLS as i64, 6, 2), 3, 2));
        let fc = nn::linear(&root / "fc", 64 * h * w, 100, Default::default());
        let out = nn::linear(&root / "out", 100, OUTPUTS, Default::default());
        let decision = Decision { net: Box::new(Inference::new()), raw: TchWeights::SIZES.map(|n| vec![0.0; n]), stale: true };
        QNetwork { vs, conv1, conv2, fc, out, decision: RefCell::new(decision) }
    }

    /// Q-values for a batch `[B, 3, 18, 26]` → `[B, 5]`.
    pub fn forward(&self, x: &Tensor) -> Tensor {
        let h = self.conv1.forward(x).leaky_relu();
        let h = self.conv2.forward(&h).leaky_relu();
        let h = self.fc.forward(&h.flatten(1, -1)).leaky_relu();
        self.out.forward(&h)
    }

    /// Q-values of one observation, on the batch-1 path (see
    /// `inference.rs`): equal to `q_values_tch` up to rounding.
    pub fn q_values(&self, grid: &Grid) -> [f32; OUTPUTS as usize] {
        let mut d = self.decision.borrow_mut();
        if d.stale {
            self.refresh(&mut d);
        }
        d.net.q_values(&grid.values)
    }

    /// The greedy action's index (lowest index on ties).
    pub fn greedy(&self, grid: &Grid) -> usize {
        argmax(&self.q_values(grid))
    }

    /// Q-values of one observation computed by tch, the reference for the
    /// batch-1 path.
    pub fn q_values_tch(&self, grid: &Grid) -> [f32; OUTPUTS as usize] {
        let x = Tensor::from_slice(&grid.values).reshape([1, CHANNELS as i64, ROWS as i64, COLS as i64]);
        let q = tch::no_grad(|| self.forward(&x));
        let v: Vec<f32> = Vec::try_from(&q.reshape([OUTPUTS])).expect("q values");
        [v[0], v[1], v[2], v[3], v[4]]
    }

    /// The greedy action by tch (lowest index on ties).
    pub fn greedy_tch(&self, grid: &Grid) -> usize {
        argmax(&self.q_values_tch(grid))
    }

    /// Says the weights changed (a gradient step): the next decision
    /// refreshes the batch-1 path's copy first.
    pub fn weights_changed(&self) {
        self.decision.borrow_mut().stale = true;
    }

    /// Copies the weights into the batch-1 path now (otherwise done at the
    /// next decision); no allocation.
    pub fn refresh_decision_path(&self) {
        self.refresh(&mut self.decision.borrow_mut());
    }

    fn refresh(&self, d: &mut Decision) {
        let bias = |l: &Option<Tensor>| l.as_ref().expect("layer has a bias").shallow_clone();
        let tensors = [
            self.conv1.ws.shallow_clone(),
            bias(&self.conv1.bs),
            self.conv2.ws.shallow_clone(),
            bias(&self.conv2.bs),
            self.fc.ws.shallow_clone(),
            bias(&self.fc.bs),
            self.out.ws.shallow_clone(),
            bias(&self.out.bs),
        ];
        for (t, buf) in tensors.iter().zip(d.raw.iter_mut()) {
            let n = buf.len();
            t.copy_data(buf, n);
        }
        let [conv1_w, conv1_b, conv2_w, conv2_b, fc_w, fc_b, out_w, out_b] = &d.raw;
        let w = TchWeights { conv1_w, conv1_b, conv2_w, conv2_b, fc_w, fc_b, out_w, out_b };
        d.net.load(&w);
        d.stale = false;
    }

    /// Trainable parameters sorted by name: a fixed order for the optimizer
    /// state and checkpoints.
    pub fn parameters(&self) -> Vec<(String, Tensor)> {
        let mut v: Vec<(String, Tensor)> = self.vs.variables().into_iter().collect();
        v.sort_by(|a, b| a.0.cmp(&b.0));
        v
    }

    /// The weights as (name, shape, values), sorted by name.
    pub fn export(&self) -> Vec<(String, Vec<i64>, Vec<f32>)> {
        self.parameters()
            .into_iter()
            .map(|(name, t)| {
                let values: Vec<f32> = Vec::try_from(&t.detach().to_kind(Kind::Float).flatten(0, -1)).expect("f32 tensor");
                (name, t.size(), values)
            })
            .collect()
    }

    /// Overwrites the weights with exported ones; names and shapes must match.
    pub fn import(&mut self, weights: &[(String, Vec<i64>, Vec<f32>)]) -> Result<(), String> {
        let params = self.parameters();
        if params.len() != weights.len() {
            return Err(format!("expected {} weight tensors, found {}", params.len(), weights.len()));
        }
        for ((name, t), (wname, shape, values)) in params.into_iter().zip(weights) {
            if &name != wname || t.size() != *shape {
                return Err(format!("weight `{wname}` {shape:?} does not fit `{name}` {:?}", t.size()));
            }
            let src = Tensor::from_slice(values).reshape(shape.as_slice());
            tch::no_grad(|| {
                let mut t = t;
                t.copy_(&src);
            });
        }
        self.weights_changed();
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shapes_follow_the_paper() {
        let net = QNetwork::new(0);
        let q = net.forward(&Tensor::zeros([2, 3, 18, 26], (Kind::Float, Device::Cpu)));
        assert_eq!(q.size(), vec![2, 5]);
        let shapes: Vec<(String, Vec<i64>)> = net.parameters().into_iter().map(|(n, t)| (n, t.size())).collect();
        assert!(shapes.contains(&("conv1.weight".into(), vec![32, 3, 6, 6])));
        assert!(shapes.contains(&("conv2.weight".into(), vec![64, 32, 3, 3])));
        assert!(shapes.contains(&("fc.weight".into(), vec![100, 64 * 3 * 5])));
        assert!(shapes.contains(&("out.weight".into(), vec![5, 100])));
    }

    #[test]
    fn same_seed_same_weights_and_import_round_trips() {
        let a = QNetwork::new(3);
        let b = QNetwork::new(3);
        assert_eq!(a.export(), b.export());
        let mut c = QNetwork::new(4);
        assert_ne!(a.export(), c.export());
        c.import(&a.export()).unwrap();
        assert_eq!(a.export(), c.export());
    }
}
