//! Checkpoints: the complete state of a training run — weights, optimizer
//! state, replay buffer, every RNG state, counters and the learning curve —
//! as the body (little-endian) of a checkpoint file. The file's envelope
//! (magic, version, length, SHA-256), its atomic write, its verification
//! before any of the body is read, and its name are the core's
//! (`xfer_core::rl::checkpoint_file`): a truncated or corrupt file is
//! refused, never half-loaded. After decoding, the state is checked
//! against itself, the network and its DQN settings (tensor names, shapes and
//! finiteness, optimizer state, replay ring indices, capacity, actions and
//! cells, counters, RNG states, curve points), so a file whose hash is intact
//! but whose content is inconsistent is refused with what is wrong, before
//! any of it is used. Every refusal is bad input: exit code 2.
use std::collections::VecDeque;
use std::path::Path;

use super::arch::{shapes, Params, Tch, NAMES};
use super::config::{Backend, DqnConfig};
use super::dqn::RECENT;
use super::dqn::{CurvePoint, Trainer};
use super::layout;
use super::replay::{Cell, ReplayBuffer, Transition};
use crate::rl::checkpoint_file;
pub use crate::rl::checkpoint_file::{verify, CheckpointError, FORMAT, OLDEST};
use crate::rng::Rng;
use crate::sim::observation::{COLS, ROWS};
use crate::sim::{Action, Outcome, SimParams};

/// Identity and counters, stored as YAML inside the body.
#[derive(serde::Serialize, serde::Deserialize)]
struct Meta {
    task: String,
    sim: SimParams,
    config: DqnConfig,
    seed: u64,
    init: Option<String>,
    iteration: u64,
    episodes: u64,
    decisions: u64,
}

#[derive(Default)]
struct Enc(Vec<u8>);

impl Enc {
    fn u8(&mut self, v: u8) {
        self.0.push(v);
    }
    fn u16(&mut self, v: u16) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn u64(&mut self, v: u64) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn f32(&mut self, v: f32) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn f64(&mut self, v: f64) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn bytes(&mut self, v: &[u8]) {
        self.u64(v.len() as u64);
        self.0.extend_from_slice(v);
    }
    fn tensors(&mut self, ts: &[(String, Vec<i64>, Vec<f32>)]) {
        self.u64(ts.len() as u64);
        for (name, shape, values) in ts {
            self.bytes(name.as_bytes());
            self.u64(shape.len() as u64);
            for d in shape {
                self.u64(*d as u64);
            }
            self.u64(values.len() as u64);
            for v in values {
                self.f32(*v);
            }
        }
    }
}

struct Dec<'a> {
    buf: &'a [u8],
    at: usize,
}

/// A tensor as stored: its name, shape and values.
type NamedTensor = (String, Vec<i64>, Vec<f32>);

