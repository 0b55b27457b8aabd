//! The decision forward pass: the Q-network of `arch.rs` evaluated on one
//! grid directly in Rust, over its weights in the network's own layout
//! (`layout.rs`), which it holds.
//!
//! A decision needs one batch-1 forward pass, where libtorch spends most of
//! its time in dispatch and allocation rather than arithmetic. This path
//! allocates nothing per decision and exploits what an observation is: a few
//! occupied cells in an otherwise empty 3×18×26 grid.
//!
//! - **conv1** (32×6×6, stride 2, 7×11 outputs) is a scatter: each non-zero
//!   input adds `value × kernel column` to the (at most 3×3) outputs whose
//!   window holds it. Outputs that no non-zero input reaches keep the bias,
//!   so after the leaky ReLU they equal one constant vector `h1_base`.
//! - **conv2** (64×3×3, stride 2, 3×5 outputs) on a field that is `h1_base`
//!   everywhere gives one constant pre-activation `z2_base`, computed
//!   whenever the weights change. A decision adds, for each touched conv1 output
//!   `p` and each conv2 output whose window holds it, the 64×32 kernel slice
//!   times `h1[p] − h1_base`. That is never more work than the dense
//!   convolution and usually a fraction of it.
//! - **fc** (960 → 100) likewise starts from `z3_base` (the fc layer on the
//!   all-`h2_base` field) and adds only the conv2 outputs that moved.
//! - **out** (100 → 5) is a small dense product.
//!
//! The sums run in another order than libtorch's, so Q-values agree to
//! rounding (about 1e-6), not bit for bit; `tests/inference.rs` checks the
//! greedy action and the Q-values against the tch network on grids from real
//! SUMO episodes. The constant fields must be refreshed whenever the weights
//! change; `QNetwork` does that lazily, at the first decision after a change.
use super::arch::{leaky, Own, Params, A, C1, C2, CONV1, CONV2, H, K1, K2, P1, P2};
use super::isa::{multiversion, Isa};
use crate::sim::observation::{CHANNELS, COLS, ROWS};

// The output layer's dot products run in four lanes.
const _: () = assert!(H % 4 == 0);

/// `acc += d × w`, element-wise over fixed-size rows (vectorised by LLVM).
#[inline(always)]
pub(super) fn axpy<const N: usize>(acc: &mut [f32; N], d: f32, w: &[f32; N]) {
    for j in 0..N {
        acc[j] += d * w[j];
    }
}

/// Row `i` of a flat slice of rows of `N`.
#[inline(always)]
pub(super) fn row<const N: usize>(flat: &[f32], i: usize) -> &[f32; N] {
    flat[i * N..(i + 1) * N].try_into().unwrap()
}

/// `dst[dst_row(j)][i] = src[i][j]` for `src` of `rows × cols`: a
/// transpose with its rows permuted, in blocks of 8 source rows so that
/// both sides stream through memory.
pub(super) fn transpose(
    src: &[f32],
    rows: usize,
    cols: usize,
    dst_row: impl Fn(usize) -> usize,
    dst: &mut [f32],
) {
    const B: usize = 8;
    for i0 in (0..rows).step_by(B) {
        let n = B.min(rows - i0);
        for j in 0..cols {
            let d = &mut dst[dst_row(j) * rows + i0..][..n];
            for (ii, v) in d.iter_mut().enumerate() {
                *v = src[(i0 + ii) * cols + j];
            }
        }
    }
}

/// One non-empty cell of an observation: its index `row * COLS + col` and
/// its value in each channel, in index order within an observation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Input {
    pub index: u16,
    pub v: [f32; CHANNELS],
}

/// The weights (in the network's own layout, `layout.rs`), the constant
/// fields derived from them, and the scratch buffers (the activations) of
/// the last forward pass. Built once; `refresh` recomputes the constant
/// fields after the weights change. `backprop` reads the activations.
pub struct Inference {
    /// The weights: `QNetwork`'s, and RMSProp's to update.
    pub(super) w: Params<Own>,
    pub(super) h1_base: [f32; C1],
    pub(super) z2_base: [f32; C2],
    pub(super) h2_base: [f32; C2],
    pub(super) z3_base: [f32; H],
    // Activations of the last forward pass.
    /// conv1 pre-activations, valid where `touched`.
    pub(super) z1: Vec<[f32; C1]>,
    pub(super) touched: [bool; P1],
    /// conv2 pre-activations, valid where `moved`.
    pub(super) z2: Vec<[f32; C2]>,
    pub(super) moved: [bool; P2],
    pub(super) z3: [f32; H],
    pub(super) h3: [f32; H],
    /// The non-empty cells of the grid `q_values` was given.
    inputs: Vec<Input>,
}

