//! The limit k -> 0 of c(k~^2), nu~(k~^2) or nu~'(k~^2) over many (N, shell)
//! points, with the model's error beside the statistical one
//! (docs/physics.md 5b).
//!
//! Every point below a cutoff in k~^2 is fitted, by weighted least squares,
//! with each of three forms:
//!
//! - `linear`: y = a + b k~^2 (the paper's line in 1/N, since k~^2 is
//!   proportional to 1/N at fixed density);
//! - `quadratic`: y = a + b k~^2 + q k~^4;
//! - `bounded`: y = a + b k~^2 / (1 + d k~^2), d >= 0, a Pade form that
//!   stays finite at large k (d profiled on a grid, then refined; the
//!   errors from the full three-parameter curvature at the optimum).
//!
//! and each of them jointly in (N, k) (`linear_box`, `linear_box2`, ...):
//! plus e (N / N_c)^p, p = 1 or 2, the box's distance to the shear
//! instability. Shell s of a box of N and shell 1 of N / s have the same k
//! but not the same box: measured at alpha = 0.8 (REPRODUCTION.md), c at
//! fixed k grows with N / N_c, the longest waves of a box near the
//! instability being strongly enhanced and coupled to the others. The
//! joint forms take that out, so the intercept a is the limit k -> 0 of a
//! box far from the instability. Where every point has the same N / N_c
//! (one size, or alpha = 1 where N_c is infinite) the box term is not
//! determined and the joint forms are not fitted.
//!
//! Each form's leave-one-out score is the sum over points of the squared
//! pull of the point against the fit made without it. The chosen form has
//! the lowest score among those whose chi^2 passes (p >= [`P_PASS`]); the
//! model error is the largest distance from the chosen intercept to the
//! intercept of any other passing form, and the total error adds it to the
//! statistical one in quadrature.
//!
//! The points are taken as independent. Shells of one box share its runs,
//! but linear hydrodynamics makes different Fourier modes uncorrelated, and
//! the synthetic calibration (`analysis/tests/klimit.rs`) checks the errors
//! that result.

use serde::{Deserialize, Serialize};
use statrs::distribution::{ChiSquared, ContinuousCDF};

use crate::AnalysisError;
use crate::jackknife::Estimate;
use crate::pipeline::Estimator;
use crate::report::{PointReport, nan_if_null};

/// The default cutoff in k~^2 = (|k| lambda0)^2 of the points fitted
/// (`k2_max`). Hydrodynamics of the transverse mode holds while k lambda0
/// is small; in the measured spectra (REPRODUCTION.md) the forms pass
/// chi^2 up to k~^2 = 12 (k lambda0 = 3.5) with 1-2 % points, and a
/// cutoff near the first shells of the largest stable box would leave a
/// series too few points to choose between forms.
pub const DEFAULT_K2_MAX: f64 = 12.0;

/// A form passes when the probability of a larger chi^2 is at least this.
pub const P_PASS: f64 = 0.05;

/// One measured point: k~^2, the quantity and its standard error.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KPoint {
    /// k~^2 = (|k| lambda0)^2.
    pub k2: f64,
    /// The quantity (c, nu~ or nu~').
    pub value: f64,
    /// Its standard error (> 0).
    pub err: f64,
    /// N / N_c of the point's box (0 at alpha = 1, where N_c is infinite).
    pub box_ratio: f64,
}

/// The forms fitted: a shape in k~^2, alone or with a box term
/// e (N / N_c)^p (module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum KModel {
    /// y = a + b k~^2.
    Linear,
    /// y = a + b k~^2 + q k~^4.
    Quadratic,
    /// y = a + b k~^2 / (1 + d k~^2).
    Bounded,
    /// Linear plus e N / N_c.
    LinearBox,
    /// Quadratic plus e N / N_c.
    QuadraticBox,
    /// Bounded plus e N / N_c.
    BoundedBox,
    /// Linear plus e (N / N_c)^2.
    LinearBox2,
    /// Quadratic plus e (N / N_c)^2.
    QuadraticBox2,
    /// Bounded plus e (N / N_c)^2.
    BoundedBox2,
}

