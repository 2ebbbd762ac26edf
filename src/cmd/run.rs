//! `granflux run`: an embedded coordinator on 127.0.0.1:0 plus local
//! workers, through the same gRPC code paths as a cluster, following the
//! sweep to its end and printing its results.

use std::path::PathBuf;

use granflux_coordinator::SweepLimits;
use granflux_proto::v1 as pb;
use serde_json::json;
use tokio::net::TcpListener;

use crate::cmd::client::{connect_with, coordinator_runtime, cores, hostname, printable, pull_bytes, status_err};
use crate::cmd::coordinator::{coordinator_config, serve_on};
use crate::cmd::logs::{self, LogArgs};
use crate::cmd::progress::{OnLoss, finished_ok, follow};
use crate::cmd::results::{print_results, table_rows};
use crate::cmd::submit::{read_sweep, submit_text, submitted_json};
use crate::usage::{Interrupted, usage};

/// Arguments of `granflux run`.
#[derive(Debug, clap::Args)]
pub(crate) struct RunArgs {
    /// The sweep file (TOML).
    sweep: PathBuf,
    /// Local workers (one job each at a time; default: the number of cores).
    #[arg(long)]
    workers: Option<usize>,
    /// Data directory; results stay there and can be served later with
    /// `granflux coordinator --data DIR`.
    #[arg(long, default_value = "granflux-data")]
    data: PathBuf,
    /// Progress and results as JSON lines.
    #[arg(long)]
    json: bool,
    /// Recompute jobs identical to ones already stored in DIR.
    #[arg(long)]
    force: bool,
    #[command(flatten)]
    log: LogArgs,
    /// Also serve the read-only dashboard and /metrics over HTTP on this
    /// loopback address while the sweep runs (e.g. 127.0.0.1:8080).
    #[arg(long)]
    http: Option<String>,
}

