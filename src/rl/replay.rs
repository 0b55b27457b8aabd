//! The replay buffer: (observation, action, n-step return) triples, the
//! return computed when the episode ended, so no next state is kept.
//! Observations are stored sparsely (the occupied cells only: a few dozen
//! bytes instead of 5.6 kB), which keeps a 100k buffer near 10 MB and makes
//! it cheap to checkpoint.
use tch::Tensor;

use crate::rng::Rng;
use crate::sim::observation::{Grid, CHANNELS, COLS, ROWS};

/// One occupied cell: its index `row * COLS + col`, speed and heading channels.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Cell {
    pub index: u16,
    pub speed: f32,
    pub heading: f32,
}

/// A stored decision.
#[derive(Clone, Debug, PartialEq)]
pub struct Transition {
    pub cells: Vec<Cell>,
    pub action: u8,
    /// Discounted return from this decision to the end of its episode.
    pub ret: f32,
}

/// The occupied cells of a grid.
pub fn sparse(grid: &Grid) -> Vec<Cell> {
    (0..ROWS * COLS)
        .filter(|&i| grid.values[i] != 0.0)
        .map(|i| Cell { index: i as u16, speed: grid.values[ROWS * COLS + i], heading: grid.values[2 * ROWS * COLS + i] })
        .collect()
}

/// Writes the cells into a zeroed grid buffer of `CHANNELS * ROWS * COLS`.
fn fill(cells: &[Cell], out: &mut [f32]) {
    for c in cells {
        let i = c.index as usize;
        out[i] = 1.0;
        out[ROWS * COLS + i] = c.speed;
        out[2 * ROWS * COLS + i] = c.heading;
    }
}

/// A ring buffer of transitions.
#[derive(Clone, Debug, PartialEq)]
pub struct ReplayBuffer {
    pub capacity: usize,
    pub items: Vec<Transition>,
    /// Where the next transition goes once the buffer is full.
    pub next: usize,
}

impl ReplayBuffer {
    pub fn new(capacity: usize) -> ReplayBuffer {
        ReplayBuffer { capacity, items: Vec::new(), next: 0 }
    }

    pub fn len(&self) -> usize {
        self.items.len()
    }

    pub fn is_empty(&self) -> bool {
        self.items.is_empty()
    }

    pub fn push(&mut self, t: Transition) {
        if self.items.len() < self.capacity {
            self.items.push(t);
        } else {
            self.items[self.next] = t;
            self.next = (self.next + 1) % self.capacity;
        }
    }

    /// A uniform batch (with replacement) as tensors: observations
    /// `[n, 3, 18, 26]`, actions `[n, 1]` (int64), returns `[n, 1]`.
    pub fn sample(&self, rng: &mut Rng, n: usize) -> (Tensor, Tensor, Tensor) {
        let size = CHANNELS * ROWS * COLS;
        let mut obs = vec![0.0f32; n * size];
        let mut actions = Vec::with_capacity(n);
        let mut returns = Vec::with_capacity(n);
        for b in 0..n {
            let t = &self.items[rng.below(self.items.len() as u64) as usize];
            fill(&t.cells, &mut obs[b * size..(b + 1) * size]);
            actions.push(t.action as i64);
            returns.push(t.ret);
        }
        (
            Tensor::from_slice(&obs).reshape([n as i64, CHANNELS as i64, ROWS as i64, COLS as i64]),
            Tensor::from_slice(&actions).reshape([n as i64, 1]),
            Tensor::from_slice(&returns).reshape([n as i64, 1]),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::geometry::Vec2;
    use crate::sim::observation::Car;

    #[test]
    fn sparse_cells_round_trip_to_the_dense_grid() {
        let cars = [
            Car { id: String::new(), pos: Vec2::new(-50.0, 3.0), speed: 18.0, heading_deg: 90.0 },
            Car { id: String::new(), pos: Vec2::new(40.0, 7.0), speed: 12.0, heading_deg: -90.0 },
        ];
        let g = Grid::from_cars(&cars, 20.0);
        let cells = sparse(&g);
        assert_eq!(cells.len(), 2);
        let mut dense = vec![0.0; CHANNELS * ROWS * COLS];
        fill(&cells, &mut dense);
        assert_eq!(dense, g.values);
    }

    #[test]
    fn ring_overwrites_oldest_first() {
        let mut r = ReplayBuffer::new(2);
        for i in 0..3 {
            r.push(Transition { cells: vec![], action: i, ret: i as f32 });
        }
        assert_eq!(r.items.iter().map(|t| t.action).collect::<Vec<_>>(), vec![2, 1]);
    }
}
