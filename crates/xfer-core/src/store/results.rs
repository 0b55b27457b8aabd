//! The typed read path of `xfer report`: every evaluation and every
//! learning-curve point of the jobs the spec files now name (`stage_jobs`;
//! jobs left behind by an edited spec are not reported), with the tasks of
//! the models and runs they came from. Plain SQL over the base tables, the
//! same on SQLite and PostgreSQL; the report classifies the rows itself.
use std::collections::BTreeMap;

use super::db::{RecordingRow, Store, StoreError};

/// One greedy evaluation of a model.
#[derive(Clone, Debug, PartialEq, sqlx::FromRow)]
pub struct EvaluationRow {
    /// The evaluation job.
    pub job_id: String,
    /// The task it was evaluated on.
    pub task: String,
    /// The model's training seed.
    pub seed: i64,
    /// The task the model was trained on.
    pub model_task: String,
    /// The model's iteration (its checkpoint).
    pub model_iteration: i64,
    /// The task of the run the model's run was initialised from; `None` for a scratch run.
    pub model_source: Option<String>,
    pub episodes: i64,
    pub successes: i64,
    pub collisions: i64,
    pub timeouts: i64,
}

/// One evaluation of a baseline policy (`evaluate: { policy: … }`).
#[derive(Clone, Debug, PartialEq, sqlx::FromRow)]
pub struct BaselineRow {
    /// The evaluation job.
    pub job_id: String,
    /// `go` or `ttc` (`sim::Baseline::name`).
    pub policy: String,
    /// The task it was evaluated on.
    pub task: String,
    pub episodes: i64,
    pub successes: i64,
    pub collisions: i64,
    pub timeouts: i64,
}

/// One learning-curve point of a training run.
#[derive(Clone, Debug, PartialEq, sqlx::FromRow)]
pub struct CurveRow {
    pub job_id: String,
    /// The task the run trains on.
    pub task: String,
    /// The task of the run it was initialised from; `None` from scratch.
    pub source: Option<String>,
    /// The task this point was evaluated on.
    pub eval_task: String,
    pub seed: i64,
    pub iteration: i64,
    pub episodes: i64,
    pub successes: i64,
    pub collisions: i64,
    pub timeouts: i64,
}

#[derive(sqlx::FromRow)]
struct JobAxis {
    job_id: String,
    axis: String,
    value: String,
}

#[derive(sqlx::FromRow)]
struct Recording {
    sha256: String,
    name: String,
    file: String,
    synthetic: i64,
    source: String,
    tracks: i64,
    rows: i64,
    duration_s: f64,
}

impl Store {
    /// Every evaluation of the jobs the spec files name.
    pub fn evaluation_rows(&self) -> Result<Vec<EvaluationRow>, StoreError> {
        self.fetch_as(
            "SELECT e.job_id AS job_id, j.task AS task, j.seed AS seed, m.task AS model_task, COALESCE(j.model_iteration, 0) AS model_iteration,
                    src.task AS model_source, e.episodes AS episodes, e.successes AS successes,
                    e.collisions AS collisions, e.timeouts AS timeouts
             FROM evaluations e
             JOIN jobs j ON j.id = e.job_id
             JOIN jobs m ON m.id = j.model_job
             LEFT JOIN jobs src ON src.id = m.init_job
             WHERE e.job_id IN (SELECT job_id FROM stage_jobs)
             ORDER BY e.job_id",
        )
    }

    /// Every baseline evaluation of the jobs the spec files name.
    /// None in a database from before baselines (no `jobs.policy`).
    pub fn baseline_rows(&self) -> Result<Vec<BaselineRow>, StoreError> {
        if !self.has_column("jobs", "policy")? {
            return Ok(Vec::new());
        }
        self.fetch_as(
            "SELECT e.job_id AS job_id, j.policy AS policy, j.task AS task, e.episodes AS episodes, e.successes AS successes,
                    e.collisions AS collisions, e.timeouts AS timeouts
             FROM evaluations e
             JOIN jobs j ON j.id = e.job_id
             WHERE j.policy IS NOT NULL AND e.job_id IN (SELECT job_id FROM stage_jobs)
             ORDER BY j.policy, j.task, e.job_id",
        )
    }

    /// Every learning-curve point of the runs the spec files name.
    pub fn curve_rows(&self) -> Result<Vec<CurveRow>, StoreError> {
        self.fetch_as(
            "SELECT c.job_id AS job_id, j.task AS task, src.task AS source, c.eval_task AS eval_task, j.seed AS seed,
                    c.iteration AS iteration, c.episodes AS episodes, c.successes AS successes,
                    c.collisions AS collisions, c.timeouts AS timeouts
             FROM curve_points c
             JOIN jobs j ON j.id = c.job_id
             LEFT JOIN jobs src ON src.id = j.init_job
             WHERE c.job_id IN (SELECT job_id FROM stage_jobs)
             ORDER BY c.job_id, c.eval_task, c.iteration",
        )
    }

    /// Each job's setting-axis values (`job_axes`): job → axis → value.
    /// Empty in a database without axes, or from before them (no table).
    pub fn job_axes(&self) -> Result<BTreeMap<String, BTreeMap<String, String>>, StoreError> {
        if !self.has_column("job_axes", "axis")? {
            return Ok(BTreeMap::new());
        }
        let rows: Vec<JobAxis> =
            self.fetch_as("SELECT job_id, axis, value FROM job_axes ORDER BY job_id, axis")?;
        let mut out: BTreeMap<String, BTreeMap<String, String>> = BTreeMap::new();
        for r in rows {
            out.entry(r.job_id).or_default().insert(r.axis, r.value);
        }
        Ok(out)
    }

    /// The recordings the spec files used, by name.
    pub fn recording_rows(&self) -> Result<Vec<RecordingRow>, StoreError> {
        let rows: Vec<Recording> = self.fetch_as("SELECT sha256, name, file, synthetic, source, tracks, rows, duration_s FROM recordings ORDER BY name")?;
        Ok(rows
            .into_iter()
            .map(|r| RecordingRow {
                sha256: r.sha256,
                name: r.name,
                file: r.file,
                synthetic: r.synthetic != 0,
                source: r.source,
                tracks: r.tracks.max(0) as usize,
                rows: r.rows.max(0) as usize,
                duration_s: r.duration_s,
            })
            .collect())
    }
}
