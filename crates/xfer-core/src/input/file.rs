//! Reading the files a user hands xfer — specs, recordings, checkpoints —
//! without trusting them: only regular files are read (a directory, FIFO,
//! socket or device such as `/dev/zero` is refused before it is opened for
//! reading), each kind of file has a documented size cap that is checked
//! before reading, and the read itself is bounded (`take(cap + 1)`), so a
//! file that grows while it is read cannot exhaust memory either. Text is
//! checked to be UTF-8, and the first bad byte is reported with its line and
//! byte column.
use std::fmt;
use std::io::Read;
use std::path::{Path, PathBuf};

/// The size cap of one kind of input file, overridable by an environment
/// variable (a number of bytes).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Cap {
    /// What the file is, in messages: "spec", "recording", "checkpoint".
    pub what: &'static str,
    /// Bytes allowed when the variable is unset.
    pub default: u64,
    /// The environment variable that overrides `default`.
    pub env: &'static str,
}

/// Experiment specs: 8 MiB (`XFER_MAX_SPEC_BYTES`). The paper's protocol is 2 kB.
pub const SPEC: Cap = Cap {
    what: "spec",
    default: 8 << 20,
    env: "XFER_MAX_SPEC_BYTES",
};
/// Recording files, the intersection YAML and its tracks CSV each: 256 MiB
/// (`XFER_MAX_RECORDING_BYTES`), room for about four million rows.
pub const RECORDING: Cap = Cap {
    what: "recording",
    default: 256 << 20,
    env: "XFER_MAX_RECORDING_BYTES",
};
/// Checkpoints: 512 MiB (`XFER_MAX_CHECKPOINT_BYTES`). A run with the paper's
/// 100k-decision replay checkpoints in well under 50 MB.
pub const CHECKPOINT: Cap = Cap {
    what: "checkpoint",
    default: 512 << 20,
    env: "XFER_MAX_CHECKPOINT_BYTES",
};

impl Cap {
    /// The cap in force: the environment variable when it is a whole number, else the default.
    pub fn bytes(&self) -> u64 {
        std::env::var(self.env)
            .ok()
            .and_then(|v| v.trim().parse().ok())
            .unwrap_or(self.default)
    }
}

/// Why an input file was not read.
#[derive(Debug, thiserror::Error)]
pub enum FileError {
    #[error("cannot read {path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path} is a {kind}, not a regular file\n  (hint: name the {what} file itself)")]
    NotRegular {
        path: PathBuf,
        kind: &'static str,
        what: &'static str,
    },
    #[error(
        "{path} is {size} bytes, over the {cap}-byte limit for a {what}\n  (hint: set {env} to a larger number of bytes if the file is meant to be this big)"
    )]
    TooLarge {
        path: PathBuf,
        size: u64,
        cap: u64,
        what: &'static str,
        env: &'static str,
    },
    #[error("{path}:{line}:{col}: not valid UTF-8 (byte 0x{byte:02x})\n  (hint: save the file as UTF-8)")]
    NotUtf8 {
        path: PathBuf,
        line: usize,
        col: usize,
        byte: u8,
    },
}

fn kind(t: std::fs::FileType) -> &'static str {
    use std::os::unix::fs::FileTypeExt;
    if t.is_dir() {
        "directory"
    } else if t.is_fifo() {
        "FIFO (named pipe)"
    } else if t.is_char_device() {
        "character device"
    } else if t.is_block_device() {
        "block device"
    } else if t.is_socket() {
        "socket"
    } else {
        "special file"
    }
}

