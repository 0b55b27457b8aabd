//! Recorded intersections on disk: a per-track CSV in the format of the
//! INTERACTION dataset and, next to it, the small YAML that describes the
//! intersection. Both are read and checked whole — any problem is reported
//! with its file and line, and nothing of a bad recording is kept — and
//! written atomically (temporary files, then rename) by `xfer record`.
//!
//! **Tracks** (`tracks.csv`): one row per road user per frame, with the header
//! `track_id,frame_id,timestamp_ms,agent_type,x,y,vx,vy,psi_rad,length,width`
//! (columns in any order, extra columns ignored). Map frame in metres, `psi_rad`
//! counter-clockwise from +x, velocities in m/s. Within a track, timestamps
//! must increase; a track may skip frames (a dropout). A file without the
//! three columns `psi_rad,length,width` is one of INTERACTION's
//! `pedestrian_tracks_*.csv`: each of its tracks is a pedestrian or cyclist,
//! a `PERSON_SIZE_M` square heading along its velocity (its last heading while
//! it stands). Track ids are text (INTERACTION's pedestrians are `P1`, `P2`, …)
//! and must be distinct across a recording's files.
//!
//! **Intersection** (`name.yaml`), map frame too:
//! ```yaml
//! tracks: train.csv                      # relative to this file; or a list: [vehicles.csv, pedestrians.csv]
//! synthetic: false                       # true for recordings made by `xfer record`
//! source: "lidar, Mountain View, 2017"   # free text, shown in reports
//! stop_line: { x: 0.0, y: -8.0, psi_rad: 1.5708 }  # the ego's front bumper waiting, and its heading
//! ego_path: [[0, -8], [0, 0], [-4, 6], [-20, 8]]     # from the stop line on, ≥ 2 points, on past the zone
//! conflict_zone: [[-10, -6], [10, -6], [10, 10], [-10, 10]]  # polygon the ego must clear
//! bounds: { x: [-150, 150], y: [-150, 150] }   # every track must lie inside
//! turn_speed: 8.0                        # optional: the ego's speed cap inside the zone, m/s
//! lanes: [[[-100, 1.6], [100, 1.6]]]     # optional: traffic lane centre lines (TTC baseline, pictures)
//! labels: [[1200, 3400], [5000, 5600]]   # optional: human "safe to go" intervals, timestamp_ms
//! window: [0, 150000]                     # optional: replay only this part, timestamp_ms (train/test splits)
//! mask: [[[-1.6, -60], [1.6, -60], [1.6, -8.5], [-1.6, -8.5]]]  # optional: polygons; a track ever inside one is left out
//! ```
//!
//! **Masks.** The replay is not reactive, so a recorded car queued on the
//! ego's own approach would drive into the waiting ego (or the ego would go
//! through the car ahead of it). Such cars are masked: every track with a
//! sample inside a `mask` polygon is left out of the replay, all of it.
//! `xfer import` writes the ego's own lane, from the stop line back, as the
//! mask.
//!
//! **Limits.** Before anything is sized by a value of the files, every
//! extent is checked against the `MAX_*` constants below (coordinates, path
//! length, points per shape, timestamps, duration, rows, tracks, speeds and
//! car sizes), and each file is read only if it is a regular file of at most
//! `input::file::RECORDING` bytes. A file over a limit is refused with the line
//! of the first value past it.
use std::collections::HashMap;
use std::fmt;
use std::io::Write;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use super::geometry::{inside, length, point_at, sumo_angle_from_yaw, Vec2};
use super::params::SimParams;
use crate::input::file::{self, FileError};
use crate::input::spans::Spans;

/// The columns every tracks file must have.
pub const COLUMNS: [&str; 11] = [
    "track_id",
    "frame_id",
    "timestamp_ms",
    "agent_type",
    "x",
    "y",
    "vx",
    "vy",
    "psi_rad",
    "length",
    "width",
];
/// The columns a file of pedestrians and cyclists may leave out (INTERACTION's
/// `pedestrian_tracks_*.csv` has none of them).
const BODY_COLUMNS: [&str; 3] = ["psi_rad", "length", "width"];
/// A pedestrian or cyclist without a stated size: a square of this side, m.
pub const PERSON_SIZE_M: f64 = 1.0;
/// Below this speed a pedestrian's heading is kept from its last sample, m/s.
const STANDING_MS: f64 = 0.2;
/// Most tracks files one intersection file may name.
pub const MAX_TRACK_FILES: usize = 16;
/// Longest track id, bytes.
pub const MAX_ID_BYTES: usize = 64;

/// At most this many problems are listed for one file.
const MAX_PROBLEMS: usize = 12;

/// Largest coordinate magnitude anywhere in a recording (map bounds, stop
/// line, shapes, tracks), m: 100 km, far beyond any intersection's map.
pub const MAX_COORDINATE_M: f64 = 100_000.0;
/// Longest ego path, m. An intersection crossing is tens of metres.
pub const MAX_EGO_PATH_M: f64 = 1_000.0;
/// Most points in one shape: the ego path, the conflict zone, each lane.
pub const MAX_SHAPE_POINTS: usize = 1_000;
/// Most lanes an intersection file may list.
pub const MAX_LANES: usize = 64;
/// Latest timestamp, ms: about the year 2286 in Unix milliseconds, so that
/// epoch-based timestamps are accepted and seconds stay exact in an f64.
pub const MAX_TIMESTAMP_MS: u64 = 10_000_000_000_000;
/// Longest recording, first to last timestamp over all tracks, s: one day.
pub const MAX_DURATION_S: u64 = 86_400;
/// Most rows (car-frames) in a tracks file.
pub const MAX_ROWS: usize = 2_000_000;
/// Most distinct tracks (cars) in a tracks file.
pub const MAX_TRACKS: usize = 100_000;
/// Most columns in a tracks file's header.
pub const MAX_COLUMNS: usize = 256;
/// Largest speed component `vx`, `vy` and `turn_speed`, m/s (360 km/h).
pub const MAX_SPEED_MS: f64 = 100.0;
/// Largest car `length` and `width`, m.
pub const MAX_CAR_SIZE_M: f64 = 50.0;

/// A pose in the map frame.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Pose {
    pub x: f64,
    pub y: f64,
    pub psi_rad: f64,
}

/// Map bounds: `[min, max]` per axis.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Bounds {
    pub x: [f64; 2],
    pub y: [f64; 2],
}

impl Bounds {
    /// Whether (x, y) lies inside, edges included.
    pub fn contains(&self, x: f64, y: f64) -> bool {
        self.x[0] <= x && x <= self.x[1] && self.y[0] <= y && y <= self.y[1]
    }
}

/// The intersection file, as written.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IntersectionFile {
    /// The tracks files, relative to this file: one, or a list (vehicles
    /// and pedestrians of one scene).
    #[serde(deserialize_with = "one_or_many")]
    pub tracks: Vec<PathBuf>,
    #[serde(default)]
    pub synthetic: bool,
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub source: String,
    pub stop_line: Pose,
    pub ego_path: Vec<[f64; 2]>,
    pub conflict_zone: Vec<[f64; 2]>,
    pub bounds: Bounds,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub turn_speed: Option<f64>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub lanes: Vec<Vec<[f64; 2]>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub labels: Option<Vec<[u64; 2]>>,
    /// The part of the tracks to replay, [start, end] timestamp_ms: a
    /// train/test split of one tracks file without cutting it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub window: Option<[u64; 2]>,
    /// Polygons of the ego's own approach: a track ever inside one is left
    /// out of the replay (see "Masks" above).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub mask: Vec<Vec<[f64; 2]>>,
}

/// `tracks: a.csv` or `tracks: [a.csv, b.csv]`.
fn one_or_many<'de, D: serde::Deserializer<'de>>(d: D) -> Result<Vec<PathBuf>, D::Error> {
    #[derive(Deserialize)]
    #[serde(untagged)]
    enum OneOrMany {
        One(PathBuf),
        Many(Vec<PathBuf>),
    }
    match OneOrMany::deserialize(d)? {
        OneOrMany::One(p) => Ok(vec![p]),
        OneOrMany::Many(v) => Ok(v),
    }
}

