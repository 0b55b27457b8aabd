//! Drawing one decision of a task as SVG, in the ego frame (the ego at the
//! origin facing up): roads, the conflict zone outlined, the ego and its
//! path, its conflict points, the traffic coloured by speed at its size, and
//! optionally recorded tracks as thin lines.
//!
//! - **The window fits the scene.** It is the extent of the ego, its
//!   approach and drawn path, the zone, the conflict points, and the parts of
//!   the lanes, tracks and cars within `REACH` of the ego, plus a margin, at
//!   one uniform scale (`PX_PER_M`), so a real map that is no SUMO cross is
//!   shown whole and undistorted. The observation grid is clipped to it.
//! - **The text is never covered.** The title, legend and scale bar sit in a header band
//!   above the drawing; the drawing is clipped to its own area below it.
use std::fmt::Write;
use std::ops::{Add, Sub};

use super::env::{Layout, Scene};
use super::geometry::{length, point_at, Vec2};
use super::observation::{Car, AHEAD, BEHIND, COLS, HALF_WIDTH, ROWS};
use super::vehicle::{CAR_LENGTH, CAR_WIDTH, EGO_HALF_WIDTH, EGO_LENGTH};

/// Pixels per metre, both ways.
const PX_PER_M: f64 = 5.0;
/// How far from the ego lanes, tracks and cars are drawn, m: the
/// observation's lateral reach, so whatever the ego can see is in the picture.
pub const REACH: f64 = HALF_WIDTH;
/// Space around the scene, m.
const MARGIN: f64 = 4.0;
/// The narrowest picture, px: room for the title and legend to wrap in.
const MIN_WIDTH_PX: f64 = 640.0;
/// How much of the ego's path is drawn, m.
const PATH_DRAWN: f64 = 60.0;
/// How much of the ego's approach behind the stop line is drawn, m.
const APPROACH: f64 = 20.0;
/// Thinned track lines keep points at least this far apart, m.
const TRACK_STEP: f64 = 0.5;
const TITLE_PX: f64 = 16.0;
const LEGEND_PX: f64 = 12.0;
/// Width of the scale bar, m.
const SCALE_BAR: f64 = 10.0;

/// The conflict zone's outline colour.
pub const ZONE_STROKE: &str = "#e07b00";
/// The recorded tracks' colour.
pub const TRACK_STROKE: &str = "#7b3fb3";

/// The colour of recorded tracks that the crossing lanes miss.
pub const MISSED_STROKE: &str = "#d62728";

/// Recorded tracks to draw over the scene: one line per track, ego frame,
/// and the words the legend uses for which part of the recording they are;
/// `missed` are the tracks of vehicles that enter the conflict zone off
/// every crossing lane (`xfer_core::sim::coverage`), drawn in red.
pub struct Tracks<'a> {
    pub lines: &'a [Vec<Vec2>],
    pub span: &'a str,
    pub missed: &'a [Vec<Vec2>],
}

/// An axis-aligned box in the ego frame, m.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Extent {
    pub x: [f64; 2],
    pub y: [f64; 2],
}

impl Extent {
    /// The smallest box holding every point (`None` without points).
    fn of(points: impl IntoIterator<Item = Vec2>) -> Option<Extent> {
        points.into_iter().fold(None, |e, p| {
            Some(match e {
                None => Extent {
                    x: [p.x, p.x],
                    y: [p.y, p.y],
                },
                Some(Extent { x, y }) => Extent {
                    x: [x[0].min(p.x), x[1].max(p.x)],
                    y: [y[0].min(p.y), y[1].max(p.y)],
                },
            })
        })
    }

    pub fn contains(&self, p: Vec2) -> bool {
        (self.x[0]..=self.x[1]).contains(&p.x) && (self.y[0]..=self.y[1]).contains(&p.y)
    }

    fn grown(self, m: f64) -> Extent {
        Extent {
            x: [self.x[0] - m, self.x[1] + m],
            y: [self.y[0] - m, self.y[1] + m],
        }
    }

    /// Widened evenly about its centre to at least `w` m.
    fn at_least_wide(self, w: f64) -> Extent {
        let extra = (w - (self.x[1] - self.x[0])).max(0.0) / 2.0;
        Extent {
            x: [self.x[0] - extra, self.x[1] + extra],
            ..self
        }
    }
}