pub(crate) fn run(args: RunArgs) -> anyhow::Result<()> {
    // Warnings only by default: the progress bar and the results are the output.
    logs::init("warn", args.log.log_format)?;
    let text = read_sweep(&args.sweep)?;
    // Validate before starting anything, so a bad file fails fast with exit 2.
    let parsed = granflux_coordinator::parse_sweep(&text, &args.sweep.display().to_string())
        .map_err(|e| usage(e.to_string()))?;
    let n_workers = args.workers.unwrap_or_else(cores);
    if n_workers == 0 || n_workers > granflux_proto::wire::MAX_WORKER_SLOTS as usize {
        return Err(usage(format!("--workers {n_workers}: must be 1 to {}", granflux_proto::wire::MAX_WORKER_SLOTS)));
    }
    std::fs::create_dir_all(&args.data).map_err(|e| usage(format!("--data {}: {e}", args.data.display())))?;
    let times = Times::start();
    coordinator_runtime(n_workers)?.block_on(async move {
        // Ctrl-C is caught from here on, whenever it comes (while the
        // coordinator starts, while the sweep is submitted, while it runs):
        // never the default exit, which would leave a submitted sweep
        // running in the data directory for the next coordinator to compute.
        let (interrupt_tx, mut interrupted) = tokio::sync::watch::channel(false);
        tokio::spawn(async move {
            if tokio::signal::ctrl_c().await.is_ok() {
                let _ = interrupt_tx.send(true);
            }
            // The sender lives on: a dropped one would read as a change.
            std::future::pending::<()>().await
        });
        tokio::task::yield_now().await;
        let listener = TcpListener::bind("127.0.0.1:0").await?;
        let url = format!("http://{}", listener.local_addr()?);
        // The embedded coordinator owns the data directory like any other:
        // refused at once (naming the holder) next to a live coordinator.
        let lock = granflux_coordinator::DataDirLock::acquire(&args.data, &format!("{url} (granflux run)"))?;
        let (stop_tx, stop_rx) = tokio::sync::watch::channel(false);
        let mut server_stop = stop_rx.clone();
        // Spot checks need a second worker: with one local worker they are
        // skipped (the selected jobs are recorded as `skipped`), not left
        // waiting for a worker that never comes.
        let mut config = coordinator_config(Default::default(), SweepLimits::default(), None, None);
        if n_workers == 1 {
            config.spot_checks = false;
            if parsed.verify_fraction > 0.0 {
                eprintln!(
                    "note: one local worker: spot checks (verify_fraction = {}) are skipped, since they need a second \
                     worker; the selected jobs are recorded as skipped",
                    parsed.verify_fraction
                );
            }
        }
        if args.http.is_some() {
            // Before the coordinator starts, which creates its counters.
            crate::cmd::http::recorder();
        }
        let data = args.data.clone();
        let server = tokio::spawn(async move {
            serve_on(
                lock,
                listener,
                &data,
                config,
                async move {
                let _ = server_stop.changed().await;
            })
            .await
        });
        let mut workers = Vec::new();
        for _ in 0..n_workers {
            let cfg = granflux_worker::WorkerConfig {
                coordinator: url.clone(),
                slots: 1,
                chunk_samples: granflux_worker::DEFAULT_CHUNK_SAMPLES,
                idle_timeout: None,
                hostname: hostname(),
                token: None,
                ca_cert: None,
                checkpoint_interval: Some(granflux_worker::DEFAULT_CHECKPOINT_INTERVAL),
                fault_alter_sample: false,
            };
            workers.push(tokio::spawn(granflux_worker::run_worker(cfg, stop_rx.clone())));
        }
        if let Some(listen) = &args.http {
            let grpc = url.trim_start_matches("http://").parse()?;
            let http = crate::cmd::http::Http {
                listen,
                address_file: None,
                grpc,
                tls_cert: None,
                token: None,
                allow_no_token: false,
                data_dir: args.data.clone(),
            };
            crate::cmd::http::start(http).await?;
        }
        let mut client = connect_with(&url, None, None).await?;
        if *interrupted.borrow() {
            let _ = stop_tx.send(true);
            for w in workers {
                let _ = w.await;
            }
            let _ = server.await;
            return Err(Interrupted("interrupted before the sweep was submitted; nothing was stored".into()).into());
        }
        let reply = submit_text(&mut client, text, &args.sweep, args.force).await?;
        if args.json {
            let mut v = submitted_json(&reply);
            v["data"] = json!(args.data);
            v["coordinator"] = json!(url);
            println!("{v}");
        } else {
            eprintln!(
                "sweep {} ({}): {} points, {} jobs ({} reused from stored identical jobs) on {n_workers} local workers; data in {}; coordinator at {url} (status, pull, cancel)",
                reply.sweep_id, printable(&reply.name), reply.points, reply.jobs, reply.reused, args.data.display()
            );
        }
        // Ctrl-C cancels the sweep (its finished runs are analysed and kept:
        // running the same file again reuses them) and stops.
        let mut watcher = client.clone();
        let followed = if *interrupted.borrow_and_update() {
            None
        } else {
            tokio::select! {
                last = follow(&mut watcher, reply.sweep_id, args.json, OnLoss::Fail) => Some(last?),
                _ = interrupted.changed() => None,
            }
        };
        let last = match followed {
            Some(last) => last,
            None => {
                let s = client
                    .cancel_sweep(pb::CancelSweepRequest { sweep_id: reply.sweep_id })
                    .await
                    .map_err(status_err)?
                    .into_inner();
                let _ = stop_tx.send(true);
                for w in workers {
                    let _ = w.await;
                }
                let _ = server.await;
                eprintln!("{}", times.line());
                return Err(Interrupted(format!(
                    "interrupted: sweep {} cancelled ({} jobs done and kept, {} cancelled, {} of {} points analysed); \
                     running the same sweep file again with --data {} reuses the finished runs",
                    s.sweep_id,
                    s.jobs_done,
                    s.jobs_cancelled,
                    s.points_analyzed,
                    s.points_total,
                    args.data.display()
                ))
                .into());
            }
        };
        let points = table_rows(pull_bytes(&mut client, reply.sweep_id, "points").await?)?;
        let extrapolations = table_rows(pull_bytes(&mut client, reply.sweep_id, "extrapolations").await?)?;
        let _ = stop_tx.send(true);
        for w in workers {
            let _ = w.await;
        }
        let _ = server.await;
        if args.json {
            let (wall_seconds, cpu_seconds) = times.seconds();
            println!("{}", json!({"sweep_id": reply.sweep_id, "state": last.state().label(), "points": points, "extrapolations": extrapolations, "wall_seconds": wall_seconds, "cpu_seconds": cpu_seconds}));
        } else {
            print_results(&points, &extrapolations);
            eprintln!(
                "results stay in {}; print them again with `granflux results {}`, tables with `granflux pull {} --data {} --table points --out points.parquet` (or .csv)",
                args.data.display(),
                args.data.display(),
                reply.sweep_id,
                args.data.display()
            );
            eprintln!("{}", times.line());
        }
        finished_ok(&last)
    })
}

/// The wall and CPU time of the whole run (the coordinator's, the local
/// workers' engines and the analyses: one process).
struct Times {
    wall: std::time::Instant,
    cpu: Option<f64>,
}

impl Times {
    fn start() -> Self {
        Times { wall: std::time::Instant::now(), cpu: cpu_seconds() }
    }

    /// Wall seconds, and CPU seconds where the system says (Linux).
    fn seconds(&self) -> (f64, Option<f64>) {
        (self.wall.elapsed().as_secs_f64(), cpu_seconds().zip(self.cpu).map(|(now, then)| now - then))
    }

    /// `run: 12.3 s wall, 22.1 s CPU`.
    fn line(&self) -> String {
        match self.seconds() {
            (wall, Some(cpu)) => format!("run: {wall:.1} s wall, {cpu:.1} s CPU"),
            (wall, None) => format!("run: {wall:.1} s wall (CPU time unknown on this system)"),
        }
    }
}

/// This process's user and system CPU seconds so far.
fn cpu_seconds() -> Option<f64> {
    granflux_dashboard::prom::ProcessStats::read().cpu_seconds
}
