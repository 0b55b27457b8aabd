-- Cluster submissions: stored by name before `sbatch` runs and with the Slurm
-- id after, so an orchestrator that died in between finds its jobs again.
CREATE TABLE submissions (
    name         TEXT PRIMARY KEY,          -- xfer-<job id>-<database tag>-<n>
    job_id       TEXT NOT NULL REFERENCES jobs(id),
    slurm_id     INTEGER,
    submitted_at TEXT NOT NULL,
    state        TEXT NOT NULL CHECK (state IN ('submitted', 'ended'))
);
CREATE INDEX submissions_open ON submissions (state, job_id);
