//! The whole analysis of one parameter point: runs -> pooled C_perp -> fit
//! -> nu~, c, nu~' with jackknife errors (physics.md section 5).
//!
//! The series are cut into independent groups: one per run when there are
//! two or more runs ([`ErrorMethod::JackknifeRuns`]), else contiguous blocks
//! of the single run ([`ErrorMethod::BlockJackknife`]; a pair (t, t + l)
//! belongs to the block holding its origin t). Each group carries its lag
//! sums and temperature sum, so the pooled correlation of any selection of
//! groups is a ratio of sums. Every delete-one estimate re-runs the whole
//! pipeline on the remaining groups, window selection included, so the
//! error covers everything the estimator does.

use crate::AnalysisError;
use crate::correlation::{LagSums, lag_sums};
use crate::error::lag_text;
use crate::fit::{ExpFit, FitWindow, MIN_WINDOW_LAGS, fit_exponential};
use crate::jackknife::{Estimate, jackknife_covariance, jackknife_error};
use crate::transport::{PointParams, transport};

/// What C is divided by (physics.md section 5). Always reported with the
/// result, since at finite density the two differ by a few percent.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Normalization {
    /// v_th(0)^2: the samples as stored (the paper's choice).
    #[default]
    T0,
    /// v_th(T)^2 = 2 T: each run's C divided by that run's mean T_g / T0.
    Measured,
}

impl Normalization {
    /// Name used on the command line and in tables: `t0` or `measured`.
    pub fn name(&self) -> &'static str {
        match self {
            Normalization::T0 => "t0",
            Normalization::Measured => "measured",
        }
    }
}

/// Which transverse modes enter C.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Modes {
    /// W_perp = sum v_y exp(i k_m x) only (the paper's single mode).
    #[default]
    X,
    /// Pool it with the equivalent mode sum v_x exp(i k_m y): lag sums and
    /// pair counts add, so C is their common average.
    Both,
}

impl Modes {
    /// Name used on the command line and in tables: `x` or `both`.
    pub fn name(&self) -> &'static str {
        match self {
            Modes::X => "x",
            Modes::Both => "both",
        }
    }
}

/// How far the correlation is computed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum MaxLag {
    /// Start at 512 lags and double until C has fallen below the window's
    /// lower fraction within the first half of the lags (so the output also
    /// shows the tail), capped at half the shortest run.
    #[default]
    Auto,
    /// Exactly this many lags (in samples).
    Samples(usize),
}

/// Default number of blocks of the block jackknife: enough groups for a
/// usable variance estimate (its relative error is about 1 / sqrt(2 (G - 1))
/// = 18 %), few enough that blocks stay much longer than tau0.
pub const DEFAULT_BLOCKS: usize = 16;

/// Blocks shorter than this many tau0 get a warning: neighbouring blocks'
/// estimates are then correlated and the block jackknife underestimates.
pub const MIN_BLOCK_TAU0: f64 = 20.0;

/// Everything the pipeline needs besides the series.
#[derive(Debug, Clone, PartialEq)]
pub struct AnalysisConfig {
    /// Sampling interval, in t*.
    pub sample_interval: f64,
    /// Physical parameters (N, density, omega0).
    pub params: PointParams,
    /// Fit window.
    pub window: FitWindow,
    /// Normalisation of C.
    pub normalization: Normalization,
    /// Modes pooled.
    pub modes: Modes,
    /// Lags computed.
    pub max_lag: MaxLag,
    /// Blocks of the block jackknife (used only with a single run).
    pub n_blocks: usize,
}

impl AnalysisConfig {
    /// The defaults: window 0.8:0.2, v_th(0) normalisation, mode x, automatic
    /// max lag, [`DEFAULT_BLOCKS`] blocks.
    pub fn new(sample_interval: f64, params: PointParams) -> Self {
        AnalysisConfig {
            sample_interval,
            params,
            window: FitWindow::default(),
            normalization: Normalization::default(),
            modes: Modes::default(),
            max_lag: MaxLag::default(),
            n_blocks: DEFAULT_BLOCKS,
        }
    }
}

