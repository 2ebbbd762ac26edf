//! The whole analysis of one parameter point: runs -> pooled C_perp -> fit
//! -> nu~, c, nu~' with jackknife errors (docs/physics.md section 5).
//!
//! The series are cut into independent groups: one per run when there are
//! two or more runs ([`ErrorMethod::JackknifeRuns`]), else contiguous blocks
//! of the single run ([`ErrorMethod::BlockJackknife`]; a pair (t, t + l)
//! belongs to the block holding its origin t). Each group carries its lag
//! sums and temperature sum, so the pooled correlation of any selection of
//! groups is a ratio of sums. Every delete-one estimate re-runs the whole
//! pipeline on the remaining groups, window selection included, so the
//! error covers everything the estimator does.
//!
//! Both transverse modes are pooled by default ([`Modes`]); each group
//! holds both modes of its run (or block), so the jackknife error of the
//! pooled estimate includes their correlation, and [`ModeCheck`] reports
//! each mode alone on the same groups. Three routes from C to (nu~, c, nu~')
//! are computed on every pass ([`Estimator`]): the paper's fitted C(0), the
//! raw C(0), and the integrated correlation time with a fitted tail.

use crate::AnalysisError;
use crate::correlation::{LagSums, lag_sums};
use crate::error::lag_text;
use crate::fit::{ExpFit, FitWindow, MIN_WINDOW_LAGS, fit_exponential, integrated_time, weighted_decay_time};
use crate::jackknife::{Estimate, jackknife_covariance, jackknife_error};
use crate::transport::{PointParams, transport};

/// What C is divided by (docs/physics.md section 5). Always reported with the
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
///
/// The default pools both: the box is isotropic, so the two modes are
/// statistically equivalent, and each run group carries both, so the
/// jackknife over runs (or blocks) accounts for any correlation between
/// them (they share the particles). `x` is the paper's single mode, one
/// setting away.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Modes {
    /// W_perp = sum v_y exp(i k_m x) only (the paper's single mode).
    X,
    /// Pool it with the equivalent mode sum v_x exp(i k_m y): lag sums and
    /// pair counts add, so C is their common average.
    #[default]
    Both,
}

impl Modes {
    /// Every accepted name, for error messages.
    pub const NAMES: &'static str = "\"both\" (every equivalent mode) or \"x\" (the paper's single mode)";

    /// Name used on the command line and in tables: `x` or `both`.
    pub fn name(&self) -> &'static str {
        match self {
            Modes::X => "x",
            Modes::Both => "both",
        }
    }

    /// Parses a name written by [`Modes::name`].
    pub fn parse(s: &str) -> Option<Modes> {
        match s {
            "x" => Some(Modes::X),
            "both" => Some(Modes::Both),
            _ => None,
        }
    }
}

/// Which route from C to (nu~, c, nu~') feeds the N -> infinity limit.
/// Every analysis computes all four; the estimator only says which one a
/// sweep extrapolates and reports as its c_inf (the paper's is always
/// reported beside it).
///
/// Why `Raw` is the default (measured on the same stored MD runs,
/// docs/benchmarks-log.md, "Elastic control to N = 4000, and the default
/// estimator"): the rule is the smallest error per CPU-second among the
/// routes whose N -> infinity limits pass the elastic checks. The
/// paper's route (`Paper`) fails the elastic control (c_inf(alpha = 1) = 1.029 +- 0.016
/// at N <= 4000, 1.078 +- 0.030 at N <= 2000: the fitted C0 overestimates the
/// flat-started C(0)). `Integral` has the smallest error but its nu~_inf(alpha = 1)
/// lies 3.5 sigma below the first-Sonine value (nu~_int(N) is not linear in
/// 1/N up to N = 4000), a bias the c control cannot see (at omega0 = 0 its c is
/// the raw C(0)'s). `Raw` passes the control (1.003 +- 0.012), keeps the fitted
/// tau0 (nu~_inf on theory) and needs ~4x less CPU than `Paper` to the same
/// c_inf error at alpha = 0.8. `Weighted` is `Raw` with tau0 from the
/// inverse-variance weighted fit of the same window
/// ([`crate::fit::weighted_decay_time`]): the same c_inf and control within
/// a fraction of their errors on every stored Fig. 6 run, with 10-14 % less
/// error on c_inf at alpha <= 0.85 and on nu~_inf everywhere, so 1.2-1.35x
/// less CPU to a given error (docs/benchmarks-log.md, "A weighted fit of
/// tau0"). It is the default.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Estimator {
    /// The paper's: tau0 and C0 from the exponential fit, c from the fitted
    /// C0 (eq. 2.11). Named `paper` (`fit` is read as the same).
    Paper,
    /// tau0 from the (unweighted) fit, c from the raw C(0) (lag 0).
    Raw,
    /// tau0 from the inverse-variance weighted fit over the same window, c
    /// from the raw C(0). The default.
    #[default]
    Weighted,
    /// The integrated correlation time tau_int = int_0^inf C / C(0), the
    /// measured C integrated up to the end of the fit window plus the
    /// fitted exponential's tail beyond it; nu~ and c from tau_int and the
    /// raw C(0) (the finite-k short-time part enters as measured).
    Integral,
}

