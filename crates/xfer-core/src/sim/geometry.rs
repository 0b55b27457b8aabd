//! Plane geometry for the intersection: the ego's local frame, polylines,
//! and where the ego's path first meets a traffic lane (its conflict point).
//!
//! Angles follow SUMO: degrees clockwise from north (+y). In the ego frame
//! the origin is the ego's front bumper at the stop line, +y is the ego's
//! heading ("ahead") and +x is to its right.

use std::ops::{Add, Sub};

/// A point or vector in metres.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Vec2 {
    pub x: f64,
    pub y: f64,
}

impl std::ops::Sub for Vec2 {
    type Output = Vec2;
    fn sub(self, o: Vec2) -> Vec2 {
        Vec2::new(self.x - o.x, self.y - o.y)
    }
}

impl std::ops::Add for Vec2 {
    type Output = Vec2;
    fn add(self, o: Vec2) -> Vec2 {
        Vec2::new(self.x + o.x, self.y + o.y)
    }
}

impl Vec2 {
    pub const fn new(x: f64, y: f64) -> Self {
        Vec2 { x, y }
    }
    pub fn scale(self, k: f64) -> Vec2 {
        Vec2::new(self.x * k, self.y * k)
    }
    pub fn dot(self, o: Vec2) -> f64 {
        self.x * o.x + self.y * o.y
    }
    pub fn norm(self) -> f64 {
        self.dot(self).sqrt()
    }
    /// Unit vector of a SUMO angle (degrees clockwise from north).
    pub fn from_angle_deg(angle: f64) -> Vec2 {
        let r = angle.to_radians();
        Vec2::new(r.sin(), r.cos())
    }
    /// SUMO angle of this vector.
    pub fn angle_deg(self) -> f64 {
        self.x.atan2(self.y).to_degrees()
    }
}

/// Wraps an angle difference into (-180, 180].
pub fn wrap_deg(a: f64) -> f64 {
    let mut a = a % 360.0;
    if a <= -180.0 {
        a += 360.0;
    } else if a > 180.0 {
        a -= 360.0;
    }
    a
}

/// The ego's local frame: origin and heading in SUMO coordinates.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Frame {
    pub origin: Vec2,
    pub heading_deg: f64,
}

impl Frame {
    /// A global point in ego coordinates (x right, y ahead).
    pub fn to_local(&self, p: Vec2) -> Vec2 {
        let d = p.sub(self.origin);
        let f = Vec2::from_angle_deg(self.heading_deg);
        let r = Vec2::new(f.y, -f.x);
        Vec2::new(d.dot(r), d.dot(f))
    }
    /// A global SUMO angle relative to the ego heading, in (-180, 180].
    pub fn to_local_angle(&self, angle_deg: f64) -> f64 {
        wrap_deg(angle_deg - self.heading_deg)
    }
    /// An ego-frame point in global coordinates (the inverse of `to_local`).
    pub fn to_world(&self, p: Vec2) -> Vec2 {
        let f = Vec2::from_angle_deg(self.heading_deg);
        let r = Vec2::new(f.y, -f.x);
        self.origin.add(r.scale(p.x)).add(f.scale(p.y))
    }
    /// An ego-relative angle as a global SUMO angle, in (-180, 180].
    pub fn to_world_angle(&self, angle_deg: f64) -> f64 {
        wrap_deg(angle_deg + self.heading_deg)
    }
}

/// A SUMO angle (degrees clockwise from north) from a mathematical yaw
/// (radians counter-clockwise from +x, as in the INTERACTION dataset).
pub fn sumo_angle_from_yaw(psi_rad: f64) -> f64 {
    wrap_deg(90.0 - psi_rad.to_degrees())
}

/// The mathematical yaw in (-π, π] of a SUMO angle.
pub fn yaw_from_sumo_angle(angle_deg: f64) -> f64 {
    wrap_deg(90.0 - angle_deg).to_radians()
}

/// A vehicle's footprint: a rectangle around `centre`, long side along `heading_deg`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Footprint {
    pub centre: Vec2,
    pub heading_deg: f64,
    pub length: f64,
    pub width: f64,
}

