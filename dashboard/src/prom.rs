//! `/metrics`: the Prometheus text format. Counters and histograms only
//! the coordinator sees (leases, completions, failures, ingestion, call
//! latencies) come from the process's `metrics` recorder, whose handle the
//! binary passes in; the gauges below are computed at scrape time from the
//! status calls and the data directory's file sizes.

use std::fmt::Write;
use std::path::Path;

use granflux_proto::v1 as pb;

use crate::escape::label;
use crate::pages::{EtaShown, SweepSummary};

fn gauge(out: &mut String, name: &str, help: &str) {
    let _ = write!(out, "# HELP {name} {help}\n# TYPE {name} gauge\n");
}

/// The gauges' text (the recorder's part is appended by the caller).
pub fn gauges(sweeps: &[SweepSummary], cluster: &pb::ClusterStatus, disk: Option<Disk>) -> String {
    let mut out = String::new();
    gauge(&mut out, "granflux_jobs", "Jobs by state, over all sweeps.");
    let sum = |f: fn(&pb::SweepStatus) -> u64| sweeps.iter().map(|s| f(&s.status)).sum::<u64>();
    for (state, n) in [
        ("queued", sum(|s| s.jobs_queued)),
        ("running", sum(|s| s.jobs_running)),
        ("done", sum(|s| s.jobs_done)),
        ("failed", sum(|s| s.jobs_failed)),
        ("cancelled", sum(|s| s.jobs_cancelled)),
    ] {
        let _ = writeln!(out, "granflux_jobs{{state=\"{state}\"}} {n}");
    }
    gauge(&mut out, "granflux_sweeps", "Sweeps by state.");
    for state in [pb::SweepState::Running, pb::SweepState::Done, pb::SweepState::Failed, pb::SweepState::Cancelled] {
        let n = sweeps.iter().filter(|s| s.status.state() == state).count();
        let _ = writeln!(out, "granflux_sweeps{{state=\"{state}\"}} {n}");
    }
    gauge(&mut out, "granflux_workers_live", "Workers that called in within the lease timeout.");
    let _ = writeln!(out, "granflux_workers_live {}", cluster.workers_live);
    gauge(&mut out, "granflux_slots_live", "Job slots of the live workers.");
    let _ = writeln!(out, "granflux_slots_live {}", cluster.slots_live);
    gauge(&mut out, "granflux_slots_free", "Live slots holding no lease.");
    let _ = writeln!(out, "granflux_slots_free {}", cluster.slots_free);
    let labels = |s: &pb::SweepStatus| format!("sweep_id=\"{}\",name=\"{}\"", s.sweep_id, label(&s.name));
    gauge(&mut out, "granflux_sweep_progress", "Finished jobs (done, failed, cancelled) over all jobs, per sweep.");
    for s in sweeps.iter().map(|s| &s.status) {
        let finished = s.jobs_done + s.jobs_failed + s.jobs_cancelled;
        let frac = if s.jobs_total == 0 { 0.0 } else { finished as f64 / s.jobs_total as f64 };
        let _ = writeln!(out, "granflux_sweep_progress{{{}}} {frac}", labels(s));
    }
    gauge(&mut out, "granflux_sweep_samples_received", "Samples stored, per sweep.");
    for s in sweeps.iter().map(|s| &s.status) {
        let _ = writeln!(out, "granflux_sweep_samples_received{{{}}} {}", labels(s), s.samples_received);
    }
    gauge(&mut out, "granflux_sweep_points_analyzed", "Points analysed, per sweep.");
    for s in sweeps.iter().map(|s| &s.status) {
        let _ = writeln!(out, "granflux_sweep_points_analyzed{{{}}} {}", labels(s), s.points_analyzed);
    }
    for (name, help, f) in [
        (
            "granflux_sweep_checks_pending",
            "Done jobs whose spot check (a second worker's run) is still to run, per sweep.",
            (|s: &pb::SweepStatus| s.checks_pending) as fn(&pb::SweepStatus) -> u64,
        ),
        ("granflux_sweep_check_mismatches", "Spot checks whose digests differed, per sweep.", |s| s.check_mismatches),
        ("granflux_sweep_runs_quarantined", "Runs quarantined (never served or reused), per sweep.", |s| {
            s.runs_quarantined
        }),
    ] {
        gauge(&mut out, name, help);
        for s in sweeps.iter().map(|s| &s.status) {
            let _ = writeln!(out, "{name}{{{}}} {}", labels(s), f(s));
        }
    }
    gauge(
        &mut out,
        "granflux_sweep_eta_seconds",
        "Remaining seconds of a running sweep (the dashboard's estimate), when known.",
    );
    for s in sweeps {
        let v = match s.eta {
            EtaShown::Measured(e) => e.seconds,
            EtaShown::SampleRate(v) => v,
            EtaShown::Ended | EtaShown::Unknown => continue,
        };
        let _ = writeln!(out, "granflux_sweep_eta_seconds{{{}}} {v}", labels(&s.status));
    }
    if let Some(d) = disk {
        gauge(&mut out, "granflux_sqlite_bytes", "Size of the SQLite database with its WAL and shared-memory files.");
        let _ = writeln!(out, "granflux_sqlite_bytes {}", d.sqlite_bytes);
        gauge(&mut out, "granflux_data_bytes", "Size of every file in the data directory.");
        let _ = writeln!(out, "granflux_data_bytes {}", d.data_bytes);
        gauge(&mut out, "granflux_data_files", "Files in the data directory.");
        let _ = writeln!(out, "granflux_data_files {}", d.files);
    }
    out
}

