//! The HTTP side: the router, its handlers, and the gRPC calls behind them.
//! Every handler only reads: `GetSweep`, `ListSweeps`, `GetCluster` and
//! `PullTable` are the only calls made.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use std::time::Instant;

use axum::Router;
use axum::body::{Body, Bytes};
use axum::extract::{Path, Request, State};
use axum::http::{HeaderValue, StatusCode, Uri, header};
use axum::middleware::{self, Next};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use granflux_proto::auth::BearerToken;
use granflux_proto::v1 as pb;
use granflux_proto::v1::sweeps_client::SweepsClient;
use serde_json::{Value, json};
use tokio_stream::StreamExt;
use tonic::service::interceptor::InterceptedService;
use tonic::transport::Channel;

use crate::auth::{Access, Auth, COOKIE};
use crate::eta::{self, JobCost, Smoother};
use crate::history::{History, Observation, observe};
use crate::pages::{self, EtaShown, SweepPage, SweepSummary};
use crate::table::Table;
use crate::{DashboardConfig, DashboardError, plots, prom, svg};

type Client = SweepsClient<InterceptedService<Channel, BearerToken>>;

/// Everything a handler needs.
pub(crate) struct App {
    client: Client,
    auth: Auth,
    metrics: Option<metrics_exporter_prometheus::PrometheusHandle>,
    data_dir: Option<std::path::PathBuf>,
    etas: Mutex<HashMap<u64, Smoother>>,
    history: Mutex<History>,
    started: Instant,
}

/// The tables a page may show as JSON (`timeseries` is left to `pull`:
/// it holds every sample).
const TABLES: [&str; 5] = ["runs", "points", "correlations", "extrapolations", "shells"];

const SCRIPT: &str = include_str!("assets/dashboard.js");
const STYLE: &str = include_str!("assets/dashboard.css");
const ICON: &str = include_str!("assets/favicon.svg");

/// The Content-Security-Policy of every response: scripts, styles and
/// images from this origin only, no inline script or style, no framing.
const CSP: &str = "default-src 'none'; script-src 'self'; style-src 'self'; img-src 'self'; connect-src 'self'; form-action 'self'; frame-ancestors 'none'; base-uri 'none'";

pub(crate) fn router(cfg: DashboardConfig) -> Result<Router, DashboardError> {
    let endpoint = granflux_proto::auth::endpoint(&cfg.coordinator, cfg.ca_cert.as_deref())
        .map_err(|e| DashboardError::Config(format!("coordinator {}: {e}", cfg.coordinator)))?;
    let client = SweepsClient::with_interceptor(endpoint.connect_lazy(), BearerToken::new(cfg.token.as_ref()))
        .max_decoding_message_size(granflux_proto::wire::MAX_MESSAGE_BYTES);
    let app = Arc::new(App {
        client,
        auth: Auth::new(cfg.token),
        metrics: cfg.metrics,
        data_dir: cfg.data_dir,
        etas: Mutex::new(HashMap::new()),
        history: Mutex::new(History::default()),
        started: Instant::now(),
    });
    // Observe running sweeps also while no page is open, so the
    // convergence plot starts when the sweep does (not when first viewed).
    if let Ok(runtime) = tokio::runtime::Handle::try_current() {
        runtime.spawn(observe_running(Arc::downgrade(&app)));
    }
    let guarded = Router::new()
        .route("/", get(index))
        .route("/live", get(index_live))
        .route("/sweeps/{id}", get(sweep_page))
        .route("/sweeps/{id}/live", get(sweep_live))
        .route("/sweeps/{id}/plots/{file}", get(plot_svg))
        .route("/api", get(api_doc))
        .route("/api/cluster", get(api_cluster))
        .route("/api/sweeps", get(api_sweeps))
        .route("/api/sweeps/{id}", get(api_sweep))
        .route("/api/sweeps/{id}/tables/{table}", get(api_table))
        .route("/metrics", get(metrics))
        .route_layer(middleware::from_fn_with_state(app.clone(), require_access));
    Ok(Router::new()
        .route("/login", get(login_page).post(login))
        .route("/assets/{file}", get(asset))
        .merge(guarded)
        .fallback(|| async { (StatusCode::NOT_FOUND, "no such page\n") })
        .layer(middleware::from_fn(security_headers))
        .with_state(app))
}

