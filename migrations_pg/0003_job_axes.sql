-- The values of a spec's setting axes for each job they produced (the twin of
-- migrations/0008_job_axes.sql); the views carrying them are the store's
-- (crates/xfer-core/src/store/views.rs).
CREATE TABLE job_axes (
    job_id TEXT NOT NULL REFERENCES jobs(id),
    axis   TEXT NOT NULL,
    value  TEXT NOT NULL,
    PRIMARY KEY (job_id, axis)
);
