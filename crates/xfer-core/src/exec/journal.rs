//! The per-job journal, `checkpoints/<job id>/events.jsonl`: the durable
//! record of what a job produced. The worker is its only writer; it appends
//! one JSON object per line and syncs it to disk before it publishes a
//! checkpoint and before it reports completion. The orchestrator reads it
//! from a byte offset that the store keeps, so ingestion is idempotent. A
//! torn last line (a kill in the middle of a write) is never read, and the
//! next worker on the job cuts it off before appending.
use std::fs::{File, OpenOptions};
use std::io::{Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

pub use crate::rl::curve::CurvePoint;

/// The journal's file name inside a job's folder.
pub const FILE: &str = "events.jsonl";

/// The most of a journal read at once. A 25k-iteration run journals a few
/// kilobytes; anything near this is not a journal xfer wrote.
pub const MAX_READ: u64 = 64 << 20;

/// Outcome counts of a finished evaluation, as journaled and stored.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvalResult {
    pub episodes: u64,
    pub successes: u64,
    pub collisions: u64,
    pub timeouts: u64,
    pub success_low: f64,
    pub success_high: f64,
    pub mean_time_to_cross: Option<f64>,
}

/// One line of a journal.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Entry {
    /// A worker began an attempt under this numeric signature (`rl::numerics`),
    /// before it wrote anything: so a checkpoint found on disk without its
    /// own entry was written under the signature of the last `started`.
    Started { numerics: String },
    /// A learning-curve point (journaled before any checkpoint after it).
    Curve(CurvePoint),
    /// A checkpoint was published (renamed into place) at `path`, by a
    /// process with this numeric signature (`rl::numerics`).
    Checkpoint {
        iteration: u64,
        path: PathBuf,
        sha256: String,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        numerics: Option<String>,
    },
    /// A checkpoint written off the run's schedule because the run was asked
    /// to stop there (Ctrl-C, SIGTERM, `scancel`, a requeue): kept to resume
    /// from, never a result, so the `checkpoints` table stays an
    /// uninterrupted run's.
    StopCheckpoint {
        iteration: u64,
        path: PathBuf,
        sha256: String,
        numerics: String,
    },
    /// An evaluation's result.
    Evaluated(EvalResult),
    /// The job is complete; for a training run, its final checkpoint.
    Finished { checkpoint: Option<(u64, String)> },
    /// The attempt failed with this error.
    Failed { error: String },
}

/// Journal errors.
#[derive(Debug, thiserror::Error)]
pub enum JournalError {
    #[error("cannot use the journal {path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("the journal {path} was deleted or moved while its job ran (with its job folder?), so nothing more was written there\n  (hint: keep job folders in place while a sweep runs; run `xfer run` again: this job runs again, and nothing else is touched)")]
    Gone { path: PathBuf },
    #[error("the journal {path} is corrupt at byte {offset}: {message}\n  (hint: it is written only by `xfer worker`; move the job's folder aside to rerun the job)")]
    Corrupt {
        path: PathBuf,
        offset: u64,
        message: String,
    },
}

/// The numeric signature of the last attempt journaled in `dir`, if any.
pub fn last_signature(dir: &Path) -> Option<String> {
    read(dir, 0)
        .ok()?
        .entries
        .into_iter()
        .rev()
        .find_map(|e| match e {
            Entry::Started { numerics } => Some(numerics),
            _ => None,
        })
}

/// The numeric signature the checkpoint of the job in `dir` that `this`
/// picks (by iteration and hash) was written under: its own journal entry's
/// (the last, if it was written more than once), else, for a file on disk
/// without an entry, the last attempt's (see `Entry::Started`).
pub fn signature_of(dir: &Path, this: impl Fn(u64, &str) -> bool) -> Option<String> {
    let entries = read(dir, 0).ok()?.entries;
    let own = entries.iter().rev().find_map(|e| match e {
        Entry::Checkpoint {
            iteration,
            sha256,
            numerics: Some(n),
            ..
        }
        | Entry::StopCheckpoint {
            iteration,
            sha256,
            numerics: n,
            ..
        } if this(*iteration, sha256) => Some(n.clone()),
        _ => None,
    });
    own.or_else(|| {
        entries.into_iter().rev().find_map(|e| match e {
            Entry::Started { numerics } => Some(numerics),
            _ => None,
        })
    })
}

/// The journal of the job whose folder is `dir`.
pub fn path(dir: &Path) -> PathBuf {
    dir.join(FILE)
}

/// Complete lines read from a journal: the entries and the offset after the last one.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Batch {
    /// Where the read started: the given offset, or 0 when the file was
    /// shorter than it (a journal replaced since; everything is re-read).
    pub from: u64,
    pub to: u64,
    pub entries: Vec<Entry>,
}

