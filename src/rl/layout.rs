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

use super::inference::{C1, C2, H, P2};
use super::network::{shapes, Params};

/// `own`, from weights (or per-weight state) in tch's layout.
pub fn from_tch(tch: &Params) -> Params {
    let mut own = Params::zeros();
    from_tch_into(tch, &mut own);
    own
}

/// `from_tch` into `own`'s vectors.
pub fn from_tch_into(tch: &Params, own: &mut Params) {
    for (i, (shape, (src, dst))) in shapes().iter().zip(tch.0.iter().zip(own.0.iter_mut())).enumerate() {
        copy_own(i, &Tensor::from_slice(src).reshape(shape), dst);
    }
}

/// tch's layout, from `own`.
pub fn to_tch(own: &Params) -> Params {
    let mut tch = Params::zeros();
    for (i, (shape, (src, dst))) in shapes().iter().zip(own.0.iter().zip(tch.0.iter_mut())).enumerate() {
        with_blob(dst, shape, |t| {
            let mut view = own_view(i, t);
            view.copy_(&Tensor::from_slice(src).reshape(view.size()));
        });
    }
    tch
}

/// Parameter `index` (in `NAMES` order) of a tch network, seen in the own
/// layout: the permutations of the table above, as strides (no copy). The
/// one definition of the own layout: every conversion goes through it.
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
    assert_eq!(view.kind(), Kind::Float);
    with_blob(own, &view.size(), |t| {
        t.copy_(&view);
    });
}

/// Runs `f` on a CPU tensor of `shape` over `values` itself (for copying
/// into them), which lives only as long as the call.
fn with_blob(values: &mut [f32], shape: &[i64], f: impl FnOnce(&mut Tensor)) {
    assert_eq!(shape.iter().product::<i64>() as usize, values.len(), "a tensor of {shape:?} over {} values", values.len());
    // SAFETY: the tensor does not own the memory and is dropped before
    // this function returns, while `values` is mutably borrowed by it. `f`
    // gets it by reference; the views the callers in this file make of it
    // are dropped inside `f`.
    let mut t = unsafe { Tensor::from_blob(values.as_mut_ptr() as *const u8, shape, &[], Kind::Float, Device::Cpu) };
    f(&mut t);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rl::inference::{K1, K2};
    use crate::sim::observation::CHANNELS;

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
        assert_eq!(own.0[5][(q * C2 + oc) * H + h], tch.0[5][h * C2 * P2 + oc * P2 + q]);
        assert_eq!(own.0[7], tch.0[7]);
        assert_ne!(own, tch);
        assert_eq!(to_tch(&own), tch);
    }
}