/// One row of a tracks file.
#[derive(Clone, Debug, PartialEq)]
pub struct Row {
    pub track_id: String,
    pub frame_id: u64,
    pub timestamp_ms: u64,
    pub agent_type: String,
    pub x: f64,
    pub y: f64,
    pub vx: f64,
    pub vy: f64,
    pub psi_rad: f64,
    pub length: f64,
    pub width: f64,
}

/// A car's state at one timestamp, map frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sample {
    /// Seconds.
    pub t: f64,
    pub pos: Vec2,
    /// m/s.
    pub speed: f64,
    /// SUMO convention: degrees clockwise from north.
    pub heading_deg: f64,
}

/// One tracked car.
#[derive(Clone, Debug, PartialEq)]
pub struct Track {
    pub id: String,
    pub agent_type: String,
    pub length: f64,
    pub width: f64,
    /// In time order.
    pub samples: Vec<Sample>,
}

/// A recording, loaded and checked.
#[derive(Clone, Debug, PartialEq)]
pub struct Recording {
    /// The intersection file's stem, e.g. `train`.
    pub name: String,
    /// The intersection file.
    pub file: PathBuf,
    /// SHA-256 of the intersection file and the tracks file together.
    pub sha256: String,
    pub info: IntersectionFile,
    pub tracks: Vec<Track>,
    /// Tracks left out by the intersection file's `mask`, by id.
    pub masked: Vec<String>,
    /// Median time between a track's consecutive samples, s.
    pub frame_interval: f64,
    /// First and last timestamp, s.
    pub start: f64,
    pub end: f64,
}

/// One problem in a recording's files.
#[derive(Clone, Debug, PartialEq)]
pub struct Problem {
    pub file: PathBuf,
    pub line: usize,
    pub col: Option<usize>,
    pub message: String,
}

impl fmt::Display for Problem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.col {
            Some(c) => write!(
                f,
                "{}:{}:{}: {}",
                self.file.display(),
                self.line,
                c,
                self.message
            ),
            None => write!(f, "{}:{}: {}", self.file.display(), self.line, self.message),
        }
    }
}

/// Why a recording cannot be replayed under the parameters asked for.
#[derive(Debug, thiserror::Error)]
pub enum TooShort {
    #[error("the recording {file} spans {span:.1} s, shorter than one episode ({needed:.1} s = max_steps × step_length)\n  (hint: use a longer recording, or lower `max_steps`)")]
    Time {
        file: PathBuf,
        span: f64,
        needed: f64,
    },
    #[error("in the recording {file}, the ego path ends {after:.1} m after the conflict zone, so the ego can never clear it: it needs {needed:.1} m (its length {len} m plus clear_margin {margin} m)\n  (hint: extend ego_path past the zone, or lower `clear_margin`)", len = super::EGO_LENGTH)]
    Path {
        file: PathBuf,
        after: f64,
        needed: f64,
        margin: f64,
    },
}

/// Why a recording cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum RecordingError {
    #[error(
        "cannot read {path}: {source}\n  (hint: a recording is an intersection YAML file next to its tracks CSV; see the README, \"Your own recordings\")"
    )]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("invalid recording {file}: {} problem{}{}\n  (hint: {hint})", .problems.len(), if .problems.len() == 1 { "" } else { "s" }, list(.problems))]
    Invalid {
        file: PathBuf,
        problems: Vec<Problem>,
        hint: &'static str,
    },
    #[error("the recording {file} changed since it was planned (sha256 {found}, expected {expected})\n  (hint: rerun `xfer run` so that the plan picks up the new recording)")]
    Changed {
        file: PathBuf,
        found: String,
        expected: String,
    },
    #[error("cannot write {path}: {source}")]
    Write {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error(transparent)]
    File(FileError),
}

fn list(problems: &[Problem]) -> String {
    problems.iter().map(|p| format!("\n  {p}")).collect()
}

const CSV_HINT: &str = "tracks files follow the INTERACTION dataset: a header line `track_id,frame_id,timestamp_ms,agent_type,x,y,vx,vy,psi_rad,length,width`, then one row per car per frame";
const YAML_HINT: &str = "the intersection file's format is in the README, \"Your own recordings\"";

/// Reads one of a recording's files: a regular file under `input::file::RECORDING`, in UTF-8.
fn read(path: &Path) -> Result<String, RecordingError> {
    file::read_text(path, file::RECORDING).map_err(|e| match e {
        FileError::Io { source, .. } => RecordingError::Read {
            path: path.to_owned(),
            source,
        },
        FileError::NotUtf8 {
            line, col, byte, ..
        } => RecordingError::Invalid {
            file: path.to_owned(),
            problems: vec![Problem {
                file: path.to_owned(),
                line,
                col: Some(col),
                message: format!("not valid UTF-8: byte 0x{byte:02x} at byte column {col}"),
            }],
            hint: "save the file as UTF-8",
        },
        other => RecordingError::File(other),
    })
}

fn pts(v: &[[f64; 2]]) -> Vec<Vec2> {
    v.iter().map(|p| Vec2::new(p[0], p[1])).collect()
}

impl IntersectionFile {
    /// The ego's path, map frame.
    pub fn ego_path(&self) -> Vec<Vec2> {
        pts(&self.ego_path)
    }
    /// The conflict zone, map frame.
    pub fn conflict_zone(&self) -> Vec<Vec2> {
        pts(&self.conflict_zone)
    }
    /// Lane centre lines, map frame.
    pub fn lanes(&self) -> Vec<Vec<Vec2>> {
        self.lanes.iter().map(|l| pts(l)).collect()
    }
    fn contains(&self, x: f64, y: f64) -> bool {
        self.bounds.contains(x, y)
    }
    /// The mask polygons, map frame.
    pub fn mask(&self) -> Vec<Vec<Vec2>> {
        self.mask.iter().map(|m| pts(m)).collect()
    }

    /// How far the ego path runs on after its last point in the conflict
    /// zone, m (sampled every 0.1 m); `None` when it never enters the zone.
    pub fn room_after_zone(&self) -> Option<f64> {
        let (path, zone) = (self.ego_path(), self.conflict_zone());
        let total = length(&path);
        let last_in = (0..=(total * 10.0) as usize)
            .rev()
            .map(|i| i as f64 / 10.0)
            .find(|s| inside(&zone, point_at(&path, *s)))?;
        Some(total - last_in)
    }

