//! Faults that leave both processes alive: a network cut between worker
//! and coordinator (through a TCP relay the test controls), and a data
//! directory that cannot take a job's run file.

use crate::common;

use std::io::{Read, Write};
use std::net::{Shutdown, TcpListener, TcpStream};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use common::{check_md_runs_reproduce, coordinator, run, spawn, submit, wait_for_file, wait_until};

const LONG: Duration = Duration::from_secs(120);

/// A loopback TCP relay to `target`; while `cut` is set it drops every
/// connection and refuses new ones (accepts and closes at once).
fn relay(target: String, cut: Arc<AtomicBool>) -> String {
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = listener.local_addr().unwrap();
    std::thread::spawn(move || {
        for client in listener.incoming() {
            let Ok(client) = client else { continue };
            if cut.load(Ordering::SeqCst) {
                let _ = client.shutdown(Shutdown::Both);
                continue;
            }
            let Ok(server) = TcpStream::connect(&target) else { continue };
            for (mut from, mut to) in [
                (client.try_clone().unwrap(), server.try_clone().unwrap()),
                (server.try_clone().unwrap(), client.try_clone().unwrap()),
            ] {
                let cut = cut.clone();
                std::thread::spawn(move || {
                    let mut buf = [0u8; 16384];
                    loop {
                        if cut.load(Ordering::SeqCst) {
                            break;
                        }
                        let _ = from.set_read_timeout(Some(Duration::from_millis(50)));
                        match from.read(&mut buf) {
                            Ok(0) => break,
                            Ok(n) => {
                                if to.write_all(&buf[..n]).is_err() {
                                    break;
                                }
                            }
                            Err(e)
                                if e.kind() == std::io::ErrorKind::WouldBlock
                                    || e.kind() == std::io::ErrorKind::TimedOut => {}
                            Err(_) => break,
                        }
                    }
                    let _ = from.shutdown(Shutdown::Both);
                    let _ = to.shutdown(Shutdown::Both);
                });
            }
        }
    });
    format!("http://{addr}")
}

#[test]
fn network_cut_workers_back_off_and_resume_without_duplicates() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let addr = dir.path().join("addr");
    let _c = coordinator(&data, "127.0.0.1:0", &addr);
    let url = wait_for_file(&addr, Duration::from_secs(30));
    let cut = Arc::new(AtomicBool::new(false));
    let via = relay(url.trim_start_matches("http://").to_string(), cut.clone());
    let id = submit(
        dir.path(),
        &url,
        "name = \"cut\"\ntau = 300.0\nseeds = 4\nrelax = 20.0\nseed = 8\n[[scan]]\nengine = \"md\"\nalpha = [0.8]\nn = [500]\n",
    );
    let _w = spawn(&["worker", "--coordinator", &via, "--slots", "2", "--chunk-samples", "128"]);
    wait_until(&url, &id, "the first chunks", LONG, |s| s["samples_received"].as_u64().unwrap_or(0) >= 256);
    // Cut for longer than the 2 s lease: the coordinator re-queues the jobs.
    cut.store(true, Ordering::SeqCst);
    std::thread::sleep(Duration::from_secs(3));
    let during = common::status(&url, &id).unwrap();
    cut.store(false, Ordering::SeqCst);
    let done = wait_until(&url, &id, "completion after the cut", LONG, |s| s["state"] != "running");
    assert_eq!(done["state"], "done", "{done} (during the cut: {during})");
    assert_eq!(done["jobs_done"], 4);
    let (attempts, _) = check_md_runs_reproduce(dir.path(), &data, &url, &id, "300", "500");
    assert_eq!(attempts.len(), 4, "each job stored once");
    assert!(attempts.iter().any(|a| *a > 1), "the cut must have cost at least one lease: {attempts:?}");
}

#[test]
fn unwritable_run_directory_fails_the_job_cleanly_and_keeps_serving() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let addr = dir.path().join("addr");
    let _c = coordinator(&data, "127.0.0.1:0", &addr);
    let url = wait_for_file(&addr, Duration::from_secs(30));
    // A file where sweep 1's run directory must go: every completion of
    // sweep 1 fails to store (as a full or broken disk would).
    std::fs::write(data.join("runs").join("sweep-1"), b"in the way").unwrap();
    let id = submit(
        dir.path(),
        &url,
        "name = \"disk\"\ntau = 5.0\nseeds = 1\nrelax = 5.0\n[[scan]]\nengine = \"md\"\nalpha = [0.9]\nn = [100]\n",
    );
    let _w = spawn(&["worker", "--coordinator", &url, "--slots", "1"]);
    let end = wait_until(&url, &id, "the job to fail", LONG, |s| s["state"] != "running");
    assert_eq!(end["state"], "failed", "{end}");
    assert_eq!(end["jobs_failed"], 1);
    let errors = end["recent_errors"].to_string();
    assert!(errors.contains("completion refused") && errors.contains("storage"), "{errors}");
    // The coordinator keeps serving: a second sweep on a healthy path completes.
    let id2 = submit(
        dir.path(),
        &url,
        "name = \"ok\"\ntau = 5.0\nseeds = 1\nrelax = 5.0\nseed = 1\n[[scan]]\nengine = \"md\"\nalpha = [0.9]\nn = [100]\n",
    );
    let end2 = wait_until(&url, &id2, "the second sweep", LONG, |s| s["state"] != "running");
    assert_eq!(end2["state"], "done", "{end2}");
    let out = run(&["status", "--coordinator", &url, "--json"]);
    let listed: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(listed.as_array().map(Vec::len), Some(2), "{listed}");
}