/// The columns of one run that the analysis reads (all the same length).
#[derive(Debug, Clone, Copy)]
pub struct RunSeries<'a> {
    /// Re W_perp, in v_th(0).
    pub w_re: &'a [f64],
    /// Im W_perp.
    pub w_im: &'a [f64],
    /// Re of the y mode.
    pub wy_re: &'a [f64],
    /// Im of the y mode.
    pub wy_im: &'a [f64],
    /// T_g / T0.
    pub temperature: &'a [f64],
}

impl RunSeries<'_> {
    fn len(&self) -> usize {
        self.w_re.len()
    }

    fn check(&self, run: usize) -> Result<(), AnalysisError> {
        let n = self.len();
        for (what, len) in [
            ("w_im", self.w_im.len()),
            ("wy_re", self.wy_re.len()),
            ("wy_im", self.wy_im.len()),
            ("temperature", self.temperature.len()),
        ] {
            if len != n {
                return Err(AnalysisError::LengthMismatch { what, expected: n, found: len });
            }
        }
        let finite = |xs: &[f64]| xs.iter().all(|x| x.is_finite());
        if !(finite(self.w_re) && finite(self.w_im) && finite(self.wy_re) && finite(self.wy_im)) {
            return Err(AnalysisError::NonFinite { what: format!("run {run}: a W sample") });
        }
        if !self.temperature.iter().all(|t| t.is_finite() && *t > 0.0) {
            return Err(AnalysisError::NonFinite { what: format!("run {run}: a temperature sample (or it is <= 0)") });
        }
        Ok(())
    }
}

/// How the errors were estimated.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ErrorMethod {
    /// Delete-one jackknife over independent runs.
    JackknifeRuns {
        /// Runs.
        n_runs: usize,
    },
    /// Delete-one jackknife over contiguous blocks of a single run.
    BlockJackknife {
        /// Blocks.
        n_blocks: usize,
        /// Samples per block (the last block takes the remainder).
        block_len: usize,
    },
}

impl ErrorMethod {
    /// `jackknife_runs` or `block_jackknife`.
    pub fn name(&self) -> &'static str {
        match self {
            ErrorMethod::JackknifeRuns { .. } => "jackknife_runs",
            ErrorMethod::BlockJackknife { .. } => "block_jackknife",
        }
    }

    /// Number of jackknife groups.
    pub fn n_groups(&self) -> usize {
        match *self {
            ErrorMethod::JackknifeRuns { n_runs } => n_runs,
            ErrorMethod::BlockJackknife { n_blocks, .. } => n_blocks,
        }
    }
}

/// The result for one parameter point.
#[derive(Debug, Clone, PartialEq)]
pub struct PointAnalysis {
    /// Runs analysed.
    pub n_runs: usize,
    /// How the errors were estimated.
    pub error_method: ErrorMethod,
    /// Pooled, normalised C(l) for l = 0..=max_lag.
    pub correlation: Vec<f64>,
    /// Jackknife error of each C(l).
    pub correlation_err: Vec<f64>,
    /// Pairs behind each C(l) (both modes counted when pooled).
    pub n_pairs: Vec<u64>,
    /// The fit of the pooled C.
    pub fit: ExpFit,
    /// Decay time tau0, t*.
    pub tau0: Estimate,
    /// Fitted C(0).
    pub c0_fit: Estimate,
    /// Raw C(0).
    pub c0_raw: Estimate,
    /// nu~ (2.10).
    pub nu_tilde: Estimate,
    /// c (2.11) from the fitted C(0).
    pub c: Estimate,
    /// c from the raw C(0).
    pub c_raw: Estimate,
    /// nu~' = c nu~.
    pub nu_tilde_prime: Estimate,
    /// nu~' with c from the raw C(0).
    pub nu_tilde_prime_raw: Estimate,
    /// Jackknife covariance of nu~ and nu~' (for the c_inf error).
    pub cov_nu_tilde_nu_tilde_prime: f64,
    /// Jackknife covariance of nu~ and nu~' from the raw C(0).
    pub cov_nu_tilde_nu_tilde_prime_raw: f64,
    /// Mean T_g / T0 over all samples.
    pub temperature_mean: Estimate,
    /// Things the caller should show the user (e.g. short blocks).
    pub warnings: Vec<String>,
}

