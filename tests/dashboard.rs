//! The dashboard (issue 19) against the real binary: the token, escaping
//! and read-only rules over HTTP, and a real headless Chromium following a
//! live sweep (page loads without console messages, shows the sweep, its
//! progress advances, the plots render; a screenshot of the finished
//! sweep, the README's docs/dashboard.png, is saved under target/tmp/).
//!
//! Chromium is Debian's `chromium` package. Without it the browser test
//! prints why and passes, except where `GRANFLUX_REQUIRE_CHROMIUM=1` (set
//! by `.ci/run`, which installs it) makes a missing browser a failure.

mod common;
mod httpc;

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use common::{BIN, Proc, wait_for_file, wait_until};
use serde_json::Value;

/// A name with markup, quotes and a control character (TOML escape
/// `\u001b`): it must reach every page as text.
const HOSTILE_NAME: &str = r#"<script>alert(1)</script><img src=x onerror=alert(2)> \"q\" \u001b[31m dash"#;
/// What the escaped name shows on a page (`escape::html`).
const HOSTILE_SHOWN: &str =
    "&lt;script&gt;alert(1)&lt;/script&gt;&lt;img src=x onerror=alert(2)&gt; &quot;q&quot; \\u{1b}[31m dash";

const TOKEN: &str = "dashboard-test-token-0123456789";

/// MD at alpha 0.8 for two sizes (so the N -> infinity fit exists), three
/// runs each (tau = 3000: about ten seconds a run on a quiet core).
fn sweep_text(name: &str, tau: u32) -> String {
    format!(
        "name = \"{name}\"\ntau = {tau}.0\nseeds = 3\nseed = 19\n[[scan]]\nengine = \"md\"\nalpha = [0.8]\nn = [200, 400]\n"
    )
}

/// A coordinator with the dashboard on 127.0.0.1:0; returns it with the
/// gRPC URL and the dashboard's `host:port`.
fn coordinator(dir: &Path, token: Option<&Path>) -> (Proc, String, String) {
    let (grpc_file, http_file) = (dir.join("grpc.addr"), dir.join("http.addr"));
    let data = dir.join("data");
    let mut args = vec![
        "coordinator".to_string(),
        "--listen".into(),
        "127.0.0.1:0".into(),
        "--data".into(),
        data.to_str().unwrap().into(),
        "--address-file".into(),
        grpc_file.to_str().unwrap().into(),
        "--http".into(),
        "127.0.0.1:0".into(),
        "--http-address-file".into(),
        http_file.to_str().unwrap().into(),
    ];
    if let Some(t) = token {
        args.extend(["--token-file".into(), t.to_str().unwrap().into()]);
    }
    let proc = Proc(Command::new(BIN).args(&args).stdout(Stdio::null()).stderr(Stdio::null()).spawn().unwrap());
    let url = wait_for_file(&grpc_file, Duration::from_secs(30));
    let http = wait_for_file(&http_file, Duration::from_secs(30));
    (proc, url, http.trim_start_matches("http://").to_string())
}

fn submit(dir: &Path, url: &str, text: &str, token: Option<&Path>) -> String {
    let sweep = dir.join("sweep.toml");
    std::fs::write(&sweep, text).unwrap();
    let mut args = vec!["submit", sweep.to_str().unwrap(), "--coordinator", url, "--json"];
    if let Some(t) = token {
        args.extend(["--token-file", t.to_str().unwrap()]);
    }
    let out = Command::new(BIN).args(&args).output().unwrap();
    assert!(out.status.success(), "submit: {}", String::from_utf8_lossy(&out.stderr));
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    v["sweep_id"].as_u64().unwrap().to_string()
}

fn worker(url: &str) -> Proc {
    Proc(
        Command::new(BIN)
            .args(["worker", "--coordinator", url, "--slots", "1"])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    )
}

