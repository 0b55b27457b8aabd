//! The traffic process, drawn from xfer's own RNG so that an episode depends
//! only on its seed: Bernoulli arrivals per lane per step, each car's
//! desired-speed factor, the warmed-up layout at the start of an episode, and
//! driver imperfection.
//!
//! SUMO's IDM is deterministic (it ignores `sigma`), so all randomness in an
//! episode is here. Driver imperfection follows Krauss's dawdling in size:
//! once a second each car's desired speed is lowered by `sigma · U · a · 1 s`
//! (U uniform in [0, 1), `a` the car's acceleration, 2.6 m/s²), redrawn the
//! next second.
use crate::params::SimParams;
use crate::rng::Rng;
use crate::vehicle::CAR_LENGTH;

/// Traffic acceleration, m/s² (the `car` vType).
pub const CAR_ACCEL: f64 = 2.6;
/// Standstill gap of the traffic, m (the `car` vType's minGap).
pub const CAR_MIN_GAP: f64 = 2.5;

/// A desired-speed factor: N(1, dev²) clipped to 1 ± 2·dev.
pub fn speed_factor(rng: &mut Rng, dev: f64) -> f64 {
    (1.0 + dev * rng.normal()).clamp(1.0 - 2.0 * dev, 1.0 + 2.0 * dev)
}

/// The fastest a SUMO car drives under `params`, m/s: its desired-speed
/// factor's clip, 1 + 2·`speed_dev`, times the speed limit, with 1% slack for
/// SUMO's rounding.
pub fn fastest_speed(params: &SimParams) -> f64 {
    (1.0 + 2.0 * params.speed_dev) * params.speed_limit * 1.01
}

/// The dawdling multiplier on a car's desired speed for the next second.
pub fn dawdle(rng: &mut Rng, sigma: f64, speed_limit: f64) -> f64 {
    1.0 - sigma * rng.uniform() * CAR_ACCEL / speed_limit
}

/// One car of the warmed-up layout of a lane.
#[derive(Clone, Debug, PartialEq)]
pub struct Placed {
    /// Front-bumper position along the lane's route, m from its start.
    pub pos: f64,
    /// Desired-speed factor.
    pub factor: f64,
}

/// The layout of one lane at the start of an episode, as if the arrival
/// process had run forever in free flow: a car that arrived `k` steps ago
/// is `k · dt · factor · v` along the route, unless it has caught up with
/// the car ahead, in which case it follows at the IDM equilibrium gap.
/// Returned front-first.
pub fn warm_layout(
    rng: &mut Rng,
    p_step: f64,
    dt: f64,
    speed_limit: f64,
    speed_dev: f64,
    headway: f64,
    route_length: f64,
) -> Vec<Placed> {
    let slowest = (1.0 - 2.0 * speed_dev).max(0.1) * speed_limit;
    let max_age_steps = (route_length / (slowest * dt)).ceil() as u64;
    // Draw newest first (k = 1 is the last step), so that the stream is
    // consumed in a fixed order.
    let mut arrivals = Vec::new();
    for k in 1..=max_age_steps {
        if rng.bernoulli(p_step) {
            arrivals.push((k, speed_factor(rng, speed_dev)));
        }
    }
    let mut out: Vec<Placed> = Vec::new();
    for &(k, factor) in arrivals.iter().rev() {
        let free = k as f64 * dt * factor * speed_limit;
        let pos = match out.last() {
            Some(ahead) => {
                let gap =
                    CAR_LENGTH + CAR_MIN_GAP + headway * factor.min(ahead.factor) * speed_limit;
                free.min(ahead.pos - gap)
            }
            None => free,
        };
        if pos > route_length {
            continue; // already gone
        }
        if pos < CAR_LENGTH {
            break; // still waiting to enter
        }
        out.push(Placed { pos, factor });
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layout_density_matches_the_arrival_rate() {
        // 0.2 cars/s at ~20 m/s is one car per ~100 m of lane.
        let mut rng = Rng::new(11);
        let p = 1.0 - 0.8f64.powf(0.2);
        let (mut cars, runs) = (0usize, 2000);
        for _ in 0..runs {
            let lay = warm_layout(&mut rng, p, 0.2, 20.0, 0.1, 1.0, 400.0);
            assert!(lay
                .windows(2)
                .all(|w| w[0].pos - w[1].pos >= CAR_LENGTH + CAR_MIN_GAP));
            cars += lay.len();
        }
        let per_100m = cars as f64 / runs as f64 / 4.0;
        let expected = -0.8f64.ln() * 100.0 / 20.0; // Poisson rate per second × seconds per 100 m
        assert!(
            (per_100m - expected).abs() < 0.1,
            "{per_100m} vs {expected}"
        );
    }

    #[test]
    fn factors_and_dawdles_stay_in_range() {
        let mut rng = Rng::new(2);
        for _ in 0..10_000 {
            let f = speed_factor(&mut rng, 0.1);
            assert!((0.8..=1.2).contains(&f));
            let d = dawdle(&mut rng, 0.5, 20.0);
            assert!((1.0 - 0.5 * 2.6 / 20.0..=1.0).contains(&d));
        }
    }
}
