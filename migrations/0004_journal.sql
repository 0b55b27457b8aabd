-- Journals: how many bytes of each job's journal (checkpoints/<job id>/events.jsonl)
-- the store has ingested. Committed in the same transaction as the rows the
-- bytes produced, so ingestion is idempotent.
ALTER TABLE jobs ADD COLUMN journal_offset INTEGER NOT NULL DEFAULT 0;
