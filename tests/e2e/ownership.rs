//! One owner per data directory, and state that cannot silently vanish
//! (issue 17): a second coordinator or `granflux run` on a live
//! coordinator's directory is refused naming the holder, the lock dies with
//! its holder (even by SIGKILL), and a directory whose runs outlived its
//! database is refused instead of being started over.

use crate::common;

use std::time::Duration;

use common::{coordinator, coordinator_args, run, wait_for_file};

fn stderr(out: &std::process::Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

#[test]
fn a_second_owner_of_a_data_directory_is_refused_until_the_first_dies() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let addr_a = dir.path().join("a.addr");
    let mut a = coordinator(&data, "127.0.0.1:0", &addr_a);
    let url = wait_for_file(&addr_a, Duration::from_secs(30));
    let holder = format!("pid {} serving at {url}", a.0.id());

    // A second coordinator: refused before it announces an address.
    let addr_b = dir.path().join("b.addr");
    let out = run(&coordinator_args(&data, "127.0.0.1:0", &addr_b));
    assert!(!out.status.success());
    let err = stderr(&out);
    assert!(err.contains("in use by another granflux coordinator"), "{err}");
    assert!(err.contains(&holder), "the refusal names the holder ({holder}): {err}");
    assert!(!addr_b.exists(), "a refused coordinator writes no address file");

    // The embedded coordinator of `granflux run` likewise.
    let sweep = dir.path().join("s.toml");
    std::fs::write(
        &sweep,
        "name = \"t\"\ntau = 20.0\nseeds = 1\nseed = 1\n[[scan]]\nengine = \"md\"\nalpha = [0.8]\nn = [100]\n",
    )
    .unwrap();
    let out = run(&["run", sweep.to_str().unwrap(), "--data", data.to_str().unwrap(), "--workers", "1"]);
    assert!(!out.status.success());
    let err = stderr(&out);
    assert!(err.contains(&holder), "{err}");

    // SIGKILL releases the lock: a new coordinator starts on the directory.
    a.kill9();
    let addr_c = dir.path().join("c.addr");
    let _c = coordinator(&data, "127.0.0.1:0", &addr_c);
    wait_for_file(&addr_c, Duration::from_secs(30));
}

/// A coordinator on `data`: its exit status and stderr, or None if it was
/// still serving after `wait` (and was killed).
fn start_briefly(data: &std::path::Path, wait: Duration) -> Option<(bool, String)> {
    let mut child = std::process::Command::new(common::BIN)
        .args(["coordinator", "--listen", "127.0.0.1:0", "--data", data.to_str().unwrap()])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let start = std::time::Instant::now();
    while start.elapsed() < wait {
        if let Some(status) = child.try_wait().unwrap() {
            let mut err = String::new();
            std::io::Read::read_to_string(child.stderr.as_mut().unwrap(), &mut err).unwrap();
            return Some((status.success(), err));
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let _ = child.kill();
    let _ = child.wait();
    None
}

#[test]
fn runs_without_their_database_are_refused_not_started_over() {
    let dir = tempfile::tempdir().unwrap();
    let fake_run = |data: &std::path::Path| {
        std::fs::create_dir_all(data.join("runs/sweep-1")).unwrap();
        std::fs::write(data.join("runs/sweep-1/job-1.parquet"), b"stored run").unwrap();
    };
    // No database at all, then an empty (0-byte) one.
    let missing = dir.path().join("missing");
    fake_run(&missing);
    let empty = dir.path().join("empty");
    fake_run(&empty);
    std::fs::write(empty.join("granflux.sqlite"), b"").unwrap();
    for (data, what) in [(&missing, "is missing or empty"), (&empty, "is missing or empty")] {
        let (ok, err) = start_briefly(data, Duration::from_secs(30)).expect("the coordinator exits");
        assert!(!ok);
        assert!(err.contains("1 run files are stored under runs/") && err.contains(what), "{err}");
        assert!(!data.join("chunks").exists(), "nothing was created in {}", data.display());
    }
    // A database that holds no sweeps (recreated by hand) beside stored runs.
    let fresh = dir.path().join("fresh");
    assert!(start_briefly(&fresh, Duration::from_secs(3)).is_none(), "an empty directory is served");
    fake_run(&fresh);
    let (ok, err) = start_briefly(&fresh, Duration::from_secs(30)).expect("the coordinator exits");
    assert!(!ok);
    assert!(err.contains("holds no sweeps"), "{err}");
    // The stored run is untouched.
    assert_eq!(std::fs::read(fresh.join("runs/sweep-1/job-1.parquet")).unwrap(), b"stored run");
}
