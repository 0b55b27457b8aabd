//! The Q-network's architecture, in one place (Section 4.1 of the paper):
//! conv 32×6×6 stride 2 → conv 64×3×3 stride 2 → fully connected 100 → 5
//! linear outputs (go; wait 1, 2, 4, 8), leaky ReLU throughout, on the
//! 3×18×26 observation grid. Here are its sizes, the convolutions' geometry
//! (which outputs a window position reaches), the parameter tensors' names
//! and shapes, and `Params`, the container of one value per parameter,
//! typed by its layout: `Params<Own>` (the network's own, which the Rust
//! paths compute in) and `Params<Tch>` (tch's, for checkpoints, exports and
//! the `tch` backend) are different types, converted only by `layout.rs`.
//!
//! Every other module of `rl/` takes the sizes from here, so changing one is
//! one edit. This module imports nothing from `rl/`.
use std::marker::PhantomData;

use crate::sim::observation::{CHANNELS, COLS, ROWS};
use crate::sim::Action;

/// Conv1 output channels.
pub const C1: usize = 32;
/// Conv1 kernel size.
pub const K1: usize = 6;
/// Conv2 output channels.
pub const C2: usize = 64;
/// Conv2 kernel size.
pub const K2: usize = 3;
/// Both convolutions' stride.
pub const STRIDE: usize = 2;
/// Hidden units of the fully connected layer.
pub const H: usize = 100;
/// Q outputs: one per action of `sim::Action::ALL`, in its order.
pub const A: usize = Action::ALL.len();
/// Negative slope of the leaky ReLU (tch's `leaky_relu` default).
pub const SLOPE: f32 = 0.01;

/// conv1 over the grid.
pub const CONV1: Conv = Conv::new(ROWS, COLS, K1, STRIDE);
/// conv2 over conv1's outputs.
pub const CONV2: Conv = Conv::new(CONV1.rows, CONV1.cols, K2, STRIDE);
/// Conv1 output rows and columns.
pub const R1: usize = CONV1.rows;
pub const W1: usize = CONV1.cols;
/// Conv2 output rows and columns.
pub const R2: usize = CONV2.rows;
pub const W2: usize = CONV2.cols;
/// Conv1 and conv2 output positions.
pub const P1: usize = R1 * W1;
pub const P2: usize = R2 * W2;
/// Inputs of the fully connected layer (tch flattens `[C2][R2][W2]`).
pub const FC_IN: usize = C2 * P2;

/// The leaky ReLU.
#[inline(always)]
pub fn leaky(x: f32) -> f32 {
    if x > 0.0 {
        x
    } else {
        x * SLOPE
    }
}

/// A convolution's geometry (no padding): its kernel, stride, input columns
/// and output rows and columns. Positions are row-major indices.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Conv {
    pub kernel: usize,
    pub stride: usize,
    pub in_cols: usize,
    pub rows: usize,
    pub cols: usize,
}

impl Conv {
    const fn new(in_rows: usize, in_cols: usize, kernel: usize, stride: usize) -> Conv {
        Conv {
            kernel,
            stride,
            in_cols,
            rows: (in_rows - kernel) / stride + 1,
            cols: (in_cols - kernel) / stride + 1,
        }
    }

    /// The outputs whose window holds input position `input`, row by row:
    /// each as (output position, row offset, column offset) of the input in
    /// that output's window. The one statement of this arithmetic: the
    /// decision path's scatters and the gradient's go through it.
    #[inline(always)]
    pub fn windows_holding(self, input: usize) -> Windows {
        let (y, x) = (input / self.in_cols, input % self.in_cols);
        // Outputs o with stride·o ≤ y < stride·o + kernel, within the output.
        let (s, k) = (self.stride, self.kernel);
        let (oy, oy_end) = (
            (y + s).saturating_sub(k) / s,
            (y / s).min(self.rows - 1) + 1,
        );
        let (ox0, ox_end) = (
            (x + s).saturating_sub(k) / s,
            (x / s).min(self.cols - 1) + 1,
        );
        let oy_end = if ox0 < ox_end { oy_end } else { oy };
        Windows {
            conv: self,
            y,
            x,
            oy,
            oy_end,
            ox0,
            ox: ox0,
            ox_end,
        }
    }

