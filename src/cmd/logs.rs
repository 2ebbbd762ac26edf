//! Logs of the long-running commands (`coordinator`, `worker`, `run`):
//! tracing to stderr, filtered by `GRANFLUX_LOG` (an `EnvFilter` directive
//! such as `info` or `granflux_coordinator=debug,warn`), as text or one JSON
//! object per line, with ANSI colours only when stderr is a terminal.

use std::io::IsTerminal;

/// `--log-format`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub(crate) enum LogFormat {
    /// One human-readable line per event.
    Text,
    /// One JSON object per event (timestamp, level, target, fields).
    Json,
}

/// The logging flags of a long-running command.
#[derive(Debug, Clone, clap::Args)]
pub(crate) struct LogArgs {
    /// Log lines as text or as one JSON object per line (to stderr; the
    /// level comes from GRANFLUX_LOG, e.g. `debug` or `warn`).
    #[arg(long, value_enum, default_value = "text")]
    pub(crate) log_format: LogFormat,
}

/// The environment variable holding the log filter.
pub(crate) const LOG_VAR: &str = "GRANFLUX_LOG";

/// Starts logging at `default_level` unless `GRANFLUX_LOG` says otherwise.
/// A malformed `GRANFLUX_LOG` is bad input, named with what is allowed.
pub(crate) fn init(default_level: &str, format: LogFormat) -> anyhow::Result<()> {
    let filter = match std::env::var(LOG_VAR) {
        Ok(v) if !v.trim().is_empty() => tracing_subscriber::EnvFilter::try_new(&v).map_err(|e| {
            crate::usage::usage(format!(
                "{LOG_VAR}={v}: not a log filter ({e}); use a level (error, warn, info, debug, trace) or \
                 directives such as granflux_coordinator=debug,warn"
            ))
        })?,
        _ => tracing_subscriber::EnvFilter::new(default_level),
    };
    let builder = tracing_subscriber::fmt().with_env_filter(filter).with_writer(std::io::stderr);
    // A second init in one process (tests) keeps the first subscriber.
    let _ = match format {
        LogFormat::Text => builder.with_ansi(std::io::stderr().is_terminal()).try_init(),
        LogFormat::Json => builder.json().with_ansi(false).try_init(),
    };
    Ok(())
}

/// A signal asking a long-running command to stop.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum StopSignal {
    /// SIGINT (Ctrl-C).
    Interrupt,
    /// SIGTERM (`kill`, systemd, a cluster's preemption).
    Terminate,
}

impl StopSignal {
    /// The signal's name.
    pub(crate) fn name(self) -> &'static str {
        match self {
            StopSignal::Interrupt => "SIGINT",
            StopSignal::Terminate => "SIGTERM",
        }
    }
}

/// Installs the SIGTERM handler now (a SIGTERM before it would end the
/// process unlogged) and returns a future that waits for SIGINT or
/// SIGTERM and logs, at info, which came and what `what_next` says the
/// command does about it.
pub(crate) fn stop_signal(
    what_next: impl Fn(StopSignal) -> String + Send + 'static,
) -> anyhow::Result<impl std::future::Future<Output = StopSignal> + Send + 'static> {
    use anyhow::Context;
    let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())
        .context("installing the SIGTERM handler")?;
    Ok(async move {
        let signal = tokio::select! {
            _ = tokio::signal::ctrl_c() => StopSignal::Interrupt,
            _ = term.recv() => StopSignal::Terminate,
        };
        tracing::info!("{} received: {}", signal.name(), what_next(signal));
        signal
    })
}