/// The shape in k~^2 of a form.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Shape {
    Linear,
    Quadratic,
    Bounded,
}

impl KModel {
    /// Every form, the shapes alone first.
    pub const ALL: [KModel; 9] = [
        KModel::Linear,
        KModel::Quadratic,
        KModel::Bounded,
        KModel::LinearBox,
        KModel::QuadraticBox,
        KModel::BoundedBox,
        KModel::LinearBox2,
        KModel::QuadraticBox2,
        KModel::BoundedBox2,
    ];

    /// `linear`, `quadratic`, `bounded`, with `_box` or `_box2` for the
    /// joint forms (table values and column names).
    pub fn name(self) -> &'static str {
        match self {
            KModel::Linear => "linear",
            KModel::Quadratic => "quadratic",
            KModel::Bounded => "bounded",
            KModel::LinearBox => "linear_box",
            KModel::QuadraticBox => "quadratic_box",
            KModel::BoundedBox => "bounded_box",
            KModel::LinearBox2 => "linear_box2",
            KModel::QuadraticBox2 => "quadratic_box2",
            KModel::BoundedBox2 => "bounded_box2",
        }
    }

    fn shape(self) -> Shape {
        match self {
            KModel::Linear | KModel::LinearBox | KModel::LinearBox2 => Shape::Linear,
            KModel::Quadratic | KModel::QuadraticBox | KModel::QuadraticBox2 => Shape::Quadratic,
            KModel::Bounded | KModel::BoundedBox | KModel::BoundedBox2 => Shape::Bounded,
        }
    }

    /// The power p of the box term, 0 for none.
    pub fn box_power(self) -> i32 {
        match self {
            KModel::Linear | KModel::Quadratic | KModel::Bounded => 0,
            KModel::LinearBox | KModel::QuadraticBox | KModel::BoundedBox => 1,
            _ => 2,
        }
    }

    fn n_params(self) -> usize {
        let shape = match self.shape() {
            Shape::Linear => 2,
            Shape::Quadratic | Shape::Bounded => 3,
        };
        shape + usize::from(self.box_power() > 0)
    }

    /// The box term's regressor of a point (0 without one).
    fn box_of(self, p: &KPoint) -> f64 {
        match self.box_power() {
            0 => 0.0,
            k => p.box_ratio.powi(k),
        }
    }
}

/// One form's fit of all the points.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelFit {
    /// The form.
    pub model: KModel,
    /// The value at k = 0 and its statistical error.
    pub intercept: Estimate,
    /// The parameters after the intercept (b, then q or d, then the box
    /// term's e).
    pub params: Vec<f64>,
    /// chi^2 of the fit.
    pub chi2: f64,
    /// Degrees of freedom (points - parameters).
    pub dof: usize,
    /// Probability of a chi^2 at least this large if the form is right.
    pub p_value: f64,
    /// Leave-one-out score: sum of squared pulls of each point against the
    /// fit without it (NaN when a reduced fit is not determined).
    pub cv_score: f64,
}

impl ModelFit {
    /// chi^2 passes ([`P_PASS`]).
    pub fn passes(&self) -> bool {
        self.p_value >= P_PASS
    }

    /// The fitted form at k~^2 in a box of N / N_c = `box_ratio` (a joint
    /// form's curve at `box_ratio` = 0 is its k dependence in a box far
    /// from the instability, and reaches the limit at k~^2 = 0).
    pub fn value_at(&self, k2: f64, box_ratio: f64) -> f64 {
        let q: Vec<f64> = std::iter::once(self.intercept.value).chain(self.params.iter().copied()).collect();
        eval(self.model, &q, &KPoint { k2, value: 0.0, err: 1.0, box_ratio })
    }
}