/// The data directory's usage.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Disk {
    /// `granflux.sqlite` and its `-wal` and `-shm` files.
    pub sqlite_bytes: u64,
    /// All files, SQLite included.
    pub data_bytes: u64,
    /// How many files.
    pub files: u64,
}

/// Walks `dir` (file sizes only; symbolic links are not followed).
pub fn disk_usage(dir: &Path) -> Disk {
    let mut d = Disk::default();
    for f in ["granflux.sqlite", "granflux.sqlite-wal", "granflux.sqlite-shm"] {
        d.sqlite_bytes += std::fs::metadata(dir.join(f)).map(|m| m.len()).unwrap_or(0);
    }
    let mut stack = vec![dir.to_path_buf()];
    while let Some(p) = stack.pop() {
        let Ok(entries) = std::fs::read_dir(&p) else { continue };
        for e in entries.flatten() {
            let Ok(t) = e.file_type() else { continue };
            if t.is_dir() {
                stack.push(e.path());
            } else if t.is_file() {
                d.files += 1;
                d.data_bytes += e.metadata().map(|m| m.len()).unwrap_or(0);
            }
        }
    }
    d
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gauges_sum_jobs_and_escape_sweep_names() {
        let s = |id, name: &str, done, total| SweepSummary {
            status: pb::SweepStatus {
                sweep_id: id,
                name: name.into(),
                state: pb::SweepState::Running.into(),
                jobs_done: done,
                jobs_total: total,
                jobs_queued: total - done,
                ..Default::default()
            },
            eta: EtaShown::SampleRate(12.0),
        };
        let text = gauges(&[s(1, "a", 1, 4), s(2, "x\"}\n evil 1", 3, 4)], &pb::ClusterStatus::default(), None);
        assert!(text.contains("granflux_jobs{state=\"done\"} 4\n"), "{text}");
        assert!(text.contains("granflux_jobs{state=\"queued\"} 4\n"));
        assert!(text.contains("granflux_sweep_progress{sweep_id=\"1\",name=\"a\"} 0.25\n"));
        assert!(text.contains("name=\"x\\\"}\\n evil 1\"} 0.75\n"), "{text}");
        // Every sample line is `name{labels} value` or `name value`.
        for line in text.lines().filter(|l| !l.starts_with('#')) {
            assert!(line.starts_with("granflux_") && line.rsplit(' ').next().unwrap().parse::<f64>().is_ok(), "{line}");
        }
    }

    #[test]
    fn disk_usage_counts_every_file() {
        let dir = std::env::temp_dir().join(format!("granflux-dashboard-disk-{}", std::process::id()));
        std::fs::create_dir_all(dir.join("runs/sweep-1")).unwrap();
        std::fs::write(dir.join("granflux.sqlite"), [0u8; 100]).unwrap();
        std::fs::write(dir.join("runs/sweep-1/job-1.parquet"), [0u8; 50]).unwrap();
        let d = disk_usage(&dir);
        std::fs::remove_dir_all(&dir).unwrap();
        assert_eq!(d, Disk { sqlite_bytes: 100, data_bytes: 150, files: 2 });
    }
}