    /// Checks the geometry; problems carry the YAML locations.
    pub(crate) fn check(&self, file: &Path, text: &str) -> Vec<Problem> {
        let spans = Spans::index(text);
        let mut out = Vec::new();
        let bad = |out: &mut Vec<Problem>, path: &str, message: String| {
            let at = spans.value(path);
            out.push(Problem {
                file: file.to_owned(),
                line: at.line,
                col: Some(at.col),
                message,
            });
        };
        let near = |x: f64| x.is_finite() && x.abs() <= MAX_COORDINATE_M;
        // The first point of a shape that is not finite or lies too far out.
        let far = |v: &[[f64; 2]]| v.iter().position(|p| !(near(p[0]) && near(p[1])));
        let shape = |out: &mut Vec<Problem>,
                     path: &str,
                     what: &str,
                     v: &[[f64; 2]],
                     min: usize|
         -> bool {
            if v.len() < min || v.len() > MAX_SHAPE_POINTS {
                bad(
                    out,
                    path,
                    format!(
                        "{what} needs {min} to {MAX_SHAPE_POINTS} [x, y] points, found {}",
                        v.len()
                    ),
                );
                false
            } else if let Some(i) = far(v) {
                bad(out, &format!("{path}.{i}"), format!("{what} point {i} {:?} is not a finite coordinate within ±{MAX_COORDINATE_M} m", v[i]));
                false
            } else {
                true
            }
        };
        let p = self.stop_line;
        if !(near(p.x) && near(p.y) && p.psi_rad.is_finite() && p.psi_rad.abs() <= 100.0) {
            bad(&mut out, "stop_line", format!("`stop_line` must have finite x and y within ±{MAX_COORDINATE_M} m and psi_rad in radians"));
        }
        if shape(&mut out, "ego_path", "`ego_path`", &self.ego_path, 2) {
            let total = length(&self.ego_path());
            if total.is_nan() || total > MAX_EGO_PATH_M {
                bad(
                    &mut out,
                    "ego_path",
                    format!("`ego_path` is {total:.0} m long, over the limit of {MAX_EGO_PATH_M} m (the path from the stop line across the intersection)"),
                );
            }
        }
        shape(
            &mut out,
            "conflict_zone",
            "`conflict_zone`",
            &self.conflict_zone,
            3,
        );
        let b = &self.bounds;
        if !(b.x[0] < b.x[1] && b.y[0] < b.y[1] && [b.x, b.y].iter().flatten().all(|v| near(*v))) {
            bad(
                &mut out,
                "bounds",
                format!("`bounds` must be [min, max] with min < max on each axis, within ±{MAX_COORDINATE_M} m, found x {:?}, y {:?}", b.x, b.y),
            );
        }
        if let Some(v) = self.turn_speed {
            if !(v.is_finite() && v > 0.0 && v <= MAX_SPEED_MS) {
                bad(&mut out, "turn_speed", format!("`turn_speed` must be a positive speed of at most {MAX_SPEED_MS} m/s, found {v}"));
            }
        }
        if self.lanes.len() > MAX_LANES {
            bad(
                &mut out,
                &format!("lanes.{MAX_LANES}"),
                format!("{} lanes, over the limit of {MAX_LANES}", self.lanes.len()),
            );
        }
        for (i, l) in self.lanes.iter().enumerate().take(MAX_LANES) {
            shape(&mut out, &format!("lanes.{i}"), &format!("lane {i}"), l, 2);
        }
        if let Some(labels) = &self.labels {
            for (i, [a, z]) in labels.iter().enumerate() {
                if *z > MAX_TIMESTAMP_MS {
                    bad(
                        &mut out,
                        &format!("labels.{i}"),
                        format!("label interval {i} ends at {z} ms, after the latest timestamp allowed, {MAX_TIMESTAMP_MS} ms"),
                    );
                } else if a >= z {
                    bad(
                        &mut out,
                        &format!("labels.{i}"),
                        format!(
                            "label interval {i} is [{a}, {z}]: its start must come before its end"
                        ),
                    );
                } else if i > 0 && labels[i - 1][1] > *a {
                    bad(
                        &mut out,
                        &format!("labels.{i}"),
                        format!("label interval {i} starts at {a}, before interval {} ends: list them in time order, without overlaps", i - 1),
                    );
                }
            }
        }
        if self.tracks.is_empty() || self.tracks.len() > MAX_TRACK_FILES {
            bad(
                &mut out,
                "tracks",
                format!(
                    "`tracks` names 1 to {MAX_TRACK_FILES} files, found {}",
                    self.tracks.len()
                ),
            );
        }
        if self.mask.len() > MAX_LANES {
            bad(
                &mut out,
                &format!("mask.{MAX_LANES}"),
                format!(
                    "{} mask polygons, over the limit of {MAX_LANES}",
                    self.mask.len()
                ),
            );
        }
        for (i, m) in self.mask.iter().enumerate().take(MAX_LANES) {
            shape(
                &mut out,
                &format!("mask.{i}"),
                &format!("mask polygon {i}"),
                m,
                3,
            );
        }
        if let Some([a, z]) = self.window {
            if a >= z {
                bad(
                    &mut out,
                    "window",
                    format!("window is [{a}, {z}] ms: its start must come before its end"),
                );
            }
        }
        if out.is_empty() {
            match self.room_after_zone() {
                None => bad(
                    &mut out,
                    "conflict_zone",
                    "the ego path never enters the conflict zone".into(),
                ),
                Some(after) => {
                    // The ego must be able to clear the zone: its rear `clear_margin` past the zone's last point on the path.
                    let margin = SimParams::default().clear_margin;
                    let needed = super::EGO_LENGTH + margin;
                    if after < needed {
                        bad(
                            &mut out,
                            "ego_path",
                            format!(
                                "the ego path ends {after:.1} m after the conflict zone, so the ego can never clear it: it needs {needed:.1} m (its length {} m plus clear_margin {margin} m); extend ego_path past the zone",
                                super::EGO_LENGTH
                            ),
                        );
                    }
                }
            }
            for (name, points) in [
                ("ego_path", &self.ego_path),
                ("conflict_zone", &self.conflict_zone),
            ] {
                if let Some(i) = points.iter().position(|q| !self.contains(q[0], q[1])) {
                    bad(
                        &mut out,
                        &format!("{name}.{i}"),
                        format!(
                            "{name} point {i} {:?} lies outside the map bounds",
                            points[i]
                        ),
                    );
                }
            }
        }
        out
    }
}

fn points_yaml(v: &[[f64; 2]]) -> String {
    let items: Vec<String> = v.iter().map(|[x, y]| format!("[{x}, {y}]")).collect();
    format!("[{}]", items.join(", "))
}

impl IntersectionFile {
    /// The file as YAML, points written inline.
    pub fn to_yaml(&self) -> String {
        let files: Vec<String> = self
            .tracks
            .iter()
            .map(|p| p.display().to_string())
            .collect();
        let files = if files.len() == 1 {
            files[0].clone()
        } else {
            format!("[{}]", files.join(", "))
        };
        let mut s = format!("tracks: {files}\nsynthetic: {}\n", self.synthetic);
        if !self.source.is_empty() {
            s.push_str(&format!(
                "source: {}",
                serde_yaml::to_string(&self.source).expect("string serialises")
            ));
        }
        let p = self.stop_line;
        s.push_str(&format!(
            "stop_line: {{ x: {}, y: {}, psi_rad: {} }}\n",
            p.x, p.y, p.psi_rad
        ));
        s.push_str(&format!("ego_path: {}\n", points_yaml(&self.ego_path)));
        s.push_str(&format!(
            "conflict_zone: {}\n",
            points_yaml(&self.conflict_zone)
        ));
        s.push_str(&format!(
            "bounds: {{ x: [{}, {}], y: [{}, {}] }}\n",
            self.bounds.x[0], self.bounds.x[1], self.bounds.y[0], self.bounds.y[1]
        ));
        if let Some(v) = self.turn_speed {
            s.push_str(&format!("turn_speed: {v}\n"));
        }
        if !self.lanes.is_empty() {
            s.push_str("lanes:\n");
            for l in &self.lanes {
                s.push_str(&format!("  - {}\n", points_yaml(l)));
            }
        }
        if let Some(labels) = &self.labels {
            let items: Vec<String> = labels.iter().map(|[a, z]| format!("[{a}, {z}]")).collect();
            s.push_str(&format!("labels: [{}]\n", items.join(", ")));
        }
        if let Some([a, z]) = self.window {
            s.push_str(&format!("window: [{a}, {z}]\n"));
        }
        if !self.mask.is_empty() {
            s.push_str("mask:\n");
            for m in &self.mask {
                s.push_str(&format!("  - {}\n", points_yaml(m)));
            }
        }
        s
    }
}

/// A tracks file's header: where each of `COLUMNS` is, and whether it is a
/// file of people (pedestrians and cyclists: no body columns).
struct Header {
    /// How many fields a row must have.
    width: usize,
    /// The field of each of `COLUMNS`; a person file's body columns point at
    /// field 0 and are not read.
    col: Vec<usize>,
    people: bool,
}

