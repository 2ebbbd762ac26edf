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

use crate::AnalysisError;
use crate::extrapolate::{SizePoint, extrapolate};
use crate::jackknife::Estimate;
use crate::pipeline::{AnalysisConfig, ErrorMethod, Estimator, ModeCheck, PointAnalysis, Route, RouteColumns};
use crate::theory::Theory;

/// A size at or above this fraction of the critical size N_c is flagged
/// near the shear instability (docs/physics.md section 6): its mode is slow and
/// strongly enhanced, and finite-N fits are unreliable there.
pub const NEAR_CRITICAL: f64 = 0.8;

/// Reads a number that JSON may hold as `null` (NaN when written).
pub(crate) fn nan_if_null<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

macro_rules! point_report {
    (
        plain { $($(#[$pdoc:meta])* $pname:ident : $pty:ty),* $(,)? }
        numbers { $($(#[$ndoc:meta])* $nname:ident),* $(,)? }
        covariances { $($(#[$cdoc:meta])* $cname:ident),* $(,)? }
        estimates { $($(#[$edoc:meta])* $ename:ident, $eerr:ident),* $(,)? }
    ) => {
        /// One point's analysis (see the module documentation). A field
        /// missing from a stored record (written by an older granflux)
        /// reads as NaN, or empty for text; a record of an older column
        /// layout is read through [`upgrade_layout`].
        #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
        #[serde(try_from = "serde_json::Map<String, serde_json::Value>")]
        pub struct PointReport {
            $($(#[$pdoc])* pub $pname: $pty,)*
            $($(#[$ndoc])* pub $nname: f64,)*
            $($(#[$cdoc])* pub $cname: f64,)*
            $(
                $(#[$edoc])* pub $ename: f64,
                #[doc = concat!("One standard error of `", stringify!($ename), "`.")]
                pub $eerr: f64,
            )*
            /// Each mode alone and their correlation, when both are pooled.
            #[serde(flatten, skip_serializing_if = "Option::is_none")]
            pub mode_check: Option<ModeCheckReport>,
        }

        /// The stored form of a [`PointReport`] of the current layout.
        #[derive(Deserialize)]
        #[serde(default)]
        struct StoredReport {
            $($pname: $pty,)*
            $(#[serde(deserialize_with = "nan_if_null")] $nname: f64,)*
            $(#[serde(deserialize_with = "nan_if_null")] $cname: f64,)*
            $(
                #[serde(deserialize_with = "nan_if_null")] $ename: f64,
                #[serde(deserialize_with = "nan_if_null")] $eerr: f64,
            )*
            #[serde(flatten)]
            mode_check: Option<ModeCheckReport>,
        }

        impl Default for StoredReport {
            fn default() -> Self {
                StoredReport {
                    $($pname: Default::default(),)*
                    $($nname: f64::NAN,)*
                    $($cname: f64::NAN,)*
                    $($ename: f64::NAN, $eerr: f64::NAN,)*
                    mode_check: None,
                }
            }
        }

        impl From<StoredReport> for PointReport {
            fn from(s: StoredReport) -> Self {
                PointReport {
                    $($pname: s.$pname,)*
                    $($nname: s.$nname,)*
                    $($cname: s.$cname,)*
                    $($ename: s.$ename, $eerr: s.$eerr,)*
                    mode_check: s.mode_check,
                }
            }
        }

        impl Default for PointReport {
            /// Nothing computed: every number NaN, text empty.
            fn default() -> Self {
                PointReport {
                    $($pname: Default::default(),)*
                    $($nname: f64::NAN,)*
                    $($cname: f64::NAN,)*
                    $($ename: f64::NAN, $eerr: f64::NAN,)*
                    mode_check: None,
                }
            }
        }

        impl PointReport {
            /// Every number of the record by name, in declaration order
            /// (numbers, covariances, estimates each followed by its error;
            /// the mode check's when present): what a table of points has
            /// a column for.
            pub fn numbers(&self) -> Vec<(&'static str, f64)> {
                let mut out = vec![
                    $((stringify!($nname), self.$nname),)*
                    $((stringify!($cname), self.$cname),)*
                    $((stringify!($ename), self.$ename), (stringify!($eerr), self.$eerr),)*
                ];
                out.extend(self.mode_check.as_ref().map(ModeCheckReport::numbers).unwrap_or_default());
                out
            }

            /// The names [`PointReport::numbers`] gives when the mode check
            /// is present, in the same order.
            pub fn number_names() -> Vec<&'static str> {
                let mut out = vec![$(stringify!($nname),)* $(stringify!($cname),)* $(stringify!($ename), stringify!($eerr),)*];
                out.extend(ModeCheckReport::NAMES);
                out
            }

            /// The record as it would read from `runs_then` runs instead of
            /// `runs_now` (a design's projection): every error falls as
            /// 1/sqrt(runs) and every covariance as 1/runs.
            pub fn scaled(&self, runs_now: u32, runs_then: u32) -> Self {
                let shrink = f64::from(runs_now) / f64::from(runs_then);
                let mut out = self.clone();
                $(out.$eerr *= shrink.sqrt();)*
                $(out.$cname *= shrink;)*
                out
            }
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
        /// The route (estimator) that the plain `nu_tilde`, `c` and
        /// `nu_tilde_prime` hold: `weighted`, `paper`, `raw` or `integral`.
        estimator: String,
        /// The column layout of the record ([`LAYOUT`]); older records are
        /// upgraded on reading.
        layout: u32,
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
        /// N / N_c, N_c the critical size of the shear instability (first Sonine).
        n_over_n_critical,
    }
    covariances {
        /// Covariance of nu~ and nu~' of the chosen route (`estimator`).
        cov_nu_tilde_nu_tilde_prime,
        /// Covariance of nu~ and nu~' of the paper's route (fitted C(0)).
        cov_nu_tilde_nu_tilde_prime_paper,
        /// Covariance of nu~ and nu~' with the raw C(0).
        cov_nu_tilde_nu_tilde_prime_raw,
        /// Covariance of the weighted route's nu~ and nu~'.
        cov_nu_tilde_nu_tilde_prime_weighted,
        /// Covariance of the integral route's nu~ and nu~'.
        cov_nu_tilde_nu_tilde_prime_integral,
    }
    estimates {
        /// nu~ of the chosen route (`estimator`).
        nu_tilde, nu_tilde_err,
        /// c of the chosen route.
        c, c_err,
        /// nu~' = c nu~ of the chosen route.
        nu_tilde_prime, nu_tilde_prime_err,
        /// Decay time of C_perp from the (unweighted) exponential fit (t*).
        tau0, tau0_err,
        /// C(0) from the fit (the paper's, eq. 2.11).
        c0_fit, c0_fit_err,
        /// C(0) measured at lag zero.
        c0_raw, c0_raw_err,
        /// nu~ from the fit's decay rate (the paper's route).
        nu_tilde_paper, nu_tilde_paper_err,
        /// c from the fitted C(0) (the paper's route, eq. 2.11).
        c_paper, c_paper_err,
        /// c nu~ of the paper's route.
        nu_tilde_prime_paper, nu_tilde_prime_paper_err,
        /// nu~ of the raw route (the fit's decay rate, as the paper's).
        nu_tilde_raw, nu_tilde_raw_err,
        /// c from the raw C(0) and the fit's tau0.
        c_raw, c_raw_err,
        /// c nu~ of the raw route.
        nu_tilde_prime_raw, nu_tilde_prime_raw_err,
        /// Decay time of the inverse-variance weighted fit (t*).
        tau0_weighted, tau0_weighted_err,
        /// nu~ from the weighted fit's decay rate.
        nu_tilde_weighted, nu_tilde_weighted_err,
        /// c from the raw C(0) and the weighted fit's tau0.
        c_weighted, c_weighted_err,
        /// c nu~ of the weighted route.
        nu_tilde_prime_weighted, nu_tilde_prime_weighted_err,
        /// Integrated correlation time (t*).
        tau_int, tau_int_err,
        /// nu~ from the integrated correlation time.
        nu_tilde_integral, nu_tilde_integral_err,
        /// c from the integrated correlation time and the raw C(0).
        c_integral, c_integral_err,
        /// c nu~ of the integral route.
        nu_tilde_prime_integral, nu_tilde_prime_integral_err,
        /// Mean granular temperature over T0.
        temperature_mean, temperature_mean_err,
    }
}

/// Each mode alone (`_x`, the paper's, and `_y`) and the correlation of the
/// two over the jackknife groups, for the paper's nu~ and c, c_raw and
/// c_integral.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[allow(missing_docs)]
pub struct ModeCheckReport {
    #[serde(deserialize_with = "nan_if_null")]
    pub nu_tilde_paper_x: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub nu_tilde_paper_x_err: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub nu_tilde_paper_y: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub nu_tilde_paper_y_err: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub mode_correlation_nu_tilde_paper: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub c_paper_x: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub c_paper_x_err: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub c_paper_y: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub c_paper_y_err: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub mode_correlation_c_paper: f64,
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
    pub c_integral_x: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub c_integral_x_err: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub c_integral_y: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub c_integral_y_err: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub mode_correlation_c_integral: f64,
}

impl ModeCheckReport {
    /// From the pipeline's mode check, whose arrays follow
    /// [`crate::pipeline::MODE_CHECK_QUANTITIES`] (the paper's nu~ and c, c_raw, c_integral).
    fn new(m: &ModeCheck) -> Self {
        let (x, y, r) = (&m.x, &m.y, &m.correlation);
        ModeCheckReport {
            nu_tilde_paper_x: x[0].value,
            nu_tilde_paper_x_err: x[0].err,
            nu_tilde_paper_y: y[0].value,
            nu_tilde_paper_y_err: y[0].err,
            mode_correlation_nu_tilde_paper: r[0],
            c_paper_x: x[1].value,
            c_paper_x_err: x[1].err,
            c_paper_y: y[1].value,
            c_paper_y_err: y[1].err,
            mode_correlation_c_paper: r[1],
            c_raw_x: x[2].value,
            c_raw_x_err: x[2].err,
            c_raw_y: y[2].value,
            c_raw_y_err: y[2].err,
            mode_correlation_c_raw: r[2],
            c_integral_x: x[3].value,
            c_integral_x_err: x[3].err,
            c_integral_y: y[3].value,
            c_integral_y_err: y[3].err,
            mode_correlation_c_integral: r[3],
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
        let e = |x: &Estimate| (x.value, x.err);
        let (chosen, paper, raw, weighted, integral) = (
            a.route(cfg.estimator),
            a.route(Estimator::Paper),
            a.route(Estimator::Raw),
            a.route(Estimator::Weighted),
            a.route(Estimator::Integral),
        );
        let ((tau0, tau0_err), (c0_fit, c0_fit_err), (c0_raw, c0_raw_err)) = (e(&a.tau0), e(&a.c0_fit), e(&a.c0_raw));
        let ((tau0_weighted, tau0_weighted_err), (tau_int, tau_int_err)) = (e(&a.tau0_w), e(&a.tau_int));
        let (temperature_mean, temperature_mean_err) = e(&a.temperature_mean);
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
            layout: LAYOUT,
            near_critical,
            warnings,
            fit_first_lag_tau: a.fit.first_lag as f64 * dt,
            fit_last_lag_tau: a.fit.last_lag as f64 * dt,
            fit_residual_rms: a.fit.residual_rms,
            max_lag_tau: a.correlation.len().saturating_sub(1) as f64 * dt,
            n_over_n_critical,
            cov_nu_tilde_nu_tilde_prime: chosen.cov,
            cov_nu_tilde_nu_tilde_prime_paper: paper.cov,
            cov_nu_tilde_nu_tilde_prime_raw: raw.cov,
            cov_nu_tilde_nu_tilde_prime_weighted: weighted.cov,
            cov_nu_tilde_nu_tilde_prime_integral: integral.cov,
            nu_tilde: chosen.nu_tilde.value,
            nu_tilde_err: chosen.nu_tilde.err,
            c: chosen.c.value,
            c_err: chosen.c.err,
            nu_tilde_prime: chosen.nu_tilde_prime.value,
            nu_tilde_prime_err: chosen.nu_tilde_prime.err,
            tau0,
            tau0_err,
            c0_fit,
            c0_fit_err,
            c0_raw,
            c0_raw_err,
            nu_tilde_paper: paper.nu_tilde.value,
            nu_tilde_paper_err: paper.nu_tilde.err,
            c_paper: paper.c.value,
            c_paper_err: paper.c.err,
            nu_tilde_prime_paper: paper.nu_tilde_prime.value,
            nu_tilde_prime_paper_err: paper.nu_tilde_prime.err,
            nu_tilde_raw: raw.nu_tilde.value,
            nu_tilde_raw_err: raw.nu_tilde.err,
            c_raw: raw.c.value,
            c_raw_err: raw.c.err,
            nu_tilde_prime_raw: raw.nu_tilde_prime.value,
            nu_tilde_prime_raw_err: raw.nu_tilde_prime.err,
            tau0_weighted,
            tau0_weighted_err,
            nu_tilde_weighted: weighted.nu_tilde.value,
            nu_tilde_weighted_err: weighted.nu_tilde.err,
            c_weighted: weighted.c.value,
            c_weighted_err: weighted.c.err,
            nu_tilde_prime_weighted: weighted.nu_tilde_prime.value,
            nu_tilde_prime_weighted_err: weighted.nu_tilde_prime.err,
            tau_int,
            tau_int_err,
            nu_tilde_integral: integral.nu_tilde.value,
            nu_tilde_integral_err: integral.nu_tilde.err,
            c_integral: integral.c.value,
            c_integral_err: integral.c.err,
            nu_tilde_prime_integral: integral.nu_tilde_prime.value,
            nu_tilde_prime_integral_err: integral.nu_tilde_prime.err,
            temperature_mean,
            temperature_mean_err,
            mode_check: a.mode_check.as_ref().map(ModeCheckReport::new),
        }
    }
}

impl ModeCheckReport {
    /// The field names, in declaration order.
    pub const NAMES: [&'static str; 20] = [
        "nu_tilde_paper_x",
        "nu_tilde_paper_x_err",
        "nu_tilde_paper_y",
        "nu_tilde_paper_y_err",
        "mode_correlation_nu_tilde_paper",
        "c_paper_x",
        "c_paper_x_err",
        "c_paper_y",
        "c_paper_y_err",
        "mode_correlation_c_paper",
        "c_raw_x",
        "c_raw_x_err",
        "c_raw_y",
        "c_raw_y_err",
        "mode_correlation_c_raw",
        "c_integral_x",
        "c_integral_x_err",
        "c_integral_y",
        "c_integral_y_err",
        "mode_correlation_c_integral",
    ];

    /// Every field by name, in the order of [`ModeCheckReport::NAMES`].
    pub fn numbers(&self) -> Vec<(&'static str, f64)> {
        let values = [
            self.nu_tilde_paper_x,
            self.nu_tilde_paper_x_err,
            self.nu_tilde_paper_y,
            self.nu_tilde_paper_y_err,
            self.mode_correlation_nu_tilde_paper,
            self.c_paper_x,
            self.c_paper_x_err,
            self.c_paper_y,
            self.c_paper_y_err,
            self.mode_correlation_c_paper,
            self.c_raw_x,
            self.c_raw_x_err,
            self.c_raw_y,
            self.c_raw_y_err,
            self.mode_correlation_c_raw,
            self.c_integral_x,
            self.c_integral_x_err,
            self.c_integral_y,
            self.c_integral_y_err,
            self.mode_correlation_c_integral,
        ];
        Self::NAMES.into_iter().zip(values).collect()
    }
}

impl PointReport {
    /// The estimator the record was analysed with (the route of its plain
    /// `nu_tilde`, `c` and `nu_tilde_prime`); records written before the
    /// setting was recorded used the paper's fitted C(0).
    pub fn estimator(&self) -> Result<Estimator, AnalysisError> {
        match self.estimator.as_str() {
            "" => Ok(Estimator::Paper),
            name => Estimator::parse(name).ok_or_else(|| {
                AnalysisError::invalid("estimator", format!("{name:?}"), "must be weighted, paper, raw or integral")
            }),
        }
    }

    /// One route's numbers as the record holds them (NaN where it lacks
    /// them): its route-suffixed fields ([`Estimator::columns`]).
    pub fn route(&self, estimator: Estimator) -> Route {
        let est = |value: f64, err: f64| Estimate { value, err };
        let (nu, c, nup, cov) = match estimator {
            Estimator::Paper => (
                est(self.nu_tilde_paper, self.nu_tilde_paper_err),
                est(self.c_paper, self.c_paper_err),
                est(self.nu_tilde_prime_paper, self.nu_tilde_prime_paper_err),
                self.cov_nu_tilde_nu_tilde_prime_paper,
            ),
            Estimator::Raw => (
                est(self.nu_tilde_raw, self.nu_tilde_raw_err),
                est(self.c_raw, self.c_raw_err),
                est(self.nu_tilde_prime_raw, self.nu_tilde_prime_raw_err),
                self.cov_nu_tilde_nu_tilde_prime_raw,
            ),
            Estimator::Weighted => (
                est(self.nu_tilde_weighted, self.nu_tilde_weighted_err),
                est(self.c_weighted, self.c_weighted_err),
                est(self.nu_tilde_prime_weighted, self.nu_tilde_prime_weighted_err),
                self.cov_nu_tilde_nu_tilde_prime_weighted,
            ),
            Estimator::Integral => (
                est(self.nu_tilde_integral, self.nu_tilde_integral_err),
                est(self.c_integral, self.c_integral_err),
                est(self.nu_tilde_prime_integral, self.nu_tilde_prime_integral_err),
                self.cov_nu_tilde_nu_tilde_prime_integral,
            ),
        };
        Route { c, nu_tilde: nu, nu_tilde_prime: nup, cov }
    }

    /// This size's numbers on one estimator's route, for the N -> infinity
    /// fit (NaN where the record lacks the route).
    pub fn size_point(&self, n_particles: usize, estimator: Estimator) -> SizePoint {
        let r = self.route(estimator);
        SizePoint {
            n_particles: n_particles as f64,
            nu_tilde: r.nu_tilde,
            nu_tilde_prime: r.nu_tilde_prime,
            cov: (!r.cov.is_nan()).then_some(r.cov),
        }
    }
}

/// The column layout that [`PointReport::new`] writes. Layout 1 (records
/// without a `layout` field) held the paper's route under the plain names
/// `nu_tilde`, `c` and `nu_tilde_prime` and the others as `_w`, `_int` and
/// `_raw`, with the chosen route as `c_estimator`; layout 2 holds the chosen
/// route under the plain names and every route under its own suffix.
pub const LAYOUT: u32 = 2;

/// Renames a stored record of layout 1 (see [`LAYOUT`]) to the current
/// layout, in place; a record of the current layout is left as it is. The
/// plain names are then filled from the route the record's `estimator`
/// names (the paper's when it names none).
pub fn upgrade_layout(map: &mut serde_json::Map<String, serde_json::Value>) {
    use serde_json::Value;
    if map.get("layout").and_then(Value::as_u64).unwrap_or(1) >= u64::from(LAYOUT) {
        return;
    }
    let mut rename = |old: &str, new: &str| {
        if let Some(v) = map.remove(old) {
            map.insert(new.to_string(), v);
        }
    };
    // Estimates with their errors, then covariances, then the mode check.
    for (old, new) in [
        ("nu_tilde", "nu_tilde_paper"),
        ("c", "c_paper"),
        ("nu_tilde_prime", "nu_tilde_prime_paper"),
        ("tau0_w", "tau0_weighted"),
        ("nu_tilde_w", "nu_tilde_weighted"),
        ("c_w", "c_weighted"),
        ("nu_tilde_prime_w", "nu_tilde_prime_weighted"),
        ("nu_tilde_int", "nu_tilde_integral"),
        ("c_int", "c_integral"),
        ("nu_tilde_prime_int", "nu_tilde_prime_integral"),
        ("nu_tilde_x", "nu_tilde_paper_x"),
        ("nu_tilde_y", "nu_tilde_paper_y"),
        ("c_x", "c_paper_x"),
        ("c_y", "c_paper_y"),
        ("c_int_x", "c_integral_x"),
        ("c_int_y", "c_integral_y"),
    ] {
        rename(old, new);
        rename(&format!("{old}_err"), &format!("{new}_err"));
    }
    for (old, new) in [
        ("cov_nu_tilde_nu_tilde_prime", "cov_nu_tilde_nu_tilde_prime_paper"),
        ("cov_nu_tilde_nu_tilde_prime_w", "cov_nu_tilde_nu_tilde_prime_weighted"),
        ("cov_nu_tilde_nu_tilde_prime_int", "cov_nu_tilde_nu_tilde_prime_integral"),
        ("mode_correlation_nu_tilde", "mode_correlation_nu_tilde_paper"),
        ("mode_correlation_c", "mode_correlation_c_paper"),
        ("mode_correlation_c_int", "mode_correlation_c_integral"),
    ] {
        rename(old, new);
    }
    for gone in ["c_estimator", "c_estimator_err", "nu_tilde_estimator", "nu_tilde_estimator_err"] {
        map.remove(gone);
    }
    // The raw route shares the paper's decay rate.
    for (from, to) in [("nu_tilde_paper", "nu_tilde_raw"), ("nu_tilde_paper_err", "nu_tilde_raw_err")] {
        if let Some(v) = map.get(from).cloned() {
            map.insert(to.to_string(), v);
        }
    }
    let estimator = match map.get("estimator").and_then(Value::as_str).unwrap_or("") {
        "" | "fit" => Estimator::Paper,
        other => Estimator::parse(other).unwrap_or(Estimator::Paper),
    };
    map.insert("estimator".into(), Value::String(estimator.name().into()));
    let (chosen, route) = (RouteColumns::CHOSEN, estimator.columns());
    for (plain, of) in
        [(chosen.nu_tilde, route.nu_tilde), (chosen.c, route.c), (chosen.nu_tilde_prime, route.nu_tilde_prime)]
    {
        for (p, o) in [(plain.to_string(), of.to_string()), (format!("{plain}_err"), format!("{of}_err"))] {
            if let Some(v) = map.get(&o).cloned() {
                map.insert(p, v);
            }
        }
    }
    if let Some(v) = map.get(route.cov).cloned() {
        map.insert(chosen.cov.into(), v);
    }
    map.insert("layout".into(), Value::from(LAYOUT));
}

impl TryFrom<serde_json::Map<String, serde_json::Value>> for PointReport {
    type Error = serde_json::Error;

    /// Reads a stored record, of any layout ([`upgrade_layout`]).
    fn try_from(mut map: serde_json::Map<String, serde_json::Value>) -> Result<Self, Self::Error> {
        upgrade_layout(&mut map);
        let stored: StoredReport = serde_json::from_value(serde_json::Value::Object(map))?;
        Ok(stored.into())
    }
}

/// Reads an array whose NaN entries JSON holds as `null`.
fn nan_vec_if_null<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<f64>, D::Error> {
    Ok(Option::<Vec<Option<f64>>>::deserialize(d)?
        .unwrap_or_default()
        .into_iter()
        .map(|x| x.unwrap_or(f64::NAN))
        .collect())
}

/// A point's analysis as stored: its [`PointReport`] and the correlation
/// C_perp(tau) itself (what the `correlations` table holds).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct PointRecord {
    /// The analysis.
    #[serde(flatten)]
    pub report: PointReport,
    /// The lags (t*).
    #[serde(default, deserialize_with = "nan_vec_if_null")]
    pub lag_tau: Vec<f64>,
    /// C_perp at each lag.
    #[serde(default, deserialize_with = "nan_vec_if_null")]
    pub c_lag: Vec<f64>,
    /// One standard error of each `c_lag`.
    #[serde(default, deserialize_with = "nan_vec_if_null")]
    pub c_lag_err: Vec<f64>,
    /// Sample pairs behind each lag.
    #[serde(default)]
    pub n_pairs: Vec<u64>,
    /// The shells beyond the first that the runs sample, each analysed alike
    /// (docs/physics.md 5b); empty for runs of shell 1 only.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub shells: Vec<ShellRecord>,
}

/// One wavevector shell of a point: its analysis (by the point's settings),
/// or why it has none.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ShellRecord {
    /// m^2 + n^2.
    pub shell: u32,
    /// k~ = |k| lambda0 of the shell.
    pub k_tilde: f64,
    /// N / shell: the size whose first shell has this k.
    pub n_equivalent: f64,
    /// The analysis (None when it failed; `error` says why).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub report: Option<PointReport>,
    /// Why the shell has no analysis (e.g. a fit window too short for its
    /// faster decay at this sampling interval).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
}

impl PointRecord {
    /// `(k~^2, analysis)` of every analysed shell, shell 1 first; `k_tilde_1`
    /// is shell 1's k~ (the record holds neither N nor the density).
    pub fn shell_reports(&self, k_tilde_1: f64) -> Vec<(f64, &PointReport)> {
        std::iter::once((k_tilde_1 * k_tilde_1, &self.report))
            .chain(self.shells.iter().filter_map(|s| s.report.as_ref().map(|r| (s.k_tilde * s.k_tilde, r))))
            .collect()
    }

    /// The record of `a` (see [`PointReport::new`]) with its correlation.
    pub fn new(a: &PointAnalysis, cfg: &AnalysisConfig, alpha: f64) -> Self {
        PointRecord {
            report: PointReport::new(a, cfg, alpha),
            lag_tau: (0..a.correlation.len()).map(|l| l as f64 * cfg.sample_interval).collect(),
            c_lag: a.correlation.clone(),
            c_lag_err: a.correlation_err.clone(),
            n_pairs: a.n_pairs.clone(),
            shells: Vec::new(),
        }
    }
}

macro_rules! extrapolation_report {
    ($($(#[$doc:meta])* $name:ident),* $(,)?) => {
        /// A group's N -> infinity fit (nu~ and nu~' linear in 1/N, c_inf their
        /// ratio), by the estimator its points were analysed with, and each
        /// route's beside it. NaN (JSON `null`) where a route could not be
        /// fitted, e.g. points stored by an older granflux lack it.
        #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
        #[serde(default)]
        pub struct ExtrapolationReport {
            /// Points in the fit.
            pub n_points: usize,
            /// Their N.
            pub n_values: Vec<f64>,
            /// The estimator of `c_inf` (the points').
            pub estimator: String,
            /// The points' modes setting.
            pub modes: Option<String>,
            /// The points' fit window, described.
            pub fit_window: Option<String>,
            $($(#[$doc])* #[serde(deserialize_with = "nan_if_null")] pub $name: f64,)*
        }

        impl Default for ExtrapolationReport {
            fn default() -> Self {
                ExtrapolationReport {
                    n_points: 0,
                    n_values: Vec::new(),
                    estimator: String::new(),
                    modes: None,
                    fit_window: None,
                    $($name: f64::NAN,)*
                }
            }
        }

        impl ExtrapolationReport {
            /// Every number by name, in declaration order.
            pub fn numbers(&self) -> Vec<(&'static str, f64)> {
                vec![$((stringify!($name), self.$name),)*]
            }
        }
    };
}

extrapolation_report! {
    /// nu~ at N -> infinity.
    nu_tilde_inf,
    /// Its error.
    nu_tilde_inf_err,
    /// Slope of nu~ in 1/N.
    nu_tilde_slope,
    /// Its error.
    nu_tilde_slope_err,
    /// chi^2 per degree of freedom of the nu~ line (NaN with two sizes).
    nu_tilde_chi2_per_dof,
    /// nu~' at N -> infinity.
    nu_tilde_prime_inf,
    /// Its error.
    nu_tilde_prime_inf_err,
    /// Slope of nu~' in 1/N.
    nu_tilde_prime_slope,
    /// Its error.
    nu_tilde_prime_slope_err,
    /// chi^2 per degree of freedom of the nu~' line.
    nu_tilde_prime_chi2_per_dof,
    /// c_inf = nu~'_inf / nu~_inf by `estimator`.
    c_inf,
    /// Its error.
    c_inf_err,
    /// Covariance of the two intercepts.
    cov_intercepts,
    /// c_inf by the paper's estimator (fitted C(0), eq. 2.11), always.
    c_inf_paper,
    /// Its error.
    c_inf_paper_err,
    /// c_inf by the raw C(0).
    c_inf_raw,
    /// Its error.
    c_inf_raw_err,
    /// c_inf by the integrated correlation.
    c_inf_integral,
    /// Its error.
    c_inf_integral_err,
    /// c_inf by the raw C(0) and the weighted fit's tau0.
    c_inf_weighted,
    /// Its error.
    c_inf_weighted_err,
    /// nu~_inf of the paper's route.
    #[serde(alias = "nu_tilde_inf_fit")]
    nu_tilde_inf_paper,
    /// Its error.
    #[serde(alias = "nu_tilde_inf_fit_err")]
    nu_tilde_inf_paper_err,
    /// nu~_inf of the raw route (the same decay rate as the fitted one).
    nu_tilde_inf_raw,
    /// Its error.
    nu_tilde_inf_raw_err,
    /// nu~_inf of the integral route.
    nu_tilde_inf_integral,
    /// Its error.
    nu_tilde_inf_integral_err,
    /// nu~_inf of the weighted route.
    nu_tilde_inf_weighted,
    /// Its error.
    nu_tilde_inf_weighted_err,
}

impl ExtrapolationReport {
    /// The N -> infinity fit of a group from its points' `(N, report)`, by
    /// the estimator the points were analysed with (they must agree), with
    /// every route beside it.
    pub fn from_points(points: &[(usize, &PointReport)]) -> Result<Self, AnalysisError> {
        let Some((_, first)) = points.first() else {
            return Err(AnalysisError::invalid("points", 0, "an extrapolation needs at least two sizes"));
        };
        let estimators: Vec<Estimator> = points.iter().map(|(_, a)| a.estimator()).collect::<Result<_, _>>()?;
        if let Some(other) = estimators.iter().find(|e| **e != estimators[0]) {
            return Err(AnalysisError::invalid(
                "estimator",
                other.name(),
                format!("points analysed with different estimators ({} and {})", estimators[0].name(), other.name()),
            ));
        }
        let estimator = estimators[0];
        let route = |e: Estimator| {
            let sizes: Vec<SizePoint> = points.iter().map(|(n, a)| a.size_point(*n, e)).collect();
            extrapolate(&sizes)
        };
        let x = route(estimator)?;
        let nan = f64::NAN;
        let mut out = ExtrapolationReport {
            n_points: points.len(),
            n_values: points.iter().map(|(n, _)| *n as f64).collect(),
            estimator: estimator.name().to_string(),
            modes: Some(first.modes.clone()).filter(|m| !m.is_empty()),
            fit_window: Some(first.fit_window.clone()).filter(|w| !w.is_empty()),
            nu_tilde_inf: x.nu_tilde.intercept.value,
            nu_tilde_inf_err: x.nu_tilde.intercept.err,
            nu_tilde_slope: x.nu_tilde.slope.value,
            nu_tilde_slope_err: x.nu_tilde.slope.err,
            nu_tilde_chi2_per_dof: x.nu_tilde.chi2_per_dof().unwrap_or(nan),
            nu_tilde_prime_inf: x.nu_tilde_prime.intercept.value,
            nu_tilde_prime_inf_err: x.nu_tilde_prime.intercept.err,
            nu_tilde_prime_slope: x.nu_tilde_prime.slope.value,
            nu_tilde_prime_slope_err: x.nu_tilde_prime.slope.err,
            nu_tilde_prime_chi2_per_dof: x.nu_tilde_prime.chi2_per_dof().unwrap_or(nan),
            c_inf: x.c_inf.value,
            c_inf_err: x.c_inf.err,
            cov_intercepts: x.cov_intercepts,
            ..Default::default()
        };
        for e in Estimator::ALL {
            let (c, nu) = match route(e) {
                Ok(r) => ((r.c_inf.value, r.c_inf.err), (r.nu_tilde.intercept.value, r.nu_tilde.intercept.err)),
                Err(_) => ((nan, nan), (nan, nan)),
            };
            match e {
                Estimator::Paper => {
                    (out.c_inf_paper, out.c_inf_paper_err) = c;
                    (out.nu_tilde_inf_paper, out.nu_tilde_inf_paper_err) = nu;
                }
                Estimator::Raw => {
                    (out.c_inf_raw, out.c_inf_raw_err) = c;
                    (out.nu_tilde_inf_raw, out.nu_tilde_inf_raw_err) = nu;
                }
                Estimator::Weighted => {
                    (out.c_inf_weighted, out.c_inf_weighted_err) = c;
                    (out.nu_tilde_inf_weighted, out.nu_tilde_inf_weighted_err) = nu;
                }
                Estimator::Integral => {
                    (out.c_inf_integral, out.c_inf_integral_err) = c;
                    (out.nu_tilde_inf_integral, out.nu_tilde_inf_integral_err) = nu;
                }
            }
        }
        Ok(out)
    }
}

#[cfg(test)]
mod record_tests {
    use super::*;

    /// A point whose routes lie on exact lines in 1/N: the paper's route's
    /// nu~' / nu~ -> 1.2 and the integral route's -> 1.0 at N -> infinity;
    /// the plain names hold the route `estimator` names.
    fn point(n: usize, estimator: &str) -> PointReport {
        let x = 1.0 / n as f64;
        let mut p = PointReport {
            estimator: estimator.into(),
            layout: LAYOUT,
            modes: "both".into(),
            fit_window: "0.8:0.2".into(),
            nu_tilde_paper: 0.2 - 10.0 * x,
            nu_tilde_paper_err: 0.001,
            nu_tilde_prime_paper: 0.24 + 20.0 * x,
            nu_tilde_prime_paper_err: 0.001,
            nu_tilde_integral: 0.18 - 30.0 * x,
            nu_tilde_integral_err: 0.001,
            nu_tilde_prime_integral: 0.18 + 5.0 * x,
            nu_tilde_prime_integral_err: 0.001,
            ..Default::default()
        };
        let r = p.route(Estimator::parse(estimator).unwrap());
        (p.nu_tilde, p.nu_tilde_err, p.nu_tilde_prime, p.nu_tilde_prime_err) =
            (r.nu_tilde.value, r.nu_tilde.err, r.nu_tilde_prime.value, r.nu_tilde_prime.err);
        p
    }

    #[test]
    fn extrapolation_follows_the_points_estimator_and_keeps_the_papers_beside_it() {
        let pts = [point(1000, "integral"), point(2000, "integral"), point(3000, "integral")];
        let pairs: Vec<(usize, &PointReport)> = [1000, 2000, 3000].into_iter().zip(&pts).collect();
        let v = ExtrapolationReport::from_points(&pairs).unwrap();
        assert_eq!(v.estimator, "integral");
        assert_eq!(v.modes.as_deref(), Some("both"));
        assert!((v.c_inf - 1.0).abs() < 1e-9, "{v:?}");
        assert!((v.c_inf_paper - 1.2).abs() < 1e-9, "{v:?}");
        assert_eq!(v.c_inf_integral, v.c_inf);
        // The raw route needs nu_tilde_prime_raw, which these points lack.
        assert!(v.c_inf_raw.is_nan());
        // Points analysed with different estimators do not mix.
        let mixed = [point(1000, "integral"), point(2000, "paper")];
        let pairs: Vec<(usize, &PointReport)> = [1000, 2000].into_iter().zip(&mixed).collect();
        let e = ExtrapolationReport::from_points(&pairs).unwrap_err().to_string();
        assert!(e.contains("different estimators") && e.contains("integral") && e.contains("paper"), "{e}");
    }

    /// NaN is written as JSON null and read back as NaN; a record missing
    /// fields (an older granflux's) reads them as NaN; the correlation's
    /// null entries read back as NaN.
    #[test]
    fn records_round_trip_through_json_with_nan_as_null() {
        let mut r = PointRecord { report: point(1000, "paper"), ..Default::default() };
        r.c_lag = vec![1.0, f64::NAN];
        r.lag_tau = vec![0.0, 0.1];
        r.n_pairs = vec![10, 9];
        let text = serde_json::to_string(&r).unwrap();
        assert!(text.contains("\"tau0\":null"), "{text}");
        let back: PointRecord = serde_json::from_str(&text).unwrap();
        assert_eq!(back.report.nu_tilde, r.report.nu_tilde);
        assert!(back.report.tau0.is_nan() && back.c_lag[1].is_nan());
        assert_eq!(back.n_pairs, vec![10, 9]);
        let old: PointRecord = serde_json::from_str(r#"{"nu_tilde": 0.5, "n_runs": 3}"#).unwrap();
        assert_eq!((old.report.nu_tilde, old.report.nu_tilde_paper, old.report.n_runs), (0.5, 0.5, 3));
        assert!(old.report.c.is_nan() && old.c_lag.is_empty());
        assert_eq!(old.report.estimator().unwrap(), Estimator::Paper);
        let x = ExtrapolationReport::from_points(&[(1000, &r.report), (2000, &point(2000, "paper"))]).unwrap();
        let back: ExtrapolationReport = serde_json::from_str(&serde_json::to_string(&x).unwrap()).unwrap();
        assert_eq!(back.c_inf, x.c_inf);
        assert!(back.nu_tilde_chi2_per_dof.is_nan(), "two sizes leave no degree of freedom");
    }

    /// A record of layout 1 (the paper's route under the plain names, the
    /// weighted one as `_w`, the chosen one as `c_estimator`) reads with
    /// every route under its suffix and the chosen one under the plain
    /// names; a record of the current layout reads unchanged.
    #[test]
    fn a_record_of_the_old_layout_reads_in_the_new_one() {
        let old = r#"{"estimator": "weighted", "nu_tilde": 0.20, "nu_tilde_err": 0.01, "c": 1.30, "c_err": 0.05,
            "nu_tilde_prime": 0.26, "c_raw": 1.10, "c_w": 1.12, "c_w_err": 0.02, "nu_tilde_w": 0.21,
            "nu_tilde_prime_w": 0.235, "c_int": 1.05, "cov_nu_tilde_nu_tilde_prime_w": 1e-4,
            "c_estimator": 1.12, "c_x": 1.31, "mode_correlation_c": 0.1}"#;
        let r: PointReport = serde_json::from_str(old).unwrap();
        assert_eq!((r.layout, r.estimator.as_str()), (LAYOUT, "weighted"));
        assert_eq!((r.c, r.c_err, r.nu_tilde, r.nu_tilde_prime), (1.12, 0.02, 0.21, 0.235));
        assert_eq!(r.cov_nu_tilde_nu_tilde_prime, 1e-4);
        assert_eq!((r.c_paper, r.c_paper_err, r.nu_tilde_paper, r.nu_tilde_prime_paper), (1.30, 0.05, 0.20, 0.26));
        assert_eq!((r.nu_tilde_raw, r.nu_tilde_raw_err, r.c_raw), (0.20, 0.01, 1.10));
        assert_eq!((r.c_weighted, r.c_integral), (1.12, 1.05));
        // The mode check's names (the record reads one only when all are there).
        let mut map: serde_json::Map<String, serde_json::Value> = serde_json::from_str(old).unwrap();
        upgrade_layout(&mut map);
        assert_eq!((map["c_paper_x"].as_f64(), map["mode_correlation_c_paper"].as_f64()), (Some(1.31), Some(0.1)));
        assert!(!map.contains_key("c_x") && !map.contains_key("c_estimator"));
        // The old "fit" names the paper's route.
        let fit: PointReport = serde_json::from_str(r#"{"estimator": "fit", "c": 1.3}"#).unwrap();
        assert_eq!((fit.estimator.as_str(), fit.c, fit.c_paper), ("paper", 1.3, 1.3));
        // Written again, the record is of the current layout and reads back as itself.
        let again: PointReport = serde_json::from_str(&serde_json::to_string(&r).unwrap()).unwrap();
        assert_eq!(serde_json::to_string(&again).unwrap(), serde_json::to_string(&r).unwrap());
    }

    /// Errors fall as 1/sqrt(runs) and covariances as 1/runs.
    #[test]
    fn scaled_shrinks_errors_and_covariances() {
        let r = PointReport { c: 1.1, c_err: 0.04, cov_nu_tilde_nu_tilde_prime: 8e-4, ..Default::default() };
        let s = r.scaled(4, 16);
        assert_eq!(s.c, 1.1);
        assert!((s.c_err - 0.02).abs() < 1e-15 && (s.cov_nu_tilde_nu_tilde_prime - 2e-4).abs() < 1e-18);
    }
}