/// The k -> 0 limit of one quantity.
#[derive(Debug, Clone, PartialEq)]
pub struct KLimit {
    /// Points used (those below the cutoff).
    pub n_points: usize,
    /// The cutoff in k~^2.
    pub k2_max: f64,
    /// Every form that could be fitted (enough points), in [`KModel::ALL`] order.
    pub fits: Vec<ModelFit>,
    /// The chosen form.
    pub chosen: KModel,
    /// Its intercept.
    pub value: f64,
    /// Its statistical error.
    pub stat_err: f64,
    /// What the other passing forms add: sqrt(total_err^2 - stat_err^2).
    pub model_err: f64,
    /// The largest err_m (+) |a_m - value| over the passing forms with a
    /// leave-one-out score.
    pub total_err: f64,
    /// True when no form passed chi^2 (the choice is then by score alone
    /// and the model error spans every form).
    pub none_passed: bool,
}

/// Fits every form to the points with k~^2 <= `k2_max` and chooses one.
/// Errors: fewer than 3 points below the cutoff, or a non-finite or
/// non-positive error.
pub fn k_limit(points: &[KPoint], k2_max: f64) -> Result<KLimit, AnalysisError> {
    if !(k2_max.is_finite() && k2_max > 0.0) {
        return Err(AnalysisError::invalid("k2_max", k2_max, "must be a finite number > 0 (units of k~^2)"));
    }
    let used: Vec<KPoint> = points.iter().copied().filter(|p| p.k2 <= k2_max).collect();
    for p in &used {
        if !(p.k2.is_finite()
            && p.k2 >= 0.0
            && p.value.is_finite()
            && p.err.is_finite()
            && p.err > 0.0
            && p.box_ratio.is_finite()
            && p.box_ratio >= 0.0)
        {
            return Err(AnalysisError::invalid(
                "point",
                format!("k2 = {}, value = {}, err = {}", p.k2, p.value, p.err),
                "needs finite k~^2 >= 0, a finite value and an error > 0",
            ));
        }
    }
    if used.len() < 3 {
        return Err(AnalysisError::invalid(
            "points",
            used.len(),
            format!("the k -> 0 limit needs at least 3 points with k~^2 <= {k2_max}"),
        ));
    }
    let fits: Vec<ModelFit> = KModel::ALL.iter().filter_map(|&m| fit_model(m, &used)).collect();
    let passing: Vec<&ModelFit> = fits.iter().filter(|f| f.passes()).collect();
    let none_passed = passing.is_empty();
    let pool: Vec<&ModelFit> = if none_passed { fits.iter().collect() } else { passing };
    // Lowest leave-one-out score; a form without one (too few points to
    // leave one out) only when no form has a score.
    let chosen = pool
        .iter()
        .min_by(|a, b| score(a).total_cmp(&score(b)))
        .copied()
        .expect("the linear form is fitted with 3 or more points");
    // The total error reaches every passing form's interval: the largest
    // of err_m (+) |a_m - a_chosen| over them (the chosen form included).
    // A form that cannot predict a left-out point (its fit without one
    // point is not determined: no finite score) is left out of it when
    // another form has a score, so that a form the data barely determine
    // cannot swamp the error. The model error is what the total adds to
    // the chosen form's own.
    let spanned: Vec<&&ModelFit> = if pool.iter().any(|f| score(f).is_finite()) {
        pool.iter().filter(|f| score(f).is_finite()).collect()
    } else {
        pool.iter().collect()
    };
    let total_err = spanned
        .iter()
        .map(|f| f.intercept.err.hypot(f.intercept.value - chosen.intercept.value))
        .fold(chosen.intercept.err, f64::max);
    let model_err = (total_err * total_err - chosen.intercept.err * chosen.intercept.err).max(0.0).sqrt();
    Ok(KLimit {
        n_points: used.len(),
        k2_max,
        chosen: chosen.model,
        value: chosen.intercept.value,
        stat_err: chosen.intercept.err,
        model_err,
        total_err,
        none_passed,
        fits,
    })
}