impl<'a> Dec<'a> {
    fn take(&mut self, n: usize) -> Result<&'a [u8], String> {
        let end = self
            .at
            .checked_add(n)
            .filter(|e| *e <= self.buf.len())
            .ok_or("unexpected end of body")?;
        let s = &self.buf[self.at..end];
        self.at = end;
        Ok(s)
    }
    fn u8(&mut self) -> Result<u8, String> {
        Ok(self.take(1)?[0])
    }
    fn u16(&mut self) -> Result<u16, String> {
        Ok(u16::from_le_bytes(self.take(2)?.try_into().unwrap()))
    }
    fn u64(&mut self) -> Result<u64, String> {
        Ok(u64::from_le_bytes(self.take(8)?.try_into().unwrap()))
    }
    fn f32(&mut self) -> Result<f32, String> {
        Ok(f32::from_le_bytes(self.take(4)?.try_into().unwrap()))
    }
    fn f64(&mut self) -> Result<f64, String> {
        Ok(f64::from_le_bytes(self.take(8)?.try_into().unwrap()))
    }
    fn len(&mut self, what: &str) -> Result<usize, String> {
        let n = self.u64()? as usize;
        if n > self.buf.len() - self.at {
            return Err(format!("implausible {what} count {n}"));
        }
        Ok(n)
    }
    fn bytes(&mut self) -> Result<&'a [u8], String> {
        let n = self.len("byte")?;
        self.take(n)
    }
    fn tensors(&mut self) -> Result<Vec<NamedTensor>, String> {
        let n = self.len("tensor")?;
        let mut out = Vec::with_capacity(n);
        for _ in 0..n {
            let name = String::from_utf8(self.bytes()?.to_vec()).map_err(|e| e.to_string())?;
            let dims = self.len("dimension")?;
            let shape = (0..dims)
                .map(|_| {
                    self.u64().and_then(|d| {
                        i64::try_from(d)
                            .map_err(|_| format!("tensor `{name}` has a dimension of {d}"))
                    })
                })
                .collect::<Result<Vec<_>, _>>()?;
            let count = self.len("value")?;
            let size = shape.iter().try_fold(1u64, |n, d| n.checked_mul(*d as u64));
            if size != Some(count as u64) {
                return Err(format!(
                    "tensor `{name}` has {count} values for shape {shape:?}"
                ));
            }
            let values = (0..count)
                .map(|_| self.f32())
                .collect::<Result<Vec<_>, _>>()?;
            out.push((name, shape, values));
        }
        Ok(out)
    }
    fn rng(&mut self) -> Result<Rng, String> {
        Ok(Rng::from_state([
            self.u64()?,
            self.u64()?,
            self.u64()?,
            self.u64()?,
        ]))
    }
}

fn outcome_code(o: Outcome) -> u8 {
    match o {
        Outcome::Success => 0,
        Outcome::Collision => 1,
        Outcome::Timeout => 2,
    }
}

fn encode(t: &Trainer) -> Vec<u8> {
    let mut e = Enc::default();
    let meta = Meta {
        task: t.task.clone(),
        sim: t.sim.clone(),
        config: t.config.clone(),
        seed: t.seed,
        init: t.init.clone(),
        iteration: t.iteration,
        episodes: t.episodes,
        decisions: t.decisions,
    };
    e.bytes(
        serde_yaml::to_string(&meta)
            .expect("meta serialises")
            .as_bytes(),
    );
    e.tensors(&t.net.export());
    e.tensors(&layout::to_tch(&t.opt.square_avg).named());
    for r in [&t.explore, &t.sampler] {
        for w in r.state() {
            e.u64(w);
        }
    }
    e.u64(t.replay.capacity as u64);
    e.u64(t.replay.next as u64);
    e.u64(t.replay.items.len() as u64);
    for tr in &t.replay.items {
        e.u8(tr.action);
        e.f32(tr.ret);
        e.u16(tr.cells.len() as u16);
        for c in &tr.cells {
            e.u16(c.index);
            e.f32(c.speed);
            e.f32(c.heading);
        }
    }
    e.bytes(
        &t.recent
            .iter()
            .map(|o| outcome_code(*o))
            .collect::<Vec<_>>(),
    );
    e.u64(t.curve.len() as u64);
    for p in &t.curve {
        e.bytes(p.task.as_bytes());
        for v in [
            p.iteration,
            p.episodes,
            p.successes,
            p.collisions,
            p.timeouts,
        ] {
            e.u64(v);
        }
        // NaN for none, as every checkpoint format has stored it.
        e.f64(p.mean_time_to_cross.unwrap_or(f64::NAN));
    }
    e.0
}

/// Why a body cannot be used: it does not decode, or it decodes to an inconsistent state.
#[derive(Debug)]
enum Bad {
    Malformed(String),
    Inconsistent(String),
}

impl From<String> for Bad {
    fn from(s: String) -> Bad {
        Bad::Malformed(s)
    }
}

/// A body's state after its metadata, read field by field and not yet
/// checked. The replay's counters stay as stored (`u64`) until checked.
struct State {
    weights: Vec<NamedTensor>,
    square_avg: Vec<NamedTensor>,
    explore: Rng,
    sampler: Rng,
    capacity: u64,
    next: u64,
    items: Vec<Transition>,
    recent: VecDeque<Outcome>,
    curve: Vec<CurvePoint>,
}

