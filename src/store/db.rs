//! The SQLite store through sqlx: opening with WAL and migrations, the one
//! writer that records the plan and consumes `JobEvent`s (a journal batch is
//! applied in one transaction with its end offset, once), the single-run
//! lock, and the read-only query path behind `xfer sql`.
use std::collections::HashMap;
use std::fs::File;
use std::path::{Path, PathBuf};
use std::time::Duration;

use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePool, SqlitePoolOptions, SqliteRow, SqliteSynchronous};
use sqlx::{Column, Row, ValueRef};

use crate::exec::journal::{Batch, Entry};
use crate::exec::{Exit, JobEvent, OpenSubmission};
use crate::plan::{JobId, JobStatus, Plan};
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
    #[error("`xfer sql` runs read-only statements only; refused: {statement}\n  (hint: {why}; query the tables and views with SELECT, or copy the file to change it)")]
    NotReadOnly { statement: String, why: &'static str },
    #[error("invalid SQL: {0}")]
    BadSql(String),
}

/// State of a job as stored.
#[derive(Clone, Debug, PartialEq)]
pub struct JobState {
    pub status: JobStatus,
    pub progress: i64,
    pub checkpoint_sha256: Option<String>,
    /// Journal bytes ingested.
    pub journal_offset: u64,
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
                .bind(r.id.as_str())
                .bind(r.spec.task.name())
                .bind(r.spec.seed as i64)
                .bind(r.iterations as i64)
                .bind(r.spec.init.as_ref().map(|m| m.run.to_string()))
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
                .bind(e.id.as_str())
                .bind(e.spec.task.name())
                .bind(model_seed as i64)
                .bind(e.spec.model.run.as_str())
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
                .bind(en.job.as_str())
                .bind(en.iteration.map(|i| i as i64))
                .execute(&mut *tx)
                .await?;
            }
            tx.commit().await
        })?;
        Ok(())
    }

    /// The stored state of a job.
    pub fn job_state(&self, id: &JobId) -> Result<Option<JobState>, StoreError> {
        let row = self.rt.block_on(
            sqlx::query("SELECT status, progress, checkpoint_sha256, journal_offset FROM jobs WHERE id = ?1").bind(id.as_str()).fetch_optional(&self.pool),
        )?;
        let Some(r) = row else { return Ok(None) };
        let status: String = r.get(0);
        let status = JobStatus::parse(&status).ok_or_else(|| sqlx::Error::Decode(format!("unknown job status `{status}`").into()))?;
        Ok(Some(JobState { status, progress: r.get(1), checkpoint_sha256: r.get(2), journal_offset: r.get::<i64, _>(3) as u64 }))
    }

    /// The stored checkpoints of a run: iteration → SHA-256.
    pub fn checkpoints_of(&self, job: &JobId) -> Result<std::collections::BTreeMap<u64, String>, StoreError> {
        let rows = self.rt.block_on(sqlx::query("SELECT iteration, sha256 FROM checkpoints WHERE job_id = ?1").bind(job.as_str()).fetch_all(&self.pool))?;
        Ok(rows.into_iter().map(|r| (r.get::<i64, _>(0) as u64, r.get(1))).collect())
    }

    /// Cluster submissions not seen to end, of these jobs.
    pub fn open_submissions(&self) -> Result<Vec<OpenSubmission>, StoreError> {
        let rows = self.rt.block_on(sqlx::query("SELECT job_id, name, slurm_id FROM submissions WHERE state = 'submitted' ORDER BY rowid").fetch_all(&self.pool))?;
        Ok(rows
            .into_iter()
            .map(|r| OpenSubmission { job: JobId::new(r.get::<String, _>(0)), name: r.get(1), slurm_id: r.get::<Option<i64>, _>(2).map(|i| i as u64) })
            .collect())
    }

    /// How many submissions each job has had (names count them).
    pub fn submission_counts(&self) -> Result<HashMap<JobId, usize>, StoreError> {
        let rows = self.rt.block_on(sqlx::query("SELECT job_id, COUNT(*) FROM submissions GROUP BY job_id").fetch_all(&self.pool))?;
        Ok(rows.into_iter().map(|r| (JobId::new(r.get::<String, _>(0)), r.get::<i64, _>(1) as usize)).collect())
    }

    /// Marks submissions as ended (gone from the cluster, or cancelled).
    pub fn end_submissions(&mut self, names: &[String]) -> Result<(), StoreError> {
        self.rt.block_on(async {
            let mut tx = self.pool.begin().await?;
            for n in names {
                sqlx::query("UPDATE submissions SET state = 'ended' WHERE name = ?1").bind(n).execute(&mut *tx).await?;
            }
            tx.commit().await
        })?;
        Ok(())
    }

    /// Records a checkpoint found on disk without a journal entry (verified
    /// by its own hash by the caller).
    pub fn adopt_checkpoint(&mut self, job: &JobId, iteration: u64, path: &Path, sha256: &str, numerics: Option<&str>) -> Result<(), StoreError> {
        self.rt.block_on(async {
            let mut tx = self.pool.begin().await?;
            put_checkpoint(&mut tx, job, iteration, path, sha256).await?;
            sqlx::query("UPDATE checkpoints SET numerics = ?3 WHERE job_id = ?1 AND iteration = ?2")
                .bind(job.as_str())
                .bind(iteration as i64)
                .bind(numerics)
                .execute(&mut *tx)
                .await?;
            tx.commit().await
        })?;
        Ok(())
    }

    /// Marks a run done from its verified final checkpoint (found on disk
    /// when its journal's last word was cut off).
    pub fn mark_done(&mut self, job: &JobId, iteration: u64, sha256: &str) -> Result<(), StoreError> {
        self.rt.block_on(
            sqlx::query("UPDATE jobs SET status = 'done', checkpoint_sha256 = ?2, progress = MAX(progress, ?3), updated_at = ?4 WHERE id = ?1")
                .bind(job.as_str())
                .bind(sha256)
                .bind(iteration as i64)
                .bind(now())
                .execute(&self.pool),
        )?;
        Ok(())
    }

    /// The job a stage entry was answered by before this plan, if any.
    pub fn previous_entry_job(&self, spec_file: &str, stage: &str, bindings: &str, seed: u64) -> Result<Option<JobId>, StoreError> {
        let row = self.rt.block_on(
            sqlx::query("SELECT job_id FROM stage_jobs WHERE spec_file = ?1 AND stage = ?2 AND bindings = ?3 AND seed = ?4")
                .bind(spec_file)
                .bind(stage)
                .bind(bindings)
                .bind(seed as i64)
                .fetch_optional(&self.pool),
        )?;
        Ok(row.map(|r| JobId::new(r.get::<String, _>(0))))
    }

    /// The stored checkpoint hash of a run at an iteration.
    pub fn checkpoint_sha(&self, job: &JobId, iteration: u64) -> Result<Option<String>, StoreError> {
        let row = self.rt.block_on(
            sqlx::query("SELECT sha256 FROM checkpoints WHERE job_id = ?1 AND iteration = ?2").bind(job.as_str()).bind(iteration as i64).fetch_optional(&self.pool),
        )?;
        Ok(row.map(|r| r.get(0)))
    }

    /// Records one event; each is one transaction, so a crash between two
    /// events loses nothing already written and duplicates nothing. A
    /// journal batch is applied only if the stored offset is where it starts
    /// (or it starts at 0: a journal re-read whole, whose rows are upserts).
    pub fn apply(&mut self, event: &JobEvent) -> Result<(), StoreError> {
        let t = now();
        let sweep = self.sweep.unwrap_or(0);
        match event {
            JobEvent::Started { job, .. } => {
                let id = self.rt.block_on(async {
                    let mut tx = self.pool.begin().await?;
                    sqlx::query("UPDATE jobs SET status = 'running', updated_at = ?2 WHERE id = ?1").bind(job.as_str()).bind(&t).execute(&mut *tx).await?;
                    let id = sqlx::query("INSERT INTO attempts (job_id, sweep_id, started_at, status) VALUES (?1, ?2, ?3, 'running')")
                        .bind(job.as_str())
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
                    sqlx::query("UPDATE jobs SET progress = MAX(progress, ?2), updated_at = ?3 WHERE id = ?1")
                        .bind(job.as_str())
                        .bind(*iteration as i64)
                        .bind(&t)
                        .execute(&self.pool),
                )?;
            }
            JobEvent::Journal { job, batch } => self.ingest(job, batch)?,
            JobEvent::Submitted { job, name, slurm_id } => {
                self.rt.block_on(
                    sqlx::query(
                        "INSERT INTO submissions (name, job_id, slurm_id, submitted_at, state) VALUES (?1, ?2, ?3, ?4, 'submitted')
                         ON CONFLICT(name) DO UPDATE SET slurm_id = COALESCE(excluded.slurm_id, slurm_id)",
                    )
                    .bind(name)
                    .bind(job.as_str())
                    .bind(slurm_id.map(|i| i as i64))
                    .bind(&t)
                    .execute(&self.pool),
                )?;
            }
            JobEvent::Exited { job, exit, stderr, .. } => {
                let (status, error) = match exit {
                    Exit::Done => (JobStatus::Done, None),
                    Exit::Interrupted => (JobStatus::Interrupted, None),
                    Exit::Failed(e) => (JobStatus::Failed, Some(e.as_str())),
                };
                self.close(job, status, error, Some(stderr), &t)?
            }
        }
        Ok(())
    }

    /// Applies a journal batch and its end offset in one transaction.
    pub fn ingest(&mut self, job: &JobId, batch: &Batch) -> Result<(), StoreError> {
        let t = now();
        self.rt.block_on(async {
            let mut tx = self.pool.begin().await?;
            let stored: Option<i64> = sqlx::query_scalar("SELECT journal_offset FROM jobs WHERE id = ?1").bind(job.as_str()).fetch_optional(&mut *tx).await?;
            let Some(stored) = stored else { return Ok(()) };
            if batch.from != 0 && stored as u64 != batch.from {
                return Ok(()); // applied before
            }
            for entry in &batch.entries {
                match entry {
                    Entry::Curve(p) => {
                        sqlx::query(
                            "INSERT OR REPLACE INTO curve_points (job_id, eval_task, iteration, episodes, successes, collisions, timeouts, mean_time_to_cross)
                             VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8)",
                        )
                        .bind(job.as_str())
                        .bind(&p.task)
                        .bind(p.iteration as i64)
                        .bind(p.episodes as i64)
                        .bind(p.successes as i64)
                        .bind(p.collisions as i64)
                        .bind(p.timeouts as i64)
                        .bind(p.mean_time_to_cross)
                        .execute(&mut *tx)
                        .await?;
                    }
                    Entry::Checkpoint { iteration, path, sha256, numerics } => {
                        put_checkpoint(&mut tx, job, *iteration, path, sha256).await?;
                        if numerics.is_some() {
                            sqlx::query("UPDATE checkpoints SET numerics = ?3 WHERE job_id = ?1 AND iteration = ?2")
                                .bind(job.as_str())
                                .bind(*iteration as i64)
                                .bind(numerics)
                                .execute(&mut *tx)
                                .await?;
                        }
                    }
                    Entry::Evaluated(result) => {
                        sqlx::query(
                            "INSERT OR REPLACE INTO evaluations (job_id, episodes, successes, collisions, timeouts, success_low, success_high, mean_time_to_cross)
                             VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8)",
                        )
                        .bind(job.as_str())
                        .bind(result.episodes as i64)
                        .bind(result.successes as i64)
                        .bind(result.collisions as i64)
                        .bind(result.timeouts as i64)
                        .bind(result.success_low)
                        .bind(result.success_high)
                        .bind(result.mean_time_to_cross)
                        .execute(&mut *tx)
                        .await?;
                    }
                    Entry::Finished { checkpoint } => {
                        let (iteration, sha) = match checkpoint {
                            Some((i, s)) => (Some(*i as i64), Some(s.as_str())),
                            None => (None, None),
                        };
                        sqlx::query(
                            "UPDATE jobs SET status = 'done', checkpoint_sha256 = ?2, progress = MAX(progress, COALESCE(?3, progress)), updated_at = ?4 WHERE id = ?1",
                        )
                        .bind(job.as_str())
                        .bind(sha)
                        .bind(iteration)
                        .bind(&t)
                        .execute(&mut *tx)
                        .await?;
                    }
                    Entry::Started { .. } => {}
                    Entry::Failed { .. } => {
                        sqlx::query("UPDATE jobs SET status = 'failed', updated_at = ?2 WHERE id = ?1").bind(job.as_str()).bind(&t).execute(&mut *tx).await?;
                    }
                }
            }
            sqlx::query("UPDATE jobs SET journal_offset = ?2 WHERE id = ?1").bind(job.as_str()).bind(batch.to as i64).execute(&mut *tx).await?;
            tx.commit().await
        })?;
        Ok(())
    }

    fn close(&mut self, job: &JobId, status: JobStatus, error: Option<&str>, stderr: Option<&str>, t: &str) -> Result<(), StoreError> {
        let attempt = self.attempts.remove(job);
        self.rt.block_on(async {
            let mut tx = self.pool.begin().await?;
            // The journal decides `done`; an attempt's end decides the rest.
            sqlx::query("UPDATE jobs SET status = ?2, updated_at = ?3 WHERE id = ?1 AND status <> 'done'")
                .bind(job.as_str())
                .bind(status.as_str())
                .bind(t)
                .execute(&mut *tx)
                .await?;
            // A submission whose id never came back stays open: the next run looks it up by name.
            sqlx::query("UPDATE submissions SET state = 'ended' WHERE job_id = ?1 AND slurm_id IS NOT NULL").bind(job.as_str()).execute(&mut *tx).await?;
            if let Some(a) = attempt {
                sqlx::query("UPDATE attempts SET status = ?2, finished_at = ?3, error = ?4, stderr = ?5 WHERE id = ?1")
                    .bind(a)
                    .bind(status.as_str())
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

    /// Runs read-only SQL (one or more statements; see `read_only`) and
    /// returns the rows of the last as text.
    pub fn query_read_only(&self, sql: &str) -> Result<Table, StoreError> {
        self.rt.block_on(async {
            let mut conn = self.pool.acquire().await?;
            let mut handle = conn.lock_handle().await?;
            read_only(handle.as_raw_handle().as_ptr(), sql)
        })?;
        self.query(sql)
    }

    /// Runs a query and reads its rows as `T` (columns by name): the typed
    /// read path of `store::results`.
    pub(crate) fn fetch_as<T>(&self, sql: &str) -> Result<Vec<T>, StoreError>
    where
        T: for<'r> sqlx::FromRow<'r, SqliteRow> + Send + Unpin,
    {
        Ok(self.rt.block_on(sqlx::query_as::<_, T>(sql).fetch_all(&self.pool))?)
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

/// Pragmas that only read, and may take an argument (`PRAGMA table_info(jobs)`).
const READING_PRAGMAS: [&str; 12] = [
    "table_info", "table_xinfo", "table_list", "index_list", "index_info", "index_xinfo",
    "foreign_key_list", "foreign_key_check", "integrity_check", "quick_check", "function_list", "pragma_list",
];

/// The authorizer during `read_only`'s prepare: denies ATTACH, DETACH and a
/// pragma given a value (other than the reading ones); everything else is
/// left to `sqlite3_stmt_readonly`.
extern "C" fn authorize(_: *mut std::ffi::c_void, action: i32, a1: *const std::ffi::c_char, a2: *const std::ffi::c_char, _: *const std::ffi::c_char, _: *const std::ffi::c_char) -> i32 {
    use libsqlite3_sys as ffi;
    match action {
        ffi::SQLITE_ATTACH | ffi::SQLITE_DETACH => ffi::SQLITE_DENY,
        ffi::SQLITE_PRAGMA if !a2.is_null() => {
            // SAFETY: SQLite passes the pragma's name as a NUL-terminated string.
            let name = unsafe { std::ffi::CStr::from_ptr(a1) }.to_string_lossy().to_ascii_lowercase();
            if READING_PRAGMAS.contains(&name.as_str()) { ffi::SQLITE_OK } else { ffi::SQLITE_DENY }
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
    let text = std::ffi::CString::new(sql).map_err(|_| StoreError::BadSql("the statement contains a NUL byte".into()))?;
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
            let rc = ffi::sqlite3_prepare_v2(db, at, (end as usize - at as usize) as i32, &mut stmt, &mut tail);
            let this = {
                let stop = if tail.is_null() { end } else { tail };
                String::from_utf8_lossy(std::slice::from_raw_parts(at as *const u8, stop as usize - at as usize)).trim().to_owned()
            };
            if rc == ffi::SQLITE_AUTH {
                break Err(StoreError::NotReadOnly { statement: this, why: "it attaches a database or sets a pragma" });
            }
            if rc != ffi::SQLITE_OK {
                let msg = std::ffi::CStr::from_ptr(ffi::sqlite3_errmsg(db)).to_string_lossy().into_owned();
                break Err(StoreError::BadSql(msg));
            }
            let readonly = stmt.is_null() || ffi::sqlite3_stmt_readonly(stmt) != 0;
            ffi::sqlite3_finalize(stmt);
            if !readonly {
                break Err(StoreError::NotReadOnly { statement: this, why: "it would write a database file" });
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

async fn put_checkpoint(tx: &mut sqlx::SqliteConnection, job: &JobId, iteration: u64, path: &Path, sha256: &str) -> Result<(), sqlx::Error> {
    sqlx::query("INSERT OR REPLACE INTO checkpoints (job_id, iteration, path, sha256) VALUES (?1, ?2, ?3, ?4)")
        .bind(job.as_str())
        .bind(iteration as i64)
        .bind(path.to_string_lossy().into_owned())
        .bind(sha256)
        .execute(&mut *tx)
        .await?;
    sqlx::query("UPDATE jobs SET progress = MAX(progress, ?2) WHERE id = ?1").bind(job.as_str()).bind(iteration as i64).execute(&mut *tx).await?;
    Ok(())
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
