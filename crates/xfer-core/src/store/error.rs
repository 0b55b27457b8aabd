//! The store's errors, what a database error means (locked, full, the
//! connection gone), and a query's result as text: what the store and both
//! of its drivers (`sqlite`, `postgres`) share, importing nothing of theirs.
use std::time::Duration;

/// Store errors.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    #[error("cannot open the database {db}: {source}")]
    Open { db: String, source: sqlx::Error },
    #[error("cannot migrate the database {db}: {source}")]
    Migrate {
        db: String,
        source: sqlx::migrate::MigrateError,
    },
    #[error("database error: {0}")]
    Sql(sqlx::Error),
    #[error("the database stayed locked by another process for {minutes} min: {0}\n  (hint: end the other session's transaction (a sqlite3 shell, a notebook, a DB browser); `xfer run` then carries on where it stopped, nothing is lost)", minutes = LOCK_WAIT.as_secs() / 60)]
    Locked(sqlx::Error),
    #[error("the database's filesystem is full: {0}\n  (hint: free space where the database lives, or move it and pass --db; then run `xfer run` again: SQLite rolled the unfinished write back, and the job folders hold every result since)")]
    Full(sqlx::Error),
    #[error("another `xfer run` is using {db} ({holder})\n  (hint: wait for it to finish, or stop it with Ctrl-C; a crashed run releases the lock by itself)")]
    Busy { db: String, holder: String },
    #[error("no database at {0}\n  (hint: run `xfer run SPEC` first, or pass --db PATH or --db postgres://…)")]
    Missing(String),
    #[error("cannot use {path}: {source}\n  (hint: the database's folder must be on a filesystem mounted read-write and writable by this user: fix that, or pass --db PATH elsewhere; then run again: nothing was written)")]
    Io {
        path: std::path::PathBuf,
        source: std::io::Error,
    },
    #[error("`xfer sql` runs read-only statements only; refused: {statement}\n  (hint: {why}; query the tables and views with SELECT, or copy the database to change it)")]
    NotReadOnly {
        statement: String,
        why: &'static str,
    },
    #[error("invalid SQL: {0}")]
    BadSql(String),
    #[error("cannot write to {db}: {why}\n  (hint: `xfer run` needs a role that may create tables there; `xfer sql`, `status` and `report` work with a read-only role)")]
    NoWriteAccess { db: String, why: String },
}

impl From<sqlx::Error> for StoreError {
    fn from(e: sqlx::Error) -> StoreError {
        if is_locked(&e) {
            StoreError::Locked(e)
        } else if sqlite_code(&e) == Some(13) {
            StoreError::Full(e)
        } else {
            StoreError::Sql(e)
        }
    }
}

/// How long the store waits, in all, for a database that another process
/// holds locked (a `sqlite3` session or a notebook in a write transaction)
/// before it gives up with `StoreError::Locked`. Each try itself waits the
/// connection's busy timeout (10 s) first.
pub const LOCK_WAIT: Duration = Duration::from_secs(30 * 60);

/// Whether SQLite refused a statement because another connection holds the
/// database locked (SQLITE_BUSY or SQLITE_LOCKED, any extended code).
pub fn is_locked(e: &sqlx::Error) -> bool {
    matches!(sqlite_code(e), Some(5 | 6))
}

/// SQLite's primary result code of a database error (`None` for other errors and other databases' codes).
fn sqlite_code(e: &sqlx::Error) -> Option<i32> {
    match e {
        sqlx::Error::Database(d) if d.try_downcast_ref::<sqlx::sqlite::SqliteError>().is_some() => {
            d.code()
                .and_then(|c| c.parse::<i32>().ok())
                .map(|c| c & 0xff)
        }
        _ => None,
    }
}

/// A query result as text.
#[derive(Clone, Debug, Default)]
pub struct Table {
    pub columns: Vec<String>,
    pub rows: Vec<Vec<Option<String>>>,
}
