-- Resume from checkpoints (issue 6): a queued or running job's last engine
-- checkpoint, the attempt whose stored chunks 0..=checkpoint_seq hold the
-- samples before it, the sample index it resumes at, and its file
-- (relative to the data directory).
ALTER TABLE jobs ADD COLUMN checkpoint_attempt INTEGER;
ALTER TABLE jobs ADD COLUMN checkpoint_seq INTEGER;
ALTER TABLE jobs ADD COLUMN checkpoint_samples INTEGER;
ALTER TABLE jobs ADD COLUMN checkpoint_path TEXT;