impl Estimator {
    /// Every accepted name, for error messages.
    pub const NAMES: &'static str = "\"weighted\" (raw C(0), tau0 from the inverse-variance weighted fit; the default), \"paper\" (the paper's fitted C(0), eq. 2.11; \"fit\" is read as the same), \"raw\" (raw C(0), fitted tau0) or \"integral\" (integrated correlation time with a fitted tail, raw C(0))";

    /// Every route, the paper's first.
    pub const ALL: [Estimator; 4] = [Estimator::Paper, Estimator::Raw, Estimator::Weighted, Estimator::Integral];

    /// Name used in sweep files, on the command line and in tables; also
    /// the suffix of the route's columns (`c_paper`, `c_weighted`, ...).
    pub fn name(&self) -> &'static str {
        match self {
            Estimator::Paper => "paper",
            Estimator::Raw => "raw",
            Estimator::Weighted => "weighted",
            Estimator::Integral => "integral",
        }
    }

    /// Parses a name written by [`Estimator::name`], or `fit`, the paper's
    /// route's name in files written by older granflux.
    pub fn parse(s: &str) -> Option<Estimator> {
        match s {
            "paper" | "fit" => Some(Estimator::Paper),
            "raw" => Some(Estimator::Raw),
            "weighted" => Some(Estimator::Weighted),
            "integral" => Some(Estimator::Integral),
            _ => None,
        }
    }

    /// The names of this route's nu~, c and nu~' among the fields of a
    /// `PointReport` (and so the columns of the `points` and `shells`
    /// tables; each has an `_err` beside it): the route's name as a suffix.
    /// The plain `nu_tilde`, `c` and `nu_tilde_prime` hold the route that
    /// the record's `estimator` names ([`RouteColumns::CHOSEN`]).
    pub fn columns(&self) -> RouteColumns {
        let (nu_tilde, c, nu_tilde_prime, cov) = match self {
            Estimator::Paper => {
                ("nu_tilde_paper", "c_paper", "nu_tilde_prime_paper", "cov_nu_tilde_nu_tilde_prime_paper")
            }
            Estimator::Raw => ("nu_tilde_raw", "c_raw", "nu_tilde_prime_raw", "cov_nu_tilde_nu_tilde_prime_raw"),
            Estimator::Weighted => {
                ("nu_tilde_weighted", "c_weighted", "nu_tilde_prime_weighted", "cov_nu_tilde_nu_tilde_prime_weighted")
            }
            Estimator::Integral => {
                ("nu_tilde_integral", "c_integral", "nu_tilde_prime_integral", "cov_nu_tilde_nu_tilde_prime_integral")
            }
        };
        RouteColumns { nu_tilde, c, nu_tilde_prime, cov }
    }
}