/// Reads the complete lines after byte `offset`. A missing journal is empty.
pub fn read(dir: &Path, offset: u64) -> Result<Batch, JournalError> {
    let path = path(dir);
    let io = |source| JournalError::Io {
        path: path.clone(),
        source,
    };
    let mut file = match File::open(&path) {
        Ok(f) => f,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            return Ok(Batch {
                from: offset,
                to: offset,
                entries: vec![],
            })
        }
        Err(e) => return Err(io(e)),
    };
    let meta = file.metadata().map_err(io)?;
    if !meta.is_file() {
        return Err(JournalError::Corrupt {
            path,
            offset: 0,
            message: "not a regular file".into(),
        });
    }
    // An offset past the end, or not just after a newline, belongs to a
    // journal since replaced: read this one whole (its rows are upserts).
    let mut from = if meta.len() < offset { 0 } else { offset };
    if from > 0 {
        let mut before = [0u8; 1];
        file.seek(SeekFrom::Start(from - 1)).map_err(io)?;
        file.read_exact(&mut before).map_err(io)?;
        if before[0] != b'\n' {
            from = 0;
        }
    }
    file.seek(SeekFrom::Start(from)).map_err(io)?;
    let mut bytes = Vec::new();
    file.take(MAX_READ).read_to_end(&mut bytes).map_err(io)?;
    let complete = bytes.iter().rposition(|&b| b == b'\n').map_or(0, |i| i + 1);
    let mut entries = Vec::new();
    let mut at = from;
    for line in bytes[..complete].split_inclusive(|&b| b == b'\n') {
        let text = &line[..line.len() - 1];
        if !text.iter().all(u8::is_ascii_whitespace) {
            let entry = serde_json::from_slice(text).map_err(|e| JournalError::Corrupt {
                path: path.clone(),
                offset: at,
                message: e.to_string(),
            })?;
            entries.push(entry);
        }
        at += line.len() as u64;
    }
    Ok(Batch {
        from,
        to: from + complete as u64,
        entries,
    })
}

/// A journal open for appending, by the one worker that holds the job.
pub struct Writer {
    file: File,
    path: PathBuf,
}

impl Writer {
    /// Opens (creating) the journal in `dir`, cutting off a torn last line.
    pub fn open(dir: &Path) -> Result<Writer, JournalError> {
        let path = path(dir);
        let io = |source| JournalError::Io {
            path: path.clone(),
            source,
        };
        std::fs::create_dir_all(dir).map_err(io)?;
        let mut file = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .map_err(io)?;
        let len = file.metadata().map_err(io)?.len();
        // Find the end of the last complete line, reading backwards in blocks.
        let mut end = len;
        let mut keep = 0;
        let mut block = vec![0u8; 4096];
        while end > 0 {
            let start = end.saturating_sub(block.len() as u64);
            let n = (end - start) as usize;
            file.seek(SeekFrom::Start(start)).map_err(io)?;
            file.read_exact(&mut block[..n]).map_err(io)?;
            if let Some(i) = block[..n].iter().rposition(|&b| b == b'\n') {
                keep = start + i as u64 + 1;
                break;
            }
            end = start;
        }
        if keep != len {
            file.set_len(keep).map_err(io)?;
            file.sync_data().map_err(io)?;
        }
        file.seek(SeekFrom::End(0)).map_err(io)?;
        if len == 0 {
            // Make the new file's name durable too.
            if let Ok(d) = File::open(dir) {
                let _ = d.sync_all();
            }
        }
        Ok(Writer { file, path })
    }

    /// Appends one entry and syncs it to disk, after checking that the
    /// journal is still the file at its path: written to a deleted (or
    /// moved) one, an entry would reach no reader.
    pub fn append(&mut self, entry: &Entry) -> Result<(), JournalError> {
        use std::os::unix::fs::MetadataExt;
        let mut line = serde_json::to_vec(entry).expect("journal entries serialise");
        line.push(b'\n');
        let io = |source| JournalError::Io {
            path: self.path.clone(),
            source,
        };
        let open = self.file.metadata().map_err(io)?;
        let here = std::fs::metadata(&self.path).ok();
        if here.is_none_or(|m| (m.dev(), m.ino()) != (open.dev(), open.ino())) {
            return Err(JournalError::Gone {
                path: self.path.clone(),
            });
        }
        self.file.write_all(&line).map_err(io)?;
        self.file.sync_data().map_err(io)
    }

