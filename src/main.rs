//! `granflux`: the single user-facing binary. Parsing, wiring and printing
//! only; the physics lives in `granflux-engine` and `granflux-analysis`.

mod cmd;
mod out;
mod usage;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// Distributed ensemble runner for granular fluctuating hydrodynamics.
///
/// All times are in units of the mean free time t* = lambda0 / v_th.
#[derive(Debug, Parser)]
#[command(name = "granflux", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Kinetic-theory numbers for one (alpha, N, density).
    #[command(allow_negative_numbers = true)]
    Theory(cmd::theory::TheoryArgs),
    /// Run one simulation (MD or DSMC) and write its time series.
    #[command(allow_negative_numbers = true)]
    Simulate(cmd::simulate::SimulateArgs),
    /// Correlation, fit, nu~ and c with error bars from runs of one point.
    Analyze(cmd::analyze::AnalyzeArgs),
    /// N -> infinity extrapolation of nu~ and nu~' and c_inf.
    Extrapolate(cmd::extrapolate::ExtrapolateArgs),
    /// The k -> 0 limit of c, nu~ and nu~' over (N, shell) points, with its model error.
    Klimit(cmd::klimit::KlimitArgs),
    /// Run a whole sweep on this machine: embedded coordinator plus local workers.
    Run(cmd::run::RunArgs),
    /// Serve sweeps to workers and clients over gRPC.
    Coordinator(cmd::coordinator::CoordinatorArgs),
    /// Lease jobs from a coordinator and run them.
    Worker(cmd::worker::WorkerArgs),
    /// Submit a sweep file to a coordinator.
    Submit(cmd::submit::SubmitArgs),
    /// Follow a sweep's progress until it ends.
    Watch(cmd::watch::WatchArgs),
    /// Show one sweep or all.
    Status(cmd::status::StatusArgs),
    /// Cancel a sweep's unfinished jobs.
    Cancel(cmd::cancel::CancelArgs),
    /// Queue a sweep's failed jobs again (attempt counts reset).
    Retry(cmd::retry::RetryArgs),
    /// Write aggregated tables of a sweep as Parquet or CSV (from a coordinator or a data directory).
    Pull(cmd::pull::PullArgs),
    /// Print a sweep's results (points and extrapolations) from a data directory, without a server.
    Results(cmd::results::ResultsArgs),
    /// List a coordinator's live workers (host, slots, running jobs, last call).
    Workers(cmd::workers::WorkersArgs),
    /// Draw the paper's figures (PNG, SVG, PDF) from a data directory's tables or pulled table files.
    Figures(cmd::figures::FiguresArgs),
    /// Place workers through a cluster scheduler while jobs are queued.
    #[command(subcommand)]
    Alloc(cmd::alloc::AllocCommand),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Theory(args) => cmd::theory::run(args),
        Command::Simulate(args) => cmd::simulate::run(args),
        Command::Analyze(args) => cmd::analyze::run(args),
        Command::Extrapolate(args) => cmd::extrapolate::run(args),
        Command::Klimit(args) => cmd::klimit::run(args),
        Command::Run(args) => cmd::run::run(args),
        Command::Coordinator(args) => cmd::coordinator::coordinator(args),
        Command::Worker(args) => cmd::worker::worker(args),
        Command::Submit(args) => cmd::submit::submit(args),
        Command::Watch(args) => cmd::watch::watch(args),
        Command::Status(args) => cmd::status::status(args),
        Command::Cancel(args) => cmd::cancel::cancel(args),
        Command::Retry(args) => cmd::retry::retry(args),
        Command::Pull(args) => cmd::pull::pull(args),
        Command::Results(args) => cmd::results::results(args),
        Command::Workers(args) => cmd::workers::run(args),
        Command::Figures(args) => cmd::figures::run(args),
        Command::Alloc(args) => cmd::alloc::run(args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => usage::report(&err),
    }
}
