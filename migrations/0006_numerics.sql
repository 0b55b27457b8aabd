-- The numeric signature of the process that wrote each checkpoint (torch
-- version, ATen/oneDNN/MKL instruction sets, CPU model; see src/rl/numerics.rs).
-- NULL for checkpoints adopted from disk without a journal entry.
ALTER TABLE checkpoints ADD COLUMN numerics TEXT;
