//! The store's operations, the same on both databases (SQLite file or
//! PostgreSQL server; see `sqlite.rs` and `postgres.rs` for what differs):
//! the one writer that records the plan and consumes `JobEvent`s (a journal
//! batch is applied in one transaction with its end offset, once), the
//! single-run lock, and the read-only query path behind `xfer sql`.
//!
//! Every statement is written once in SQL both accept: `$N` placeholders,
//! `ON CONFLICT … DO UPDATE` and `RETURNING`, `CASE` for a scalar maximum.
use std::cell::RefCell;
use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::path::{Path, PathBuf};
use std::time::Duration;

use sqlx::postgres::{PgConnection, PgPool, PgRow};
use sqlx::sqlite::{SqlitePool, SqliteRow};
use sqlx::{Column, Connection, Row, ValueRef};

pub use super::error::{is_locked, StoreError, Table, LOCK_WAIT};
use super::views;
use super::{postgres, sqlite, Location};
use crate::exec::journal::{Batch, Entry};
use crate::exec::{Exit, JobEvent, OpenSubmission};
use crate::plan::job::Evaluated;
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

/// State of a job as stored.
#[derive(Clone, Debug, PartialEq)]
pub struct JobState {
    pub status: JobStatus,
    pub progress: i64,
    pub checkpoint_sha256: Option<String>,
    /// Journal bytes ingested.
    pub journal_offset: u64,
}

/// How far each stage of a spec is (`xfer status`).
#[derive(Clone, Debug, PartialEq)]
pub struct StageProgress {
    pub stage: String,
    pub entries: i64,
    pub done: i64,
    pub running: i64,
    pub failed: i64,
}

enum Pool {
    Sqlite(SqlitePool),
    /// A reader's pool.
    Postgres(PgPool),
    /// The writer's one connection, which holds the run lock: every write
    /// goes through it, so a run whose connection (and with it the lock) is
    /// lost fails at its next write instead of writing beside another run.
    PostgresWriter(RefCell<PgConnection>),
}

/// A connection to the store.
pub struct Store {
    rt: tokio::runtime::Runtime,
    pool: Pool,
    attempts: HashMap<JobId, i64>,
    sweep: Option<i64>,
    /// The SQLite writer's flock on `DB.lock` (PostgreSQL's is its connection).
    _lock: Option<File>,
    /// The database, as messages name it.
    name: String,
    /// The PostgreSQL writer's URL, to connect again (and take the run lock again) when the server went away.
    url: Option<String>,
}

/// How long the PostgreSQL writer tries to get its connection and run lock
/// back after losing them (a restarted server), in all.
pub const RECONNECT_WAIT: Duration = Duration::from_secs(10 * 60);

/// Whether a PostgreSQL error means the connection is gone (the server
/// restarted or shut down, the network dropped, the backend was killed),
/// rather than that a statement failed.
pub fn connection_lost(e: &sqlx::Error) -> bool {
    match e {
        sqlx::Error::Io(_)
        | sqlx::Error::Protocol(_)
        | sqlx::Error::PoolClosed
        | sqlx::Error::WorkerCrashed => true,
        // Class 08 (connection exception) and 57P (operator intervention: shutdown, crash, cannot connect now).
        sqlx::Error::Database(d) => d
            .code()
            .is_some_and(|c| c.starts_with("08") || c.starts_with("57P")),
        _ => false,
    }
}

/// Runs `$body` (an async block's contents) against whichever pool the store
/// has, with `$pool` bound to it: the same SQL, compiled for each driver.
/// Every statement of the store goes through here, so here is where a
/// database that another process holds locked is waited for: each body is
/// one transaction (or one statement), rolled back whole when the lock
/// refuses it, so running it again is safe.
macro_rules! on_pool {
    ($store:expr, $pool:ident => $body:expr) => {{
        let mut waiting = LockWait::default();
        loop {
            let r = match &$store.pool {
                Pool::Sqlite($pool) => $store.rt.block_on(async { $body }),
                Pool::Postgres($pool) => $store.rt.block_on(async { $body }),
                Pool::PostgresWriter(conn) => {
                    let mut guard = conn.borrow_mut();
                    let $pool: &mut PgConnection = &mut guard;
                    $store.rt.block_on(async { $body })
                }
            };
            match r {
                Err(e) if is_locked(&e) && waiting.again(&$store.name, &e) => continue,
                Err(e) if $store.reconnect(&e)? => continue,
                other => {
                    waiting.done(&$store.name);
                    break other;
                }
            }
        }
    }};
}