/// The parts of `line` within `r` of the origin, cut where it crosses the circle.
pub fn clip_to_disc(line: &[Vec2], r: f64) -> Vec<Vec<Vec2>> {
    let mut parts: Vec<Vec<Vec2>> = Vec::new();
    let mut current: Vec<Vec2> = Vec::new();
    let within = |p: Vec2| p.norm() <= r;
    if let Some(&p) = line.first().filter(|p| within(**p)) {
        current.push(p);
    }
    for w in line.windows(2) {
        let (a, d) = (w[0], w[1].sub(w[0]));
        // |a + t d| = r: t² d·d + 2t a·d + a·a − r² = 0.
        let (qa, qb, qc) = (d.dot(d), 2.0 * a.dot(d), a.dot(a) - r * r);
        let disc = qb * qb - 4.0 * qa * qc;
        let mut cuts: Vec<f64> = Vec::new();
        if qa > 0.0 && disc > 0.0 {
            let root = disc.sqrt();
            cuts.extend(
                [(-qb - root) / (2.0 * qa), (-qb + root) / (2.0 * qa)]
                    .into_iter()
                    .filter(|t| *t > 0.0 && *t < 1.0),
            );
        }
        cuts.push(1.0);
        let mut from = 0.0;
        for t in cuts {
            let (p, mid) = (a.add(d.scale(t)), a.add(d.scale((from + t) / 2.0)));
            if within(mid) {
                if current.is_empty() {
                    current.push(a.add(d.scale(from)));
                }
                current.push(p);
            } else if !current.is_empty() {
                parts.push(std::mem::take(&mut current));
            }
            from = t;
        }
    }
    if current.len() > 1 {
        parts.push(current);
    }
    parts.retain(|p| p.len() > 1);
    parts
}

/// A car's rectangle: centre, heading (degrees clockwise from +y), length, width.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Body {
    centre: Vec2,
    heading_deg: f64,
    length: f64,
    width: f64,
}

impl Body {
    fn of(car: &Car) -> Body {
        let (length, width) = car.size.unwrap_or((CAR_LENGTH, CAR_WIDTH));
        Body {
            centre: car.pos,
            heading_deg: car.heading_deg,
            length,
            width,
        }
    }

    fn ego() -> Body {
        Body {
            centre: Vec2::new(0.0, -EGO_LENGTH / 2.0),
            heading_deg: 0.0,
            length: EGO_LENGTH,
            width: 2.0 * EGO_HALF_WIDTH,
        }
    }

    fn corners(&self) -> [Vec2; 4] {
        let u = Vec2::from_angle_deg(self.heading_deg);
        let (f, r) = (
            u.scale(self.length / 2.0),
            Vec2::new(u.y, -u.x).scale(self.width / 2.0),
        );
        let c = self.centre;
        [
            c.add(f).add(r),
            c.add(f).sub(r),
            c.sub(f).sub(r),
            c.sub(f).add(r),
        ]
    }
}

/// The ego's path as drawn: its first `PATH_DRAWN` m.
fn drawn_path(path: &[Vec2]) -> Vec<Vec2> {
    let end = length(path).min(PATH_DRAWN);
    (0..=120)
        .map(|i| point_at(path, end * i as f64 / 120.0))
        .collect()
}

/// The ego's approach as drawn: straight back from the stop line.
fn approach() -> [Vec2; 2] {
    [Vec2::new(0.0, -APPROACH), Vec2::new(0.0, 0.0)]
}

/// Where the picture's window lies in the ego frame: everything drawn that
/// matters, with `MARGIN` around it (see the module's note).
pub fn extent(layout: &Layout, scene: &Scene, tracks: Option<&Tracks>) -> Extent {
    let lanes = layout
        .lanes
        .iter()
        .flat_map(|l| clip_to_disc(&l.shape, REACH))
        .flatten();
    let tracks = tracks
        .into_iter()
        .flat_map(|t| t.lines.iter())
        .flat_map(|l| clip_to_disc(l, REACH))
        .flatten();
    let cars = scene
        .cars
        .iter()
        .filter(|c| c.pos.norm() <= REACH)
        .flat_map(|c| Body::of(c).corners());
    let points = approach()
        .into_iter()
        .chain(Body::ego().corners())
        .chain(drawn_path(&layout.ego_path))
        .chain(layout.junction.iter().copied())
        .chain(layout.conflicts.iter().map(|c| c.point))
        .chain(lanes)
        .chain(tracks)
        .chain(cars);
    Extent::of(points)
        .expect("the ego is always drawn")
        .grown(MARGIN)
        .at_least_wide(MIN_WIDTH_PX / PX_PER_M)
}

