//! The SQLite store through sqlx: opening with WAL and migrations, the one
//! writer that records the plan and consumes `JobEvent`s, the single-run
//! lock, and the read-only query path behind `xfer sql`.
use std::collections::HashMap;
use std::fs::File;
use std::path::{Path, PathBuf};
use std::time::Duration;

use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePool, SqlitePoolOptions, SqliteRow, SqliteSynchronous};
use sqlx::{Column, Row, ValueRef};

use crate::exec::JobEvent;
use crate::plan::{JobId, Plan};
use crate::sim::Task;

/// A recording a spec uses, as stored.
#[derive(Clone, Debug, PartialEq)]
pub struct RecordingRow {
    pub sha256: String,
    pub name: String,
    pub file: String,
    pub synthetic: bool,
    pub source: String,
    pub tracks: usize,
    pub rows: usize,
    pub duration_s: f64,
}

/// Store errors.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    #[error("cannot open the database {path}: {source}")]
    Open { path: PathBuf, source: sqlx::Error },
    #[error("cannot migrate the database {path}: {source}")]
    Migrate { path: PathBuf, source: sqlx::migrate::MigrateError },
    #[error("database error: {0}")]
    Sql(#[from] sqlx::Error),
    #[error("another `xfer run` is using {db} (pid {pid})\n  (hint: wait for it to finish, or stop it with Ctrl-C; a crashed run releases the lock by itself)")]
    Busy { db: PathBuf, pid: String },
    #[error("no database at {0}\n  (hint: run `xfer run SPEC` first, or pass --db PATH)")]
    Missing(PathBuf),
    #[error("cannot use {path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
}

/// State of a job as stored.
#[derive(Clone, Debug, PartialEq)]
pub struct JobState {
    pub status: String,
    pub progress: i64,
    pub checkpoint_sha256: Option<String>,
}

/// A query result as text.
#[derive(Clone, Debug, Default)]
pub struct Table {
    pub columns: Vec<String>,
    pub rows: Vec<Vec<Option<String>>>,
}

/// A connection to the store.
pub struct Store {
    rt: tokio::runtime::Runtime,
    pool: SqlitePool,
    attempts: HashMap<JobId, i64>,
    sweep: Option<i64>,
    _lock: Option<File>,
}

fn now() -> String {
    let t = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap_or_default();
    format!("{}.{:03}", t.as_secs(), t.subsec_millis())
}

fn runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_current_thread().enable_all().build().expect("tokio runtime")
}

/// Takes the exclusive run lock `DB.lock` (released by the OS if we die).
fn lock(db: &Path) -> Result<File, StoreError> {
    let path = PathBuf::from(format!("{}.lock", db.display()));
    let io = |source| StoreError::Io { path: path.clone(), source };
    let mut f = std::fs::OpenOptions::new().read(true).write(true).create(true).truncate(false).open(&path).map_err(io)?;
    use std::os::fd::AsRawFd;
    // SAFETY: flock on a file descriptor we own.
    let rc = unsafe { libc::flock(f.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) };
    if rc != 0 {
        let pid = std::fs::read_to_string(&path).unwrap_or_default().trim().to_owned();
        return Err(StoreError::Busy { db: db.to_owned(), pid: if pid.is_empty() { "unknown".into() } else { pid } });
    }
    use std::io::{Seek, Write};
    f.set_len(0).map_err(io)?;
    f.seek(std::io::SeekFrom::Start(0)).map_err(io)?;
    write!(f, "{}", std::process::id()).map_err(io)?;
    Ok(f)
}