impl Default for Inference {
    fn default() -> Self {
        Inference::new()
    }
}

impl Inference {
    /// An all-zero network.
    pub fn new() -> Inference {
        Inference::with_weights(Params::zeros())
    }

    /// The network with weights `w` (own layout).
    pub fn with_weights(w: Params<Own>) -> Inference {
        let mut net = Inference {
            w,
            h1_base: [0.0; C1],
            z2_base: [0.0; C2],
            h2_base: [0.0; C2],
            z3_base: [0.0; H],
            z1: vec![[0.0; C1]; P1],
            touched: [false; P1],
            z2: vec![[0.0; C2]; P2],
            moved: [false; P2],
            z3: [0.0; H],
            h3: [0.0; H],
            inputs: Vec::with_capacity(ROWS * COLS),
        };
        net.refresh();
        net
    }

    /// The weights (own layout).
    pub fn weights(&self) -> &Params<Own> {
        &self.w
    }

    /// The weights, to change them; `refresh` must follow before the next
    /// forward pass.
    pub fn weights_mut(&mut self) -> &mut Params<Own> {
        &mut self.w
    }

    /// The constant fields derived from the weights (`h1_base`, `z2_base`,
    /// `h2_base`, `z3_base`), as of the last `refresh`: for tests that
    /// compare them to the bit.
    pub fn constant_fields(&self) -> [&[f32]; 4] {
        [&self.h1_base, &self.z2_base, &self.h2_base, &self.z3_base]
    }

    /// Recomputes the constant fields from the weights, on the widest
    /// vectors the CPU has. Allocates nothing.
    pub fn refresh(&mut self) {
        self.refresh_on_isa(Isa::Best)
    }

    multiversion!(
        /// `refresh`, on the instruction sets `isa` allows (all give the same bits).
        pub fn refresh_on_isa(&mut self: Inference) = refresh_on
    );

    #[inline(always)]
    fn refresh_on(&mut self) {
        let w = &self.w;
        for c in 0..C1 {
            self.h1_base[c] = leaky(w.conv1_b()[c]);
        }
        let mut z2: [f32; C2] = w.conv2_b().try_into().unwrap();
        for k in 0..K2 * K2 {
            for ic in 0..C1 {
                axpy(&mut z2, self.h1_base[ic], row(w.conv2_w(), k * C1 + ic));
            }
        }
        self.z2_base = z2;
        self.h2_base = z2.map(leaky);
        let mut z3: [f32; H] = w.fc_b().try_into().unwrap();
        for p in 0..P2 {
            for c in 0..C2 {
                axpy(&mut z3, self.h2_base[c], row(w.fc_w(), p * C2 + c));
            }
        }
        self.z3_base = z3;
    }

    /// Q-values of one grid, `CHANNELS × ROWS × COLS` values channel-major,
    /// on the widest vectors the CPU has.
    pub fn q_values(&mut self, grid: &[f32]) -> [f32; A] {
        self.q_values_on_isa(grid, Isa::Best)
    }

    multiversion!(
        /// `q_values`, on the instruction sets `isa` allows (all give the same bits).
        pub fn q_values_on_isa(&mut self: Inference, grid: &[f32]) -> [f32; A] = q_values_on
    );

    #[inline(always)]
    fn q_values_on(&mut self, grid: &[f32]) -> [f32; A] {
        assert_eq!(grid.len(), CHANNELS * ROWS * COLS, "grid of the wrong size");
        let mut inputs = std::mem::take(&mut self.inputs);
        inputs.clear();
        for i in 0..ROWS * COLS {
            let v: [f32; CHANNELS] = std::array::from_fn(|c| grid[c * ROWS * COLS + i]);
            if v.iter().any(|&x| x != 0.0) {
                inputs.push(Input { index: i as u16, v });
            }
        }
        let q = self.forward(&inputs);
        self.inputs = inputs;
        q
    }

