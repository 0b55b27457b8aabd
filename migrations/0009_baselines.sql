-- Evaluations of a baseline policy (`evaluate: { policy: go }` or `ttc`)
-- instead of a model: an evaluate job with `policy` set and no `model_job`.
-- The views over `evaluation_results` join the model, so they never hold one.
ALTER TABLE jobs ADD COLUMN policy TEXT;

-- Every baseline evaluation: the policy, the task it played and its outcomes.
CREATE VIEW baseline_results AS
SELECT e.job_id, j.policy, j.task AS eval_task, j.eval_seed,
       e.episodes, e.successes, e.collisions, e.timeouts,
       CAST(e.successes AS REAL) / e.episodes AS success_rate,
       e.success_low, e.success_high, e.mean_time_to_cross
FROM evaluations e
JOIN jobs j ON j.id = e.job_id
WHERE j.policy IS NOT NULL;