/// Reads a body, checks it and builds the run it holds. The metadata is
/// checked before anything is sized or set by it (`Trainer::new` sets the
/// thread count), the rest after the whole body has been read.
fn decode(body: &[u8], version: u32) -> Result<Trainer, Bad> {
    let mut d = Dec { buf: body, at: 0 };
    let meta = read_meta(&mut d, version)?;
    check_meta(&meta).map_err(Bad::Inconsistent)?;
    let state = read_state(&mut d)?;
    if d.at != body.len() {
        return Err(Bad::Malformed(format!(
            "{} bytes left over after the last field",
            body.len() - d.at
        )));
    }
    check_state(&state, &meta).map_err(Bad::Inconsistent)?;
    build(meta, state).map_err(Bad::Inconsistent)
}

fn read_meta(d: &mut Dec, version: u32) -> Result<Meta, String> {
    let mut meta: Meta =
        serde_yaml::from_slice(d.bytes()?).map_err(|e| format!("metadata: {e}"))?;
    if version == 2 {
        // Before format 3 every run took its gradient steps on tch.
        meta.config.backend = Backend::Tch;
    }
    Ok(meta)
}

fn read_state(d: &mut Dec) -> Result<State, String> {
    let weights = d.tensors()?;
    let square_avg = d.tensors()?;
    let explore = d.rng()?;
    let sampler = d.rng()?;
    let capacity = d.u64()?;
    let next = d.u64()?;
    let n = d.len("transition")?;
    let items = (0..n)
        .map(|_| read_transition(d))
        .collect::<Result<Vec<_>, _>>()?;
    let recent = d
        .bytes()?
        .iter()
        .map(|b| match b {
            0 => Ok(Outcome::Success),
            1 => Ok(Outcome::Collision),
            2 => Ok(Outcome::Timeout),
            x => Err(format!("unknown outcome code {x}")),
        })
        .collect::<Result<VecDeque<_>, _>>()?;
    let points = d.len("curve point")?;
    let curve = (0..points)
        .map(|_| read_curve_point(d))
        .collect::<Result<Vec<_>, _>>()?;
    Ok(State {
        weights,
        square_avg,
        explore,
        sampler,
        capacity,
        next,
        items,
        recent,
        curve,
    })
}

fn read_transition(d: &mut Dec) -> Result<Transition, String> {
    let action = d.u8()?;
    let ret = d.f32()?;
    let k = d.u16()? as usize;
    let cells = (0..k)
        .map(|_| {
            Ok(Cell {
                index: d.u16()?,
                speed: d.f32()?,
                heading: d.f32()?,
            })
        })
        .collect::<Result<Vec<_>, String>>()?;
    Ok(Transition { cells, action, ret })
}

fn read_curve_point(d: &mut Dec) -> Result<CurvePoint, String> {
    let task = String::from_utf8(d.bytes()?.to_vec())
        .map_err(|_| "curve task name is not UTF-8".to_string())?;
    Ok(CurvePoint {
        task,
        iteration: d.u64()?,
        episodes: d.u64()?,
        successes: d.u64()?,
        collisions: d.u64()?,
        timeouts: d.u64()?,
        mean_time_to_cross: Some(d.f64()?).filter(|v| !v.is_nan()),
    })
}

/// The identity and counters: valid settings, a task, and counters that
/// agree (one episode per iteration, at least one decision per episode).
fn check_meta(meta: &Meta) -> Result<(), String> {
    if let Err(e) = meta.config.validate() {
        return Err(format!("its DQN settings are invalid: {e}"));
    }
    if let Err(e) = meta.sim.validate() {
        return Err(format!(
            "its simulation parameters are invalid: {}",
            e.to_string().replace('\n', " ")
        ));
    }
    if meta.task.is_empty() {
        return Err("its task is empty".into());
    }
    if meta.episodes != meta.iteration || meta.decisions < meta.episodes {
        return Err(format!(
            "its counters disagree: iteration {}, episodes {} (must equal the iteration), decisions {} (at least one per episode)",
            meta.iteration, meta.episodes, meta.decisions
        ));
    }
    Ok(())
}

