//! The replay buffer: (observation, action, n-step return) triples, the
//! return computed when the episode ended, so no next state is kept.
//! Observations are stored sparsely (the occupied cells only: a few dozen
//! bytes instead of 5.6 kB), which keeps a 100k buffer near 10 MB and makes
//! it cheap to checkpoint.
use crate::rng::Rng;
use crate::sim::observation::{Grid, COLS, ROWS};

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
        .map(|i| Cell {
            index: i as u16,
            speed: grid.values[ROWS * COLS + i],
            heading: grid.values[2 * ROWS * COLS + i],
        })
        .collect()
}

/// Writes the cells into a zeroed grid buffer of `CHANNELS * ROWS * COLS`.
pub fn fill(cells: &[Cell], out: &mut [f32]) {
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
        ReplayBuffer {
            capacity,
            items: Vec::new(),
            next: 0,
        }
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

    /// A uniform batch of `n` (with replacement): one draw from `rng` per item.
    pub fn sample(&self, rng: &mut Rng, n: usize) -> Vec<&Transition> {
        (0..n)
            .map(|_| &self.items[rng.below(self.items.len() as u64) as usize])
            .collect()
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
            Car {
                id: String::new(),
                pos: Vec2::new(-50.0, 3.0),
                speed: 18.0,
                heading_deg: 90.0,
                size: None,
            },
            Car {
                id: String::new(),
                pos: Vec2::new(40.0, 7.0),
                speed: 12.0,
                heading_deg: -90.0,
                size: None,
            },
        ];
        let g = Grid::from_cars(&cars, 20.0);
        let cells = sparse(&g);
        assert_eq!(cells.len(), 2);
        let mut dense = vec![0.0; crate::sim::observation::CHANNELS * ROWS * COLS];
        fill(&cells, &mut dense);
        assert_eq!(dense, g.values);
    }

    #[test]
    fn ring_overwrites_oldest_first() {
        let mut r = ReplayBuffer::new(2);
        for i in 0..3 {
            r.push(Transition {
                cells: vec![],
                action: i,
                ret: i as f32,
            });
        }
        assert_eq!(
            r.items.iter().map(|t| t.action).collect::<Vec<_>>(),
            vec![2, 1]
        );
    }
}
