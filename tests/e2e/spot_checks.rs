//! Spot checks (issue 29 item 3) on real processes: a worker that alters
//! one sample of every run (consistently with the digest it sends, so
//! nothing but a second run can tell) is caught. Its checked runs disagree
//! with an honest worker's, a third worker's run settles each dispute, the
//! altering worker is found odd, every run it produced (checked or not) is
//! quarantined and computed again, and in the end every stored run is
//! bit-identical to `granflux simulate` with its seed.

use crate::common;

use std::time::Duration;

use common::{check_md_runs_reproduce, coordinator, run, spawn, submit, wait_for_file, wait_until};

const LONG: Duration = Duration::from_secs(180);

/// Eight short MD jobs, half of them (by their keys) spot-checked.
const SWEEP: &str = "name = \"v\"\ntau = 20.0\nseeds = 8\nrelax = 20.0\nseed = 11\nverify_fraction = 0.5\n\
                     [[scan]]\nengine = \"md\"\nalpha = [0.8]\nn = [200]\n";

#[test]
fn a_worker_that_alters_one_sample_is_caught_and_its_runs_are_recomputed() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let addr = dir.path().join("addr");
    let _c = coordinator(&data, "127.0.0.1:0", &addr);
    let url = wait_for_file(&addr, Duration::from_secs(30));
    let id = submit(dir.path(), &url, SWEEP);
    // The altering worker alone computes every job first.
    let _liar = spawn(&["worker", "--coordinator", &url, "--slots", "1", "--fault-alter-sample"]);
    let first = wait_until(&url, &id, "the altering worker's runs", LONG, |s| s["jobs_done"] == 8);
    let selected = first["checks_pending"].as_u64().unwrap();
    assert!(selected >= 1, "the sweep's keys must pick a job to check at 0.5: {first}");
    // With one live worker the checks wait, and status says why; the
    // sweep's results are served meanwhile.
    let waiting =
        wait_until(&url, &id, "the waiting checks", LONG, |s| s["checks_waiting"] != "" && s["state"] != "running");
    let why = waiting["checks_waiting"].as_str().unwrap();
    assert!(why.contains("verification pending") && why.contains("need a second worker"), "{waiting}");
    assert_eq!(waiting["state"], "done", "{waiting}");
    // Two honest workers: one checks, the other settles each dispute.
    let _honest1 = spawn(&["worker", "--coordinator", &url, "--slots", "1"]);
    let _honest2 = spawn(&["worker", "--coordinator", &url, "--slots", "1"]);
    let end = wait_until(&url, &id, "the checks and the re-runs", LONG, |s| {
        s["state"] == "done" && s["checks_pending"] == 0 && s["check_mismatches"].as_u64().unwrap_or(0) >= 1
    });
    let mismatches = end["check_mismatches"].as_u64().unwrap();
    let quarantined = end["runs_quarantined"].as_u64().unwrap();
    // Every run of the liar is quarantined once: a checked one with the
    // check's run (a mismatch), the others when the liar is found odd (a
    // checked run still waiting for its check then included).
    assert!(mismatches <= selected, "{end}");
    assert_eq!(quarantined, 8 + mismatches, "{end}");
    // Each picked job ends confirmed: a disputed one by the third run that
    // settles it, one re-run after the liar was found odd by its check.
    assert_eq!(end["checks_confirmed"], selected, "{end}");
    assert!(end["recent_errors"].to_string().contains("found"), "{end}");
    // Every stored run is the honest one, bit for bit.
    let (attempts, _) = check_md_runs_reproduce(dir.path(), &data, &url, &id, "20", "200");
    assert_eq!(attempts.len(), 8);
    // The quarantined files are kept, never overwritten, and served to
    // nobody: the runs table names only the re-computed files.
    let files: Vec<_> = std::fs::read_dir(data.join(format!("runs/sweep-{id}"))).unwrap().flatten().collect();
    assert!(files.len() >= 16, "8 quarantined files and 8 new ones: {}", files.len());
    // A resubmission reuses the honest runs only: nothing recomputed, and
    // it reproduces too.
    let again = submit(dir.path(), &url, SWEEP);
    let done = wait_until(&url, &again, "the resubmission", LONG, |s| s["state"] != "running");
    assert_eq!(done["state"], "done", "{done}");
    let (attempts, _) = check_md_runs_reproduce(dir.path(), &data, &url, &again, "20", "200");
    assert!(attempts.iter().all(|a| *a == 0), "reused, not recomputed: {attempts:?}");
    // The status printout shows the checks.
    let out = run(&["status", &id, "--coordinator", &url]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains(&format!("{mismatches} mismatches, {quarantined} runs quarantined")), "{text}");
}
