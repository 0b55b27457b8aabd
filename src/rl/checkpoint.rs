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
enum Bad {
    Malformed(String),
    Inconsistent(String),
}

impl From<String> for Bad {
    fn from(s: String) -> Bad {
        Bad::Malformed(s)
    }
}

fn finite(values: &[f32]) -> bool {
    values.iter().all(|v| v.is_finite())
}

fn decode(body: &[u8], version: u32) -> Result<Trainer, Bad> {
    let bad = |s: String| Err(Bad::Inconsistent(s));
    let mut d = Dec { buf: body, at: 0 };
    let mut meta: Meta =
        serde_yaml::from_slice(d.bytes()?).map_err(|e| format!("metadata: {e}"))?;
    if version == 2 {
        // Before format 3 every run took its gradient steps on tch.
        meta.config.backend = Backend::Tch;
    }
    // Checked before anything is sized or set by them (Trainer::new sets the thread count).
    if let Err(e) = meta.config.validate() {
        return bad(format!("its DQN settings are invalid: {e}"));
    }
    if let Err(e) = meta.sim.validate() {
        return bad(format!(
            "its simulation parameters are invalid: {}",
            e.to_string().replace('\n', " ")
        ));
    }
    if meta.task.is_empty() {
        return bad("its task is empty".into());
    }
    if meta.episodes != meta.iteration || meta.decisions < meta.episodes {
        return bad(format!(
            "its counters disagree: iteration {}, episodes {} (must equal the iteration), decisions {} (at least one per episode)",
            meta.iteration, meta.episodes, meta.decisions
        ));
    }
    let weights = d.tensors()?;
    let sq = d.tensors()?;
    let explore = d.rng()?;
    let sampler = d.rng()?;
    let capacity = d.u64()?;
    let next = d.u64()?;
    let n = d.len("transition")?;
    let mut items = Vec::with_capacity(n);
    for _ in 0..n {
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
        items.push(Transition { cells, action, ret });
    }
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
    let mut curve = Vec::with_capacity(points);
    for _ in 0..points {
        let task = String::from_utf8(d.bytes()?.to_vec())
            .map_err(|_| "curve task name is not UTF-8".to_string())?;
        curve.push(CurvePoint {
            task,
            iteration: d.u64()?,
            episodes: d.u64()?,
            successes: d.u64()?,
            collisions: d.u64()?,
            timeouts: d.u64()?,
            mean_time_to_cross: Some(d.f64()?).filter(|v| !v.is_nan()),
        });
    }
    if d.at != body.len() {
        return Err(Bad::Malformed(format!(
            "{} bytes left over after the last field",
            body.len() - d.at
        )));
    }

    // The decoded state against the settings and itself, then the network.
    if explore.state() == [0; 4] || sampler.state() == [0; 4] {
        return bad("a random-number generator state is all zeros".into());
    }
    if capacity != meta.config.replay_capacity as u64 {
        return bad(format!(
            "its replay capacity {capacity} differs from its `replay_capacity` setting {}",
            meta.config.replay_capacity
        ));
    }
    let len = items.len() as u64;
    if len > capacity {
        return bad(format!(
            "its replay holds {len} transitions, over its capacity {capacity}"
        ));
    }
    if (len < capacity && next != 0) || (len == capacity && next >= capacity) {
        return bad(format!(
            "its replay's next index {next} is beyond its {len} transitions (capacity {capacity})"
        ));
    }
    if len > meta.decisions {
        return bad(format!(
            "its replay holds {len} transitions, more than the {} decisions taken",
            meta.decisions
        ));
    }
    let cells = (ROWS * COLS) as u16;
    for (i, tr) in items.iter().enumerate() {
        if tr.action as usize >= Action::ALL.len() {
            return bad(format!(
                "replay transition {i} has action {}, there are {}",
                tr.action,
                Action::ALL.len()
            ));
        }
        if !tr.ret.is_finite() {
            return bad(format!(
                "replay transition {i} has a return that is not finite"
            ));
        }
        if tr.cells.len() > cells as usize {
            return bad(format!(
                "replay transition {i} has {} cells, the grid has {cells}",
                tr.cells.len()
            ));
        }
        if let Some(c) = tr
            .cells
            .iter()
            .find(|c| c.index >= cells || !c.speed.is_finite() || !c.heading.is_finite())
        {
            return bad(format!("replay transition {i} has a cell {} outside the {cells}-cell grid or with values that are not finite", c.index));
        }
    }
    if recent.len() > RECENT || recent.len() as u64 > meta.episodes {
        return bad(format!(
            "it keeps {} recent outcomes, more than {RECENT} or than its {} episodes",
            recent.len(),
            meta.episodes
        ));
    }
    for (i, p) in curve.iter().enumerate() {
        let counted = p
            .successes
            .checked_add(p.collisions)
            .and_then(|n| n.checked_add(p.timeouts));
        if p.task.is_empty()
            || p.iteration > meta.iteration
            || p.episodes == 0
            || counted != Some(p.episodes)
            || (i > 0 && curve[i - 1].iteration > p.iteration)
        {
            return bad(format!(
                "curve point {i} (task `{}`, iteration {}, {} episodes: {} successes, {} collisions, {} timeouts) does not fit a run at iteration {}",
                p.task, p.iteration, p.episodes, p.successes, p.collisions, p.timeouts, meta.iteration
            ));
        }
    }

    let mut t = Trainer::new(meta.task, meta.sim, meta.config, meta.seed);
    let params: Vec<(String, Vec<i64>)> =
        NAMES.iter().map(|n| n.to_string()).zip(shapes()).collect();
    for (what, tensors) in [("weight", &weights), ("optimizer", &sq)] {
        if tensors.len() != params.len() {
            return bad(format!(
                "{} {what} tensors, the network has {} parameters",
                tensors.len(),
                params.len()
            ));
        }
        for ((name, shape), (tname, tshape, values)) in params.iter().zip(tensors.iter()) {
            if name != tname || shape != tshape {
                return bad(format!("{what} tensor `{tname}` {tshape:?} does not fit the network's `{name}` {shape:?}"));
            }
            if !finite(values) {
                return bad(format!(
                    "{what} tensor `{tname}` holds values that are not finite"
                ));
            }
            if what == "optimizer" && values.iter().any(|v| *v < 0.0) {
                return bad(format!(
                    "optimizer tensor `{tname}` holds negative squared-gradient averages"
                ));
            }
        }
    }
    t.init = meta.init;
    t.iteration = meta.iteration;
    t.episodes = meta.episodes;
    t.decisions = meta.decisions;
    t.net.import(&weights).map_err(Bad::Inconsistent)?;
    t.opt.square_avg =
        layout::from_tch(&Params::<Tch>::from_named(&sq).map_err(Bad::Inconsistent)?);
    t.explore = explore;
    t.sampler = sampler;
    t.replay = ReplayBuffer {
        capacity: capacity as usize,
        items,
        next: next as usize,
    };
    t.recent = recent;
    t.curve = curve;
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
