//! `granflux klimit`: the limit k -> 0 of c, nu~ and nu~' over every
//! (N, shell) point of a series (`granflux_analysis::klimit`: three forms,
//! chosen by leave-one-out, with the model error of the forms that pass).
//!
//! Input: what `granflux extrapolate` reads (`analyze --json` lines, for
//! example one per shell from `analyze --shell S --json`), each point with
//! its `k_tilde` and the route's c, nu~ and nu~' with errors. Points are
//! grouped into series as `extrapolate` groups them.

use std::collections::BTreeMap;
use std::path::PathBuf;

use granflux_analysis::klimit::{KLimit, KLimitRecord, KPoint, k_limit};
use serde_json::{Value, json};

use crate::cmd::extrapolate::{AmplitudeArg, Point, is_parquet, read_json, read_parquet};
use crate::usage::usage;
// Quiet on a closed pipe (`| head`) instead of a panic (src/out.rs).
use crate::outln as println;

/// Arguments of `granflux klimit`.
#[derive(Debug, clap::Args)]
pub(crate) struct KlimitArgs {
    /// Points: JSON (`analyze --json` lines, or an array) or Parquet tables of fits.
    #[arg(required = true)]
    files: Vec<PathBuf>,
    /// Points with k~^2 above this are left out (units of k~^2 = (|k| lambda0)^2).
    #[arg(long, default_value_t = granflux_analysis::klimit::DEFAULT_K2_MAX)]
    k2_max: f64,
    /// Which route (default: the one each point records in `estimator`, the plain columns):
    /// weighted, raw, paper or integral.
    #[arg(long, value_enum)]
    amplitude: Option<AmplitudeArg>,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    json: bool,
}

/// A limit as `granflux klimit --json` prints it (also `results --json`).
pub(crate) fn limit_json(l: &KLimit) -> Value {
    serde_json::to_value(KLimitRecord::from(l)).expect("a k-limit record serialises")
}

pub(crate) fn run(args: KlimitArgs) -> anyhow::Result<()> {
    if !(args.k2_max.is_finite() && args.k2_max > 0.0) {
        return Err(usage(format!("--k2-max {}: must be a number > 0 (units of k~^2)", args.k2_max)));
    }
    let mut points: Vec<Point> = Vec::new();
    for path in &args.files {
        points.extend(if is_parquet(path) {
            read_parquet(path, args.amplitude)?
        } else {
            read_json(path, args.amplitude)?
        });
    }
    let mut groups: BTreeMap<Vec<(&'static str, String)>, Vec<Point>> = BTreeMap::new();
    for p in points {
        groups.entry(p.group.clone().into_iter().collect()).or_default().push(p);
    }
    if groups.is_empty() {
        return Err(usage("no points in the input files (expected `analyze --json` objects)"));
    }
    let mut out = Vec::new();
    for (key, pts) in groups {
        let mut c_points = Vec::new();
        let (mut nu_points, mut nup_points) = (Vec::new(), Vec::new());
        for p in &pts {
            let k = p.k_tilde.ok_or_else(|| usage(format!("{}: field `k_tilde` is missing", p.source)))?;
            let c = p.c.ok_or_else(|| usage(format!("{}: the route's c and its error are missing", p.source)))?;
            let k2 = k * k;
            // Without N / N_c (older files) the joint (N, k) forms are not fitted.
            let box_ratio = p.n_over_n_critical.unwrap_or(0.0);
            c_points.push(KPoint { k2, value: c.value, err: c.err, box_ratio });
            nu_points.push(KPoint { k2, value: p.size.nu_tilde.value, err: p.size.nu_tilde.err, box_ratio });
            nup_points.push(KPoint {
                k2,
                value: p.size.nu_tilde_prime.value,
                err: p.size.nu_tilde_prime.err,
                box_ratio,
            });
        }
        let fit = |what: &str, pts: &[KPoint]| {
            k_limit(pts, args.k2_max).map_err(|e| usage(format!("series {key:?}: {what}: {e}")))
        };
        let c = fit("c", &c_points)?;
        let nu = fit("nu_tilde", &nu_points)?;
        let nup = fit("nu_tilde_prime", &nup_points)?;
        let series: serde_json::Map<String, Value> = key.iter().map(|(k, v)| (k.to_string(), json!(v))).collect();
        let used: Vec<Value> = pts
            .iter()
            .filter(|p| p.k_tilde.is_some_and(|k| k * k <= args.k2_max))
            .map(|p| json!({"source": p.source, "n": p.n, "shell": p.shell, "k2": p.k_tilde.map(|k| k * k)}))
            .collect();
        out.push(json!({
            "series": series,
            "route": key.iter().find(|(k, _)| *k == "route").map(|(_, v)| v.clone()),
            "points": used,
            "c_inf": limit_json(&c),
            "nu_tilde_inf": limit_json(&nu),
            "nu_tilde_prime_inf": limit_json(&nup),
        }));
    }
    if args.json {
        println!("{}", json!({ "series": out }));
        return Ok(());
    }
    for s in &out {
        println!(
            "series {}  (route {}, {} points below k~^2 = {})",
            s["series"],
            s["route"],
            s["points"].as_array().map_or(0, Vec::len),
            args.k2_max
        );
        for q in ["c_inf", "nu_tilde_inf", "nu_tilde_prime_inf"] {
            let l = &s[q];
            println!(
                "  {q:<20} {:.5} +- {:.5} total ({:.5} stat, {:.5} model; {} chosen{})",
                l["value"].as_f64().unwrap_or(f64::NAN),
                l["total_err"].as_f64().unwrap_or(f64::NAN),
                l["stat_err"].as_f64().unwrap_or(f64::NAN),
                l["model_err"].as_f64().unwrap_or(f64::NAN),
                l["chosen"].as_str().unwrap_or("?"),
                if l["none_passed"].as_bool() == Some(true) { "; no form passes chi^2" } else { "" }
            );
            for m in l["models"].as_array().into_iter().flatten() {
                println!(
                    "      {:<14} {:.5} +- {:.5}  chi2 {:.2}/{}  p {:.3}  cv {:.2}",
                    m["model"].as_str().unwrap_or("?"),
                    m["intercept"].as_f64().unwrap_or(f64::NAN),
                    m["intercept_err"].as_f64().unwrap_or(f64::NAN),
                    m["chi2"].as_f64().unwrap_or(f64::NAN),
                    m["dof"],
                    m["p_value"].as_f64().unwrap_or(f64::NAN),
                    m["cv_score"].as_f64().unwrap_or(f64::NAN)
                );
            }
        }
    }
    Ok(())
}