/// Greedy word wrap at `width` characters.
fn wrap(text: &str, width: usize) -> Vec<String> {
    let mut lines: Vec<String> = Vec::new();
    for word in text.split_whitespace() {
        match lines.last_mut() {
            Some(line) if line.chars().count() + 1 + word.chars().count() <= width => {
                line.push(' ');
                line.push_str(word);
            }
            _ => lines.push(word.to_owned()),
        }
    }
    lines
}

/// Text made safe inside an SVG element.
fn escape(text: &str) -> String {
    text.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// The picture's frame: the window in the ego frame, and the header band above it.
struct View {
    window: Extent,
    /// Height of the header band, px.
    header: f64,
    title: Vec<String>,
    legend: Vec<String>,
}

impl View {
    fn new(window: Extent, title: &str, legend: &str) -> View {
        let width = (window.x[1] - window.x[0]) * PX_PER_M;
        // About 0.55 em a character in a sans-serif face.
        let chars = |size: f64| ((width - 20.0) / (0.55 * size)).max(20.0) as usize;
        let (title, legend) = (wrap(title, chars(TITLE_PX)), wrap(legend, chars(LEGEND_PX)));
        // Title, legend, then the scale bar's row.
        let header = 12.0
            + title.len() as f64 * (TITLE_PX + 4.0)
            + (legend.len() + 1) as f64 * (LEGEND_PX + 4.0);
        View {
            window,
            header,
            title,
            legend,
        }
    }

    fn width(&self) -> f64 {
        (self.window.x[1] - self.window.x[0]) * PX_PER_M
    }

    fn height(&self) -> f64 {
        self.header + (self.window.y[1] - self.window.y[0]) * PX_PER_M
    }

    fn px(&self, p: Vec2) -> (f64, f64) {
        (
            (p.x - self.window.x[0]) * PX_PER_M,
            self.header + (self.window.y[1] - p.y) * PX_PER_M,
        )
    }

    fn points(&self, points: &[Vec2]) -> String {
        points
            .iter()
            .map(|p| {
                let (x, y) = self.px(*p);
                format!("{x:.1},{y:.1}")
            })
            .collect::<Vec<_>>()
            .join(" ")
    }

    fn body(&self, out: &mut String, body: Body, fill: &str) {
        let (x, y) = self.px(body.centre);
        let (l, w) = (body.length * PX_PER_M, body.width * PX_PER_M);
        // In SVG (y down) a clockwise angle is a clockwise rotation; the
        // unrotated rectangle points up (+y).
        let _ = writeln!(
            out,
            r##"<rect x="{:.1}" y="{:.1}" width="{w:.1}" height="{l:.1}" rx="2" fill="{fill}" stroke="#222" stroke-width="0.8" transform="rotate({:.1} {x:.1} {y:.1})"/>"##,
            x - w / 2.0,
            y - l / 2.0,
            body.heading_deg,
        );
    }
}

/// A line with points closer than `TRACK_STEP` to the last kept one dropped (its ends kept).
fn thinned(line: &[Vec2]) -> Vec<Vec2> {
    let mut out: Vec<Vec2> = Vec::new();
    for (i, p) in line.iter().enumerate() {
        if out
            .last()
            .is_none_or(|q| p.sub(*q).norm() >= TRACK_STEP || i + 1 == line.len())
        {
            out.push(*p);
        }
    }
    out
}

/// The SVG text for a scene of a task, with `tracks` drawn over it when given.
pub fn svg(
    title: &str,
    layout: &Layout,
    scene: &Scene,
    speed_limit: f64,
    tracks: Option<&Tracks>,
) -> String {
    let mut legend = format!(
        "ego (blue) at the stop line, its path dashed; conflict zone outlined orange; conflict points circled; traffic red (slow) to green ({speed_limit} m/s) at its size; \
         faint grid: the {ROWS}×{COLS} observation"
    );
    if let Some(t) = tracks {
        let _ = write!(
            legend,
            "; thin purple: {} recorded tracks, {}",
            t.lines.len(),
            t.span
        );
        if !t.missed.is_empty() {
            let _ = write!(
                legend,
                "; red: {} of them enter the conflict zone off every crossing lane",
                t.missed.len()
            );
        }
    }
    let view = View::new(extent(layout, scene, tracks), title, &legend);
    let (w, h) = (view.width(), view.height());
    let mut s = String::new();
    let _ = writeln!(
        s,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w:.0}" height="{h:.0}" viewBox="0 0 {w:.0} {h:.0}" font-family="sans-serif">"#
    );
    let _ = writeln!(
        s,
        r#"<defs><clipPath id="scene"><rect x="0" y="{:.1}" width="{w:.1}" height="{:.1}"/></clipPath></defs>"#,
        view.header,
        h - view.header
    );
    let _ = writeln!(s, r##"<rect width="100%" height="100%" fill="#dfe8d8"/>"##);
    s.push_str("<g clip-path=\"url(#scene)\">\n");
    let lw = layout.lane_width * PX_PER_M;
    let lanes: Vec<Vec<Vec2>> = layout
        .lanes
        .iter()
        .flat_map(|l| clip_to_disc(&l.shape, REACH))
        .collect();
    for lane in &lanes {
        let _ = writeln!(
            s,
            r##"<polyline points="{}" fill="none" stroke="#777" stroke-width="{lw:.1}"/>"##,
            view.points(lane)
        );
    }
    let _ = writeln!(
        s,
        r##"<polyline points="{}" fill="none" stroke="#777" stroke-width="{lw:.1}"/>"##,
        view.points(&approach())
    );
    if layout.junction.len() > 2 {
        let _ = writeln!(
            s,
            r##"<polygon points="{}" fill="#777"/>"##,
            view.points(&layout.junction)
        );
    }
    for lane in &lanes {
        let _ = writeln!(
            s,
            r##"<polyline points="{}" fill="none" stroke="#eee" stroke-width="0.8" stroke-dasharray="6 6"/>"##,
            view.points(lane)
        );
    }
    if layout.junction.len() > 2 {
        let _ = writeln!(
            s,
            r##"<polygon class="conflict-zone" points="{}" fill="none" stroke="{ZONE_STROKE}" stroke-width="2.5" stroke-linejoin="round"/>"##,
            view.points(&layout.junction)
        );
    }
    // Observation grid outline and cells.
    let cw = 2.0 * HALF_WIDTH / COLS as f64;
    let ch = (AHEAD + BEHIND) / ROWS as f64;
    for c in 0..=COLS {
        let x = -HALF_WIDTH + c as f64 * cw;
        let _ = writeln!(
            s,
            r##"<polyline points="{}" stroke="#3366aa" stroke-opacity="0.18" stroke-width="0.6"/>"##,
            view.points(&[Vec2::new(x, -BEHIND), Vec2::new(x, AHEAD)])
        );
    }
    for r in 0..=ROWS {
        let y = -BEHIND + r as f64 * ch;
        let _ = writeln!(
            s,
            r##"<polyline points="{}" stroke="#3366aa" stroke-opacity="0.18" stroke-width="0.6"/>"##,
            view.points(&[Vec2::new(-HALF_WIDTH, y), Vec2::new(HALF_WIDTH, y)])
        );
    }
    if let Some(t) = tracks {
        for part in t.lines.iter().flat_map(|l| clip_to_disc(l, REACH)) {
            let _ = writeln!(
                s,
                r##"<polyline class="track" points="{}" fill="none" stroke="{TRACK_STROKE}" stroke-opacity="0.6" stroke-width="1"/>"##,
                view.points(&thinned(&part))
            );
        }
        for part in t.missed.iter().flat_map(|l| clip_to_disc(l, REACH)) {
            let _ = writeln!(
                s,
                r##"<polyline class="missed-track" points="{}" fill="none" stroke="{MISSED_STROKE}" stroke-opacity="0.9" stroke-width="2"/>"##,
                view.points(&thinned(&part))
            );
        }
    }
    let _ = writeln!(
        s,
        r##"<polyline points="{}" fill="none" stroke="#1f6fd6" stroke-width="2.5" stroke-dasharray="8 5"/>"##,
        view.points(&drawn_path(&layout.ego_path))
    );
    for c in &layout.conflicts {
        let (x, y) = view.px(c.point);
        let _ = writeln!(
            s,
            r##"<circle cx="{x:.1}" cy="{y:.1}" r="5" fill="none" stroke="#d62728" stroke-width="2"/>"##
        );
    }
    for car in &scene.cars {
        let t = (car.speed / speed_limit).clamp(0.0, 1.0);
        let fill = format!(
            "rgb({},{},{})",
            (230.0 * (1.0 - t) + 40.0 * t) as u8,
            (80.0 + 100.0 * t) as u8,
            (60.0 + 40.0 * t) as u8
        );
        view.body(&mut s, Body::of(car), &fill);
    }
    view.body(&mut s, Body::ego(), "#1f6fd6");
    s.push_str("</g>\n");
    // The header band, on top of everything: opaque, above the clipped drawing.
    let _ = writeln!(
        s,
        r##"<rect class="header" x="0" y="0" width="{w:.1}" height="{:.1}" fill="#f7f7f2"/>"##,
        view.header
    );
    let mut y = 6.0;
    for line in &view.title {
        y += TITLE_PX + 4.0;
        let _ = writeln!(
            s,
            r##"<text x="10" y="{y:.1}" font-size="{TITLE_PX}" fill="#111">{}</text>"##,
            escape(line)
        );
    }
    for line in &view.legend {
        y += LEGEND_PX + 4.0;
        let _ = writeln!(
            s,
            r##"<text x="10" y="{y:.1}" font-size="{LEGEND_PX}" fill="#333">{}</text>"##,
            escape(line)
        );
    }
    y += LEGEND_PX + 4.0;
    let bar = SCALE_BAR * PX_PER_M;
    let _ = writeln!(
        s,
        r##"<path class="scale" d="M10,{:.1} h{bar:.1}" stroke="#111" stroke-width="2"/>"##,
        y - 4.0
    );
    let _ = writeln!(
        s,
        r##"<text x="{:.1}" y="{y:.1}" font-size="{LEGEND_PX}" fill="#333">{SCALE_BAR} m</text>"##,
        16.0 + bar
    );
    s.push_str("</svg>\n");
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::LaneShape;

    fn car(x: f64, y: f64, heading_deg: f64, size: Option<(f64, f64)>) -> Car {
        Car {
            id: String::new(),
            pos: Vec2::new(x, y),
            speed: 5.0,
            heading_deg,
            size,
        }
    }

    /// A skewed junction nothing like the SUMO cross: the ego turns right
    /// onto a road running north-east, crossing one lane at 60°.
    fn layout() -> Layout {
        Layout {
            ego_path: vec![
                Vec2::new(0.0, 0.0),
                Vec2::new(0.0, 12.0),
                Vec2::new(40.0, 70.0),
            ],
            lanes: vec![LaneShape {
                id: "a".into(),
                shape: vec![Vec2::new(-300.0, -150.0), Vec2::new(300.0, 200.0)],
            }],
            conflicts: Vec::new(),
            lane_width: 3.2,
            junction: vec![
                Vec2::new(-6.0, 2.0),
                Vec2::new(8.0, 2.0),
                Vec2::new(10.0, 16.0),
                Vec2::new(-4.0, 18.0),
            ],
        }
    }

    #[test]
    fn the_window_holds_the_path_the_zone_and_the_lanes_near_the_ego_at_one_scale() {
        let layout = layout();
        let scene = Scene {
            cars: vec![
                car(-30.0, -10.0, 60.0, Some((4.2, 1.7))),
                car(500.0, 0.0, 0.0, None),
            ],
            step: 0,
        };
        let e = extent(&layout, &scene, None);
        for p in drawn_path(&layout.ego_path)
            .into_iter()
            .chain(layout.junction.iter().copied())
            .chain(Body::of(&scene.cars[0]).corners())
        {
            assert!(e.contains(p), "{p:?} outside {e:?}");
        }
        // The lane is cut at REACH; the car far away does not widen the window.
        let lane = clip_to_disc(&layout.lanes[0].shape, REACH);
        assert_eq!(lane.len(), 1);
        assert!(lane[0]
            .iter()
            .all(|p| p.norm() <= REACH + 1e-9 && e.contains(*p)));
        assert!(
            (lane[0][0].norm() - REACH).abs() < 1e-9 && (lane[0][1].norm() - REACH).abs() < 1e-9
        );
        assert!(e.x[1] < REACH + MARGIN + 1e-9 && e.y[1] < REACH + MARGIN + 1e-9);
        // The picture keeps the window's aspect: one scale both ways.
        let text = svg("t", &layout, &scene, 20.0, None);
        let view = View::new(e, "t", "legend");
        let (w, h) = (view.width(), view.height() - view.header);
        assert!((w / h - (e.x[1] - e.x[0]) / (e.y[1] - e.y[0])).abs() < 1e-9);
        assert!(
            text.contains(&format!(r#"viewBox="0 0 {w:.0} "#)),
            "{}",
            &text[..200]
        );
    }

    #[test]
    fn clipping_to_the_disc_splits_a_line_that_leaves_and_comes_back() {
        let line = [
            Vec2::new(-5.0, 0.0),
            Vec2::new(20.0, 0.0),
            Vec2::new(20.0, 5.0),
            Vec2::new(-5.0, 5.0),
        ];
        let parts = clip_to_disc(&line, 10.0);
        assert_eq!(parts.len(), 2, "{parts:?}");
        assert_eq!(parts[0][0], line[0]);
        assert!((parts[0][1].x - 10.0).abs() < 1e-9);
        assert!((parts[1][0].norm() - 10.0).abs() < 1e-9 && parts[1][1] == line[3]);
        assert!(clip_to_disc(&[Vec2::new(50.0, 0.0), Vec2::new(50.0, 10.0)], 10.0).is_empty());
    }

    #[test]
    fn the_header_band_is_clear_of_every_car_and_the_drawing_is_clipped_below_it() {
        let layout = layout();
        // Cars at the top edge of the scene, one crossing it at an angle.
        let e0 = extent(&layout, &Scene::default(), None);
        let cars: Vec<Car> = (0..8)
            .map(|i| {
                car(
                    -40.0 + 12.0 * i as f64,
                    e0.y[1] - MARGIN,
                    45.0 * i as f64,
                    Some((12.0, 2.5)),
                )
            })
            .collect();
        let scene = Scene { cars, step: 0 };
        let title = "a long title that has to wrap ".repeat(8);
        let view = View::new(extent(&layout, &scene, None), &title, "legend");
        assert!(
            view.title.len() > 1,
            "the title wraps instead of running off"
        );
        for c in &scene.cars {
            for p in Body::of(c).corners() {
                assert!(
                    view.px(p).1 >= view.header,
                    "a corner of the car at {:?} is under the header",
                    c.pos
                );
            }
        }
        let text = svg(&title, &layout, &scene, 20.0, None);
        let header = text.find(r#"<rect class="header""#).unwrap();
        assert!(
            text.find(r#"<g clip-path="url(#scene)">"#).unwrap() < header
                && text.find("</g>").unwrap() < header,
            "the header is drawn last"
        );
        assert!(text[header..].find("<text").is_some() && !text[header..].contains("<polyline"));
    }

    #[test]
    fn the_zone_is_outlined_and_the_tracks_drawn_when_given() {
        let layout = layout();
        let lines = vec![
            vec![
                Vec2::new(-50.0, 10.0),
                Vec2::new(-49.9, 10.0),
                Vec2::new(50.0, 10.0),
            ],
            vec![Vec2::new(0.0, 30.0), Vec2::new(200.0, 30.0)],
        ];
        let tracks = Tracks {
            lines: &lines,
            span: "over the episode",
            missed: &lines[..1],
        };
        let text = svg("t & <u>", &layout, &Scene::default(), 20.0, Some(&tracks));
        assert_eq!(text.matches(r#"class="conflict-zone""#).count(), 1);
        assert!(
            text.contains(&format!(r#"stroke="{ZONE_STROKE}""#))
                && text.contains("conflict zone outlined orange")
        );
        assert_eq!(text.matches(r#"class="track""#).count(), 2);
        assert_eq!(text.matches(r#"class="missed-track""#).count(), 1);
        assert!(text.contains("red: 1 of them"), "{text}");
        assert!(
            text.contains("2 recorded tracks, over the episode")
                && text.contains("t &amp; &lt;u&gt;")
        );
        // The second track is cut at REACH; the first thinned to its ends.
        let first = text
            .lines()
            .find(|l| l.contains(r#"class="track""#))
            .unwrap();
        assert_eq!(
            first.split(' ').filter(|w| w.contains(',')).count(),
            2,
            "{first}"
        );
        assert!(!svg("t", &layout, &Scene::default(), 20.0, None).contains(r#"class="track""#));
    }
}
