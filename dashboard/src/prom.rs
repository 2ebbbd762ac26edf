//! `/metrics`: the Prometheus text format. Counters and histograms only
//! the coordinator sees (leases, completions, failures, ingestion, call
//! latencies) come from the process's `metrics` recorder, whose handle the
//! binary passes in; the gauges below are computed at scrape time from the
//! status calls, the data directory's file sizes and `/proc/self` (the
//! standard `process_*` metrics).
//!
//! Per-sweep series are written for running sweeps only: a sweep's series
//! end when it ends (Prometheus marks them stale), so a coordinator that
//! has run thousands of sweeps exports the running ones, not a series per
//! sweep ever stored; the ended ones are counted in `granflux_sweeps`.

use std::fmt::Write;
use std::path::Path;

use granflux_proto::v1 as pb;

use crate::escape::label;
use crate::pages::{EtaShown, SweepSummary};

fn gauge(out: &mut String, name: &str, help: &str) {
    let _ = write!(out, "# HELP {name} {help}\n# TYPE {name} gauge\n");
}

/// The gauges' text, with the process metrics of this process (the
/// recorder's part is appended by the caller).
pub fn gauges(sweeps: &[SweepSummary], cluster: &pb::ClusterStatus, disk: Option<Disk>) -> String {
    let mut out = granflux_gauges(sweeps, cluster, disk);
    process_metrics(&mut out, &ProcessStats::read());
    out
}

