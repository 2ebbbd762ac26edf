//! Readers never write: `results`, `pull --data` and `figures` on a data
//! directory leave every file in it byte-identical (no WAL or SHM file
//! created, changed, folded or deleted, no directory created), after a
//! clean stop and after the coordinator was killed with its last
//! transactions still in its write-ahead log, which the readers see.

use crate::common;

use std::collections::BTreeMap;
use std::path::Path;
use std::time::Duration;

use common::{coordinator, run, spawn, submit, wait_for_file, wait_until};

const LONG: Duration = Duration::from_secs(180);

/// Two short MD runs of one point.
const SMALL: &str =
    "name = \"readers\"\ntau = 40.0\nseeds = 2\nrelax = 0.0\n[[scan]]\nengine = \"md\"\nalpha = [0.9]\nn = [100]\n";

/// Every file under `dir` with its bytes (directories included, as empty
/// entries, so a directory created by a reader shows too).
fn contents(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    fn walk(root: &Path, dir: &Path, out: &mut BTreeMap<String, Vec<u8>>) {
        for e in std::fs::read_dir(dir).unwrap().flatten() {
            let p = e.path();
            let rel = p.strip_prefix(root).unwrap().display().to_string();
            if p.is_dir() {
                out.insert(format!("{rel}/"), Vec::new());
                walk(root, &p, out);
            } else {
                out.insert(rel, std::fs::read(&p).unwrap());
            }
        }
    }
    let mut out = BTreeMap::new();
    walk(dir, dir, &mut out);
    out
}

/// The entries of two snapshots that differ (added, removed or changed).
fn changed(before: &BTreeMap<String, Vec<u8>>, after: &BTreeMap<String, Vec<u8>>) -> Vec<String> {
    let names: std::collections::BTreeSet<&String> = before.keys().chain(after.keys()).collect();
    names.into_iter().filter(|n| before.get(*n) != after.get(*n)).cloned().collect()
}

/// Runs the three readers on `data` (outputs go to `out`, outside it) and
/// checks each succeeds and sees the sweep's two finished runs.
fn read_everything(data: &Path, out: &Path) {
    let d = data.to_str().unwrap();
    let r = run(&["results", d, "--json"]);
    assert!(r.status.success(), "results: {}", String::from_utf8_lossy(&r.stderr));
    let v: serde_json::Value = serde_json::from_slice(&r.stdout).unwrap();
    assert_eq!(v["state"], "done", "{v}");
    let runs = out.join("runs.csv");
    let r = run(&["pull", "1", "--data", d, "--table", "runs", "--out", runs.to_str().unwrap()]);
    assert!(r.status.success(), "pull --data: {}", String::from_utf8_lossy(&r.stderr));
    let csv = std::fs::read_to_string(&runs).unwrap();
    assert_eq!(csv.lines().filter(|l| l.contains(",done,")).count(), 2, "{csv}");
    let figs = out.join("figures");
    let r = run(&["figures", d, "--out", figs.to_str().unwrap(), "--format", "svg"]);
    assert!(r.status.success(), "figures: {}", String::from_utf8_lossy(&r.stderr));
}

#[test]
fn readers_leave_the_data_directory_byte_identical_also_after_a_coordinator_sigkill() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let addr = dir.path().join("addr");
    let wal = data.join(format!("{}-wal", granflux_coordinator::DB_FILE));
    let shm = data.join(format!("{}-shm", granflux_coordinator::DB_FILE));
    {
        let mut c = coordinator(&data, "127.0.0.1:0", &addr);
        let url = wait_for_file(&addr, Duration::from_secs(30));
        let id = submit(dir.path(), &url, SMALL);
        let _w = spawn(&["worker", "--coordinator", &url, "--slots", "2"]);
        let s = wait_until(&url, &id, "the sweep", LONG, |s| s["state"] != "running");
        assert_eq!(s["state"], "done", "{s}");
        c.kill9();
    }
    // The coordinator died before folding its log in: the readers must see
    // what is only in the WAL, and leave WAL and SHM as they are.
    assert!(wal.metadata().is_ok_and(|m| m.len() > 0), "the killed coordinator left its WAL");
    let before = contents(&data);
    read_everything(&data, dir.path());
    assert_eq!(changed(&before, &contents(&data)), Vec::<String>::new(), "a reader changed these after a SIGKILL");
    assert!(wal.exists() && shm.exists());

    // After a clean stop (SIGINT) of a coordinator that recovered the log,
    // the same.
    {
        let mut c = coordinator(&data, "127.0.0.1:0", &addr);
        let _url = wait_for_file(&addr, Duration::from_secs(30));
        let int = std::process::Command::new("kill").args(["-INT", &c.0.id().to_string()]).status().unwrap();
        assert!(int.success());
        let exit = c.0.wait().unwrap();
        assert!(exit.success(), "{exit:?}");
    }
    let before = contents(&data);
    read_everything(&data, dir.path());
    assert_eq!(changed(&before, &contents(&data)), Vec::<String>::new(), "a reader changed these after a clean stop");
}