/// One form's fit as stored and printed (JSON; NaN reads back from `null`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelRecord {
    /// `linear`, `quadratic` or `bounded`.
    pub model: String,
    /// The value at k = 0.
    #[serde(deserialize_with = "nan_if_null")]
    pub intercept: f64,
    /// Its statistical error.
    #[serde(deserialize_with = "nan_if_null")]
    pub intercept_err: f64,
    /// The parameters after the intercept.
    pub params: Vec<f64>,
    /// chi^2.
    #[serde(deserialize_with = "nan_if_null")]
    pub chi2: f64,
    /// Degrees of freedom.
    pub dof: usize,
    /// Probability of a larger chi^2.
    #[serde(deserialize_with = "nan_if_null")]
    pub p_value: f64,
    /// Whether chi^2 passes ([`P_PASS`]).
    pub passes: bool,
    /// Leave-one-out score (NaN: none).
    #[serde(deserialize_with = "nan_if_null")]
    pub cv_score: f64,
}

/// A [`KLimit`] as stored with a group and printed by `granflux klimit`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct KLimitRecord {
    /// The chosen form's value at k = 0.
    #[serde(deserialize_with = "nan_if_null")]
    pub value: f64,
    /// Its statistical error.
    #[serde(deserialize_with = "nan_if_null")]
    pub stat_err: f64,
    /// The model error (sqrt(total^2 - stat^2)).
    #[serde(deserialize_with = "nan_if_null")]
    pub model_err: f64,
    /// The total error.
    #[serde(deserialize_with = "nan_if_null")]
    pub total_err: f64,
    /// The chosen form's name.
    pub chosen: String,
    /// No form passed chi^2.
    pub none_passed: bool,
    /// Points used.
    pub n_points: usize,
    /// The cutoff in k~^2.
    #[serde(deserialize_with = "nan_if_null")]
    pub k2_max: f64,
    /// Every form fitted, in [`KModel::ALL`] order.
    pub models: Vec<ModelRecord>,
}

impl From<&KLimit> for KLimitRecord {
    fn from(l: &KLimit) -> Self {
        KLimitRecord {
            value: l.value,
            stat_err: l.stat_err,
            model_err: l.model_err,
            total_err: l.total_err,
            chosen: l.chosen.name().to_string(),
            none_passed: l.none_passed,
            n_points: l.n_points,
            k2_max: l.k2_max,
            models: l
                .fits
                .iter()
                .map(|f| ModelRecord {
                    model: f.model.name().to_string(),
                    intercept: f.intercept.value,
                    intercept_err: f.intercept.err,
                    params: f.params.clone(),
                    chi2: f.chi2,
                    dof: f.dof,
                    p_value: f.p_value,
                    passes: f.passes(),
                    cv_score: f.cv_score,
                })
                .collect(),
        }
    }
}

impl KLimitRecord {
    /// The record of form `model`, when it was fitted.
    pub fn model(&self, model: KModel) -> Option<&ModelRecord> {
        self.models.iter().find(|m| m.model == model.name())
    }
}

/// The k -> 0 limits of c, nu~ and nu~' of one series, each or why not.
#[derive(Debug, Clone, PartialEq)]
pub struct SeriesLimits {
    /// c_inf.
    pub c: Result<KLimit, AnalysisError>,
    /// nu~_inf.
    pub nu_tilde: Result<KLimit, AnalysisError>,
    /// nu~'_inf.
    pub nu_tilde_prime: Result<KLimit, AnalysisError>,
}

/// The (c, nu~, nu~') points of one analysed (N, shell) on `estimator`'s
/// route: the route's own c, nu~ and nu~' ([`PointReport::route`]).
pub fn route_points(k2: f64, report: &PointReport, estimator: Estimator) -> [KPoint; 3] {
    let r = report.route(estimator);
    let box_ratio = if report.n_over_n_critical.is_finite() { report.n_over_n_critical } else { 0.0 };
    [r.c, r.nu_tilde, r.nu_tilde_prime].map(|e| KPoint { k2, value: e.value, err: e.err, box_ratio })
}

