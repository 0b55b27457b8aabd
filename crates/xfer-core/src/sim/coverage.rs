//! How much of a recording's crossing traffic the TTC baseline sees: of the
//! recorded vehicles that enter the conflict zone, those that lie on one of
//! the intersection file's crossing lanes (within half a lane width, heading
//! within `HEADING_TOLERANCE_DEG` of the lane's) for all of the `LOOKBACK_S`
//! seconds before they enter. The TTC baseline times only cars on a
//! crossing lane, so a vehicle off every lane is traffic it cannot wait for.
//! `xfer import` prints the count and names the vehicles it misses.
use super::geometry::{closest, inside, Vec2};
use super::recording::Recording;

/// How long before entering the zone a vehicle must already be on a crossing lane, s.
pub const LOOKBACK_S: f64 = 3.0;
/// A vehicle is on a lane when its heading is within this of the lane's, degrees.
pub const HEADING_TOLERANCE_DEG: f64 = 45.0;
/// Below this speed a tracked heading says little: only the distance counts, m/s.
const HEADING_MIN_SPEED: f64 = 1.0;
/// `xfer import` warns when fewer than this share of the entering vehicles are on a lane.
pub const WARN_BELOW: f64 = 0.9;

/// A vehicle that enters the zone off every crossing lane.
#[derive(Clone, Debug, PartialEq)]
pub struct Missed {
    pub track: String,
    /// When it enters the zone, s.
    pub enters_at: f64,
    /// Where it is `LOOKBACK_S` before (or at its first sample, if later).
    pub from: Vec2,
    /// The largest distance from the nearest crossing lane in that time, m
    /// (infinite where it drove against every lane near it).
    pub off_by: f64,
}

/// The count and the vehicles missed.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Coverage {
    /// Vehicles that enter the zone within the recording's window, seen before they do.
    pub entering: usize,
    /// Of those, the ones on a crossing lane for the whole look-back.
    pub on_lane: usize,
    pub missed: Vec<Missed>,
}

impl Coverage {
    /// The share on a lane (1 when no vehicle enters).
    pub fn share(&self) -> f64 {
        if self.entering == 0 {
            1.0
        } else {
            self.on_lane as f64 / self.entering as f64
        }
    }
}

/// Whether an agent type is a vehicle (not a pedestrian or a cyclist, who keep off the lanes).
pub fn is_vehicle(agent_type: &str) -> bool {
    let t = agent_type.to_ascii_lowercase();
    !(t.contains("pedestrian") || t.contains("bicycle") || t.contains("cyclist"))
}

/// The coverage of `rec`'s crossing lanes (`lane_width` wide) over its vehicles.
pub fn coverage(rec: &Recording, lane_width: f64) -> Coverage {
    let lanes = rec.info.lanes();
    let zone = rec.info.conflict_zone();
    let half = lane_width / 2.0;
    let mut out = Coverage::default();
    for t in rec.tracks.iter().filter(|t| is_vehicle(&t.agent_type)) {
        // Its first entry: a sample inside after one outside.
        let Some(i) = (1..t.samples.len())
            .find(|&i| inside(&zone, t.samples[i].pos) && !inside(&zone, t.samples[i - 1].pos))
        else {
            continue;
        };
        let entry = t.samples[i].t;
        if entry < rec.start || entry > rec.end {
            continue;
        }
        let before: Vec<_> = t.samples[..i]
            .iter()
            .filter(|s| s.t >= entry - LOOKBACK_S - 1e-9)
            .collect();
        out.entering += 1;
        let mut off_by: f64 = 0.0;
        let mut all_on = true;
        for s in &before {
            let heading = Vec2::from_angle_deg(s.heading_deg);
            let best = lanes
                .iter()
                .filter(|l| l.len() >= 2)
                .map(|l| closest(l, s.pos))
                .filter(|c| {
                    s.speed < HEADING_MIN_SPEED
                        || c.direction.dot(heading) >= HEADING_TOLERANCE_DEG.to_radians().cos()
                })
                .map(|c| c.distance)
                .fold(f64::INFINITY, f64::min);
            off_by = off_by.max(best);
            all_on &= best <= half;
        }
        if all_on {
            out.on_lane += 1;
        } else {
            out.missed.push(Missed {
                track: t.id.clone(),
                enters_at: entry,
                from: before.first().map_or(t.samples[i].pos, |s| s.pos),
                off_by,
            });
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::recording::{Bounds, IntersectionFile, Pose, Sample, Track};

    /// A zone around the origin, one eastbound crossing lane at y = 0.
    fn recording(tracks: Vec<Track>) -> Recording {
        let info = IntersectionFile {
            tracks: vec![],
            synthetic: true,
            source: String::new(),
            stop_line: Pose {
                x: 0.0,
                y: -5.0,
                psi_rad: std::f64::consts::FRAC_PI_2,
            },
            ego_path: vec![[0.0, -5.0], [0.0, 20.0]],
            conflict_zone: vec![[-2.0, -5.0], [2.0, -5.0], [2.0, 5.0], [-2.0, 5.0]],
            bounds: Bounds {
                x: [-100.0, 100.0],
                y: [-100.0, 100.0],
            },
            turn_speed: None,
            lanes: vec![vec![[-100.0, 0.0], [100.0, 0.0]]],
            labels: None,
            window: None,
            mask: vec![],
        };
        Recording {
            name: "t".into(),
            file: "t.yaml".into(),
            sha256: String::new(),
            info,
            tracks,
            masked: vec![],
            frame_interval: 0.1,
            start: 0.0,
            end: 100.0,
        }
    }

    /// A car at 10 m/s from `from` heading `heading_deg` (SUMO angle), sampled every 0.1 s for 10 s.
    fn car(id: &str, from: Vec2, heading_deg: f64) -> Track {
        let d = Vec2::from_angle_deg(heading_deg);
        Track {
            id: id.into(),
            agent_type: "car".into(),
            length: 4.5,
            width: 1.8,
            samples: (0..100)
                .map(|k| Sample {
                    t: 10.0 + k as f64 * 0.1,
                    pos: from + d.scale(k as f64),
                    speed: 10.0,
                    heading_deg,
                })
                .collect(),
        }
    }

    #[test]
    fn a_car_on_the_lane_is_seen_and_one_off_it_is_missed() {
        let on = car("on", Vec2::new(-50.0, 0.5), 90.0);
        // From the south-west, diagonally: within the lane only near the zone.
        let diagonal = car("diagonal", Vec2::new(-30.0, -30.0), 45.0);
        // Driving along the lane the wrong way.
        let against = car("against", Vec2::new(50.0, 0.0), 270.0);
        let person = Track {
            agent_type: "pedestrian/bicycle".into(),
            ..car("walker", Vec2::new(-30.0, -30.0), 45.0)
        };
        let c = coverage(&recording(vec![on, diagonal, against, person]), 3.2);
        assert_eq!((c.entering, c.on_lane), (3, 1), "{c:?}");
        let missed: Vec<&str> = c.missed.iter().map(|m| m.track.as_str()).collect();
        assert_eq!(missed, ["diagonal", "against"]);
        assert!(c.missed[0].off_by > 10.0, "{:?}", c.missed[0]);
        assert!((c.share() - 1.0 / 3.0).abs() < 1e-12);
    }

    #[test]
    fn a_car_that_enters_outside_the_window_is_not_counted() {
        let mut r = recording(vec![car("on", Vec2::new(-50.0, 0.5), 90.0)]);
        r.end = 12.0;
        assert_eq!(coverage(&r, 3.2), Coverage::default());
    }
}