#[test]
fn the_dashboard_needs_the_token_escapes_every_name_and_changes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let token_file = dir.path().join("token");
    std::fs::write(&token_file, format!("{TOKEN}\n")).unwrap();
    let (_coord, url, http) = coordinator(dir.path(), Some(&token_file));
    // No worker: the sweep stays queued, so nothing moves under the checks.
    let id = submit(dir.path(), &url, &sweep_text(HOSTILE_NAME, 100), Some(&token_file));
    let bearer = format!("Bearer {TOKEN}");
    let auth = [("authorization", bearer.as_str())];

    // Without the token: pages send to the login form, the API and the
    // metrics refuse.
    let r = httpc::get(&http, "/", &[]);
    assert_eq!((r.status, r.header("location")), (303, Some("/login")), "{r:?}");
    for path in ["/api/sweeps", &format!("/api/sweeps/{id}"), "/metrics", &format!("/sweeps/{id}/plots/c-inf.svg")] {
        let r = httpc::get(&http, path, &[]);
        assert!(r.status == 401 || r.status == 303, "{path} without the token: {r:?}");
        assert!(!r.body.contains("alert(1)"), "{path} leaked data without the token: {}", r.body);
    }
    let wrong = httpc::get(&http, "/api/sweeps", &[("authorization", "Bearer wrong-token-0123456789abcdef")]);
    assert_eq!(wrong.status, 401);

    // A wrong login sets no cookie; the right one sets an HttpOnly,
    // SameSite=Strict session cookie that does not hold the token.
    let form = [("content-type", "application/x-www-form-urlencoded")];
    let r = httpc::request(&http, "POST", "/login", &form, "token=wrong-token-0123456789abcdef");
    assert_eq!(r.status, 401);
    assert!(r.header("set-cookie").is_none());
    let r = httpc::request(&http, "POST", "/login", &form, &format!("token={TOKEN}"));
    assert_eq!(r.status, 303, "{r:?}");
    let cookie = r.header("set-cookie").expect("a session cookie").to_string();
    assert!(cookie.contains("HttpOnly") && cookie.contains("SameSite=Strict") && !cookie.contains(TOKEN), "{cookie}");
    let session = cookie.split(';').next().unwrap().to_string();
    let with_cookie = [("cookie", session.as_str())];

    // The pages: the name escaped everywhere, no raw markup, no token,
    // a policy that forbids inline scripts.
    for path in ["/".to_string(), format!("/sweeps/{id}"), format!("/sweeps/{id}/live"), "/live".into()] {
        let r = httpc::get(&http, &path, &with_cookie);
        assert_eq!(r.status, 200, "{path}: {r:?}");
        assert!(r.body.contains(HOSTILE_SHOWN), "{path} does not show the escaped name:\n{}", r.body);
        for raw in ["<script>alert", "<img src=x", "\u{1b}", TOKEN] {
            assert!(!r.body.contains(raw), "{path} contains {raw:?}");
        }
        let csp = r.header("content-security-policy").unwrap_or("");
        assert!(csp.contains("script-src 'self'") && !csp.contains("unsafe-inline"), "{path}: {csp}");
    }
    let svg = httpc::get(&http, &format!("/sweeps/{id}/plots/c-inf.svg"), &auth);
    assert_eq!(svg.header("content-type"), Some("image/svg+xml"));
    assert!(svg.body.starts_with("<svg") && svg.body.contains("theory, coloured noise"));

    // The JSON API and /metrics with the bearer token.
    let r = httpc::get(&http, &format!("/api/sweeps/{id}"), &auth);
    assert_eq!(r.status, 200);
    assert_eq!(r.header("content-type"), Some("application/json"));
    let v: Value = serde_json::from_str(&r.body).unwrap();
    assert_eq!(v["name"].as_str().unwrap(), HOSTILE_NAME.replace("\\\"", "\"").replace("\\u001b", "\u{1b}"));
    assert_eq!((v["state"].as_str(), v["jobs_queued"].as_u64()), (Some("running"), Some(6)), "{v}");
    let points: Value =
        serde_json::from_str(&httpc::get(&http, &format!("/api/sweeps/{id}/tables/points"), &auth).body).unwrap();
    assert!(points.is_array(), "{points}");
    let r = httpc::get(&http, &format!("/api/sweeps/{id}/tables/timeseries"), &auth);
    assert!(r.status == 400 && r.body.contains("timeseries"), "{r:?}");
    let r = httpc::get(&http, "/metrics", &auth);
    assert!(r.body.contains("granflux_jobs{state=\"queued\"} 6\n"), "{}", r.body);
    assert!(r.body.contains("granflux_sqlite_bytes "), "{}", r.body);
    assert!(
        r.body.contains("name=\"<script>alert(1)</script><img src=x onerror=alert(2)> \\\"q\\\" [31m dash\""),
        "{}",
        r.body
    );

    // Bad requests name what was wrong; unknown sweeps are 404.
    let r = httpc::get(&http, &format!("/sweeps/{id}?point=abc"), &with_cookie);
    assert!(r.status == 400 && r.body.contains("point=abc"), "{r:?}");
    assert_eq!(httpc::get(&http, "/api/sweeps/999", &auth).status, 404);

    // Nothing changes state: other methods are refused, and the sweep is
    // as it was.
    for (method, path) in [
        ("POST", format!("/api/sweeps/{id}")),
        ("DELETE", format!("/api/sweeps/{id}")),
        ("POST", format!("/sweeps/{id}")),
        ("PUT", "/metrics".into()),
    ] {
        let r = httpc::request(&http, method, &path, &auth, "");
        assert_eq!(r.status, 405, "{method} {path}: {r:?}");
    }
    let after: Value = serde_json::from_str(&httpc::get(&http, &format!("/api/sweeps/{id}"), &auth).body).unwrap();
    assert_eq!((after["state"].as_str(), after["jobs_queued"].as_u64()), (Some("running"), Some(6)));
}

