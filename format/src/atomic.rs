//! The one way granflux writes a file that must never be seen torn: write
//! a temporary file beside it (`.STEM.partial-PID.EXT`: hidden, in the same
//! directory so
//! the rename cannot cross file systems), flush it to disk, rename it into
//! place, and flush the directory so the rename itself survives a power
//! loss. A failure removes the temporary file and leaves any previous file
//! at the path untouched.

use std::fs::File;
use std::io;
use std::path::{Path, PathBuf};

/// The temporary name a file at `path` is written under before its rename.
/// It keeps the extension last, for writers that choose the format by it
/// (the PNG encoder of `granflux figures`).
pub fn partial_path(path: &Path) -> PathBuf {
    let stem = path.file_stem().map_or_else(|| "file".into(), |n| n.to_string_lossy().into_owned());
    let ext = path.extension().map(|e| format!(".{}", e.to_string_lossy())).unwrap_or_default();
    path.with_file_name(format!(".{stem}.partial-{}{ext}", std::process::id()))
}

/// Flushes the finished temporary file `tmp` to disk and renames it to
/// `path`, then flushes `path`'s directory (best effort where directories
/// cannot be opened, as on some platforms).
pub fn commit(tmp: &Path, path: &Path) -> io::Result<()> {
    File::open(tmp)?.sync_all()?;
    std::fs::rename(tmp, path)?;
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty())
        && let Ok(d) = File::open(dir)
    {
        d.sync_all()?;
    }
    Ok(())
}

/// Writes the file at `path` through `write`, which is handed the
/// temporary path to create and fill; then [`commit`]s it. On any error the
/// temporary file is removed and the error returned.
pub fn write_with<E: From<io::Error>>(path: &Path, write: impl FnOnce(&Path) -> Result<(), E>) -> Result<(), E> {
    let tmp = partial_path(path);
    let result = write(&tmp).and_then(|()| commit(&tmp, path).map_err(E::from));
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

/// Writes `bytes` to `path` atomically.
pub fn write(path: &Path, bytes: &[u8]) -> io::Result<()> {
    write_with(path, |tmp| std::fs::write(tmp, bytes))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_write_replaces_the_file_whole_and_leaves_no_temporary() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("out.bin");
        write(&path, b"first").unwrap();
        write(&path, b"second").unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"second");
        let names: Vec<_> = std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name()).collect();
        assert_eq!(names, vec![std::ffi::OsString::from("out.bin")]);
    }

    #[test]
    fn a_failed_write_keeps_the_old_file_and_removes_the_temporary() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("out.bin");
        write(&path, b"kept").unwrap();
        let r: io::Result<()> = write_with(&path, |tmp| {
            std::fs::write(tmp, b"half")?;
            Err(io::Error::other("renderer failed"))
        });
        assert_eq!(r.unwrap_err().to_string(), "renderer failed");
        assert_eq!(std::fs::read(&path).unwrap(), b"kept");
        assert!(!partial_path(&path).exists());
    }

    #[test]
    fn the_temporary_is_hidden_beside_the_file_and_keeps_its_extension() {
        let p = partial_path(Path::new("/data/figs/fig4.png"));
        assert_eq!(p.parent(), Some(Path::new("/data/figs")));
        assert_eq!(p.extension().unwrap(), "png");
        assert!(p.file_name().unwrap().to_string_lossy().starts_with(".fig4.partial-"));
        assert!(partial_path(Path::new("out")).to_string_lossy().starts_with(".out.partial-"));
    }

    #[test]
    fn a_missing_directory_is_an_error_not_a_panic() {
        let dir = tempfile::tempdir().unwrap();
        assert!(write(&dir.path().join("no/such/dir/out.bin"), b"x").is_err());
    }
}