impl Footprint {
    /// Whether two footprints overlap (separating-axis test).
    pub fn overlaps(&self, other: &Footprint) -> bool {
        let axes = |f: &Footprint| {
            let a = Vec2::from_angle_deg(f.heading_deg);
            [a, Vec2::new(a.y, -a.x)]
        };
        let radius = |f: &Footprint, axis: Vec2| {
            let [l, w] = axes(f);
            (l.dot(axis)).abs() * f.length / 2.0 + (w.dot(axis)).abs() * f.width / 2.0
        };
        let d = other.centre.sub(self.centre);
        axes(self)
            .into_iter()
            .chain(axes(other))
            .all(|axis| d.dot(axis).abs() <= radius(self, axis) + radius(other, axis))
    }
}

/// Whether `p` lies inside the polygon `poly` (even-odd rule).
pub fn inside(poly: &[Vec2], p: Vec2) -> bool {
    let mut inside = false;
    let n = poly.len();
    for i in 0..n {
        let (a, b) = (poly[i], poly[(i + n - 1) % n]);
        if (a.y > p.y) != (b.y > p.y) && p.x < (b.x - a.x) * (p.y - a.y) / (b.y - a.y) + a.x {
            inside = !inside;
        }
    }
    inside
}

/// Length of a polyline.
pub fn length(line: &[Vec2]) -> f64 {
    line.windows(2).map(|w| w[1].sub(w[0]).norm()).sum()
}

/// The point at arc length `s` along a polyline, clamped to its ends.
pub fn point_at(line: &[Vec2], s: f64) -> Vec2 {
    let mut left = s.max(0.0);
    for w in line.windows(2) {
        let seg = w[1].sub(w[0]);
        let l = seg.norm();
        if left <= l && l > 0.0 {
            return w[0].add(seg.scale(left / l));
        }
        left -= l;
    }
    *line.last().expect("non-empty polyline")
}

/// Closest point of a polyline to `p`: (distance, the point, unit direction there).
pub fn project(line: &[Vec2], p: Vec2) -> (f64, Vec2, Vec2) {
    let c = closest(line, p);
    (c.distance, c.point, c.direction)
}

/// Where a point lies relative to a polyline (see `closest`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Station {
    /// Arc length along the line to the closest point, m.
    pub s: f64,
    /// Distance from the point to the line, m.
    pub distance: f64,
    /// The closest point on the line.
    pub point: Vec2,
    /// The line's unit direction there.
    pub direction: Vec2,
}

/// The closest point of a polyline to `p`, with its arc length along the
/// line: how far along a lane a car is, not only how far from it.
pub fn closest(line: &[Vec2], p: Vec2) -> Station {
    let mut best = Station {
        s: 0.0,
        distance: f64::INFINITY,
        point: line[0],
        direction: Vec2::new(0.0, 1.0),
    };
    let mut start = 0.0;
    for w in line.windows(2) {
        let seg = w[1].sub(w[0]);
        let l2 = seg.dot(seg);
        if l2 == 0.0 {
            continue;
        }
        let t = (p.sub(w[0]).dot(seg) / l2).clamp(0.0, 1.0);
        let q = w[0].add(seg.scale(t));
        let d = p.sub(q).norm();
        let l = l2.sqrt();
        if d < best.distance {
            best = Station {
                s: start + t * l,
                distance: d,
                point: q,
                direction: seg.scale(1.0 / l),
            };
        }
        start += l;
    }
    best
}