impl Header {
    fn read(fields: &csv::StringRecord) -> Result<Header, String> {
        let columns = fields.len();
        if columns > MAX_COLUMNS {
            return Err(format!(
                "the header has {columns} columns, over the limit of {MAX_COLUMNS}"
            ));
        }
        let names: Vec<&str> = fields.iter().collect();
        let mut missing: Vec<&str> = COLUMNS
            .iter()
            .copied()
            .filter(|c| !names.contains(c))
            .collect();
        // Exactly the three body columns missing: a file of pedestrians and cyclists.
        let people = missing == BODY_COLUMNS;
        if people {
            missing.clear();
        }
        if !missing.is_empty() {
            return Err(format!(
                "missing column{} `{}` in the header `{}`",
                if missing.len() == 1 { "" } else { "s" },
                missing.join("`, `"),
                names.join(",")
            ));
        }
        let col = COLUMNS
            .iter()
            .map(|c| names.iter().position(|n| n == c).unwrap_or(0))
            .collect();
        Ok(Header {
            width: names.len(),
            col,
            people,
        })
    }

    /// One row, checked on its own: its fields, the sizes and speeds a car
    /// can have, its time. A person's heading is along its velocity, or
    /// `last_heading` of its track while it stands.
    fn row(
        &self,
        fields: &csv::StringRecord,
        last_heading: impl Fn(&str) -> Option<f64>,
    ) -> Result<Row, String> {
        if fields.len() < self.width {
            return Err(format!(
                "{} fields where the header has {}",
                fields.len(),
                self.width
            ));
        }
        let get = |i: usize| &fields[self.col[i]];
        let mut bad = None;
        let int = |i: usize, bad: &mut Option<String>| -> u64 {
            get(i).parse::<u64>().unwrap_or_else(|_| {
                bad.get_or_insert(format!(
                    "`{}` = `{}` is not a whole number ≥ 0",
                    COLUMNS[i],
                    get(i)
                ));
                0
            })
        };
        let num = |i: usize, bad: &mut Option<String>| -> f64 {
            match get(i).parse::<f64>() {
                Ok(v) if v.is_finite() => v,
                _ => {
                    bad.get_or_insert(format!(
                        "`{}` = `{}` is not a finite number",
                        COLUMNS[i],
                        get(i)
                    ));
                    0.0
                }
            }
        };
        let id = get(0);
        if id.is_empty() || id.len() > MAX_ID_BYTES {
            bad.get_or_insert(format!(
                "`track_id` = `{id}` must be 1 to {MAX_ID_BYTES} bytes of text"
            ));
        }
        let body = |i: usize, default: f64, bad: &mut Option<String>| {
            if self.people {
                default
            } else {
                num(i, bad)
            }
        };
        let mut row = Row {
            track_id: id.to_owned(),
            frame_id: int(1, &mut bad),
            timestamp_ms: int(2, &mut bad),
            agent_type: get(3).to_owned(),
            x: num(4, &mut bad),
            y: num(5, &mut bad),
            vx: num(6, &mut bad),
            vy: num(7, &mut bad),
            psi_rad: body(8, 0.0, &mut bad),
            length: body(9, PERSON_SIZE_M, &mut bad),
            width: body(10, PERSON_SIZE_M, &mut bad),
        };
        if let Some(m) = bad {
            return Err(m);
        }
        if self.people {
            // Heading along the velocity; standing, the last one.
            row.psi_rad = if row.vx.hypot(row.vy) >= STANDING_MS {
                row.vy.atan2(row.vx)
            } else {
                last_heading(&row.track_id).unwrap_or(0.0)
            };
        }
        if !(row.length > 0.0
            && row.width > 0.0
            && row.length <= MAX_CAR_SIZE_M
            && row.width <= MAX_CAR_SIZE_M)
        {
            return Err(format!(
                "track {}: length {} and width {} must be positive and at most {MAX_CAR_SIZE_M} m",
                row.track_id, row.length, row.width
            ));
        }
        if !(row.vx.abs() <= MAX_SPEED_MS && row.vy.abs() <= MAX_SPEED_MS) {
            return Err(format!(
                "track {}: velocity ({}, {}) m/s is over the limit of {MAX_SPEED_MS} m/s per axis",
                row.track_id, row.vx, row.vy
            ));
        }
        if row.timestamp_ms > MAX_TIMESTAMP_MS {
            return Err(format!(
                "`timestamp_ms` = {} is after the latest timestamp allowed, {MAX_TIMESTAMP_MS} ms",
                row.timestamp_ms
            ));
        }
        Ok(row)
    }
}

/// The header: the first record that is not blank, read as CSV, naming
/// the columns (`Header::read`). An error is its line and what is wrong.
fn read_header(
    records: &mut impl Iterator<Item = (usize, Result<csv::StringRecord, csv::Error>)>,
) -> Result<Header, (usize, String)> {
    for (line, record) in records {
        match record {
            Err(e) => return Err((line, format!("the header is not CSV: {e}"))),
            Ok(r) if r.iter().all(str::is_empty) => continue,
            Ok(r) => return Header::read(&r).map_err(|m| (1, m)),
        }
    }
    Err((1, "the file is empty: no header and no rows".into()))
}

/// Why a row is refused, and whether reading goes on after it.
#[derive(Debug, PartialEq)]
enum Refused {
    /// The row is left out; the rest is read (to report every problem).
    Skip(String),
    /// Nothing after it is read: a limit on the whole file is reached.
    Stop(String),
}

/// What the rows read so far allow of the next one: each track's time goes
/// forward, the whole recording spans at most `MAX_DURATION_S`, it has at
/// most `MAX_TRACKS` tracks, and every position lies within the map's bounds.
#[derive(Default)]
struct Sequence {
    /// Per track: its last timestamp, the line of it, and its last heading.
    last: HashMap<String, (u64, usize, f64)>,
    /// Earliest and latest timestamp so far, ms.
    span: Option<(u64, u64)>,
}

impl Sequence {
    /// A track's last heading: what a person standing still keeps.
    fn heading(&self, id: &str) -> Option<f64> {
        self.last.get(id).map(|l| l.2)
    }

    /// Takes `row` (on `line`) into the sequence, or says why not.
    fn admit(&mut self, row: &Row, line: usize, bounds: Option<&Bounds>) -> Result<(), Refused> {
        let (lo, hi) = self
            .span
            .map_or((row.timestamp_ms, row.timestamp_ms), |(lo, hi)| {
                (lo.min(row.timestamp_ms), hi.max(row.timestamp_ms))
            });
        if hi - lo > MAX_DURATION_S * 1000 {
            return Err(Refused::Skip(format!(
                "`timestamp_ms` = {} makes the recording span {} s, over the limit of {MAX_DURATION_S} s (one day)",
                row.timestamp_ms,
                (hi - lo) / 1000
            )));
        }
        if !self.last.contains_key(&row.track_id) && self.last.len() >= MAX_TRACKS {
            return Err(Refused::Stop(format!(
                "track {} is one more than the limit of {MAX_TRACKS} tracks",
                row.track_id
            )));
        }
        if let Some(b) = bounds.filter(|b| !b.contains(row.x, row.y)) {
            return Err(Refused::Skip(format!(
                "track {} at ({}, {}) lies outside the map bounds x {:?}, y {:?} of the intersection file",
                row.track_id, row.x, row.y, b.x, b.y
            )));
        }
        if let Some(&(t, at, _)) = self.last.get(&row.track_id) {
            if row.timestamp_ms <= t {
                return Err(Refused::Skip(format!(
                    "time goes backwards: track {} has timestamp_ms {} here, after {} on line {at}",
                    row.track_id, row.timestamp_ms, t
                )));
            }
        }
        self.last
            .insert(row.track_id.clone(), (row.timestamp_ms, line, row.psi_rad));
        self.span = Some((lo, hi));
        Ok(())
    }
}

