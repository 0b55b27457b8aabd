//! The `rust` backend's gradient step: the loss `mean((Q(s, a) − G)²)`
//! differentiated by hand through the four layers, one observation at a
//! time, on `inference`'s forward pass over the occupied cells.
//!
//! An observation has a few occupied cells in an empty 3×18×26 grid, and
//! `inference` already exploits that going forward: conv1 outputs that no
//! occupied cell reaches ("untouched") hold one constant vector, and so do
//! the conv2 outputs whose window holds no touched position ("unmoved").
//! Going back, the same constants let most of the weight gradient be
//! gathered per batch instead of per observation:
//!
//! - **out, fc bias, conv2 bias**: dense, small.
//! - **fc weight**: the outer product `dz3 · h2ᵀ`, taken per observation
//!   for moved conv2 outputs only; an unmoved one's `h2` is the constant, so
//!   its `dz3` is summed over the batch and multiplied once at the end.
//! - **conv2 input gradient** (`dh2 = W3ᵀ dz3`): per observation for moved
//!   conv2 outputs; an unmoved one's is linear in `dz3` (its activation is
//!   the constant) and reaches only batch sums, so it is taken once from the
//!   same batch sum of `dz3`.
//! - **conv2 weight**: per (output, kernel offset) pair whose conv1 position
//!   is touched, `dz2 · h1ᵀ`; for the untouched ones `h1` is the constant,
//!   so their `dz2` is summed per kernel offset over the batch.
//! - **conv1**: the input gradient only at touched positions, the weight
//!   gradient scattered from the occupied cells, and the bias gradient of
//!   all untouched positions at once from the same per-offset sums.
//!
//! Every sum runs in a fixed order over lane-independent loops, with no
//! fused multiply-add, so the bits do not depend on the vector width: the
//! step is compiled for AVX-512, AVX2 and the x86-64 baseline, picked at run
//! time, and all three give the same numbers (`tests/isa.rs`). They equal tch's autograd up
//! to rounding (`tests/backprop.rs`), not bit for bit. The gradients come out
//! in the network's own layout (`layout.rs`), the weights', so RMSProp
//! applies them element by element with no re-layout.
use super::arch::{leaky, Own, Params, A, C1, C2, CONV1, CONV2, H, K1, K2, P1, P2, SLOPE};
use super::inference::{axpy, row, transpose, Inference, Input};
use super::isa::{multiversion, Isa};
use super::replay::Transition;
use crate::sim::observation::CHANNELS;

/// The gradient accumulators and scratch of a step, kept between steps so a
/// step allocates nothing.
pub struct Backprop {
    /// conv2 weights `[k][oc][ic]`, for the input gradient.
    w2_back: Vec<f32>,
    /// fc weights `[q][h][oc]`, for the input gradient.
    w3_back: Vec<f32>,
    /// conv1 weight gradient `[ic][ky][kx][oc]`.
    g1: Vec<f32>,
    gb1: [f32; C1],
    /// conv2 weight gradient `[k][ic][oc]`.
    g2: Vec<f32>,
    gb2: [f32; C2],
    /// Per kernel offset `k`: Σ dz2 over the (output, k) pairs whose conv1
    /// position was untouched, over the batch.
    u2: Vec<[f32; C2]>,
    /// fc weight gradient `[q][oc][h]`.
    g3: Vec<f32>,
    gb3: [f32; H],
    /// Per conv2 output `q`: Σ dz3 over the observations where q was unmoved.
    u3: Vec<[f32; H]>,
    /// out weight gradient `[a][h]`.
    g4: Vec<f32>,
    gb4: [f32; A],
    // The outer products of the weight gradients, gathered over the batch
    // and multiplied out once at its end (`outer`): rows of activations and
    // of output gradients, and per kernel offset / conv2 output the pairs
    // of rows (activation, output gradient) whose product it adds.
    h1s: Vec<[f32; C1]>,
    dz2s: Vec<[f32; C2]>,
    pairs2: Vec<Vec<(u32, u32)>>,
    h2s: Vec<[f32; C2]>,
    dz3s: Vec<[f32; H]>,
    pairs3: Vec<Vec<(u32, u32)>>,
    // Scratch of one observation.
    inputs: Vec<Input>,
    /// Row in `h1s` of each touched conv1 position.
    h1_row: [u32; P1],
    dh1: Vec<[f32; C1]>,
}

impl Default for Backprop {
    fn default() -> Self {
        Backprop::new()
    }
}