/// The first point along `path` (sampled every `step` m) that comes within
/// `half_width` of `lane`'s centre line, as (arc length on path, point on the
/// lane, lane direction there). `None` when the path never meets the lane.
pub fn first_contact(
    path: &[Vec2],
    lane: &[Vec2],
    half_width: f64,
    step: f64,
) -> Option<(f64, Vec2, Vec2)> {
    let total = length(path);
    let mut s = 0.0;
    while s <= total {
        let (d, q, dir) = project(lane, point_at(path, s));
        if d < half_width {
            return Some((s, q, dir));
        }
        s += step;
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_maps_ahead_to_plus_y_and_right_to_plus_x() {
        let f = Frame {
            origin: Vec2::new(10.0, 5.0),
            heading_deg: 90.0,
        }; // facing east
        let ahead = f.to_local(Vec2::new(15.0, 5.0));
        assert!(
            (ahead.x).abs() < 1e-9 && (ahead.y - 5.0).abs() < 1e-9,
            "{ahead:?}"
        );
        let right = f.to_local(Vec2::new(10.0, 2.0)); // south is right when facing east
        assert!(
            (right.x - 3.0).abs() < 1e-9 && right.y.abs() < 1e-9,
            "{right:?}"
        );
        assert_eq!(f.to_local_angle(0.0), -90.0);
        assert_eq!(wrap_deg(270.0), -90.0);
    }

    #[test]
    fn world_and_local_frames_are_inverse() {
        let f = Frame {
            origin: Vec2::new(10.0, 5.0),
            heading_deg: 37.0,
        };
        let p = Vec2::new(-3.0, 8.5);
        let back = f.to_local(f.to_world(p));
        assert!(back.sub(p).norm() < 1e-9);
        assert!((f.to_local_angle(f.to_world_angle(-120.0)) + 120.0).abs() < 1e-9);
        assert!((sumo_angle_from_yaw(0.0) - 90.0).abs() < 1e-9); // +x is east
        assert!((yaw_from_sumo_angle(sumo_angle_from_yaw(2.0)) - 2.0).abs() < 1e-9);
    }

    #[test]
    fn footprints_overlap_only_when_touching() {
        let a = Footprint {
            centre: Vec2::new(0.0, 0.0),
            heading_deg: 0.0,
            length: 5.0,
            width: 1.8,
        };
        let side = |x: f64, h: f64| Footprint {
            centre: Vec2::new(x, 0.0),
            heading_deg: h,
            length: 5.0,
            width: 1.8,
        };
        assert!(a.overlaps(&side(1.7, 0.0)));
        assert!(!a.overlaps(&side(1.9, 0.0)));
        // Crossing at right angles: half width + half length apart touch.
        assert!(a.overlaps(&side(3.3, 90.0)));
        assert!(!a.overlaps(&side(3.5, 90.0)));
        // Diagonal: the rotated box's corner reaches 0.9 + (2.5+0.9)/sqrt2.
        assert!(!a.overlaps(&side(3.4, 45.0)));
        assert!(a.overlaps(&side(3.2, 45.0)));
    }

    #[test]
    fn points_inside_a_polygon() {
        let sq = [
            Vec2::new(0.0, 0.0),
            Vec2::new(4.0, 0.0),
            Vec2::new(4.0, 4.0),
            Vec2::new(0.0, 4.0),
        ];
        assert!(inside(&sq, Vec2::new(2.0, 2.0)));
        assert!(!inside(&sq, Vec2::new(5.0, 2.0)));
        assert!(!inside(&sq, Vec2::new(2.0, -0.1)));
    }

    #[test]
    fn closest_gives_the_arc_length_along_a_bent_line() {
        // Along +x for 10 m, then up +y.
        let line = [
            Vec2::new(0.0, 0.0),
            Vec2::new(10.0, 0.0),
            Vec2::new(10.0, 0.0),
            Vec2::new(10.0, 20.0),
        ];
        let c = closest(&line, Vec2::new(11.0, 5.0));
        assert!(
            (c.s - 15.0).abs() < 1e-12 && (c.distance - 1.0).abs() < 1e-12,
            "{c:?}"
        );
        assert!((c.direction.y - 1.0).abs() < 1e-12);
        let c = closest(&line, Vec2::new(4.0, -2.0));
        assert!(
            (c.s - 4.0).abs() < 1e-12 && (c.distance - 2.0).abs() < 1e-12,
            "{c:?}"
        );
        assert_eq!(
            project(&line, Vec2::new(4.0, -2.0)),
            (c.distance, c.point, c.direction)
        );
    }

    #[test]
    fn straight_path_crosses_a_lane_where_expected() {
        let path = [Vec2::new(0.0, 0.0), Vec2::new(0.0, 20.0)];
        let lane = [Vec2::new(-50.0, 8.0), Vec2::new(50.0, 8.0)];
        let (s, q, dir) = first_contact(&path, &lane, 1.6, 0.1).unwrap();
        assert!((s - 6.5).abs() < 0.11, "{s}");
        assert!((q.y - 8.0).abs() < 1e-9 && q.x.abs() < 1e-9);
        assert!((dir.x - 1.0).abs() < 1e-9);
        assert!(first_contact(
            &path,
            &[Vec2::new(-50.0, 30.0), Vec2::new(50.0, 30.0)],
            1.6,
            0.1
        )
        .is_none());
    }
}
