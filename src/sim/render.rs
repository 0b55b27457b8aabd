//! Drawing one decision of a task as SVG: roads, junction, the ego and its
//! path, its conflict points, and the traffic coloured by speed.
use std::fmt::Write;

use super::env::{Layout, Scene};
use super::geometry::{point_at, Vec2};
use super::observation::{AHEAD, BEHIND, COLS, HALF_WIDTH, ROWS};
use super::vehicle::CAR_LENGTH;

const PX_PER_M: f64 = 5.0;
const X_MIN: f64 = -110.0;
const X_MAX: f64 = 110.0;
const Y_MIN: f64 = -20.0;
const Y_MAX: f64 = 45.0;

fn px(p: Vec2) -> (f64, f64) {
    ((p.x - X_MIN) * PX_PER_M, (Y_MAX - p.y) * PX_PER_M)
}

fn polyline(points: &[Vec2]) -> String {
    points
        .iter()
        .map(|p| {
            let (x, y) = px(*p);
            format!("{x:.1},{y:.1}")
        })
        .collect::<Vec<_>>()
        .join(" ")
}

fn car_rect(out: &mut String, centre: Vec2, heading_deg: f64, fill: &str) {
    let (x, y) = px(centre);
    let (l, w) = (CAR_LENGTH * PX_PER_M, 1.8 * PX_PER_M);
    // In SVG (y down) a clockwise SUMO angle is a clockwise rotation; the
    // unrotated rectangle points up (north).
    let _ = writeln!(
        out,
        r##"<rect x="{:.1}" y="{:.1}" width="{w:.1}" height="{l:.1}" rx="2" fill="{fill}" stroke="#222" stroke-width="0.8" transform="rotate({heading_deg:.1} {x:.1} {y:.1})"/>"##,
        x - w / 2.0,
        y - l / 2.0,
    );
}

/// The SVG text for a scene of a task.
pub fn svg(title: &str, layout: &Layout, scene: &Scene, speed_limit: f64) -> String {
    let (w, h) = ((X_MAX - X_MIN) * PX_PER_M, (Y_MAX - Y_MIN) * PX_PER_M);
    let mut s = String::new();
    let _ = writeln!(s, r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w:.0}" height="{h:.0}" viewBox="0 0 {w:.0} {h:.0}" font-family="sans-serif">"#);
    let _ = writeln!(s, r##"<rect width="100%" height="100%" fill="#dfe8d8"/>"##);
    let lw = layout.lane_width * PX_PER_M;
    for lane in &layout.lanes {
        let _ = writeln!(s, r##"<polyline points="{}" fill="none" stroke="#777" stroke-width="{lw:.1}"/>"##, polyline(&lane.shape));
    }
    let approach = [Vec2::new(0.0, -30.0), Vec2::new(0.0, 0.0)];
    let _ = writeln!(s, r##"<polyline points="{}" fill="none" stroke="#777" stroke-width="{lw:.1}"/>"##, polyline(&approach));
    if layout.junction.len() > 2 {
        let _ = writeln!(s, r##"<polygon points="{}" fill="#777"/>"##, polyline(&layout.junction));
    }
    for lane in &layout.lanes {
        let _ = writeln!(s, r##"<polyline points="{}" fill="none" stroke="#eee" stroke-width="0.8" stroke-dasharray="6 6"/>"##, polyline(&lane.shape));
    }
    // Observation grid outline and cells.
    let cw = 2.0 * HALF_WIDTH / COLS as f64;
    let ch = (AHEAD + BEHIND) / ROWS as f64;
    for c in 0..=COLS {
        let x = -HALF_WIDTH + c as f64 * cw;
        let _ = writeln!(
            s,
            r##"<polyline points="{}" stroke="#3366aa" stroke-opacity="0.18" stroke-width="0.6"/>"##,
            polyline(&[Vec2::new(x, -BEHIND), Vec2::new(x, AHEAD)])
        );
    }
    for r in 0..=ROWS {
        let y = -BEHIND + r as f64 * ch;
        let _ = writeln!(
            s,
            r##"<polyline points="{}" stroke="#3366aa" stroke-opacity="0.18" stroke-width="0.6"/>"##,
            polyline(&[Vec2::new(-HALF_WIDTH, y), Vec2::new(HALF_WIDTH, y)])
        );
    }
    let path: Vec<Vec2> = (0..=120).map(|i| point_at(&layout.ego_path, i as f64 * 0.5)).collect();
    let _ = writeln!(s, r##"<polyline points="{}" fill="none" stroke="#1f6fd6" stroke-width="2.5" stroke-dasharray="8 5"/>"##, polyline(&path));
    for c in &layout.conflicts {
        let (x, y) = px(c.point);
        let _ = writeln!(s, r##"<circle cx="{x:.1}" cy="{y:.1}" r="5" fill="none" stroke="#d62728" stroke-width="2"/>"##);
    }
    for car in &scene.cars {
        let t = (car.speed / speed_limit).clamp(0.0, 1.0);
        let fill = format!("rgb({},{},{})", (230.0 * (1.0 - t) + 40.0 * t) as u8, (80.0 + 100.0 * t) as u8, (60.0 + 40.0 * t) as u8);
        car_rect(&mut s, car.pos, car.heading_deg, &fill);
    }
    car_rect(&mut s, Vec2::new(0.0, -CAR_LENGTH / 2.0), 0.0, "#1f6fd6");
    let _ = writeln!(s, r##"<text x="10" y="22" font-size="16" fill="#111">{title}</text>"##);
    let _ = writeln!(
        s,
        r##"<text x="10" y="42" font-size="12" fill="#333">ego (blue) at the stop line, its path dashed, conflict points circled; traffic red (slow) to green ({speed_limit} m/s); faint grid: the 18×26 observation</text>"##
    );
    s.push_str("</svg>\n");
    s
}
