-- Reuse of identical jobs (issue 9): the canonical text of a job's
-- parameters, seed and engine version.
ALTER TABLE jobs ADD COLUMN job_key TEXT;
CREATE INDEX jobs_key ON jobs(job_key, state);