/// The field (and column) names of one route's numbers ([`Estimator::columns`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RouteColumns {
    /// nu~ of the route.
    pub nu_tilde: &'static str,
    /// c of the route.
    pub c: &'static str,
    /// nu~' = c nu~ of the route.
    pub nu_tilde_prime: &'static str,
    /// The covariance of the route's nu~ and nu~' (no `_err`).
    pub cov: &'static str,
}

impl RouteColumns {
    /// The plain names: the route that the record's analysis settings chose.
    pub const CHOSEN: RouteColumns = RouteColumns {
        nu_tilde: "nu_tilde",
        c: "c",
        nu_tilde_prime: "nu_tilde_prime",
        cov: "cov_nu_tilde_nu_tilde_prime",
    };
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
    /// Route extrapolated (every route is computed; see [`Estimator`]).
    pub estimator: Estimator,
    /// Lags computed.
    pub max_lag: MaxLag,
    /// Blocks of the block jackknife (used only with a single run).
    pub n_blocks: usize,
}

impl AnalysisConfig {
    /// The defaults: window 0.8:0.2, v_th(0) normalisation, both modes, the
    /// weighted estimator (raw C(0), weighted-fit tau0; the paper's route is computed beside it), automatic max
    /// lag, [`DEFAULT_BLOCKS`] blocks.
    pub fn new(sample_interval: f64, params: PointParams) -> Self {
        AnalysisConfig {
            sample_interval,
            params,
            window: FitWindow::default(),
            normalization: Normalization::default(),
            modes: Modes::default(),
            estimator: Estimator::default(),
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
    /// Further modes equivalent to these two, (re, im) each: the other
    /// vectors of a shell beyond its first two (docs/physics.md 5b; empty
    /// for shell 1). Pooled with `wy` whenever both modes are.
    pub extra: &'a [(&'a [f64], &'a [f64])],
}

impl<'a> RunSeries<'a> {
    /// A run's series from the modes of one shell, its first two vectors
    /// as `w` and `wy` and the rest as `extra` (the order
    /// `TimeSeries::shell_modes` gives); `None` with fewer than two modes.
    pub fn from_modes(modes: &'a [(&'a [f64], &'a [f64])], temperature: &'a [f64]) -> Option<Self> {
        let [(w_re, w_im), (wy_re, wy_im), extra @ ..] = modes else { return None };
        Some(RunSeries { w_re, w_im, wy_re, wy_im, temperature, extra })
    }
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
        for (re, im) in self.extra {
            for (what, len) in [("extra mode re", re.len()), ("extra mode im", im.len())] {
                if len != n {
                    return Err(AnalysisError::LengthMismatch { what, expected: n, found: len });
                }
            }
        }
        let finite = |xs: &[f64]| xs.iter().all(|x| x.is_finite());
        let extra_finite = self.extra.iter().all(|(re, im)| finite(re) && finite(im));
        if !(extra_finite && finite(self.w_re) && finite(self.w_im) && finite(self.wy_re) && finite(self.wy_im)) {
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
    /// Integrated correlation time tau_int (t*), [`Estimator::Integral`].
    pub tau_int: Estimate,
    /// nu~ (2.10) with tau_int in place of tau0.
    pub nu_tilde_int: Estimate,
    /// c (2.11) with tau_int and the raw C(0).
    pub c_int: Estimate,
    /// nu~' = c_int nu~_int.
    pub nu_tilde_prime_int: Estimate,
    /// Jackknife covariance of nu~_int and nu~'_int.
    pub cov_nu_tilde_nu_tilde_prime_int: f64,
    /// tau0 (t*) of the inverse-variance weighted fit, [`Estimator::Weighted`].
    pub tau0_w: Estimate,
    /// nu~ (2.10) with the weighted fit's tau0.
    pub nu_tilde_w: Estimate,
    /// c (2.11) with the weighted fit's tau0 and the raw C(0).
    pub c_w: Estimate,
    /// nu~' = c_w nu~_w.
    pub nu_tilde_prime_w: Estimate,
    /// Jackknife covariance of nu~_w and nu~'_w.
    pub cov_nu_tilde_nu_tilde_prime_w: f64,
    /// With both modes pooled: each mode alone on the same groups, and how
    /// correlated the two are (`None` for a single mode, or when a
    /// single-mode fit failed; a warning then says why).
    pub mode_check: Option<ModeCheck>,
    /// Mean T_g / T0 over all samples.
    pub temperature_mean: Estimate,
    /// Things the caller should show the user (e.g. short blocks).
    pub warnings: Vec<String>,
}

/// Quantities compared between the two modes, in [`ModeCheck`] order.
pub const MODE_CHECK_QUANTITIES: [&str; 4] = ["nu_tilde_paper", "c_paper", "c_raw", "c_integral"];

/// Each mode alone, on the same jackknife groups as the pooled analysis.
///
/// The pooled error is what the jackknife gives for the pooled estimate
/// (each group holds both modes of its runs, so their correlation is in
/// it); this only shows how much pooling bought: for two modes whose
/// estimates correlate with coefficient r, var(pooled) = var(single)
/// (1 + r) / 2.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ModeCheck {
    /// The x mode alone (the paper's): [`MODE_CHECK_QUANTITIES`].
    pub x: [Estimate; 4],
    /// The y mode alone.
    pub y: [Estimate; 4],
    /// Jackknife correlation coefficient of the x-only and y-only
    /// estimates, per quantity (NaN when an error is zero).
    pub correlation: [f64; 4],
}

/// One route's numbers at one N, for the N -> infinity fit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Route {
    /// c of the route.
    pub c: Estimate,
    /// nu~ of the route.
    pub nu_tilde: Estimate,
    /// nu~' = c nu~ of the route.
    pub nu_tilde_prime: Estimate,
    /// Jackknife covariance of nu~ and nu~'.
    pub cov: f64,
}

impl PointAnalysis {
    /// The numbers of one estimator's route.
    pub fn route(&self, estimator: Estimator) -> Route {
        match estimator {
            Estimator::Paper => Route {
                c: self.c,
                nu_tilde: self.nu_tilde,
                nu_tilde_prime: self.nu_tilde_prime,
                cov: self.cov_nu_tilde_nu_tilde_prime,
            },
            Estimator::Raw => Route {
                c: self.c_raw,
                nu_tilde: self.nu_tilde,
                nu_tilde_prime: self.nu_tilde_prime_raw,
                cov: self.cov_nu_tilde_nu_tilde_prime_raw,
            },
            Estimator::Weighted => Route {
                c: self.c_w,
                nu_tilde: self.nu_tilde_w,
                nu_tilde_prime: self.nu_tilde_prime_w,
                cov: self.cov_nu_tilde_nu_tilde_prime_w,
            },
            Estimator::Integral => Route {
                c: self.c_int,
                nu_tilde: self.nu_tilde_int,
                nu_tilde_prime: self.nu_tilde_prime_int,
                cov: self.cov_nu_tilde_nu_tilde_prime_int,
            },
        }
    }
}

struct Group {
    run: usize,
    x: LagSums,
    /// The y mode's sums (`None` when only x is analysed).
    y: Option<LagSums>,
    /// The further modes of the shell (empty unless both are analysed).
    extra: Vec<LagSums>,
    t_sum: f64,
    t_count: usize,
}

/// Which of a group's modes a pooled correlation takes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Take {
    X,
    Y,
    Both,
}