/// One wait for a locked database: says so once, then retries until `LOCK_WAIT`.
#[derive(Default)]
struct LockWait {
    since: Option<std::time::Instant>,
}

impl LockWait {
    /// Whether to try again (after a pause); says so the first time.
    fn again(&mut self, db: &str, e: &sqlx::Error) -> bool {
        let since = *self.since.get_or_insert_with(|| {
            eprintln!(
                "xfer: the database {db} is locked by another process ({e}): a sqlite3 session or a notebook holding a write transaction? waiting for it, up to {} min",
                LOCK_WAIT.as_secs() / 60
            );
            std::time::Instant::now()
        });
        if since.elapsed() >= LOCK_WAIT {
            return false;
        }
        std::thread::sleep(Duration::from_millis(500));
        true
    }

    fn done(&self, db: &str) {
        if let Some(t) = self.since {
            eprintln!(
                "xfer: the database {db} is free again after {:.0} s; carrying on",
                t.elapsed().as_secs_f64()
            );
        }
    }
}

/// Inserts or replaces a checkpoint row (with its numeric signature), and
/// raises the job's progress to it, inside transaction `$tx`.
macro_rules! put_checkpoint {
    ($tx:expr, $job:expr, $iteration:expr, $path:expr, $sha256:expr, $numerics:expr) => {{
        sqlx::query(
            "INSERT INTO checkpoints (job_id, iteration, path, sha256, numerics) VALUES ($1, $2, $3, $4, $5)
             ON CONFLICT (job_id, iteration) DO UPDATE SET path = excluded.path, sha256 = excluded.sha256, numerics = excluded.numerics",
        )
        .bind($job.as_str())
        .bind($iteration as i64)
        .bind($path.to_string_lossy().into_owned())
        .bind($sha256)
        .bind($numerics)
        .execute(&mut *$tx)
        .await?;
        sqlx::query("UPDATE jobs SET progress = CASE WHEN progress > $2 THEN progress ELSE $2 END WHERE id = $1")
            .bind($job.as_str())
            .bind($iteration as i64)
            .execute(&mut *$tx)
            .await?;
    }};
}

fn now() -> String {
    let t = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap_or_default();
    format!("{}.{:03}", t.as_secs(), t.subsec_millis())
}

/// Closing the pool waits for its connections to close, so that a SQLite
/// writer's last connection has folded the write-ahead log back into the
/// database file before the run lock (`_lock`) is let go and the process ends:
/// the database is then one file, whole, when `xfer` exits.
impl Drop for Store {
    fn drop(&mut self) {
        match &self.pool {
            Pool::Sqlite(pool) => self.rt.block_on(pool.close()),
            Pool::Postgres(pool) => self.rt.block_on(pool.close()),
            // Dropping the connection ends its session (and the run lock).
            Pool::PostgresWriter(_) => {}
        }
    }
}

fn runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .expect("tokio runtime")
}

impl Store {
    /// Opens (creating it if needed) the store for writing, and takes the run lock.
    pub fn open_writer(db: &Location) -> Result<Store, StoreError> {
        let rt = runtime();
        let (pool, lock) = match db {
            Location::Sqlite(path) => {
                let (pool, lock) = rt.block_on(sqlite::open_writer(path))?;
                (Pool::Sqlite(pool), Some(lock))
            }
            Location::Postgres(url) => (
                Pool::PostgresWriter(RefCell::new(rt.block_on(postgres::open_writer(url))?)),
                None,
            ),
        };
        let url = match db {
            Location::Postgres(url) => Some(url.clone()),
            Location::Sqlite(_) => None,
        };
        Ok(Store {
            rt,
            pool,
            attempts: HashMap::new(),
            sweep: None,
            _lock: lock,
            name: db.to_string(),
            url,
        })
    }

    /// Whether a store is there: the file exists, or the server's database
    /// has the schema (an unreachable server is an error).
    pub fn exists(db: &Location) -> Result<bool, StoreError> {
        match db {
            Location::Sqlite(path) => Ok(path.exists()),
            Location::Postgres(_) => match Store::open_reader(db) {
                Ok(_) => Ok(true),
                Err(StoreError::Missing(_)) => Ok(false),
                Err(e) => Err(e),
            },
        }
    }

