-- Run-file integrity (issue 17): the SHA-256 (lowercase hex) of a done
-- job's run file, recorded when the file is assembled, and the job the file
-- was written for (its metadata's job_id; a reused job shares another
-- job's file). Files stored before have no checksum and are checked by job
-- id only; the writer of each is the lowest job id that names the file.
ALTER TABLE jobs ADD COLUMN run_sha256 TEXT;
ALTER TABLE jobs ADD COLUMN run_job_id INTEGER;
UPDATE jobs SET run_job_id = (SELECT MIN(j2.id) FROM jobs AS j2 WHERE j2.run_path = jobs.run_path)
    WHERE run_path IS NOT NULL;