/// A real full disk (a 4 MiB tmpfs filled to the last byte; skipped with a
/// message where a tmpfs cannot be mounted, unless GRANFLUX_REQUIRE_TMPFS=1,
/// as in CI): the worker is refused with errors that say storage, leasing
/// pauses (logged once, shown by `granflux workers`), no attempt is burnt and
/// no job fails (`--max-attempts 1`: one burnt attempt would fail its job
/// for good), and freeing the space resumes the sweep without a restart:
/// every job completes on its first attempt, bit-identical to `simulate`.
#[test]
fn a_full_data_directory_fails_no_job_and_freeing_space_resumes_the_sweep() {
    let dir = tempfile::tempdir().unwrap();
    let Some(disk) = granflux_testkit::disk::SmallDisk::mount_or_skip(&dir.path().join("mnt"), 4 << 20) else {
        return;
    };
    let data = disk.path().join("data");
    let addr = dir.path().join("addr");
    let log_path = dir.path().join("coordinator.log");
    let _c = common::Proc(
        std::process::Command::new(common::BIN)
            .args(["coordinator", "--listen", "127.0.0.1:0", "--lease-timeout", "2", "--max-attempts", "1"])
            .arg("--data")
            .arg(&data)
            .arg("--address-file")
            .arg(&addr)
            .stdout(std::process::Stdio::null())
            .stderr(std::fs::File::create(&log_path).unwrap())
            .spawn()
            .unwrap(),
    );
    let url = wait_for_file(&addr, Duration::from_secs(30));
    let id = submit(
        dir.path(),
        &url,
        "name = \"full\"\ntau = 20.0\nseeds = 2\nrelax = 20.0\nseed = 3\n[[scan]]\nengine = \"md\"\nalpha = [0.8]\nn = [100]\n",
    );
    let filler = disk.fill();
    let worker_log = dir.path().join("worker.log");
    let _w = common::Proc(
        std::process::Command::new(common::BIN)
            .args(["worker", "--coordinator", &url, "--slots", "1"])
            .stdout(std::process::Stdio::null())
            .stderr(std::fs::File::create(&worker_log).unwrap())
            .spawn()
            .unwrap(),
    );
    // Three lease timeouts with the disk full.
    std::thread::sleep(Duration::from_secs(6));
    let during = common::status(&url, &id).unwrap();
    assert_eq!((during["jobs_failed"].as_u64(), during["jobs_done"].as_u64()), (Some(0), Some(0)), "{during}");
    assert_eq!(during["state"], "running", "{during}");
    let workers = run(&["workers", "--coordinator", &url, "--json"]);
    let cluster: serde_json::Value = serde_json::from_slice(&workers.stdout).unwrap();
    let paused = cluster["leasing_paused"].as_str().unwrap_or_default().to_string();
    let full = paused.contains("full") || paused.contains("No space left on device");
    assert!(paused.contains("cannot be written") && full, "{cluster}");
    let said = std::fs::read_to_string(&worker_log).unwrap();
    assert!(said.contains("storage"), "the worker's errors must say storage:\n{said}");
    assert!(!said.contains("lease expired"), "{said}");

    std::fs::remove_file(&filler).unwrap();
    let done = wait_until(&url, &id, "the sweep after space was freed", LONG, |s| s["state"] != "running");
    assert_eq!(done["state"], "done", "{done} (while full: {during})");
    let (attempts, _) = check_md_runs_reproduce(dir.path(), &data, &url, &id, "20", "100");
    assert_eq!(attempts, vec![1, 1], "a refused lease is not an attempt");
    let log = std::fs::read_to_string(&log_path).unwrap();
    let count = |needle: &str| log.lines().filter(|l| l.contains(needle)).count();
    assert_eq!(count("leasing paused"), 1, "one line when it pauses:\n{log}");
    assert_eq!(count("leasing resumed"), 1, "one line when it resumes:\n{log}");
    assert_eq!(count("expired (no heartbeat)"), 0, "{log}");
}