    /// Opens an existing store read-only (queries, status, report).
    pub fn open_reader(db: &Location) -> Result<Store, StoreError> {
        let rt = runtime();
        let pool = match db {
            Location::Sqlite(path) => Pool::Sqlite(rt.block_on(sqlite::open_reader(path))?),
            Location::Postgres(url) => Pool::Postgres(rt.block_on(postgres::open_reader(url))?),
        };
        Ok(Store {
            rt,
            pool,
            attempts: HashMap::new(),
            sweep: None,
            _lock: None,
            name: db.to_string(),
            url: None,
        })
    }

    /// After the PostgreSQL writer's connection was lost (`connection_lost`),
    /// connects again and takes the run lock again, retrying with a growing
    /// pause for up to `RECONNECT_WAIT`: `Ok(true)` to run the lost
    /// transaction again (it was rolled back with the connection), `Ok(false)`
    /// when `e` is not such a loss. Another run that took the lock meanwhile
    /// ends this one (`StoreError::Busy`, exit 4).
    fn reconnect(&self, e: &sqlx::Error) -> Result<bool, StoreError> {
        let (Pool::PostgresWriter(conn), Some(url)) = (&self.pool, &self.url) else {
            return Ok(false);
        };
        if !connection_lost(e) {
            return Ok(false);
        }
        eprintln!(
            "xfer: lost the connection to {} ({e}); connecting again for up to {} min (the workers carry on, their journals keep every result)",
            self.name,
            RECONNECT_WAIT.as_secs() / 60
        );
        let since = std::time::Instant::now();
        let mut pause = Duration::from_millis(500);
        loop {
            match self.rt.block_on(postgres::open_writer(url)) {
                Ok(c) => {
                    *conn.borrow_mut() = c;
                    eprintln!("xfer: connected to {} again after {:.0} s and took the run lock again; carrying on", self.name, since.elapsed().as_secs_f64());
                    return Ok(true);
                }
                Err(busy @ StoreError::Busy { .. }) => return Err(busy),
                Err(other) if since.elapsed() >= RECONNECT_WAIT => return Err(other),
                Err(_) => {
                    std::thread::sleep(pause);
                    pause = (pause * 2).min(Duration::from_secs(10));
                }
            }
        }
    }

    /// Starts a sweep: stale `running` rows from a crashed run become `interrupted`.
    pub fn begin_sweep(&mut self, spec_file: &str, spec_sha256: &str) -> Result<i64, StoreError> {
        let t = now();
        let id = on_pool!(self, pool => {
            let mut tx = pool.begin().await?;
            sqlx::query("UPDATE attempts SET status = 'interrupted', finished_at = $1 WHERE status = 'running'").bind(&t).execute(&mut *tx).await?;
            sqlx::query("UPDATE jobs SET status = 'interrupted', updated_at = $1 WHERE status = 'running'").bind(&t).execute(&mut *tx).await?;
            sqlx::query("UPDATE sweeps SET status = 'interrupted', finished_at = $1 WHERE status = 'running'").bind(&t).execute(&mut *tx).await?;
            let id: i64 = sqlx::query_scalar("INSERT INTO sweeps (spec_file, spec_sha256, started_at, status) VALUES ($1, $2, $3, 'running') RETURNING id")
                .bind(spec_file)
                .bind(spec_sha256)
                .bind(&t)
                .fetch_one(&mut *tx)
                .await?;
            tx.commit().await?;
            Ok::<i64, sqlx::Error>(id)
        })?;
        self.sweep = Some(id);
        Ok(id)
    }

    /// Ends the sweep with `status` (done, failed, interrupted).
    pub fn finish_sweep(&mut self, status: &str) -> Result<(), StoreError> {
        if let Some(id) = self.sweep {
            let t = now();
            on_pool!(self, pool => {
                sqlx::query("UPDATE sweeps SET status = $1, finished_at = $2 WHERE id = $3").bind(status).bind(&t).bind(id).execute(pool).await.map(drop)
            })?;
        }
        Ok(())
    }

