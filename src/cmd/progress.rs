//! A sweep's status as users see it, shared by `watch`, `status` and
//! `run`: the `--json` object, one line per precision target, following a
//! sweep to its end with a progress bar, and how it ended.

use std::io::IsTerminal;
use std::time::Duration;

use granflux_proto::v1 as pb;
use indicatif::{ProgressBar, ProgressStyle};
use serde_json::{Value, json};
use tokio_stream::StreamExt;

use crate::cmd::client::{Client, printable, pull_bytes, status_err};
use crate::cmd::results::{print_results, table_rows};
// Quiet on a closed pipe (`| head`) instead of a panic (src/out.rs).
use crate::outln as println;

pub(crate) fn status_json(s: &pb::SweepStatus) -> Value {
    json!({
        "sweep_id": s.sweep_id,
        "name": s.name,
        "state": s.state().label(),
        "jobs_total": s.jobs_total,
        "jobs_queued": s.jobs_queued,
        "jobs_running": s.jobs_running,
        "jobs_done": s.jobs_done,
        "jobs_failed": s.jobs_failed,
        "jobs_cancelled": s.jobs_cancelled,
        "samples_received": s.samples_received,
        // An ended sweep has no rate (the coordinator sends 0) and no ETA.
        "collisions_per_second": if s.state() == pb::SweepState::Running { json!(s.collisions_per_second) } else { Value::Null },
        "eta_seconds": if s.eta_seconds >= 0.0 { json!(s.eta_seconds) } else { Value::Null },
        "points_total": s.points_total,
        "points_analyzed": s.points_analyzed,
        "extrapolations": s.extrapolations,
        "recent_errors": s.recent_errors,
        "checks_pending": s.checks_pending,
        "checks_confirmed": s.checks_confirmed,
        "check_mismatches": s.check_mismatches,
        "runs_quarantined": s.runs_quarantined,
        "checks_waiting": s.checks_waiting,
        "targets": s.targets.iter().map(|t| json!({
            "point_id": t.point_id,
            "label": t.label,
            "quantity": t.quantity,
            "value": finite_or_null(t.value),
            "error": finite_or_null(t.error),
            "goal_error": finite_or_null(t.goal_error),
            "runs": t.runs,
            "max_runs": t.max_runs,
            "state": t.state().label(),
        })).collect::<Vec<_>>(),
    })
}

fn finite_or_null(x: f64) -> Value {
    if x.is_finite() { json!(x) } else { Value::Null }
}

/// The spot checks of a sweep in one line (None before any): pending,
/// confirmed, mismatches, quarantined runs, and why pending checks wait.
pub(crate) fn check_line(s: &pb::SweepStatus) -> Option<String> {
    if s.checks_pending + s.checks_confirmed + s.check_mismatches + s.runs_quarantined == 0 {
        return None;
    }
    let mut line = format!(
        "  spot checks: {} pending, {} confirmed, {} mismatches, {} runs quarantined",
        s.checks_pending, s.checks_confirmed, s.check_mismatches, s.runs_quarantined
    );
    if !s.checks_waiting.is_empty() {
        line.push_str(&format!("; {}", printable(&s.checks_waiting)));
    }
    Some(line)
}

/// One line per precision target: value, error against the goal, runs.
pub(crate) fn target_lines(s: &pb::SweepStatus) -> Vec<String> {
    s.targets
        .iter()
        .map(|t| {
            let est = if t.value.is_finite() {
                format!("{} = {:.5} +- {:.5} (goal {:.5})", t.quantity, t.value, t.error, t.goal_error)
            } else {
                format!("{} = (no estimate yet)", t.quantity)
            };
            format!("  target {}: {est}, runs {}/{} max, {}", t.label, t.runs, t.max_runs, t.state())
        })
        .collect()
}

/// What [`follow`] does when the coordinator goes away before the sweep ends.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum OnLoss {
    /// Reconnect with backoff (as workers do), saying on stderr that the
    /// coordinator was lost and when it is back: `watch`, across a restart.
    Reconnect,
    /// Return the error: `run`, whose coordinator lives in the process.
    Fail,
}

/// The longest wait between two reconnection attempts (the workers' too).
const MAX_BACKOFF: Duration = Duration::from_secs(5);

/// A status that says the connection failed, not the call.
fn connection_lost(s: &tonic::Status) -> bool {
    matches!(s.code(), tonic::Code::Unavailable | tonic::Code::Unknown | tonic::Code::Cancelled)
}