#[inline(always)]
fn row_mut<const N: usize>(flat: &mut [f32], i: usize) -> &mut [f32; N] {
    (&mut flat[i * N..(i + 1) * N]).try_into().unwrap()
}

#[inline(always)]
fn add<const N: usize>(acc: &mut [f32; N], x: &[f32; N]) {
    for j in 0..N {
        acc[j] += x[j];
    }
}

/// The derivative of the leaky ReLU applied to `g` at pre-activation `z`
/// (tch: `z > 0 ? g : g · slope`).
#[inline(always)]
fn leaky_back(z: f32, g: f32) -> f32 {
    if z > 0.0 {
        g
    } else {
        g * SLOPE
    }
}

impl Backprop {
    pub fn new() -> Backprop {
        Backprop {
            w2_back: vec![0.0; K2 * K2 * C2 * C1],
            w3_back: vec![0.0; P2 * H * C2],
            g1: vec![0.0; CHANNELS * K1 * K1 * C1],
            gb1: [0.0; C1],
            g2: vec![0.0; K2 * K2 * C1 * C2],
            gb2: [0.0; C2],
            u2: vec![[0.0; C2]; K2 * K2],
            g3: vec![0.0; P2 * C2 * H],
            gb3: [0.0; H],
            u3: vec![[0.0; H]; P2],
            g4: vec![0.0; A * H],
            gb4: [0.0; A],
            h1s: Vec::new(),
            dz2s: Vec::new(),
            pairs2: vec![Vec::new(); K2 * K2],
            h2s: Vec::new(),
            dz3s: Vec::new(),
            pairs3: vec![Vec::new(); P2],
            inputs: Vec::with_capacity(64),
            h1_row: [0; P1],
            dh1: vec![[0.0; C1]; P1],
        }
    }

    /// The gradient of the loss over `batch` at the weights of `inf` (the
    /// decision path, up to date with them: `QNetwork::inference`), into
    /// `grads` (own layout); returns the loss.
    pub fn gradient(
        &mut self,
        inf: &mut Inference,
        batch: &[&Transition],
        grads: &mut Params<Own>,
    ) -> f64 {
        self.gradient_on_isa(inf, batch, grads, Isa::Best)
    }

    /// `gradient`, on the instruction sets `isa` allows.
    pub fn gradient_on_isa(
        &mut self,
        inf: &mut Inference,
        batch: &[&Transition],
        grads: &mut Params<Own>,
        isa: Isa,
    ) -> f64 {
        assert!(!batch.is_empty(), "an empty batch has no gradient");
        self.gradient_with(inf, batch, grads, isa)
    }

    multiversion!(fn gradient_with(&mut self: Backprop, inf: &mut Inference, batch: &[&Transition], grads: &mut Params<Own>) -> f64 = gradient_on);

    /// The whole step, inlined into each instruction-set variant.
    #[inline(always)]
    fn gradient_on(
        &mut self,
        inf: &mut Inference,
        batch: &[&Transition],
        grads: &mut Params<Own>,
    ) -> f64 {
        self.start(inf);
        let scale = 2.0 / batch.len() as f32;
        let mut inputs = std::mem::take(&mut self.inputs);
        let mut loss = 0.0f64;
        for t in batch {
            inputs.clear();
            inputs.extend(t.cells.iter().map(|c| Input {
                index: c.index,
                v: [1.0, c.speed, c.heading],
            }));
            let q = inf.forward(&inputs);
            let a = t.action as usize;
            let err = q[a] - t.ret;
            loss += (err * err) as f64;
            self.backward(inf, &inputs, a, err * scale);
        }
        self.inputs = inputs;
        self.finish(inf, grads);
        loss / batch.len() as f64
    }

    /// The backward layouts of the current weights, and zeroed accumulators.
    #[inline(always)]
    fn start(&mut self, inf: &Inference) {
        for k in 0..K2 * K2 {
            transpose(
                &inf.w.conv2_w()[k * C1 * C2..(k + 1) * C1 * C2],
                C1,
                C2,
                |j| j,
                &mut self.w2_back[k * C1 * C2..(k + 1) * C1 * C2],
            );
        }
        for q in 0..P2 {
            transpose(
                &inf.w.fc_w()[q * C2 * H..(q + 1) * C2 * H],
                C2,
                H,
                |j| j,
                &mut self.w3_back[q * C2 * H..(q + 1) * C2 * H],
            );
        }
        for v in [&mut self.g1, &mut self.g2, &mut self.g3, &mut self.g4] {
            v.fill(0.0);
        }
        self.gb1 = [0.0; C1];
        self.gb2 = [0.0; C2];
        self.gb3 = [0.0; H];
        self.gb4 = [0.0; A];
        self.u2.fill([0.0; C2]);
        self.u3.fill([0.0; H]);
        for v in self.pairs2.iter_mut().chain(self.pairs3.iter_mut()) {
            v.clear();
        }
        self.h1s.clear();
        self.dz2s.clear();
        self.h2s.clear();
        self.dz3s.clear();
    }