/// The state against the settings and counters in `meta`, and against itself.
fn check_state(s: &State, meta: &Meta) -> Result<(), String> {
    if s.explore.state() == [0; 4] || s.sampler.state() == [0; 4] {
        return Err("a random-number generator state is all zeros".into());
    }
    check_replay(s, meta)?;
    for (i, tr) in s.items.iter().enumerate() {
        check_transition(i, tr)?;
    }
    if s.recent.len() > RECENT || s.recent.len() as u64 > meta.episodes {
        return Err(format!(
            "it keeps {} recent outcomes, more than {RECENT} or than its {} episodes",
            s.recent.len(),
            meta.episodes
        ));
    }
    check_curve(&s.curve, meta.iteration)?;
    check_tensors("weight", &s.weights)?;
    check_tensors("optimizer", &s.square_avg)
}

/// The replay ring: its capacity is the setting's, it holds no more than
/// that or than the decisions taken, and its next index is where a ring of
/// that length puts it.
fn check_replay(s: &State, meta: &Meta) -> Result<(), String> {
    let (capacity, next, len) = (s.capacity, s.next, s.items.len() as u64);
    if capacity != meta.config.replay_capacity as u64 {
        return Err(format!(
            "its replay capacity {capacity} differs from its `replay_capacity` setting {}",
            meta.config.replay_capacity
        ));
    }
    if len > capacity {
        return Err(format!(
            "its replay holds {len} transitions, over its capacity {capacity}"
        ));
    }
    if (len < capacity && next != 0) || (len == capacity && next >= capacity) {
        return Err(format!(
            "its replay's next index {next} is beyond its {len} transitions (capacity {capacity})"
        ));
    }
    if len > meta.decisions {
        return Err(format!(
            "its replay holds {len} transitions, more than the {} decisions taken",
            meta.decisions
        ));
    }
    Ok(())
}

/// One stored transition: a known action, a finite return, and cells inside the grid.
fn check_transition(i: usize, tr: &Transition) -> Result<(), String> {
    let cells = (ROWS * COLS) as u16;
    if tr.action as usize >= Action::ALL.len() {
        return Err(format!(
            "replay transition {i} has action {}, there are {}",
            tr.action,
            Action::ALL.len()
        ));
    }
    if !tr.ret.is_finite() {
        return Err(format!(
            "replay transition {i} has a return that is not finite"
        ));
    }
    if tr.cells.len() > cells as usize {
        return Err(format!(
            "replay transition {i} has {} cells, the grid has {cells}",
            tr.cells.len()
        ));
    }
    if let Some(c) = tr
        .cells
        .iter()
        .find(|c| c.index >= cells || !c.speed.is_finite() || !c.heading.is_finite())
    {
        return Err(format!("replay transition {i} has a cell {} outside the {cells}-cell grid or with values that are not finite", c.index));
    }
    Ok(())
}

/// Curve points of a run at `iteration`: named, counted, in order, none after it.
fn check_curve(curve: &[CurvePoint], iteration: u64) -> Result<(), String> {
    for (i, p) in curve.iter().enumerate() {
        let counted = p
            .successes
            .checked_add(p.collisions)
            .and_then(|n| n.checked_add(p.timeouts));
        if p.task.is_empty()
            || p.iteration > iteration
            || p.episodes == 0
            || counted != Some(p.episodes)
            || (i > 0 && curve[i - 1].iteration > p.iteration)
        {
            return Err(format!(
                "curve point {i} (task `{}`, iteration {}, {} episodes: {} successes, {} collisions, {} timeouts) does not fit a run at iteration {iteration}",
                p.task, p.iteration, p.episodes, p.successes, p.collisions, p.timeouts
            ));
        }
    }
    Ok(())
}

