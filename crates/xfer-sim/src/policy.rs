//! Policies that need no learning: blind *go*, uniform random, and the
//! time-to-collision (TTC) baseline of Isele et al. (ICRA 2018).
use super::env::{Action, Layout, Scene};
use super::geometry::{closest, Vec2};
use super::observation::Grid;
use super::vehicle::CAR_LENGTH;
use crate::rng::Rng;

/// Chooses an action at each decision.
pub trait Policy {
    fn act(&mut self, obs: &Grid, scene: &Scene, layout: &Layout) -> Action;
}

/// Goes at once.
pub struct Go;

impl Policy for Go {
    fn act(&mut self, _: &Grid, _: &Scene, _: &Layout) -> Action {
        Action::Go
    }
}

/// Picks one of the five actions uniformly, from its own RNG stream.
pub struct Random {
    pub rng: Rng,
}

impl Policy for Random {
    fn act(&mut self, _: &Grid, _: &Scene, _: &Layout) -> Action {
        Action::ALL[self.rng.below(Action::ALL.len() as u64) as usize]
    }
}

/// The time-to-collision baseline. For each conflict point of the ego's path
/// and each car driving along that lane towards it, the car's time to reach
/// the point is its distance *along the lane's centre line* (so a car on a
/// curve, turning into the lane, is measured along the curve) over its
/// speed, and it has passed the point once it has covered its own length and
/// a lane width more. A car is on a lane when it lies within half a lane
/// width of its centre line and heads along it there. The ego, from
/// standstill on its fixed profile, occupies that lane from `ego_enter_time`
/// to `ego_clear_time`. The policy goes when every car either reaches the
/// point more than `threshold` seconds after the ego has cleared it, or has
/// passed it more than `threshold` seconds before the ego enters; otherwise
/// it waits one step.
pub struct Ttc {
    /// Safety margin, s; the default is `Ttc::DEFAULT_THRESHOLD`.
    pub threshold: f64,
}

impl Ttc {
    /// Default margin, s.
    pub const DEFAULT_THRESHOLD: f64 = 0.25;

    /// The smallest safety margin over all cars and conflict points, s
    /// (negative: the ego and a car would share a lane). Infinity when no
    /// car approaches.
    pub fn min_margin(scene: &Scene, layout: &Layout) -> f64 {
        let mut min = f64::INFINITY;
        for c in &layout.conflicts {
            let lane = &layout.lanes[c.lane].shape;
            for car in &scene.cars {
                let at = closest(lane, car.pos);
                let heading = Vec2::from_angle_deg(car.heading_deg);
                if at.distance > layout.lane_width / 2.0 || heading.dot(at.direction) < 0.5 {
                    continue; // not on this lane, or not driving along it
                }
                let remaining = c.lane_distance - at.s;
                let past = remaining + CAR_LENGTH + layout.lane_width;
                if past < 0.0 {
                    continue; // already clear of the conflict point
                }
                let v = car.speed.max(0.1);
                let after = remaining / v - c.ego_clear_time;
                let before = c.ego_enter_time - past / v;
                min = min.min(after.max(before));
            }
        }
        min
    }
}

impl Policy for Ttc {
    fn act(&mut self, _: &Grid, scene: &Scene, layout: &Layout) -> Action {
        if Ttc::min_margin(scene, layout) > self.threshold {
            Action::Go
        } else {
            Action::Wait(1)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::{Conflict, LaneShape};
    use crate::observation::Car;

    fn layout() -> Layout {
        Layout {
            ego_path: vec![Vec2::new(0.0, 0.0), Vec2::new(0.0, 30.0)],
            lanes: vec![LaneShape {
                id: "we_in_0".into(),
                shape: vec![Vec2::new(-300.0, 5.0), Vec2::new(100.0, 5.0)],
            }],
            conflicts: vec![Conflict {
                lane: 0,
                point: Vec2::new(0.0, 5.0),
                direction: Vec2::new(1.0, 0.0),
                lane_distance: 300.0,
                path_distance: 2.0,
                ego_enter_time: 1.0,
                ego_clear_time: 2.5,
            }],
            lane_width: 3.2,
            junction: vec![],
        }
    }

    fn scene(x: f64, speed: f64) -> Scene {
        Scene {
            cars: vec![Car {
                id: String::new(),
                pos: Vec2::new(x, 5.0),
                speed,
                heading_deg: 90.0,
                size: None,
            }],
            step: 0,
        }
    }

    #[test]
    fn margin_compares_the_car_with_the_ego_occupancy_window() {
        // 40 m away at 20 m/s: arrives at 2 s while the ego clears at 2.5 s.
        assert!((Ttc::min_margin(&scene(-40.0, 20.0), &layout()) - (2.0 - 2.5)).abs() < 1e-9);
        // 200 m away: 10 s - 2.5 s.
        assert!((Ttc::min_margin(&scene(-200.0, 20.0), &layout()) - 7.5).abs() < 1e-9);
        // On the point: passes (5 + 3.2) m later, 0.41 s, before the ego enters at 1 s.
        assert!((Ttc::min_margin(&scene(0.0, 20.0), &layout()) - (1.0 - 8.2 / 20.0)).abs() < 1e-9);
        // Well past it: no threat.
        assert_eq!(
            Ttc::min_margin(&scene(20.0, 20.0), &layout()),
            f64::INFINITY
        );
    }

    #[test]
    fn a_car_turning_into_the_lane_is_timed_along_the_curve() {
        // The lane comes up from the south at x = -20 and turns east along
        // y = 5. A car 15 m before the corner, northbound at 10 m/s, is
        // 15 + 20 m from the conflict point at (0, 5): there at 3.5 s, 1 s
        // after the ego clears at 2.5 s. Measured along its heading alone it
        // would not count at all.
        let mut l = layout();
        l.lanes[0].shape = vec![
            Vec2::new(-20.0, -30.0),
            Vec2::new(-20.0, 5.0),
            Vec2::new(100.0, 5.0),
        ];
        l.conflicts[0].lane_distance = 35.0 + 20.0;
        let car = Car {
            id: String::new(),
            pos: Vec2::new(-20.0, -10.0),
            speed: 10.0,
            heading_deg: 0.0,
            size: None,
        };
        let m = Ttc::min_margin(
            &Scene {
                cars: vec![car],
                step: 0,
            },
            &l,
        );
        assert!((m - 1.0).abs() < 1e-9, "{m}");
    }

    #[test]
    fn ttc_waits_for_a_close_car_and_goes_for_a_far_one() {
        let mut p = Ttc { threshold: 1.0 };
        let g = Grid::from_cars(&[], 20.0);
        assert_eq!(p.act(&g, &scene(-40.0, 20.0), &layout()), Action::Wait(1));
        assert_eq!(p.act(&g, &scene(-90.0, 20.0), &layout()), Action::Go);
    }
}