#[test]
fn without_a_token_the_dashboard_answers_only_loopback_names_and_binds_only_loopback() {
    let dir = tempfile::tempdir().unwrap();
    let (_coord, _url, http) = coordinator(dir.path(), None);
    assert_eq!(httpc::get(&http, "/", &[]).status, 200);
    assert_eq!(httpc::get(&http, "/api/sweeps", &[("host", "localhost")]).status, 200);
    // A page elsewhere reaching this port through DNS rebinding sends its
    // own host name: refused.
    let r = httpc::get(&http, "/api/sweeps", &[("host", "attacker.example:80")]);
    assert_eq!(r.status, 403, "{r:?}");
    // No token, no other interface.
    let out = Command::new(BIN)
        .args(["coordinator", "--listen", "127.0.0.1:0", "--data"])
        .arg(dir.path().join("d2"))
        .args(["--http", "0.0.0.0:0"])
        .env_remove("GRANFLUX_TOKEN")
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--http 0.0.0.0:0") && err.contains("token"), "{err}");
}

/// The Chromium binary, or None (with the reason printed) when it is
/// missing and not required.
fn chromium() -> Option<PathBuf> {
    let found = ["chromium", "chromium-browser"].iter().find_map(|name| {
        std::env::var_os("PATH")?.to_str()?.split(':').map(|d| Path::new(d).join(name)).find(|p| p.is_file())
    });
    if found.is_none() {
        assert!(
            std::env::var("GRANFLUX_REQUIRE_CHROMIUM").as_deref() != Ok("1"),
            "GRANFLUX_REQUIRE_CHROMIUM=1 but no chromium on PATH (apt-get install chromium; .ci/run does)"
        );
        eprintln!("skipping the browser test: no chromium on PATH (Debian: apt-get install chromium)");
    }
    found
}

