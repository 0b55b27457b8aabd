-- Evaluations of a baseline policy (the twin of migrations/0009_baselines.sql):
-- an evaluate job with `policy` set and no `model_job`.
ALTER TABLE jobs ADD COLUMN policy TEXT;

CREATE VIEW baseline_results AS
SELECT e.job_id, j.policy, j.task AS eval_task, j.eval_seed,
       e.episodes, e.successes, e.collisions, e.timeouts,
       CAST(e.successes AS DOUBLE PRECISION) / e.episodes AS success_rate,
       e.success_low, e.success_high, e.mean_time_to_cross
FROM evaluations e
JOIN jobs j ON j.id = e.job_id
WHERE j.policy IS NOT NULL;