/// Follows a sweep to its end, printing progress; returns the last status.
pub(crate) async fn follow(
    client: &mut Client,
    id: u64,
    json_lines: bool,
    on_loss: OnLoss,
) -> anyhow::Result<pb::SweepStatus> {
    let bar = if !json_lines && std::io::stderr().is_terminal() {
        let b = ProgressBar::new(0);
        b.set_style(
            ProgressStyle::with_template("{spinner} {elapsed_precise} [{bar:30}] {pos}/{len} jobs {msg}")
                .expect("valid template")
                .progress_chars("=> "),
        );
        b
    } else {
        ProgressBar::hidden()
    };
    let mut last: Option<pb::SweepStatus> = None;
    let mut last_line = std::time::Instant::now() - Duration::from_secs(60);
    // Since when the coordinator is lost, and the next wait before trying again.
    let mut lost: Option<std::time::Instant> = None;
    let mut backoff = Duration::from_millis(100);
    loop {
        let why = match client.watch_sweep(pb::WatchSweepRequest { sweep_id: id }).await {
            Ok(reply) => {
                let mut stream = reply.into_inner();
                loop {
                    match stream.next().await {
                        Some(Ok(s)) => {
                            if let Some(since) = lost.take() {
                                bar.suspend(|| {
                                    eprintln!(
                                        "coordinator back after {:.0} s; following sweep {id} again",
                                        since.elapsed().as_secs_f64()
                                    )
                                });
                                backoff = Duration::from_millis(100);
                            }
                            show(&bar, &s, json_lines, &mut last_line);
                            last = Some(s);
                        }
                        Some(Err(e)) => break e,
                        // The coordinator closes the watch once the sweep has ended.
                        None if last.as_ref().is_none_or(|s| s.state() != pb::SweepState::Running) => {
                            bar.finish_and_clear();
                            return last
                                .ok_or_else(|| anyhow::anyhow!("the coordinator closed the watch without a status"));
                        }
                        None => break tonic::Status::unavailable("the coordinator closed the watch"),
                    }
                }
            }
            Err(e) => e,
        };
        // Reconnect only to a coordinator seen once: a first call that
        // fails is the caller's error to report.
        if on_loss == OnLoss::Fail || last.is_none() || !connection_lost(&why) {
            bar.finish_and_clear();
            return Err(status_err(why));
        }
        if lost.is_none() {
            lost = Some(std::time::Instant::now());
            bar.suspend(|| {
                eprintln!(
                    "lost the coordinator ({}); reconnecting with backoff, as workers do (Ctrl-C stops watching)",
                    why.message()
                )
            });
        }
        tokio::time::sleep(backoff).await;
        backoff = (backoff * 2).min(MAX_BACKOFF);
    }
}

/// One status: a JSON line, or the bar and (without a terminal) a line
/// every 5 s and at the end.
fn show(bar: &ProgressBar, s: &pb::SweepStatus, json_lines: bool, last_line: &mut std::time::Instant) {
    if json_lines {
        println!("{}", status_json(s));
        return;
    }
    bar.set_length(s.jobs_total);
    bar.set_position(s.jobs_done + s.jobs_failed + s.jobs_cancelled);
    let eta = if s.eta_seconds >= 0.0 { format!("{:.0}s", s.eta_seconds) } else { "?".into() };
    let targets = if s.targets.is_empty() {
        String::new()
    } else {
        let met = s.targets.iter().filter(|t| t.state() == pb::TargetState::Met).count();
        let worst = s
            .targets
            .iter()
            .filter(|t| t.state() == pb::TargetState::Running && t.goal_error > 0.0)
            .map(|t| t.error / t.goal_error)
            .fold(f64::NAN, f64::max);
        format!(", targets {met}/{} met (worst error/goal {worst:.2})", s.targets.len())
    };
    bar.set_message(format!(
        "{} running, {} failed, {:.2e} coll/s, ETA {eta}, points {}/{}{targets}",
        s.jobs_running, s.jobs_failed, s.collisions_per_second, s.points_analyzed, s.points_total
    ));
    if bar.is_hidden() && (last_line.elapsed() > Duration::from_secs(5) || s.state() != pb::SweepState::Running) {
        eprintln!(
            "sweep {} {}: {}/{} jobs done, {} running, {} failed, points analysed {}/{}",
            s.sweep_id,
            s.state(),
            s.jobs_done,
            s.jobs_total,
            s.jobs_running,
            s.jobs_failed,
            s.points_analyzed,
            s.points_total
        );
        for line in target_lines(s) {
            eprintln!("{line}");
        }
        if let Some(line) = check_line(s) {
            eprintln!("{line}");
        }
        *last_line = std::time::Instant::now();
    }
}

pub(crate) fn finished_ok(s: &pb::SweepStatus) -> anyhow::Result<()> {
    match s.state() {
        pb::SweepState::Done => Ok(()),
        other => {
            let errors = printable(&s.recent_errors.join("; "));
            Err(anyhow::anyhow!(
                "sweep {} ended {other} ({} jobs failed){}",
                s.sweep_id,
                s.jobs_failed,
                if errors.is_empty() { String::new() } else { format!(": {errors}") }
            ))
        }
    }
}

/// The results table of a finished sweep, pulled from the coordinator.
pub(crate) async fn print_pulled_results(client: &mut Client, id: u64) -> anyhow::Result<()> {
    let points = table_rows(pull_bytes(client, id, "points").await?)?;
    let extrapolations = table_rows(pull_bytes(client, id, "extrapolations").await?)?;
    print_results(&points, &extrapolations);
    Ok(())
}
