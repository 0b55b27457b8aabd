//! The PostgreSQL side of the store: connecting, its own migrations
//! (`migrations_pg/`, since already-applied SQLite migrations must not
//! change), the run lock (a session advisory lock on the writer's one
//! connection), the guarded read-only path behind `xfer sql`, and printing
//! any column as the SQLite side prints it.
use std::time::Duration;

use sqlx::postgres::{PgConnectOptions, PgConnection, PgPool, PgPoolOptions, PgRow, PgValueFormat};
use sqlx::{Column, ConnectOptions, Connection, Row, TypeInfo, ValueRef};

use super::error::{StoreError, Table};

/// The advisory-lock key of `xfer run` ("xfer" in ASCII); one store per database.
const RUN_LOCK_KEY: i64 = 0x7866_6572;

/// How long one `xfer sql` statement may run.
const SQL_TIMEOUT: &str = "300s";

fn options(url: &str, role: &str) -> Result<PgConnectOptions, StoreError> {
    let opts: PgConnectOptions = url.parse().map_err(|source| StoreError::Open {
        db: display(url),
        source,
    })?;
    let host = std::fs::read_to_string("/proc/sys/kernel/hostname").unwrap_or_default();
    let mut name = format!(
        "xfer {role} (pid {} on {})",
        std::process::id(),
        host.trim()
    );
    name.truncate(63); // PostgreSQL's limit; the pid comes first
    Ok(opts.application_name(&name))
}

fn display(url: &str) -> String {
    super::Location::Postgres(url.to_owned()).display_name()
}

async fn pool(opts: PgConnectOptions, url: &str) -> Result<PgPool, StoreError> {
    // One plain connection first: a pool retries a refused connection until
    // its timeout and then reports only that it timed out.
    let probe = opts.connect().await.map_err(|source| StoreError::Open {
        db: display(url),
        source,
    })?;
    probe.close().await?;
    PgPoolOptions::new()
        .max_connections(1)
        .acquire_timeout(Duration::from_secs(30))
        .connect_with(opts)
        .await
        .map_err(|source| StoreError::Open {
            db: display(url),
            source,
        })
}

fn permission_denied(e: &sqlx::Error) -> bool {
    e.as_database_error().and_then(|d| d.code()).as_deref() == Some("42501")
}

/// Connects for writing: one connection, which takes the run lock and then
/// does every write of the run. If it is lost (server restart, a killed
/// backend, an idle timeout) the lock goes with it and the run's next write
/// fails, so two runs never write at once.
pub(super) async fn open_writer(url: &str) -> Result<PgConnection, StoreError> {
    let mut conn = options(url, "run")?
        .connect()
        .await
        .map_err(|source| StoreError::Open {
            db: display(url),
            source,
        })?;
    let got: bool = sqlx::query_scalar("SELECT pg_try_advisory_lock($1)")
        .bind(RUN_LOCK_KEY)
        .fetch_one(&mut conn)
        .await?;
    if !got {
        let holder: Option<String> = sqlx::query_scalar(
            "SELECT a.application_name || ' from ' || COALESCE(host(a.client_addr), 'a local socket')
             FROM pg_locks l JOIN pg_stat_activity a ON a.pid = l.pid
             WHERE l.locktype = 'advisory' AND l.granted AND l.classid = 0 AND l.objid = $1 AND l.objsubid = 1
               AND l.database = (SELECT oid FROM pg_database WHERE datname = current_database())
             LIMIT 1",
        )
        .bind(RUN_LOCK_KEY)
        .fetch_optional(&mut conn)
        .await?;
        return Err(StoreError::Busy {
            db: display(url),
            holder: holder.unwrap_or_else(|| "a session that has just ended".into()),
        });
    }
    if let Err(source) = sqlx::migrate!("../../migrations_pg").run(&mut conn).await {
        return Err(match &source {
            sqlx::migrate::MigrateError::Execute(e) if permission_denied(e) => {
                StoreError::NoWriteAccess {
                    db: display(url),
                    why: e.to_string(),
                }
            }
            _ => StoreError::Migrate {
                db: display(url),
                source,
            },
        });
    }
    Ok(conn)
}