    /// Accumulates one observation's gradient, `dq` = ∂loss/∂Q(s, a), from
    /// the activations `inf.forward` left.
    #[inline(always)]
    fn backward(&mut self, inf: &Inference, inputs: &[Input], a: usize, dq: f32) {
        // out: only Q(s, a) has a gradient.
        axpy(row_mut::<H>(&mut self.g4, a), dq, &inf.h3);
        self.gb4[a] += dq;
        let w4a: &[f32; H] = row(inf.w.out_w(), a);
        let dz3: [f32; H] = std::array::from_fn(|j| leaky_back(inf.z3[j], dq * w4a[j]));
        add(&mut self.gb3, &dz3);

        let dz3_row = self.dz3s.len() as u32;
        self.dz3s.push(dz3);

        // fc, and the gradient at every conv2 output.
        let dz2_row0 = self.dz2s.len();
        for q in 0..P2 {
            if inf.moved[q] {
                self.pairs3[q].push((self.h2s.len() as u32, dz3_row));
                self.h2s.push(inf.z2[q].map(leaky));
            } else {
                add(&mut self.u3[q], &dz3);
            }
            if !inf.moved[q] {
                // Its gradient is linear in dz3 (the activation is the
                // constant z2_base), and reaches only sums over the batch:
                // taken once from u3 in `finish`. The row keeps the indexing.
                self.dz2s.push([0.0; C2]);
                continue;
            }
            let dz2 = self.dz2_at(q, &dz3, &inf.z2[q]);
            add(&mut self.gb2, &dz2);
            self.dz2s.push(dz2);
        }

        // conv2 weights (as pairs), and the gradient at touched conv1 positions.
        for p in 0..P1 {
            if inf.touched[p] {
                self.h1_row[p] = self.h1s.len() as u32;
                self.h1s.push(inf.z1[p].map(leaky));
            }
        }
        for q in 0..P2 {
            if !inf.moved[q] {
                continue; // in `finish`
            }
            for ky in 0..K2 {
                for kx in 0..K2 {
                    let k = ky * K2 + kx;
                    let p = CONV2.input_at(q, ky, kx);
                    if inf.touched[p] {
                        self.pairs2[k].push((self.h1_row[p], (dz2_row0 + q) as u32));
                    } else {
                        add(&mut self.u2[k], &self.dz2s[dz2_row0 + q]);
                    }
                }
            }
        }
        for p in 0..P1 {
            if !inf.touched[p] {
                continue;
            }
            // dh1[p] = Σ over the conv2 outputs q whose window holds p, at
            // offset k, of W2[k]ᵀ dz2[q].
            let mut acc = [0.0f32; C1];
            for (q, ky, kx) in CONV2.windows_holding(p) {
                let k = ky * K2 + kx;
                for (o, &d) in self.dz2s[dz2_row0 + q].iter().enumerate() {
                    axpy(&mut acc, d, row(&self.w2_back, k * C2 + o));
                }
            }
            self.dh1[p] = acc;
        }

        // conv1: bias and weights at touched positions (dz1 in place of dh1).
        for p in 0..P1 {
            if inf.touched[p] {
                let z1 = &inf.z1[p];
                let d = &mut self.dh1[p];
                for c in 0..C1 {
                    d[c] = leaky_back(z1[c], d[c]);
                }
                add(&mut self.gb1, d);
            }
        }
        for ic in 0..CHANNELS {
            for input in inputs {
                let v = input.v[ic];
                if v == 0.0 {
                    continue;
                }
                for (p, ky, kx) in CONV1.windows_holding(input.index as usize) {
                    axpy(
                        row_mut::<C1>(&mut self.g1, (ic * K1 + ky) * K1 + kx),
                        v,
                        &self.dh1[p],
                    );
                }
            }
        }
    }