/// Parses a tracks file; all problems, up to `MAX_PROBLEMS`, by line. With
/// `bounds`, every row must lie inside them.
pub fn parse_tracks(
    file: &Path,
    text: &str,
    bounds: Option<&Bounds>,
) -> Result<Vec<Row>, Vec<Problem>> {
    let mut problems = Vec::new();
    let mut more = 0usize;
    let mut push = |problems: &mut Vec<Problem>, line: usize, message: String| {
        if problems.len() < MAX_PROBLEMS {
            problems.push(Problem {
                file: file.to_owned(),
                line,
                col: None,
                message,
            });
        } else {
            more += 1;
        }
    };
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    // Quoted fields, blank lines and surrounding spaces as CSV has them;
    // extra columns are allowed (and ignored).
    let reader = csv::ReaderBuilder::new()
        .has_headers(false)
        .flexible(true)
        .trim(csv::Trim::All)
        .from_reader(text.as_bytes());
    let blank = |r: &csv::StringRecord| r.iter().all(str::is_empty);
    let mut records = reader.into_records().map(|r| {
        let line = r
            .as_ref()
            .map_or_else(
                |e| e.position().map(|p| p.line()),
                |r| r.position().map(|p| p.line()),
            )
            .unwrap_or(1) as usize;
        (line, r)
    });
    let header = read_header(&mut records).map_err(|(line, message)| {
        vec![Problem {
            file: file.to_owned(),
            line,
            col: None,
            message,
        }]
    })?;
    let mut rows = Vec::new();
    let mut sequence = Sequence::default();
    let mut seen_rows = 0usize;
    for (line, record) in records {
        let fields = match record {
            Ok(r) if blank(&r) => continue,
            Ok(r) => r,
            Err(e) => {
                push(&mut problems, line, format!("not CSV: {e}"));
                continue;
            }
        };
        seen_rows += 1;
        if seen_rows > MAX_ROWS {
            push(
                &mut problems,
                line,
                format!("more than {MAX_ROWS} rows, the limit for one recording"),
            );
            break;
        }
        let row = match header.row(&fields, |id| sequence.heading(id)) {
            Ok(row) => row,
            Err(m) => {
                push(&mut problems, line, m);
                continue;
            }
        };
        match sequence.admit(&row, line, bounds) {
            Ok(()) => rows.push(row),
            Err(Refused::Skip(m)) => push(&mut problems, line, m),
            Err(Refused::Stop(m)) => {
                push(&mut problems, line, m);
                break;
            }
        }
    }
    if problems.is_empty() && rows.is_empty() {
        push(&mut problems, 1, "the file has a header but no rows".into());
    }
    if more > 0 {
        problems.push(Problem {
            file: file.to_owned(),
            line: problems.last().map_or(1, |p| p.line),
            col: None,
            message: format!("…and {more} more problems"),
        });
    }
    if problems.is_empty() {
        Ok(rows)
    } else {
        Err(problems)
    }
}

fn median(mut v: Vec<f64>) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    Some(v[v.len() / 2])
}

impl Recording {
    /// Whether one episode under `params` fits in the recording: its time,
    /// and the room after the zone for the ego to clear it by `clear_margin`
    /// (what the replay checks first; spec validation uses it too).
    pub fn fits(&self, params: &SimParams) -> Result<(), TooShort> {
        let needed = params.max_steps as f64 * params.step_length;
        let span = self.end - self.start;
        if span.is_nan() || span < needed {
            return Err(TooShort::Time {
                file: self.file.clone(),
                span,
                needed,
            });
        }
        let needed = super::EGO_LENGTH + params.clear_margin;
        match self.info.room_after_zone() {
            Some(after) if after < needed => Err(TooShort::Path {
                file: self.file.clone(),
                after,
                needed,
                margin: params.clear_margin,
            }),
            _ => Ok(()),
        }
    }

    /// Loads and checks the intersection file at `path` and its tracks.
    pub fn load(path: &Path) -> Result<Recording, RecordingError> {
        let text = read(path)?;
        let invalid = |problems, hint| RecordingError::Invalid {
            file: path.to_owned(),
            problems,
            hint,
        };
        let info: IntersectionFile = serde_yaml::from_str(&text).map_err(|e| {
            let (line, col) = e
                .location()
                .map_or((1, None), |l| (l.line(), Some(l.column())));
            let message = e
                .to_string()
                .split(" at line ")
                .next()
                .unwrap_or_default()
                .to_owned();
            invalid(
                vec![Problem {
                    file: path.to_owned(),
                    line,
                    col,
                    message,
                }],
                YAML_HINT,
            )
        })?;
        let problems = info.check(path, &text);
        if !problems.is_empty() {
            return Err(invalid(problems, YAML_HINT));
        }
        let mut hash = Sha256::new();
        hash.update(text.as_bytes());
        let mut rows = Vec::new();
        // Which file each track id came from.
        let mut owner: HashMap<String, usize> = HashMap::new();
        let spans = Spans::index(&text);
        for (i, name) in info.tracks.iter().enumerate() {
            let tracks_path = path.parent().unwrap_or(Path::new(".")).join(name);
            let csv = read(&tracks_path)?;
            let more = parse_tracks(&tracks_path, &csv, Some(&info.bounds))
                .map_err(|p| invalid(p, CSV_HINT))?;
            let mut clashes: Vec<(usize, &str)> = Vec::new();
            for r in &more {
                match owner.get(&r.track_id) {
                    Some(&j) if j != i => clashes.push((j, &r.track_id)),
                    Some(_) => {}
                    None => {
                        owner.insert(r.track_id.clone(), i);
                    }
                }
            }
            clashes.dedup();
            if let Some(&(j, _)) = clashes.first() {
                let at = spans.value(&format!("tracks.{i}"));
                let ids: Vec<&str> = clashes.iter().take(5).map(|c| c.1).collect();
                let message = format!(
                    "{} and {} share track id{} `{}`: track ids must be distinct across the tracks files of one recording",
                    info.tracks[j].display(),
                    name.display(),
                    if ids.len() == 1 { "" } else { "s" },
                    ids.join("`, `")
                );
                return Err(invalid(
                    vec![Problem {
                        file: path.to_owned(),
                        line: at.line,
                        col: Some(at.col),
                        message,
                    }],
                    YAML_HINT,
                ));
            }
            hash.update(csv.as_bytes());
            rows.extend(more);
        }
        let name = path
            .file_stem()
            .unwrap_or_default()
            .to_string_lossy()
            .into_owned();
        Ok(Recording::from_rows(
            name,
            path.to_owned(),
            hex::encode(hash.finalize()),
            info,
            &rows,
        ))
    }

    /// A recording from rows already checked (or generated).
    pub fn from_rows(
        name: String,
        file: PathBuf,
        sha256: String,
        info: IntersectionFile,
        rows: &[Row],
    ) -> Recording {
        let mut by_id: HashMap<&str, usize> = HashMap::new();
        let mut tracks: Vec<Track> = Vec::new();
        for r in rows {
            let i = *by_id.entry(&r.track_id).or_insert_with(|| {
                tracks.push(Track {
                    id: r.track_id.clone(),
                    agent_type: r.agent_type.clone(),
                    length: r.length,
                    width: r.width,
                    samples: Vec::new(),
                });
                tracks.len() - 1
            });
            tracks[i].samples.push(Sample {
                t: r.timestamp_ms as f64 / 1000.0,
                pos: Vec2::new(r.x, r.y),
                speed: r.vx.hypot(r.vy),
                heading_deg: sumo_angle_from_yaw(r.psi_rad),
            });
        }
        let mask = info.mask();
        let (tracks, masked): (Vec<Track>, Vec<Track>) = tracks.into_iter().partition(|t| {
            !t.samples
                .iter()
                .any(|s| mask.iter().any(|m| inside(m, s.pos)))
        });
        let masked = masked.into_iter().map(|t| t.id).collect();
        let gaps = tracks
            .iter()
            .flat_map(|t| t.samples.windows(2).map(|w| w[1].t - w[0].t))
            .collect();
        let frame_interval = median(gaps).unwrap_or(0.1);
        let mut start = tracks
            .iter()
            .map(|t| t.samples[0].t)
            .fold(f64::INFINITY, f64::min);
        let mut end = tracks
            .iter()
            .map(|t| t.samples[t.samples.len() - 1].t)
            .fold(f64::NEG_INFINITY, f64::max);
        // A window replays only its part; one beyond the data leaves too short a span, which `fits` reports.
        if let Some([a, z]) = info.window {
            start = start.max(a as f64 / 1000.0);
            end = end.min(z as f64 / 1000.0);
        }
        Recording {
            name,
            file,
            sha256,
            info,
            tracks,
            masked,
            frame_interval,
            start,
            end,
        }
    }

