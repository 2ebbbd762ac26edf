//! `granflux theory`: the kinetic-theory numbers of docs/physics.md section 6.

use granflux_analysis::theory::Theory;
use serde_json::json;

use crate::usage::usage;
// Quiet on a closed pipe (`| head`) instead of a panic (src/out.rs).
use crate::outln as println;

/// Arguments of `granflux theory`.
#[derive(Debug, clap::Args)]
pub(crate) struct TheoryArgs {
    /// Restitution coefficient alpha, in (0, 1].
    #[arg(long)]
    alpha: f64,
    /// Number of particles N (sets k~ and the stability verdict).
    #[arg(long, default_value_t = 1000)]
    n: usize,
    /// Area density n sigma^2.
    #[arg(long, default_value_t = 0.01)]
    density: f64,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    json: bool,
}

pub(crate) fn run(args: TheoryArgs) -> anyhow::Result<()> {
    check_alpha(args.alpha)?;
    check_density(args.density)?;
    if args.n < 2 {
        return Err(usage(format!("--n {}: must be at least 2", args.n)));
    }
    let t = Theory::new(args.alpha, args.n, args.density);
    let value = json!({
        "alpha": t.alpha,
        "n": t.n_particles,
        "density": t.density,
        "a2": t.a2,
        "zeta_h": t.zeta_h,
        "omega0": t.omega0,
        "eta_star": t.eta_star,
        "eta_star_modified": t.eta_star_modified,
        "nu_tilde_theory": t.nu_tilde_theory,
        "nu_tilde_theory_modified": t.nu_tilde_theory_modified,
        "k_tilde": t.k_tilde,
        "n_critical": if t.n_critical.is_finite() { json!(t.n_critical) } else { json!(null) },
        "n_over_n_critical": t.n_particles as f64 / t.n_critical,
        "decay_rate": t.decay_rate,
        "stable": t.stable,
        "c_theory": t.c_theory,
        "c_theory_white": t.c_theory_white,
        "units": "rates in v_th/lambda0 (1/t*), k_tilde in 1/lambda0; n_critical null means no instability (alpha = 1)",
    });
    if args.json {
        println!("{value}");
    } else {
        println!("alpha {}  N {}  n sigma^2 {}", t.alpha, t.n_particles, t.density);
        println!("  a2                       {:.6}", t.a2);
        println!("  zeta_H(0)                {:.6}  v_th/lambda0", t.zeta_h);
        println!("  omega0                   {:.6}  v_th/lambda0", t.omega0);
        println!("  eta* (standard Sonine)   {:.6}", t.eta_star);
        println!("  eta* (modified Sonine)   {:.6}", t.eta_star_modified);
        println!("  nu~ theory (standard)    {:.6}", t.nu_tilde_theory);
        println!("  nu~ theory (modified)    {:.6}", t.nu_tilde_theory_modified);
        println!("  k~ = k_m lambda0         {:.6}", t.k_tilde);
        println!("  c (coloured noise, k->0) {:.6}", t.c_theory);
        println!("  c (white noise)          {:.6}", t.c_theory_white);
        if t.n_critical.is_finite() {
            println!(
                "  N_c (shear stability)    {:.1}  (N / N_c = {:.3})",
                t.n_critical,
                t.n_particles as f64 / t.n_critical
            );
        } else {
            println!("  N_c (shear stability)    none (elastic)");
        }
        println!("  transverse mode          {}", if t.stable { "decays (stable)" } else { "grows (UNSTABLE)" });
    }
    Ok(())
}

/// alpha in (0, 1], named as the flag.
pub(crate) fn check_alpha(alpha: f64) -> anyhow::Result<()> {
    if alpha.is_finite() && alpha > 0.0 && alpha <= 1.0 {
        Ok(())
    } else {
        Err(usage(format!("--alpha {alpha}: must be in (0, 1]")))
    }
}

/// density in (0, 0.5], named as the flag.
pub(crate) fn check_density(density: f64) -> anyhow::Result<()> {
    let max = granflux_engine::Density::MAX;
    if density.is_finite() && density > 0.0 && density <= max {
        Ok(())
    } else {
        Err(usage(format!("--density {density}: must be in (0, {max}]")))
    }
}
