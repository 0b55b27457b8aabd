//! A training run's checkpoint files, whatever their body: the envelope
//! (`XFERCKPT` magic, format version (u32), body length (u64), the SHA-256 of
//! the body, then the body), written atomically (a temporary file in the same
//! folder, fsynced, renamed into place, the folder fsynced, so a crash leaves
//! either the old file or the new one) and verified before anything reads
//! the body; and their names in a run's folder (`iter-NNNNNNNNN.ckpt`). A file is read only if it is a
//! regular file of at most `input::file::CHECKPOINT` bytes. The body (the
//! run's whole state) is the engine's (`xfer::rl::checkpoint`); deciding what
//! is done and adopting files needs only this.
use std::io::Write;
use std::path::{Path, PathBuf};

use sha2::{Digest, Sha256};

use crate::input::file::{self, FileError};

const MAGIC: &[u8; 8] = b"XFERCKPT";
/// The body format written; bump on any change to the body. 3: the DQN
/// settings carry `backend`. Format 2 is still read: its runs are `backend: tch`.
pub const FORMAT: u32 = 3;
/// The oldest body format still read.
pub const OLDEST: u32 = 2;
const HEADER: usize = 8 + 4 + 8 + 32;

/// What can go wrong with a checkpoint file.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    #[error("cannot read checkpoint {path}: {source}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("cannot write checkpoint {path}: {source}")]
    Write {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path} is not an xfer checkpoint (bad magic bytes)")]
    NotACheckpoint { path: PathBuf },
    #[error("{path} has checkpoint format {found}, an older format than this xfer's {FORMAT}\n  (hint: retrain, or use the xfer version that wrote it)")]
    Version { path: PathBuf, found: u32 },
    #[error("{path} has an unknown checkpoint format version {found} (this xfer reads format {FORMAT})\n  (hint: the header is damaged, or a newer xfer wrote it; use an earlier checkpoint or retrain)")]
    UnknownVersion { path: PathBuf, found: u32 },
    #[error("{path} is truncated: the body should be {expected} bytes, the file holds {found}\n  (hint: the write was interrupted; use an earlier checkpoint or retrain)")]
    Truncated {
        path: PathBuf,
        expected: u64,
        found: u64,
    },
    #[error("{path} has {extra} bytes of trailing data after its {expected}-byte body\n  (hint: something was appended to the file; use an earlier checkpoint or retrain)")]
    TrailingData {
        path: PathBuf,
        expected: u64,
        extra: u64,
    },
    #[error("{path} has a damaged length field: the header gives {expected} bytes, the body that matches the hash is {found}\n  (hint: the header was damaged after writing; use an earlier checkpoint or retrain)")]
    LengthField {
        path: PathBuf,
        expected: u64,
        found: u64,
    },
    #[error("{path} has a length mismatch: the header gives a body of {expected} bytes, the file holds {found}, and neither matches the hash\n  (hint: the file was damaged after writing; use an earlier checkpoint or retrain)")]
    LengthMismatch {
        path: PathBuf,
        expected: u64,
        found: u64,
    },
    #[error("{path} is corrupt: its content hash does not match\n  (hint: the file was damaged after writing; use an earlier checkpoint or retrain)")]
    Corrupt { path: PathBuf },
    #[error(
        "{path} is malformed: {what}\n  (hint: its hash is intact, so it was written by a broken or different program; use an earlier checkpoint or retrain)"
    )]
    Malformed { path: PathBuf, what: String },
    #[error(
        "{path} is inconsistent: {what}\n  (hint: its hash is intact, so it was written wrongly or edited and re-hashed; use an earlier checkpoint or retrain)"
    )]
    Inconsistent { path: PathBuf, what: String },
    #[error(transparent)]
    File(FileError),
}

impl CheckpointError {
    /// Whether the file is at fault (bad input, exit 2), not the writing of one.
    pub fn is_bad_input(&self) -> bool {
        !matches!(self, CheckpointError::Write { .. })
    }
}

