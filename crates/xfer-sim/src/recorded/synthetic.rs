//! `xfer record`: a **synthetic** recording in the INTERACTION format, made
//! from a SUMO run so that the sim-to-real pipeline can be exercised without
//! external data. The ego waits at the stop line while every car in sensor
//! range is tracked each frame; then position jitter, sensor noise on speed
//! and heading, and track dropouts are applied. The "safe to go" labels come
//! from the noise-free tracks: a go at that time clears the conflict zone
//! without touching any car. Every file it writes says it is synthetic.
use std::collections::HashMap;
use std::path::{Path, PathBuf};

use super::intersection::RecordedIntersection;
use crate::env::{Action, Env};
use crate::geometry::{yaw_from_sumo_angle, Vec2};
use crate::open::SimError;
use crate::params::{ParamError, ParamsError, SimParams};
use crate::recording::{self, Bounds, IntersectionFile, Pose, Recording, Row};
use crate::rng::{derive_seed, Rng};
use crate::sumo::Intersection;
use crate::task::SumoTask;
use crate::vehicle::{CAR_LENGTH, EGO_HALF_WIDTH};

/// Label of the noise RNG stream.
const NOISE_STREAM: u64 = 0x6e6f_6973_6500_0001;
/// Go times this close to the end are not labelled: the crossing would
/// outlast the recording.
const LABEL_HORIZON_S: f64 = 8.0;

/// What to record and how to degrade it.
#[derive(Clone, Debug, PartialEq)]
pub struct RecordOptions {
    pub task: SumoTask,
    pub seconds: f64,
    pub seed: u64,
    /// Time between frames, ms (INTERACTION: 100).
    pub frame_ms: u64,
    /// Standard deviation of the position jitter, m.
    pub position_noise: f64,
    /// Standard deviation of the noise on each velocity component, m/s.
    pub speed_noise: f64,
    /// Standard deviation of the heading noise, rad.
    pub heading_noise: f64,
    /// Probability per track and frame that a dropout starts.
    pub dropout_rate: f64,
    /// Mean length of a dropout, frames.
    pub dropout_frames: f64,
    /// Write "safe to go" labels.
    pub labels: bool,
}

impl Default for RecordOptions {
    fn default() -> Self {
        RecordOptions {
            task: SumoTask::Left,
            seconds: 60.0,
            seed: 0,
            frame_ms: 100,
            position_noise: 0.15,
            speed_noise: 0.3,
            heading_noise: 0.03,
            dropout_rate: 0.01,
            dropout_frames: 4.0,
            labels: true,
        }
    }
}

impl RecordOptions {
    /// Checks every option, reporting all problems together.
    pub fn validate(&self) -> Result<(), ParamsError> {
        let mut errors = Vec::new();
        let mut check = |ok: bool,
                         field: &'static str,
                         value: f64,
                         problem: &'static str,
                         hint: &'static str| {
            if !ok {
                errors.push(ParamError {
                    field,
                    value: value.to_string(),
                    problem,
                    hint,
                });
            }
        };
        let nonneg = |x: f64| x.is_finite() && x >= 0.0;
        check(
            self.seconds.is_finite() && self.seconds >= 1.0 && self.seconds <= 3600.0,
            "seconds",
            self.seconds,
            "must be between 1 and 3600",
            "about a minute is enough for the shipped recordings",
        );
        check(
            (10..=1000).contains(&self.frame_ms),
            "frame_ms",
            self.frame_ms as f64,
            "must be between 10 and 1000 ms",
            "INTERACTION uses 100",
        );
        check(
            nonneg(self.position_noise),
            "position_noise",
            self.position_noise,
            "must be zero or more metres",
            "the default is 0.15",
        );
        check(
            nonneg(self.speed_noise),
            "speed_noise",
            self.speed_noise,
            "must be zero or more m/s",
            "the default is 0.3",
        );
        check(
            nonneg(self.heading_noise),
            "heading_noise",
            self.heading_noise,
            "must be zero or more radians",
            "the default is 0.03",
        );
        check(
            (0.0..1.0).contains(&self.dropout_rate),
            "dropout",
            self.dropout_rate,
            "must be a probability in [0, 1)",
            "the default is 0.01",
        );
        check(
            self.dropout_frames.is_finite() && self.dropout_frames >= 1.0,
            "dropout_frames",
            self.dropout_frames,
            "must be at least 1 frame",
            "the default is 4",
        );
        if errors.is_empty() {
            Ok(())
        } else {
            Err(ParamsError::Invalid(errors))
        }
    }
}

