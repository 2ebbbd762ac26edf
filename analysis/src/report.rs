//! The result of one point's analysis as users and the coordinator see it:
//! one flat, typed record, serialised with serde at the edges (the `--json`
//! of `granflux analyze`, the analysis column of the coordinator's SQLite
//! store, the points table). Defined once, so the command line and the
//! coordinator cannot drift apart in their field names.
//!
//! Every estimate is a pair `x`, `x_err` (one standard error over the
//! jackknife groups). A value that could not be computed is NaN, which JSON
//! carries as `null` (and reads back as NaN).

use serde::{Deserialize, Deserializer, Serialize};

use crate::jackknife::Estimate;
use crate::pipeline::{AnalysisConfig, ErrorMethod, ModeCheck, PointAnalysis};
use crate::theory::Theory;

/// A size at or above this fraction of the critical size N_c is flagged
/// near the shear instability (docs/physics.md section 6): its mode is slow and
/// strongly enhanced, and finite-N fits are unreliable there.
pub const NEAR_CRITICAL: f64 = 0.8;

/// Reads a number that JSON may hold as `null` (NaN when written).
fn nan_if_null<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

macro_rules! point_report {
    (
        plain { $($(#[$pdoc:meta])* $pname:ident : $pty:ty),* $(,)? }
        numbers { $($(#[$ndoc:meta])* $nname:ident),* $(,)? }
        estimates { $($(#[$edoc:meta])* $ename:ident, $eerr:ident),* $(,)? }
    ) => {
        /// One point's analysis (see the module documentation).
        #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
        pub struct PointReport {
            $($(#[$pdoc])* pub $pname: $pty,)*
            $($(#[$ndoc])* #[serde(deserialize_with = "nan_if_null")] pub $nname: f64,)*
            $(
                $(#[$edoc])* #[serde(deserialize_with = "nan_if_null")] pub $ename: f64,
                #[doc = concat!("One standard error of `", stringify!($ename), "`.")]
                #[serde(deserialize_with = "nan_if_null")] pub $eerr: f64,
            )*
            /// Each mode alone and their correlation, when both are pooled.
            #[serde(flatten, default, skip_serializing_if = "Option::is_none")]
            pub mode_check: Option<ModeCheckReport>,
        }
    };
}

point_report! {
    plain {
        /// Independent runs analysed.
        n_runs: usize,
        /// How the errors were estimated (`jackknife-runs` or `block-jackknife`).
        error_method: String,
        /// Jackknife groups.
        n_groups: usize,
        /// Block length of the block jackknife (t*), none for jackknife over runs.
        block_length_tau: Option<f64>,
        /// The fit window, described.
        fit_window: String,
        /// Lags in the fit.
        fit_points: usize,
        /// Normalisation of W_perp (`t0` or `measured`).
        normalization: String,
        /// Which transverse modes were pooled (`both` or `x`).
        modes: String,
        /// The estimator `c` and `nu~'` of `c_estimator` come from.
        estimator: String,
        /// True when `n_over_n_critical` >= [`NEAR_CRITICAL`].
        near_critical: bool,
        /// What the analysis warns about (short runs, poor fits, near-critical size).
        warnings: Vec<String>,
    }
    numbers {
        /// First lag of the fit (t*).
        fit_first_lag_tau,
        /// Last lag of the fit (t*).
        fit_last_lag_tau,
        /// RMS residual of the fit in ln C.
        fit_residual_rms,
        /// Largest lag of the correlation (t*).
        max_lag_tau,
        /// Covariance of nu~ and nu~' (fitted C(0), the paper's route).
        cov_nu_tilde_nu_tilde_prime,
        /// Covariance of nu~ and nu~' with the raw C(0).
        cov_nu_tilde_nu_tilde_prime_raw,
        /// Covariance of the integral route's nu~ and nu~'.
        cov_nu_tilde_nu_tilde_prime_int,
        /// N / N_c, N_c the critical size of the shear instability (first Sonine).
        n_over_n_critical,
    }
    estimates {
        /// Decay time of C_perp (t*).
        tau0, tau0_err,
        /// C(0) from the fit (the paper's, eq. 2.11).
        c0_fit, c0_fit_err,
        /// C(0) measured at lag zero.
        c0_raw, c0_raw_err,
        /// Reduced viscosity from the decay rate.
        nu_tilde, nu_tilde_err,
        /// FDR-violation coefficient from the fitted C(0) (the paper's).
        c, c_err,
        /// FDR-violation coefficient from the raw C(0).
        c_raw, c_raw_err,
        /// c nu~ (fitted C(0)).
        nu_tilde_prime, nu_tilde_prime_err,
        /// c nu~ (raw C(0)).
        nu_tilde_prime_raw, nu_tilde_prime_raw_err,
        /// Mean granular temperature over T0.
        temperature_mean, temperature_mean_err,
        /// Integrated correlation time (t*).
        tau_int, tau_int_err,
        /// nu~ from the integrated correlation.
        nu_tilde_int, nu_tilde_int_err,
        /// c from the integrated correlation.
        c_int, c_int_err,
        /// c nu~ from the integrated correlation.
        nu_tilde_prime_int, nu_tilde_prime_int_err,
        /// c by the chosen `estimator`.
        c_estimator, c_estimator_err,
        /// nu~ by the chosen `estimator`.
        nu_tilde_estimator, nu_tilde_estimator_err,
    }
}

/// Each mode alone (`_x`, the paper's, and `_y`) and the correlation of the
/// two over the jackknife groups, for nu~, c, c_raw and c_int.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[allow(missing_docs)]
pub struct ModeCheckReport {
    #[serde(deserialize_with = "nan_if_null")]
    pub nu_tilde_x: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub nu_tilde_x_err: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub nu_tilde_y: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub nu_tilde_y_err: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub mode_correlation_nu_tilde: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub c_x: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub c_x_err: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub c_y: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub c_y_err: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub mode_correlation_c: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub c_raw_x: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub c_raw_x_err: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub c_raw_y: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub c_raw_y_err: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub mode_correlation_c_raw: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub c_int_x: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub c_int_x_err: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub c_int_y: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub c_int_y_err: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub mode_correlation_c_int: f64,
}

impl ModeCheckReport {
    /// From the pipeline's mode check, whose arrays follow
    /// [`crate::pipeline::MODE_CHECK_QUANTITIES`] (nu~, c, c_raw, c_int).
    fn new(m: &ModeCheck) -> Self {
        let (x, y, r) = (&m.x, &m.y, &m.correlation);
        ModeCheckReport {
            nu_tilde_x: x[0].value,
            nu_tilde_x_err: x[0].err,
            nu_tilde_y: y[0].value,
            nu_tilde_y_err: y[0].err,
            mode_correlation_nu_tilde: r[0],
            c_x: x[1].value,
            c_x_err: x[1].err,
            c_y: y[1].value,
            c_y_err: y[1].err,
            mode_correlation_c: r[1],
            c_raw_x: x[2].value,
            c_raw_x_err: x[2].err,
            c_raw_y: y[2].value,
            c_raw_y_err: y[2].err,
            mode_correlation_c_raw: r[2],
            c_int_x: x[3].value,
            c_int_x_err: x[3].err,
            c_int_y: y[3].value,
            c_int_y_err: y[3].err,
            mode_correlation_c_int: r[3],
        }
    }
}

impl PointReport {
    /// The report of `a`, analysed with `cfg`, for restitution coefficient
    /// `alpha` (which sets the critical size). The analysis's warnings are
    /// kept, and a near-critical size adds one.
    pub fn new(a: &PointAnalysis, cfg: &AnalysisConfig, alpha: f64) -> Self {
        let dt = cfg.sample_interval;
        let th = Theory::new(alpha, cfg.params.n_particles, cfg.params.density);
        let n_over_n_critical = cfg.params.n_particles as f64 / th.n_critical;
        let near_critical = n_over_n_critical >= NEAR_CRITICAL;
        let mut warnings = a.warnings.clone();
        if near_critical {
            warnings.push(format!(
                "N / N_c = {n_over_n_critical:.3}: close to the shear instability (N_c = {:.0}); the mode is slow and \
                 strongly enhanced, and finite-N fits are unreliable",
                th.n_critical
            ));
        }
        let route = a.route(cfg.estimator);
        let e = |x: &Estimate| (x.value, x.err);
        let ((tau0, tau0_err), (c0_fit, c0_fit_err), (c0_raw, c0_raw_err)) = (e(&a.tau0), e(&a.c0_fit), e(&a.c0_raw));
        let ((nu_tilde, nu_tilde_err), (c, c_err), (c_raw, c_raw_err)) = (e(&a.nu_tilde), e(&a.c), e(&a.c_raw));
        let (nu_tilde_prime, nu_tilde_prime_err) = e(&a.nu_tilde_prime);
        let (nu_tilde_prime_raw, nu_tilde_prime_raw_err) = e(&a.nu_tilde_prime_raw);
        let (temperature_mean, temperature_mean_err) = e(&a.temperature_mean);
        let ((tau_int, tau_int_err), (nu_tilde_int, nu_tilde_int_err)) = (e(&a.tau_int), e(&a.nu_tilde_int));
        let ((c_int, c_int_err), (nu_tilde_prime_int, nu_tilde_prime_int_err)) =
            (e(&a.c_int), e(&a.nu_tilde_prime_int));
        PointReport {
            n_runs: a.n_runs,
            error_method: a.error_method.name().to_string(),
            n_groups: a.error_method.n_groups(),
            block_length_tau: match a.error_method {
                ErrorMethod::BlockJackknife { block_len, .. } => Some(block_len as f64 * dt),
                ErrorMethod::JackknifeRuns { .. } => None,
            },
            fit_window: cfg.window.describe(),
            fit_points: a.fit.n_points(),
            normalization: cfg.normalization.name().to_string(),
            modes: cfg.modes.name().to_string(),
            estimator: cfg.estimator.name().to_string(),
            near_critical,
            warnings,
            fit_first_lag_tau: a.fit.first_lag as f64 * dt,
            fit_last_lag_tau: a.fit.last_lag as f64 * dt,
            fit_residual_rms: a.fit.residual_rms,
            max_lag_tau: a.correlation.len().saturating_sub(1) as f64 * dt,
            cov_nu_tilde_nu_tilde_prime: a.cov_nu_tilde_nu_tilde_prime,
            cov_nu_tilde_nu_tilde_prime_raw: a.cov_nu_tilde_nu_tilde_prime_raw,
            cov_nu_tilde_nu_tilde_prime_int: a.cov_nu_tilde_nu_tilde_prime_int,
            n_over_n_critical,
            tau0,
            tau0_err,
            c0_fit,
            c0_fit_err,
            c0_raw,
            c0_raw_err,
            nu_tilde,
            nu_tilde_err,
            c,
            c_err,
            c_raw,
            c_raw_err,
            nu_tilde_prime,
            nu_tilde_prime_err,
            nu_tilde_prime_raw,
            nu_tilde_prime_raw_err,
            temperature_mean,
            temperature_mean_err,
            tau_int,
            tau_int_err,
            nu_tilde_int,
            nu_tilde_int_err,
            c_int,
            c_int_err,
            nu_tilde_prime_int,
            nu_tilde_prime_int_err,
            c_estimator: route.c.value,
            c_estimator_err: route.c.err,
            nu_tilde_estimator: route.nu_tilde.value,
            nu_tilde_estimator_err: route.nu_tilde.err,
            mode_check: a.mode_check.as_ref().map(ModeCheckReport::new),
        }
    }
}
