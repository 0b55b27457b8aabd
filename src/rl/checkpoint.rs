//! Checkpoints: the complete state of a training run — weights, optimizer
//! state, replay buffer, every RNG state, counters and the learning curve —
//! in one file that is written atomically and verified on load.
//!
//! Layout: `XFERCKPT` magic, format version (u32), body length (u64), the
//! SHA-256 of the body, then the body (little-endian). Writing goes to a
//! temporary file in the same folder, is fsynced, renamed into place and
//! the folder fsynced, so a crash leaves either the old file or the new one.
//! Loading checks the magic, version, length and hash before decoding
//! anything: a truncated or corrupt file is refused, never half-loaded.
use std::collections::VecDeque;
use std::io::Write;
use std::path::{Path, PathBuf};

use sha2::{Digest, Sha256};

use super::dqn::{CurvePoint, DqnConfig, Trainer};
use super::replay::{Cell, Replay, Transition};
use super::rmsprop::RmsProp;
use crate::rng::Rng;
use crate::sim::{Outcome, SimParams};

const MAGIC: &[u8; 8] = b"XFERCKPT";
/// Format version; bump on any change to the body.
pub const FORMAT: u32 = 2;
const HEADER: usize = 8 + 4 + 8 + 32;

/// What can go wrong with a checkpoint file.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    #[error("cannot read checkpoint {path}: {source}")]
    Read { path: PathBuf, source: std::io::Error },
    #[error("cannot write checkpoint {path}: {source}")]
    Write { path: PathBuf, source: std::io::Error },
    #[error("{path} is not an xfer checkpoint (bad magic bytes)")]
    NotACheckpoint { path: PathBuf },
    #[error("{path} has checkpoint format {found}, this xfer reads format {FORMAT}\n  (hint: retrain, or use the xfer version that wrote it)")]
    Version { path: PathBuf, found: u32 },
    #[error("{path} is truncated: the body should be {expected} bytes, the file holds {found}\n  (hint: the write was interrupted; use an earlier checkpoint or retrain)")]
    Truncated { path: PathBuf, expected: u64, found: u64 },
    #[error("{path} is corrupt: its content hash does not match\n  (hint: the file was damaged after writing; use an earlier checkpoint or retrain)")]
    Corrupt { path: PathBuf },
    #[error("{path} is malformed: {what}")]
    Malformed { path: PathBuf, what: String },
}

/// The content hash of a checkpoint file's body, hex.
pub fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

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