/// What was written.
#[derive(Clone, Debug)]
pub struct Recorded {
    pub yaml: PathBuf,
    pub csv: PathBuf,
    pub tracks: usize,
    pub rows: usize,
    pub dropped_rows: usize,
    /// Share of labelled frames that are safe to go.
    pub safe_fraction: Option<f64>,
}

fn world(frame: &crate::geometry::Frame, pts: &[Vec2]) -> Vec<[f64; 2]> {
    pts.iter()
        .map(|p| frame.to_world(*p))
        .map(|p| [round(p.x, 2), round(p.y, 2)])
        .collect()
}

fn round(x: f64, digits: i32) -> f64 {
    let k = 10f64.powi(digits);
    (x * k).round() / k
}

/// Records `opts.seconds` of the task under `params` into the intersection
/// file `out` (and `<stem>.csv` next to it).
pub fn record(opts: &RecordOptions, params: SimParams, out: &Path) -> Result<Recorded, SimError> {
    opts.validate()?;
    let dt = opts.frame_ms as f64 / 1000.0;
    let frames = (opts.seconds / dt).round() as u32;
    let params = SimParams {
        step_length: dt,
        max_steps: frames + 1,
        ..params
    };
    params.validate()?;
    let mut env = Intersection::new(opts.task, params.clone())?;
    env.reset(opts.seed)?;
    let frame = env.frame();

    // Ground truth: every car in range, every frame.
    let mut ids: HashMap<String, u64> = HashMap::new();
    let mut truth: Vec<Row> = Vec::new();
    for k in 0..frames {
        for car in &env.scene().cars {
            let next = ids.len() as u64 + 1;
            let track_id = *ids.entry(car.id.clone()).or_insert(next);
            let p = frame.to_world(car.pos);
            let heading = frame.to_world_angle(car.heading_deg);
            let v = Vec2::from_angle_deg(heading).scale(car.speed);
            truth.push(Row {
                track_id: track_id.to_string(),
                frame_id: k as u64 + 1,
                timestamp_ms: (k as u64 + 1) * opts.frame_ms,
                agent_type: "car".into(),
                x: p.x,
                y: p.y,
                vx: v.x,
                vy: v.y,
                psi_rad: yaw_from_sumo_angle(heading),
                length: CAR_LENGTH,
                width: 2.0 * EGO_HALF_WIDTH,
            });
        }
        if env.step(Action::Wait(1))?.outcome.is_some() {
            break;
        }
    }
    // By track number (not its text), then frame.
    truth.sort_by_key(|r| {
        (
            r.track_id.parse::<u64>().expect("numbered above"),
            r.frame_id,
        )
    });

    let layout = env.layout().clone();
    let mut all: Vec<Vec2> = layout.ego_path.clone();
    all.extend(layout.lanes.iter().flat_map(|l| l.shape.iter().copied()));
    let all: Vec<Vec2> = all.into_iter().map(|p| frame.to_world(p)).collect();
    let lo = |f: fn(&Vec2) -> f64| all.iter().map(f).fold(f64::INFINITY, f64::min);
    let hi = |f: fn(&Vec2) -> f64| all.iter().map(f).fold(f64::NEG_INFINITY, f64::max);
    let margin = 20.0;
    let stem = out
        .file_stem()
        .unwrap_or_default()
        .to_string_lossy()
        .into_owned();
    let mut info = IntersectionFile {
        tracks: vec![PathBuf::from(format!("{stem}.csv"))],
        synthetic: true,
        source: format!(
            "SYNTHETIC: xfer record from the SUMO task `{}`, seed {}, {} s at {} ms frames; position jitter {} m, speed noise {} m/s, heading noise {} rad, dropouts {} per frame lasting {} frames on average; labels from the noise-free tracks",
            opts.task, opts.seed, opts.seconds, opts.frame_ms, opts.position_noise, opts.speed_noise, opts.heading_noise, opts.dropout_rate, opts.dropout_frames
        ),
        stop_line: Pose { x: round(frame.origin.x, 3), y: round(frame.origin.y, 3), psi_rad: round(yaw_from_sumo_angle(frame.heading_deg), 6) },
        ego_path: world(&frame, &layout.ego_path),
        conflict_zone: world(&frame, &layout.junction),
        bounds: Bounds {
            x: [(lo(|p| p.x) - margin).floor(), (hi(|p| p.x) + margin).ceil()],
            y: [(lo(|p| p.y) - margin).floor(), (hi(|p| p.y) + margin).ceil()],
        },
        turn_speed: Some(round(env.junction_speed(), 3)),
        lanes: layout.lanes.iter().map(|l| world(&frame, &l.shape)).collect(),
        labels: None,
        window: None,
        mask: Vec::new(),
    };

    // Labels from the noise-free tracks.
    let mut safe_fraction = None;
    if opts.labels {
        let exact = Recording::from_rows(
            stem.clone(),
            out.to_owned(),
            String::new(),
            info.clone(),
            &truth,
        );
        let judge = RecordedIntersection::new(
            &exact,
            SimParams {
                max_steps: 1,
                ..params.clone()
            },
        )?;
        let last = exact.end - LABEL_HORIZON_S;
        let (mut intervals, mut open, mut judged, mut safe): (
            Vec<[u64; 2]>,
            Option<[u64; 2]>,
            u64,
            u64,
        ) = (Vec::new(), None, 0, 0);
        for k in 1..=frames as u64 {
            let ms = k * opts.frame_ms;
            let t = ms as f64 / 1000.0;
            if t < exact.start || t > last {
                continue;
            }
            judged += 1;
            if judge.safe_by_geometry(t) {
                safe += 1;
                open = Some(open.map_or([ms, ms], |[a, _]| [a, ms]));
            } else if let Some(iv) = open.take() {
                intervals.push(iv);
            }
        }
        intervals.extend(open);
        // A single safe frame is an interval of zero length: widen it to one frame.
        for iv in &mut intervals {
            if iv[0] == iv[1] {
                iv[1] += opts.frame_ms / 2;
            }
        }
        safe_fraction = (judged > 0).then(|| safe as f64 / judged as f64);
        info.labels = Some(intervals);
    }

    // What the sensor delivers.
    let mut rng = Rng::new(derive_seed(opts.seed, NOISE_STREAM));
    let mut dropout: HashMap<&str, u32> = HashMap::new();
    let mut rows = Vec::with_capacity(truth.len());
    let mut dropped_rows = 0;
    for r in &truth {
        let left = dropout.entry(&r.track_id).or_insert(0);
        if *left == 0 && rng.bernoulli(opts.dropout_rate) {
            // Geometric length with the given mean, at least one frame.
            let p = 1.0 / opts.dropout_frames.max(1.0);
            let mut n = 1;
            while !rng.bernoulli(p) {
                n += 1;
            }
            *left = n;
        }
        if *left > 0 {
            *left -= 1;
            dropped_rows += 1;
            continue;
        }
        let (b, m) = (&info.bounds, 0.5);
        rows.push(Row {
            x: (r.x + opts.position_noise * rng.normal()).clamp(b.x[0] + m, b.x[1] - m),
            y: (r.y + opts.position_noise * rng.normal()).clamp(b.y[0] + m, b.y[1] - m),
            vx: r.vx + opts.speed_noise * rng.normal(),
            vy: r.vy + opts.speed_noise * rng.normal(),
            psi_rad: r.psi_rad + opts.heading_noise * rng.normal(),
            ..r.clone()
        });
    }

    let header = format!(
        "# SYNTHETIC RECORDING — not real-world data.\n# Written by `xfer record` from the SUMO task `{}` (seed {}), with sensor noise,\n# track dropouts and position jitter; the labels come from the noise-free tracks.\n",
        opts.task, opts.seed
    );
    recording::write(out, &header, &info, &rows)?;
    let loaded = Recording::load(out)?;
    Ok(Recorded {
        yaml: out.to_owned(),
        csv: out.parent().unwrap_or(Path::new(".")).join(&info.tracks[0]),
        tracks: loaded.tracks.len(),
        rows: loaded.rows(),
        dropped_rows,
        safe_fraction,
    })
}