async fn security_headers(req: Request, next: Next) -> Response {
    let mut res = next.run(req).await;
    let h = res.headers_mut();
    h.insert(header::CONTENT_SECURITY_POLICY, HeaderValue::from_static(CSP));
    h.insert(header::X_CONTENT_TYPE_OPTIONS, HeaderValue::from_static("nosniff"));
    h.insert(header::REFERRER_POLICY, HeaderValue::from_static("no-referrer"));
    h.insert(header::X_FRAME_OPTIONS, HeaderValue::from_static("DENY"));
    h.insert(header::CACHE_CONTROL, HeaderValue::from_static("no-store"));
    res
}

async fn require_access(State(app): State<Arc<App>>, req: Request, next: Next) -> Response {
    let path = req.uri().path().to_string();
    match app.auth.check(req.headers()) {
        Access::Allowed => next.run(req).await,
        Access::ForeignHost => (
            StatusCode::FORBIDDEN,
            "this dashboard has no token, so it answers only under a loopback host name (127.0.0.1, localhost, [::1]); give the coordinator a token to serve others\n",
        )
            .into_response(),
        Access::NeedsLogin if path.starts_with("/api") || path == "/metrics" => (
            StatusCode::UNAUTHORIZED,
            [(header::WWW_AUTHENTICATE, "Bearer")],
            "this dashboard requires the coordinator's token: `authorization: Bearer TOKEN`, or log in at /login\n",
        )
            .into_response(),
        Access::NeedsLogin => (StatusCode::SEE_OTHER, [(header::LOCATION, "/login")]).into_response(),
    }
}

fn html_response(status: StatusCode, body: String) -> Response {
    (status, [(header::CONTENT_TYPE, "text/html; charset=utf-8")], body).into_response()
}

fn json_response(v: &Value) -> Response {
    (StatusCode::OK, [(header::CONTENT_TYPE, "application/json")], v.to_string()).into_response()
}