/// Weight or optimizer tensors: the network's names and shapes, in its
/// order, with finite values (and no negative squared-gradient average).
fn check_tensors(what: &str, tensors: &[NamedTensor]) -> Result<(), String> {
    let params: Vec<(&str, Vec<i64>)> = NAMES.iter().copied().zip(shapes()).collect();
    if tensors.len() != params.len() {
        return Err(format!(
            "{} {what} tensors, the network has {} parameters",
            tensors.len(),
            params.len()
        ));
    }
    for ((name, shape), (tname, tshape, values)) in params.iter().zip(tensors) {
        if *name != tname.as_str() || shape != tshape {
            return Err(format!(
                "{what} tensor `{tname}` {tshape:?} does not fit the network's `{name}` {shape:?}"
            ));
        }
        if !values.iter().all(|v| v.is_finite()) {
            return Err(format!(
                "{what} tensor `{tname}` holds values that are not finite"
            ));
        }
        if what == "optimizer" && values.iter().any(|v| *v < 0.0) {
            return Err(format!(
                "optimizer tensor `{tname}` holds negative squared-gradient averages"
            ));
        }
    }
    Ok(())
}

/// The run a checked body holds.
fn build(meta: Meta, s: State) -> Result<Trainer, String> {
    let mut t = Trainer::new(meta.task, meta.sim, meta.config, meta.seed);
    t.init = meta.init;
    t.iteration = meta.iteration;
    t.episodes = meta.episodes;
    t.decisions = meta.decisions;
    t.net.import(&s.weights)?;
    t.opt.square_avg = layout::from_tch(&Params::<Tch>::from_named(&s.square_avg)?);
    t.explore = s.explore;
    t.sampler = s.sampler;
    t.replay = ReplayBuffer {
        capacity: s.capacity as usize,
        items: s.items,
        next: s.next as usize,
    };
    t.recent = s.recent;
    t.curve = s.curve;
    Ok(t)
}

/// Writes `t` to `path` atomically; returns the content hash.
pub fn save(t: &Trainer, path: &Path) -> Result<String, CheckpointError> {
    checkpoint_file::write(&encode(t), path)
}

