//! The Q-network of the paper (Section 4.1): conv 32×6×6 stride 2 → conv
//! 64×3×3 stride 2 → fully connected 100 → 5 linear outputs (go; wait 1, 2,
//! 4, 8), leaky ReLU throughout, on the 3×18×26 observation grid.
//!
//! The weights live here, in plain vectors laid out as tch lays them out
//! (`Params`); whichever backend computes a gradient step reads them and
//! RMSProp updates them. A decision (batch 1) runs on `inference::Inference`,
//! a copy of the weights in its own layouts, refreshed lazily at the first
//! decision after they change (`weights_changed`, `import`).
use std::cell::{RefCell, RefMut};

use super::inference::{argmax, Inference, TchWeights};
use super::tch_net::TchNet;
use crate::sim::observation::Grid;

/// Outputs: one Q-value per action of `sim::Action::ALL`.
pub const OUTPUTS: i64 = 5;

/// The parameter tensors, sorted by name: the order of the optimizer state
/// and of checkpoints.
pub const NAMES: [&str; 8] = ["conv1.bias", "conv1.weight", "conv2.bias", "conv2.weight", "fc.bias", "fc.weight", "out.bias", "out.weight"];

/// Their shapes, in tch's layouts (`[out][in][ky][kx]`, `[out][in]`).
pub fn shapes() -> [Vec<i64>; 8] {
    [vec![32], vec![32, 3, 6, 6], vec![64], vec![64, 32, 3, 3], vec![100], vec![100, 64 * 3 * 5], vec![5], vec![5, 100]]
}

/// One value per parameter of the network (weights, gradients or optimizer
/// state), tensor by tensor in `NAMES` order, each in tch's layout.
#[derive(Clone, Debug, PartialEq)]
pub struct Params(pub [Vec<f32>; 8]);

impl Params {
    /// All zeros.
    pub fn zeros() -> Params {
        Params(shapes().map(|s| vec![0.0; s.iter().product::<i64>() as usize]))
    }

    /// The tensors as the decision and backprop paths borrow them.
    pub fn weights(&self) -> TchWeights<'_> {
        let [conv1_b, conv1_w, conv2_b, conv2_w, fc_b, fc_w, out_b, out_w] = &self.0;
        TchWeights { conv1_w, conv1_b, conv2_w, conv2_b, fc_w, fc_b, out_w, out_b }
    }

    /// (name, shape, values) per tensor, in `NAMES` order.
    pub fn named(&self) -> Vec<(String, Vec<i64>, Vec<f32>)> {
        NAMES.iter().zip(shapes()).zip(&self.0).map(|((n, s), v)| (n.to_string(), s, v.clone())).collect()
    }

    /// From (name, shape, values) per tensor; names and shapes must be the network's.
    pub fn from_named(tensors: &[(String, Vec<i64>, Vec<f32>)]) -> Result<Params, String> {
        if tensors.len() != NAMES.len() {
            return Err(format!("expected {} weight tensors, found {}", NAMES.len(), tensors.len()));
        }
        let mut out = Params::zeros();
        for (((name, shape), (tname, tshape, values)), dst) in NAMES.iter().zip(shapes()).zip(tensors).zip(out.0.iter_mut()) {
            if name != tname || shape != *tshape || values.len() != dst.len() {
                return Err(format!("weight `{tname}` {tshape:?} does not fit `{name}` {shape:?}"));
            }
            dst.copy_from_slice(values);
        }
        Ok(out)
    }
}

/// The Q-network: its weights and the decision path's copy of them.
pub struct QNetwork {
    params: Params,
    /// Counts the changes to `params` (for copies kept elsewhere).
    version: u64,
    decision: RefCell<Decision>,
}

/// The batch-1 path's copy of the weights and whether it is out of date.
struct Decision {
    net: Box<Inference>,
    stale: bool,
}

impl QNetwork {
    /// A freshly initialised network; `seed` fixes the initial weights
    /// (tch's default initialisation, drawn from torch's generator).
    pub fn new(seed: u64) -> QNetwork {
        QNetwork::from_params(TchNet::new(seed, tch::Device::Cpu).params())
    }

    /// A network with these weights.
    pub fn from_params(params: Params) -> QNetwork {
        QNetwork { params, version: 0, decision: RefCell::new(Decision { net: Box::new(Inference::new()), stale: true }) }
    }

    /// The weights.
    pub fn params(&self) -> &Params {
        &self.params
    }

    /// The weights, to change them; the decision path refreshes its copy
    /// before it is next used.
    pub fn params_mut(&mut self) -> &mut Params {
        self.weights_changed();
        self.version += 1;
        &mut self.params
    }

    /// Changes with every change to the weights.
    pub fn version(&self) -> u64 {
        self.version
    }

    /// Q-values of one observation, on the batch-1 path (see
    /// `inference.rs`): equal to tch's (`TchNet::q_values`) up to rounding.
    pub fn q_values(&self, grid: &Grid) -> [f32; OUTPUTS as usize] {
        self.inference().q_values(&grid.values)
    }

    /// The greedy action's index (lowest index on ties).
    pub fn greedy(&self, grid: &Grid) -> usize {
        argmax(&self.q_values(grid))
    }

    /// The decision path, up to date with the weights: what `backprop`
    /// runs its forward passes on.
    pub fn inference(&self) -> RefMut<'_, Inference> {
        let mut d = self.decision.borrow_mut();
        if d.stale {
            d.net.load(&self.params.weights());
            d.stale = false;
        }
        RefMut::map(d, |d| &mut *d.net)
    }

    /// Says the weights changed: the next decision refreshes the batch-1
    /// path's copy first.
    pub fn weights_changed(&self) {
        self.decision.borrow_mut().stale = true;
    }

    /// Copies the weights into the batch-1 path now (otherwise done at the
    /// next decision); no allocation.
    pub fn refresh_decision_path(&self) {
        drop(self.inference());
    }

    /// The weights as (name, shape, values), sorted by name.
    pub fn export(&self) -> Vec<(String, Vec<i64>, Vec<f32>)> {
        self.params.named()
    }

    /// Overwrites the weights with exported ones; names and shapes must match.
    pub fn import(&mut self, weights: &[(String, Vec<i64>, Vec<f32>)]) -> Result<(), String> {
        *self.params_mut() = Params::from_named(weights)?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shapes_follow_the_paper() {
        let net = QNetwork::new(0);
        let shapes: Vec<(String, Vec<i64>)> = net.export().into_iter().map(|(n, s, _)| (n, s)).collect();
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
        let mut bad = a.export();
        bad[1].1 = vec![32, 3, 36];
        assert!(c.import(&bad).unwrap_err().contains("does not fit"));
    }
}
