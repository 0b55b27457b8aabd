//! The SQLite side of the store: opening a file with WAL and its
//! migrations (`migrations/`), the run lock (`DB.lock`, an flock), and the
//! read-only check behind `xfer sql` (SQLite itself judges each statement).
use std::fs::File;
use std::path::{Path, PathBuf};
use std::time::Duration;

use sqlx::sqlite::{
    SqliteConnectOptions, SqliteJournalMode, SqlitePool, SqlitePoolOptions, SqliteSynchronous,
};

use super::error::StoreError;

/// Takes the exclusive run lock `DB.lock` (released by the OS if we die).
fn lock(db: &Path) -> Result<File, StoreError> {
    let path = PathBuf::from(format!("{}.lock", db.display()));
    let io = |source| StoreError::Io {
        path: path.clone(),
        source,
    };
    let mut f = std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .create(true)
        .truncate(false)
        .open(&path)
        .map_err(io)?;
    use std::os::fd::AsRawFd;
    // SAFETY: flock on a file descriptor we own.
    let rc = unsafe { libc::flock(f.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) };
    if rc != 0 {
        let pid = std::fs::read_to_string(&path)
            .unwrap_or_default()
            .trim()
            .to_owned();
        let holder = if pid.is_empty() {
            "pid unknown".to_owned()
        } else {
            format!("pid {pid}")
        };
        return Err(StoreError::Busy {
            db: db.display().to_string(),
            holder,
        });
    }
    use std::io::{Seek, Write};
    f.set_len(0).map_err(io)?;
    f.seek(std::io::SeekFrom::Start(0)).map_err(io)?;
    write!(f, "{}", std::process::id()).map_err(io)?;
    Ok(f)
}

/// Opens (creating it if needed) the database for writing, after taking the run lock.
pub(super) async fn open_writer(path: &Path) -> Result<(SqlitePool, File), StoreError> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|source| StoreError::Io {
            path: dir.to_owned(),
            source,
        })?;
    }
    let lock = lock(path)?;
    let opts = SqliteConnectOptions::new()
        .filename(path)
        .create_if_missing(true)
        .journal_mode(SqliteJournalMode::Wal)
        .synchronous(SqliteSynchronous::Normal)
        .foreign_keys(true)
        .busy_timeout(Duration::from_secs(10));
    let open = |source| StoreError::Open {
        db: path.display().to_string(),
        source,
    };
    let pool = SqlitePoolOptions::new()
        .max_connections(1)
        .connect_with(opts)
        .await
        .map_err(open)?;
    sqlx::migrate!("../../migrations")
        .run(&pool)
        .await
        .map_err(|source| StoreError::Migrate {
            db: path.display().to_string(),
            source,
        })?;
    Ok((pool, lock))
}

/// Opens an existing database read-only.
pub(super) async fn open_reader(path: &Path) -> Result<SqlitePool, StoreError> {
    if !path.exists() {
        return Err(StoreError::Missing(path.display().to_string()));
    }
    let opts = SqliteConnectOptions::new()
        .filename(path)
        .read_only(true)
        .busy_timeout(Duration::from_secs(10));
    SqlitePoolOptions::new()
        .max_connections(1)
        .connect_with(opts)
        .await
        .map_err(|source| StoreError::Open {
            db: path.display().to_string(),
            source,
        })
}

/// Checks that every statement of `sql` is read-only on this pool's connection.
pub(super) async fn check_read_only(pool: &SqlitePool, sql: &str) -> Result<(), StoreError> {
    let mut conn = pool.acquire().await?;
    let mut handle = conn.lock_handle().await?;
    read_only(handle.as_raw_handle().as_ptr(), sql)
}

/// Pragmas that only read, and may take an argument (`PRAGMA table_info(jobs)`).
const READING_PRAGMAS: [&str; 12] = [
    "table_info",
    "table_xinfo",
    "table_list",
    "index_list",
    "index_info",
    "index_xinfo",
    "foreign_key_list",
    "foreign_key_check",
    "integrity_check",
    "quick_check",
    "function_list",
    "pragma_list",
];

/// The authorizer during `read_only`'s prepare: denies ATTACH, DETACH and a
/// pragma given a value (other than the reading ones); everything else is
/// left to `sqlite3_stmt_readonly`.
extern "C" fn authorize(
    _: *mut std::ffi::c_void,
    action: i32,
    a1: *const std::ffi::c_char,
    a2: *const std::ffi::c_char,
    _: *const std::ffi::c_char,
    _: *const std::ffi::c_char,
) -> i32 {
    use libsqlite3_sys as ffi;
    match action {
        ffi::SQLITE_ATTACH | ffi::SQLITE_DETACH => ffi::SQLITE_DENY,
        ffi::SQLITE_PRAGMA if !a2.is_null() => {
            // SAFETY: SQLite passes the pragma's name as a NUL-terminated string.
            let name = unsafe { std::ffi::CStr::from_ptr(a1) }
                .to_string_lossy()
                .to_ascii_lowercase();
            if READING_PRAGMAS.contains(&name.as_str()) {
                ffi::SQLITE_OK
            } else {
                ffi::SQLITE_DENY
            }
        }
        _ => ffi::SQLITE_OK,
    }
}

/// Checks that every statement in `sql` is read-only, as SQLite itself
/// judges it (`sqlite3_stmt_readonly`, which refuses VACUUM INTO and every
/// write), with ATTACH, DETACH and pragma assignments refused by an
/// authorizer. Nothing is executed.
fn read_only(db: *mut libsqlite3_sys::sqlite3, sql: &str) -> Result<(), StoreError> {
    use libsqlite3_sys as ffi;
    let text = std::ffi::CString::new(sql)
        .map_err(|_| StoreError::BadSql("the statement contains a NUL byte".into()))?;
    let start = text.as_ptr();
    let end = start.wrapping_add(sql.len());
    let mut at = start;
    // SAFETY: `db` is the locked connection's handle; the authorizer is
    // removed before returning; every prepared statement is finalized.
    unsafe {
        ffi::sqlite3_set_authorizer(db, Some(authorize), std::ptr::null_mut());
        let result = loop {
            if at >= end {
                break Ok(());
            }
            let mut stmt = std::ptr::null_mut();
            let mut tail = std::ptr::null();
            let rc = ffi::sqlite3_prepare_v2(
                db,
                at,
                (end as usize - at as usize) as i32,
                &mut stmt,
                &mut tail,
            );
            let this = {
                let stop = if tail.is_null() { end } else { tail };
                String::from_utf8_lossy(std::slice::from_raw_parts(
                    at as *const u8,
                    stop as usize - at as usize,
                ))
                .trim()
                .to_owned()
            };
            if rc == ffi::SQLITE_AUTH {
                break Err(StoreError::NotReadOnly {
                    statement: this,
                    why: "it attaches a database or sets a pragma",
                });
            }
            if rc != ffi::SQLITE_OK {
                let msg = std::ffi::CStr::from_ptr(ffi::sqlite3_errmsg(db))
                    .to_string_lossy()
                    .into_owned();
                break Err(StoreError::BadSql(msg));
            }
            let readonly = stmt.is_null() || ffi::sqlite3_stmt_readonly(stmt) != 0;
            ffi::sqlite3_finalize(stmt);
            if !readonly {
                break Err(StoreError::NotReadOnly {
                    statement: this,
                    why: "it would write a database file",
                });
            }
            if tail.is_null() || tail == at {
                break Ok(());
            }
            at = tail;
        };
        ffi::sqlite3_set_authorizer(db, None, std::ptr::null_mut());
        result
    }
}