/// Reads and verifies a checkpoint; returns the run and its content hash.
pub fn load(path: &Path) -> Result<(Trainer, String), CheckpointError> {
    let (body, hash, version) = checkpoint_file::read_verified(path)?;
    let t = decode(&body, version).map_err(|b| match b {
        Bad::Malformed(what) => CheckpointError::Malformed {
            path: path.to_owned(),
            what,
        },
        Bad::Inconsistent(what) => CheckpointError::Inconsistent {
            path: path.to_owned(),
            what,
        },
    })?;
    Ok((t, hash))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn meta(iteration: u64, decisions: u64) -> Meta {
        Meta {
            task: "right".into(),
            sim: SimParams::default(),
            config: DqnConfig::default(),
            seed: 3,
            init: None,
            iteration,
            episodes: iteration,
            decisions,
        }
    }

    fn state(capacity: u64, next: u64, items: usize) -> State {
        let tr = Transition {
            cells: vec![],
            action: 0,
            ret: 0.5,
        };
        State {
            weights: vec![],
            square_avg: vec![],
            explore: Rng::new(1),
            sampler: Rng::new(2),
            capacity,
            next,
            items: vec![tr; items],
            recent: VecDeque::new(),
            curve: vec![],
        }
    }

    fn point(iteration: u64, successes: u64, episodes: u64) -> CurvePoint {
        CurvePoint {
            task: "right".into(),
            iteration,
            episodes,
            successes,
            collisions: 0,
            timeouts: episodes.saturating_sub(successes),
            mean_time_to_cross: None,
        }
    }

    fn fails(r: Result<(), String>, says: &str) {
        match r {
            Err(e) => assert!(e.contains(says), "`{e}` should say `{says}`"),
            Ok(()) => panic!("accepted; should say `{says}`"),
        }
    }

    #[test]
    fn a_fresh_run_decodes_to_the_same_bytes() {
        let t = Trainer::new("left".into(), SimParams::default(), DqnConfig::default(), 9);
        let body = encode(&t);
        let back = decode(&body, FORMAT).expect("decodes");
        assert_eq!(encode(&back), body);
    }

    #[test]
    fn a_short_or_long_body_is_malformed() {
        let t = Trainer::new("left".into(), SimParams::default(), DqnConfig::default(), 9);
        let body = encode(&t);
        match decode(&body[..body.len() - 1], FORMAT) {
            Err(Bad::Malformed(e)) => assert!(e.contains("unexpected end"), "{e}"),
            other => panic!("{other:?}"),
        }
        let mut long = body.clone();
        long.push(0);
        match decode(&long, FORMAT) {
            Err(Bad::Malformed(e)) => assert_eq!(e, "1 bytes left over after the last field"),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn counters_that_disagree_are_refused() {
        assert!(check_meta(&meta(10, 40)).is_ok());
        fails(check_meta(&meta(10, 9)), "counters disagree");
        let mut m = meta(10, 40);
        m.episodes = 11;
        fails(check_meta(&m), "episodes 11 (must equal the iteration)");
        m = meta(10, 40);
        m.task.clear();
        fails(check_meta(&m), "task is empty");
    }

    #[test]
    fn the_replay_ring_must_fit_its_settings_and_counters() {
        let cap = DqnConfig::default().replay_capacity as u64;
        let m = meta(10, 40);
        assert!(check_replay(&state(cap, 0, 5), &m).is_ok());
        fails(
            check_replay(&state(cap + 1, 0, 5), &m),
            "differs from its `replay_capacity`",
        );
        fails(
            check_replay(&state(cap, 1, 5), &m),
            "next index 1 is beyond its 5",
        );
        fails(
            check_replay(&state(cap, 0, 41), &m),
            "more than the 40 decisions",
        );
    }

    #[test]
    fn a_transition_outside_the_grid_is_refused() {
        let mut tr = Transition {
            cells: vec![Cell {
                index: 3,
                speed: 1.0,
                heading: 0.0,
            }],
            action: 1,
            ret: -0.1,
        };
        assert!(check_transition(0, &tr).is_ok());
        tr.cells[0].index = (ROWS * COLS) as u16;
        fails(check_transition(4, &tr), "transition 4 has a cell");
        tr.cells[0].index = 0;
        tr.action = Action::ALL.len() as u8;
        fails(check_transition(4, &tr), "has action");
        tr.action = 0;
        tr.ret = f32::NAN;
        fails(check_transition(4, &tr), "not finite");
    }

    #[test]
    fn curve_points_must_be_counted_in_order_and_not_ahead() {
        assert!(check_curve(&[point(0, 3, 10), point(10, 7, 10)], 10).is_ok());
        fails(
            check_curve(&[point(10, 7, 10), point(0, 3, 10)], 10),
            "curve point 1",
        );
        fails(check_curve(&[point(20, 7, 10)], 10), "at iteration 10");
        let mut p = point(5, 7, 10);
        p.timeouts = 0;
        fails(check_curve(&[p], 10), "curve point 0");
    }

    #[test]
    fn tensors_must_be_the_networks() {
        let good: Vec<NamedTensor> = NAMES
            .iter()
            .zip(shapes())
            .map(|(n, s)| {
                let count = s.iter().product::<i64>() as usize;
                (n.to_string(), s, vec![0.25; count])
            })
            .collect();
        assert!(check_tensors("optimizer", &good).is_ok());
        fails(check_tensors("weight", &good[1..]), "7 weight tensors");
        let mut renamed = good.clone();
        renamed[0].0 = "other".into();
        fails(
            check_tensors("weight", &renamed),
            "does not fit the network's",
        );
        let mut negative = good.clone();
        negative[2].2[0] = -1.0;
        assert!(check_tensors("weight", &negative).is_ok());
        fails(
            check_tensors("optimizer", &negative),
            "negative squared-gradient",
        );
        let mut nan = good;
        nan[7].2[0] = f32::NAN;
        fails(check_tensors("weight", &nan), "not finite");
    }
}
