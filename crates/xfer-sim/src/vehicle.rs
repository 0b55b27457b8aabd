//! The vehicles both simulators share: the ego's size and its fixed driving
//! profile once it goes, where its path meets each traffic lane, and the
//! traffic car's size (what the TTC baseline and the pictures assume too).
use super::env::{Conflict, LaneShape};
use super::geometry::{closest, first_contact, Vec2};

pub use xfer_core::sim::{EGO_HALF_WIDTH, EGO_LENGTH};
/// Traffic car length, m (the `car` vType).
pub const CAR_LENGTH: f64 = 5.0;
/// Traffic car width, m (the `car` vType).
pub const CAR_WIDTH: f64 = 1.8;

/// Seconds to drive `distance` from standstill at `accel` up to `cap`.
pub fn time_to_travel(distance: f64, accel: f64, cap: f64) -> f64 {
    let ramp = cap * cap / (2.0 * accel);
    if distance <= ramp {
        (2.0 * distance / accel).sqrt()
    } else {
        cap / accel + (distance - ramp) / cap
    }
}

/// Where the ego's path meets each lane, ordered along the path, with the
/// times its fixed profile (accelerating at `accel` up to `turn_speed`)
/// enters and clears each lane.
pub fn conflicts(
    ego_path: &[Vec2],
    lanes: &[LaneShape],
    lane_width: f64,
    accel: f64,
    turn_speed: f64,
) -> Vec<Conflict> {
    let half = lane_width / 2.0 + EGO_HALF_WIDTH;
    let mut out: Vec<Conflict> = lanes
        .iter()
        .enumerate()
        .filter_map(|(lane, l)| {
            first_contact(ego_path, &l.shape, half, 0.25).map(
                |(path_distance, point, direction)| Conflict {
                    lane,
                    point,
                    direction,
                    lane_distance: closest(&l.shape, point).s,
                    path_distance,
                    ego_enter_time: time_to_travel(path_distance, accel, turn_speed),
                    ego_clear_time: time_to_travel(
                        path_distance + 2.0 * half + EGO_LENGTH,
                        accel,
                        turn_speed,
                    ),
                },
            )
        })
        .collect();
    out.sort_by(|a, b| a.path_distance.total_cmp(&b.path_distance));
    out
}