    /// Records the recordings a spec uses, every job and stage entry of
    /// the plan (new jobs as pending).
    pub fn record_plan(
        &mut self,
        spec_file: &str,
        recordings: &[RecordingRow],
        plan: &Plan,
    ) -> Result<(), StoreError> {
        let t = now();
        let sha = |task: &Task| match task {
            Task::Recorded(r) => Some(r.sha256.clone()),
            Task::Sumo(_) => None,
        };
        let dialect = match &self.pool {
            Pool::Sqlite(_) => views::Dialect::Sqlite,
            _ => views::Dialect::Postgres,
        };
        let has_axes = plan.entries.iter().any(|e| !e.axes.is_empty());
        on_pool!(self, pool => {
            let mut tx = pool.begin().await?;
            for r in recordings {
                sqlx::query(
                    "INSERT INTO recordings (sha256, name, file, synthetic, source, tracks, rows, duration_s)
                     VALUES ($1, $2, $3, $4, $5, $6, $7, $8)
                     ON CONFLICT (sha256) DO UPDATE SET name = excluded.name, file = excluded.file",
                )
                .bind(&r.sha256)
                .bind(&r.name)
                .bind(&r.file)
                .bind(i64::from(r.synthetic))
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
                     VALUES ($1, 'train', $2, $3, $4, $5, $6, $7, 'pending', $8, $9)
                     ON CONFLICT (id) DO UPDATE SET iterations = excluded.iterations",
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
                let model = e.spec.of.model();
                let policy = match &e.spec.of {
                    Evaluated::Policy(p) => Some(p.name()),
                    Evaluated::Model(_) => None,
                };
                let model_seed = model.and_then(|m| plan.runs.iter().find(|r| r.id == m.run)).map(|r| r.spec.seed).unwrap_or(0);
                sqlx::query(
                    "INSERT INTO jobs (id, kind, task, seed, model_job, model_iteration, episodes, eval_seed, params, status, updated_at, recording_sha256, policy)
                     VALUES ($1, 'evaluate', $2, $3, $4, $5, $6, $7, $8, 'pending', $9, $10, $11)
                     ON CONFLICT (id) DO NOTHING",
                )
                .bind(e.id.as_str())
                .bind(e.spec.task.name())
                .bind(model_seed as i64)
                .bind(model.map(|m| m.run.as_str()))
                .bind(model.map(|m| m.iteration as i64))
                .bind(e.spec.episodes as i64)
                .bind(e.spec.seed as i64)
                .bind(params)
                .bind(&t)
                .bind(sha(&e.spec.task))
                .bind(policy)
                .execute(&mut *tx)
                .await?;
            }
            for en in &plan.entries {
                sqlx::query(
                    "INSERT INTO stage_jobs (spec_file, stage, bindings, seed, job_id, iteration) VALUES ($1, $2, $3, $4, $5, $6)
                     ON CONFLICT (spec_file, stage, bindings, seed) DO UPDATE SET job_id = excluded.job_id, iteration = excluded.iteration",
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
            for (job, axes) in plan.job_axes() {
                for (axis, value) in axes {
                    sqlx::query(
                        "INSERT INTO job_axes (job_id, axis, value) VALUES ($1, $2, $3) ON CONFLICT (job_id, axis) DO NOTHING",
                    )
                    .bind(job.as_str())
                    .bind(axis)
                    .bind(value)
                    .execute(&mut *tx)
                    .await?;
                }
            }
            // The views carry every axis the database holds (store/views.rs); without any, the migrations' stand.
            let names: Vec<String> = sqlx::query_scalar("SELECT DISTINCT axis FROM job_axes ORDER BY axis")
                .fetch_all(&mut *tx)
                .await?;
            if has_axes || !names.is_empty() {
                for statement in views::statements(dialect, &names) {
                    sqlx::query(&statement).execute(&mut *tx).await?;
                }
            }
            tx.commit().await
        })?;
        Ok(())
    }

    /// The stored state of a job.
    pub fn job_state(&self, id: &JobId) -> Result<Option<JobState>, StoreError> {
        let row: Option<(String, i64, Option<String>, i64)> = on_pool!(self, pool => {
            sqlx::query_as("SELECT status, progress, checkpoint_sha256, journal_offset FROM jobs WHERE id = $1").bind(id.as_str()).fetch_optional(pool).await
        })?;
        let Some((status, progress, checkpoint_sha256, offset)) = row else {
            return Ok(None);
        };
        let status = JobStatus::parse(&status)
            .ok_or_else(|| sqlx::Error::Decode(format!("unknown job status `{status}`").into()))?;
        Ok(Some(JobState {
            status,
            progress,
            checkpoint_sha256,
            journal_offset: offset as u64,
        }))
    }

    /// The stored checkpoints of a run: iteration → SHA-256.
    pub fn checkpoints_of(&self, job: &JobId) -> Result<BTreeMap<u64, String>, StoreError> {
        let rows: Vec<(i64, String)> = on_pool!(self, pool => {
            sqlx::query_as("SELECT iteration, sha256 FROM checkpoints WHERE job_id = $1").bind(job.as_str()).fetch_all(pool).await
        })?;
        Ok(rows.into_iter().map(|(i, s)| (i as u64, s)).collect())
    }

    /// One checkpoint file the store records for each run that has any
    /// (job id → path, as its worker wrote it).
    pub fn a_checkpoint_path_per_job(&self) -> Result<HashMap<String, PathBuf>, StoreError> {
        let rows: Vec<(String, String)> = on_pool!(self, pool => {
            sqlx::query_as("SELECT job_id, MIN(path) FROM checkpoints GROUP BY job_id").fetch_all(pool).await
        })?;
        Ok(rows
            .into_iter()
            .map(|(j, p)| (j, PathBuf::from(p)))
            .collect())
    }

    /// Cluster submissions not seen to end, in the order they were made.
    pub fn open_submissions(&self) -> Result<Vec<OpenSubmission>, StoreError> {
        let rows: Vec<(String, String, Option<i64>)> = on_pool!(self, pool => {
            sqlx::query_as("SELECT job_id, name, slurm_id FROM submissions WHERE state = 'submitted' ORDER BY submitted_at, name").fetch_all(pool).await
        })?;
        Ok(rows
            .into_iter()
            .map(|(job, name, slurm_id)| OpenSubmission {
                job: JobId::new(job),
                name,
                slurm_id: slurm_id.map(|i| i as u64),
            })
            .collect())
    }

    /// How many submissions each job has had (names count them).
    pub fn submission_counts(&self) -> Result<HashMap<JobId, usize>, StoreError> {
        let rows: Vec<(String, i64)> = on_pool!(self, pool => {
            sqlx::query_as("SELECT job_id, COUNT(*) FROM submissions GROUP BY job_id").fetch_all(pool).await
        })?;
        Ok(rows
            .into_iter()
            .map(|(j, n)| (JobId::new(j), n as usize))
            .collect())
    }

    /// Marks submissions as ended (gone from the cluster, or cancelled).
    pub fn end_submissions(&mut self, names: &[String]) -> Result<(), StoreError> {
        on_pool!(self, pool => {
            let mut tx = pool.begin().await?;
            for n in names {
                sqlx::query("UPDATE submissions SET state = 'ended' WHERE name = $1").bind(n).execute(&mut *tx).await?;
            }
            tx.commit().await
        })?;
        Ok(())
    }

    /// Records a checkpoint found on disk without a journal entry (verified
    /// by its own hash by the caller).
    pub fn adopt_checkpoint(
        &mut self,
        job: &JobId,
        iteration: u64,
        path: &Path,
        sha256: &str,
        numerics: Option<&str>,
    ) -> Result<(), StoreError> {
        on_pool!(self, pool => {
            let mut tx = pool.begin().await?;
            put_checkpoint!(tx, job, iteration, path, sha256, numerics);
            tx.commit().await
        })?;
        Ok(())
    }

    /// Marks a run done from its verified final checkpoint (found on disk
    /// when its journal's last word was cut off).
    pub fn mark_done(
        &mut self,
        job: &JobId,
        iteration: u64,
        sha256: &str,
    ) -> Result<(), StoreError> {
        let t = now();
        on_pool!(self, pool => {
            sqlx::query("UPDATE jobs SET status = 'done', checkpoint_sha256 = $2, progress = CASE WHEN progress > $3 THEN progress ELSE $3 END, updated_at = $4 WHERE id = $1")
                .bind(job.as_str())
                .bind(sha256)
                .bind(iteration as i64)
                .bind(&t)
                .execute(pool)
                .await
                .map(drop)
        })?;
        Ok(())
    }

    /// The job a stage entry was answered by before this plan, if any.
    pub fn previous_entry_job(
        &self,
        spec_file: &str,
        stage: &str,
        bindings: &str,
        seed: u64,
    ) -> Result<Option<JobId>, StoreError> {
        let job: Option<String> = on_pool!(self, pool => {
            sqlx::query_scalar("SELECT job_id FROM stage_jobs WHERE spec_file = $1 AND stage = $2 AND bindings = $3 AND seed = $4")
                .bind(spec_file)
                .bind(stage)
                .bind(bindings)
                .bind(seed as i64)
                .fetch_optional(pool)
                .await
        })?;
        Ok(job.map(JobId::new))
    }

    /// The stored checkpoint hash of a run at an iteration.
    pub fn checkpoint_sha(
        &self,
        job: &JobId,
        iteration: u64,
    ) -> Result<Option<String>, StoreError> {
        Ok(on_pool!(self, pool => {
            sqlx::query_scalar("SELECT sha256 FROM checkpoints WHERE job_id = $1 AND iteration = $2").bind(job.as_str()).bind(iteration as i64).fetch_optional(pool).await
        })?)
    }

    /// How far each stage of `spec_file` is, in no particular order.
    pub fn stage_progress(&self, spec_file: &str) -> Result<Vec<StageProgress>, StoreError> {
        let rows: Vec<(String, i64, i64, i64, i64)> = on_pool!(self, pool => {
            sqlx::query_as(
                "SELECT s.stage, COUNT(*),
                        CAST(SUM(CASE WHEN j.status = 'done' AND (s.iteration IS NULL OR j.progress >= s.iteration) THEN 1 ELSE 0 END) AS BIGINT),
                        CAST(SUM(CASE WHEN j.status = 'running' THEN 1 ELSE 0 END) AS BIGINT),
                        CAST(SUM(CASE WHEN j.status = 'failed' THEN 1 ELSE 0 END) AS BIGINT)
                 FROM stage_jobs s JOIN jobs j ON j.id = s.job_id
                 WHERE s.spec_file = $1 GROUP BY s.stage",
            )
            .bind(spec_file)
            .fetch_all(pool)
            .await
        })?;
        Ok(rows
            .into_iter()
            .map(|(stage, entries, done, running, failed)| StageProgress {
                stage,
                entries,
                done,
                running,
                failed,
            })
            .collect())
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
                let id = on_pool!(self, pool => {
                    let mut tx = pool.begin().await?;
                    sqlx::query("UPDATE jobs SET status = 'running', updated_at = $2 WHERE id = $1").bind(job.as_str()).bind(&t).execute(&mut *tx).await?;
                    let id: i64 = sqlx::query_scalar("INSERT INTO attempts (job_id, sweep_id, started_at, status) VALUES ($1, $2, $3, 'running') RETURNING id")
                        .bind(job.as_str())
                        .bind(sweep)
                        .bind(&t)
                        .fetch_one(&mut *tx)
                        .await?;
                    tx.commit().await?;
                    Ok::<i64, sqlx::Error>(id)
                })?;
                self.attempts.insert(job.clone(), id);
            }
            JobEvent::Progress { job, iteration, .. } => {
                on_pool!(self, pool => {
                    sqlx::query("UPDATE jobs SET progress = CASE WHEN progress > $2 THEN progress ELSE $2 END, updated_at = $3 WHERE id = $1")
                        .bind(job.as_str())
                        .bind(*iteration as i64)
                        .bind(&t)
                        .execute(pool)
                        .await
                        .map(drop)
                })?;
            }
            JobEvent::Journal { job, batch } => self.ingest(job, batch)?,
            JobEvent::Submitted {
                job,
                name,
                slurm_id,
            } => {
                on_pool!(self, pool => {
                    sqlx::query(
                        "INSERT INTO submissions (name, job_id, slurm_id, submitted_at, state) VALUES ($1, $2, $3, $4, 'submitted')
                         ON CONFLICT (name) DO UPDATE SET slurm_id = COALESCE(excluded.slurm_id, submissions.slurm_id)",
                    )
                    .bind(name)
                    .bind(job.as_str())
                    .bind(slurm_id.map(|i| i as i64))
                    .bind(&t)
                    .execute(pool)
                    .await
                    .map(drop)
                })?;
            }
            JobEvent::Exited {
                job, exit, stderr, ..
            } => {
                // A stalled attempt leaves its job failed until a retry starts it again.
                let (status, attempt) = match exit {
                    Exit::Done => (JobStatus::Done, "done"),
                    Exit::Interrupted => (JobStatus::Interrupted, "interrupted"),
                    Exit::Failed(_) => (JobStatus::Failed, "failed"),
                    Exit::Stalled { .. } => (JobStatus::Failed, "stalled"),
                };
                self.close(
                    job,
                    status,
                    attempt,
                    exit.error().as_deref(),
                    Some(stderr),
                    &t,
                )?
            }
        }
        Ok(())
    }