/// Writes `body` to `path` in the envelope, atomically; returns the content hash.
pub fn write(body: &[u8], path: &Path) -> Result<String, CheckpointError> {
    let hash = Sha256::digest(body);
    let werr = |source| CheckpointError::Write {
        path: path.to_owned(),
        source,
    };
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).map_err(werr)?;
    let tmp = dir.join(format!(
        ".{}.tmp{}",
        path.file_name().unwrap_or_default().to_string_lossy(),
        std::process::id()
    ));
    {
        let mut f = std::fs::File::create(&tmp).map_err(werr)?;
        f.write_all(MAGIC).map_err(werr)?;
        f.write_all(&FORMAT.to_le_bytes()).map_err(werr)?;
        f.write_all(&(body.len() as u64).to_le_bytes())
            .map_err(werr)?;
        f.write_all(&hash).map_err(werr)?;
        f.write_all(body).map_err(werr)?;
        f.sync_all().map_err(werr)?;
    }
    std::fs::rename(&tmp, path).map_err(werr)?;
    if let Ok(d) = std::fs::File::open(dir) {
        let _ = d.sync_all();
    }
    Ok(hex::encode(hash))
}

/// Reads a checkpoint file: a regular file of at most `input::file::CHECKPOINT` bytes.
fn read(path: &Path) -> Result<Vec<u8>, CheckpointError> {
    file::read(path, file::CHECKPOINT).map_err(|e| match e {
        FileError::Io { source, .. } => CheckpointError::Read {
            path: path.to_owned(),
            source,
        },
        other => CheckpointError::File(other),
    })
}

/// Checks a checkpoint file's header, length and hash without decoding it;
/// returns its content hash.
pub fn verify(path: &Path) -> Result<String, CheckpointError> {
    let bytes = read(path)?;
    verified_body(path, &bytes).map(|(_, hash, _)| hash)
}

/// Reads and verifies a checkpoint file; returns its body, its content hash
/// and its body format version.
pub fn read_verified(path: &Path) -> Result<(Vec<u8>, String, u32), CheckpointError> {
    let bytes = read(path)?;
    let (body, hash, version) = verified_body(path, &bytes)?;
    Ok((body.to_vec(), hash, version))
}

/// The body, its hash and its format version.
fn verified_body<'a>(
    path: &Path,
    bytes: &'a [u8],
) -> Result<(&'a [u8], String, u32), CheckpointError> {
    let p = || path.to_owned();
    if bytes.len() < 8 || &bytes[..8] != MAGIC {
        return Err(CheckpointError::NotACheckpoint { path: p() });
    }
    if bytes.len() < HEADER {
        return Err(CheckpointError::Truncated {
            path: p(),
            expected: HEADER as u64,
            found: bytes.len() as u64,
        });
    }
    let version = u32::from_le_bytes(bytes[8..12].try_into().unwrap());
    if version == 0 || version > FORMAT {
        return Err(CheckpointError::UnknownVersion {
            path: p(),
            found: version,
        });
    }
    if version < OLDEST {
        return Err(CheckpointError::Version {
            path: p(),
            found: version,
        });
    }
    let len = u64::from_le_bytes(bytes[12..20].try_into().unwrap());
    let stored = &bytes[20..52];
    let body = &bytes[HEADER..];
    let found = body.len() as u64;
    if found != len {
        let matches = |b: &[u8]| Sha256::digest(b).as_slice() == stored;
        return Err(if found > len && matches(&body[..len as usize]) {
            CheckpointError::TrailingData {
                path: p(),
                expected: len,
                extra: found - len,
            }
        } else if matches(body) {
            CheckpointError::LengthField {
                path: p(),
                expected: len,
                found,
            }
        } else if found < len {
            CheckpointError::Truncated {
                path: p(),
                expected: len,
                found,
            }
        } else {
            CheckpointError::LengthMismatch {
                path: p(),
                expected: len,
                found,
            }
        });
    }
    let hash = Sha256::digest(body);
    if hash.as_slice() != stored {
        return Err(CheckpointError::Corrupt { path: p() });
    }
    Ok((body, hex::encode(hash), version))
}

/// The checkpoint file for `iteration` in `dir`.
pub fn path(dir: &Path, iteration: u64) -> PathBuf {
    dir.join(format!("iter-{iteration:09}.ckpt"))
}

/// Checkpoint files in `dir` by iteration, ascending.
pub fn list(dir: &Path) -> Vec<(u64, PathBuf)> {
    let mut out: Vec<(u64, PathBuf)> = std::fs::read_dir(dir)
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| {
            let name = e.file_name().to_string_lossy().into_owned();
            let it = name
                .strip_prefix("iter-")?
                .strip_suffix(".ckpt")?
                .parse()
                .ok()?;
            Some((it, e.path()))
        })
        .collect();
    out.sort();
    out
}