    /// Q-values of the observation whose non-empty cells are `inputs` (in
    /// index order), keeping the activations for `backprop`. The sums run in
    /// the order of a dense scan over channel, row and column. Inlined, so
    /// that `backprop`'s instruction-set variants compile it for theirs.
    #[inline(always)]
    pub fn forward(&mut self, inputs: &[Input]) -> [f32; A] {
        // conv1: scatter the non-zero inputs.
        self.touched = [false; P1];
        for ic in 0..CHANNELS {
            for input in inputs {
                let v = input.v[ic];
                if v == 0.0 {
                    continue;
                }
                for (p, ky, kx) in CONV1.windows_holding(input.index as usize) {
                    if !self.touched[p] {
                        self.touched[p] = true;
                        self.z1[p] = self.w.conv1_b().try_into().unwrap();
                    }
                    axpy(
                        &mut self.z1[p],
                        v,
                        row(self.w.conv1_w(), (ic * K1 + ky) * K1 + kx),
                    );
                }
            }
        }
        // conv2: the base field plus each touched position's change.
        self.moved = [false; P2];
        for p in 0..P1 {
            if !self.touched[p] {
                continue;
            }
            let h1 = self.z1[p].map(leaky);
            let d: [f32; C1] = std::array::from_fn(|c| h1[c] - self.h1_base[c]);
            for (q, ky, kx) in CONV2.windows_holding(p) {
                if !self.moved[q] {
                    self.moved[q] = true;
                    self.z2[q] = self.z2_base;
                }
                let k = ky * K2 + kx;
                // A local accumulator stays in registers.
                let mut acc = self.z2[q];
                for (ic, &dc) in d.iter().enumerate() {
                    axpy(&mut acc, dc, row(self.w.conv2_w(), k * C1 + ic));
                }
                self.z2[q] = acc;
            }
        }
        // fc: the base plus each moved conv2 output's change.
        let mut z3 = self.z3_base;
        for q in 0..P2 {
            if !self.moved[q] {
                continue;
            }
            for c in 0..C2 {
                let dc = leaky(self.z2[q][c]) - self.h2_base[c];
                axpy(&mut z3, dc, row(self.w.fc_w(), q * C2 + c));
            }
        }
        let mut h3 = [0.0f32; H];
        for j in 0..H {
            h3[j] = leaky(z3[j]);
        }
        self.z3 = z3;
        self.h3 = h3;
        let mut out: [f32; A] = self.w.out_b().try_into().unwrap();
        for (a, o) in out.iter_mut().enumerate() {
            let w: &[f32; H] = row(self.w.out_w(), a);
            let mut lanes = [0.0f32; 4];
            for j in (0..H).step_by(4) {
                for l in 0..4 {
                    lanes[l] += w[j + l] * h3[j + l];
                }
            }
            *o += (lanes[0] + lanes[1]) + (lanes[2] + lanes[3]);
        }
        out
    }
}