struct Group {
    run: usize,
    sums: LagSums,
    t_sum: f64,
    t_count: usize,
}

/// The scalar outputs of one pass of the pipeline.
#[derive(Debug, Clone, Copy)]
struct Pass {
    fit: ExpFit,
    values: [f64; 9],
}

const TAU0: usize = 0;
const C0_FIT: usize = 1;
const C0_RAW: usize = 2;
const NU: usize = 3;
const C: usize = 4;
const C_RAW: usize = 5;
const NU_PRIME: usize = 6;
const NU_PRIME_RAW: usize = 7;
const T_MEAN: usize = 8;

fn build_groups(
    runs: &[RunSeries<'_>],
    modes: Modes,
    max_lag: usize,
    n_blocks: usize,
) -> Result<(Vec<Group>, ErrorMethod), AnalysisError> {
    let mut groups = Vec::new();
    let add_modes = |run: &RunSeries<'_>, start: usize, end: usize| -> Result<LagSums, AnalysisError> {
        let mut sums = lag_sums(run.w_re, run.w_im, start, end, max_lag)?;
        if modes == Modes::Both {
            let y = lag_sums(run.wy_re, run.wy_im, start, end, max_lag)?;
            sums.add_scaled(&y, 1.0);
        }
        Ok(sums)
    };
    let method = if runs.len() >= 2 {
        for (k, run) in runs.iter().enumerate() {
            groups.push(Group {
                run: k,
                sums: add_modes(run, 0, run.len())?,
                t_sum: run.temperature.iter().sum(),
                t_count: run.len(),
            });
        }
        ErrorMethod::JackknifeRuns { n_runs: runs.len() }
    } else {
        let run = &runs[0];
        let n = run.len();
        let block_len = n / n_blocks;
        for b in 0..n_blocks {
            let start = b * block_len;
            let end = if b + 1 == n_blocks { n } else { start + block_len };
            groups.push(Group {
                run: 0,
                sums: add_modes(run, start, end)?,
                t_sum: run.temperature[start..end].iter().sum(),
                t_count: end - start,
            });
        }
        ErrorMethod::BlockJackknife { n_blocks, block_len }
    };
    Ok((groups, method))
}

/// Pooled normalised correlation and mean temperature of all groups but
/// `skip`.
fn pooled(groups: &[Group], skip: Option<usize>, n_runs: usize, normalization: Normalization) -> (Vec<f64>, f64) {
    let mut t_sum = vec![0.0; n_runs];
    let mut t_count = vec![0usize; n_runs];
    for (g, group) in groups.iter().enumerate() {
        if Some(g) != skip {
            t_sum[group.run] += group.t_sum;
            t_count[group.run] += group.t_count;
        }
    }
    let mut total = LagSums::zeros(groups[0].sums.max_lag());
    for (g, group) in groups.iter().enumerate() {
        if Some(g) != skip {
            let weight = match normalization {
                Normalization::T0 => 1.0,
                Normalization::Measured => t_count[group.run] as f64 / t_sum[group.run],
            };
            total.add_scaled(&group.sums, weight);
        }
    }
    let t_mean = t_sum.iter().sum::<f64>() / t_count.iter().sum::<usize>() as f64;
    (total.correlation(), t_mean)
}

