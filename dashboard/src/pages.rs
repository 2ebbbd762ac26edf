//! The HTML pages, as pure functions of what the coordinator said. Every
//! string from outside goes through [`html`]; the only script is
//! `/assets/dashboard.js` (no inline script or style, so the
//! Content-Security-Policy can forbid both).

use std::fmt::Write;

use granflux_proto::v1 as pb;

use crate::escape::html;
use crate::eta::{Eta, human};
use crate::plots;
use crate::svg::render;
use crate::table::Table;

/// The remaining time as shown.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum EtaShown {
    /// The sweep has ended.
    Ended,
    /// From the finished jobs' measured CPU ([`crate::eta`]), smoothed.
    Measured(Eta),
    /// No finished job to measure yet: the coordinator's sample-rate guess.
    SampleRate(f64),
    /// No estimate (no worker, or nothing received yet).
    Unknown,
}

impl EtaShown {
    /// One line of text.
    pub fn text(&self) -> String {
        match self {
            EtaShown::Ended => "ended".into(),
            EtaShown::Measured(e) if e.sigma.is_finite() => {
                format!("{} ± {} (CPU of {} finished jobs)", human(e.seconds), human(e.sigma), e.measured_jobs)
            }
            EtaShown::Measured(e) => {
                format!("{} (CPU of {} finished job; error unknown)", human(e.seconds), e.measured_jobs)
            }
            EtaShown::SampleRate(s) => format!("about {} (sample rate; no finished job yet)", human(*s)),
            EtaShown::Unknown => "unknown (nothing measured yet)".into(),
        }
    }
}

/// One sweep with its remaining time.
#[derive(Debug, Clone)]
pub struct SweepSummary {
    /// What `GetSweep` said.
    pub status: pb::SweepStatus,
    /// The estimate shown.
    pub eta: EtaShown,
}

/// A whole page around a live fragment: `poll` is the JSON the script
/// watches, `live` the fragment it reloads into `<main>` when that changes.
pub fn page(title: &str, poll: &str, live: &str, main: &str) -> String {
    format!(
        r#"<!doctype html>
<html lang="en"><head><meta charset="utf-8"><meta name="viewport" content="width=device-width, initial-scale=1">
<title>{title} · granflux</title><link rel="stylesheet" href="/assets/dashboard.css"><link rel="icon" href="/assets/favicon.svg">
<script src="/assets/dashboard.js" defer></script></head>
<body data-poll="{poll}" data-live="{live}" data-polls="0">
<header><a href="/">granflux</a> <span class="muted">dashboard (read-only)</span> <a class="right" href="/api">JSON API</a></header>
<main id="live">{main}</main>
</body></html>
"#,
        title = html(title),
        poll = html(poll),
        live = html(live),
    )
}

