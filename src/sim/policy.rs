//! Policies that need no learning: blind *go*, uniform random, and the
//! time-to-collision (TTC) baseline of Isele et al. (ICRA 2018).
use super::env::{Action, Layout, Scene};
use super::observation::Grid;
use super::traffic::CAR_LENGTH;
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

/// Goes when every car approaching one of the ego's conflict points would
/// need more than `threshold` seconds to reach it; otherwise waits one step.
pub struct Ttc {
    /// Seconds; the default is `Ttc::DEFAULT_THRESHOLD`.
    pub threshold: f64,
}

impl Ttc {
    /// Default threshold, s.
    pub const DEFAULT_THRESHOLD: f64 = 4.0;

    /// The smallest time for any car to reach any of the ego's conflict
    /// points (0 for a car on one), or infinity when nothing approaches.
    pub fn min_time_to_conflict(scene: &Scene, layout: &Layout) -> f64 {
        let mut min = f64::INFINITY;
        for c in &layout.conflicts {
            let normal = (-c.direction.y, c.direction.x);
            for car in &scene.cars {
                let d = car.pos.sub(c.point);
                let lateral = d.x * normal.0 + d.y * normal.1;
                let heading = crate::sim::geometry::Vec2::from_angle_deg(car.heading_deg);
                if lateral.abs() > layout.lane_width / 2.0 || heading.dot(c.direction) < 0.5 {
                    continue; // not in this lane, or not driving along it
                }
                let remaining = -d.dot(c.direction);
                if remaining < -CAR_LENGTH {
                    continue; // already past the conflict point
                }
                let t = if remaining <= 0.0 { 0.0 } else { remaining / car.speed.max(0.1) };
                min = min.min(t);
            }
        }
        min
    }
}

impl Policy for Ttc {
    fn act(&mut self, _: &Grid, scene: &Scene, layout: &Layout) -> Action {
        if Ttc::min_time_to_conflict(scene, layout) > self.threshold {
            Action::Go
        } else {
            Action::Wait(1)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::env::{Conflict, LaneShape};
    use crate::sim::geometry::Vec2;
    use crate::sim::observation::Car;

    fn layout() -> Layout {
        Layout {
            ego_path: vec![Vec2::new(0.0, 0.0), Vec2::new(0.0, 30.0)],
            lanes: vec![LaneShape { id: "we_in_0".into(), shape: vec![Vec2::new(-100.0, 5.0), Vec2::new(100.0, 5.0)] }],
            conflicts: vec![Conflict { lane: 0, point: Vec2::new(0.0, 5.0), direction: Vec2::new(1.0, 0.0), path_distance: 2.0 }],
            lane_width: 3.2,
            junction: vec![],
        }
    }

    fn scene(x: f64, speed: f64) -> Scene {
        Scene { cars: vec![Car { pos: Vec2::new(x, 5.0), speed, heading_deg: 90.0 }], step: 0 }
    }

    #[test]
    fn ttc_is_distance_over_speed_and_ignores_cars_past_the_point() {
        assert!((Ttc::min_time_to_conflict(&scene(-40.0, 20.0), &layout()) - 2.0).abs() < 1e-9);
        assert_eq!(Ttc::min_time_to_conflict(&scene(20.0, 20.0), &layout()), f64::INFINITY);
        assert_eq!(Ttc::min_time_to_conflict(&scene(2.0, 20.0), &layout()), 0.0);
    }

    #[test]
    fn ttc_waits_for_a_close_car_and_goes_for_a_far_one() {
        let mut p = Ttc { threshold: 4.0 };
        let g = Grid::from_cars(&[], 20.0);
        assert_eq!(p.act(&g, &scene(-40.0, 20.0), &layout()), Action::Wait(1));
        assert_eq!(p.act(&g, &scene(-90.0, 20.0), &layout()), Action::Go);
    }
}