/// The scalar outputs of one pass of the pipeline.
#[derive(Debug, Clone, Copy)]
struct Pass {
    fit: ExpFit,
    values: [f64; N_VALUES],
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
const TAU_INT: usize = 9;
const NU_INT: usize = 10;
const C_INT: usize = 11;
const NU_PRIME_INT: usize = 12;
const TAU0_W: usize = 13;
const NU_W: usize = 14;
const C_W: usize = 15;
const NU_PRIME_W: usize = 16;
const N_VALUES: usize = 17;
/// Indices of [`MODE_CHECK_QUANTITIES`] in a pass's values.
const MODE_CHECK_INDEX: [usize; 4] = [NU, C, C_RAW, C_INT];

fn build_groups(
    runs: &[RunSeries<'_>],
    modes: Modes,
    max_lag: usize,
    n_blocks: usize,
) -> Result<(Vec<Group>, ErrorMethod), AnalysisError> {
    let mut groups = Vec::new();
    let group = |k: usize, run: &RunSeries<'_>, start: usize, end: usize| -> Result<Group, AnalysisError> {
        let x = lag_sums(run.w_re, run.w_im, start, end, max_lag)?;
        let (y, extra) = match modes {
            Modes::Both => (
                Some(lag_sums(run.wy_re, run.wy_im, start, end, max_lag)?),
                run.extra.iter().map(|(re, im)| lag_sums(re, im, start, end, max_lag)).collect::<Result<_, _>>()?,
            ),
            Modes::X => (None, Vec::new()),
        };
        Ok(Group { run: k, x, y, extra, t_sum: run.temperature[start..end].iter().sum(), t_count: end - start })
    };
    let method = if runs.len() >= 2 {
        for (k, run) in runs.iter().enumerate() {
            groups.push(group(k, run, 0, run.len())?);
        }
        ErrorMethod::JackknifeRuns { n_runs: runs.len() }
    } else {
        let run = &runs[0];
        let n = run.len();
        let block_len = n / n_blocks;
        for b in 0..n_blocks {
            let start = b * block_len;
            let end = if b + 1 == n_blocks { n } else { start + block_len };
            groups.push(group(0, run, start, end)?);
        }
        ErrorMethod::BlockJackknife { n_blocks, block_len }
    };
    Ok((groups, method))
}

/// Pooled normalised correlation and mean temperature of all groups but
/// `skip`, from the modes `take` selects.
fn pooled(
    groups: &[Group],
    skip: Option<usize>,
    n_runs: usize,
    normalization: Normalization,
    take: Take,
) -> (Vec<f64>, f64) {
    let mut t_sum = vec![0.0; n_runs];
    let mut t_count = vec![0usize; n_runs];
    for (g, group) in groups.iter().enumerate() {
        if Some(g) != skip {
            t_sum[group.run] += group.t_sum;
            t_count[group.run] += group.t_count;
        }
    }
    let mut total = LagSums::zeros(groups[0].x.max_lag());
    for (g, group) in groups.iter().enumerate() {
        if Some(g) != skip {
            let weight = match normalization {
                Normalization::T0 => 1.0,
                Normalization::Measured => t_count[group.run] as f64 / t_sum[group.run],
            };
            if take != Take::Y {
                total.add_scaled(&group.x, weight);
            }
            if take != Take::X
                && let Some(y) = &group.y
            {
                total.add_scaled(y, weight);
            }
            if take == Take::Both {
                for sums in &group.extra {
                    total.add_scaled(sums, weight);
                }
            }
        }
    }
    let t_mean = t_sum.iter().sum::<f64>() / t_count.iter().sum::<usize>() as f64;
    (total.correlation(), t_mean)
}

/// The take that the configured modes mean.
fn take_of(modes: Modes) -> Take {
    match modes {
        Modes::X => Take::X,
        Modes::Both => Take::Both,
    }
}

fn pass(c: &[f64], t_mean: f64, cfg: &AnalysisConfig) -> Result<Pass, AnalysisError> {
    let fit = fit_exponential(c, cfg.sample_interval, &cfg.window)?;
    let t = transport(fit.tau0, fit.c0_fit, fit.c0_raw, &cfg.params);
    let tau_int = integrated_time(c, cfg.sample_interval, &fit);
    // The integral route: tau_int in place of tau0, and the raw C(0).
    let ti = transport(tau_int, fit.c0_raw, fit.c0_raw, &cfg.params);
    // The weighted route: tau0 from the inverse-variance weighted fit over
    // the same window, and the raw C(0).
    let tau0_w = weighted_decay_time(c, cfg.sample_interval, &fit)?;
    let tw = transport(tau0_w, fit.c0_raw, fit.c0_raw, &cfg.params);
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
            tau_int,
            ti.nu_tilde,
            ti.c_raw,
            ti.nu_tilde_prime_raw,
            tau0_w,
            tw.nu_tilde,
            tw.c_raw,
            tw.nu_tilde_prime_raw,
        ],
    })
}