    /// Applies a journal batch and its end offset in one transaction.
    pub fn ingest(&mut self, job: &JobId, batch: &Batch) -> Result<(), StoreError> {
        let t = now();
        on_pool!(self, pool => {
            let mut tx = pool.begin().await?;
            let stored: Option<i64> = sqlx::query_scalar("SELECT journal_offset FROM jobs WHERE id = $1").bind(job.as_str()).fetch_optional(&mut *tx).await?;
            let Some(stored) = stored else { return Ok(()) };
            if batch.from != 0 && stored as u64 != batch.from {
                return Ok(()); // applied before
            }
            for entry in &batch.entries {
                match entry {
                    Entry::Curve(p) => {
                        sqlx::query(
                            "INSERT INTO curve_points (job_id, eval_task, iteration, episodes, successes, collisions, timeouts, mean_time_to_cross)
                             VALUES ($1, $2, $3, $4, $5, $6, $7, $8)
                             ON CONFLICT (job_id, eval_task, iteration) DO UPDATE SET episodes = excluded.episodes, successes = excluded.successes,
                                 collisions = excluded.collisions, timeouts = excluded.timeouts, mean_time_to_cross = excluded.mean_time_to_cross",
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
                        put_checkpoint!(tx, job, *iteration, path, sha256, numerics.as_deref());
                    }
                    // For resuming only: the results are an uninterrupted run's.
                    Entry::StopCheckpoint { .. } => {}
                    Entry::Evaluated(result) => {
                        sqlx::query(
                            "INSERT INTO evaluations (job_id, episodes, successes, collisions, timeouts, success_low, success_high, mean_time_to_cross)
                             VALUES ($1, $2, $3, $4, $5, $6, $7, $8)
                             ON CONFLICT (job_id) DO UPDATE SET episodes = excluded.episodes, successes = excluded.successes, collisions = excluded.collisions,
                                 timeouts = excluded.timeouts, success_low = excluded.success_low, success_high = excluded.success_high,
                                 mean_time_to_cross = excluded.mean_time_to_cross",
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
                            "UPDATE jobs SET status = 'done', checkpoint_sha256 = $2,
                                 progress = CASE WHEN $3 IS NULL OR progress > $3 THEN progress ELSE $3 END, updated_at = $4 WHERE id = $1",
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
                        sqlx::query("UPDATE jobs SET status = 'failed', updated_at = $2 WHERE id = $1").bind(job.as_str()).bind(&t).execute(&mut *tx).await?;
                    }
                }
            }
            sqlx::query("UPDATE jobs SET journal_offset = $2 WHERE id = $1").bind(job.as_str()).bind(batch.to as i64).execute(&mut *tx).await?;
            tx.commit().await
        })?;
        Ok(())
    }

    fn close(
        &mut self,
        job: &JobId,
        status: JobStatus,
        attempt_status: &str,
        error: Option<&str>,
        stderr: Option<&str>,
        t: &str,
    ) -> Result<(), StoreError> {
        let attempt = self.attempts.remove(job);
        on_pool!(self, pool => {
            let mut tx = pool.begin().await?;
            // The journal decides `done`; an attempt's end decides the rest.
            sqlx::query("UPDATE jobs SET status = $2, updated_at = $3 WHERE id = $1 AND status <> 'done'")
                .bind(job.as_str())
                .bind(status.as_str())
                .bind(t)
                .execute(&mut *tx)
                .await?;
            // A submission whose id never came back stays open: the next run looks it up by name.
            sqlx::query("UPDATE submissions SET state = 'ended' WHERE job_id = $1 AND slurm_id IS NOT NULL").bind(job.as_str()).execute(&mut *tx).await?;
            if let Some(a) = attempt {
                sqlx::query("UPDATE attempts SET status = $2, finished_at = $3, error = $4, stderr = $5 WHERE id = $1")
                    .bind(a)
                    .bind(attempt_status)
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

    /// Runs read-only SQL and returns the rows of its last statement as
    /// text. SQLite checks every statement before any runs (several may be
    /// given); PostgreSQL runs one statement in a READ ONLY transaction.
    pub fn query_read_only(&self, sql: &str) -> Result<Table, StoreError> {
        match &self.pool {
            Pool::Sqlite(pool) => {
                self.rt.block_on(sqlite::check_read_only(pool, sql))?;
                self.query(sql)
            }
            Pool::Postgres(pool) => self.rt.block_on(async {
                postgres::query_read_only(&mut *pool.acquire().await?, sql).await
            }),
            Pool::PostgresWriter(conn) => self
                .rt
                .block_on(postgres::query_read_only(&mut conn.borrow_mut(), sql)),
        }
    }

    /// Runs a query and reads its rows as `T` (columns by name), on either
    /// database: the typed read path of `store::results`.
    pub(crate) fn fetch_as<T>(&self, sql: &str) -> Result<Vec<T>, StoreError>
    where
        T: for<'r> sqlx::FromRow<'r, SqliteRow> + for<'r> sqlx::FromRow<'r, PgRow> + Send + Unpin,
    {
        let rows: Vec<T> =
            on_pool!(self, pool => sqlx::query_as::<_, T>(sql).fetch_all(pool).await)?;
        Ok(rows)
    }

    /// Whether `table` has `column`: a database written before a migration
    /// that added one (read without migrating) lacks it.
    pub(crate) fn has_column(&self, table: &str, column: &str) -> Result<bool, StoreError> {
        let sql = match &self.pool {
            Pool::Sqlite(_) => format!(
                "SELECT COUNT(*) AS n FROM pragma_table_info('{table}') WHERE name = '{column}'"
            ),
            Pool::Postgres(_) | Pool::PostgresWriter(_) => format!(
                "SELECT COUNT(*) AS n FROM information_schema.columns WHERE table_name = '{table}' AND column_name = '{column}'"
            ),
        };
        let t = self.query(&sql)?;
        Ok(t.rows
            .first()
            .and_then(|r| r.first())
            .is_some_and(|n| n.as_deref().unwrap_or("0") != "0"))
    }

    /// Runs SQL on this connection and returns the rows as text.
    pub fn query(&self, sql: &str) -> Result<Table, StoreError> {
        match &self.pool {
            Pool::Sqlite(pool) => {
                let rows: Vec<SqliteRow> = self.rt.block_on(sqlx::query(sql).fetch_all(pool))?;
                sqlite_table(&rows)
            }
            Pool::Postgres(pool) => {
                let rows = self.rt.block_on(sqlx::query(sql).fetch_all(pool))?;
                postgres::table(&rows)
            }
            Pool::PostgresWriter(conn) => {
                let rows = self
                    .rt
                    .block_on(sqlx::query(sql).fetch_all(&mut *conn.borrow_mut()))?;
                postgres::table(&rows)
            }
        }
    }
}

fn sqlite_table(rows: &[SqliteRow]) -> Result<Table, StoreError> {
    let mut table = Table::default();
    if let Some(first) = rows.first() {
        table.columns = first
            .columns()
            .iter()
            .map(|c| c.name().to_owned())
            .collect();
    }
    for row in rows {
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

/// How `render` prints a table.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Format {
    Text,
    Csv,
    Json,
}

/// A query result as an aligned text table, CSV, or JSON (an array of objects).
pub fn render(t: &Table, format: Format) -> String {
    match format {
        Format::Csv => {
            let mut w = csv::Writer::from_writer(Vec::new());
            w.write_record(&t.columns).expect("writing to memory");
            for r in &t.rows {
                w.write_record(r.iter().map(|c| c.as_deref().unwrap_or("")))
                    .expect("writing to memory");
            }
            String::from_utf8(w.into_inner().expect("writing to memory"))
                .expect("CSV of UTF-8 fields")
        }
        Format::Json => {
            let rows: Vec<serde_json::Value> = t
                .rows
                .iter()
                .map(|r| {
                    let obj = t.columns.iter().zip(r).map(|(c, v)| {
                        let val = match v {
                            None => serde_json::Value::Null,
                            Some(s) => s
                                .parse::<i64>()
                                .map(serde_json::Value::from)
                                .or_else(|_| s.parse::<f64>().map(serde_json::Value::from))
                                .unwrap_or_else(|_| serde_json::Value::from(s.as_str())),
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
                .map(|i| {
                    t.rows
                        .iter()
                        .map(|r| cell(&r[i]).chars().count())
                        .chain([t.columns[i].chars().count()])
                        .max()
                        .unwrap_or(0)
                })
                .collect();
            let line = |cells: Vec<String>| {
                cells
                    .iter()
                    .zip(&widths)
                    .map(|(c, w)| format!("{c:<w$}"))
                    .collect::<Vec<_>>()
                    .join("  ")
                    .trim_end()
                    .to_owned()
                    + "\n"
            };
            let mut out = line(t.columns.clone());
            out += &line(widths.iter().map(|w| "-".repeat(*w)).collect());
            for r in &t.rows {
                out += &line(r.iter().map(cell).collect());
            }
            out
        }
    }
}
