-- Attempts may end `stalled`: the worker made no progress for its stall
-- limit and was killed (see crates/xfer-core/src/exec/stall.rs). SQLite
-- cannot change a CHECK constraint, so the table is rebuilt with every row
-- and id kept; nothing refers to it.
CREATE TABLE attempts_v7 (
    id          INTEGER PRIMARY KEY,
    job_id      TEXT NOT NULL REFERENCES jobs(id),
    sweep_id    INTEGER NOT NULL REFERENCES sweeps(id),
    started_at  TEXT NOT NULL,
    finished_at TEXT,
    status      TEXT NOT NULL CHECK (status IN ('running', 'done', 'failed', 'interrupted', 'stalled')),
    error       TEXT,
    stderr      TEXT
);
INSERT INTO attempts_v7 (id, job_id, sweep_id, started_at, finished_at, status, error, stderr)
SELECT id, job_id, sweep_id, started_at, finished_at, status, error, stderr FROM attempts;
DROP TABLE attempts;
ALTER TABLE attempts_v7 RENAME TO attempts;