/// Connects for reading; the schema must be there.
pub(super) async fn open_reader(url: &str) -> Result<PgPool, StoreError> {
    let pool = pool(options(url, "reader")?, url).await?;
    let has_schema: bool = sqlx::query_scalar("SELECT to_regclass('jobs') IS NOT NULL")
        .fetch_one(&pool)
        .await?;
    if !has_schema {
        return Err(StoreError::Missing(display(url)));
    }
    Ok(pool)
}

/// The statements `xfer sql` runs: those that only read by their kind.
/// Anything else (COPY, LOCK, DO, CALL, NOTIFY, PREPARE, CHECKPOINT,
/// ANALYZE, SET, …) is refused before it reaches the server.
const READING_STATEMENTS: [&str; 6] = ["select", "with", "values", "table", "show", "explain"];

/// The first keyword of `sql`, past whitespace, comments and parentheses.
fn first_keyword(sql: &str) -> String {
    let mut rest = sql;
    loop {
        let t = rest.trim_start();
        if let Some(r) = t.strip_prefix("--") {
            rest = r.split_once('\n').map_or("", |(_, r)| r);
        } else if let Some(r) = t.strip_prefix("/*") {
            rest = r.split_once("*/").map_or("", |(_, r)| r);
        } else if let Some(r) = t.strip_prefix('(') {
            rest = r;
        } else {
            return t
                .chars()
                .take_while(|c| c.is_ascii_alphabetic())
                .collect::<String>()
                .to_ascii_lowercase();
        }
    }
}

/// Runs one statement that only reads, guarded three ways:
/// * its kind must read (`READING_STATEMENTS`; the extended protocol takes
///   one statement, so `COMMIT; DELETE …` is refused too);
/// * it runs in a READ ONLY transaction that is rolled back, with a
///   statement timeout;
/// * where the user may (a superuser, or a member of `pg_read_all_data`), as
///   the role `pg_read_all_data`, which reads every table and view but may
///   not call the functions that act on the server (server files, backends,
///   replication slots, configuration).
pub(super) async fn query_read_only(
    conn: &mut PgConnection,
    sql: &str,
) -> Result<Table, StoreError> {
    let kind = first_keyword(sql);
    if !READING_STATEMENTS.contains(&kind.as_str()) {
        let why = if kind.is_empty() {
            "it is not a statement"
        } else {
            "on PostgreSQL `xfer sql` runs SELECT, WITH, VALUES, TABLE, SHOW and EXPLAIN only"
        };
        return Err(StoreError::NotReadOnly {
            statement: sql.trim().to_owned(),
            why,
        });
    }
    let mut tx = conn.begin().await?;
    sqlx::query("SET TRANSACTION READ ONLY")
        .execute(&mut *tx)
        .await?;
    sqlx::query(&format!("SET LOCAL statement_timeout = '{SQL_TIMEOUT}'"))
        .execute(&mut *tx)
        .await?;
    let may_read_all: bool = sqlx::query_scalar(
        "SELECT CASE WHEN EXISTS (SELECT 1 FROM pg_roles WHERE rolname = 'pg_read_all_data')
                     THEN pg_has_role(current_user, 'pg_read_all_data', 'MEMBER') ELSE false END",
    )
    .fetch_one(&mut *tx)
    .await?;
    if may_read_all {
        sqlx::query("SET LOCAL ROLE pg_read_all_data")
            .execute(&mut *tx)
            .await?;
    }
    let rows = sqlx::query(sql)
        .fetch_all(&mut *tx)
        .await
        .map_err(|e| refused(sql, e))?;
    tx.rollback().await?;
    table(&rows)
}

