-- The values of a spec's setting axes (`for_each: { density: { sim.arrival_probability:
-- [0.1, 0.2] } }`) for each job they produced: job_axes (job_id, axis, value), value as
-- the spec's canonical text. The views that carry them as columns (curves,
-- finetune_curves, transfer_metrics, evaluation_results, direct_copy) are written by the
-- store for the axes the database holds (crates/xfer-core/src/store/views.rs).
CREATE TABLE job_axes (
    job_id TEXT NOT NULL REFERENCES jobs(id),
    axis   TEXT NOT NULL,
    value  TEXT NOT NULL,
    PRIMARY KEY (job_id, axis)
);