/// The index of the largest value, the lowest on ties (as `QNetwork::greedy`).
pub fn argmax(q: &[f32]) -> usize {
    let mut best = 0;
    for i in 1..q.len() {
        if q[i] > q[best] {
            best = i;
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rl::arch::{Tch, FC_IN, R1, R2, STRIDE, W1, W2};
    use crate::rl::layout::from_tch;
    use crate::rng::Rng;

    /// The network evaluated densely and naively in f64, straight from the
    /// tch layouts.
    fn reference(w: &Params<Tch>, x: &[f32]) -> [f64; A] {
        let lk = |v: f64| if v > 0.0 { v } else { v * 0.01 };
        let mut h1 = vec![0.0f64; C1 * P1];
        for oc in 0..C1 {
            for oy in 0..R1 {
                for ox in 0..W1 {
                    let mut s = w.conv1_b()[oc] as f64;
                    for ic in 0..CHANNELS {
                        for ky in 0..K1 {
                            for kx in 0..K1 {
                                s += w.conv1_w()[((oc * CHANNELS + ic) * K1 + ky) * K1 + kx] as f64
                                    * x[(ic * ROWS + STRIDE * oy + ky) * COLS + STRIDE * ox + kx]
                                        as f64;
                            }
                        }
                    }
                    h1[oc * P1 + oy * W1 + ox] = lk(s);
                }
            }
        }
        let mut h2 = vec![0.0f64; FC_IN];
        for oc in 0..C2 {
            for qy in 0..R2 {
                for qx in 0..W2 {
                    let mut s = w.conv2_b()[oc] as f64;
                    for ic in 0..C1 {
                        for ky in 0..K2 {
                            for kx in 0..K2 {
                                s += w.conv2_w()[((oc * C1 + ic) * K2 + ky) * K2 + kx] as f64
                                    * h1[ic * P1 + (STRIDE * qy + ky) * W1 + STRIDE * qx + kx];
                            }
                        }
                    }
                    h2[oc * P2 + qy * W2 + qx] = lk(s);
                }
            }
        }
        let h3: Vec<f64> = (0..H)
            .map(|o| {
                lk(w.fc_b()[o] as f64
                    + (0..FC_IN)
                        .map(|i| w.fc_w()[o * FC_IN + i] as f64 * h2[i])
                        .sum::<f64>())
            })
            .collect();
        let mut q = [0.0; A];
        for (a, v) in q.iter_mut().enumerate() {
            *v = w.out_b()[a] as f64
                + (0..H)
                    .map(|j| w.out_w()[a * H + j] as f64 * h3[j])
                    .sum::<f64>();
        }
        q
    }

    fn uniform(rng: &mut Rng, n: usize, scale: f32) -> Vec<f32> {
        (0..n)
            .map(|_| (rng.below(2001) as f32 / 1000.0 - 1.0) * scale)
            .collect()
    }

    /// Weights in tch's layout at roughly tch's default init scales (1/sqrt(fan_in)).
    fn random_weights(rng: &mut Rng) -> Params<Tch> {
        let scales = [0.1, 0.1, 0.06, 0.06, 0.03, 0.03, 0.1, 0.1];
        let mut w = Params::zeros();
        for (v, s) in w.tensors_mut().into_iter().zip(scales) {
            v.copy_from_slice(&uniform(rng, v.len(), s));
        }
        w
    }

    #[test]
    fn sparse_forward_matches_a_naive_dense_reference() {
        let mut rng = Rng::new(7);
        let w = random_weights(&mut rng);
        let mut net = Inference::with_weights(from_tch(&w));
        let n = CHANNELS * ROWS * COLS;
        let mut grids = vec![vec![0.0f32; n]];
        // Sparse grids like observations (corners and edges included), and dense ones.
        for cars in [1usize, 3, 10, 40] {
            let mut g = vec![0.0f32; n];
            for _ in 0..cars {
                let i = rng.below((ROWS * COLS) as u64) as usize;
                g[i] = 1.0;
                g[ROWS * COLS + i] = rng.below(100) as f32 / 100.0;
                g[2 * ROWS * COLS + i] = rng.below(3) as f32 * 0.5 - 0.5;
            }
            grids.push(g);
        }
        for corner in [0, COLS - 1, (ROWS - 1) * COLS, ROWS * COLS - 1] {
            let mut g = vec![0.0f32; n];
            g[corner] = 1.0;
            g[2 * ROWS * COLS + corner] = -0.5;
            grids.push(g);
        }
        grids.push(uniform(&mut rng, n, 1.0));
        for g in &grids {
            let want = reference(&w, g);
            let got = net.q_values(g);
            for a in 0..A {
                assert!(
                    (got[a] as f64 - want[a]).abs() < 1e-5,
                    "action {a}: {} vs {}",
                    got[a],
                    want[a]
                );
            }
        }
    }

    #[test]
    fn transpose_permutes_rows() {
        let src: Vec<f32> = (0..30).map(|v| v as f32).collect(); // 3 × 10
        let mut dst = vec![0.0; 30];
        transpose(&src, 3, 10, |j| 9 - j, &mut dst);
        for i in 0..3 {
            for j in 0..10 {
                assert_eq!(dst[(9 - j) * 3 + i], src[i * 10 + j]);
            }
        }
    }

    #[test]
    fn argmax_takes_the_lowest_index_on_ties() {
        assert_eq!(argmax(&[1.0, 3.0, 3.0, 0.0, -1.0]), 1);
        assert_eq!(argmax(&[0.0; 5]), 0);
    }
}
