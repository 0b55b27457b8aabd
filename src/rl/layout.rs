//! The two layouts of the network's weights (`arch::Own`, `arch::Tch`) and
//! the exact permutations between them: tch's (checkpoints, exports, the
//! `tch` backend) and the network's own, which the Rust paths compute in
//! (the decision path, the `rust` backend's gradient and RMSProp). The one
//! place where values cross from one layout to the other.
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

use super::arch::{shapes, Own, Params, Tch, C1, C2, H, P2};

/// `own`, from weights (or per-weight state) in tch's layout.
pub fn from_tch(tch: &Params<Tch>) -> Params<Own> {
    let mut own = Params::zeros();
    from_tch_into(tch, &mut own);
    own
}

/// `from_tch` into `own`'s vectors.
pub fn from_tch_into(tch: &Params<Tch>, own: &mut Params<Own>) {
    for (i, shape) in shapes().iter().enumerate() {
        copy_own(
            i,
            &Tensor::from_slice(&tch.tensors()[i]).reshape(shape),
            own,
        );
    }
}

/// tch's layout, from `own`.
pub fn to_tch(own: &Params<Own>) -> Params<Tch> {
    let mut tch = Params::zeros();
    for (i, (shape, dst)) in shapes().iter().zip(tch.tensors_mut()).enumerate() {
        with_blob(dst, shape, |t| {
            let mut view = own_view(i, t);
            view.copy_(&Tensor::from_slice(&own.tensors()[i]).reshape(view.size()));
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

/// Copies parameter `index` of a tch network (a tensor in tch's layout, on
/// any device) into tensor `index` of `own`, in the own layout, in one pass.
pub fn copy_own(index: usize, t: &Tensor, own: &mut Params<Own>) {
    let view = own_view(index, t);
    assert_eq!(view.kind(), Kind::Float);
    with_blob(own.tensor_mut(index), &view.size(), |t| {
        t.copy_(&view);
    });
}

/// Runs `f` on a CPU tensor of `shape` over `values` itself (for copying
/// into them), which lives only as long as the call.
fn with_blob(values: &mut [f32], shape: &[i64], f: impl FnOnce(&mut Tensor)) {
    assert_eq!(
        shape.iter().product::<i64>() as usize,
        values.len(),
        "a tensor of {shape:?} over {} values",
        values.len()
    );
    // SAFETY: the tensor does not own the memory and is dropped before
    // this function returns, while `values` is mutably borrowed by it. `f`
    // gets it by reference; the views the callers in this file make of it
    // are dropped inside `f`.
    let mut t = unsafe {
        Tensor::from_blob(
            values.as_mut_ptr() as *const u8,
            shape,
            &[],
            Kind::Float,
            Device::Cpu,
        )
    };
    f(&mut t);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rl::arch::{K1, K2};
    use crate::sim::observation::CHANNELS;

    /// Every value lands where the table says, and the two maps are inverse.
    #[test]
    fn the_permutations_follow_the_table_and_invert_each_other() {
        let mut tch = Params::<Tch>::zeros();
        for (t, v) in tch.tensors_mut().into_iter().enumerate() {
            for (i, x) in v.iter_mut().enumerate() {
                *x = (t * 1_000_000 + i) as f32;
            }
        }
        let own = from_tch(&tch);
        let (o, t) = (own.tensors(), tch.tensors());
        let (ic, ky, kx, oc) = (2, 5, 1, 17);
        assert_eq!(
            o[1][((ic * K1 + ky) * K1 + kx) * C1 + oc],
            t[1][((oc * CHANNELS + ic) * K1 + ky) * K1 + kx]
        );
        let (k, ic, oc) = (7, 30, 41);
        assert_eq!(
            o[3][(k * C1 + ic) * C2 + oc],
            t[3][(oc * C1 + ic) * K2 * K2 + k]
        );
        let (q, oc, h) = (11, 63, 99);
        assert_eq!(o[5][(q * C2 + oc) * H + h], t[5][h * C2 * P2 + oc * P2 + q]);
        assert_eq!(o[7], t[7]);
        assert_ne!(o, t);
        assert_eq!(to_tch(&own), tch);
    }
}
