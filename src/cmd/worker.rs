//! `granflux worker`: leases jobs from a coordinator and runs them.

use std::path::PathBuf;
use std::time::Duration;

use granflux_proto::auth::Token;

use crate::cmd::client::{Conn, cores, hostname, runtime};
use crate::cmd::logs::{self, LogArgs, StopSignal};
use crate::usage::usage;

/// The longest duration a worker flag takes (30 days): beyond it a value
/// is a mistake (and 1e300 s is no `Duration` at all).
const MAX_SECONDS: f64 = 2_592_000.0;

/// Arguments of `granflux worker`.
#[derive(Debug, clap::Args)]
pub(crate) struct WorkerArgs {
    #[command(flatten)]
    conn: Conn,
    /// File holding the worker token, when the coordinator has one apart
    /// from the user token (default: $GRANFLUX_WORKER_TOKEN, if set; else
    /// the --token-file token).
    #[arg(long, env = "GRANFLUX_WORKER_TOKEN_FILE")]
    worker_token_file: Option<PathBuf>,
    /// Jobs run at once (default: the number of cores).
    #[arg(long)]
    slots: Option<usize>,
    /// Exit after this many seconds without work (default: never).
    #[arg(long)]
    idle_timeout: Option<f64>,
    /// Samples per streamed chunk.
    #[arg(long, default_value_t = granflux_worker::DEFAULT_CHUNK_SAMPLES)]
    chunk_samples: usize,
    /// Seconds between the engine checkpoints sent with chunks (a re-leased
    /// job resumes from its last one); 0 sends one with every chunk.
    #[arg(long, default_value_t = granflux_worker::DEFAULT_CHECKPOINT_INTERVAL.as_secs_f64())]
    checkpoint_interval: f64,
    #[command(flatten)]
    log: LogArgs,
    /// Test-only fault: flip one bit of one sample of every job before it
    /// is digested and sent (the spot-check tests' altered worker).
    #[arg(long, hide = true)]
    fault_alter_sample: bool,
}

pub(crate) fn worker(args: WorkerArgs) -> anyhow::Result<()> {
    logs::init("info", args.log.log_format)?;
    let slots = args.slots.unwrap_or_else(cores);
    if slots == 0 || slots > granflux_proto::wire::MAX_WORKER_SLOTS as usize {
        return Err(usage(format!(
            "--slots {slots}: must be 1 to {} (run several workers on a bigger node)",
            granflux_proto::wire::MAX_WORKER_SLOTS
        )));
    }
    if args.chunk_samples == 0 || args.chunk_samples > granflux_proto::wire::MAX_CHUNK_SAMPLES {
        return Err(usage(format!(
            "--chunk-samples {}: must be in [1, {}]",
            args.chunk_samples,
            granflux_proto::wire::MAX_CHUNK_SAMPLES
        )));
    }
    if !(args.checkpoint_interval.is_finite() && (0.0..=MAX_SECONDS).contains(&args.checkpoint_interval)) {
        return Err(usage(format!(
            "--checkpoint-interval {}: must be 0 to {MAX_SECONDS} seconds",
            args.checkpoint_interval
        )));
    }
    if let Some(t) = args.idle_timeout
        && !(t.is_finite() && (0.0..=MAX_SECONDS).contains(&t))
    {
        return Err(usage(format!("--idle-timeout {t}: must be 0 to {MAX_SECONDS} seconds")));
    }
    let cfg = granflux_worker::WorkerConfig {
        coordinator: args.conn.coordinator.clone(),
        slots,
        chunk_samples: args.chunk_samples,
        idle_timeout: args.idle_timeout.map(Duration::from_secs_f64),
        hostname: hostname(),
        // The worker token when there is one, else the one token.
        token: match Token::worker_from_file_or_env(args.worker_token_file.as_deref())
            .map_err(|e| usage(e.to_string()))?
        {
            Some(t) => Some(t),
            None => args.conn.token()?,
        },
        ca_cert: args.conn.ca()?,
        checkpoint_interval: Some(Duration::from_secs_f64(args.checkpoint_interval)),
        fault_alter_sample: args.fault_alter_sample,
    };
    runtime()?.block_on(async move {
        // Ctrl-C: lease nothing more, finish the running jobs. SIGTERM (a
        // cluster's preemption): stop the running jobs at their next
        // checkpoint and hand them back, not counted as attempts.
        let (tx, rx) = tokio::sync::watch::channel(false);
        let hand_back = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let stop = logs::stop_signal(|signal| match signal {
            StopSignal::Interrupt => "leasing nothing more; finishing the running jobs, then exiting".into(),
            StopSignal::Terminate => {
                "stopping the running jobs at their next checkpoint and handing them back (not counted as \
                 attempts), then exiting"
                    .into()
            }
        })?;
        let flag = hand_back.clone();
        tokio::spawn(async move {
            if stop.await == StopSignal::Terminate {
                flag.store(true, std::sync::atomic::Ordering::Relaxed);
            }
            let _ = tx.send(true);
        });
        let report = granflux_worker::run_worker_handing_back(cfg, rx, hand_back)
            .await
            .map_err(|e| usage(format!("--coordinator {}: {e}", args.conn.coordinator)))?;
        eprintln!("worker done: {} jobs completed, {} failed", report.jobs_done, report.jobs_failed);
        Ok(())
    })
}