    /// Loads `path` and checks it is the recording that was planned.
    pub fn load_expecting(path: &Path, sha256: &str) -> Result<Recording, RecordingError> {
        let r = Recording::load(path)?;
        if r.sha256 != sha256 {
            return Err(RecordingError::Changed {
                file: path.to_owned(),
                found: r.sha256,
                expected: sha256.to_owned(),
            });
        }
        Ok(r)
    }

    /// Number of rows (car-frames).
    pub fn rows(&self) -> usize {
        self.tracks.iter().map(|t| t.samples.len()).sum()
    }

    /// The tracks and rows the replay uses: those within the window (all of
    /// them without one). One half of a split replays only its own.
    pub fn replayed(&self) -> (usize, usize) {
        let within = |t: &Track| {
            t.samples
                .iter()
                .filter(|s| s.t >= self.start - 1e-9 && s.t <= self.end + 1e-9)
                .count()
        };
        let counts: Vec<usize> = self.tracks.iter().map(within).filter(|n| *n > 0).collect();
        (counts.len(), counts.iter().sum())
    }
}

fn write_atomic(path: &Path, text: &str) -> Result<PathBuf, RecordingError> {
    let err = |source| RecordingError::Write {
        path: path.to_owned(),
        source,
    };
    let tmp = path.with_extension(format!(
        "{}.tmp",
        path.extension().unwrap_or_default().to_string_lossy()
    ));
    let mut f = std::fs::File::create(&tmp).map_err(err)?;
    f.write_all(text.as_bytes()).map_err(err)?;
    f.sync_all().map_err(err)?;
    Ok(tmp)
}

/// The CSV text of `rows`.
pub fn tracks_csv(rows: &[Row]) -> String {
    let mut w = csv::Writer::from_writer(Vec::new());
    let mut write = |fields: &[String]| w.write_record(fields).expect("writing to memory");
    write(&COLUMNS.map(str::to_owned));
    for r in rows {
        let [x, y, vx, vy] = [r.x, r.y, r.vx, r.vy].map(|v| format!("{v:.3}"));
        write(&[
            r.track_id.to_string(),
            r.frame_id.to_string(),
            r.timestamp_ms.to_string(),
            r.agent_type.clone(),
            x,
            y,
            vx,
            vy,
            format!("{:.4}", r.psi_rad),
            format!("{:.2}", r.length),
            format!("{:.2}", r.width),
        ]);
    }
    String::from_utf8(w.into_inner().expect("writing to memory")).expect("CSV of UTF-8 fields")
}

