//! The Q-network (`arch.rs`) as the rest of xfer uses it: its weights in
//! plain vectors (`Params<Own>`) in the network's own layout (`layout.rs`),
//! inside the decision path (`inference::Inference`), which computes on them
//! directly: a decision, the `rust` backend's gradient and RMSProp read and
//! write the same vectors, and the constant fields derived from them are
//! refreshed lazily at the first decision after they change. Exports,
//! checkpoints and the `tch` backend see tch's layout (`Params<Tch>`).
use std::cell::{Ref, RefCell, RefMut};

use super::arch::{Own, Params, Tch, A};
use super::inference::{argmax, Inference};
use super::layout;
use super::tch_net::TchNet;
use crate::sim::observation::Grid;

/// The Q-network: its weights, held by the decision path.
pub struct QNetwork {
    /// Counts the changes to the weights (for copies kept elsewhere).
    version: u64,
    decision: RefCell<Decision>,
}

/// The batch-1 path with the weights, and whether its constant fields are
/// out of date.
struct Decision {
    net: Box<Inference>,
    stale: bool,
}

impl QNetwork {
    /// A freshly initialised network; `seed` fixes the initial weights
    /// (tch's default initialisation, drawn from torch's generator).
    pub fn new(seed: u64) -> QNetwork {
        QNetwork::from_params(layout::from_tch(
            &TchNet::new(seed, tch::Device::Cpu).params(),
        ))
    }

    /// A network with these weights (own layout).
    pub fn from_params(params: Params<Own>) -> QNetwork {
        QNetwork {
            version: 0,
            decision: RefCell::new(Decision {
                net: Box::new(Inference::with_weights(params)),
                stale: false,
            }),
        }
    }

    /// The weights (own layout).
    pub fn params(&self) -> Ref<'_, Params<Own>> {
        Ref::map(self.decision.borrow(), |d| d.net.weights())
    }

    /// The weights (own layout), to change them; the decision path
    /// refreshes its constant fields before it is next used.
    pub fn params_mut(&mut self) -> &mut Params<Own> {
        self.version += 1;
        let d = self.decision.get_mut();
        d.stale = true;
        d.net.weights_mut()
    }

    /// The weights in tch's layout.
    pub fn tch_params(&self) -> Params<Tch> {
        layout::to_tch(&self.params())
    }

    /// Changes with every change to the weights.
    pub fn version(&self) -> u64 {
        self.version
    }

    /// Q-values of one observation, on the batch-1 path (see
    /// `inference.rs`): equal to tch's (`TchNet::q_values`) up to rounding.
    pub fn q_values(&self, grid: &Grid) -> [f32; A] {
        self.inference().q_values(&grid.values)
    }

    /// The greedy action's index (lowest index on ties).
    pub fn greedy(&self, grid: &Grid) -> usize {
        argmax(&self.q_values(grid))
    }

    /// The decision path, up to date with the weights: what `backprop`
    /// runs its forward passes on (`Backprop::gradient`).
    pub fn inference(&self) -> RefMut<'_, Inference> {
        let mut d = self.decision.borrow_mut();
        if d.stale {
            d.net.refresh();
            d.stale = false;
        }
        RefMut::map(d, |d| &mut *d.net)
    }

    /// Brings the decision path up to date now (otherwise done at the
    /// next decision); no allocation.
    pub fn refresh_decision_path(&self) {
        drop(self.inference());
    }

    /// The weights as (name, shape, values) in tch's layout, sorted by name.
    pub fn export(&self) -> Vec<(String, Vec<i64>, Vec<f32>)> {
        self.tch_params().named()
    }

    /// Overwrites the weights with exported ones; names and shapes must match.
    pub fn import(&mut self, weights: &[(String, Vec<i64>, Vec<f32>)]) -> Result<(), String> {
        let tch = Params::<Tch>::from_named(weights)?;
        layout::from_tch_into(&tch, self.params_mut());
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shapes_follow_the_paper() {
        let net = QNetwork::new(0);
        let shapes: Vec<(String, Vec<i64>)> =
            net.export().into_iter().map(|(n, s, _)| (n, s)).collect();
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