impl<'a> Dec<'a> {
    fn take(&mut self, n: usize) -> Result<&'a [u8], String> {
        let end = self.at.checked_add(n).filter(|e| *e <= self.buf.len()).ok_or("unexpected end of body")?;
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
    fn tensors(&mut self) -> Result<Vec<(String, Vec<i64>, Vec<f32>)>, String> {
        let n = self.len("tensor")?;
        let mut out = Vec::with_capacity(n);
        for _ in 0..n {
            let name = String::from_utf8(self.bytes()?.to_vec()).map_err(|e| e.to_string())?;
            let dims = self.len("dimension")?;
            let shape = (0..dims).map(|_| self.u64().map(|d| d as i64)).collect::<Result<Vec<_>, _>>()?;
            let count = self.len("value")?;
            if shape.iter().product::<i64>() as usize != count {
                return Err(format!("tensor `{name}` has {count} values for shape {shape:?}"));
            }
            let values = (0..count).map(|_| self.f32()).collect::<Result<Vec<_>, _>>()?;
            out.push((name, shape, values));
        }
        Ok(out)
    }
    fn rng(&mut self) -> Result<Rng, String> {
        Ok(Rng::from_state([self.u64()?, self.u64()?, self.u64()?, self.u64()?]))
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
    e.bytes(serde_yaml::to_string(&meta).expect("meta serialises").as_bytes());
    e.tensors(&t.net.export());
    let names: Vec<String> = t.net.parameters().into_iter().map(|(n, _)| n).collect();
    let sq: Vec<(String, Vec<i64>, Vec<f32>)> = names
        .into_iter()
        .zip(&t.opt.square_avg)
        .map(|(n, s)| (n, s.size(), Vec::try_from(&s.flatten(0, -1)).expect("f32")))
        .collect();
    e.tensors(&sq);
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
    e.bytes(&t.recent.iter().map(|o| outcome_code(*o)).collect::<Vec<_>>());
    e.u64(t.curve.len() as u64);
    for p in &t.curve {
        e.bytes(p.task.as_bytes());
        for v in [p.iteration, p.episodes, p.successes, p.collisions, p.timeouts] {
            e.u64(v);
        }
        e.f64(p.mean_time_to_cross);
    }
    e.0
}

fn decode(body: &[u8]) -> Result<Trainer, String> {
    let mut d = Dec { buf: body, at: 0 };
    let meta: Meta = serde_yaml::from_slice(d.bytes()?).map_err(|e| format!("metadata: {e}"))?;
    let mut t = Trainer::new(meta.task, meta.sim, meta.config, meta.seed);
    t.init = meta.init;
    t.iteration = meta.iteration;
    t.episodes = meta.episodes;
    t.decisions = meta.decisions;
    t.net.import(&d.tensors()?)?;
    let sq = d.tensors()?;
    if sq.len() != t.opt.square_avg.len() {
        return Err("optimizer state does not match the network".into());
    }
    t.opt = RmsProp {
        square_avg: sq.iter().map(|w| tch::Tensor::from_slice(&w.2).reshape(w.1.as_slice())).collect(),
        ..t.opt
    };
    t.explore = d.rng()?;
    t.sampler = d.rng()?;
    let capacity = d.u64()? as usize;
    let next = d.u64()? as usize;
    let n = d.len("transition")?;
    let mut items = Vec::with_capacity(n);
    for _ in 0..n {
        let action = d.u8()?;
        let ret = d.f32()?;
        let k = d.u16()? as usize;
        let cells = (0..k)
            .map(|_| Ok(Cell { index: d.u16()?, speed: d.f32()?, heading: d.f32()? }))
            .collect::<Result<Vec<_>, String>>()?;
        items.push(Transition { cells, action, ret });
    }
    t.replay = Replay { capacity, items, next };
    t.recent = d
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
    for _ in 0..points {
        let task = String::from_utf8(d.bytes()?.to_vec()).map_err(|_| "curve task name is not UTF-8".to_string())?;
        t.curve.push(CurvePoint {
            task,
            iteration: d.u64()?,
            episodes: d.u64()?,
            successes: d.u64()?,
            collisions: d.u64()?,
            timeouts: d.u64()?,
            mean_time_to_cross: d.f64()?,
        });
    }
    if d.at != body.len() {
        return Err(format!("{} bytes left over after the last field", body.len() - d.at));
    }
    Ok(t)
}

/// Writes `t` to `path` atomically; returns the content hash.
pub fn save(t: &Trainer, path: &Path) -> Result<String, CheckpointError> {
    let body = encode(t);
    let hash = Sha256::digest(&body);
    let werr = |source| CheckpointError::Write { path: path.to_owned(), source };
    let dir = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).map_err(werr)?;
    let tmp = dir.join(format!(".{}.tmp{}", path.file_name().unwrap_or_default().to_string_lossy(), std::process::id()));
    {
        let mut f = std::fs::File::create(&tmp).map_err(werr)?;
        f.write_all(MAGIC).map_err(werr)?;
        f.write_all(&FORMAT.to_le_bytes()).map_err(werr)?;
        f.write_all(&(body.len() as u64).to_le_bytes()).map_err(werr)?;
        f.write_all(&hash).map_err(werr)?;
        f.write_all(&body).map_err(werr)?;
        f.sync_all().map_err(werr)?;
    }
    std::fs::rename(&tmp, path).map_err(werr)?;
    if let Ok(d) = std::fs::File::open(dir) {
        let _ = d.sync_all();
    }
    Ok(hex(&hash))
}

/// Checks a checkpoint file's header, length and hash without decoding it;
/// returns its content hash.
pub fn verify(path: &Path) -> Result<String, CheckpointError> {
    let bytes = std::fs::read(path).map_err(|source| CheckpointError::Read { path: path.to_owned(), source })?;
    verified_body(path, &bytes).map(|(_, hash)| hash)
}

/// Reads and verifies a checkpoint; returns the run and its content hash.
pub fn load(path: &Path) -> Result<(Trainer, String), CheckpointError> {
    let bytes = std::fs::read(path).map_err(|source| CheckpointError::Read { path: path.to_owned(), source })?;
    let (body, hash) = verified_body(path, &bytes)?;
    let t = decode(body).map_err(|what| CheckpointError::Malformed { path: path.to_owned(), what })?;
    Ok((t, hash))
}

fn verified_body<'a>(path: &Path, bytes: &'a [u8]) -> Result<(&'a [u8], String), CheckpointError> {
    let p = || path.to_owned();
    if bytes.len() < 8 || &bytes[..8] != MAGIC {
        return Err(CheckpointError::NotACheckpoint { path: p() });
    }
    if bytes.len() < HEADER {
        return Err(CheckpointError::Truncated { path: p(), expected: HEADER as u64, found: bytes.len() as u64 });
    }
    let version = u32::from_le_bytes(bytes[8..12].try_into().unwrap());
    if version != FORMAT {
        return Err(CheckpointError::Version { path: p(), found: version });
    }
    let len = u64::from_le_bytes(bytes[12..20].try_into().unwrap());
    let body = &bytes[HEADER..];
    if body.len() as u64 != len {
        return Err(CheckpointError::Truncated { path: p(), expected: len, found: body.len() as u64 });
    }
    let hash = Sha256::digest(body);
    if hash.as_slice() != &bytes[20..52] {
        return Err(CheckpointError::Corrupt { path: p() });
    }
    Ok((body, hex(&hash)))
}
