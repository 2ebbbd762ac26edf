-- Spot checks (issue 29 item 3): who produced each done job's run and the
-- digest (wire::SampleDigest, lowercase hex, of every sample from 0) of its
-- samples, so a second worker's run of the same seed can be compared bit
-- for bit; where the job's check stands (NULL: not selected, or stored
-- before checks existed); a sweep's verify_fraction (0 for sweeps stored
-- before: they were never checked).
ALTER TABLE jobs ADD COLUMN run_worker_id INTEGER;
ALTER TABLE jobs ADD COLUMN samples_sha256 TEXT;
ALTER TABLE jobs ADD COLUMN check_state TEXT
    CHECK (check_state IS NULL OR check_state IN ('pending', 'confirmed', 'skipped', 'gave_up'));
ALTER TABLE sweeps ADD COLUMN verify_fraction REAL NOT NULL DEFAULT 0;
-- Attempts that re-ran a done job to check it (their run is compared, not kept).
ALTER TABLE attempts ADD COLUMN checks INTEGER NOT NULL DEFAULT 0;

-- Every check's outcome: a second worker's run agreeing with the stored
-- one (confirmed) or not (mismatch), or a later run settling a dispute
-- (settled: it agrees with one of the disputed runs).
CREATE TABLE spot_checks (
    id INTEGER PRIMARY KEY,
    job_id INTEGER NOT NULL REFERENCES jobs(id),
    sweep_id INTEGER NOT NULL REFERENCES sweeps(id),
    attempt_id INTEGER NOT NULL,
    worker_id INTEGER NOT NULL,
    against_worker_id INTEGER NOT NULL,
    outcome TEXT NOT NULL CHECK (outcome IN ('confirmed', 'mismatch', 'settled')),
    created_at INTEGER NOT NULL
);
CREATE INDEX spot_checks_sweep ON spot_checks(sweep_id);

-- Runs taken out of service: never served to analysis or reused. A
-- disputed run (its check disagreed) stays `open` until a run on another
-- worker agrees with one of the disputed ones; a run of a worker found odd
-- is quarantined closed at once. The file, if one was stored, stays where
-- it was (never overwritten; the job's next run is stored under another
-- name).
CREATE TABLE quarantined_runs (
    id INTEGER PRIMARY KEY,
    job_id INTEGER NOT NULL REFERENCES jobs(id),
    sweep_id INTEGER NOT NULL REFERENCES sweeps(id),
    worker_id INTEGER NOT NULL,
    samples_sha256 TEXT NOT NULL,
    run_path TEXT,
    run_sha256 TEXT,
    cause TEXT NOT NULL CHECK (cause IN ('check_mismatch', 'odd_worker')),
    open INTEGER NOT NULL,
    created_at INTEGER NOT NULL
);
CREATE INDEX quarantined_runs_job ON quarantined_runs(job_id);
