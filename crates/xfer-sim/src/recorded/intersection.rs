//! Recorded intersections as an `Env` (`RecordedIntersection`): the same
//! contract and observation grid as the SUMO tasks, played over recorded
//! tracks.
//!
//! - **Episodes.** An episode starts at a time drawn uniformly from the
//!   recording's step window `[start, end − max_steps·step_length]`, so one
//!   recording gives many episodes; the draw comes from the episode seed alone.
//! - **Wait k** moves the recording forward k steps of `step_length`.
//! - **Go** drives the ego along its recorded path on the same fixed profile
//!   as the SUMO tasks (accelerate at `ego_accel`, `turn_speed` inside the
//!   conflict zone, then `ego_max_speed`). The traffic is not reactive. The
//!   outcome comes from the human labels when the intersection file has
//!   them (go inside a "safe to go" interval → success once clear; outside →
//!   collision when the ego enters the zone), and otherwise from geometry:
//!   the ego's footprint against every recorded car's, checked four times a
//!   step. Success is the ego's rear `clear_margin` past the zone.
//! - **What the ego sees** is the tracks as recorded, interpolated between
//!   consecutive samples; a gap longer than 1.5 frames (a dropout) hides the
//!   car. Collisions bridge dropouts: a car does not vanish because its track did.
use crate::env::{Action, Env, EnvError, EpisodeOver, LaneShape, Layout, Scene, Step};
use crate::geometry::{
    inside, length, point_at, sumo_angle_from_yaw, wrap_deg, Footprint, Frame, Vec2,
};
use crate::observation::{Car, Grid};
use crate::outcome::Outcome;
use crate::params::{ParamsError, SimParams};
use crate::recording::{IntersectionFile, Recording, Sample, TooShort};
use crate::rng::Rng;
use crate::vehicle::{conflicts, EGO_HALF_WIDTH, EGO_LENGTH};
use std::ops::{Add, Sub};

/// Collision checks per step while driving.
const SUBSTEPS: u32 = 4;

