-- Attempts may end `stalled` (the twin of migrations/0007_stalled.sql): the
-- worker made no progress for its stall limit and was killed.
ALTER TABLE attempts DROP CONSTRAINT attempts_status_check;
ALTER TABLE attempts ADD CONSTRAINT attempts_status_check CHECK (status IN ('running', 'done', 'failed', 'interrupted', 'stalled'));