    /// The journal's length: everything up to here is on disk.
    pub fn len(&self) -> u64 {
        self.file.metadata().map(|m| m.len()).unwrap_or(0)
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn curve(i: u64) -> Entry {
        Entry::Curve(CurvePoint {
            task: "right".into(),
            iteration: i,
            episodes: 10,
            successes: 9,
            collisions: 1,
            timeouts: 0,
            mean_time_to_cross: None,
        })
    }

    #[test]
    fn a_checkpoint_has_the_signature_of_its_own_entry_else_of_the_last_attempt() {
        let dir = tempfile::tempdir().unwrap();
        let mut w = Writer::open(dir.path()).unwrap();
        let ckpt = |iteration: u64, sha: &str, n: &str| Entry::Checkpoint {
            iteration,
            path: PathBuf::from(format!("iter-{iteration}.ckpt")),
            sha256: sha.into(),
            numerics: Some(n.into()),
        };
        for e in [
            Entry::Started {
                numerics: "A".into(),
            },
            ckpt(10, "aa", "A"),
            Entry::Started {
                numerics: "B".into(),
            },
            ckpt(20, "bb", "B"),
            ckpt(10, "cc", "B"),
            Entry::Started {
                numerics: "C".into(),
            },
            Entry::StopCheckpoint {
                iteration: 25,
                path: PathBuf::from("iter-25.ckpt"),
                sha256: "dd".into(),
                numerics: "C".into(),
            },
            Entry::Started {
                numerics: "D".into(),
            },
        ] {
            w.append(&e).unwrap();
        }
        assert_eq!(
            signature_of(dir.path(), |_, sha| sha == "aa").as_deref(),
            Some("A"),
            "by hash: the first file at 10"
        );
        assert_eq!(
            signature_of(dir.path(), |i, _| i == 10).as_deref(),
            Some("B"),
            "by iteration: the last file written there"
        );
        assert_eq!(
            signature_of(dir.path(), |i, _| i == 25).as_deref(),
            Some("C"),
            "a stop checkpoint: its own entry's"
        );
        assert_eq!(
            signature_of(dir.path(), |i, _| i == 30).as_deref(),
            Some("D"),
            "never journaled: the last attempt's"
        );
        assert_eq!(
            signature_of(&dir.path().join("none"), |_, _| true),
            None,
            "no journal, nothing to compare"
        );
    }

    #[test]
    fn a_journal_deleted_under_its_writer_is_not_written_to() {
        let dir = tempfile::tempdir().unwrap();
        let job = dir.path().join("job");
        let mut w = Writer::open(&job).unwrap();
        w.append(&curve(0)).unwrap();
        std::fs::remove_dir_all(&job).unwrap();
        let e = w.append(&curve(20)).unwrap_err();
        assert!(matches!(e, JournalError::Gone { .. }), "{e}");
        assert!(e
            .to_string()
            .contains("was deleted or moved while its job ran"));
        // A new journal at the same path is not the writer's either.
        std::fs::create_dir_all(&job).unwrap();
        std::fs::write(path(&job), b"").unwrap();
        assert!(matches!(
            w.append(&curve(20)),
            Err(JournalError::Gone { .. })
        ));
        assert_eq!(std::fs::read(path(&job)).unwrap(), b"");
    }

    #[test]
    fn a_torn_last_line_is_not_read_and_the_next_writer_cuts_it_off() {
        let dir = tempfile::tempdir().unwrap();
        let mut w = Writer::open(dir.path()).unwrap();
        w.append(&curve(0)).unwrap();
        w.append(&curve(20)).unwrap();
        let whole = w.len();
        drop(w);
        // A kill in the middle of the third line.
        let mut f = OpenOptions::new()
            .append(true)
            .open(path(dir.path()))
            .unwrap();
        f.write_all(b"{\"curve\":{\"task\":\"ri").unwrap();
        let b = read(dir.path(), 0).unwrap();
        assert_eq!(b.entries, vec![curve(0), curve(20)]);
        assert_eq!(b.to, whole);
        let mut w = Writer::open(dir.path()).unwrap();
        assert_eq!(w.len(), whole);
        w.append(&curve(40)).unwrap();
        let rest = read(dir.path(), b.to).unwrap();
        assert_eq!(rest.entries, vec![curve(40)]);
        assert_eq!(rest.from, whole);
    }

    #[test]
    fn reading_from_an_offset_past_the_end_rereads_a_replaced_journal() {
        let dir = tempfile::tempdir().unwrap();
        let mut w = Writer::open(dir.path()).unwrap();
        w.append(&curve(0)).unwrap();
        let b = read(dir.path(), 10_000).unwrap();
        assert_eq!((b.from, b.entries.len()), (0, 1));
        assert_eq!(read(&dir.path().join("none"), 5).unwrap().entries, vec![]);
    }

    #[test]
    fn an_offset_inside_a_line_belongs_to_another_journal_and_rereads_this_one() {
        let dir = tempfile::tempdir().unwrap();
        let mut w = Writer::open(dir.path()).unwrap();
        w.append(&curve(0)).unwrap();
        w.append(&curve(20)).unwrap();
        let b = read(dir.path(), 7).unwrap();
        assert_eq!((b.from, b.entries.len()), (0, 2));
    }

    #[test]
    fn a_garbled_complete_line_is_an_error_with_its_offset() {
        let dir = tempfile::tempdir().unwrap();
        let mut w = Writer::open(dir.path()).unwrap();
        w.append(&curve(0)).unwrap();
        let at = w.len();
        drop(w);
        let mut f = OpenOptions::new()
            .append(true)
            .open(path(dir.path()))
            .unwrap();
        f.write_all(b"not json\n").unwrap();
        match read(dir.path(), 0) {
            Err(JournalError::Corrupt { offset, .. }) => assert_eq!(offset, at),
            other => panic!("{other:?}"),
        }
    }
}
