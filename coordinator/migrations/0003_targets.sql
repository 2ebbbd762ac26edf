-- Precision targets (issue 9): a point's target (JSON of target::Target,
-- NULL for a fixed seed count) and where it stands (running, met,
-- max_runs); a sweep's --force applies to the runs its targets add later.
ALTER TABLE points ADD COLUMN target TEXT;
ALTER TABLE points ADD COLUMN target_state TEXT;
ALTER TABLE sweeps ADD COLUMN force INTEGER NOT NULL DEFAULT 0;