/// The three limits of a series from its analysed `(k~^2, report)` points
/// (every shell of every size) on `estimator`'s route.
pub fn series_limits(points: &[(f64, &PointReport)], estimator: Estimator, k2_max: f64) -> SeriesLimits {
    let all: Vec<[KPoint; 3]> = points.iter().map(|(k2, r)| route_points(*k2, r, estimator)).collect();
    let of = |i: usize| k_limit(&all.iter().map(|p| p[i]).collect::<Vec<_>>(), k2_max);
    SeriesLimits { c: of(0), nu_tilde: of(1), nu_tilde_prime: of(2) }
}

fn score(f: &ModelFit) -> f64 {
    if f.cv_score.is_finite() { f.cv_score } else { f64::INFINITY }
}

/// The fit of one form with its chi^2 and leave-one-out score, or None when
/// the points do not determine it (see the first lines).
fn fit_model(model: KModel, points: &[KPoint]) -> Option<ModelFit> {
    let p = model.n_params();
    // The line from 3 points; a form of more parameters only with 2 degrees
    // of freedom or more: with one, its leave-one-out fits interpolate and
    // an undetermined form (measured: a 4-parameter joint form through 5
    // points, intercept error 2.6e5) can win the choice.
    if points.len() <= p || (p > 2 && points.len() < p + 2) {
        return None;
    }
    let (params, cov, chi2) = solve(model, points)?;
    let dof = points.len() - p;
    let p_value = ChiSquared::new(dof as f64).map(|d| d.sf(chi2)).unwrap_or(f64::NAN);
    let mut cv = 0.0;
    for i in 0..points.len() {
        let rest: Vec<KPoint> = points.iter().enumerate().filter(|&(j, _)| j != i).map(|(_, q)| *q).collect();
        if rest.len() < p {
            cv = f64::NAN;
            break;
        }
        match solve(model, &rest) {
            Some((q, _, _)) => cv += ((points[i].value - eval(model, &q, &points[i])) / points[i].err).powi(2),
            None => {
                cv = f64::NAN;
                break;
            }
        }
    }
    Some(ModelFit {
        model,
        intercept: Estimate { value: params[0], err: cov[0][0].max(0.0).sqrt() },
        params: params[1..].to_vec(),
        chi2,
        dof,
        p_value,
        cv_score: cv,
    })
}

fn eval(model: KModel, q: &[f64], p: &KPoint) -> f64 {
    let k2 = p.k2;
    let (shape, used) = match model.shape() {
        Shape::Linear => (q[0] + q[1] * k2, 2),
        Shape::Quadratic => (q[0] + q[1] * k2 + q[2] * k2 * k2, 3),
        Shape::Bounded => (q[0] + q[1] * k2 / (1.0 + q[2] * k2), 3),
    };
    if model.box_power() > 0 { shape + q[used] * model.box_of(p) } else { shape }
}

/// (parameters, covariance, chi^2), or None when the system is singular.
fn solve(model: KModel, points: &[KPoint]) -> Option<(Vec<f64>, Vec<Vec<f64>>, f64)> {
    let with_box = |mut row: Vec<f64>, p: &KPoint| {
        if model.box_power() > 0 {
            row.push(model.box_of(p));
        }
        row
    };
    match model.shape() {
        Shape::Linear => linear_lsq(points, &|p| with_box(vec![1.0, p.k2], p)),
        Shape::Quadratic => linear_lsq(points, &|p| with_box(vec![1.0, p.k2, p.k2 * p.k2], p)),
        Shape::Bounded => bounded(model, points),
    }
}

fn chi2_of(model: KModel, q: &[f64], points: &[KPoint]) -> f64 {
    points.iter().map(|p| ((p.value - eval(model, q, p)) / p.err).powi(2)).sum()
}

