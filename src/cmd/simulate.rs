//! `granflux simulate`: one run of one engine, written as a Parquet time
//! series (see `granflux-format`) and summarised on stdout.

use std::io::IsTerminal;
use std::ops::ControlFlow;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use granflux_analysis::theory::Theory;
use granflux_engine::dsmc::CollisionScheme;
use granflux_engine::{Engine, EngineError, Sample};
use granflux_format::{AnyEngine, AnyStats, DsmcParams, EngineChoice, EngineTuning, RunSpec, TimeSeriesWriter};
use indicatif::{ProgressBar, ProgressStyle};
use serde_json::{Value, json};

use crate::cmd::theory::{check_alpha, check_density};
use crate::usage::usage;
// Quiet on a closed pipe (`| head`) instead of a panic (src/out.rs).
use crate::outln as println;

/// Which simulation method.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub(crate) enum EngineKind {
    /// Event-driven molecular dynamics (deterministic reference).
    Md,
    /// Direct simulation Monte Carlo with f fictive copies and M x M cells.
    Dsmc,
}

/// Arguments of `granflux simulate`. Times are in units of t* = lambda0 / v_th.
#[derive(Debug, Clone, clap::Args)]
pub(crate) struct SimulateArgs {
    /// Simulation method.
    #[arg(long, value_enum)]
    pub(crate) engine: EngineKind,
    /// Restitution coefficient alpha, in (0, 1].
    #[arg(long)]
    pub(crate) alpha: f64,
    /// Number of (real) particles N.
    #[arg(long)]
    pub(crate) n: usize,
    /// Area density n sigma^2.
    #[arg(long, default_value_t = 0.01)]
    pub(crate) density: f64,
    /// Length of the measurement, in t*.
    #[arg(long)]
    pub(crate) tau: f64,
    /// Seed of the initial state (and of DSMC's collisions).
    #[arg(long, default_value_t = 1)]
    pub(crate) seed: u64,
    /// Sampling interval, in t*.
    #[arg(long, default_value_t = 0.1)]
    pub(crate) sample_interval: f64,
    /// Relaxation before measuring, in collisions per particle.
    #[arg(long, default_value_t = 50.0)]
    pub(crate) relax: f64,
    /// Sample every wavevector with m^2 + n^2 <= SHELLS (1..=18; default:
    /// the sweeps' default).
    #[arg(long)]
    pub(crate) shells: Option<u32>,
    /// Parquet file for the time series (written atomically).
    #[arg(long)]
    pub(crate) out: Option<PathBuf>,
    /// Print one JSON object instead of a readable summary.
    #[arg(long)]
    pub(crate) json: bool,
    /// Run even if the box exceeds the critical size for shear stability.
    #[arg(long)]
    pub(crate) allow_unstable: bool,
    /// MD: mean disks per cell of the cell list (a cost knob; no effect on results).
    #[arg(long, default_value_t = granflux_engine::md::DEFAULT_CELL_OCCUPANCY)]
    pub(crate) cell_occupancy: f64,
    /// MD: how a collision's two disks re-predict, `separate` or `shared`
    /// (a cost knob: the same predictions; the engine's default if absent).
    #[arg(long)]
    pub(crate) collision_rescan: Option<granflux_engine::md::CollisionRescan>,
    /// DSMC: fictive particles per real particle (f >= 1).
    #[arg(long)]
    pub(crate) f: Option<f64>,
    /// DSMC: cells per side M (m_c = M^2 cells).
    #[arg(long)]
    pub(crate) cells: Option<usize>,
    /// DSMC: time step, in t*.
    #[arg(long)]
    pub(crate) dt: Option<f64>,
    /// DSMC: how the number of collisions per cell is fixed.
    #[arg(long, default_value = "paper")]
    pub(crate) collisions: String,
    /// DSMC: accept a time step with more than 0.1 expected collisions per particle.
    #[arg(long)]
    pub(crate) force: bool,
}

/// Git revision the binary was built from.
pub(crate) const GIT_REVISION: &str = env!("GRANFLUX_GIT_REVISION");

/// Maps an engine validation error to a usage error naming the flag.
fn engine_usage(err: EngineError) -> anyhow::Error {
    match &err {
        EngineError::InvalidParameter { name, value, allowed } => usage(format!("--{name} {value}: {allowed}")),
        EngineError::PlacementFailed { .. } => usage(err.to_string()),
        EngineError::Numerical { .. } | EngineError::Collapse { .. } => anyhow::Error::new(err),
    }
}

