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
use crate::pipeline::{AnalysisConfig, ErrorMethod, Estimator, ModeCheck, PointAnalysis};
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
        /// reads as NaN, or empty for text.
        #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
        #[serde(default)]
        pub struct PointReport {
            $($(#[$pdoc])* pub $pname: $pty,)*
            $($(#[$ndoc])* #[serde(deserialize_with = "nan_if_null")] pub $nname: f64,)*
            $($(#[$cdoc])* #[serde(deserialize_with = "nan_if_null")] pub $cname: f64,)*
            $(
                $(#[$edoc])* #[serde(deserialize_with = "nan_if_null")] pub $ename: f64,
                #[doc = concat!("One standard error of `", stringify!($ename), "`.")]
                #[serde(deserialize_with = "nan_if_null")] pub $eerr: f64,
            )*
            /// Each mode alone and their correlation, when both are pooled.
            #[serde(flatten, skip_serializing_if = "Option::is_none")]
            pub mode_check: Option<ModeCheckReport>,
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
        /// N / N_c, N_c the critical size of the shear instability (first Sonine).
        n_over_n_critical,
    }
    covariances {
        /// Covariance of nu~ and nu~' (fitted C(0), the paper's route).
        cov_nu_tilde_nu_tilde_prime,
        /// Covariance of nu~ and nu~' with the raw C(0).
        cov_nu_tilde_nu_tilde_prime_raw,
        /// Covariance of the integral route's nu~ and nu~'.
        cov_nu_tilde_nu_tilde_prime_int,
        /// Covariance of the weighted route's nu~ and nu~'.
        cov_nu_tilde_nu_tilde_prime_w,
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
        /// Decay time of the inverse-variance weighted fit (t*).
        tau0_w, tau0_w_err,
        /// nu~ from the weighted fit's decay rate.
        nu_tilde_w, nu_tilde_w_err,
        /// c from the raw C(0) and the weighted fit's tau0.
        c_w, c_w_err,
        /// c nu~ of the weighted route.
        nu_tilde_prime_w, nu_tilde_prime_w_err,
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
        let ((tau0_w, tau0_w_err), (nu_tilde_w, nu_tilde_w_err)) = (e(&a.tau0_w), e(&a.nu_tilde_w));
        let ((c_w, c_w_err), (nu_tilde_prime_w, nu_tilde_prime_w_err)) = (e(&a.c_w), e(&a.nu_tilde_prime_w));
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
            cov_nu_tilde_nu_tilde_prime_w: a.cov_nu_tilde_nu_tilde_prime_w,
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
            tau0_w,
            tau0_w_err,
            nu_tilde_w,
            nu_tilde_w_err,
            c_w,
            c_w_err,
            nu_tilde_prime_w,
            nu_tilde_prime_w_err,
            c_estimator: route.c.value,
            c_estimator_err: route.c.err,
            nu_tilde_estimator: route.nu_tilde.value,
            nu_tilde_estimator_err: route.nu_tilde.err,
            mode_check: a.mode_check.as_ref().map(ModeCheckReport::new),
        }
    }
}

impl ModeCheckReport {
    /// The field names, in declaration order.
    pub const NAMES: [&'static str; 20] = [
        "nu_tilde_x",
        "nu_tilde_x_err",
        "nu_tilde_y",
        "nu_tilde_y_err",
        "mode_correlation_nu_tilde",
        "c_x",
        "c_x_err",
        "c_y",
        "c_y_err",
        "mode_correlation_c",
        "c_raw_x",
        "c_raw_x_err",
        "c_raw_y",
        "c_raw_y_err",
        "mode_correlation_c_raw",
        "c_int_x",
        "c_int_x_err",
        "c_int_y",
        "c_int_y_err",
        "mode_correlation_c_int",
    ];

    /// Every field by name, in the order of [`ModeCheckReport::NAMES`].
    pub fn numbers(&self) -> Vec<(&'static str, f64)> {
        let values = [
            self.nu_tilde_x,
            self.nu_tilde_x_err,
            self.nu_tilde_y,
            self.nu_tilde_y_err,
            self.mode_correlation_nu_tilde,
            self.c_x,
            self.c_x_err,
            self.c_y,
            self.c_y_err,
            self.mode_correlation_c,
            self.c_raw_x,
            self.c_raw_x_err,
            self.c_raw_y,
            self.c_raw_y_err,
            self.mode_correlation_c_raw,
            self.c_int_x,
            self.c_int_x_err,
            self.c_int_y,
            self.c_int_y_err,
            self.mode_correlation_c_int,
        ];
        Self::NAMES.into_iter().zip(values).collect()
    }
}

impl PointReport {
    /// The estimator the record was analysed with; records written before
    /// the setting was recorded used the paper's fitted C(0).
    pub fn estimator(&self) -> Result<Estimator, AnalysisError> {
        match self.estimator.as_str() {
            "" => Ok(Estimator::Fit),
            name => Estimator::parse(name).ok_or_else(|| {
                AnalysisError::invalid("estimator", format!("{name:?}"), "must be weighted, fit, raw or integral")
            }),
        }
    }

    /// This size's numbers on one estimator's route, for the N -> infinity
    /// fit (NaN where the record lacks the route).
    pub fn size_point(&self, n_particles: usize, estimator: Estimator) -> SizePoint {
        let (nu, nu_err, nup, nup_err, cov) = match estimator {
            Estimator::Fit => (
                self.nu_tilde,
                self.nu_tilde_err,
                self.nu_tilde_prime,
                self.nu_tilde_prime_err,
                self.cov_nu_tilde_nu_tilde_prime,
            ),
            Estimator::Raw => (
                self.nu_tilde,
                self.nu_tilde_err,
                self.nu_tilde_prime_raw,
                self.nu_tilde_prime_raw_err,
                self.cov_nu_tilde_nu_tilde_prime_raw,
            ),
            Estimator::Weighted => (
                self.nu_tilde_w,
                self.nu_tilde_w_err,
                self.nu_tilde_prime_w,
                self.nu_tilde_prime_w_err,
                self.cov_nu_tilde_nu_tilde_prime_w,
            ),
            Estimator::Integral => (
                self.nu_tilde_int,
                self.nu_tilde_int_err,
                self.nu_tilde_prime_int,
                self.nu_tilde_prime_int_err,
                self.cov_nu_tilde_nu_tilde_prime_int,
            ),
        };
        SizePoint {
            n_particles: n_particles as f64,
            nu_tilde: Estimate { value: nu, err: nu_err },
            nu_tilde_prime: Estimate { value: nup, err: nup_err },
            cov: (!cov.is_nan()).then_some(cov),
        }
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
    /// c_inf by the fitted C(0).
    c_inf_fit,
    /// Its error.
    c_inf_fit_err,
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
    /// nu~_inf of the fitted route.
    nu_tilde_inf_fit,
    /// Its error.
    nu_tilde_inf_fit_err,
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
        for e in [Estimator::Fit, Estimator::Raw, Estimator::Weighted, Estimator::Integral] {
            let (c, nu) = match route(e) {
                Ok(r) => ((r.c_inf.value, r.c_inf.err), (r.nu_tilde.intercept.value, r.nu_tilde.intercept.err)),
                Err(_) => ((nan, nan), (nan, nan)),
            };
            match e {
                Estimator::Fit => {
                    (out.c_inf_paper, out.c_inf_paper_err) = c;
                    (out.c_inf_fit, out.c_inf_fit_err) = c;
                    (out.nu_tilde_inf_fit, out.nu_tilde_inf_fit_err) = nu;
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

    /// A point whose routes lie on exact lines in 1/N: the fit route's
    /// nu~' / nu~ -> 1.2 and the integral route's -> 1.0 at N -> infinity.
    fn point(n: usize, estimator: &str) -> PointReport {
        let x = 1.0 / n as f64;
        PointReport {
            estimator: estimator.into(),
            modes: "both".into(),
            fit_window: "0.8:0.2".into(),
            nu_tilde: 0.2 - 10.0 * x,
            nu_tilde_err: 0.001,
            nu_tilde_prime: 0.24 + 20.0 * x,
            nu_tilde_prime_err: 0.001,
            nu_tilde_int: 0.18 - 30.0 * x,
            nu_tilde_int_err: 0.001,
            nu_tilde_prime_int: 0.18 + 5.0 * x,
            nu_tilde_prime_int_err: 0.001,
            ..Default::default()
        }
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
        assert_eq!(v.c_inf_fit, v.c_inf_paper);
        // The raw route needs nu_tilde_prime_raw, which these points lack.
        assert!(v.c_inf_raw.is_nan());
        // Points analysed with different estimators do not mix.
        let mixed = [point(1000, "integral"), point(2000, "fit")];
        let pairs: Vec<(usize, &PointReport)> = [1000, 2000].into_iter().zip(&mixed).collect();
        let e = ExtrapolationReport::from_points(&pairs).unwrap_err().to_string();
        assert!(e.contains("different estimators") && e.contains("integral") && e.contains("fit"), "{e}");
    }

    /// NaN is written as JSON null and read back as NaN; a record missing
    /// fields (an older granflux's) reads them as NaN; the correlation's
    /// null entries read back as NaN.
    #[test]
    fn records_round_trip_through_json_with_nan_as_null() {
        let mut r = PointRecord { report: point(1000, "fit"), ..Default::default() };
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
        assert_eq!((old.report.nu_tilde, old.report.n_runs), (0.5, 3));
        assert!(old.report.c.is_nan() && old.c_lag.is_empty());
        assert_eq!(old.report.estimator().unwrap(), Estimator::Fit);
        let x = ExtrapolationReport::from_points(&[(1000, &r.report), (2000, &point(2000, "fit"))]).unwrap();
        let back: ExtrapolationReport = serde_json::from_str(&serde_json::to_string(&x).unwrap()).unwrap();
        assert_eq!(back.c_inf, x.c_inf);
        assert!(back.nu_tilde_chi2_per_dof.is_nan(), "two sizes leave no degree of freedom");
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