/// What one headless Chromium load of `url` gave: the DOM after the
/// page's script ran for `budget_ms` of virtual time, and every console
/// message it logged.
struct Load {
    dom: String,
    console: Vec<String>,
}

fn load(browser: &Path, profile: &Path, url: &str, budget_ms: u32, extra: &[&str]) -> Load {
    std::fs::create_dir_all(profile).unwrap();
    let mut child = Command::new(browser)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--enable-logging=stderr",
            "--v=0",
        ])
        .arg(format!("--user-data-dir={}", profile.display()))
        .arg(format!("--virtual-time-budget={budget_ms}"))
        .args(extra)
        .arg(url)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("chromium starts");
    let (mut out, mut err) = (child.stdout.take().unwrap(), child.stderr.take().unwrap());
    let read_out = std::thread::spawn(move || {
        let mut s = String::new();
        std::io::Read::read_to_string(&mut out, &mut s).ok();
        s
    });
    let read_err = std::thread::spawn(move || {
        let mut s = String::new();
        std::io::Read::read_to_string(&mut err, &mut s).ok();
        s
    });
    let deadline = Instant::now() + Duration::from_secs(90);
    let status = loop {
        if let Some(status) = child.try_wait().unwrap() {
            break Some(status);
        }
        if Instant::now() > deadline {
            // Hung (the flags above exist to prevent it): stop our child.
            let _ = child.kill();
            let _ = child.wait();
            break None;
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    let (dom, stderr) = (read_out.join().unwrap(), read_err.join().unwrap());
    let status = status.unwrap_or_else(|| panic!("chromium hung on {url} for 90 s; stderr:\n{stderr}"));
    assert!(status.success(), "chromium on {url}: {status}; stderr:\n{stderr}");
    let console = stderr.lines().filter(|l| l.contains(":CONSOLE")).map(str::to_string).collect();
    Load { dom, console }
}

/// The value of attribute `attr` on the first element whose opening tag
/// contains `marker`.
fn attr<'a>(dom: &'a str, marker: &str, attr: &str) -> Option<&'a str> {
    let at = dom.find(marker)?;
    let tag_start = dom[..=at].rfind('<')?;
    let tag = &dom[tag_start..tag_start + dom[tag_start..].find('>')?];
    let key = format!(" {attr}=\"");
    let v = tag.find(&key)? + key.len();
    Some(&tag[v..v + tag[v..].find('"')?])
}