/// Reads `path` whole, refusing anything but a regular file of at most `cap` bytes.
pub fn read(path: &Path, cap: Cap) -> Result<Vec<u8>, FileError> {
    use std::os::unix::fs::OpenOptionsExt;
    let io = |source| FileError::Io {
        path: path.to_owned(),
        source,
    };
    let limit = cap.bytes();
    let check = |meta: &std::fs::Metadata| -> Result<(), FileError> {
        if !meta.is_file() {
            return Err(FileError::NotRegular {
                path: path.to_owned(),
                kind: kind(meta.file_type()),
                what: cap.what,
            });
        }
        if meta.len() > limit {
            return Err(FileError::TooLarge {
                path: path.to_owned(),
                size: meta.len(),
                cap: limit,
                what: cap.what,
                env: cap.env,
            });
        }
        Ok(())
    };
    check(&std::fs::metadata(path).map_err(io)?)?;
    // O_NONBLOCK: should the path have become a FIFO since, opening it does not wait for a writer.
    let file = std::fs::OpenOptions::new()
        .read(true)
        .custom_flags(libc::O_NONBLOCK)
        .open(path)
        .map_err(io)?;
    check(&file.metadata().map_err(io)?)?;
    let mut bytes = Vec::new();
    file.take(limit + 1).read_to_end(&mut bytes).map_err(io)?;
    if bytes.len() as u64 > limit {
        return Err(FileError::TooLarge {
            path: path.to_owned(),
            size: bytes.len() as u64,
            cap: limit,
            what: cap.what,
            env: cap.env,
        });
    }
    Ok(bytes)
}

/// Reads `path` as UTF-8 text (see `read`).
pub fn read_text(path: &Path, cap: Cap) -> Result<String, FileError> {
    text(path, read(path, cap)?)
}

/// `bytes` as a string, or where the first invalid byte is.
pub fn text(path: &Path, bytes: Vec<u8>) -> Result<String, FileError> {
    String::from_utf8(bytes).map_err(|e| {
        let at = e.utf8_error().valid_up_to();
        let bytes = e.as_bytes();
        let (line, col) = line_col(bytes, at);
        FileError::NotUtf8 {
            path: path.to_owned(),
            line,
            col,
            byte: bytes[at],
        }
    })
}

/// 1-based line and byte column of byte offset `at`.
pub fn line_col(bytes: &[u8], at: usize) -> (usize, usize) {
    let before = &bytes[..at];
    let line = before.iter().filter(|b| **b == b'\n').count() + 1;
    let start = before
        .iter()
        .rposition(|b| *b == b'\n')
        .map_or(0, |i| i + 1);
    (line, at - start + 1)
}

impl fmt::Display for Cap {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} bytes for a {} ({})",
            self.bytes(),
            self.what,
            self.env
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_bytes_are_located_by_line_and_byte_column() {
        assert_eq!(line_col(b"ab\ncd\xffe", 5), (2, 3));
        assert_eq!(line_col(b"\xff", 0), (1, 1));
        let e = text(Path::new("f"), b"a: 1\nb: \xc3\x28\n".to_vec()).unwrap_err();
        assert!(
            matches!(
                e,
                FileError::NotUtf8 {
                    line: 2,
                    col: 4,
                    byte: 0xc3,
                    ..
                }
            ),
            "{e:?}"
        );
    }

    #[test]
    fn only_regular_files_under_the_cap_are_read() {
        let dir = tempfile::tempdir().unwrap();
        let cap = Cap {
            what: "test",
            default: 4,
            env: "XFER_TEST_CAP_UNSET",
        };
        assert!(matches!(
            read(Path::new("/dev/zero"), cap),
            Err(FileError::NotRegular {
                kind: "character device",
                ..
            })
        ));
        assert!(matches!(
            read(dir.path(), cap),
            Err(FileError::NotRegular {
                kind: "directory",
                ..
            })
        ));
        let f = dir.path().join("f");
        std::fs::write(&f, "12345").unwrap();
        assert!(matches!(
            read(&f, cap),
            Err(FileError::TooLarge {
                size: 5,
                cap: 4,
                ..
            })
        ));
        std::fs::write(&f, "1234").unwrap();
        assert_eq!(read(&f, cap).unwrap(), b"1234");
    }
}