/// Both modes alone on the same groups: their estimates and the jackknife
/// correlation of the x-only and y-only values.
fn mode_check(groups: &[Group], n_runs: usize, cfg: &AnalysisConfig) -> Result<ModeCheck, AnalysisError> {
    let run = |take: Take| -> Result<([f64; N_VALUES], Vec<[f64; N_VALUES]>), AnalysisError> {
        let (c, t) = pooled(groups, None, n_runs, cfg.normalization, take);
        let all = pass(&c, t, cfg)?.values;
        let loo = (0..groups.len())
            .map(|g| {
                let (c, t) = pooled(groups, Some(g), n_runs, cfg.normalization, take);
                pass(&c, t, cfg).map(|p| p.values)
            })
            .collect::<Result<Vec<_>, _>>()?;
        Ok((all, loo))
    };
    let (x_all, x_loo) = run(Take::X)?;
    let (y_all, y_loo) = run(Take::Y)?;
    let col = |loo: &[[f64; N_VALUES]], k: usize| -> Vec<f64> { loo.iter().map(|v| v[k]).collect() };
    let mut check = ModeCheck { x: [Estimate::default(); 4], y: [Estimate::default(); 4], correlation: [f64::NAN; 4] };
    for (q, &k) in MODE_CHECK_INDEX.iter().enumerate() {
        let (xs, ys) = (col(&x_loo, k), col(&y_loo, k));
        let (ex, ey) = (jackknife_error(&xs)?, jackknife_error(&ys)?);
        check.x[q] = Estimate { value: x_all[k], err: ex };
        check.y[q] = Estimate { value: y_all[k], err: ey };
        if ex > 0.0 && ey > 0.0 {
            check.correlation[q] = jackknife_covariance(&xs, &ys)? / (ex * ey);
        }
    }
    Ok(check)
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
/// let run = RunSeries { w_re: &re, w_im: &zeros, wy_re: &re, wy_im: &zeros, temperature: &temps, extra: &[] };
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
            let full = pooled(&groups, None, runs.len(), cfg.normalization, take_of(cfg.modes));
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
                let full = pooled(&groups, None, runs.len(), cfg.normalization, take_of(cfg.modes));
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
    let mut loo_values: Vec<[f64; N_VALUES]> = Vec::with_capacity(groups.len());
    let mut loo_c: Vec<Vec<f64>> = Vec::with_capacity(groups.len());
    for g in 0..groups.len() {
        let (c, t_mean) = pooled(&groups, Some(g), n_runs, cfg.normalization, take_of(cfg.modes));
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
        for sums in std::iter::once(&group.x).chain(&group.y).chain(&group.extra) {
            for (total, p) in n_pairs.iter_mut().zip(&sums.pairs) {
                *total += p;
            }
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
    let mode_check = match cfg.modes {
        Modes::X => None,
        Modes::Both => match mode_check(&groups, n_runs, cfg) {
            Ok(m) => Some(m),
            Err(e) => {
                warnings.push(format!("single-mode comparison skipped (a single-mode fit failed: {e})"));
                None
            }
        },
    };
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
        tau_int: estimate(TAU_INT)?,
        nu_tilde_int: estimate(NU_INT)?,
        c_int: estimate(C_INT)?,
        nu_tilde_prime_int: estimate(NU_PRIME_INT)?,
        cov_nu_tilde_nu_tilde_prime_int: jackknife_covariance(&column(NU_INT), &column(NU_PRIME_INT))?,
        tau0_w: estimate(TAU0_W)?,
        nu_tilde_w: estimate(NU_W)?,
        c_w: estimate(C_W)?,
        nu_tilde_prime_w: estimate(NU_PRIME_W)?,
        cov_nu_tilde_nu_tilde_prime_w: jackknife_covariance(&column(NU_W), &column(NU_PRIME_W))?,
        mode_check,
        warnings,
    })
}