impl Store {
    /// Opens (creating it if needed) the database for writing, and takes the run lock.
    pub fn open_writer(path: &Path) -> Result<Store, StoreError> {
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|source| StoreError::Io { path: dir.to_owned(), source })?;
        }
        let lock = lock(path)?;
        let rt = runtime();
        let opts = SqliteConnectOptions::new()
            .filename(path)
            .create_if_missing(true)
            .journal_mode(SqliteJournalMode::Wal)
            .synchronous(SqliteSynchronous::Normal)
            .foreign_keys(true)
            .busy_timeout(Duration::from_secs(10));
        let pool = rt
            .block_on(SqlitePoolOptions::new().max_connections(1).connect_with(opts))
            .map_err(|source| StoreError::Open { path: path.to_owned(), source })?;
        rt.block_on(sqlx::migrate!("./migrations").run(&pool))
            .map_err(|source| StoreError::Migrate { path: path.to_owned(), source })?;
        Ok(Store { rt, pool, attempts: HashMap::new(), sweep: None, _lock: Some(lock) })
    }

    /// Opens an existing database read-only (queries, status).
    pub fn open_reader(path: &Path) -> Result<Store, StoreError> {
        if !path.exists() {
            return Err(StoreError::Missing(path.to_owned()));
        }
        let rt = runtime();
        let opts = SqliteConnectOptions::new().filename(path).read_only(true).busy_timeout(Duration::from_secs(10));
        let pool = rt
            .block_on(SqlitePoolOptions::new().max_connections(1).connect_with(opts))
            .map_err(|source| StoreError::Open { path: path.to_owned(), source })?;
        Ok(Store { rt, pool, attempts: HashMap::new(), sweep: None, _lock: None })
    }

    /// Starts a sweep: stale `running` rows from a crashed run become `interrupted`.
    pub fn begin_sweep(&mut self, spec_file: &str, spec_sha256: &str) -> Result<i64, StoreError> {
        let t = now();
        let id = self.rt.block_on(async {
            let mut tx = self.pool.begin().await?;
            sqlx::query("UPDATE attempts SET status = 'interrupted', finished_at = ?1 WHERE status = 'running'").bind(&t).execute(&mut *tx).await?;
            sqlx::query("UPDATE jobs SET status = 'interrupted', updated_at = ?1 WHERE status = 'running'").bind(&t).execute(&mut *tx).await?;
            sqlx::query("UPDATE sweeps SET status = 'interrupted', finished_at = ?1 WHERE status = 'running'").bind(&t).execute(&mut *tx).await?;
            let id = sqlx::query("INSERT INTO sweeps (spec_file, spec_sha256, started_at, status) VALUES (?1, ?2, ?3, 'running')")
                .bind(spec_file)
                .bind(spec_sha256)
                .bind(&t)
                .execute(&mut *tx)
                .await?
                .last_insert_rowid();
            tx.commit().await?;
            Ok::<i64, sqlx::Error>(id)
        })?;
        self.sweep = Some(id);
        Ok(id)
    }

    /// Ends the sweep with `status` (done, failed, interrupted).
    pub fn finish_sweep(&mut self, status: &str) -> Result<(), StoreError> {
        if let Some(id) = self.sweep {
            self.rt.block_on(
                sqlx::query("UPDATE sweeps SET status = ?1, finished_at = ?2 WHERE id = ?3").bind(status).bind(now()).bind(id).execute(&self.pool),
            )?;
        }
        Ok(())
    }

    /// Records the recordings a spec uses, every job and stage entry of
    /// the plan (new jobs as pending).
    pub fn record_plan(&mut self, spec_file: &str, recordings: &[RecordingRow], plan: &Plan) -> Result<(), StoreError> {
        let t = now();
        let sha = |task: &Task| match task {
            Task::Recorded(r) => Some(r.sha256.clone()),
            Task::Sumo(_) => None,
        };
        self.rt.block_on(async {
            let mut tx = self.pool.begin().await?;
            for r in recordings {
                sqlx::query(
                    "INSERT INTO recordings (sha256, name, file, synthetic, source, tracks, rows, duration_s)
                     VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8)
                     ON CONFLICT(sha256) DO UPDATE SET name = excluded.name, file = excluded.file",
                )
                .bind(&r.sha256)
                .bind(&r.name)
                .bind(&r.file)
                .bind(r.synthetic)
                .bind(&r.source)
                .bind(r.tracks as i64)
                .bind(r.rows as i64)
                .bind(r.duration_s)
                .execute(&mut *tx)
                .await?;
            }
            for r in &plan.runs {
                let params = r.spec.params_text();
                sqlx::query(
                    "INSERT INTO jobs (id, kind, task, seed, iterations, init_job, init_iteration, params, status, updated_at, recording_sha256)
                     VALUES (?1, 'train', ?2, ?3, ?4, ?5, ?6, ?7, 'pending', ?8, ?9)
                     ON CONFLICT(id) DO UPDATE SET iterations = excluded.iterations",
                )
                .bind(&r.id)
                .bind(r.spec.task.name())
                .bind(r.spec.seed as i64)
                .bind(r.iterations as i64)
                .bind(r.spec.init.as_ref().map(|m| m.run.clone()))
                .bind(r.spec.init.as_ref().map(|m| m.iteration as i64))
                .bind(params)
                .bind(&t)
                .bind(sha(&r.spec.task))
                .execute(&mut *tx)
                .await?;
            }
            for e in &plan.evals {
                let params = e.spec.params_text();
                let model_seed = plan.runs.iter().find(|r| r.id == e.spec.model.run).map(|r| r.spec.seed).unwrap_or(0);
                sqlx::query(
                    "INSERT INTO jobs (id, kind, task, seed, model_job, model_iteration, episodes, eval_seed, params, status, updated_at, recording_sha256)
                     VALUES (?1, 'evaluate', ?2, ?3, ?4, ?5, ?6, ?7, ?8, 'pending', ?9, ?10)
                     ON CONFLICT(id) DO NOTHING",
                )
                .bind(&e.id)
                .bind(e.spec.task.name())
                .bind(model_seed as i64)
                .bind(&e.spec.model.run)
                .bind(e.spec.model.iteration as i64)
                .bind(e.spec.episodes as i64)
                .bind(e.spec.seed as i64)
                .bind(params)
                .bind(&t)
                .bind(sha(&e.spec.task))
                .execute(&mut *tx)
                .await?;
            }
            for en in &plan.entries {
                sqlx::query(
                    "INSERT INTO stage_jobs (spec_file, stage, bindings, seed, job_id, iteration) VALUES (?1, ?2, ?3, ?4, ?5, ?6)
                     ON CONFLICT(spec_file, stage, bindings, seed) DO UPDATE SET job_id = excluded.job_id, iteration = excluded.iteration",
                )
                .bind(spec_file)
                .bind(&en.stage)
                .bind(&en.bindings)
                .bind(en.seed as i64)
                .bind(&en.job)
                .bind(en.iteration.map(|i| i as i64))
                .execute(&mut *tx)
                .await?;
            }
            tx.commit().await
        })?;
        Ok(())
    }

    /// The stored state of a job.
    pub fn job_state(&self, id: &str) -> Result<Option<JobState>, StoreError> {
        let row = self.rt.block_on(
            sqlx::query("SELECT status, progress, checkpoint_sha256 FROM jobs WHERE id = ?1").bind(id).fetch_optional(&self.pool),
        )?;
        Ok(row.map(|r| JobState { status: r.get(0), progress: r.get(1), checkpoint_sha256: r.get(2) }))
    }

    /// The job a stage entry was answered by before this plan, if any.
    pub fn previous_entry_job(&self, spec_file: &str, stage: &str, bindings: &str, seed: u64) -> Result<Option<String>, StoreError> {
        let row = self.rt.block_on(
            sqlx::query("SELECT job_id FROM stage_jobs WHERE spec_file = ?1 AND stage = ?2 AND bindings = ?3 AND seed = ?4")
                .bind(spec_file)
                .bind(stage)
                .bind(bindings)
                .bind(seed as i64)
                .fetch_optional(&self.pool),
        )?;
        Ok(row.map(|r| r.get(0)))
    }

    /// The stored checkpoint hash of a run at an iteration.
    pub fn checkpoint_sha(&self, job: &str, iteration: u64) -> Result<Option<String>, StoreError> {
        let row = self.rt.block_on(
            sqlx::query("SELECT sha256 FROM checkpoints WHERE job_id = ?1 AND iteration = ?2").bind(job).bind(iteration as i64).fetch_optional(&self.pool),
        )?;
        Ok(row.map(|r| r.get(0)))
    }

    /// Records one event; each is one transaction, so a crash between two
    /// events loses nothing already written and duplicates nothing.
    pub fn apply(&mut self, event: &JobEvent) -> Result<(), StoreError> {
        let t = now();
        let sweep = self.sweep.unwrap_or(0);
        match event {
            JobEvent::Started { job, .. } => {
                let id = self.rt.block_on(async {
                    let mut tx = self.pool.begin().await?;
                    sqlx::query("UPDATE jobs SET status = 'running', updated_at = ?2 WHERE id = ?1").bind(job).bind(&t).execute(&mut *tx).await?;
                    let id = sqlx::query("INSERT INTO attempts (job_id, sweep_id, started_at, status) VALUES (?1, ?2, ?3, 'running')")
                        .bind(job)
                        .bind(sweep)
                        .bind(&t)
                        .execute(&mut *tx)
                        .await?
                        .last_insert_rowid();
                    tx.commit().await?;
                    Ok::<i64, sqlx::Error>(id)
                })?;
                self.attempts.insert(job.clone(), id);
            }
            JobEvent::Progress { job, iteration, .. } => {
                self.rt.block_on(
                    sqlx::query("UPDATE jobs SET progress = ?2, updated_at = ?3 WHERE id = ?1").bind(job).bind(*iteration as i64).bind(&t).execute(&self.pool),
                )?;
            }
            JobEvent::Curve { job, point } => {
                self.rt.block_on(
                    sqlx::query(
                        "INSERT OR REPLACE INTO curve_points (job_id, eval_task, iteration, episodes, successes, collisions, timeouts, mean_time_to_cross)
                         VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8)",
                    )
                    .bind(job)
                    .bind(&point.task)
                    .bind(point.iteration as i64)
                    .bind(point.episodes as i64)
                    .bind(point.successes as i64)
                    .bind(point.collisions as i64)
                    .bind(point.timeouts as i64)
                    .bind((!point.mean_time_to_cross.is_nan()).then_some(point.mean_time_to_cross))
                    .execute(&self.pool),
                )?;
            }
            JobEvent::Checkpoint { job, iteration, path, sha256 } => {
                self.rt.block_on(async {
                    let mut tx = self.pool.begin().await?;
                    sqlx::query("INSERT OR REPLACE INTO checkpoints (job_id, iteration, path, sha256) VALUES (?1, ?2, ?3, ?4)")
                        .bind(job)
                        .bind(*iteration as i64)
                        .bind(path.to_string_lossy().into_owned())
                        .bind(sha256)
                        .execute(&mut *tx)
                        .await?;
                    sqlx::query("UPDATE jobs SET progress = MAX(progress, ?2), updated_at = ?3 WHERE id = ?1").bind(job).bind(*iteration as i64).bind(&t).execute(&mut *tx).await?;
                    tx.commit().await
                })?;
            }
            JobEvent::Evaluated { job, result } => {
                self.rt.block_on(
                    sqlx::query(
                        "INSERT OR REPLACE INTO evaluations (job_id, episodes, successes, collisions, timeouts, success_low, success_high, mean_time_to_cross)
                         VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8)",
                    )
                    .bind(job)
                    .bind(result.episodes as i64)
                    .bind(result.successes as i64)
                    .bind(result.collisions as i64)
                    .bind(result.timeouts as i64)
                    .bind(result.success_low)
                    .bind(result.success_high)
                    .bind(result.mean_time_to_cross)
                    .execute(&self.pool),
                )?;
            }
            JobEvent::Finished { job, .. } => self.close(job, "done", None, None, &t)?,
            JobEvent::Failed { job, error, stderr } => self.close(job, "failed", Some(error), Some(stderr), &t)?,
            JobEvent::Interrupted { job } => self.close(job, "interrupted", None, None, &t)?,
        }
        Ok(())
    }

    fn close(&mut self, job: &str, status: &str, error: Option<&str>, stderr: Option<&str>, t: &str) -> Result<(), StoreError> {
        let attempt = self.attempts.remove(job);
        self.rt.block_on(async {
            let mut tx = self.pool.begin().await?;
            // A finished run's final checkpoint hash, for resume checks.
            sqlx::query(
                "UPDATE jobs SET status = ?2, updated_at = ?3,
                   checkpoint_sha256 = (SELECT sha256 FROM checkpoints c WHERE c.job_id = jobs.id ORDER BY iteration DESC LIMIT 1)
                 WHERE id = ?1",
            )
            .bind(job)
            .bind(status)
            .bind(t)
            .execute(&mut *tx)
            .await?;
            if let Some(a) = attempt {
                sqlx::query("UPDATE attempts SET status = ?2, finished_at = ?3, error = ?4, stderr = ?5 WHERE id = ?1")
                    .bind(a)
                    .bind(status)
                    .bind(t)
                    .bind(error)
                    .bind(stderr)
                    .execute(&mut *tx)
                    .await?;
            }
            tx.commit().await
        })?;
        Ok(())
    }

    /// Runs any SQL on this connection and returns the rows as text.
    pub fn query(&self, sql: &str) -> Result<Table, StoreError> {
        let rows: Vec<SqliteRow> = self.rt.block_on(sqlx::query(sql).fetch_all(&self.pool))?;
        let mut table = Table::default();
        if let Some(first) = rows.first() {
            table.columns = first.columns().iter().map(|c| c.name().to_owned()).collect();
        }
        for row in &rows {
            let mut cells = Vec::new();
            for i in 0..row.columns().len() {
                let raw = row.try_get_raw(i)?;
                if raw.is_null() {
                    cells.push(None);
                    continue;
                }
                let text = if let Ok(v) = row.try_get::<i64, _>(i) {
                    v.to_string()
                } else if let Ok(v) = row.try_get::<f64, _>(i) {
                    format!("{v}")
                } else if let Ok(v) = row.try_get::<String, _>(i) {
                    v
                } else {
                    "<blob>".to_owned()
                };
                cells.push(Some(text));
            }
            table.rows.push(cells);
        }
        Ok(table)
    }
}