/// The login page (a token form; the token goes in the POST body, never
/// in a URL).
pub fn login(message: Option<&str>) -> String {
    let note = message.map(|m| format!(r#"<p class="error">{}</p>"#, html(m))).unwrap_or_default();
    format!(
        r#"<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>log in · granflux</title><link rel="stylesheet" href="/assets/dashboard.css"></head>
<body><header><a href="/">granflux</a> <span class="muted">dashboard (read-only)</span></header>
<main><h1>Log in</h1>{note}<p>This coordinator requires its token (the contents of <code>--token-file</code>).</p>
<form method="post" action="/login"><label>token <input type="password" name="token" autocomplete="current-password" required></label> <button type="submit">log in</button></form></main>
</body></html>
"#
    )
}

fn progress(s: &pb::SweepStatus) -> String {
    let finished = s.jobs_done + s.jobs_failed + s.jobs_cancelled;
    format!(
        r#"<progress class="jobs" data-jobs-done="{}" data-samples="{}" value="{finished}" max="{}"></progress> <span class="count">{finished}/{} jobs</span>"#,
        s.jobs_done,
        s.samples_received,
        s.jobs_total.max(1),
        s.jobs_total
    )
}

fn state(s: &str) -> String {
    format!(r#"<span class="state state-{0}">{0}</span>"#, html(s))
}

fn failures(out: &mut String, s: &pb::SweepStatus, heading: bool) {
    if s.recent_errors.is_empty() {
        return;
    }
    if heading {
        let _ = write!(out, r#"<h3>Failures of sweep {} ({})</h3>"#, s.sweep_id, html(&s.name));
    }
    out.push_str(r#"<ul class="failures">"#);
    for e in &s.recent_errors {
        let _ = write!(out, "<li><code>{}</code></li>", html(e));
    }
    out.push_str("</ul>");
}

/// The sweep's spot checks: pending, confirmed, mismatches and quarantined
/// runs, flagged when a check disagreed; why pending checks wait.
fn spot_checks(out: &mut String, s: &pb::SweepStatus) {
    let alarm = if s.check_mismatches > 0 || s.runs_quarantined > 0 { " alarm" } else { "" };
    let _ = write!(
        out,
        r#"<section class="cards checks{alarm}"><div class="card"><div class="big" data-field="checks_pending">{}</div>spot checks pending</div><div class="card"><div class="big" data-field="checks_confirmed">{}</div>confirmed</div><div class="card"><div class="big" data-field="check_mismatches">{}</div>mismatches</div><div class="card"><div class="big" data-field="runs_quarantined">{}</div>runs quarantined</div></section>"#,
        s.checks_pending, s.checks_confirmed, s.check_mismatches, s.runs_quarantined
    );
    if !s.checks_waiting.is_empty() {
        let _ = write!(out, r#"<p class="muted checks-waiting">{}</p>"#, html(&s.checks_waiting));
    }
}

fn cluster(out: &mut String, c: &pb::ClusterStatus) {
    let _ = write!(
        out,
        r#"<section class="cards"><div class="card"><div class="big" data-field="workers_live">{}</div>workers live</div><div class="card"><div class="big">{}</div>slots ({} free)</div><div class="card"><div class="big">{}</div>jobs running</div><div class="card"><div class="big">{}</div>jobs queued</div></section>"#,
        c.workers_live, c.slots_live, c.slots_free, c.jobs_running, c.jobs_queued
    );
    if c.workers.is_empty() {
        return;
    }
    out.push_str(r#"<table class="workers"><thead><tr><th>worker</th><th>host</th><th>slots</th><th>running</th><th>last call</th></tr></thead><tbody>"#);
    for w in &c.workers {
        let host = if w.hostname.is_empty() { "?".to_string() } else { html(&w.hostname) };
        let _ = write!(
            out,
            r#"<tr class="worker"><td>{}</td><td>{host}</td><td>{}</td><td>{}</td><td>{:.1} s ago</td></tr>"#,
            w.worker_id,
            w.slots,
            w.running,
            w.last_seen_ms_ago as f64 / 1000.0
        );
    }
    out.push_str("</tbody></table>");
}

/// The index's live part: the cluster, every sweep, their failures.
pub fn index_live(sweeps: &[SweepSummary], c: &pb::ClusterStatus) -> String {
    let mut out = String::from("<h1>Sweeps</h1>");
    cluster(&mut out, c);
    if sweeps.is_empty() {
        out.push_str(r#"<p class="muted">No sweep yet: <code>granflux submit SWEEP.toml</code>.</p>"#);
        return out;
    }
    out.push_str(r#"<table class="sweeps"><thead><tr><th>id</th><th>name</th><th>state</th><th>progress</th><th>queued</th><th>running</th><th>done</th><th>failed</th><th>cancelled</th><th>points analysed</th><th>remaining</th></tr></thead><tbody>"#);
    for s in sweeps {
        let st = &s.status;
        let _ = write!(
            out,
            r#"<tr class="sweep" data-sweep="{id}"><td>{id}</td><td><a href="/sweeps/{id}">{name}</a></td><td>{state}</td><td>{progress}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}/{}</td><td class="eta">{eta}</td></tr>"#,
            st.jobs_queued,
            st.jobs_running,
            st.jobs_done,
            st.jobs_failed,
            st.jobs_cancelled,
            st.points_analyzed,
            st.points_total,
            id = st.sweep_id,
            name = html(&st.name),
            state = state(st.state().label()),
            progress = progress(st),
            eta = html(&s.eta.text()),
        );
    }
    out.push_str("</tbody></table>");
    if sweeps.iter().any(|s| !s.status.recent_errors.is_empty()) {
        out.push_str("<h2>Failures</h2>");
        for s in sweeps {
            failures(&mut out, &s.status, true);
        }
    }
    out
}

fn pm(t: &Table, r: usize, col: &str) -> String {
    match (t.num(r, col), t.num(r, &format!("{col}_err"))) {
        (Some(v), Some(e)) => format!("{v:.4} ± {e:.4}"),
        (Some(v), None) => format!("{v:.4}"),
        _ => "–".into(),
    }
}

fn plain(t: &Table, r: usize, col: &str) -> String {
    match t.get(r, col) {
        crate::table::Cell::Num(x) if x.is_finite() => format!("{x}"),
        crate::table::Cell::Text(s) => html(s),
        _ => "–".into(),
    }
}

/// What the sweep page shows.
#[derive(Debug)]
pub struct SweepPage<'a> {
    /// The sweep and its remaining time.
    pub summary: &'a SweepSummary,
    /// The cluster.
    pub cluster: &'a pb::ClusterStatus,
    /// The `points`, `extrapolations` and `correlations` tables.
    pub points: &'a Table,
    /// See `points`.
    pub extrapolations: &'a Table,
    /// See `points`.
    pub correlations: &'a Table,
    /// The `shells` table (one row per point and shell).
    pub shells: &'a Table,
    /// The point whose C_perp is drawn.
    pub selected: Option<u64>,
    /// c_inf and its error as the sweep ran ([`crate::history`]).
    pub convergence: &'a [crate::history::Observation],
    /// The goals of the sweep's c_inf targets, with their labels.
    pub goals: &'a [(String, f64)],
}

/// The sweep page's live part: summary, targets, points, plots, failures.
pub fn sweep_live(p: &SweepPage<'_>) -> String {
    let s = &p.summary.status;
    let mut out = String::new();
    let _ = write!(
        out,
        r#"<h1>Sweep {id}: <span class="name">{name}</span> {state}</h1><section class="summary" data-sweep="{id}"><p>{progress}</p><p>{} done, {} running, {} queued, {} failed, {} cancelled; {} samples received{rate}; points analysed {}/{}, {} extrapolations</p><p>remaining: <span class="eta">{eta}</span></p></section>"#,
        s.jobs_done,
        s.jobs_running,
        s.jobs_queued,
        s.jobs_failed,
        s.jobs_cancelled,
        s.samples_received,
        s.points_analyzed,
        s.points_total,
        s.extrapolations,
        id = s.sweep_id,
        name = html(&s.name),
        state = state(s.state().label()),
        progress = progress(s),
        eta = html(&p.summary.eta.text()),
        // An ended sweep has no rate (the coordinator reports 0).
        rate = if s.collisions_per_second > 0.0 {
            format!(", {:.3e} collisions/s", s.collisions_per_second)
        } else {
            String::new()
        },
    );
    cluster(&mut out, p.cluster);
    spot_checks(&mut out, s);
    if !s.targets.is_empty() {
        out.push_str(r#"<h2>Precision targets</h2><table class="targets"><thead><tr><th>target</th><th>quantity</th><th>value</th><th>error / goal</th><th>runs</th><th>state</th></tr></thead><tbody>"#);
        for t in &s.targets {
            let num = |x: f64| if x.is_finite() { format!("{x:.5}") } else { "–".into() };
            let _ = write!(
                out,
                "<tr><td>{}</td><td>{}</td><td>{}</td><td>{} / {}</td><td>{}/{} max</td><td>{}</td></tr>",
                html(&t.label),
                html(&t.quantity),
                num(t.value),
                num(t.error),
                num(t.goal_error),
                t.runs,
                t.max_runs,
                state(t.state().label())
            );
        }
        out.push_str("</tbody></table>");
    }
    out.push_str("<h2>Points</h2>");
    let mut routes: Vec<&str> = (0..p.points.len()).filter_map(|r| p.points.text(r, "estimator")).collect();
    routes.sort_unstable();
    routes.dedup();
    if !routes.is_empty() {
        let _ = write!(
            out,
            r#"<p class="muted route">ν̃, c and the plots: the {} route (the tables' plain columns); c (paper): the fitted C(0), eq. 2.11.</p>"#,
            crate::escape::html(&routes.join(", "))
        );
    }
    out.push_str(r#"<table class="points"><thead><tr><th>point</th><th>engine</th><th>α</th><th>N</th><th>f</th><th>cells</th><th>runs</th><th>ν̃</th><th>c</th><th>c (paper)</th><th>T<sub>g</sub> / T<sub>0</sub></th><th>target</th></tr></thead><tbody>"#);
    for r in 0..p.points.len() {
        let id = p.points.num(r, "point_id").map(|x| x as u64);
        let target = id
            .and_then(|id| s.targets.iter().find(|t| t.point_id == id))
            .map_or("–".to_string(), |t| format!("{} {}", html(&t.quantity), state(t.state().label())));
        let selected = if id.is_some() && id == p.selected { r#" class="selected""# } else { "" };
        let link = id.map_or("–".into(), |i| format!(r#"<a href="/sweeps/{}?point={i}">{i}</a>"#, s.sweep_id));
        let _ = write!(
            out,
            "<tr{selected}><td>{link}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{target}</td></tr>",
            plain(p.points, r, "engine"),
            plain(p.points, r, "alpha"),
            plain(p.points, r, "n"),
            plain(p.points, r, "f"),
            plain(p.points, r, "cells"),
            plain(p.points, r, "n_runs"),
            pm(p.points, r, "nu_tilde"),
            pm(p.points, r, "c"),
            pm(p.points, r, "c_paper"),
            pm(p.points, r, "temperature_mean"),
        );
    }
    out.push_str("</tbody></table>");
    if p.points.is_empty() {
        out.push_str(r#"<p class="muted">No point analysed yet: a point is analysed when its runs are done.</p>"#);
    }
    let group = p
        .selected
        .and_then(|id| (0..p.points.len()).find(|&r| p.points.num(r, "point_id") == Some(id as f64)))
        .and_then(|r| p.points.text(r, "group_key"));
    out.push_str(r#"<h2>Plots</h2><section class="plots">"#);
    out.push_str(&render(&plots::correlation(p.selected, p.points, p.correlations)));
    out.push_str(&render(&plots::one_over_n(group, p.points, p.extrapolations)));
    out.push_str(&render(&plots::c_inf(p.extrapolations)));
    out.push_str(&render(&plots::convergence(p.convergence, p.goals)));
    out.push_str("</section>");
    if plots::has_higher_shells(p.shells) {
        shells_section(&mut out, p.shells);
    }
    if !s.recent_errors.is_empty() {
        out.push_str("<h2>Failures</h2>");
        failures(&mut out, s, false);
    }
    out
}

/// The k-spectrum of a sweep with shells above 1: its two plots, the
/// k -> 0 limits by `analysis::klimit`, and the per-shell rows, each number
/// by the route its analysis chose.
fn shells_section(out: &mut String, shells: &Table) {
    use crate::plots::KQuantity;
    let k2_max = granflux_analysis::kspectrum::DEFAULT_K2_MAX;
    out.push_str(r#"<h2>Every small wavevector</h2><section class="plots">"#);
    out.push_str(&render(&plots::k_spectrum(shells, KQuantity::C, k2_max)));
    out.push_str(&render(&plots::k_spectrum(shells, KQuantity::NuTilde, k2_max)));
    out.push_str("</section>");
    let _ = write!(
        out,
        r#"<p>k → 0 limits (<code>granflux klimit</code>, points with k~² ≤ {k2_max}; value ± total error, statistical and model error, the form leave-one-out chose):</p><ul class="k-limits">"#
    );
    let limit = |r: Result<(granflux_analysis::klimit::KLimit, f64), String>| match r {
        Ok((l, _)) => format!(
            "{:.4} ± {:.4} ({:.4} stat., {:.4} model; {})",
            l.value,
            l.total_err,
            l.stat_err,
            l.model_err,
            l.chosen.name()
        ),
        Err(why) => format!("not fitted: {why}"),
    };
    for s in plots::k_series(shells) {
        let _ = write!(
            out,
            "<li><code>{}</code>: c → {}; ν̃ → {}</li>",
            html(&s.label),
            html(&limit(plots::k_limit_of(shells, &s, KQuantity::C, k2_max))),
            html(&limit(plots::k_limit_of(shells, &s, KQuantity::NuTilde, k2_max)))
        );
    }
    out.push_str("</ul>");
    out.push_str(r#"<table class="shells"><thead><tr><th>point</th><th>engine</th><th>α</th><th>N</th><th>shell</th><th>k̃</th><th>N / shell</th><th>runs</th><th>ν̃</th><th>c</th><th>route</th></tr></thead><tbody>"#);
    let num = |x: Option<f64>, digits: usize| x.map_or("–".to_string(), |x| format!("{x:.digits$}"));
    let value = |r: usize, q: KQuantity| {
        plots::row_value(shells, r, q).map_or("–".into(), |(v, e)| format!("{v:.4} ± {e:.4}"))
    };
    for r in 0..shells.len() {
        let route = plots::row_route(shells, r).map_or("–", |e| e.name());
        let _ = write!(
            out,
            r#"<tr class="shell"><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{route}</td></tr>"#,
            plain(shells, r, "point_id"),
            plain(shells, r, "engine"),
            plain(shells, r, "alpha"),
            plain(shells, r, "n"),
            plain(shells, r, "shell"),
            num(shells.num(r, "k_tilde"), 4),
            num(shells.num(r, "n_equivalent"), 1),
            plain(shells, r, "n_runs"),
            value(r, KQuantity::NuTilde),
            value(r, KQuantity::C),
        );
    }
    out.push_str("</tbody></table>");
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_sweep_page_counts_spot_checks_and_flags_mismatches() {
        let s = pb::SweepStatus {
            checks_pending: 2,
            checks_confirmed: 5,
            check_mismatches: 1,
            runs_quarantined: 3,
            checks_waiting: "verification pending: <needs> a second worker".into(),
            ..Default::default()
        };
        let mut out = String::new();
        spot_checks(&mut out, &s);
        for needle in [
            r#"class="cards checks alarm""#,
            r#"data-field="check_mismatches">1<"#,
            r#"data-field="runs_quarantined">3<"#,
            r#"data-field="checks_pending">2<"#,
            "&lt;needs&gt; a second worker",
        ] {
            assert!(out.contains(needle), "{needle} in {out}");
        }
        let mut quiet = String::new();
        spot_checks(&mut quiet, &pb::SweepStatus { checks_confirmed: 4, ..Default::default() });
        assert!(!quiet.contains("alarm") && !quiet.contains("checks-waiting"), "{quiet}");
    }

    fn hostile() -> pb::SweepStatus {
        pb::SweepStatus {
            sweep_id: 7,
            name: "<img src=x onerror=alert(1)>\u{1b}[2J".into(),
            state: pb::SweepState::Running.into(),
            jobs_total: 4,
            jobs_done: 1,
            recent_errors: vec!["job 3: </code><script>alert(2)</script>".into()],
            targets: vec![pb::TargetProgress {
                label: "<b>t</b>".into(),
                quantity: "c".into(),
                state: pb::TargetState::Running.into(),
                ..Default::default()
            }],
            ..Default::default()
        }
    }

    fn assert_clean(html: &str) {
        for bad in ["<img", "<script>", "<b>", "\u{1b}", "running\"><"] {
            assert!(!html.contains(bad), "{bad:?} reached the page:\n{html}");
        }
    }

    /// The live workers GetCluster lists are rows of the index, their
    /// host names escaped like every outside string.
    #[test]
    fn the_index_lists_live_workers_with_escaped_hosts() {
        let c = pb::ClusterStatus {
            workers_live: 1,
            slots_live: 4,
            workers: vec![pb::LiveWorker {
                worker_id: 7,
                hostname: "<b>node\u{1b}1</b>".into(),
                slots: 4,
                running: 2,
                last_seen_ms_ago: 1500,
            }],
            ..Default::default()
        };
        let out = index_live(&[], &c);
        assert!(out.contains(r#"<tr class="worker"><td>7</td>"#), "{out}");
        assert!(out.contains("1.5 s ago") && out.contains("<td>2</td>"), "{out}");
        assert!(!out.contains("<b>node") && !out.contains('\u{1b}'), "{out}");
        assert!(!index_live(&[], &pb::ClusterStatus::default()).contains("class=\"workers\""));
    }

    #[test]
    fn hostile_names_states_errors_and_labels_are_escaped() {
        let sweeps = [SweepSummary { status: hostile(), eta: EtaShown::Unknown }];
        let index = index_live(&sweeps, &pb::ClusterStatus::default());
        assert_clean(&index);
        assert!(index.contains("&lt;img src=x onerror=alert(1)&gt;\\u{1b}[2J"), "{index}");
        let empty = Table::default();
        let page = sweep_live(&SweepPage {
            summary: &sweeps[0],
            cluster: &pb::ClusterStatus::default(),
            points: &empty,
            extrapolations: &empty,
            correlations: &empty,
            shells: &empty,
            selected: None,
            convergence: &[],
            goals: &[],
        });
        assert_clean(&page);
        assert!(page.contains("&lt;/code&gt;&lt;script&gt;alert(2)&lt;/script&gt;"));
        let whole = super::page("<t>", "/api/sweeps/7\"", "/x", &page);
        assert!(
            whole.contains("<title>&lt;t&gt; · granflux</title>")
                && whole.contains("data-poll=\"/api/sweeps/7&quot;\"")
        );
        assert_clean(&login(Some("<script>")));
    }

    /// A `shells` table of MD at alpha = 0.8, N = 1000, 2000, 3000 and the
    /// given shells, analysed by the weighted route (whose c_w differs from
    /// the paper's c, so the page must pick the route's).
    fn shells_table(shells: &[f64]) -> Table {
        use crate::table::Cell::{Num, Text};
        let cols = [
            "point_id",
            "group_key",
            "engine",
            "alpha",
            "n",
            "shell",
            "k_tilde",
            "k_tilde_sq",
            "n_equivalent",
            "n_runs",
            "estimator",
            "c",
            "c_err",
            "nu_tilde",
            "nu_tilde_err",
            "c_paper",
            "c_paper_err",
        ];
        let mut rows = Vec::new();
        for (p, n) in [1000.0, 2000.0, 3000.0].into_iter().enumerate() {
            for &s in shells {
                let k2 = 4.0 * std::f64::consts::PI.powi(2) * s / (n * 0.01);
                let wobble = (7.0 * (rows.len() as f64 + 1.0)).sin();
                rows.push(vec![
                    Num(p as f64 + 1.0),
                    Text("engine=md alpha=0.8".into()),
                    Text("md".into()),
                    Num(0.8),
                    Num(n),
                    Num(s),
                    Num(k2.sqrt()),
                    Num(k2),
                    Num(n / s),
                    Num(8.0),
                    Text("weighted".into()),
                    Num(1.2 + 0.01 * k2 + 0.01 * wobble),
                    Num(0.01),
                    Num(0.21 - 0.001 * k2 + 0.002 * wobble),
                    Num(0.002),
                    Num(1.5),
                    Num(0.05),
                ]);
            }
        }
        Table::from_cells(&cols, rows)
    }

    fn page_with_shells(shells: &Table) -> String {
        let summary =
            SweepSummary { status: pb::SweepStatus { sweep_id: 3, ..Default::default() }, eta: EtaShown::Ended };
        let empty = Table::default();
        sweep_live(&SweepPage {
            summary: &summary,
            cluster: &pb::ClusterStatus::default(),
            points: &empty,
            extrapolations: &empty,
            correlations: &empty,
            shells,
            selected: None,
            convergence: &[],
            goals: &[],
        })
    }

    /// An ended sweep (the coordinator reports a rate of 0) shows no rate;
    /// a running one shows its rate.
    #[test]
    fn an_ended_sweep_shows_no_rate() {
        let shells = shells_table(&[1.0]);
        assert!(!page_with_shells(&shells).contains("collisions/s"));
        let summary = SweepSummary {
            status: pb::SweepStatus { sweep_id: 3, collisions_per_second: 2.5e5, ..Default::default() },
            eta: EtaShown::Ended,
        };
        let empty = Table::default();
        let page = sweep_live(&SweepPage {
            summary: &summary,
            cluster: &pb::ClusterStatus::default(),
            points: &empty,
            extrapolations: &empty,
            correlations: &empty,
            shells: &shells,
            selected: None,
            convergence: &[],
            goals: &[],
        });
        assert!(page.contains("2.500e5 collisions/s"), "{page}");
    }

    /// With shells above 1 the page has both k-spectrum plots (every point
    /// of the route drawn, plus the k -> 0 value), the k -> 0 limits as
    /// `analysis::klimit` gives them and one table row per (point, shell);
    /// with shell 1 only, none of it.
    #[test]
    fn the_k_spectrum_and_shell_rows_appear_only_with_higher_shells() {
        use granflux_analysis::klimit::{KPoint, k_limit};
        let shells = shells_table(&[1.0, 2.0, 4.0, 5.0, 8.0]);
        let page = page_with_shells(&shells);
        for id in ["plot-k-spectrum-c", "plot-k-spectrum-nu"] {
            // 15 points and the k -> 0 value.
            assert!(page.contains(&format!(r#"id="{id}" data-points="16""#)), "{id}:\n{page}");
        }
        assert_eq!(page.matches(r#"<tr class="shell">"#).count(), 15);
        assert!(
            page.contains("<td>weighted</td>") && !page.contains("1.5000 ± 0.0500"),
            "the route's c, not the paper's"
        );
        let points: Vec<KPoint> = (0..shells.len())
            .map(|r| KPoint {
                k2: shells.num(r, "k_tilde_sq").unwrap(),
                value: shells.num(r, "c").unwrap(),
                err: shells.num(r, "c_err").unwrap(),
                box_ratio: shells.num(r, "n_over_n_critical").filter(|x| x.is_finite()).unwrap_or(0.0),
            })
            .collect();
        let l = k_limit(&points, granflux_analysis::kspectrum::DEFAULT_K2_MAX).unwrap();
        let shown = format!(
            "c → {:.4} ± {:.4} ({:.4} stat., {:.4} model; {})",
            l.value,
            l.total_err,
            l.stat_err,
            l.model_err,
            l.chosen.name()
        );
        assert!(page.contains(&shown), "no {shown:?} in\n{page}");
        let one = page_with_shells(&shells_table(&[1.0]));
        for absent in ["k-spectrum", r#"class="shells""#, "k → 0"] {
            assert!(!one.contains(absent), "{absent:?} on a shell-1 page");
        }
    }

    #[test]
    fn progress_counts_finished_jobs_and_the_eta_states_its_basis() {
        let s = pb::SweepStatus { jobs_total: 10, jobs_done: 3, jobs_failed: 1, ..Default::default() };
        assert!(progress(&s).contains(r#"data-jobs-done="3""#) && progress(&s).contains("4/10 jobs"));
        let e = EtaShown::Measured(Eta { seconds: 200.0, sigma: 20.0, measured_jobs: 6 });
        assert_eq!(e.text(), "3 min 20 s ± 20 s (CPU of 6 finished jobs)");
        assert!(EtaShown::SampleRate(30.0).text().contains("sample rate"));
    }
}
