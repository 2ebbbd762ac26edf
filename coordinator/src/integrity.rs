//! Run files that cannot change unseen: a SHA-256 of every run file is
//! stored with its job when the file is assembled, the file is placed with
//! create-new semantics (an existing run file is never replaced), and every
//! read that serves a run file (`pull` of the `runs` and `timeseries`
//! tables, reuse by a new sweep) first checks the checksum and the job id
//! the file's own metadata names. Blocking functions: callers run them on
//! blocking threads.

use std::io::Read;
use std::path::Path;

use sha2::{Digest, Sha256};

use crate::CoordinatorError;
use crate::ids::JobId;

/// The SHA-256 of a file, as lowercase hex.
pub(crate) fn sha256_file(path: &Path) -> Result<String, CoordinatorError> {
    let io = |e: std::io::Error| CoordinatorError::Storage(format!("{}: {e}", path.display()));
    let mut file = std::fs::File::open(path).map_err(io)?;
    let mut hasher = Sha256::new();
    let mut buf = vec![0u8; 1 << 16];
    loop {
        let n = file.read(&mut buf).map_err(io)?;
        if n == 0 {
            break;
        }
        hasher.update(&buf[..n]);
    }
    Ok(hex(&hasher.finalize()))
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// Moves the finished file `tmp` to `path` unless a file is already there
/// (a hard link, which fails rather than replace). An existing file with the
/// same checksum is the same run (a completion retried after its row failed
/// to store) and is kept; one with another checksum is refused, naming it.
/// Either way `tmp` is removed. Returns the checksum of the file in place.
pub(crate) fn place_new(tmp: &Path, path: &Path) -> Result<String, CoordinatorError> {
    let result = place_new_inner(tmp, path);
    let _ = std::fs::remove_file(tmp);
    result
}

fn place_new_inner(tmp: &Path, path: &Path) -> Result<String, CoordinatorError> {
    let sha = sha256_file(tmp)?;
    match std::fs::hard_link(tmp, path) {
        Ok(()) => {
            if let Some(dir) = path.parent()
                && let Ok(d) = std::fs::File::open(dir)
            {
                let _ = d.sync_all();
            }
            Ok(sha)
        }
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
            let existing = sha256_file(path)?;
            if existing == sha {
                Ok(sha)
            } else {
                Err(CoordinatorError::Corrupt(format!(
                    "run file {}: already exists with other contents (sha256 {existing}, the new run's is {sha}); \
                     granflux never overwrites a stored run file",
                    path.display()
                )))
            }
        }
        Err(e) => Err(CoordinatorError::Storage(format!("{}: {e}", path.display()))),
    }
}

/// Checks a stored run file before it is served: its SHA-256 against the one
/// recorded at assembly (`None` for files stored before checksums were
/// recorded: those are checked by job id only), and the `job_id` its
/// metadata names against `job`, the job it was written for. The error
/// names the file.
pub(crate) fn verify_run(dir: &Path, rel: &str, sha256: Option<&str>, job: JobId) -> Result<(), CoordinatorError> {
    let path = dir.join(rel);
    let corrupt = |what: String| CoordinatorError::Corrupt(format!("run file {}: {what}", path.display()));
    if let Some(expected) = sha256 {
        let found = sha256_file(&path)?;
        if found != expected {
            return Err(corrupt(format!(
                "sha256 is {found}, but {expected} was recorded when it was stored (the file changed on disk; \
                 restore it from a backup, or resubmit with --force to recompute it)"
            )));
        }
    }
    let file = std::fs::File::open(&path).map_err(|e| corrupt(e.to_string()))?;
    let reader = parquet::file::serialized_reader::SerializedFileReader::new(file)
        .map_err(|e| corrupt(format!("not a readable Parquet file ({e})")))?;
    use parquet::file::reader::FileReader;
    let named = reader
        .metadata()
        .file_metadata()
        .key_value_metadata()
        .and_then(|kv| kv.iter().find(|e| e.key == "granflux.job_id").and_then(|e| e.value.clone()));
    match named {
        Some(j) if j == job.to_string() => Ok(()),
        Some(j) => Err(corrupt(format!("its metadata names job {j}, but it is stored as job {job}'s run"))),
        None => Err(corrupt(format!("its metadata names no job (expected job {job})"))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sha256_of_a_known_text() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("abc");
        std::fs::write(&p, b"abc").unwrap();
        // FIPS 180-2, appendix B.1.
        assert_eq!(sha256_file(&p).unwrap(), "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad");
    }

    #[test]
    fn a_placed_file_is_never_replaced_by_other_contents() {
        let dir = tempfile::tempdir().unwrap();
        let (tmp, path) = (dir.path().join(".tmp"), dir.path().join("run.parquet"));
        std::fs::write(&tmp, b"first run").unwrap();
        let sha = place_new(&tmp, &path).unwrap();
        assert!(!tmp.exists());
        // The same contents again: fine, the same checksum.
        std::fs::write(&tmp, b"first run").unwrap();
        assert_eq!(place_new(&tmp, &path).unwrap(), sha);
        // Other contents: refused, the stored file untouched, naming it.
        std::fs::write(&tmp, b"another run").unwrap();
        let e = place_new(&tmp, &path).unwrap_err().to_string();
        assert!(e.contains("run.parquet") && e.contains("never overwrites"), "{e}");
        assert_eq!(std::fs::read(&path).unwrap(), b"first run");
        assert!(!tmp.exists());
    }

    fn run_file(dir: &Path, rel: &str, job: &str) {
        let meta = std::collections::BTreeMap::from([("job_id".to_string(), job.to_string())]);
        let mut w = granflux_format::TimeSeriesWriter::create(&dir.join(rel), &meta).unwrap();
        w.push(&granflux_engine::Sample { tau: 1.0, temperature: 1.0, ..Default::default() }).unwrap();
        w.finish().unwrap();
    }

    #[test]
    fn verification_checks_the_checksum_and_the_files_own_job_id() {
        let dir = tempfile::tempdir().unwrap();
        run_file(dir.path(), "job-1.parquet", "1");
        run_file(dir.path(), "job-2.parquet", "2");
        let sha1 = sha256_file(&dir.path().join("job-1.parquet")).unwrap();
        verify_run(dir.path(), "job-1.parquet", Some(&sha1), JobId(1)).unwrap();
        verify_run(dir.path(), "job-1.parquet", None, JobId(1)).unwrap();
        // Another job's file in its place: the checksum differs, and without
        // a recorded checksum the metadata's job id still gives it away.
        std::fs::copy(dir.path().join("job-2.parquet"), dir.path().join("job-1.parquet")).unwrap();
        let e = verify_run(dir.path(), "job-1.parquet", Some(&sha1), JobId(1)).unwrap_err().to_string();
        assert!(e.contains("job-1.parquet") && e.contains("sha256 is"), "{e}");
        let e = verify_run(dir.path(), "job-1.parquet", None, JobId(1)).unwrap_err().to_string();
        assert!(e.contains("job-1.parquet") && e.contains("names job 2"), "{e}");
        // A missing file is named too.
        let e = verify_run(dir.path(), "job-3.parquet", None, JobId(3)).unwrap_err().to_string();
        assert!(e.contains("job-3.parquet"), "{e}");
    }
}
