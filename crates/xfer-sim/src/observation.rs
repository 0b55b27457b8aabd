//! The observation: an 18×26 occupancy grid in the ego's local frame, with
//! three channels per cell (occupancy, speed, heading) — the state the DQN sees.
//!
//! - **Range:** `x` (right of the ego) in [-100, 100) m, 26 columns of
//!   200/26 ≈ 7.69 m; `y` (ahead of the ego) in [-4, 32) m, 18 rows of 2 m.
//!   Lanes are 3.2 m wide, so each crossing lane covers one or two rows, and
//!   the 100 m either side is 5 s of travel at the 20 m/s limit.
//! - **Which cell:** the one holding a car's centre. When two cars share a
//!   cell, the one nearer the ego's origin wins.
//! - **Channels (normalisation):** `0` occupancy, 1.0 for a car; `1` speed
//!   divided by the speed limit (1.0 at 20 m/s); `2` heading relative to the
//!   ego in degrees, divided by 180 — a car driving to the ego's right (east)
//!   is +0.5, one driving to its left is −0.5. Empty cells are all zero.
//! - **Layout:** channel-major `[channel][row][col]`, row 0 at the back (y = −4 m).
use super::geometry::Vec2;

/// Rows of the grid (along the ego's heading).
pub const ROWS: usize = 18;
/// Columns of the grid (across the ego's heading).
pub const COLS: usize = 26;
/// Channels per cell.
pub const CHANNELS: usize = 3;
/// Lateral half-range, m.
pub const HALF_WIDTH: f64 = 100.0;
/// Range behind the ego's front bumper, m.
pub const BEHIND: f64 = 4.0;
/// Range ahead of the ego's front bumper, m.
pub const AHEAD: f64 = 32.0;

/// A traffic car in the ego frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Car {
    /// The car's id in SUMO, or its track id in a recording.
    pub id: String,
    /// Centre of the car, ego frame, m.
    pub pos: Vec2,
    /// Speed, m/s.
    pub speed: f64,
    /// Heading relative to the ego, degrees in (-180, 180], clockwise.
    pub heading_deg: f64,
    /// Length and width, m, where the recording gives them (`None`: the
    /// traffic car's, `CAR_LENGTH` × `CAR_WIDTH`). Only pictures read it.
    pub size: Option<(f64, f64)>,
}

impl Car {
    /// The car's velocity in the ego frame.
    pub fn velocity(&self) -> Vec2 {
        Vec2::from_angle_deg(self.heading_deg).scale(self.speed)
    }
}

/// An observation grid, `CHANNELS × ROWS × COLS` values.
#[derive(Clone, Debug, PartialEq)]
pub struct Grid {
    pub values: Vec<f32>,
}

/// The cell (row, col) holding ego-frame point `p`, if inside the grid.
pub fn cell_of(p: Vec2) -> Option<(usize, usize)> {
    let row = ((p.y + BEHIND) / ((AHEAD + BEHIND) / ROWS as f64)).floor();
    let col = ((p.x + HALF_WIDTH) / (2.0 * HALF_WIDTH / COLS as f64)).floor();
    if row < 0.0 || col < 0.0 || row >= ROWS as f64 || col >= COLS as f64 {
        return None;
    }
    Some((row as usize, col as usize))
}

impl Grid {
    /// Index of (channel, row, col) in `values`.
    pub fn index(channel: usize, row: usize, col: usize) -> usize {
        (channel * ROWS + row) * COLS + col
    }

    /// Value at (channel, row, col).
    pub fn at(&self, channel: usize, row: usize, col: usize) -> f32 {
        self.values[Grid::index(channel, row, col)]
    }

    /// Rasterises the cars; `speed_limit` normalises the speed channel.
    pub fn from_cars(cars: &[Car], speed_limit: f64) -> Grid {
        let mut values = vec![0.0f32; CHANNELS * ROWS * COLS];
        let mut nearest = vec![f64::INFINITY; ROWS * COLS];
        for car in cars {
            let Some((row, col)) = cell_of(car.pos) else {
                continue;
            };
            let d = car.pos.norm();
            if d >= nearest[row * COLS + col] {
                continue;
            }
            nearest[row * COLS + col] = d;
            values[Grid::index(0, row, col)] = 1.0;
            values[Grid::index(1, row, col)] = (car.speed / speed_limit) as f32;
            values[Grid::index(2, row, col)] = (car.heading_deg / 180.0) as f32;
        }
        Grid { values }
    }
}

/// The largest value the speed channel (1) holds when no car drives faster
/// than `fastest` m/s: `fastest / speed_limit`, rounded up to the next
/// float32, so that neither the grid's own rounding to float32 nor the last
/// bit of an interpolation can pass it. What the Gymnasium package's
/// observation space bounds the channel by.
pub fn speed_channel_max(fastest: f64, speed_limit: f64) -> f32 {
    let ratio = (fastest / speed_limit) as f32;
    f32::from_bits(ratio.to_bits() + 1)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_speed_channel_stays_below_its_bound() {
        let max = speed_channel_max(23.7, 20.0);
        assert!(f64::from(max) > 23.7 / 20.0 && max < 1.186);
        for speed in [0.0, 11.3, 23.7 - 1e-12, 23.7] {
            let car = Car {
                id: String::new(),
                pos: Vec2::new(0.0, 0.0),
                speed,
                heading_deg: 90.0,
                size: None,
            };
            let grid = Grid::from_cars(&[car], 20.0);
            assert!(
                grid.at(1, 2, 13) <= max,
                "{speed} m/s gives {}",
                grid.at(1, 2, 13)
            );
        }
    }

    #[test]
    fn cells_cover_the_documented_range() {
        assert_eq!(cell_of(Vec2::new(-100.0, -4.0)), Some((0, 0)));
        assert_eq!(cell_of(Vec2::new(99.99, 31.99)), Some((ROWS - 1, COLS - 1)));
        assert_eq!(cell_of(Vec2::new(0.0, 0.0)), Some((2, 13)));
        assert_eq!(cell_of(Vec2::new(100.0, 0.0)), None);
        assert_eq!(cell_of(Vec2::new(0.0, -4.01)), None);
    }

    #[test]
    fn nearer_car_wins_a_shared_cell() {
        let far = Car {
            id: String::new(),
            pos: Vec2::new(-95.0, 10.5),
            speed: 10.0,
            heading_deg: 90.0,
            size: None,
        };
        let near = Car {
            id: String::new(),
            pos: Vec2::new(-93.0, 10.5),
            speed: 20.0,
            heading_deg: 90.0,
            size: None,
        };
        let g = Grid::from_cars(&[far, near], 20.0);
        let (r, c) = cell_of(Vec2::new(-93.0, 10.5)).unwrap();
        assert_eq!(g.at(1, r, c), 1.0);
        assert_eq!(g.values.iter().filter(|v| **v != 0.0).count(), 3);
    }
}