/// The run specification the flags describe (validated by the caller).
pub(crate) fn spec_of(args: &SimulateArgs) -> anyhow::Result<RunSpec> {
    let engine = match args.engine {
        EngineKind::Md => {
            for (flag, given) in
                [("--f", args.f.is_some()), ("--cells", args.cells.is_some()), ("--dt", args.dt.is_some())]
            {
                if given {
                    return Err(usage(format!("{flag}: only applies to --engine dsmc")));
                }
            }
            EngineChoice::Md
        }
        EngineKind::Dsmc => {
            let need = |flag: &str| usage(format!("{flag}: required with --engine dsmc"));
            let scheme: CollisionScheme = args
                .collisions
                .parse()
                .map_err(|_| usage(format!("--collisions {}: must be paper or ntc", args.collisions)))?;
            EngineChoice::Dsmc(DsmcParams {
                f: args.f.ok_or_else(|| need("--f"))?,
                cells: args.cells.ok_or_else(|| need("--cells"))?,
                dt: args.dt.ok_or_else(|| need("--dt"))?,
                scheme,
                force: args.force,
            })
        }
    };
    Ok(RunSpec {
        engine,
        alpha: args.alpha,
        n: args.n,
        density: args.density,
        tau: args.tau,
        sample_interval: args.sample_interval,
        relax: args.relax,
        seed: args.seed,
        shells: match args.shells {
            None => granflux_format::DEFAULT_SHELLS,
            Some(s) => granflux_engine::Shells::new(s).map_err(|_| {
                usage(format!("--shells {s}: must be an integer in 1..={}", granflux_engine::MAX_SHELL))
            })?,
        },
    })
}

pub(crate) fn run(args: SimulateArgs) -> anyhow::Result<()> {
    check_alpha(args.alpha)?;
    check_density(args.density)?;
    if args.n < 2 {
        return Err(usage(format!("--n {}: must be at least 2", args.n)));
    }
    let spec = spec_of(&args)?;
    spec.validate(args.allow_unstable).map_err(|e| match &e {
        EngineError::InvalidParameter { name: "n", value, allowed } if allowed.contains("shear stability") => {
            usage(format!("--n {value}: {allowed} (--allow-unstable)"))
        }
        _ => engine_usage(e),
    })?;
    let theory = Theory::new(args.alpha, args.n, args.density);
    let plan = spec.plan();
    let meta = spec.metadata(GIT_REVISION);
    // The same construction as a coordinator job's, plus the cost knobs.
    let tuning =
        EngineTuning { md_cell_occupancy: Some(args.cell_occupancy), md_collision_rescan: args.collision_rescan };
    let mut engine = spec.build_engine_tuned(&tuning).map_err(engine_usage)?;
    for w in spec.warnings() {
        eprintln!("warning: {w}");
    }

    // Open the output first: an unwritable path fails before any work.
    let mut writer = match &args.out {
        Some(path) => Some(
            TimeSeriesWriter::create(path, &meta)
                .map_err(|e| usage(format!("--out {}: cannot write there ({e})", path.display())))?,
        ),
        None => None,
    };

    let progress = if !args.json && std::io::stderr().is_terminal() {
        let bar = ProgressBar::new(plan.n_samples());
        bar.set_style(
            ProgressStyle::with_template("{spinner} {elapsed_precise} [{bar:40}] {pos}/{len} samples, ETA {eta}")
                .expect("valid template")
                .progress_chars("=> "),
        );
        bar
    } else {
        ProgressBar::hidden()
    };

    let started = Instant::now();
    let mut temperatures = Vec::with_capacity(plan.n_samples() as usize);
    let mut write_error = None;
    let mut observer = |s: &Sample| {
        temperatures.push(s.temperature);
        progress.inc(1);
        if let Some(w) = writer.as_mut()
            && let Err(e) = w.push(s)
        {
            write_error = Some(e);
            return ControlFlow::Break(());
        }
        ControlFlow::Continue(())
    };
    // Relax first, so the engine's counters over the measurement alone can
    // be taken (`run` would relax the same way).
    granflux_engine::relax(&mut engine, &plan).context("simulation failed")?;
    let at_measurement = engine.stats();
    // Rates are of the measured phase alone (relaxation excluded).
    let measure_started = Instant::now();
    let summary = granflux_engine::run(&mut engine, &plan, &mut observer).context("simulation failed")?;
    let measure_wall = measure_started.elapsed().as_secs_f64();
    progress.finish_and_clear();
    if let Some(e) = write_error {
        return Err(anyhow::Error::new(e).context("writing the time series failed"));
    }
    let out_path = match writer {
        Some(w) => Some(w.finish().context("finishing the time series failed")?),
        None => None,
    };
    let wall = started.elapsed().as_secs_f64();

    let (t_mean, t_err) = mean_and_batch_error(&temperatures, 20);
    let n_simulated = match &engine {
        AnyEngine::Md(e) => e.n_particles(),
        AnyEngine::Dsmc(e) => e.n_fictive(),
    } as f64;
    let collisions_pp = 2.0 * summary.collisions as f64 / n_simulated;
    let measured_tau = summary.samples.saturating_sub(1) as f64 * args.sample_interval;
    let mut out = json!({
        "engine": spec.engine.as_str(),
        "alpha": args.alpha,
        "n": args.n,
        "density": args.density,
        "seed": args.seed,
        "tau": args.tau,
        "sample_interval": args.sample_interval,
        "relax": args.relax,
        "tau_relax": summary.tau_relax,
        "omega0": theory.omega0,
        "samples": summary.samples,
        "collisions": summary.collisions,
        "collisions_per_particle": collisions_pp,
        "collision_frequency": if measured_tau > 0.0 { collisions_pp / measured_tau } else { 0.0 },
        "wall_seconds": wall,
        "measure_wall_seconds": measure_wall,
        "collisions_per_second": summary.collisions as f64 / measure_wall,
        "temperature_mean": t_mean,
        "temperature_mean_err": t_err,
        "momentum_max": summary.momentum_max,
        "overlaps": engine.overlaps(),
        "n_over_n_critical": args.n as f64 / theory.n_critical,
        "out": out_path.as_ref().map(|p| p.display().to_string()),
        "git_revision": GIT_REVISION,
        "engine_version": granflux_engine::ENGINE_VERSION,
    });
    let extra = match (&engine, spec.engine.dsmc()) {
        (AnyEngine::Dsmc(e), Some(d)) => {
            let st = match at_measurement {
                AnyStats::Dsmc(start) => e.stats().since(&start),
                AnyStats::Md(_) => e.stats(),
            };
            json!({
                "f": d.f,
                "f_effective": e.effective_f(),
                "cells": d.cells,
                "dt": d.dt,
                "collisions_scheme": d.scheme.as_str(),
                "fictive_per_cell": e.config().fictive_per_cell(),
                "particle_steps_per_second": st.particle_steps as f64 / measure_wall,
                "collision_frequency": st.collision_frequency(),
                "collision_frequency_kinetic": st.kinetic_collision_frequency(),
                "collision_frequency_ratio": st.collision_frequency_ratio(),
                "acceptance_bound_raises": st.acceptance_bound_raises,
                "candidate_cap_hits": st.candidate_cap_hits,
            })
        }
        (AnyEngine::Md(e), _) => {
            let st = e.stats();
            json!({
                "cells_per_side": e.cells_per_side(),
                "crossings": st.crossings,
                "stale_events": st.stale_events,
            })
        }
        _ => json!({}),
    };
    if let (Value::Object(o), Value::Object(e)) = (&mut out, extra) {
        o.extend(e);
    }
    if args.json {
        println!("{out}");
    } else {
        print_summary(&out);
    }
    Ok(())
}