    /// The gradient at conv2 output `q`'s pre-activation `z2` from the fc
    /// layer's `dz3`: `dh2 = W3[q]ᵀ dz3` through the leaky ReLU.
    #[inline(always)]
    fn dz2_at(&self, q: usize, dz3: &[f32; H], z2: &[f32; C2]) -> [f32; C2] {
        let mut dh2 = [0.0f32; C2];
        for (i, &d) in dz3.iter().enumerate() {
            axpy(&mut dh2, d, row(&self.w3_back, q * H + i));
        }
        std::array::from_fn(|o| leaky_back(z2[o], dh2[o]))
    }

    /// Adds the batch-wide terms of the constant activations and hands the
    /// gradients to `grads`.
    #[inline(always)]
    fn finish(&mut self, inf: &Inference, grads: &mut Params<Own>) {
        // Unmoved conv2 outputs, all observations at once: their dz2 reaches
        // the conv2 bias, and every kernel offset's sum over untouched conv1
        // positions (no position in their window is touched).
        for q in 0..P2 {
            let dz2 = self.dz2_at(q, &self.u3[q], &inf.z2_base);
            add(&mut self.gb2, &dz2);
            for u in self.u2.iter_mut() {
                add(u, &dz2);
            }
        }
        for k in 0..K2 * K2 {
            outer::<C1, C2>(
                &mut self.g2[k * C1 * C2..(k + 1) * C1 * C2],
                &self.pairs2[k],
                &self.h1s,
                &self.dz2s,
            );
        }
        for q in 0..P2 {
            outer::<C2, H>(
                &mut self.g3[q * C2 * H..(q + 1) * C2 * H],
                &self.pairs3[q],
                &self.h2s,
                &self.dz3s,
            );
        }
        // conv2 weights over untouched conv1 positions, where h1 = h1_base.
        for k in 0..K2 * K2 {
            for c in 0..C1 {
                axpy(
                    row_mut::<C2>(&mut self.g2, k * C1 + c),
                    inf.h1_base[c],
                    &self.u2[k],
                );
            }
        }
        // conv1 bias over untouched positions: there z1 = b1, and Σ dh1 is
        // Σ over offsets k of W2[k]ᵀ u2[k].
        let mut s = [0.0f32; C1];
        for k in 0..K2 * K2 {
            for (o, &u) in self.u2[k].iter().enumerate() {
                axpy(&mut s, u, row(&self.w2_back, k * C2 + o));
            }
        }
        for (c, &sc) in s.iter().enumerate() {
            self.gb1[c] += leaky_back(inf.w.conv1_b()[c], sc);
        }
        // fc weights over unmoved conv2 outputs, where h2 = h2_base.
        for q in 0..P2 {
            for c in 0..C2 {
                axpy(
                    row_mut::<H>(&mut self.g3, q * C2 + c),
                    inf.h2_base[c],
                    &self.u3[q],
                );
            }
        }

        // Hand the accumulators over; `start` zeroes what comes back.
        for (index, acc) in [
            (1, &mut self.g1),
            (3, &mut self.g2),
            (5, &mut self.g3),
            (7, &mut self.g4),
        ] {
            grads.swap_tensor(index, acc);
        }
        let [conv1_b, _, conv2_b, _, fc_b, _, out_b, _] = grads.tensors_mut();
        conv1_b.copy_from_slice(&self.gb1);
        conv2_b.copy_from_slice(&self.gb2);
        fc_b.copy_from_slice(&self.gb3);
        out_b.copy_from_slice(&self.gb4);
    }
}

/// `g[r][..] += Σ over pairs (i, j) of a[i][r] · b[j][..]`, for `g` of `R`
/// rows of `N`: the batch's outer products, four rows of `g` at a time held
/// in registers while the pairs stream past.
#[inline(always)]
fn outer<const R: usize, const N: usize>(
    g: &mut [f32],
    pairs: &[(u32, u32)],
    a: &[[f32; R]],
    b: &[[f32; N]],
) {
    const BLOCK: usize = 4;
    const { assert!(R % BLOCK == 0) };
    for r0 in (0..R).step_by(BLOCK) {
        let mut acc = [[0.0f32; N]; BLOCK];
        for &(i, j) in pairs {
            let (x, y) = (&a[i as usize], &b[j as usize]);
            for r in 0..BLOCK {
                axpy(&mut acc[r], x[r0 + r], y);
            }
        }
        for (r, acc) in acc.iter().enumerate() {
            add(row_mut(g, r0 + r), acc);
        }
    }
}
