//! A real small filesystem for disk-full tests: a tmpfs of a few MiB
//! mounted at a directory (needs root, or CAP_SYS_ADMIN), filled to the
//! last byte on demand, unmounted when dropped.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::Command;

/// The variable that turns "cannot mount a tmpfs here" from a skip into a
/// failure (CI runs as root and sets it).
pub const REQUIRE_VAR: &str = "GRANFLUX_REQUIRE_TMPFS";

/// A mounted tmpfs, unmounted (lazily) on drop.
#[derive(Debug)]
pub struct SmallDisk {
    dir: PathBuf,
}

impl SmallDisk {
    /// Mounts a tmpfs of `bytes` at `dir` (created if missing). Err says why
    /// it could not (not root, no `mount`, a container without the right).
    pub fn mount(dir: &Path, bytes: u64) -> Result<SmallDisk, String> {
        std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
        let out = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={bytes}"), "tmpfs"])
            .arg(dir)
            .output()
            .map_err(|e| format!("mount: {e}"))?;
        if !out.status.success() {
            return Err(format!("mount -t tmpfs: {}", String::from_utf8_lossy(&out.stderr).trim()));
        }
        Ok(SmallDisk { dir: dir.to_path_buf() })
    }

    /// [`SmallDisk::mount`], or None with a message on stderr when the
    /// machine does not allow it, unless [`REQUIRE_VAR`]`=1`, where that
    /// panics.
    pub fn mount_or_skip(dir: &Path, bytes: u64) -> Option<SmallDisk> {
        match SmallDisk::mount(dir, bytes) {
            Ok(d) => Some(d),
            Err(why) => {
                let required = std::env::var(REQUIRE_VAR).is_ok_and(|v| v == "1");
                assert!(!required, "{REQUIRE_VAR}=1 but a tmpfs cannot be mounted: {why}");
                eprintln!(
                    "skipped: a real full disk needs a tmpfs mount ({why}); set {REQUIRE_VAR}=1 to make this a failure"
                );
                None
            }
        }
    }

    /// The mount point.
    pub fn path(&self) -> &Path {
        &self.dir
    }

    /// Fills the filesystem to the last byte with `filler` (a file in the
    /// mount point) and returns its path; removing it frees the space.
    pub fn fill(&self) -> PathBuf {
        let path = self.dir.join("filler");
        let mut f = std::fs::OpenOptions::new().create(true).append(true).open(&path).expect("filler opens");
        for block in [1 << 16, 4096, 1] {
            let buf = vec![0xA5u8; block];
            while f.write_all(&buf).is_ok() {}
        }
        let _ = f.sync_all();
        path
    }

    /// Bytes free on the filesystem (from `df`), for messages.
    pub fn free_bytes(&self) -> Option<u64> {
        let out = Command::new("df").args(["--output=avail", "-B1"]).arg(&self.dir).output().ok()?;
        String::from_utf8_lossy(&out.stdout).lines().nth(1)?.trim().parse().ok()
    }
}

impl Drop for SmallDisk {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg("-l").arg(&self.dir).status();
    }
}