fn refused(sql: &str, e: sqlx::Error) -> StoreError {
    let Some(db) = e.as_database_error() else {
        return e.into();
    };
    match db.code().as_deref() {
        // read_only_sql_transaction, insufficient_privilege
        Some("25006") => StoreError::NotReadOnly {
            statement: sql.trim().to_owned(),
            why: "it would write to the database",
        },
        Some("42501") => StoreError::NotReadOnly {
            statement: sql.trim().to_owned(),
            why: "it needs a privilege beyond reading",
        },
        Some("42601") if db.message().contains("multiple commands") => StoreError::BadSql(
            "PostgreSQL runs one statement per `xfer sql` (hint: run each statement on its own)"
                .into(),
        ),
        Some("57014") => {
            StoreError::BadSql(format!("the statement ran past the {SQL_TIMEOUT} limit"))
        }
        Some(c) if c.starts_with("42") || c.starts_with("22") => {
            StoreError::BadSql(db.message().to_owned())
        }
        _ => e.into(),
    }
}

/// Rows as text, printed as the SQLite side prints them: integers and
/// reals through Rust's formatting, NUMERIC as the nearest real (AVG and
/// SUM of integers are NUMERIC here, REAL or INTEGER in SQLite), booleans as
/// 1 and 0.
pub(super) fn table(rows: &[PgRow]) -> Result<Table, StoreError> {
    let mut table = Table::default();
    if let Some(first) = rows.first() {
        table.columns = first
            .columns()
            .iter()
            .map(|c| c.name().to_owned())
            .collect();
    }
    for row in rows {
        let mut cells = Vec::with_capacity(row.len());
        for (i, col) in row.columns().iter().enumerate() {
            let raw = row.try_get_raw(i)?;
            if raw.is_null() {
                cells.push(None);
                continue;
            }
            let ty = raw.type_info().name().to_owned();
            let text = match ty.as_str() {
                "INT8" => row.try_get::<i64, _>(i)?.to_string(),
                "INT4" => row.try_get::<i32, _>(i)?.to_string(),
                "INT2" => row.try_get::<i16, _>(i)?.to_string(),
                "FLOAT8" => format!("{}", row.try_get::<f64, _>(i)?),
                "FLOAT4" => format!("{}", row.try_get::<f32, _>(i)?),
                "BOOL" => (row.try_get::<bool, _>(i)? as u8).to_string(),
                "TEXT" | "VARCHAR" | "BPCHAR" | "NAME" | "UNKNOWN" => row.try_get::<String, _>(i)?,
                "\"CHAR\"" | "CHAR" => (row.try_get::<i8, _>(i)? as u8 as char).to_string(),
                "NUMERIC" => {
                    let bytes = match raw.format() {
                        PgValueFormat::Binary => raw.as_bytes().map_err(sqlx::Error::Decode)?,
                        PgValueFormat::Text => return Err(StoreError::BadSql("NUMERIC in text format".into())),
                    };
                    let decimal = numeric_text(bytes).ok_or_else(|| StoreError::BadSql(format!("column `{}`: malformed NUMERIC value", col.name())))?;
                    // Whole numbers (SUM of integers) print exactly, as SQLite's
                    // integers do; others as the nearest real, as SQLite's AVG.
                    match decimal.parse::<f64>() {
                        _ if !decimal.contains('.') => decimal,
                        Ok(v) if v.is_finite() => format!("{v}"),
                        _ => decimal,
                    }
                }
                other => {
                    return Err(StoreError::BadSql(format!(
                        "column `{}` has the PostgreSQL type {other}, which `xfer sql` does not print\n  (hint: cast it, e.g. CAST({} AS TEXT))",
                        col.name(),
                        col.name()
                    )))
                }
            };
            cells.push(Some(text));
        }
        table.rows.push(cells);
    }
    Ok(table)
}