/// Weighted linear least squares in the basis `basis(point)`.
fn linear_lsq(points: &[KPoint], basis: &dyn Fn(&KPoint) -> Vec<f64>) -> Option<(Vec<f64>, Vec<Vec<f64>>, f64)> {
    let p = basis(&points[0]).len();
    let mut a = vec![vec![0.0; p]; p];
    let mut rhs = vec![0.0; p];
    for pt in points {
        let f = basis(pt);
        let w = 1.0 / (pt.err * pt.err);
        for i in 0..p {
            rhs[i] += w * f[i] * pt.value;
            for j in 0..p {
                a[i][j] += w * f[i] * f[j];
            }
        }
    }
    let cov = invert(&a)?;
    let q: Vec<f64> = (0..p).map(|i| (0..p).map(|j| cov[i][j] * rhs[j]).sum()).collect();
    let chi2: f64 = points
        .iter()
        .map(|pt| {
            let f = basis(pt);
            let y: f64 = f.iter().zip(&q).map(|(x, c)| x * c).sum();
            ((pt.value - y) / pt.err).powi(2)
        })
        .sum();
    Some((q, cov, chi2))
}

/// The bounded form: for fixed d it is linear in (a, b), so d is profiled
/// over a log grid, refined by golden-section search, and the covariance of
/// (a, b, d) is the inverse of J^T W J at the optimum (d held at 0 when the
/// optimum sits there, where the form is the line).
fn bounded(model: KModel, points: &[KPoint]) -> Option<(Vec<f64>, Vec<Vec<f64>>, f64)> {
    let k2_max = points.iter().map(|p| p.k2).fold(0.0, f64::max).max(1e-12);
    let boxed = model.box_power() > 0;
    let at = |d: f64| {
        linear_lsq(points, &|p| {
            let mut row = vec![1.0, p.k2 / (1.0 + d * p.k2)];
            if boxed {
                row.push(model.box_of(p));
            }
            row
        })
        .map(|(q, _, c)| (q, c))
    };
    // d from 0 to 1e3 / k2_max: past that the form is flat over the data.
    let grid: Vec<f64> =
        std::iter::once(0.0).chain((0..=60).map(|i| 1e-3 * 10f64.powf(i as f64 / 10.0) / k2_max)).collect();
    let mut best = (0usize, f64::INFINITY);
    for (i, &d) in grid.iter().enumerate() {
        if let Some((_, c)) = at(d)
            && c < best.1
        {
            best = (i, c);
        }
    }
    let i = best.0;
    let (mut lo, mut hi) = (grid[i.saturating_sub(1)], grid[(i + 1).min(grid.len() - 1)]);
    let golden = 0.618_033_988_749_895;
    for _ in 0..60 {
        let m1 = hi - golden * (hi - lo);
        let m2 = lo + golden * (hi - lo);
        let c1 = at(m1).map_or(f64::INFINITY, |r| r.1);
        let c2 = at(m2).map_or(f64::INFINITY, |r| r.1);
        if c1 < c2 {
            hi = m2;
        } else {
            lo = m1;
        }
    }
    let d = if best.0 == 0 && at(0.0)?.1 <= at(0.5 * (lo + hi))?.1 { 0.0 } else { 0.5 * (lo + hi) };
    let (ab, _) = at(d)?;
    // Parameters (a, b, d[, e]).
    let mut q = vec![ab[0], ab[1], d];
    if boxed {
        q.push(ab[2]);
    }
    let chi2 = chi2_of(model, &q, points);
    // Curvature: J rows (1, k2 / (1 + d k2), -b k2^2 / (1 + d k2)^2[, box]),
    // without the d column when d sits at its bound 0 (the form is then the line).
    let free: Vec<usize> = (0..q.len()).filter(|&j| j != 2 || d > 0.0).collect();
    let mut jtj = vec![vec![0.0; free.len()]; free.len()];
    for p in points {
        let g = 1.0 + d * p.k2;
        let full = [1.0, p.k2 / g, -q[1] * p.k2 * p.k2 / (g * g), model.box_of(p)];
        let w = 1.0 / (p.err * p.err);
        for (r, &jr) in free.iter().enumerate() {
            for (c, &jc) in free.iter().enumerate() {
                jtj[r][c] += w * full[jr] * full[jc];
            }
        }
    }
    let inv = invert(&jtj)?;
    let mut cov = vec![vec![0.0; q.len()]; q.len()];
    for (r, &jr) in free.iter().enumerate() {
        for (c, &jc) in free.iter().enumerate() {
            cov[jr][jc] = inv[r][c];
        }
    }
    Some((q, cov, chi2))
}