/// Why a recording cannot be replayed with these parameters.
#[derive(Debug, thiserror::Error)]
pub enum RecordedError {
    #[error(transparent)]
    TooShort(#[from] TooShort),
    #[error("in the recording {file}, the ego path never enters the conflict zone\n  (hint: draw `conflict_zone` around the area the ego's path crosses)")]
    NoConflict { file: std::path::PathBuf },
    #[error(transparent)]
    Params(#[from] ParamsError),
}

impl From<RecordedError> for EnvError {
    fn from(e: RecordedError) -> EnvError {
        EnvError::new(e)
    }
}

struct LocalTrack {
    id: String,
    length: f64,
    width: f64,
    /// Ego frame.
    samples: Vec<Sample>,
}

/// The fastest any car of `recording` drives in its replay, m/s: its fastest
/// sample (masked tracks are not replayed, and the replay interpolates
/// between samples, never past them).
pub fn fastest_speed(recording: &Recording) -> f64 {
    recording
        .tracks
        .iter()
        .flat_map(|t| t.samples.iter())
        .map(|s| s.speed)
        .fold(0.0, f64::max)
}

/// Interpolates between two samples at `t` (angles the short way round).
fn lerp(a: &Sample, b: &Sample, t: f64) -> Sample {
    let u = if b.t > a.t {
        ((t - a.t) / (b.t - a.t)).clamp(0.0, 1.0)
    } else {
        0.0
    };
    Sample {
        t,
        pos: a.pos.add(b.pos.sub(a.pos).scale(u)),
        speed: a.speed + (b.speed - a.speed) * u,
        heading_deg: wrap_deg(a.heading_deg + wrap_deg(b.heading_deg - a.heading_deg) * u),
    }
}

impl LocalTrack {
    /// The state at `t`; with `max_gap`, none inside a longer gap between samples.
    fn at(&self, t: f64, max_gap: Option<f64>) -> Option<Sample> {
        let s = &self.samples;
        if t < s[0].t || t > s[s.len() - 1].t {
            return None;
        }
        let i = s.partition_point(|x| x.t <= t);
        if i == s.len() {
            return Some(s[i - 1]);
        }
        let (a, b) = (&s[i - 1], &s[i]);
        if max_gap.is_some_and(|g| b.t - a.t > g) {
            return None;
        }
        Some(lerp(a, b, t))
    }
}

/// For each second from `start`, the tracks whose span touches it, in track order.
fn alive_index(tracks: &[LocalTrack], start: f64) -> Vec<Vec<usize>> {
    let end = tracks
        .iter()
        .map(|t| t.samples[t.samples.len() - 1].t)
        .fold(start, f64::max);
    let mut alive = vec![Vec::new(); (end - start) as usize + 1];
    for (i, tr) in tracks.iter().enumerate() {
        let (a, z) = (
            tr.samples[0].t - start,
            tr.samples[tr.samples.len() - 1].t - start,
        );
        for bucket in alive.iter_mut().take(z as usize + 1).skip(a as usize) {
            bucket.push(i);
        }
    }
    alive
}

/// The ego frame of an intersection file: origin at the stop line, +y along the ego's heading.
fn ego_frame(info: &IntersectionFile) -> Frame {
    Frame {
        origin: Vec2::new(info.stop_line.x, info.stop_line.y),
        heading_deg: sumo_angle_from_yaw(info.stop_line.psi_rad),
    }
}

/// An intersection file's fixed geometry in the ego frame: what the replay
/// uses, and what `xfer import` draws for each manoeuvre.
pub fn layout(info: &IntersectionFile, params: &SimParams) -> Layout {
    let frame = ego_frame(info);
    let local = |v: Vec<Vec2>| -> Vec<Vec2> { v.into_iter().map(|p| frame.to_local(p)).collect() };
    let mut ego_path = local(info.ego_path());
    if ego_path[0].norm() > 0.5 {
        ego_path.insert(0, Vec2::new(0.0, 0.0));
    }
    let turn_speed = info
        .turn_speed
        .unwrap_or(params.ego_max_speed)
        .min(params.ego_max_speed);
    let lanes: Vec<LaneShape> = info
        .lanes()
        .into_iter()
        .enumerate()
        .map(|(i, l)| LaneShape {
            id: format!("lane{i}"),
            shape: local(l),
        })
        .collect();
    Layout {
        conflicts: conflicts(
            &ego_path,
            &lanes,
            params.lane_width,
            params.ego_accel,
            turn_speed,
        ),
        ego_path,
        lanes,
        lane_width: params.lane_width,
        junction: local(info.conflict_zone()),
    }
}

/// A recorded intersection.
pub struct RecordedIntersection {
    name: String,
    params: SimParams,
    layout: Layout,
    tracks: Vec<LocalTrack>,
    /// Which tracks are alive in each second of the recording (from `start`).
    alive: Vec<Vec<usize>>,
    start: f64,
    /// Longest gap between samples that still counts as seen, s.
    max_gap: f64,
    /// Ego path with a straight lead-in behind the stop line, and the offset of s = 0 on it.
    body_path: Vec<Vec2>,
    lead_in: f64,
    zone_entry: f64,
    zone_exit: f64,
    clear_distance: f64,
    turn_speed: f64,
    /// Safe-to-go intervals, s; `None`: decide by geometry.
    labels: Option<Vec<(f64, f64)>>,
    window: (f64, f64),
    // Episode state.
    t0: f64,
    step: u32,
    go_step: Option<u32>,
    done: bool,
    crossed_in: Option<f64>,
    scene: Scene,
    obs: Grid,
}

impl RecordedIntersection {
    /// Prepares `recording` for replay under `params`.
    pub fn new(
        recording: &Recording,
        params: SimParams,
    ) -> Result<RecordedIntersection, RecordedError> {
        params.validate()?;
        recording.fits(&params)?;
        let info = &recording.info;
        let frame = ego_frame(info);
        let layout = layout(info, &params);
        let (ego_path, zone) = (&layout.ego_path, &layout.junction);
        let total = length(ego_path);
        let samples: Vec<f64> = (0..=(total * 20.0) as usize)
            .map(|i| i as f64 / 20.0)
            .collect();
        let in_zone: Vec<f64> = samples
            .iter()
            .copied()
            .filter(|s| inside(zone, point_at(ego_path, *s)))
            .collect();
        let (Some(&zone_entry), Some(&zone_exit)) = (in_zone.first(), in_zone.last()) else {
            return Err(RecordedError::NoConflict {
                file: recording.file.clone(),
            });
        };
        let turn_speed = info
            .turn_speed
            .unwrap_or(params.ego_max_speed)
            .min(params.ego_max_speed);
        let tracks: Vec<LocalTrack> = recording
            .tracks
            .iter()
            .map(|t| LocalTrack {
                id: t.id.clone(),
                length: t.length,
                width: t.width,
                samples: t
                    .samples
                    .iter()
                    .map(|s| Sample {
                        t: s.t,
                        pos: frame.to_local(s.pos),
                        speed: s.speed,
                        heading_deg: frame.to_local_angle(s.heading_deg),
                    })
                    .collect(),
            })
            .collect();
        let needed = params.max_steps as f64 * params.step_length;
        let alive = alive_index(&tracks, recording.start);
        let lead_in = EGO_LENGTH + 1.0;
        let mut body_path = vec![Vec2::new(0.0, -lead_in)];
        body_path.extend(ego_path.iter().copied());
        let labels = info.labels.as_ref().map(|l| {
            l.iter()
                .map(|[a, z]| (*a as f64 / 1000.0, *z as f64 / 1000.0))
                .collect()
        });
        Ok(RecordedIntersection {
            name: recording.name.clone(),
            tracks,
            alive,
            start: recording.start,
            max_gap: 1.5 * recording.frame_interval,
            body_path,
            lead_in,
            zone_entry,
            zone_exit,
            clear_distance: zone_exit + EGO_LENGTH + params.clear_margin,
            turn_speed,
            labels,
            window: (recording.start, recording.end - needed),
            layout,
            t0: recording.start,
            step: 0,
            go_step: None,
            done: true,
            crossed_in: None,
            scene: Scene::default(),
            obs: Grid::from_cars(&[], 1.0),
            params,
        })
    }

    /// The recording's name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The recording time of the current decision, s.
    pub fn time(&self) -> f64 {
        self.t0 + self.step as f64 * self.params.step_length
    }

    /// The times an episode can start at, s.
    pub fn window(&self) -> (f64, f64) {
        self.window
    }

    /// Each track's recorded positions from recording time `t0` to `t1`, s,
    /// in the ego frame: one line per track with two or more samples there,
    /// in track order (what `--render-tracks` draws). Dropouts are bridged.
    pub fn track_lines(&self, t0: f64, t1: f64) -> Vec<Vec<Vec2>> {
        self.track_lines_where(t0, t1, |_| true)
    }

    /// `track_lines` of the tracks whose id `keep` accepts.
    pub fn track_lines_where(
        &self,
        t0: f64,
        t1: f64,
        keep: impl Fn(&str) -> bool,
    ) -> Vec<Vec<Vec2>> {
        self.tracks
            .iter()
            .filter(|tr| keep(&tr.id))
            .map(|tr| {
                tr.samples
                    .iter()
                    .filter(|s| (t0..=t1).contains(&s.t))
                    .map(|s| s.pos)
                    .collect::<Vec<_>>()
            })
            .filter(|line| line.len() > 1)
            .collect()
    }

    /// The tracks that may be alive at `t`.
    fn near(&self, t: f64) -> impl Iterator<Item = &LocalTrack> {
        let bucket = ((t - self.start).max(0.0) as usize).min(self.alive.len().saturating_sub(1));
        self.alive
            .get(bucket)
            .into_iter()
            .flatten()
            .map(|&i| &self.tracks[i])
    }

    fn observe(&mut self) {
        let t = self.time();
        let cars: Vec<Car> = self
            .near(t)
            .filter_map(|tr| {
                tr.at(t, Some(self.max_gap)).map(|s| Car {
                    id: tr.id.clone(),
                    pos: s.pos,
                    speed: s.speed,
                    heading_deg: s.heading_deg,
                    size: Some((tr.length, tr.width)),
                })
            })
            .collect();
        self.obs = Grid::from_cars(&cars, self.params.speed_limit);
        self.scene = Scene {
            cars,
            step: self.step,
        };
    }

    /// The ego's footprint with its front bumper `s` m along its path.
    fn ego_footprint(&self, s: f64) -> Footprint {
        let c = s + self.lead_in - EGO_LENGTH / 2.0;
        let dir = point_at(&self.body_path, c + 0.5).sub(point_at(&self.body_path, c - 0.5));
        Footprint {
            centre: point_at(&self.body_path, c),
            heading_deg: dir.angle_deg(),
            length: EGO_LENGTH,
            width: 2.0 * EGO_HALF_WIDTH,
        }
    }

    fn collides(&self, t: f64, s: f64) -> bool {
        let ego = self.ego_footprint(s);
        self.near(t).any(|tr| {
            tr.at(t, None).is_some_and(|x| {
                let car = Footprint {
                    centre: x.pos,
                    heading_deg: x.heading_deg,
                    length: tr.length,
                    width: tr.width,
                };
                car.centre.sub(ego.centre).norm() < 12.0 && ego.overlaps(&car)
            })
        })
    }

    /// Whether the labels call going at `t` safe (`None` without labels).
    fn labelled_safe(&self, t: f64) -> Option<bool> {
        self.labels
            .as_ref()
            .map(|l| l.iter().any(|(a, z)| *a <= t && t <= *z))
    }

    /// Drives from a go at the recording time `t_go`, with `steps_left`
    /// steps before the cap: the outcome and the steps it took. With
    /// `by_geometry` the labels are ignored.
    fn drive_from(&self, t_go: f64, steps_left: u32, by_geometry: bool) -> (Outcome, u32) {
        let p = &self.params;
        let dt = p.step_length;
        let safe = if by_geometry {
            None
        } else {
            self.labelled_safe(t_go)
        };
        let (mut speed, mut odometer) = (0.0f64, 0.0f64);
        for step in 1..=steps_left {
            let cap = if odometer < self.zone_exit {
                self.turn_speed
            } else {
                p.ego_max_speed
            };
            speed = (speed + p.ego_accel * dt).min(cap);
            let before = odometer;
            odometer += speed * dt;
            match safe {
                Some(false) if odometer >= self.zone_entry => return (Outcome::Collision, step),
                Some(_) => {}
                None => {
                    for k in 1..=SUBSTEPS {
                        let u = k as f64 / SUBSTEPS as f64;
                        let t = t_go + (step as f64 - 1.0 + u) * dt;
                        if self.collides(t, before + (odometer - before) * u) {
                            return (Outcome::Collision, step);
                        }
                    }
                }
            }
            if odometer >= self.clear_distance {
                return (Outcome::Success, step);
            }
        }
        (Outcome::Timeout, steps_left)
    }

    /// Whether going at recording time `t` clears the zone without touching
    /// a recorded car, ignoring labels and the step cap (how `xfer record`
    /// labels its recordings from the noise-free tracks).
    pub fn safe_by_geometry(&self, t: f64) -> bool {
        self.drive_from(t, 10_000, true).0 == Outcome::Success
    }

    fn finish(&mut self, outcome: Outcome, reward: f64, steps: u32) -> Step {
        self.done = true;
        let terminal = self.params.terminal_reward(outcome);
        if outcome == Outcome::Success {
            let go = self.go_step.unwrap_or(self.step);
            self.crossed_in = Some((self.step - go) as f64 * self.params.step_length);
        }
        Step {
            obs: self.obs.clone(),
            reward: reward + terminal,
            steps,
            outcome: Some(outcome),
        }
    }
}

impl Env for RecordedIntersection {
    fn reset(&mut self, episode_seed: u64) -> Result<Grid, EnvError> {
        let mut rng = Rng::new(episode_seed);
        self.t0 = self.window.0 + rng.uniform() * (self.window.1 - self.window.0);
        self.step = 0;
        self.go_step = None;
        self.done = false;
        self.crossed_in = None;
        self.observe();
        Ok(self.obs.clone())
    }

    fn step(&mut self, action: Action) -> Result<Step, EnvError> {
        if self.done {
            return Err(EpisodeOver.into());
        }
        let max = self.params.max_steps;
        match action {
            Action::Go => {
                self.go_step = Some(self.step);
                let (outcome, steps) = self.drive_from(self.time(), max - self.step, false);
                self.step += steps;
                self.observe();
                Ok(self.finish(outcome, steps as f64 * self.params.reward_step, steps))
            }
            Action::Wait(k) => {
                let steps = k.min(max - self.step);
                self.step += steps;
                self.observe();
                let reward = steps as f64 * self.params.reward_step;
                if self.step >= max {
                    return Ok(self.finish(Outcome::Timeout, reward, steps));
                }
                Ok(Step {
                    obs: self.obs.clone(),
                    reward,
                    steps,
                    outcome: None,
                })
            }
        }
    }

    fn scene(&self) -> &Scene {
        &self.scene
    }

    fn layout(&self) -> &Layout {
        &self.layout
    }

    fn time_to_cross(&self) -> Option<f64> {
        self.crossed_in
    }

    /// Episodes that start within one episode's span of each other may share
    /// cars; the recording's start window is cut into stretches of that span.
    fn traffic_block(&self) -> Option<u64> {
        let span = self.params.max_steps as f64 * self.params.step_length;
        Some(((self.t0 - self.window.0) / span).floor().max(0.0) as u64)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::observation::{COLS, ROWS};
    use crate::recording::{Bounds, IntersectionFile, Pose, Row};

    /// The ego waits at (0, -8) facing north; its path crosses an east-west
    /// road at y = 0. One car drives east along y = 0 at 10 m/s from x = -60
    /// at t = 0, so it is at the ego's path around t = 6 s.
    fn recording(labels: Option<Vec<[u64; 2]>>) -> Recording {
        let info = IntersectionFile {
            tracks: vec!["t.csv".into()],
            synthetic: true,
            source: String::new(),
            stop_line: Pose {
                x: 0.0,
                y: -8.0,
                psi_rad: std::f64::consts::FRAC_PI_2,
            },
            ego_path: vec![[0.0, -8.0], [0.0, 40.0]],
            conflict_zone: vec![[-4.0, -4.0], [4.0, -4.0], [4.0, 4.0], [-4.0, 4.0]],
            bounds: Bounds {
                x: [-200.0, 200.0],
                y: [-200.0, 200.0],
            },
            turn_speed: None,
            lanes: vec![vec![[-100.0, 0.0], [100.0, 0.0]]],
            labels,
            window: None,
            mask: vec![],
        };
        let rows: Vec<Row> = (0..=400)
            .map(|f| Row {
                track_id: "1".into(),
                frame_id: f,
                timestamp_ms: f * 100,
                agent_type: "car".into(),
                x: -60.0 + f as f64,
                y: 0.0,
                vx: 10.0,
                vy: 0.0,
                psi_rad: 0.0,
                length: 4.5,
                width: 1.8,
            })
            .filter(|r| r.x < 199.0 && !(200..210).contains(&r.frame_id))
            .collect();
        Recording::from_rows("t".into(), "t.yaml".into(), "x".into(), info, &rows)
    }

    #[test]
    fn going_into_the_car_collides_and_going_after_it_succeeds() {
        let r = RecordedIntersection::new(&recording(None), SimParams::default()).unwrap();
        // The ego reaches y = 0 (8 m) after ~2.5 s; the car is there at 6 s.
        assert!(!r.safe_by_geometry(3.5));
        assert!(r.safe_by_geometry(7.5));
        assert!(r.safe_by_geometry(0.0));
    }

    #[test]
    fn the_speed_channel_stays_below_the_recordings_fastest_speed() {
        let rec = recording(None);
        assert_eq!(fastest_speed(&rec), 10.0);
        let params = SimParams::default();
        let max = crate::observation::speed_channel_max(fastest_speed(&rec), params.speed_limit);
        let mut r = RecordedIntersection::new(&rec, params).unwrap();
        let mut seen = 0.0f32;
        for seed in 0..20 {
            let grid = r.reset(seed).unwrap();
            let speeds = &grid.values[ROWS * COLS..2 * ROWS * COLS];
            seen = speeds.iter().copied().fold(seen, f32::max);
        }
        assert!(seen > 0.0 && seen <= max, "{seen} against {max}");
    }

    #[test]
    fn labels_decide_when_given() {
        let r =
            RecordedIntersection::new(&recording(Some(vec![[3000, 4000]])), SimParams::default())
                .unwrap();
        assert_eq!(r.drive_from(3.5, 100, false).0, Outcome::Success);
        assert_eq!(r.drive_from(7.5, 100, false).0, Outcome::Collision);
        assert_eq!(r.drive_from(3.5, 100, true).0, Outcome::Collision);
    }

    #[test]
    fn episodes_depend_on_their_seed_and_dropouts_hide_the_car() {
        let mut r = RecordedIntersection::new(&recording(None), SimParams::default()).unwrap();
        let a = r.reset(5).unwrap();
        let t = r.time();
        r.reset(6).unwrap();
        assert_ne!(r.time(), t);
        assert_eq!(r.reset(5).unwrap(), a);
        // The track skips frames 200..210 (t = 20..21 s): unseen there.
        let tr = &r.tracks[0];
        assert!(tr.at(20.5, Some(r.max_gap)).is_none());
        assert!(tr.at(20.5, None).is_some());
        assert!(tr.at(19.85, Some(r.max_gap)).is_some());
    }

    #[test]
    fn the_time_index_finds_exactly_the_tracks_alive() {
        // Ten cars entering 2.3 s apart, each tracked for 7 s.
        let base = recording(None);
        let rows: Vec<Row> = (0..10u64)
            .flat_map(|car| {
                (0..70u64).map(move |f| {
                    let ms = 2300 * car + 100 * f + 100;
                    Row {
                        track_id: (car + 1).to_string(),
                        frame_id: ms / 100,
                        timestamp_ms: ms,
                        agent_type: "car".into(),
                        x: -60.0 + f as f64,
                        y: 0.0,
                        vx: 10.0,
                        vy: 0.0,
                        psi_rad: 0.0,
                        length: 4.5,
                        width: 1.8,
                    }
                })
            })
            .collect();
        let rec = Recording::from_rows(
            "t".into(),
            "t.yaml".into(),
            "x".into(),
            base.info.clone(),
            &rows,
        );
        let r = RecordedIntersection::new(
            &rec,
            SimParams {
                max_steps: 20,
                ..SimParams::default()
            },
        )
        .unwrap();
        assert_eq!(r.tracks.len(), 10);
        for i in 0..300 {
            let t = i as f64 * 0.0937;
            let all: Vec<&str> = r
                .tracks
                .iter()
                .filter(|tr| tr.at(t, None).is_some())
                .map(|tr| tr.id.as_str())
                .collect();
            let near: Vec<&str> = r
                .near(t)
                .filter(|tr| tr.at(t, None).is_some())
                .map(|tr| tr.id.as_str())
                .collect();
            assert_eq!(all, near, "at {t}");
            assert!(r.near(t).count() <= 5, "the index should narrow the search");
        }
    }

    #[test]
    fn waiting_runs_into_the_cap() {
        let p = SimParams {
            max_steps: 10,
            ..SimParams::default()
        };
        let mut r = RecordedIntersection::new(&recording(None), p).unwrap();
        r.reset(1).unwrap();
        let s = r.step(Action::Wait(8)).unwrap();
        assert_eq!((s.steps, s.outcome), (8, None));
        let s = r.step(Action::Wait(8)).unwrap();
        assert_eq!((s.steps, s.outcome), (2, Some(Outcome::Timeout)));
        assert!(r.step(Action::Go).is_err());
    }
}
