-- granflux coordinator state, schema version 1.
CREATE TABLE sweeps (
    id INTEGER PRIMARY KEY,
    name TEXT NOT NULL,
    toml TEXT NOT NULL,
    state TEXT NOT NULL,
    seed INTEGER NOT NULL,
    created_at INTEGER NOT NULL
);

CREATE TABLE points (
    id INTEGER PRIMARY KEY,
    sweep_id INTEGER NOT NULL REFERENCES sweeps(id),
    idx INTEGER NOT NULL,
    spec TEXT NOT NULL,
    group_key TEXT NOT NULL,
    n INTEGER NOT NULL,
    analysis TEXT,
    analysis_error TEXT
);
CREATE INDEX points_sweep ON points(sweep_id);

CREATE TABLE jobs (
    id INTEGER PRIMARY KEY,
    sweep_id INTEGER NOT NULL REFERENCES sweeps(id),
    point_id INTEGER NOT NULL REFERENCES points(id),
    replica INTEGER NOT NULL,
    seed INTEGER NOT NULL,
    state TEXT NOT NULL,
    attempts INTEGER NOT NULL DEFAULT 0,
    summary TEXT,
    error TEXT,
    run_path TEXT
);
CREATE INDEX jobs_sweep ON jobs(sweep_id);
CREATE INDEX jobs_point ON jobs(point_id);

CREATE TABLE workers (
    id INTEGER PRIMARY KEY,
    hostname TEXT NOT NULL,
    slots INTEGER NOT NULL,
    version TEXT NOT NULL,
    registered_at INTEGER NOT NULL
);

CREATE TABLE attempts (
    id INTEGER PRIMARY KEY,
    job_id INTEGER NOT NULL REFERENCES jobs(id),
    worker_id INTEGER NOT NULL,
    state TEXT NOT NULL,
    started_at INTEGER NOT NULL,
    ended_at INTEGER
);
CREATE INDEX attempts_job ON attempts(job_id);

CREATE TABLE chunks (
    attempt_id INTEGER NOT NULL REFERENCES attempts(id),
    seq INTEGER NOT NULL,
    first_sample INTEGER NOT NULL,
    rows INTEGER NOT NULL,
    path TEXT NOT NULL,
    PRIMARY KEY (attempt_id, seq)
);

CREATE TABLE extrapolations (
    id INTEGER PRIMARY KEY,
    sweep_id INTEGER NOT NULL REFERENCES sweeps(id),
    group_key TEXT NOT NULL,
    result TEXT NOT NULL,
    UNIQUE (sweep_id, group_key)
);