/// Inverse of a small symmetric positive definite matrix by Gauss-Jordan
/// elimination with partial pivoting; None when singular.
fn invert(a: &[Vec<f64>]) -> Option<Vec<Vec<f64>>> {
    let n = a.len();
    let mut m: Vec<Vec<f64>> = a
        .iter()
        .enumerate()
        .map(|(i, row)| {
            let mut r = row.clone();
            r.extend((0..n).map(|j| if i == j { 1.0 } else { 0.0 }));
            r
        })
        .collect();
    let scale = a.iter().flatten().fold(0.0f64, |s, x| s.max(x.abs()));
    for col in 0..n {
        let pivot = (col..n).max_by(|&i, &j| m[i][col].abs().total_cmp(&m[j][col].abs()))?;
        if m[pivot][col].abs() <= 1e-14 * scale {
            return None;
        }
        m.swap(col, pivot);
        let p = m[col][col];
        for x in &mut m[col] {
            *x /= p;
        }
        for r in 0..n {
            if r != col {
                let f = m[r][col];
                if f != 0.0 {
                    let pivot_row = m[col].clone();
                    for (x, y) in m[r].iter_mut().zip(&pivot_row) {
                        *x -= f * y;
                    }
                }
            }
        }
    }
    Some(m.into_iter().map(|r| r[n..].to_vec()).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn points(f: impl Fn(f64) -> f64, k2: &[f64], err: f64) -> Vec<KPoint> {
        k2.iter().map(|&k| KPoint { k2: k, value: f(k), err, box_ratio: 0.0 }).collect()
    }

    /// Exact data of each form is recovered by that form (chi^2 ~ 0), and
    /// the line's intercept error is the textbook one.
    #[test]
    fn each_form_recovers_its_own_exact_data() {
        let k2 = [0.5, 1.0, 1.5, 2.0, 3.0, 4.0, 6.0];
        let lin = k_limit(&points(|k| 1.1 + 0.05 * k, &k2, 0.01), 10.0).unwrap();
        let f = &lin.fits[0];
        assert!((f.intercept.value - 1.1).abs() < 1e-12 && f.chi2 < 1e-20);
        // var(a) = sum k^2 / (n sum k^2 - (sum k)^2) sigma^2.
        let (n, s1, s2) = (k2.len() as f64, k2.iter().sum::<f64>(), k2.iter().map(|k| k * k).sum::<f64>());
        assert!((f.intercept.err - 0.01 * (s2 / (n * s2 - s1 * s1)).sqrt()).abs() < 1e-12);
        let quad = k_limit(&points(|k| 1.1 + 0.05 * k - 0.004 * k * k, &k2, 0.01), 10.0).unwrap();
        assert!((quad.fits[1].intercept.value - 1.1).abs() < 1e-10 && quad.fits[1].chi2 < 1e-16);
        assert!(!quad.fits[0].passes() || quad.fits[0].chi2 > 1.0);
        let pade = k_limit(&points(|k| 1.1 + 0.08 * k / (1.0 + 0.3 * k), &k2, 0.001), 10.0).unwrap();
        let b = &pade.fits[2];
        assert!((b.intercept.value - 1.1).abs() < 1e-6, "{b:?}");
        assert!((b.params[1] - 0.3).abs() < 1e-3, "{b:?}");
        assert_eq!(pade.chosen, KModel::Bounded);
    }

    #[test]
    fn too_few_points_or_bad_errors_are_named() {
        let e = k_limit(&points(|k| k, &[1.0, 2.0, 30.0], 0.1), 10.0).unwrap_err().to_string();
        assert!(e.contains("at least 3 points") && e.contains("<= 10"), "{e}");
        let mut p = points(|k| k, &[1.0, 2.0, 3.0], 0.1);
        p[1].err = 0.0;
        assert!(k_limit(&p, 10.0).unwrap_err().to_string().contains("error > 0"));
    }
}
