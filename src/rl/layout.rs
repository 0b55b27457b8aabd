//! The two layouts of the network's weights and the exact permutations
//! between them: tch's (checkpoints, exports, the `tch` backend) and the
//! network's own, which the Rust paths compute in (the decision path, the
//! `rust` backend's gradient and RMSProp).
//!
//! | tensor | tch | own |
//! |---|---|---|
//! | `conv1.weight` | `[oc][ic][ky][kx]` | `[ic][ky][kx][oc]` |
//! | `conv2.weight` | `[oc][ic][k]` | `[k][ic][oc]` |
//! | `fc.weight` | `[h][oc·P2 + q]` | `[q][oc][h]` |
//! | `out.weight`, the biases | as tch | as tch |
//!
//! The own layout puts, for each input an occupied cell or a moved conv2
//! output contributes, the weights it multiplies next to each other, so the
//! sparse forward pass and the gradient run along contiguous rows. Keeping
//! the weights in it (and RMSProp's state, element-wise, in the same) means
//! no step re-lays them out; only checkpoints and the `tch` backend do.
use tch::{Device, Kind, Tensor};

use super::inference::{transpose, C1, C2, FC_IN, H, K1, K2, P2};
use super::network::Params;
use crate::sim::observation::CHANNELS;

/// `own`, from weights (or per-weight state) in tch's layout.
pub fn from_tch(tch: &Params) -> Params {
    let mut own = Params::zeros();
    from_tch_into(tch, &mut own);
    own
}

/// `from_tch` into `own`, allocating nothing.
pub fn from_tch_into(tch: &Params, own: &mut Params) {
    let [b1, w1, b2, w2, b3, w3, b4, w4] = &tch.0;
    let [ob1, ow1, ob2, ow2, ob3, ow3, ob4, ow4] = &mut own.0;
    for (src, dst) in [(b1, ob1), (b2, ob2), (b3, ob3), (b4, ob4), (w4, ow4)] {
        dst.copy_from_slice(src);
    }
    transpose(w1, C1, CHANNELS * K1 * K1, |k| k, ow1);
    transpose(w2, C2, C1 * K2 * K2, |j| (j % (K2 * K2)) * C1 + j / (K2 * K2), ow2);
    transpose(w3, H, FC_IN, |j| (j % P2) * C2 + j / P2, ow3);
}

/// Parameter `index` (in `NAMES` order) of a tch network, seen in the own
/// layout: the same permutations as `from_tch`, as strides (no copy).
pub fn own_view(index: usize, t: &Tensor) -> Tensor {
    let (c1, c2, p2, h) = (C1 as i64, C2 as i64, P2 as i64, H as i64);
    match index {
        // [oc][ic·ky·kx] → [ic·ky·kx][oc].
        1 => t.view([c1, -1]).tr(),
        // [oc][ic][k] → [k][ic][oc].
        3 => t.view([c2, c1, -1]).permute([2, 1, 0]),
        // [h][oc][q] → [q][oc][h].
        5 => t.view([h, c2, p2]).permute([2, 1, 0]),
        _ => t.shallow_clone(),
    }
}

/// Copies parameter `index` of a tch network (on any device) into `own`,
/// in the own layout, in one pass.
pub fn copy_own(index: usize, t: &Tensor, own: &mut [f32]) {
    let view = own_view(index, t);
    assert_eq!(view.numel(), own.len(), "parameter {index} has {} values, its vector {}", view.numel(), own.len());
    assert_eq!(view.kind(), Kind::Float);
    // SAFETY: the tensor borrows `own` for this statement only and is
    // dropped before `own` can be touched again; sizes are checked above.
    let mut dst = unsafe { Tensor::from_blob(own.as_mut_ptr() as *const u8, &view.size(), &[], Kind::Float, Device::Cpu) };
    dst.copy_(&view);
}

/// tch's layout, from `own`.
pub fn to_tch(own: &Params) -> Params {
    let mut tch = Params::zeros();
    let [b1, w1, b2, w2, b3, w3, b4, w4] = &own.0;
    let [tb1, tw1, tb2, tw2, tb3, tw3, tb4, tw4] = &mut tch.0;
    for (src, dst) in [(b1, tb1), (b2, tb2), (b3, tb3), (b4, tb4), (w4, tw4)] {
        dst.copy_from_slice(src);
    }
    transpose(w1, CHANNELS * K1 * K1, C1, |j| j, tw1);
    // [k][ic][oc] → [oc][ic][k].
    for k in 0..K2 * K2 {
        for ic in 0..C1 {
            for oc in 0..C2 {
                tw2[(oc * C1 + ic) * K2 * K2 + k] = w2[(k * C1 + ic) * C2 + oc];
            }
        }
    }
    // [q][oc][h] → [h][oc·P2 + q].
    for q in 0..P2 {
        for oc in 0..C2 {
            for h in 0..H {
                tw3[h * FC_IN + oc * P2 + q] = w3[(q * C2 + oc) * H + h];
            }
        }
    }
    tch
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every value lands where the table says, and the two maps are inverse.
    #[test]
    fn the_permutations_follow_the_table_and_invert_each_other() {
        let mut tch = Params::zeros();
        for (t, v) in tch.0.iter_mut().enumerate() {
            for (i, x) in v.iter_mut().enumerate() {
                *x = (t * 1_000_000 + i) as f32;
            }
        }
        let own = from_tch(&tch);
        let (ic, ky, kx, oc) = (2, 5, 1, 17);
        assert_eq!(own.0[1][((ic * K1 + ky) * K1 + kx) * C1 + oc], tch.0[1][((oc * CHANNELS + ic) * K1 + ky) * K1 + kx]);
        let (k, ic, oc) = (7, 30, 41);
        assert_eq!(own.0[3][(k * C1 + ic) * C2 + oc], tch.0[3][(oc * C1 + ic) * K2 * K2 + k]);
        let (q, oc, h) = (11, 63, 99);
        assert_eq!(own.0[5][(q * C2 + oc) * H + h], tch.0[5][h * FC_IN + oc * P2 + q]);
        assert_eq!(own.0[7], tch.0[7]);
        assert_ne!(own, tch);
        assert_eq!(to_tch(&own), tch);
    }

    /// `copy_own` reads a tch tensor exactly as `from_tch` permutes.
    #[test]
    fn copying_through_the_own_view_equals_from_tch() {
        let mut tch = Params::zeros();
        for (t, v) in tch.0.iter_mut().enumerate() {
            for (i, x) in v.iter_mut().enumerate() {
                *x = (t * 1_000_000 + i) as f32;
            }
        }
        let shapes = crate::rl::network::shapes();
        let mut own = Params::zeros();
        for (i, v) in tch.0.iter().enumerate() {
            copy_own(i, &Tensor::from_slice(v).reshape(&shapes[i]), &mut own.0[i]);
        }
        assert_eq!(own, from_tch(&tch));
    }
}