/// The `data-value` of every marker of the series whose name starts with
/// `series` in the plot `plot_id` (dashboard/src/svg.rs writes them).
fn plotted(dom: &str, plot_id: &str, series: &str) -> Vec<f64> {
    let Some(start) = dom.find(&format!(r#"id="plot-{plot_id}""#)) else { return Vec::new() };
    let svg = &dom[start..start + dom[start..].find("</svg>").unwrap_or(dom.len() - start)];
    let Some(g) = svg.find(&format!(r#"data-series="{series}"#)) else { return Vec::new() };
    let group = &svg[g..g + svg[g..].find("</g>").unwrap_or(svg.len() - g)];
    group.split("data-value=\"").skip(1).filter_map(|rest| rest[..rest.find('"')?].parse().ok()).collect()
}

/// The text of column `col` (0-based) of every body row of the table with
/// class `class`.
fn table_column(dom: &str, class: &str, col: usize) -> Vec<String> {
    let Some(start) = dom.find(&format!(r#"<table class="{class}""#)) else { return Vec::new() };
    let table = &dom[start..start + dom[start..].find("</table>").unwrap_or(dom.len() - start)];
    let Some(body) = table.find("<tbody>") else { return Vec::new() };
    table[body..]
        .split("<tr")
        .skip(1)
        .filter_map(|row| {
            let cell = row.split("<td").nth(col + 1)?;
            let text = &cell[cell.find('>')? + 1..cell.find("</td>")?];
            // The cell's text without markup (a link in the first column).
            let mut plain = String::new();
            let mut in_tag = false;
            for ch in text.chars() {
                match ch {
                    '<' => in_tag = true,
                    '>' => in_tag = false,
                    c if !in_tag => plain.push(c),
                    _ => {}
                }
            }
            Some(plain)
        })
        .collect()
}

fn num_attr(dom: &str, marker: &str, name: &str) -> u64 {
    attr(dom, marker, name).and_then(|v| v.parse().ok()).unwrap_or_else(|| panic!("no {name} on {marker} in:\n{dom}"))
}

/// A short sweep under the hostile name: one run of 200 disks.
fn hostile_sweep_text() -> String {
    format!(
        "name = \"{HOSTILE_NAME}\"\ntau = 200.0\nseeds = 1\nseed = 23\n[[scan]]\nengine = \"md\"\nalpha = [0.8]\nn = [200]\n"
    )
}

#[test]
fn chromium_follows_a_live_sweep_and_draws_its_plots() {
    let Some(browser) = chromium() else { return };
    let dir = tempfile::tempdir().unwrap();
    let (_coord, url, http) = coordinator(dir.path(), None);
    // The hostile name on a sweep of its own (its page must show the name
    // as text); the ordinary one is followed, drawn and photographed.
    let hostile = submit(dir.path(), &url, &hostile_sweep_text(), None);
    let id = submit(dir.path(), &url, &sweep_text("md-alpha-0.8", 3000), None);
    let _worker = worker(&url);
    let page = format!("http://{http}/sweeps/{id}");
    let profile = dir.path().join("chromium-profile");

    // The hostile sweep's page shows its name escaped: the markup in it
    // would have run, or been refused by the policy with a console message.
    wait_until(&url, &hostile, "the hostile-name sweep", Duration::from_secs(300), |s| s["state"] != "running");
    let hostile_page = load(&browser, &profile, &format!("http://{http}/sweeps/{hostile}"), 3000, &["--dump-dom"]);
    assert!(hostile_page.console.is_empty(), "console messages:\n{}", hostile_page.console.join("\n"));
    let dom = &hostile_page.dom;
    // (The DOM serialiser writes quotes in text as they are.)
    let shown = HOSTILE_SHOWN.replace("&quot;", "\"");
    assert!(dom.contains(&shown), "the page does not show the sweep's name:\n{dom}");
    assert!(
        !dom.contains("<img src=\"x\"") && !dom.contains("<script>alert"),
        "markup from the name reached the DOM:\n{dom}"
    );

    // While the ordinary sweep runs: its script polls and reloads the live part.
    wait_until(&url, &id, "a first job done", Duration::from_secs(300), |s| s["jobs_done"].as_u64() >= Some(1));
    let first = load(&browser, &profile, &page, 8000, &["--dump-dom"]);
    assert!(first.console.is_empty(), "console messages on the sweep page:\n{}", first.console.join("\n"));
    let dom = &first.dom;
    assert!(dom.contains("md-alpha-0.8"), "the page does not show the sweep's name:\n{dom}");
    assert!(num_attr(dom, "<body", "data-polls") >= 2, "the script did not poll:\n{dom}");
    assert!(attr(dom, "<body", "data-poll-error").is_none(), "a poll failed:\n{dom}");
    assert!(
        dom.contains(r#"id="plot-correlation""#)
            && dom.contains(r#"id="plot-one-over-n""#)
            && dom.contains(r#"id="plot-c-inf""#)
            && dom.contains(r#"id="plot-convergence""#)
    );
    let done_first = num_attr(dom, "<progress class=\"jobs\"", "data-jobs-done");
    let samples_first = num_attr(dom, "<progress class=\"jobs\"", "data-samples");

    // Progress advances: a later load shows more.
    std::thread::sleep(Duration::from_secs(4));
    let second = load(&browser, &profile, &page, 3000, &["--dump-dom"]);
    assert!(second.console.is_empty(), "{}", second.console.join("\n"));
    let samples_second = num_attr(&second.dom, "<progress class=\"jobs\"", "data-samples");
    let done_second = num_attr(&second.dom, "<progress class=\"jobs\"", "data-jobs-done");
    assert!(
        samples_second > samples_first || done_second > done_first,
        "no progress between loads: samples {samples_first} -> {samples_second}, jobs {done_first} -> {done_second}"
    );

    // At the end: every plot has its data (C_perp markers, nu~ and nu~'
    // at both sizes plus the extrapolated points, c_inf of the group), and
    // the index lists the sweep as done.
    wait_until(&url, &id, "the sweep to end", Duration::from_secs(600), |s| s["state"] != "running");
    let last = load(&browser, &profile, &page, 3000, &["--dump-dom"]);
    assert!(last.console.is_empty(), "{}", last.console.join("\n"));
    let dom = &last.dom;
    assert!(num_attr(dom, r#"id="plot-correlation""#, "data-points") >= 10, "C_perp not drawn:\n{dom}");
    assert_eq!(num_attr(dom, r#"id="plot-one-over-n""#, "data-points"), 2 + 2 + 2, "nu~ plot:\n{dom}");
    // The points table and the 1/N plot show the same numbers: each ν̃ of
    // the table (the sweep's route, 4 decimals) is a ν̃ marker of the plot
    // (one group here, so every point of the table is in the plot).
    let table: Vec<f64> = table_column(dom, "points", 7)
        .iter()
        .map(|cell| cell.split(" ± ").next().unwrap_or_default().trim().parse().unwrap_or(f64::NAN))
        .collect();
    let markers = plotted(dom, "one-over-n", "ν̃ (");
    assert_eq!(table.len(), 2, "two points in the table:\n{dom}");
    assert_eq!(markers.len(), table.len(), "ν̃ markers {markers:?} for the table's {table:?}");
    for v in &table {
        assert!(markers.iter().any(|m| (m - v).abs() <= 5e-5), "table ν̃ {v} not among the plot's {markers:?}");
    }
    assert_eq!(num_attr(dom, r#"id="plot-c-inf""#, "data-points"), 1, "c_inf plot:\n{dom}");
    // The error of c_inf as the sweep ran: at least its final value.
    assert!(num_attr(dom, r#"id="plot-convergence""#, "data-points") >= 1, "convergence plot:\n{dom}");
    // Every error bar has its caps (a path with a vertical and two
    // horizontal strokes), and the plots name nu~ as ν̃.
    assert!(dom.contains(r#"class="bar""#) && dom.contains("ν̃"), "bars or typography:\n{dom}");
    assert!(dom.contains("<polyline"), "no line drawn:\n{dom}");
    let index = load(&browser, &profile, &format!("http://{http}/"), 2000, &["--dump-dom"]);
    assert!(index.console.is_empty(), "{}", index.console.join("\n"));
    assert!(
        index.dom.contains(&shown) && index.dom.contains("md-alpha-0.8") && index.dom.contains("state-done"),
        "index:\n{}",
        index.dom
    );

    // The screenshot, kept as an artifact (target/tmp/dashboard-sweep.png).
    let shot = Path::new(env!("CARGO_TARGET_TMPDIR")).join("dashboard-sweep.png");
    let _ = std::fs::remove_file(&shot);
    let arg = format!("--screenshot={}", shot.display());
    let s = load(&browser, &profile, &page, 3000, &[&arg, "--window-size=1280,1500", "--hide-scrollbars"]);
    assert!(s.console.is_empty(), "{}", s.console.join("\n"));
    let png = std::fs::read(&shot).unwrap_or_else(|e| panic!("no screenshot at {}: {e}", shot.display()));
    assert!(
        png.starts_with(b"\x89PNG") && png.len() > 20_000,
        "screenshot {} looks empty ({} bytes)",
        shot.display(),
        png.len()
    );
    eprintln!("screenshot: {}", shot.display());
}