/// Mean and the standard error from `n_batches` batch means (samples are
/// correlated; batches much longer than the correlation time make the batch
/// means nearly independent).
pub(crate) fn mean_and_batch_error(x: &[f64], n_batches: usize) -> (f64, f64) {
    if x.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let mean = x.iter().sum::<f64>() / x.len() as f64;
    let len = x.len() / n_batches;
    if len == 0 {
        return (mean, f64::NAN);
    }
    let means: Vec<f64> = x.chunks_exact(len).take(n_batches).map(|c| c.iter().sum::<f64>() / len as f64).collect();
    let m = means.iter().sum::<f64>() / means.len() as f64;
    let var = means.iter().map(|b| (b - m) * (b - m)).sum::<f64>() / (means.len() - 1) as f64;
    (mean, (var / means.len() as f64).sqrt())
}

fn print_summary(v: &Value) {
    let g = |k: &str| v.get(k).cloned().unwrap_or(Value::Null);
    println!(
        "{} alpha={} N={} density={} seed={}: {} samples over tau = {} t* (after relaxing to tau = {:.3} t*)",
        g("engine").as_str().unwrap_or("?"),
        g("alpha"),
        g("n"),
        g("density"),
        g("seed"),
        g("samples"),
        g("tau"),
        g("tau_relax").as_f64().unwrap_or(f64::NAN)
    );
    println!(
        "  T_g/T0 = {:.5} +- {:.5}   collisions = {} ({:.2} per particle)",
        g("temperature_mean").as_f64().unwrap_or(f64::NAN),
        g("temperature_mean_err").as_f64().unwrap_or(f64::NAN),
        g("collisions"),
        g("collisions_per_particle").as_f64().unwrap_or(f64::NAN)
    );
    println!(
        "  wall {:.2} s, {:.3e} collisions/s, max |momentum|/N = {:.2e}, overlaps = {}",
        g("wall_seconds").as_f64().unwrap_or(f64::NAN),
        g("collisions_per_second").as_f64().unwrap_or(f64::NAN),
        g("momentum_max").as_f64().unwrap_or(f64::NAN),
        g("overlaps")
    );
    if let Some(out) = g("out").as_str() {
        println!("  time series: {out}");
    }
}