    /// The input position at offset (`ky`, `kx`) of output `output`'s window.
    #[inline(always)]
    pub fn input_at(self, output: usize, ky: usize, kx: usize) -> usize {
        let (oy, ox) = (output / self.cols, output % self.cols);
        (self.stride * oy + ky) * self.in_cols + self.stride * ox + kx
    }
}

/// The iterator of `Conv::windows_holding`.
pub struct Windows {
    conv: Conv,
    y: usize,
    x: usize,
    oy: usize,
    oy_end: usize,
    ox0: usize,
    ox: usize,
    ox_end: usize,
}

impl Iterator for Windows {
    /// (output position, row offset, column offset).
    type Item = (usize, usize, usize);

    #[inline(always)]
    fn next(&mut self) -> Option<(usize, usize, usize)> {
        if self.oy >= self.oy_end {
            return None;
        }
        let s = self.conv.stride;
        let item = (
            self.oy * self.conv.cols + self.ox,
            self.y - s * self.oy,
            self.x - s * self.ox,
        );
        self.ox += 1;
        if self.ox == self.ox_end {
            self.ox = self.ox0;
            self.oy += 1;
        }
        Some(item)
    }
}

/// The parameter tensors, sorted by name: the order of `Params`, of the
/// optimizer state and of checkpoints.
pub const NAMES: [&str; 8] = [
    "conv1.bias",
    "conv1.weight",
    "conv2.bias",
    "conv2.weight",
    "fc.bias",
    "fc.weight",
    "out.bias",
    "out.weight",
];

/// Their shapes, in tch's layout (`[out][in][ky][kx]`, `[out][in]`).
pub const SHAPES: [&[usize]; 8] = [
    &[C1],
    &[C1, CHANNELS, K1, K1],
    &[C2],
    &[C2, C1, K2, K2],
    &[H],
    &[H, FC_IN],
    &[A],
    &[A, H],
];

/// `SHAPES` as tch and checkpoints write them.
pub fn shapes() -> [Vec<i64>; 8] {
    SHAPES.map(|s| s.iter().map(|&d| d as i64).collect())
}

/// A layout of the parameters' values within each tensor (see `layout.rs`).
pub trait Layout {}

/// The network's own layout, which the decision path, the `rust` backend's
/// gradient and RMSProp compute in.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Own {}
impl Layout for Own {}

/// tch's layout (`SHAPES`): checkpoints, exports and the `tch` backend.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Tch {}
impl Layout for Tch {}

/// One value per parameter of the network (weights, gradients or optimizer
/// state), tensor by tensor in `NAMES` order, each tensor's values in
/// layout `L`.
#[derive(Clone, Debug, PartialEq)]
pub struct Params<L: Layout> {
    tensors: [Vec<f32>; 8],
    layout: PhantomData<L>,
}

impl<L: Layout> Params<L> {
    /// All zeros.
    pub fn zeros() -> Params<L> {
        Params {
            tensors: SHAPES.map(|s| vec![0.0; s.iter().product()]),
            layout: PhantomData,
        }
    }

    /// The tensors' values, in `NAMES` order.
    pub fn tensors(&self) -> &[Vec<f32>; 8] {
        &self.tensors
    }

    /// The tensors' values, to change them (their lengths stay).
    pub fn tensors_mut(&mut self) -> [&mut [f32]; 8] {
        self.tensors.each_mut().map(|v| &mut v[..])
    }

    /// Tensor `index`'s values, to change them.
    pub fn tensor_mut(&mut self, index: usize) -> &mut [f32] {
        &mut self.tensors[index]
    }

