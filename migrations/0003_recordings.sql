-- Recorded intersections, and learning curves evaluated on several tasks.

-- Each recording a spec used, by content hash.
CREATE TABLE recordings (
    sha256     TEXT PRIMARY KEY,     -- of the intersection file and its tracks file
    name       TEXT NOT NULL,        -- the name the spec gave it
    file       TEXT NOT NULL,        -- the intersection file
    synthetic  INTEGER NOT NULL,     -- 1 for recordings written by `xfer record`
    source     TEXT NOT NULL,
    tracks     INTEGER NOT NULL,
    rows       INTEGER NOT NULL,
    duration_s REAL NOT NULL
);

-- The recording a job trains or evaluates on; NULL for SUMO tasks.
ALTER TABLE jobs ADD COLUMN recording_sha256 TEXT REFERENCES recordings(sha256);

-- Curve points gain the task they were evaluated on.
DROP VIEW transfer_metrics;
DROP VIEW finetune_curve_means;
DROP VIEW finetune_curves;
CREATE TABLE curve_points_v3 (
    job_id     TEXT NOT NULL REFERENCES jobs(id),
    eval_task  TEXT NOT NULL,
    iteration  INTEGER NOT NULL,
    episodes   INTEGER NOT NULL,
    successes  INTEGER NOT NULL,
    collisions INTEGER NOT NULL,
    timeouts   INTEGER NOT NULL,
    mean_time_to_cross REAL,
    PRIMARY KEY (job_id, eval_task, iteration)
);
INSERT INTO curve_points_v3
SELECT c.job_id, j.task, c.iteration, c.episodes, c.successes, c.collisions, c.timeouts, c.mean_time_to_cross
FROM curve_points c JOIN jobs j ON j.id = c.job_id;
DROP TABLE curve_points;
ALTER TABLE curve_points_v3 RENAME TO curve_points;

-- Every learning-curve point: the run (its training task, and `source`, the
-- task of the run it was initialised from, or 'scratch'), the task it was
-- evaluated on, and whether the run trained on a recording.
CREATE VIEW curves AS
SELECT j.id AS job_id, COALESCE(src.task, 'scratch') AS source, j.task AS train_task, c.eval_task, j.seed,
       c.iteration, CAST(c.successes AS REAL) / c.episodes AS success_rate, c.episodes,
       c.successes, c.collisions, c.timeouts, c.mean_time_to_cross,
       j.recording_sha256 IS NOT NULL AS recorded
FROM curve_points c
JOIN jobs j ON j.id = c.job_id
LEFT JOIN jobs src ON src.id = j.init_job;

-- Learning curves on the training task: fine-tuned runs (source = the
-- pretraining task) next to scratch runs (source = 'scratch').
CREATE VIEW finetune_curves AS
SELECT source, train_task AS target, seed, iteration, success_rate, episodes
FROM curves WHERE eval_task = train_task;

CREATE VIEW finetune_curve_means AS
SELECT source, target, iteration, COUNT(*) AS seeds, AVG(success_rate) AS mean_success_rate
FROM finetune_curves GROUP BY source, target, iteration;

-- Sim-to-real (the paper's Fig. 5): runs trained on a recording, with their
-- curves on every task they were evaluated on (train and test recordings).
CREATE VIEW sim_to_real_curves AS
SELECT source, train_task, eval_task, seed, iteration, success_rate, episodes
FROM curves WHERE recorded;

-- Transfer metrics (Taylor & Stone 2009), as in 0002, over the new finetune_curves.
CREATE VIEW transfer_metrics AS
WITH ft AS (SELECT * FROM finetune_curves WHERE source <> 'scratch'),
     sc AS (SELECT * FROM finetune_curves WHERE source = 'scratch'),
     span AS (
        SELECT ft.source, ft.target, ft.seed,
               MAX(MIN(ft.iteration), (SELECT MIN(iteration) FROM sc WHERE sc.target = ft.target AND sc.seed = ft.seed)) AS first_it,
               MIN(MAX(ft.iteration), (SELECT MAX(iteration) FROM sc WHERE sc.target = ft.target AND sc.seed = ft.seed)) AS last_it
        FROM ft GROUP BY ft.source, ft.target, ft.seed),
     ft_area AS (
        SELECT source, target, seed, SUM(step) AS area FROM (
            SELECT f.source, f.target, f.seed,
                   (f.iteration - LAG(f.iteration) OVER w) * (f.success_rate + LAG(f.success_rate) OVER w) / 2.0 AS step,
                   f.iteration, LAG(f.iteration) OVER w AS prev
            FROM ft f WINDOW w AS (PARTITION BY f.source, f.target, f.seed ORDER BY f.iteration))
        JOIN span USING (source, target, seed)
        WHERE prev IS NOT NULL AND prev >= first_it AND iteration <= last_it
        GROUP BY source, target, seed),
     sc_area AS (
        SELECT span.source, span.target, span.seed, SUM(step) AS area FROM (
            SELECT s.target, s.seed,
                   (s.iteration - LAG(s.iteration) OVER w) * (s.success_rate + LAG(s.success_rate) OVER w) / 2.0 AS step,
                   s.iteration, LAG(s.iteration) OVER w AS prev
            FROM sc s WINDOW w AS (PARTITION BY s.target, s.seed ORDER BY s.iteration)) x
        JOIN span ON span.target = x.target AND span.seed = x.seed
        WHERE prev IS NOT NULL AND prev >= first_it AND iteration <= last_it
        GROUP BY span.source, span.target, span.seed)
SELECT span.source, span.target, span.seed,
       (SELECT success_rate FROM ft WHERE ft.source = span.source AND ft.target = span.target AND ft.seed = span.seed ORDER BY iteration LIMIT 1)
     - (SELECT success_rate FROM sc WHERE sc.target = span.target AND sc.seed = span.seed ORDER BY iteration LIMIT 1) AS jumpstart,
       (SELECT success_rate FROM ft WHERE ft.source = span.source AND ft.target = span.target AND ft.seed = span.seed ORDER BY iteration DESC LIMIT 1)
     - (SELECT success_rate FROM sc WHERE sc.target = span.target AND sc.seed = span.seed ORDER BY iteration DESC LIMIT 1) AS asymptotic_gain,
       CASE WHEN sc_area.area > 0 THEN (ft_area.area - sc_area.area) / sc_area.area END AS area_ratio,
       (SELECT MIN(iteration) FROM ft WHERE ft.source = span.source AND ft.target = span.target AND ft.seed = span.seed AND success_rate >= 0.9) AS transfer_to_threshold,
       (SELECT MIN(iteration) FROM sc WHERE sc.target = span.target AND sc.seed = span.seed AND success_rate >= 0.9) AS scratch_to_threshold
FROM span
LEFT JOIN ft_area USING (source, target, seed)
LEFT JOIN sc_area USING (source, target, seed);