/// An error as the page or API shows it.
fn error_response(e: &DashboardError, as_json: bool) -> Response {
    let status = match e {
        DashboardError::NoSuchSweep(_) => StatusCode::NOT_FOUND,
        DashboardError::Config(_) => StatusCode::BAD_REQUEST,
        _ => StatusCode::BAD_GATEWAY,
    };
    if as_json {
        let body = json!({ "error": e.to_string() });
        return (status, [(header::CONTENT_TYPE, "application/json")], body.to_string()).into_response();
    }
    html_response(
        status,
        pages::page("error", "", "", &format!(r#"<p class="error">{}</p>"#, crate::escape::html(&e.to_string()))),
    )
}

impl App {
    fn client(&self) -> Client {
        self.client.clone()
    }

    async fn list(&self) -> Result<Vec<pb::SweepStatus>, DashboardError> {
        Ok(self.client().list_sweeps(pb::ListSweepsRequest {}).await?.into_inner().sweeps)
    }

    async fn status(&self, id: u64) -> Result<pb::SweepStatus, DashboardError> {
        match self.client().get_sweep(pb::GetSweepRequest { sweep_id: id }).await {
            Ok(r) => Ok(r.into_inner()),
            Err(s) if s.code() == tonic::Code::NotFound => Err(DashboardError::NoSuchSweep(id)),
            Err(s) => Err(s.into()),
        }
    }

    async fn cluster(&self) -> Result<pb::ClusterStatus, DashboardError> {
        Ok(self.client().get_cluster(pb::GetClusterRequest {}).await?.into_inner())
    }

    async fn table(&self, id: u64, table: &str) -> Result<Table, DashboardError> {
        let req = pb::PullTableRequest { sweep_id: id, table: table.into() };
        let mut stream = match self.client().pull_table(req).await {
            Ok(r) => r.into_inner(),
            Err(s) if s.code() == tonic::Code::NotFound => return Err(DashboardError::NoSuchSweep(id)),
            Err(s) => return Err(s.into()),
        };
        let mut bytes = Vec::new();
        while let Some(piece) = stream.next().await {
            bytes.extend_from_slice(&piece?.data);
        }
        Table::from_parquet(table, bytes)
    }

    /// Records what the sweep's tables say now ([`crate::history`]) and
    /// returns its observations so far.
    async fn observe(&self, id: u64, extrapolations: &Table) -> Vec<Observation> {
        match self.table(id, "runs").await {
            Ok(runs) => {
                let mut history = self.history.lock().unwrap_or_else(|e| e.into_inner());
                history.record(id, observe(&runs, extrapolations));
                history.of(id).to_vec()
            }
            Err(e) => {
                tracing::warn!("dashboard: runs table of sweep {id}: {e}");
                self.history.lock().unwrap_or_else(|e| e.into_inner()).of(id).to_vec()
            }
        }
    }

    /// The remaining time of a sweep as shown (see [`crate::eta`]).
    async fn summary(&self, status: pb::SweepStatus, cluster: &pb::ClusterStatus) -> SweepSummary {
        if status.state() != pb::SweepState::Running {
            self.etas.lock().unwrap_or_else(|e| e.into_inner()).remove(&status.sweep_id);
            return SweepSummary { status, eta: EtaShown::Ended };
        }
        let measured = match self.table(status.sweep_id, "runs").await {
            Ok(runs) => {
                let jobs = job_costs(&runs);
                let unfinished = jobs.iter().filter(|j| j.done.is_none() && !j.ended_without_result).count() as f64;
                let parallel = if status.jobs_running > 0 {
                    status.jobs_running as f64
                } else {
                    (cluster.slots_live as f64).min(unfinished)
                };
                eta::estimate(&jobs, status.samples_received as f64, parallel)
            }
            Err(e) => {
                tracing::warn!("dashboard: runs table of sweep {}: {e}", status.sweep_id);
                None
            }
        };
        let eta = match measured {
            Some(e) => {
                let now = self.started.elapsed().as_secs_f64();
                let mut etas = self.etas.lock().unwrap_or_else(|e| e.into_inner());
                EtaShown::Measured(etas.entry(status.sweep_id).or_default().update(now, e))
            }
            None if status.eta_seconds >= 0.0 => EtaShown::SampleRate(status.eta_seconds),
            None => EtaShown::Unknown,
        };
        SweepSummary { status, eta }
    }

    async fn summaries(&self) -> Result<(Vec<SweepSummary>, pb::ClusterStatus), DashboardError> {
        let (list, cluster) = (self.list().await?, self.cluster().await?);
        let mut out = Vec::with_capacity(list.len());
        for s in list {
            out.push(self.summary(s, &cluster).await);
        }
        Ok((out, cluster))
    }
}

/// How often running sweeps are looked at for [`History`].
const OBSERVE_EVERY: std::time::Duration = std::time::Duration::from_secs(5);

/// Records an observation of every running sweep whose counts changed,
/// every [`OBSERVE_EVERY`], until the dashboard is dropped.
async fn observe_running(app: std::sync::Weak<App>) {
    let mut seen: HashMap<u64, (u64, u64, u64)> = HashMap::new();
    loop {
        tokio::time::sleep(OBSERVE_EVERY).await;
        let Some(app) = app.upgrade() else { return };
        let Ok(list) = app.list().await else { continue };
        for s in list.into_iter().filter(|s| s.state() == pb::SweepState::Running) {
            let counts = (s.jobs_done, s.points_analyzed, s.extrapolations);
            if seen.insert(s.sweep_id, counts) == Some(counts) {
                continue;
            }
            if let Ok(extrapolations) = app.table(s.sweep_id, "extrapolations").await {
                app.observe(s.sweep_id, &extrapolations).await;
            }
        }
    }
}

/// The goals of a sweep's c_inf targets, with their labels.
fn c_inf_goals(status: &pb::SweepStatus) -> Vec<(String, f64)> {
    status
        .targets
        .iter()
        .filter(|t| t.quantity == "c_inf" && t.goal_error.is_finite())
        .map(|t| (t.label.clone(), t.goal_error))
        .collect()
}

/// The jobs of a `runs` table with their cost (see [`crate::eta`]).
fn job_costs(runs: &Table) -> Vec<JobCost> {
    (0..runs.len())
        .filter_map(|r| {
            let engine = runs.text(r, "engine")?.to_string();
            let (n, tau, interval) = (runs.num(r, "n")?, runs.num(r, "tau")?, runs.num(r, "sample_interval")?);
            let cost = if engine == "dsmc" {
                runs.num(r, "f").unwrap_or(1.0) * n * tau / runs.num(r, "dt").unwrap_or(1.0)
            } else {
                n * tau
            };
            let state = runs.text(r, "state").unwrap_or("");
            let done =
                (state == "done").then(|| Some((runs.num(r, "wall_seconds")?, runs.num(r, "samples")?))).flatten();
            Some(JobCost {
                engine,
                cost,
                expected_samples: (tau / interval).round(),
                ended_without_result: state == "failed" || state == "cancelled" || (state == "done" && done.is_none()),
                done,
            })
        })
        .collect()
}

fn eta_json(e: &EtaShown) -> Value {
    let num = |x: f64| if x.is_finite() { json!(x) } else { Value::Null };
    match e {
        EtaShown::Ended => json!({ "basis": "ended", "seconds": 0.0, "sigma": 0.0 }),
        EtaShown::Measured(m) => json!({
            "basis": "measured_cpu", "seconds": num(m.seconds), "sigma": num(m.sigma), "measured_jobs": m.measured_jobs,
        }),
        EtaShown::SampleRate(s) => json!({ "basis": "sample_rate", "seconds": num(*s), "sigma": Value::Null }),
        EtaShown::Unknown => json!({ "basis": "unknown", "seconds": Value::Null, "sigma": Value::Null }),
    }
}

fn sweep_json(s: &SweepSummary) -> Value {
    let st = &s.status;
    let num = |x: f64| if x.is_finite() { json!(x) } else { Value::Null };
    json!({
        "sweep_id": st.sweep_id,
        "name": st.name,
        "state": st.state().label(),
        "jobs_total": st.jobs_total,
        "jobs_queued": st.jobs_queued,
        "jobs_running": st.jobs_running,
        "jobs_done": st.jobs_done,
        "jobs_failed": st.jobs_failed,
        "jobs_cancelled": st.jobs_cancelled,
        "samples_received": st.samples_received,
        "collisions_per_second": num(st.collisions_per_second),
        "points_total": st.points_total,
        "points_analyzed": st.points_analyzed,
        "extrapolations": st.extrapolations,
        "created_at": st.created_at,
        "recent_errors": st.recent_errors,
        "eta": eta_json(&s.eta),
        "targets": st.targets.iter().map(|t| json!({
            "point_id": t.point_id, "label": t.label, "quantity": t.quantity,
            "value": num(t.value), "error": num(t.error), "goal_error": num(t.goal_error),
            "runs": t.runs, "max_runs": t.max_runs, "state": t.state().label(),
        })).collect::<Vec<_>>(),
    })
}

fn cluster_json(c: &pb::ClusterStatus) -> Value {
    json!({
        "jobs_queued": c.jobs_queued, "jobs_running": c.jobs_running, "workers_live": c.workers_live,
        "slots_live": c.slots_live, "slots_free": c.slots_free,
        "workers": c.workers.iter().map(|w| json!({
            "worker_id": w.worker_id, "hostname": w.hostname, "slots": w.slots,
            "running": w.running, "last_seen_ms_ago": w.last_seen_ms_ago,
        })).collect::<Vec<_>>(),
    })
}

/// `?point=P`: a point id, or none.
fn point_param(uri: &Uri) -> Result<Option<u64>, DashboardError> {
    let Some(q) = uri.query() else { return Ok(None) };
    for (k, v) in form_urlencoded::parse(q.as_bytes()) {
        if k == "point" {
            return v.parse::<u64>().map(Some).map_err(|_| {
                DashboardError::Config(format!("point={v}: expected a point id (a whole number from the points table)"))
            });
        }
    }
    Ok(None)
}

async fn index(State(app): State<Arc<App>>) -> Response {
    match app.summaries().await {
        Ok((s, c)) => {
            html_response(StatusCode::OK, pages::page("sweeps", "/api/sweeps", "/live", &pages::index_live(&s, &c)))
        }
        Err(e) => error_response(&e, false),
    }
}

async fn index_live(State(app): State<Arc<App>>) -> Response {
    match app.summaries().await {
        Ok((s, c)) => html_response(StatusCode::OK, pages::index_live(&s, &c)),
        Err(e) => error_response(&e, false),
    }
}

/// The sweep page's live part, and its title.
async fn sweep_fragment(app: &App, id: u64, uri: &Uri) -> Result<(String, String), DashboardError> {
    let selected = point_param(uri)?;
    let (status, cluster) = (app.status(id).await?, app.cluster().await?);
    let points = app.table(id, "points").await?;
    let extrapolations = app.table(id, "extrapolations").await?;
    let correlations = app.table(id, "correlations").await?;
    let shells = app.table(id, "shells").await?;
    let convergence = app.observe(id, &extrapolations).await;
    let selected = selected.or_else(|| (0..points.len()).find_map(|r| points.num(r, "point_id")).map(|p| p as u64));
    let goals = c_inf_goals(&status);
    let summary = app.summary(status, &cluster).await;
    let title = format!("sweep {id}: {}", summary.status.name);
    let page = SweepPage {
        summary: &summary,
        cluster: &cluster,
        points: &points,
        extrapolations: &extrapolations,
        correlations: &correlations,
        shells: &shells,
        selected,
        convergence: &convergence,
        goals: &goals,
    };
    Ok((title, pages::sweep_live(&page)))
}

async fn sweep_page(State(app): State<Arc<App>>, Path(id): Path<u64>, uri: Uri) -> Response {
    match sweep_fragment(&app, id, &uri).await {
        Ok((title, live)) => {
            let query = uri.query().map(|q| format!("?{q}")).unwrap_or_default();
            let page = pages::page(&title, &format!("/api/sweeps/{id}"), &format!("/sweeps/{id}/live{query}"), &live);
            html_response(StatusCode::OK, page)
        }
        Err(e) => error_response(&e, false),
    }
}

async fn sweep_live(State(app): State<Arc<App>>, Path(id): Path<u64>, uri: Uri) -> Response {
    match sweep_fragment(&app, id, &uri).await {
        Ok((_, live)) => html_response(StatusCode::OK, live),
        Err(e) => error_response(&e, false),
    }
}

/// One plot alone: `correlation.svg` (with `?point=P`), `one-over-n.svg`
/// (the group of `?point=P`, or of the first point), `c-inf.svg`.
async fn plot_svg(State(app): State<Arc<App>>, Path((id, file)): Path<(u64, String)>, uri: Uri) -> Response {
    let result = async {
        let selected = point_param(&uri)?;
        app.status(id).await?;
        let points = app.table(id, "points").await?;
        let selected = selected.or_else(|| (0..points.len()).find_map(|r| points.num(r, "point_id")).map(|p| p as u64));
        let row = selected.and_then(|p| (0..points.len()).find(|&r| points.num(r, "point_id") == Some(p as f64)));
        let plot = match file.as_str() {
            "correlation.svg" => plots::correlation(selected, &points, &app.table(id, "correlations").await?),
            "one-over-n.svg" => plots::one_over_n(
                row.and_then(|r| points.text(r, "group_key")),
                &points,
                &app.table(id, "extrapolations").await?,
            ),
            "c-inf.svg" => plots::c_inf(&app.table(id, "extrapolations").await?),
            "convergence.svg" => {
                let history = app.observe(id, &app.table(id, "extrapolations").await?).await;
                plots::convergence(&history, &c_inf_goals(&app.status(id).await?))
            }
            "k-spectrum-c.svg" | "k-spectrum-nu.svg" => {
                let q = if file == "k-spectrum-c.svg" { plots::KQuantity::C } else { plots::KQuantity::NuTilde };
                plots::k_spectrum(&app.table(id, "shells").await?, q, granflux_analysis::kspectrum::DEFAULT_K2_MAX)
            }
            other => {
                return Err(DashboardError::Config(format!(
                    "plot {other}: expected correlation.svg, one-over-n.svg, c-inf.svg, convergence.svg, k-spectrum-c.svg or k-spectrum-nu.svg"
                )));
            }
        };
        Ok(svg::render(&plot))
    }
    .await;
    match result {
        Ok(svg) => (StatusCode::OK, [(header::CONTENT_TYPE, "image/svg+xml")], svg).into_response(),
        Err(e) => error_response(&e, true),
    }
}

async fn api_doc() -> Response {
    json_response(&json!({
        "read_only": true,
        "auth": "with a coordinator token: `authorization: Bearer TOKEN` or the login cookie",
        "endpoints": {
            "/api/cluster": "queued and running jobs, live workers, slots (GetCluster)",
            "/api/sweeps": "{cluster, sweeps: [sweep]}: every sweep, newest first",
            "/api/sweeps/{id}": "one sweep: job counts by state, samples, points, targets, recent_errors, eta {basis, seconds, sigma, measured_jobs}",
            "/api/sweeps/{id}/tables/{table}": "rows of the runs, points, correlations, extrapolations or shells table as JSON objects (columns as in README.md, Tables)",
            "/sweeps/{id}/plots/{plot}": "correlation.svg, one-over-n.svg, c-inf.svg (?point=P picks the point), k-spectrum-c.svg, k-spectrum-nu.svg (a sweep with shells above 1)",
            "/metrics": "Prometheus text format",
        }
    }))
}

async fn api_cluster(State(app): State<Arc<App>>) -> Response {
    match app.cluster().await {
        Ok(c) => json_response(&cluster_json(&c)),
        Err(e) => error_response(&e, true),
    }
}

async fn api_sweeps(State(app): State<Arc<App>>) -> Response {
    match app.summaries().await {
        Ok((s, c)) => json_response(
            &json!({ "cluster": cluster_json(&c), "sweeps": s.iter().map(sweep_json).collect::<Vec<_>>() }),
        ),
        Err(e) => error_response(&e, true),
    }
}

async fn api_sweep(State(app): State<Arc<App>>, Path(id): Path<u64>) -> Response {
    let result = async {
        let (status, cluster) = (app.status(id).await?, app.cluster().await?);
        Ok::<_, DashboardError>(sweep_json(&app.summary(status, &cluster).await))
    }
    .await;
    match result {
        Ok(v) => json_response(&v),
        Err(e) => error_response(&e, true),
    }
}

async fn api_table(State(app): State<Arc<App>>, Path((id, table)): Path<(u64, String)>) -> Response {
    if !TABLES.contains(&table.as_str()) {
        let e = DashboardError::Config(format!(
            "table {table}: expected one of {} (the timeseries table: `granflux pull`)",
            TABLES.join(", ")
        ));
        return error_response(&e, true);
    }
    match app.table(id, &table).await {
        Ok(t) => json_response(&t.to_json()),
        Err(e) => error_response(&e, true),
    }
}

async fn metrics(State(app): State<Arc<App>>) -> Response {
    let (sweeps, cluster) = match app.summaries().await {
        Ok(x) => x,
        Err(e) => return (StatusCode::BAD_GATEWAY, format!("{e}\n")).into_response(),
    };
    let disk = match app.data_dir.clone() {
        Some(dir) => tokio::task::spawn_blocking(move || prom::disk_usage(&dir)).await.ok(),
        None => None,
    };
    let mut text = prom::gauges(&sweeps, &cluster, disk);
    if let Some(handle) = &app.metrics {
        handle.run_upkeep();
        text.push_str(&handle.render());
    }
    (StatusCode::OK, [(header::CONTENT_TYPE, "text/plain; version=0.0.4; charset=utf-8")], text).into_response()
}

async fn login_page(State(app): State<Arc<App>>) -> Response {
    if !app.auth.required() {
        return (StatusCode::SEE_OTHER, [(header::LOCATION, "/")]).into_response();
    }
    html_response(StatusCode::OK, pages::login(None))
}

async fn login(State(app): State<Arc<App>>, body: Bytes) -> Response {
    let token = form_urlencoded::parse(&body).find(|(k, _)| k == "token").map(|(_, v)| v.into_owned());
    match token.and_then(|t| app.auth.login(&t)) {
        Some(id) => {
            let cookie = format!(
                "{COOKIE}={id}; Path=/; HttpOnly; SameSite=Strict; Max-Age={}",
                crate::auth::SESSION_LIFETIME.as_secs()
            );
            (StatusCode::SEE_OTHER, [(header::LOCATION, "/".to_string()), (header::SET_COOKIE, cookie)]).into_response()
        }
        None => {
            // A wrong token costs a quarter of a second: guessing is slow.
            tokio::time::sleep(std::time::Duration::from_millis(250)).await;
            html_response(StatusCode::UNAUTHORIZED, pages::login(Some("wrong token")))
        }
    }
}

async fn asset(Path(file): Path<String>) -> Response {
    let (kind, body) = match file.as_str() {
        "dashboard.js" => ("text/javascript; charset=utf-8", SCRIPT),
        "dashboard.css" => ("text/css; charset=utf-8", STYLE),
        "favicon.svg" => ("image/svg+xml", ICON),
        _ => return (StatusCode::NOT_FOUND, "no such asset\n").into_response(),
    };
    Response::builder()
        .header(header::CONTENT_TYPE, kind)
        .body(Body::from(body))
        .unwrap_or_else(|_| StatusCode::INTERNAL_SERVER_ERROR.into_response())
}