    /// Every value, tensor by tensor.
    pub fn values(&self) -> impl Iterator<Item = &f32> {
        self.tensors.iter().flatten()
    }

    /// Every value, to change it.
    pub fn values_mut(&mut self) -> impl Iterator<Item = &mut f32> {
        self.tensors.iter_mut().flatten()
    }

    /// Every value's bits (for comparing to the bit).
    pub fn bits(&self) -> Vec<u32> {
        self.values().map(|v| v.to_bits()).collect()
    }

    /// Swaps tensor `index`'s values with `values`, which must have its
    /// length (a buffer handed over without a copy).
    pub fn swap_tensor(&mut self, index: usize, values: &mut Vec<f32>) {
        assert_eq!(
            values.len(),
            self.tensors[index].len(),
            "values of the wrong size for `{}`",
            NAMES[index]
        );
        std::mem::swap(&mut self.tensors[index], values);
    }

    pub fn conv1_b(&self) -> &[f32] {
        &self.tensors[0]
    }
    pub fn conv1_w(&self) -> &[f32] {
        &self.tensors[1]
    }
    pub fn conv2_b(&self) -> &[f32] {
        &self.tensors[2]
    }
    pub fn conv2_w(&self) -> &[f32] {
        &self.tensors[3]
    }
    pub fn fc_b(&self) -> &[f32] {
        &self.tensors[4]
    }
    pub fn fc_w(&self) -> &[f32] {
        &self.tensors[5]
    }
    pub fn out_b(&self) -> &[f32] {
        &self.tensors[6]
    }
    pub fn out_w(&self) -> &[f32] {
        &self.tensors[7]
    }
}

impl Params<Tch> {
    /// (name, shape, values) per tensor, in `NAMES` order: what exports and
    /// checkpoints hold.
    pub fn named(&self) -> Vec<(String, Vec<i64>, Vec<f32>)> {
        NAMES
            .iter()
            .zip(shapes())
            .zip(&self.tensors)
            .map(|((n, s), v)| (n.to_string(), s, v.clone()))
            .collect()
    }

    /// From (name, shape, values) per tensor; names and shapes must be the network's.
    pub fn from_named(tensors: &[(String, Vec<i64>, Vec<f32>)]) -> Result<Params<Tch>, String> {
        if tensors.len() != NAMES.len() {
            return Err(format!(
                "expected {} weight tensors, found {}",
                NAMES.len(),
                tensors.len()
            ));
        }
        let mut out = Params::zeros();
        for (((name, shape), (tname, tshape, values)), dst) in NAMES
            .iter()
            .zip(shapes())
            .zip(tensors)
            .zip(out.tensors.iter_mut())
        {
            if name != tname || shape != *tshape || values.len() != dst.len() {
                return Err(format!(
                    "weight `{tname}` {tshape:?} does not fit `{name}` {shape:?}"
                ));
            }
            dst.copy_from_slice(values);
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_follow_the_paper() {
        assert_eq!((R1, W1, R2, W2, FC_IN, A), (7, 11, 3, 5, 960, 5));
    }

    /// `windows_holding` lists exactly the outputs whose window holds the
    /// input, with its offsets, in row-major order, for both convolutions.
    #[test]
    fn the_windows_holding_a_position_are_those_of_a_dense_scan() {
        for (conv, in_rows) in [(CONV1, ROWS), (CONV2, R1)] {
            for input in 0..in_rows * conv.in_cols {
                let mut want = Vec::new();
                for o in 0..conv.rows * conv.cols {
                    for ky in 0..conv.kernel {
                        for kx in 0..conv.kernel {
                            if conv.input_at(o, ky, kx) == input {
                                want.push((o, ky, kx));
                            }
                        }
                    }
                }
                assert!(!want.is_empty(), "{conv:?}: input {input} is in no window");
                assert_eq!(
                    conv.windows_holding(input).collect::<Vec<_>>(),
                    want,
                    "{conv:?}, input {input}"
                );
            }
        }
    }
}