fn pass(c: &[f64], t_mean: f64, cfg: &AnalysisConfig) -> Result<Pass, AnalysisError> {
    let fit = fit_exponential(c, cfg.sample_interval, &cfg.window)?;
    let t = transport(fit.tau0, fit.c0_fit, fit.c0_raw, &cfg.params);
    Ok(Pass {
        fit,
        values: [
            fit.tau0,
            fit.c0_fit,
            fit.c0_raw,
            t.nu_tilde,
            t.c,
            t.c_raw,
            t.nu_tilde_prime,
            t.nu_tilde_prime_raw,
            t_mean,
        ],
    })
}

fn check_config(runs: &[RunSeries<'_>], cfg: &AnalysisConfig) -> Result<usize, AnalysisError> {
    if runs.is_empty() {
        return Err(AnalysisError::TooFewGroups { what: "analysis (no runs given)", found: 0 });
    }
    if !(cfg.sample_interval.is_finite() && cfg.sample_interval > 0.0) {
        return Err(AnalysisError::invalid("sample-interval", cfg.sample_interval, "must be a finite number > 0 (t*)"));
    }
    for (k, run) in runs.iter().enumerate() {
        run.check(k)?;
    }
    let n_min = runs.iter().map(RunSeries::len).min().unwrap_or(0);
    // Each block (or run) must hold a fit window twice over.
    let min_len = 2 * MIN_WINDOW_LAGS;
    if n_min < min_len {
        return Err(AnalysisError::TooShort { what: "the shortest run".into(), found: n_min, needed: min_len });
    }
    if runs.len() == 1 && !(2..=n_min / min_len).contains(&cfg.n_blocks) {
        return Err(AnalysisError::invalid(
            "blocks",
            cfg.n_blocks,
            format!("must be between 2 and {} for a run of {n_min} samples", n_min / min_len),
        ));
    }
    Ok(n_min)
}

/// Analyses the runs of one parameter point.
///
/// ```
/// use granflux_analysis::pipeline::{AnalysisConfig, RunSeries, analyze_point};
/// use granflux_analysis::transport::PointParams;
/// // A deterministic, exactly exponential "series" is enough to see the plumbing:
/// // W(t) = exp(-t dt / (2 tau)) has C(l) proportional to exp(-l dt / (2 tau)).
/// let n = 4000;
/// let re: Vec<f64> = (0..n).map(|t| (-(t as f64) * 0.1 / 2.0).exp()).collect();
/// let zeros = vec![0.0; n];
/// let temps = vec![1.0; n];
/// let run = RunSeries { w_re: &re, w_im: &zeros, wy_re: &zeros, wy_im: &zeros, temperature: &temps };
/// let cfg = AnalysisConfig::new(0.1, PointParams::new(1000, 0.01, 0.0).unwrap());
/// let a = analyze_point(&[run, run], &cfg).unwrap();
/// assert_eq!(a.error_method.name(), "jackknife_runs");
/// assert!(a.tau0.value > 0.0);
/// ```
pub fn analyze_point(runs: &[RunSeries<'_>], cfg: &AnalysisConfig) -> Result<PointAnalysis, AnalysisError> {
    let n_min = check_config(runs, cfg)?;
    let cap = (n_min / 2).max(MIN_WINDOW_LAGS);
    let (groups, error_method, full) = match cfg.max_lag {
        MaxLag::Samples(m) => {
            if m < MIN_WINDOW_LAGS || m >= n_min {
                return Err(AnalysisError::invalid(
                    "max-lag",
                    lag_text(m, cfg.sample_interval),
                    format!(
                        "must be between {} and {} t* (the shortest run)",
                        lag_text(MIN_WINDOW_LAGS, cfg.sample_interval),
                        lag_text(n_min - 1, cfg.sample_interval)
                    ),
                ));
            }
            let (groups, method) = build_groups(runs, cfg.modes, m, cfg.n_blocks)?;
            let full = pooled(&groups, None, runs.len(), cfg.normalization);
            (groups, method, full)
        }
        MaxLag::Auto => {
            let mut m = match cfg.window.last_lag_hint(cfg.sample_interval) {
                Some(last) => (2 * last).max(512),
                None => 512,
            }
            .min(cap);
            loop {
                let (groups, method) = build_groups(runs, cfg.modes, m, cfg.n_blocks)?;
                let full = pooled(&groups, None, runs.len(), cfg.normalization);
                let decayed = match cfg.window {
                    FitWindow::Fractions { lower, .. } => {
                        let c = &full.0;
                        c[..=m / 2].iter().any(|&x| x.is_nan() || x < lower * c[0])
                    }
                    FitWindow::Lags { .. } => true,
                };
                if decayed || m >= cap {
                    break (groups, method, full);
                }
                m = (2 * m).min(cap);
            }
        }
    };
    let n_runs = runs.len();
    let all = pass(&full.0, full.1, cfg)?;
    let label = |g: usize| match error_method {
        ErrorMethod::JackknifeRuns { .. } => format!("run {g}"),
        ErrorMethod::BlockJackknife { .. } => format!("block {g}"),
    };
    let mut loo_values: Vec<[f64; 9]> = Vec::with_capacity(groups.len());
    let mut loo_c: Vec<Vec<f64>> = Vec::with_capacity(groups.len());
    for g in 0..groups.len() {
        let (c, t_mean) = pooled(&groups, Some(g), n_runs, cfg.normalization);
        let p = pass(&c, t_mean, cfg).map_err(|e| AnalysisError::Jackknife { group: label(g), source: Box::new(e) })?;
        loo_values.push(p.values);
        loo_c.push(c);
    }
    let column = |k: usize| -> Vec<f64> { loo_values.iter().map(|v| v[k]).collect() };
    let estimate = |k: usize| -> Result<Estimate, AnalysisError> {
        Ok(Estimate { value: all.values[k], err: jackknife_error(&column(k))? })
    };
    let correlation_err = (0..full.0.len())
        .map(|l| jackknife_error(&loo_c.iter().map(|c| c[l]).collect::<Vec<_>>()))
        .collect::<Result<Vec<_>, _>>()?;
    let mut n_pairs = vec![0u64; full.0.len()];
    for group in &groups {
        for (total, p) in n_pairs.iter_mut().zip(&group.sums.pairs) {
            *total += p;
        }
    }
    let tau0 = estimate(TAU0)?;
    let mut warnings = Vec::new();
    if let ErrorMethod::BlockJackknife { n_blocks, block_len } = error_method {
        let block_tau = block_len as f64 * cfg.sample_interval;
        if block_tau < MIN_BLOCK_TAU0 * tau0.value {
            warnings.push(format!(
                "block jackknife: {n_blocks} blocks of {block_tau} t* are only {:.1} tau0 long (want >= {MIN_BLOCK_TAU0}); \
                 errors may be underestimated: run longer or use independent runs",
                block_tau / tau0.value
            ));
        }
    }
    Ok(PointAnalysis {
        n_runs,
        error_method,
        correlation: full.0,
        correlation_err,
        n_pairs,
        fit: all.fit,
        tau0,
        c0_fit: estimate(C0_FIT)?,
        c0_raw: estimate(C0_RAW)?,
        nu_tilde: estimate(NU)?,
        c: estimate(C)?,
        c_raw: estimate(C_RAW)?,
        nu_tilde_prime: estimate(NU_PRIME)?,
        nu_tilde_prime_raw: estimate(NU_PRIME_RAW)?,
        cov_nu_tilde_nu_tilde_prime: jackknife_covariance(&column(NU), &column(NU_PRIME))?,
        cov_nu_tilde_nu_tilde_prime_raw: jackknife_covariance(&column(NU), &column(NU_PRIME_RAW))?,
        temperature_mean: estimate(T_MEAN)?,
        warnings,
    })
}