/// Writes `yaml_path` and the tracks file it names, both or neither: each is
/// written to a temporary file first, and the intersection file — the one a
/// user points xfer at — is renamed into place last.
pub fn write(
    yaml_path: &Path,
    header: &str,
    info: &IntersectionFile,
    rows: &[Row],
) -> Result<(), RecordingError> {
    assert_eq!(
        info.tracks.len(),
        1,
        "a recording is written with one tracks file"
    );
    let csv_path = yaml_path
        .parent()
        .unwrap_or(Path::new("."))
        .join(&info.tracks[0]);
    if let Some(dir) = yaml_path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|source| RecordingError::Write {
            path: dir.to_owned(),
            source,
        })?;
    }
    let yaml = format!("{header}{}", info.to_yaml());
    let csv_tmp = write_atomic(&csv_path, &tracks_csv(rows))?;
    let yaml_tmp = write_atomic(yaml_path, &yaml)?;
    for (tmp, path) in [(csv_tmp, &csv_path), (yaml_tmp, &yaml_path.to_owned())] {
        std::fs::rename(&tmp, path).map_err(|source| RecordingError::Write {
            path: path.clone(),
            source,
        })?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn record(line: &str) -> csv::StringRecord {
        line.split(',').collect()
    }

    fn row(track: &str, t: u64, x: f64) -> Row {
        Row {
            track_id: track.into(),
            frame_id: t / 100,
            timestamp_ms: t,
            agent_type: "car".into(),
            x,
            y: 0.0,
            vx: 1.0,
            vy: 0.0,
            psi_rad: 0.25,
            length: 4.0,
            width: 2.0,
        }
    }

    #[test]
    fn a_sequence_keeps_each_tracks_time_going_forward_within_a_day_and_the_bounds() {
        let bounds = Bounds {
            x: [-10.0, 10.0],
            y: [-10.0, 10.0],
        };
        let mut s = Sequence::default();
        assert_eq!(s.admit(&row("1", 100, 0.0), 2, Some(&bounds)), Ok(()));
        assert_eq!(s.admit(&row("2", 100, 1.0), 3, Some(&bounds)), Ok(()));
        assert_eq!(s.heading("1"), Some(0.25));
        match s.admit(&row("1", 100, 0.0), 4, Some(&bounds)) {
            Err(Refused::Skip(m)) => assert!(m.contains("after 100 on line 2"), "{m}"),
            other => panic!("{other:?}"),
        }
        match s.admit(&row("1", 200, 11.0), 5, Some(&bounds)) {
            Err(Refused::Skip(m)) => assert!(m.contains("outside the map bounds"), "{m}"),
            other => panic!("{other:?}"),
        }
        // A refused row changes nothing: track 1 is still at 100.
        assert_eq!(s.admit(&row("1", 200, 1.0), 6, None), Ok(()));
        let late = 100 + MAX_DURATION_S * 1000 + 1;
        match s.admit(&row("2", late, 1.0), 7, None) {
            Err(Refused::Skip(m)) => assert!(m.contains("over the limit of 86400 s"), "{m}"),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn one_track_more_than_the_limit_stops_the_reading() {
        let mut s = Sequence::default();
        for i in 0..MAX_TRACKS {
            s.last.insert(i.to_string(), (0, 1, 0.0));
        }
        assert_eq!(s.admit(&row("0", 100, 0.0), 2, None), Ok(()));
        match s.admit(&row("new", 100, 0.0), 3, None) {
            Err(Refused::Stop(m)) => assert!(m.contains("one more than the limit"), "{m}"),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn a_header_places_the_columns_in_any_order_and_knows_a_file_of_people() {
        let cars = Header::read(&record(
            "x,track_id,frame_id,timestamp_ms,agent_type,y,vx,vy,psi_rad,length,width,extra",
        ))
        .unwrap();
        assert!(!cars.people);
        assert_eq!((cars.width, cars.col[0], cars.col[4]), (12, 1, 0));
        let people = Header::read(&record(
            "track_id,frame_id,timestamp_ms,agent_type,x,y,vx,vy",
        ))
        .unwrap();
        assert!(people.people);
        let err = Header::read(&record(
            "track_id,frame_id,timestamp_ms,agent_type,x,y,vx,vy,length",
        ))
        .err()
        .unwrap();
        assert!(err.contains("missing columns `psi_rad`, `width`"), "{err}");
    }

    #[test]
    fn a_row_is_checked_on_its_own_and_a_standing_person_keeps_its_heading() {
        let cars = Header::read(&record(&COLUMNS.join(","))).unwrap();
        let ok = cars
            .row(&record("7,1,100,car,1.5,2,3,0,0.5,4.5,1.8"), |_| None)
            .unwrap();
        assert_eq!(
            (ok.track_id.as_str(), ok.timestamp_ms, ok.length),
            ("7", 100, 4.5)
        );
        let cases = [
            (
                "7,1,100,car,1.5,2,3,0,0.5,4.5",
                "10 fields where the header has 11",
            ),
            (
                "7,1,-5,car,1.5,2,3,0,0.5,4.5,1.8",
                "`timestamp_ms` = `-5` is not a whole number",
            ),
            (
                "7,1,100,car,NaN,2,3,0,0.5,4.5,1.8",
                "`x` = `NaN` is not a finite number",
            ),
            (
                "7,1,100,car,1.5,2,3,0,0.5,60,1.8",
                "must be positive and at most 50 m",
            ),
            (
                "7,1,100,car,1.5,2,300,0,0.5,4.5,1.8",
                "over the limit of 100 m/s",
            ),
            (
                ",1,100,car,1.5,2,3,0,0.5,4.5,1.8",
                "`track_id` = `` must be 1 to 64 bytes",
            ),
        ];
        for (line, want) in cases {
            let err = cars.row(&record(line), |_| None).err().unwrap();
            assert!(err.contains(want), "{line}: {err}");
        }
        let people = Header::read(&record(
            "track_id,frame_id,timestamp_ms,agent_type,x,y,vx,vy",
        ))
        .unwrap();
        let walking = people
            .row(&record("P1,1,100,pedestrian,0,0,0,1"), |_| None)
            .unwrap();
        assert_eq!(walking.psi_rad, std::f64::consts::FRAC_PI_2);
        assert_eq!(
            (walking.length, walking.width),
            (PERSON_SIZE_M, PERSON_SIZE_M)
        );
        let standing = people.row(&record("P1,2,200,pedestrian,0,0,0,0.1"), |id| {
            assert_eq!(id, "P1");
            Some(1.0)
        });
        assert_eq!(standing.unwrap().psi_rad, 1.0);
    }

    fn info() -> IntersectionFile {
        IntersectionFile {
            tracks: vec!["t.csv".into()],
            synthetic: true,
            source: String::new(),
            stop_line: Pose {
                x: 0.0,
                y: -8.0,
                psi_rad: std::f64::consts::FRAC_PI_2,
            },
            ego_path: vec![[0.0, -8.0], [0.0, 20.0]],
            conflict_zone: vec![[-5.0, -5.0], [5.0, -5.0], [5.0, 5.0], [-5.0, 5.0]],
            bounds: Bounds {
                x: [-100.0, 100.0],
                y: [-100.0, 100.0],
            },
            turn_speed: None,
            lanes: vec![],
            labels: None,
            window: None,
            mask: vec![],
        }
    }

    const HEADER: &str =
        "track_id,frame_id,timestamp_ms,agent_type,x,y,vx,vy,psi_rad,length,width\n";

    fn parse(body: &str) -> Result<Vec<Row>, Vec<Problem>> {
        parse_tracks(
            Path::new("t.csv"),
            &format!("{HEADER}{body}"),
            Some(&info().bounds),
        )
    }

    #[test]
    fn rows_parse_and_tracks_may_interleave() {
        let rows = parse("1,1,100,car,-50,1.6,10,0,0,4.5,1.8\n2,1,100,car,50,-1.6,-10,0,3.14,4.5,1.8\n1,2,200,car,-49,1.6,10,0,0,4.5,1.8\n").unwrap();
        assert_eq!(rows.len(), 3);
        let r = Recording::from_rows("t".into(), "t.yaml".into(), String::new(), info(), &rows);
        assert_eq!(r.tracks.len(), 2);
        assert!((r.tracks[0].samples[0].heading_deg - 90.0).abs() < 1e-9);
        assert!((r.frame_interval - 0.1).abs() < 1e-12 && r.start == 0.1 && r.end == 0.2);
    }

    #[test]
    fn a_recording_changed_after_planning_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let yaml = dir.path().join("r.yaml");
        let rows = parse("1,1,100,car,-50,1.6,10,0,0,4.5,1.8\n").unwrap();
        write(
            &yaml,
            "",
            &IntersectionFile {
                tracks: vec!["r.csv".into()],
                ..info()
            },
            &rows,
        )
        .unwrap();
        let planned = Recording::load(&yaml).unwrap();
        assert_eq!(
            Recording::load_expecting(&yaml, &planned.sha256).unwrap(),
            planned
        );
        std::fs::write(
            dir.path().join("r.csv"),
            format!("{HEADER}1,1,100,car,-49,1.6,10,0,0,4.5,1.8\n"),
        )
        .unwrap();
        let e = Recording::load_expecting(&yaml, &planned.sha256)
            .unwrap_err()
            .to_string();
        assert!(e.contains("changed since it was planned"), "{e}");
    }

    #[test]
    fn quoted_fields_blank_lines_and_extra_columns_read_as_csv_has_them() {
        let rows = parse("\n1,1,100,\"car, small\",-50, 1.6 ,10,0,0,4.5,1.8,extra\n\n2,1,100,\"van \"\"x\"\"\",50,-1.6,-10,0,3.14,4.5,1.8\n").unwrap();
        assert_eq!(
            rows.iter()
                .map(|r| r.agent_type.as_str())
                .collect::<Vec<_>>(),
            ["car, small", "van \"x\""]
        );
        assert_eq!(rows[0].y, 1.6);
        // What `tracks_csv` writes reads back as the same rows.
        let text = tracks_csv(&rows);
        assert!(text.contains("\"car, small\""), "{text}");
        assert_eq!(
            parse_tracks(Path::new("t.csv"), &text, Some(&info().bounds)).unwrap(),
            rows
        );
        let e = parse("1,1,100,car,-50\n").unwrap_err();
        assert!(
            e[0].line == 2 && e[0].message.contains("5 fields where the header has 11"),
            "{}",
            e[0]
        );
    }

    #[test]
    fn windows_line_endings_and_a_byte_order_mark_are_accepted() {
        let text = format!(
            "\u{feff}{}",
            format!("{HEADER}1,1,100,car,-50,1.6,10,0,0,4.5,1.8\n").replace('\n', "\r\n")
        );
        assert_eq!(
            parse_tracks(Path::new("t.csv"), &text, Some(&info().bounds))
                .unwrap()
                .len(),
            1
        );
    }

    #[test]
    fn each_bad_input_is_named_with_its_line() {
        let e = parse_tracks(Path::new("t.csv"), "", Some(&info().bounds)).unwrap_err();
        assert!(e[0].message.contains("empty"), "{:?}", e);
        let e = parse_tracks(
            Path::new("t.csv"),
            "track_id,frame_id,x,y\n",
            Some(&info().bounds),
        )
        .unwrap_err();
        assert!(
            e[0].to_string().starts_with("t.csv:1:")
                && e[0].message.contains("`timestamp_ms`")
                && e[0].message.contains("`psi_rad`"),
            "{}",
            e[0]
        );
        assert!(parse("").unwrap_err()[0].message.contains("no rows"));
        let e = parse("1,1,100,car,-50,1.6,NaN,0,0,4.5,1.8\n").unwrap_err();
        assert_eq!(e[0].line, 2);
        assert!(
            e[0].message.contains("`vx`") && e[0].message.contains("finite"),
            "{}",
            e[0]
        );
        let e = parse("1,1,200,car,-50,1.6,10,0,0,4.5,1.8\n1,2,100,car,-49,1.6,10,0,0,4.5,1.8\n")
            .unwrap_err();
        assert_eq!(e[0].line, 3);
        assert!(
            e[0].message.contains("backwards") && e[0].message.contains("line 2"),
            "{}",
            e[0]
        );
        let e = parse("1,1,100,car,-500,1.6,10,0,0,4.5,1.8\n").unwrap_err();
        assert!(e[0].message.contains("outside the map bounds"), "{}", e[0]);
    }

    #[test]
    fn geometry_problems_point_at_the_yaml() {
        let mut i = info();
        i.labels = Some(vec![[500, 100]]);
        let text = i.to_yaml();
        assert_eq!(serde_yaml::from_str::<IntersectionFile>(&text).unwrap(), i);
        let p = i.check(Path::new("x.yaml"), &text);
        assert!(
            p.len() == 1
                && p[0].message.contains("label interval 0")
                && p[0].line == text.lines().count(),
            "{p:?}"
        );
        let mut i = info();
        i.ego_path = vec![[50.0, 50.0], [60.0, 60.0]];
        let text = i.to_yaml();
        let p = i.check(Path::new("x.yaml"), &text);
        assert!(
            p.len() == 1
                && p[0].message.contains("never enters the conflict zone")
                && p[0].line == 5,
            "{p:?}"
        );
        assert_eq!(info().check(Path::new("x.yaml"), &info().to_yaml()), vec![]);
    }

    #[test]
    fn a_window_replays_only_its_part_of_the_tracks() {
        let rows: Vec<Row> = (0..=100)
            .map(|f| Row {
                track_id: "1".into(),
                frame_id: f,
                timestamp_ms: f * 100,
                agent_type: "car".into(),
                x: -50.0 + f as f64,
                y: 0.0,
                vx: 10.0,
                vy: 0.0,
                psi_rad: 0.0,
                length: 4.0,
                width: 1.8,
            })
            .collect();
        let whole = Recording::from_rows("r".into(), "r.yaml".into(), String::new(), info(), &rows);
        assert_eq!((whole.start, whole.end), (0.0, 10.0));
        let part = Recording::from_rows(
            "r".into(),
            "r.yaml".into(),
            String::new(),
            IntersectionFile {
                window: Some([2000, 7500]),
                ..info()
            },
            &rows,
        );
        assert_eq!((part.start, part.end), (2.0, 7.5));
        let mut bad = info();
        bad.window = Some([5000, 5000]);
        let text = bad.to_yaml();
        let p = bad.check(Path::new("x.yaml"), &text);
        assert!(
            p.len() == 1
                && p[0].message.contains("window is [5000, 5000]")
                && p[0].line == text.lines().count(),
            "{p:?}"
        );
    }

    #[test]
    fn a_path_that_cannot_clear_the_zone_is_refused_with_its_line() {
        // Ending inside the zone, and ending 2 m past it (the ego needs 6 m).
        let zone_end = info()
            .conflict_zone
            .iter()
            .map(|p| p[1])
            .fold(f64::NEG_INFINITY, f64::max);
        for end in [zone_end - 1.0, zone_end + 2.0] {
            let mut i = info();
            let start = i.ego_path[0];
            i.ego_path = vec![start, [start[0], end]];
            let text = i.to_yaml();
            let p = i.check(Path::new("x.yaml"), &text);
            let line = text
                .lines()
                .position(|l| l.starts_with("ego_path"))
                .unwrap()
                + 1;
            assert!(
                p.len() == 1 && p[0].message.contains("can never clear it") && p[0].line == line,
                "{end}: {p:?}"
            );
        }
    }

    #[test]
    fn a_pedestrian_file_needs_no_heading_or_size() {
        let text = "track_id,frame_id,timestamp_ms,agent_type,x,y,vx,vy\nP1,1,100,pedestrian/bicycle,1,2,0,1.2\nP1,2,200,pedestrian/bicycle,1,2.1,0,0\n";
        let rows = parse_tracks(Path::new("p.csv"), text, Some(&info().bounds)).unwrap();
        assert_eq!(rows[0].track_id, "P1");
        assert!(
            (rows[0].psi_rad - std::f64::consts::FRAC_PI_2).abs() < 1e-12
                && rows[0].length == PERSON_SIZE_M
                && rows[0].width == PERSON_SIZE_M
        );
        // Standing: the last heading is kept.
        assert_eq!(rows[1].psi_rad, rows[0].psi_rad);
        // One body column alone is not a pedestrian file.
        let e = parse_tracks(
            Path::new("p.csv"),
            "track_id,frame_id,timestamp_ms,agent_type,x,y,vx,vy,length\n",
            None,
        )
        .unwrap_err();
        assert!(e[0].message.contains("`psi_rad`, `width`"), "{}", e[0]);
    }

    #[test]
    fn masked_tracks_are_left_out_whole() {
        // Car 1 waits on the ego's approach and then drives through; car 2 crosses.
        let rows = parse("1,1,100,car,0,-20,0,5,1.57,4.5,1.8\n1,2,200,car,0,5,0,5,1.57,4.5,1.8\n2,1,100,car,-50,1.6,10,0,0,4.5,1.8\n").unwrap();
        let mut i = info();
        i.mask = vec![vec![[-1.6, -60.0], [1.6, -60.0], [1.6, -8.5], [-1.6, -8.5]]];
        let text = i.to_yaml();
        assert_eq!(serde_yaml::from_str::<IntersectionFile>(&text).unwrap(), i);
        assert_eq!(i.check(Path::new("x.yaml"), &text), vec![]);
        let r = Recording::from_rows("t".into(), "t.yaml".into(), String::new(), i, &rows);
        assert_eq!(
            r.tracks.iter().map(|t| t.id.as_str()).collect::<Vec<_>>(),
            ["2"]
        );
        assert_eq!(r.masked, ["1"]);
        let mut bad = info();
        bad.mask = vec![vec![[0.0, 0.0], [1.0, 1.0]]];
        let text = bad.to_yaml();
        let p = bad.check(Path::new("x.yaml"), &text);
        assert!(
            p.len() == 1 && p[0].message.contains("mask polygon 0 needs 3"),
            "{p:?}"
        );
    }

    #[test]
    fn several_tracks_files_make_one_recording_with_distinct_ids() {
        let dir = tempfile::tempdir().unwrap();
        let mut i = info();
        i.tracks = vec!["cars.csv".into(), "people.csv".into()];
        let yaml = dir.path().join("r.yaml");
        std::fs::write(&yaml, i.to_yaml()).unwrap();
        assert!(i.to_yaml().starts_with("tracks: [cars.csv, people.csv]\n"));
        std::fs::write(
            dir.path().join("cars.csv"),
            format!(
                "{HEADER}1,1,100,car,-50,1.6,10,0,0,4.5,1.8\n1,2,200,car,-49,1.6,10,0,0,4.5,1.8\n"
            ),
        )
        .unwrap();
        std::fs::write(dir.path().join("people.csv"), "track_id,frame_id,timestamp_ms,agent_type,x,y,vx,vy\nP1,1,100,pedestrian/bicycle,3,3,1,0\n").unwrap();
        let r = Recording::load(&yaml).unwrap();
        assert_eq!(r.tracks.len(), 2);
        assert_eq!(r.tracks[1].agent_type, "pedestrian/bicycle");
        std::fs::write(dir.path().join("people.csv"), "track_id,frame_id,timestamp_ms,agent_type,x,y,vx,vy\n1,1,100,pedestrian/bicycle,3,3,1,0\n").unwrap();
        let e = Recording::load(&yaml).unwrap_err().to_string();
        assert!(
            e.contains("r.yaml:1:") && e.contains("cars.csv and people.csv share track id `1`"),
            "{e}"
        );
    }

    #[test]
    fn a_clear_margin_the_path_has_no_room_for_does_not_fit() {
        let rows =
            parse("1,1,100,car,-50,1.6,10,0,0,4.5,1.8\n1,2,30000,car,-49,1.6,10,0,0,4.5,1.8\n")
                .unwrap();
        let r = Recording::from_rows("t".into(), "t.yaml".into(), String::new(), info(), &rows);
        // The path runs 15 m past the zone: enough for the default margin, not for 12 m.
        assert!(r.fits(&SimParams::default()).is_ok());
        let e = r
            .fits(&SimParams {
                clear_margin: 12.0,
                ..SimParams::default()
            })
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("can never clear it") && e.contains("clear_margin 12 m"),
            "{e}"
        );
    }
}