/// The `granflux_*` gauges of the sweeps, the cluster and the data directory.
fn granflux_gauges(sweeps: &[SweepSummary], cluster: &pb::ClusterStatus, disk: Option<Disk>) -> String {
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
    // Running sweeps only (the module's doc says why).
    let sweeps: Vec<&SweepSummary> = sweeps.iter().filter(|s| s.status.state() == pb::SweepState::Running).collect();
    gauge(
        &mut out,
        "granflux_sweep_progress_ratio",
        "Finished jobs (done, failed, cancelled) over all jobs, per running sweep.",
    );
    for s in sweeps.iter().map(|s| &s.status) {
        let finished = s.jobs_done + s.jobs_failed + s.jobs_cancelled;
        let frac = if s.jobs_total == 0 { 0.0 } else { finished as f64 / s.jobs_total as f64 };
        let _ = writeln!(out, "granflux_sweep_progress_ratio{{{}}} {frac}", labels(s));
    }
    gauge(&mut out, "granflux_sweep_samples_received", "Samples stored, per running sweep.");
    for s in sweeps.iter().map(|s| &s.status) {
        let _ = writeln!(out, "granflux_sweep_samples_received{{{}}} {}", labels(s), s.samples_received);
    }
    gauge(&mut out, "granflux_sweep_points_analyzed", "Points analysed, per running sweep.");
    for s in sweeps.iter().map(|s| &s.status) {
        let _ = writeln!(out, "granflux_sweep_points_analyzed{{{}}} {}", labels(s), s.points_analyzed);
    }
    for (name, help, f) in [
        (
            "granflux_sweep_checks_pending",
            "Done jobs whose spot check (a second worker's run) is still to run, per running sweep.",
            (|s: &pb::SweepStatus| s.checks_pending) as fn(&pb::SweepStatus) -> u64,
        ),
        ("granflux_sweep_check_mismatches", "Spot checks whose digests differed, per running sweep.", |s| {
            s.check_mismatches
        }),
        ("granflux_sweep_runs_quarantined", "Runs quarantined (never served or reused), per running sweep.", |s| {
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
    for s in &sweeps {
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

/// The standard process metrics of the Prometheus client libraries,
/// read from `/proc/self` (Linux; elsewhere each is missing and left out).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ProcessStats {
    /// `VmRSS`.
    pub resident_bytes: Option<u64>,
    /// `VmSize`.
    pub virtual_bytes: Option<u64>,
    /// User and system CPU time.
    pub cpu_seconds: Option<f64>,
    /// Start of the process, in seconds since the Unix epoch.
    pub start_time_seconds: Option<f64>,
    /// Open file descriptors.
    pub open_fds: Option<u64>,
    /// The soft limit on open file descriptors.
    pub max_fds: Option<u64>,
}

/// Clock ticks per second of `/proc/[pid]/stat`'s times (the kernel's
/// `USER_HZ`, 100 on every architecture Linux runs on; reading
/// `sysconf(_SC_CLK_TCK)` would need `unsafe`).
const USER_HZ: f64 = 100.0;

impl ProcessStats {
    /// This process's, now.
    pub fn read() -> Self {
        let file = |f: &str| std::fs::read_to_string(Path::new("/proc/self").join(f)).ok();
        let status = file("status").unwrap_or_default();
        let kib = |key: &str| status_kib(&status, key).map(|k| k * 1024);
        let stat = file("stat").and_then(|s| stat_times(&s));
        let boot = std::fs::read_to_string("/proc/stat").ok().and_then(|s| boot_time(&s));
        ProcessStats {
            resident_bytes: kib("VmRSS:"),
            virtual_bytes: kib("VmSize:"),
            cpu_seconds: stat.map(|t| t.cpu_ticks as f64 / USER_HZ),
            start_time_seconds: stat.zip(boot).map(|(t, b)| b as f64 + t.start_ticks as f64 / USER_HZ),
            open_fds: std::fs::read_dir("/proc/self/fd").ok().map(|d| d.count() as u64),
            max_fds: file("limits").and_then(|s| max_open_files(&s)),
        }
    }
}

/// A `Key:   123 kB` line of `/proc/self/status`, in KiB.
fn status_kib(status: &str, key: &str) -> Option<u64> {
    status.lines().find_map(|l| l.strip_prefix(key))?.split_whitespace().next()?.parse().ok()
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct StatTimes {
    /// utime + stime.
    cpu_ticks: u64,
    /// starttime, after boot.
    start_ticks: u64,
}

/// Fields 14, 15 and 22 of `/proc/self/stat` (counted after the command
/// name, which is in parentheses and may hold spaces).
fn stat_times(stat: &str) -> Option<StatTimes> {
    let rest = &stat[stat.rfind(')')? + 1..];
    // `rest` starts at field 3 (the state).
    let field = |n: usize| rest.split_whitespace().nth(n - 3)?.parse::<u64>().ok();
    Some(StatTimes { cpu_ticks: field(14)? + field(15)?, start_ticks: field(22)? })
}

/// `btime` of `/proc/stat`: the boot time in seconds since the epoch.
fn boot_time(stat: &str) -> Option<u64> {
    stat.lines().find_map(|l| l.strip_prefix("btime "))?.trim().parse().ok()
}

/// The soft limit of `Max open files` in `/proc/self/limits`.
fn max_open_files(limits: &str) -> Option<u64> {
    limits.lines().find_map(|l| l.strip_prefix("Max open files"))?.split_whitespace().next()?.parse().ok()
}

/// The process metrics' text, each family with its HELP and TYPE.
fn process_metrics(out: &mut String, p: &ProcessStats) {
    let mut one = |name: &str, kind: &str, help: &str, value: Option<f64>| {
        if let Some(v) = value {
            let _ = write!(out, "# HELP {name} {help}\n# TYPE {name} {kind}\n{name} {v}\n");
        }
    };
    let f = |x: Option<u64>| x.map(|x| x as f64);
    one("process_resident_memory_bytes", "gauge", "Resident memory size in bytes.", f(p.resident_bytes));
    one("process_virtual_memory_bytes", "gauge", "Virtual memory size in bytes.", f(p.virtual_bytes));
    one("process_cpu_seconds_total", "counter", "Total user and system CPU time spent in seconds.", p.cpu_seconds);
    one(
        "process_start_time_seconds",
        "gauge",
        "Start time of the process since unix epoch in seconds.",
        p.start_time_seconds,
    );
    one("process_open_fds", "gauge", "Number of open file descriptors.", f(p.open_fds));
    one("process_max_fds", "gauge", "Maximum number of open file descriptors.", f(p.max_fds));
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
        let text =
            granflux_gauges(&[s(1, "a", 1, 4), s(2, "x\"}\n evil 1", 3, 4)], &pb::ClusterStatus::default(), None);
        assert!(text.contains("granflux_jobs{state=\"done\"} 4\n"), "{text}");
        assert!(text.contains("granflux_jobs{state=\"queued\"} 4\n"));
        assert!(text.contains("granflux_sweep_progress_ratio{sweep_id=\"1\",name=\"a\"} 0.25\n"));
        assert!(text.contains("name=\"x\\\"}\\n evil 1\"} 0.75\n"), "{text}");
        // Every sample line is `name{labels} value` or `name value`.
        for line in text.lines().filter(|l| !l.starts_with('#')) {
            assert!(line.starts_with("granflux_") && line.rsplit(' ').next().unwrap().parse::<f64>().is_ok(), "{line}");
        }
    }

    #[test]
    fn per_sweep_series_are_written_for_running_sweeps_only() {
        let s = |id, state: pb::SweepState| SweepSummary {
            status: pb::SweepStatus { sweep_id: id, state: state.into(), jobs_total: 2, ..Default::default() },
            eta: EtaShown::Unknown,
        };
        let text = granflux_gauges(
            &[s(1, pb::SweepState::Done), s(2, pb::SweepState::Running), s(3, pb::SweepState::Cancelled)],
            &pb::ClusterStatus::default(),
            None,
        );
        let per_sweep: Vec<&str> = text.lines().filter(|l| l.contains("sweep_id=")).collect();
        assert!(!per_sweep.is_empty() && per_sweep.iter().all(|l| l.contains("sweep_id=\"2\"")), "{text}");
        assert!(text.contains("granflux_sweeps{state=\"done\"} 1\n"), "{text}");
    }

    #[test]
    fn every_family_has_help_and_type_before_its_samples() {
        let text = gauges(&[], &pb::ClusterStatus::default(), Some(Disk::default()));
        let mut described = std::collections::BTreeSet::new();
        for line in text.lines() {
            if let Some(rest) = line.strip_prefix("# HELP ") {
                let name = rest.split(' ').next().unwrap();
                assert!(rest.len() > name.len() + 1, "empty HELP: {line}");
                described.insert(name.to_string());
            } else if !line.starts_with('#') {
                let name = line.split(['{', ' ']).next().unwrap();
                assert!(described.contains(name), "{name} has no HELP line before it:\n{text}");
            }
        }
        assert!(described.contains("process_resident_memory_bytes"), "{text}");
    }

    #[test]
    fn process_stats_are_parsed_from_proc_text() {
        let stat = "4242 (coord (x) 1) S 1 4242 4242 0 -1 4194560 100 0 0 0 250 50 0 0 20 0 9 0 123456 1000 300 18446744073709551615";
        assert_eq!(stat_times(stat), Some(StatTimes { cpu_ticks: 300, start_ticks: 123456 }));
        assert_eq!(boot_time("cpu  1 2 3\nbtime 1766600000\nprocesses 9\n"), Some(1_766_600_000));
        assert_eq!(status_kib("Name:\tgranflux\nVmSize:\t  20480 kB\nVmRSS:\t   5120 kB\n", "VmRSS:"), Some(5120));
        let limits = "Limit                     Soft Limit           Hard Limit           Units\n\
                      Max open files            1024                 524288               files\n";
        assert_eq!(max_open_files(limits), Some(1024));
        // This process, on Linux: plausible values.
        if cfg!(target_os = "linux") {
            let p = ProcessStats::read();
            assert!(p.resident_bytes.is_some_and(|b| b > 1 << 20), "{p:?}");
            assert!(p.open_fds.is_some_and(|n| n >= 3) && p.max_fds.is_some_and(|n| n >= 64), "{p:?}");
            let now = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap().as_secs_f64();
            assert!(p.start_time_seconds.is_some_and(|t| t <= now + 1.0 && t > now - 86_400.0), "{p:?}");
            assert!(p.cpu_seconds.is_some_and(|c| c >= 0.0), "{p:?}");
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