/// The decimal text of a NUMERIC in PostgreSQL's binary format: ndigits,
/// weight, sign, dscale (four big-endian 16-bit words), then ndigits
/// base-10000 digits, the first worth 10000^weight.
fn numeric_text(b: &[u8]) -> Option<String> {
    let word = |i: usize| {
        b.get(2 * i..2 * i + 2)
            .map(|w| u16::from_be_bytes([w[0], w[1]]))
    };
    let (ndigits, weight, sign, dscale) = (
        word(0)? as usize,
        word(1)? as i16 as i64,
        word(2)?,
        word(3)? as usize,
    );
    match sign {
        0x0000 | 0x4000 => {}
        0xC000 => return Some("NaN".into()),
        0xD000 => return Some("inf".into()),
        0xF000 => return Some("-inf".into()),
        _ => return None,
    }
    let digits: Vec<u16> = (0..ndigits).map(|i| word(4 + i)).collect::<Option<_>>()?;
    if digits.iter().any(|d| *d >= 10_000) {
        return None;
    }
    // Integer part: groups at powers weight..0; fraction: groups at -1, -2, ...
    let group = |power: i64| -> u16 {
        let idx = weight - power;
        if idx < 0 || idx as usize >= digits.len() {
            0
        } else {
            digits[idx as usize]
        }
    };
    let mut int = String::new();
    for p in (0..=weight.max(0)).rev() {
        let g = group(p);
        if int.is_empty() {
            int = g.to_string()
        } else {
            int += &format!("{g:04}")
        }
    }
    if weight < 0 {
        int = "0".into();
    }
    let groups = dscale.div_ceil(4);
    let mut frac: String = (1..=groups as i64)
        .map(|k| format!("{:04}", group(-k)))
        .collect();
    frac.truncate(dscale);
    let neg = sign == 0x4000 && (int != "0" || frac.bytes().any(|c| c != b'0'));
    Some(format!(
        "{}{int}{}{frac}",
        if neg { "-" } else { "" },
        if dscale > 0 { "." } else { "" }
    ))
}

#[cfg(test)]
mod tests {
    use super::numeric_text;

    fn numeric(ndigits: u16, weight: i16, sign: u16, dscale: u16, digits: &[u16]) -> Vec<u8> {
        let mut b = Vec::new();
        for w in [ndigits, weight as u16, sign, dscale].iter().chain(digits) {
            b.extend_from_slice(&w.to_be_bytes());
        }
        b
    }

    #[test]
    fn decodes_numeric() {
        // 12345.678 = [1, 2345, 6780] weight 1, dscale 3
        assert_eq!(
            numeric_text(&numeric(3, 1, 0, 3, &[1, 2345, 6780])).as_deref(),
            Some("12345.678")
        );
        // 0.5000000000000000 (AVG of 0 and 1): [5000] weight -1, dscale 16
        assert_eq!(
            numeric_text(&numeric(1, -1, 0, 16, &[5000])).as_deref(),
            Some("0.5000000000000000")
        );
        // -0.0012: [12] weight -1, dscale 4
        assert_eq!(
            numeric_text(&numeric(1, -1, 0x4000, 4, &[12])).as_deref(),
            Some("-0.0012")
        );
        // 20000 (SUM): [2] weight 1, dscale 0
        assert_eq!(
            numeric_text(&numeric(1, 1, 0, 0, &[2])).as_deref(),
            Some("20000")
        );
        // 0: no digits
        assert_eq!(
            numeric_text(&numeric(0, 0, 0, 0, &[])).as_deref(),
            Some("0")
        );
        assert_eq!(
            numeric_text(&numeric(0, 0, 0xC000, 0, &[])).as_deref(),
            Some("NaN")
        );
        assert_eq!(numeric_text(&[0, 1]), None);
        assert_eq!(numeric_text(&numeric(1, 0, 0, 0, &[10_000])), None);
    }
}