/// How `render` prints a table.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Format {
    Text,
    Csv,
    Json,
}

fn csv_cell(s: &str) -> String {
    if s.contains([',', '"', '\n']) { format!("\"{}\"", s.replace('"', "\"\"")) } else { s.to_owned() }
}

/// A query result as an aligned text table, CSV, or JSON (an array of objects).
pub fn render(t: &Table, format: Format) -> String {
    match format {
        Format::Csv => {
            let mut out = t.columns.iter().map(|c| csv_cell(c)).collect::<Vec<_>>().join(",") + "\n";
            for r in &t.rows {
                out += &(r.iter().map(|c| c.as_deref().map(csv_cell).unwrap_or_default()).collect::<Vec<_>>().join(",") + "\n");
            }
            out
        }
        Format::Json => {
            let rows: Vec<serde_json::Value> = t
                .rows
                .iter()
                .map(|r| {
                    let obj = t.columns.iter().zip(r).map(|(c, v)| {
                        let val = match v {
                            None => serde_json::Value::Null,
                            Some(s) => s.parse::<i64>().map(serde_json::Value::from).or_else(|_| s.parse::<f64>().map(serde_json::Value::from)).unwrap_or_else(|_| serde_json::Value::from(s.as_str())),
                        };
                        (c.clone(), val)
                    });
                    serde_json::Value::Object(obj.collect())
                })
                .collect();
            serde_json::to_string_pretty(&rows).unwrap_or_default() + "\n"
        }
        Format::Text => {
            if t.columns.is_empty() {
                return "(no rows)\n".to_owned();
            }
            let cell = |c: &Option<String>| c.clone().unwrap_or_else(|| "NULL".into());
            let widths: Vec<usize> = (0..t.columns.len())
                .map(|i| t.rows.iter().map(|r| cell(&r[i]).chars().count()).chain([t.columns[i].chars().count()]).max().unwrap_or(0))
                .collect();
            let line = |cells: Vec<String>| cells.iter().zip(&widths).map(|(c, w)| format!("{c:<w$}")).collect::<Vec<_>>().join("  ").trim_end().to_owned() + "\n";
            let mut out = line(t.columns.clone());
            out += &line(widths.iter().map(|w| "-".repeat(*w)).collect());
            for r in &t.rows {
                out += &line(r.iter().map(cell).collect());
            }
            out
        }
    }
}
