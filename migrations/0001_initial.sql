-- xfer results store, version 1.
CREATE TABLE sweeps (
    id          INTEGER PRIMARY KEY,
    spec_file   TEXT NOT NULL,
    spec_sha256 TEXT NOT NULL,
    started_at  TEXT NOT NULL,
    finished_at TEXT,
    status      TEXT NOT NULL CHECK (status IN ('running', 'done', 'failed', 'interrupted'))
);

-- One row per content-addressed job: a training run or an evaluation.
CREATE TABLE jobs (
    id              TEXT PRIMARY KEY,
    kind            TEXT NOT NULL CHECK (kind IN ('train', 'evaluate')),
    task            TEXT NOT NULL,
    seed            INTEGER NOT NULL,
    iterations      INTEGER,          -- train: the budget planned for the run
    init_job        TEXT REFERENCES jobs(id),
    init_iteration  INTEGER,
    model_job       TEXT REFERENCES jobs(id),
    model_iteration INTEGER,
    episodes        INTEGER,          -- evaluate
    eval_seed       INTEGER,          -- evaluate
    params          TEXT NOT NULL,    -- YAML of every setting
    status          TEXT NOT NULL CHECK (status IN ('pending', 'running', 'done', 'failed', 'interrupted')),
    progress        INTEGER NOT NULL DEFAULT 0,   -- train: iterations done
    checkpoint_sha256 TEXT,           -- train: hash of the final checkpoint
    updated_at      TEXT NOT NULL
);

-- Which job answers each expanded stage entry of a spec.
CREATE TABLE stage_jobs (
    spec_file TEXT NOT NULL,
    stage     TEXT NOT NULL,
    bindings  TEXT NOT NULL,          -- e.g. source=right,target=left
    seed      INTEGER NOT NULL,
    job_id    TEXT NOT NULL REFERENCES jobs(id),
    iteration INTEGER,                -- train entries: the run's iteration that answers it
    PRIMARY KEY (spec_file, stage, bindings, seed)
);

CREATE TABLE attempts (
    id          INTEGER PRIMARY KEY,
    job_id      TEXT NOT NULL REFERENCES jobs(id),
    sweep_id    INTEGER NOT NULL REFERENCES sweeps(id),
    started_at  TEXT NOT NULL,
    finished_at TEXT,
    status      TEXT NOT NULL CHECK (status IN ('running', 'done', 'failed', 'interrupted')),
    error       TEXT,
    stderr      TEXT
);

CREATE TABLE checkpoints (
    job_id    TEXT NOT NULL REFERENCES jobs(id),
    iteration INTEGER NOT NULL,
    path      TEXT NOT NULL,
    sha256    TEXT NOT NULL,
    PRIMARY KEY (job_id, iteration)
);

CREATE TABLE curve_points (
    job_id     TEXT NOT NULL REFERENCES jobs(id),
    iteration  INTEGER NOT NULL,
    episodes   INTEGER NOT NULL,
    successes  INTEGER NOT NULL,
    collisions INTEGER NOT NULL,
    timeouts   INTEGER NOT NULL,
    mean_time_to_cross REAL,
    PRIMARY KEY (job_id, iteration)
);

CREATE TABLE evaluations (
    job_id     TEXT PRIMARY KEY REFERENCES jobs(id),
    episodes   INTEGER NOT NULL,
    successes  INTEGER NOT NULL,
    collisions INTEGER NOT NULL,
    timeouts   INTEGER NOT NULL,
    success_low  REAL NOT NULL,       -- 95% Wilson interval
    success_high REAL NOT NULL,
    mean_time_to_cross REAL
);

-- Every evaluation with the model it evaluated.
CREATE VIEW evaluation_results AS
SELECT e.job_id, j.task AS eval_task, j.seed, m.id AS model_job, m.task AS model_task,
       j.model_iteration, m.init_job AS model_init_job,
       e.episodes, e.successes, e.collisions, e.timeouts,
       CAST(e.successes AS REAL) / e.episodes AS success_rate,
       e.success_low, e.success_high, e.mean_time_to_cross
FROM evaluations e
JOIN jobs j ON j.id = e.job_id
JOIN jobs m ON m.id = j.model_job;

-- Direct copy: a network trained from scratch on `source`, evaluated on `target`.
CREATE VIEW direct_copy AS
SELECT model_task AS source, eval_task AS target, seed, model_iteration AS iteration,
       episodes, success_rate, success_low, success_high, mean_time_to_cross
FROM evaluation_results WHERE model_init_job IS NULL;

-- Reverse transfer: a network pretrained on `source` and fine-tuned on
-- `target`, evaluated back on `source`.
CREATE VIEW reverse_transfer AS
SELECT src.task AS source, er.model_task AS target, er.seed, er.model_iteration AS iteration,
       er.episodes, er.success_rate, er.success_low, er.success_high, er.mean_time_to_cross
FROM evaluation_results er
JOIN jobs src ON src.id = er.model_init_job
WHERE er.eval_task = src.task;

-- Learning curves: fine-tuned runs (source = the pretraining task) next to
-- scratch runs (source = 'scratch'), per target task and seed.
CREATE VIEW finetune_curves AS
SELECT src.task AS source, j.task AS target, j.seed, c.iteration,
       CAST(c.successes AS REAL) / c.episodes AS success_rate, c.episodes
FROM curve_points c JOIN jobs j ON j.id = c.job_id JOIN jobs src ON src.id = j.init_job
UNION ALL
SELECT 'scratch' AS source, j.task AS target, j.seed, c.iteration,
       CAST(c.successes AS REAL) / c.episodes AS success_rate, c.episodes
FROM curve_points c JOIN jobs j ON j.id = c.job_id
WHERE j.init_job IS NULL;

-- Means over seeds.
CREATE VIEW direct_copy_means AS
SELECT source, target, COUNT(*) AS seeds, AVG(success_rate) AS mean_success_rate
FROM direct_copy GROUP BY source, target;

CREATE VIEW reverse_transfer_means AS
SELECT source, target, COUNT(*) AS seeds, AVG(success_rate) AS mean_success_rate
FROM reverse_transfer GROUP BY source, target;

CREATE VIEW finetune_curve_means AS
SELECT source, target, iteration, COUNT(*) AS seeds, AVG(success_rate) AS mean_success_rate
FROM finetune_curves GROUP BY source, target, iteration;
