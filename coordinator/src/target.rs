//! Precision targets (issue 9): instead of a fixed seed count, a point (or
//! an N -> infinity group) gets runs until the jackknife error of one
//! quantity meets a goal. Pure decisions over analysis results; the service
//! persists them and queues the jobs they ask for.
//!
//! Rules, and why:
//! - A point starts with `min_runs` runs (at least 2: the jackknife needs
//!   two runs, and 4 or more give a usable error estimate).
//! - After each analysis, a point whose error `e` exceeds the goal `g`
//!   asks for `ceil(n (e/g)^2)` runs in total (the error of a mean over
//!   independent runs falls as 1/sqrt(n)), but at most twice its current
//!   count per round, so that a noisy early error estimate cannot commit a
//!   large batch, and never more than `max_runs`.
//! - For the `c_inf` target of a group, the runs go where they buy the most
//!   precision per CPU-second: see "The design" below. Each round grows one
//!   point, at most doubling it; if fewer runs than that are projected to
//!   meet the goal, only those are queued (the last round does not
//!   overshoot).
//! - A goal that is met, or `max_runs` reached everywhere it could help, ends
//!   the target; the latter is reported as `max_runs`, never as met.
//!
//! # The design (issue 14): which N, how many runs
//!
//! Point i (size N_i, x_i = 1/N_i) holds n_i independent runs, each costing
//! c_i CPU-seconds; c_i is proportional to N_i times the run length (MD and
//! DSMC both spend a fixed CPU per particle per t* at fixed density, and
//! every point of a group has the same run length), see [`run_cost`]. Every
//! estimate of a point is a mean over runs, so its variance is s_i^2 / n_i,
//! s_i^2 the variance of one run (measured: err_i^2 n_i).
//!
//! c_inf = b / a is the ratio of the intercepts of two weighted lines in
//! x, a for nu~ and b for nu~'. To first order (delta method) its error is
//! that of the intercept of one line through z_i = (nu~'_i - c_inf nu~_i) / a,
//! whose per-run variance is s_i^2 = (var' - 2 c_inf cov + c_inf^2 var) / a^2
//! per run. So the design problem is the c-optimal design for the intercept
//! of a straight line with heteroscedastic, costed observations:
//! minimise sum n_i c_i subject to Var(intercept) <= eps^2.
//!
//! - **At most two sizes** (Elfving's theorem: for a two-parameter linear
//!   model the c-optimal design has at most two support points; the costs
//!   enter as the regressors (1, x_i) / (s_i sqrt(c_i))). A third size only
//!   tests the straight line; it buys no precision.
//! - **Two sizes, closed form.** The intercept through two points is
//!   (x_2 y_1 - x_1 y_2) / (x_2 - x_1), variance
//!   (x_2^2 s_1^2 / n_1 + x_1^2 s_2^2 / n_2) / (x_1 - x_2)^2. Minimising
//!   sum A_i / n_i at fixed sum c_i n_i gives n_i proportional to
//!   sqrt(A_i / c_i), i.e. n_i ~ x_j s_i / sqrt(c_i), a CPU share
//!   c_i n_i ~ x_j s_i sqrt(c_i) (j the other size), and the least CPU
//!   B = (x_2 s_1 sqrt(c_1) + x_1 s_2 sqrt(c_2))^2 / ((x_1 - x_2)^2 eps^2).
//!   With equal s and c ~ N, N = 1000 and 2000 take 26% and 74% of the CPU;
//!   of the pairs from {1000, 1500, 2000}, (1000, 2000) needs the least
//!   (B ratio 1 : 2.2 : 5.9 against (1000, 1500) and (1500, 2000)).
//! - **Near the critical size** s_i^2 c_i, the CPU per unit of information,
//!   is what matters: at a fixed run length T >> tau0, s_i^2 ~ 1 / T and
//!   c_i ~ N_i T, so s_i^2 c_i ~ N_i times the variance rate of the
//!   estimate, which grows with tau0 (the integrated correlation time of
//!   C(0)) and, for c, with (1 + omega0 tau0)^2; both diverge at N_c.
//!   A near-critical size pins the intercept (small x) but its information
//!   costs diverge: the optimum drops it once s^2 c outgrows the lever arm.
//!
//! The target does not trust the straight-line algebra alone: it plans with
//! the extrapolation itself ([`design`]), greedily, in steps of 1/8 of a
//! point's runs: the step with the largest projected reduction of Var(c_inf)
//! per CPU-second is taken until the projected error meets the goal. For a
//! convex variance (the WLS intercept's is convex in the run counts) this
//! approaches the optimum above: steps of 1/8 keep the marginal gains of
//! the used sizes within a factor 1.125^2 of each other, so the run counts
//! are within a factor 1.125 of the optimum's ratio and the CPU within
//! 0.4% (plus the overshoot of the last step). The round then grows the
//! planned point with the best gain per CPU-second; sizes the plan does not
//! grow are held at their runs (they stay in the fit, as a check of the
//! line) and flagged: `costly` when a CPU-second there buys less than
//! [`COSTLY_EFFICIENCY`] of what it buys at the best size.

use granflux_analysis::report::PointReport;
use serde::{Deserialize, Serialize};

/// The quantity a target constrains.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Quantity {
    /// Reduced viscosity nu~ of a point, by the sweep's route.
    NuTilde,
    /// Fluctuation-dissipation coefficient c of a point, by the sweep's
    /// route (its `estimator`).
    C,
    /// c from the raw C(0).
    CRaw,
    /// nu~' = c nu~ of a point, by the sweep's route.
    NuTildePrime,
    /// The N -> infinity c_inf of the point's extrapolation group.
    CInf,
}

impl Quantity {
    /// Every name accepted in sweep files.
    pub const NAMES: &'static str = "nu_tilde, c, c_raw, nu_tilde_prime, c_inf";

    /// Parses a sweep file's name.
    pub fn parse(s: &str) -> Option<Quantity> {
        Some(match s {
            "nu_tilde" => Quantity::NuTilde,
            "c" => Quantity::C,
            "c_raw" => Quantity::CRaw,
            "nu_tilde_prime" => Quantity::NuTildePrime,
            "c_inf" => Quantity::CInf,
            _ => return None,
        })
    }

    /// The name in sweep files and in the analysis JSON.
    pub fn as_str(self) -> &'static str {
        match self {
            Quantity::NuTilde => "nu_tilde",
            Quantity::C => "c",
            Quantity::CRaw => "c_raw",
            Quantity::NuTildePrime => "nu_tilde_prime",
            Quantity::CInf => "c_inf",
        }
    }

    /// True for the group-level quantity.
    pub fn is_group(self) -> bool {
        self == Quantity::CInf
    }
}

/// An error goal: relative to the value, or absolute.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Goal {
    /// err / |value| at most this.
    Rel(f64),
    /// err at most this.
    Abs(f64),
}

/// A validated precision target.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Target {
    /// What is constrained.
    pub quantity: Quantity,
    /// How tightly.
    pub goal: Goal,
    /// Runs a point starts with.
    pub min_runs: u32,
    /// Runs a point may grow to.
    pub max_runs: u32,
}

impl Target {
    /// The absolute error goal for a value.
    pub fn goal_error(&self, value: f64) -> f64 {
        match self.goal {
            Goal::Rel(r) => r * value.abs(),
            Goal::Abs(a) => a,
        }
    }

    /// Whether `err` meets the goal for `value` (NaN never does).
    pub fn met(&self, value: f64, err: f64) -> bool {
        value.is_finite() && err.is_finite() && err <= self.goal_error(value)
    }

    /// Text for tables and `watch`: "c rel 0.01" or "c_inf abs 0.002".
    pub fn describe(&self) -> String {
        match self.goal {
            Goal::Rel(r) => format!("{} rel {r}", self.quantity.as_str()),
            Goal::Abs(a) => format!("{} abs {a}", self.quantity.as_str()),
        }
    }
}

/// Where a target stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TargetState {
    /// More runs are queued or running.
    Running,
    /// The goal is met.
    Met,
    /// The goal is not met but no more runs are allowed.
    MaxRuns,
}

impl TargetState {
    /// Stored and shown name.
    pub fn as_str(self) -> &'static str {
        match self {
            TargetState::Running => "running",
            TargetState::Met => "met",
            TargetState::MaxRuns => "max_runs",
        }
    }
    /// Parses a stored name.
    pub fn parse(s: &str) -> Option<TargetState> {
        Some(match s {
            "running" => TargetState::Running,
            "met" => TargetState::Met,
            "max_runs" => TargetState::MaxRuns,
            _ => return None,
        })
    }
}

/// What a point (or group) should do next.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Decision {
    /// Stop: the goal is met.
    Met,
    /// Stop: not met, at the maximum.
    MaxRuns,
    /// Grow point `index` (0 for a single point) to `total` runs.
    More {
        /// Which point of the group.
        index: usize,
        /// Its new run count.
        total: u32,
    },
}

/// The value and error of a point-level `quantity` in a point's analysis
/// (NaN for the group-level `c_inf`, or where not computed).
pub(crate) fn estimate(analysis: &PointReport, quantity: Quantity) -> (f64, f64) {
    match quantity {
        Quantity::NuTilde => (analysis.nu_tilde, analysis.nu_tilde_err),
        Quantity::C => (analysis.c, analysis.c_err),
        Quantity::CRaw => (analysis.c_raw, analysis.c_raw_err),
        Quantity::NuTildePrime => (analysis.nu_tilde_prime, analysis.nu_tilde_prime_err),
        Quantity::CInf => (f64::NAN, f64::NAN),
    }
}

/// The decision for a point-level target after an analysis of `runs` runs
/// that gave `value +- err`.
pub(crate) fn point_decision(target: &Target, runs: u32, value: f64, err: f64) -> Decision {
    if target.met(value, err) {
        return Decision::Met;
    }
    if runs >= target.max_runs {
        return Decision::MaxRuns;
    }
    let goal = target.goal_error(value);
    let needed = if err.is_finite() && goal > 0.0 && goal.is_finite() {
        (f64::from(runs) * (err / goal).powi(2)).ceil().min(f64::from(u32::MAX)) as u32
    } else {
        // No usable error yet: double.
        runs.saturating_mul(2)
    };
    let total = needed.max(runs + 1).min(runs.saturating_mul(2).max(runs + 1)).min(target.max_runs);
    Decision::More { index: 0, total }
}

/// An analysis a design can project to another run count (every error
/// as 1/sqrt(runs), every covariance as 1/runs).
pub(crate) trait Projectable: Clone {
    /// The analysis as it would read from `runs_then` runs instead of `runs_now`.
    fn projected(&self, runs_now: u32, runs_then: u32) -> Self;
}

impl Projectable for PointReport {
    fn projected(&self, runs_now: u32, runs_then: u32) -> Self {
        self.scaled(runs_now, runs_then)
    }
}

/// A point's analysis at every shell, as the k -> 0 limit of a `c_inf`
/// target reads it: `(k~^2, analysis)`, shell 1 first.
#[derive(Debug, Clone)]
pub(crate) struct ShellAnalyses(pub Vec<(f64, PointReport)>);

impl Projectable for ShellAnalyses {
    fn projected(&self, runs_now: u32, runs_then: u32) -> Self {
        ShellAnalyses(self.0.iter().map(|(k2, r)| (*k2, r.scaled(runs_now, runs_then))).collect())
    }
}

/// One point of a group for the `c_inf` decision.
#[derive(Debug, Clone)]
pub(crate) struct GroupPoint<A = PointReport> {
    /// Its N.
    pub n: usize,
    /// Runs analysed.
    pub runs: u32,
    /// CPU cost of one more run, in any unit common to the group
    /// ([`run_cost`]).
    pub run_cost: f64,
    /// Its analysis (nu~, nu~', their errors and covariance on every
    /// route), when it has one.
    pub analysis: Option<A>,
}

/// The cost of one run in particle-t* (times f for DSMC's f N fictive
/// particles), proportional to its CPU within a group: MD spends about
/// 1.75e-6 CPU-s per particle-t* at n sigma^2 = 0.01 and DSMC a fixed CPU
/// per fictive particle-step (BENCHMARKS.md). The relaxation,
/// `relax_collisions` collisions per particle, lasts relax / sqrt(2 pi) t*
/// (the Boltzmann collision rate of hard disks at T0 is sqrt(2 pi) per t*).
pub(crate) fn run_cost(n_particles: usize, tau: f64, relax_collisions: f64, fictive_per_real: f64) -> f64 {
    n_particles as f64 * fictive_per_real.max(1.0) * (tau + relax_collisions / (2.0 * std::f64::consts::PI).sqrt())
}

/// Runs below which a point's own error estimate is too loose to plan
/// with: a jackknife error from n runs is uncertain by about
/// 1/sqrt(2 (n - 1)), 41% at 4 runs and 27% at 8. The design's run counts
/// go as s_i (the square root of the variance), and a misallocation by a
/// factor q costs (q + 1/q + 2) / 4 - 1 in CPU: 1.4% for the 27% of 8
/// runs (q = 1.27).
pub(crate) const TRUSTED_RUNS: u32 = 8;

/// A size whose CPU-second buys less than this fraction of the variance
/// reduction a CPU-second buys at the best size of its group is flagged
/// `costly`: four times the CPU for the same information.
pub(crate) const COSTLY_EFFICIENCY: f64 = 0.25;

/// What the design does with a size.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum SizeRole {
    /// The plan gives it more runs.
    Grow,
    /// The plan gives it no more runs; it stays in the fit as it is.
    Hold,
    /// Held, and its information costs more than 1 / [`COSTLY_EFFICIENCY`]
    /// times the best size's.
    Costly,
}

impl SizeRole {
    /// Name in tables and logs.
    pub(crate) fn as_str(self) -> &'static str {
        match self {
            SizeRole::Grow => "grow",
            SizeRole::Hold => "hold",
            SizeRole::Costly => "costly",
        }
    }
}

/// The design's view of one size.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct SizePlan {
    /// Runs the plan ends at (at least the runs it has).
    pub planned_runs: u32,
    /// Reduction of Var(c_inf) per unit cost of 1/8 more runs at the
    /// planned counts, relative to the best size of the group (1 = the best).
    pub efficiency: f64,
    /// Grow, hold or costly.
    pub role: SizeRole,
}

/// The cost-optimal plan of a group from its current analyses.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Design {
    /// One entry per point, in the group's order.
    pub sizes: Vec<SizePlan>,
    /// The c_inf error projected at the planned run counts.
    pub projected_err: f64,
    /// Whether that meets the goal (false: `max_runs` stops it first).
    pub meets_goal: bool,
    /// The cost of the planned runs not yet done (units of `run_cost`).
    pub added_cost: f64,
}

/// The points' analyses, or `None` while one of them has none (then no
/// extrapolation is usable).
fn bases<A: Clone>(points: &[GroupPoint<A>]) -> Option<Vec<A>> {
    points.iter().map(|p| p.analysis.clone()).collect()
}

/// The c_inf error projected with point i at `totals[i]` runs.
fn projected_err<A: Projectable>(
    points: &[GroupPoint<A>],
    bases: &[A],
    totals: &[u32],
    extrapolate: &impl Fn(&[(usize, &A)]) -> Option<(f64, f64)>,
) -> Option<f64> {
    let trials: Vec<A> = points
        .iter()
        .zip(bases)
        .zip(totals)
        .map(|((p, b), t)| if *t == p.runs { b.clone() } else { b.projected(p.runs, *t) })
        .collect();
    let pairs: Vec<(usize, &A)> = points.iter().zip(&trials).map(|(p, a)| (p.n, a)).collect();
    extrapolate(&pairs).map(|(_, e)| e).filter(|e| e.is_finite())
}

/// The greedy step of a point at `runs`: 1/8 of its runs, at least one.
fn step(runs: u32) -> u32 {
    runs.div_ceil(8).max(1)
}

/// Plans the runs of a `c_inf` group (module docs, "The design"): from the
/// current counts, repeatedly takes the step (1/8 more runs at one point,
/// within `max_runs`) with the largest projected reduction of Var(c_inf)
/// per unit cost, until the projected error meets the goal or no step
/// helps. `None` without a usable extrapolation.
pub(crate) fn design<A: Projectable>(
    target: &Target,
    points: &[GroupPoint<A>],
    extrapolate: impl Fn(&[(usize, &A)]) -> Option<(f64, f64)>,
) -> Option<Design> {
    let bases = bases(points)?;
    let pairs: Vec<(usize, &A)> = points.iter().zip(&bases).map(|(p, a)| (p.n, a)).collect();
    let (value, err0) = extrapolate(&pairs)?;
    if !err0.is_finite() || points.iter().any(|p| p.runs == 0 || p.run_cost.is_nan() || p.run_cost <= 0.0) {
        return None;
    }
    let goal = target.goal_error(value);
    let gain_per_cost = |totals: &[u32], err: f64, i: usize, cap: u32| -> Option<(f64, u32, f64)> {
        let add = step(totals[i]).min(cap.saturating_sub(totals[i]));
        if add == 0 {
            return None;
        }
        let mut trial = totals.to_vec();
        trial[i] += add;
        let e = projected_err(points, &bases, &trial, &extrapolate)?;
        Some(((err * err - e * e) / (f64::from(add) * points[i].run_cost), add, e))
    };
    let mut totals: Vec<u32> = points.iter().map(|p| p.runs).collect();
    let mut err = err0;
    // Each step adds 1/8 to one point: 40 steps take a point from 8 runs to
    // 1024, 200 from one run past 2^20; the bound only guards against a
    // pathological extrapolation.
    for _ in 0..(200 * points.len()) {
        if err <= goal {
            break;
        }
        let best = (0..points.len())
            .filter_map(|i| gain_per_cost(&totals, err, i, target.max_runs).map(|(g, add, e)| (g, i, add, e)))
            .filter(|(g, ..)| *g > 0.0)
            .max_by(|a, b| a.0.total_cmp(&b.0));
        let Some((_, i, add, e)) = best else { break };
        totals[i] += add;
        err = e;
    }
    // Information per cost at the planned counts (at the optimum the sizes
    // it grows buy about equally, within the steps' 1.125^2; a size it
    // holds buys less), whatever max_runs says.
    let gains: Vec<f64> = (0..points.len())
        .map(|i| gain_per_cost(&totals, err, i, u32::MAX).map_or(0.0, |(g, _, _)| g.max(0.0)))
        .collect();
    let top = gains.iter().copied().fold(0.0f64, f64::max);
    let sizes = points
        .iter()
        .zip(&totals)
        .zip(&gains)
        .map(|((p, &planned_runs), &g)| {
            let efficiency = if top > 0.0 { g / top } else { f64::NAN };
            let role = if planned_runs > p.runs {
                SizeRole::Grow
            } else if efficiency < COSTLY_EFFICIENCY {
                SizeRole::Costly
            } else {
                SizeRole::Hold
            };
            SizePlan { planned_runs, efficiency, role }
        })
        .collect();
    let added_cost = points.iter().zip(&totals).map(|(p, t)| f64::from(t - p.runs) * p.run_cost).sum();
    Some(Design { sizes, projected_err: err, meets_goal: err <= goal, added_cost })
}

/// The decision for a group-level (`c_inf`) target. `extrapolate` maps
/// (N, analysis) pairs to the c_inf estimate (value, err); it is passed in so
/// this stays a pure function testable with any fit.
pub(crate) fn group_decision<A: Projectable>(
    target: &Target,
    points: &[GroupPoint<A>],
    extrapolate: impl Fn(&[(usize, &A)]) -> Option<(f64, f64)>,
) -> Decision {
    let bases = bases(points).unwrap_or_default();
    let pairs: Vec<(usize, &A)> = points.iter().zip(&bases).map(|(p, a)| (p.n, a)).collect();
    let usable = if bases.len() == points.len() { extrapolate(&pairs) } else { None };
    let Some((value, err)) = usable else {
        // No usable extrapolation: grow the smallest point that may grow.
        return match points.iter().enumerate().filter(|(_, p)| p.runs < target.max_runs).min_by_key(|(_, p)| p.runs) {
            Some((i, p)) => Decision::More { index: i, total: p.runs.saturating_mul(2).min(target.max_runs) },
            None => Decision::MaxRuns,
        };
    };
    if target.met(value, err) {
        return Decision::Met;
    }
    let runs: Vec<u32> = points.iter().map(|p| p.runs).collect();
    // The projected c_inf error with point i grown to `total` runs.
    let projected = |i: usize, total: u32| -> Option<f64> {
        let mut totals = runs.clone();
        totals[i] = total;
        projected_err(points, &bases, &totals, &extrapolate)
    };
    // Keep the error estimates usable: a point with fewer than
    // TRUSTED_RUNS runs and fewer than a quarter of the group's largest run
    // count is grown first. A jackknife error from n runs is itself
    // uncertain by about 1/sqrt(2(n - 1)) (40% at n = 4); an underestimated
    // one would win the fit's weight and never be grown (measured: a 4-run
    // point at N = 400 kept while its neighbours took 500). Above
    // TRUSTED_RUNS the design decides, and may hold a size where it is.
    let most = runs.iter().copied().max().unwrap_or(0);
    if let Some((i, p)) = points
        .iter()
        .enumerate()
        .filter(|(_, p)| p.runs < target.max_runs && p.runs < TRUSTED_RUNS && p.runs.saturating_mul(4) < most)
        .min_by_key(|(_, p)| p.runs)
    {
        return Decision::More { index: i, total: p.runs.saturating_mul(2).max(p.runs + 1).min(target.max_runs) };
    }
    // The sizes the design grows are the candidates; if it grows none (no
    // step helps, or the plan is unusable), every point that may grow is.
    let plan = design(target, points, &extrapolate);
    let planned = |i: usize| plan.as_ref().map(|d| d.sizes[i].planned_runs);
    let growing: Vec<usize> = (0..points.len()).filter(|&i| planned(i).is_some_and(|t| t > runs[i])).collect();
    let candidates: Vec<usize> =
        if growing.is_empty() { (0..points.len()).filter(|&i| runs[i] < target.max_runs).collect() } else { growing };
    let mut best: Option<(f64, usize, u32)> = None;
    for i in candidates {
        let p = &points[i];
        let total = p.runs.saturating_mul(2).max(p.runs + 1).min(target.max_runs);
        let added = total - p.runs;
        let Some(new_err) = projected(i, total) else { continue };
        let gain = (err * err - new_err * new_err) / (f64::from(added) * p.run_cost);
        if best.is_none_or(|(g, _, _)| gain > g) {
            best = Some((gain, i, total));
        }
    }
    let Some((_, index, doubled)) = best else { return Decision::MaxRuns };
    // If growing the chosen point alone is projected to meet the goal before
    // doubling, take the smallest such count (no overshoot in the last
    // round); otherwise no more than the plan gives it this round.
    let goal = target.goal_error(value);
    let have = points[index].runs;
    let meets = |total: u32| projected(index, total).is_some_and(|e| e <= goal);
    let total = if meets(doubled) {
        let (mut lo, mut hi) = (have, doubled);
        while hi - lo > 1 {
            let mid = lo + (hi - lo) / 2;
            if meets(mid) { hi = mid } else { lo = mid }
        }
        hi
    } else {
        planned(index).filter(|t| *t > have).map_or(doubled, |t| t.min(doubled))
    };
    Decision::More { index, total }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn target(q: Quantity, goal: Goal) -> Target {
        Target { quantity: q, goal, min_runs: 4, max_runs: 64 }
    }

    #[test]
    fn point_stops_when_met_and_at_max() {
        let t = target(Quantity::C, Goal::Rel(0.01));
        assert_eq!(point_decision(&t, 4, 1.1, 0.010), Decision::Met);
        assert_eq!(point_decision(&t, 64, 1.1, 0.05), Decision::MaxRuns);
        assert_eq!(point_decision(&t, 4, f64::NAN, 0.01), Decision::More { index: 0, total: 8 });
    }

    #[test]
    fn point_grows_by_the_inverse_square_law_at_most_doubling() {
        let t = target(Quantity::NuTilde, Goal::Abs(0.01));
        // err 0.012 with 10 runs: 10 * 1.44 = 14.4 -> 15 runs.
        assert_eq!(point_decision(&t, 10, 1.0, 0.012), Decision::More { index: 0, total: 15 });
        // err 0.05 with 4 runs would need 100: capped at 8 this round.
        assert_eq!(point_decision(&t, 4, 1.0, 0.05), Decision::More { index: 0, total: 8 });
        // Near the maximum: capped at 64.
        assert_eq!(point_decision(&t, 40, 1.0, 0.05), Decision::More { index: 0, total: 64 });
        // Just above the goal: at least one more run.
        assert_eq!(point_decision(&t, 10, 1.0, 0.01000001), Decision::More { index: 0, total: 11 });
    }

    /// A stand-in extrapolation: unweighted-by-N intercept of a straight
    /// line in 1/N through the nu~' values, with the exact error of a
    /// weighted least-squares intercept.
    fn fake_extrapolate(points: &[(usize, &PointReport)]) -> Option<(f64, f64)> {
        let (mut sw, mut swx, mut swxx, mut swy, mut swxy) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for (n, a) in points {
            let x = 1.0 / *n as f64;
            let y = Some(a.nu_tilde_prime).filter(|y| !y.is_nan())?;
            let e = Some(a.nu_tilde_prime_err).filter(|e| !e.is_nan())?;
            let w = 1.0 / (e * e);
            sw += w;
            swx += w * x;
            swxx += w * x * x;
            swy += w * y;
            swxy += w * x * y;
        }
        let det = sw * swxx - swx * swx;
        if det <= 0.0 {
            return None;
        }
        let intercept = (swxx * swy - swx * swxy) / det;
        Some((intercept, (swxx / det).sqrt()))
    }

    fn point(n: usize, runs: u32, err: f64) -> GroupPoint {
        GroupPoint {
            n,
            runs,
            run_cost: n as f64,
            analysis: Some(PointReport {
                nu_tilde_prime: 1.0 + 100.0 / n as f64,
                nu_tilde_prime_err: err,
                ..Default::default()
            }),
        }
    }

    #[test]
    fn group_last_round_takes_only_the_runs_projected_to_meet_the_goal() {
        // With err ~ 1/sqrt(runs) at the chosen point, the goal sits between
        // the current error and the doubled one: the count is the smallest
        // whose projection meets it, checked against the projection itself.
        let pts = [point(1000, 16, 0.01), point(3000, 16, 0.01)];
        let pairs: Vec<(usize, &PointReport)> = pts.iter().map(|p| (p.n, p.analysis.as_ref().unwrap())).collect();
        let (_, e0) = fake_extrapolate(&pairs).unwrap();
        let t = Target { quantity: Quantity::CInf, goal: Goal::Abs(0.93 * e0), min_runs: 4, max_runs: 64 };
        let Decision::More { index, total } = group_decision(&t, &pts, fake_extrapolate) else { panic!() };
        assert!(total > 16 && total < 32, "total {total}");
        let err_at = |runs: u32| {
            let mut trial = pts.to_vec();
            trial[index] = point(pts[index].n, runs, 0.01 * (16.0 / f64::from(runs)).sqrt());
            fake_extrapolate(&trial.iter().map(|p| (p.n, p.analysis.as_ref().unwrap())).collect::<Vec<_>>()).unwrap().1
        };
        assert!(err_at(total) <= 0.93 * e0 && err_at(total - 1) > 0.93 * e0);
    }

    #[test]
    fn group_grows_a_point_left_far_behind_first() {
        // The 3000 point's 4-run error looks tiny, so the variance score
        // alone would never grow it; the balance rule does.
        let t = Target { quantity: Quantity::CInf, goal: Goal::Abs(1e-6), min_runs: 4, max_runs: 1024 };
        let pts = [point(1000, 64, 0.01), point(1500, 64, 0.01), point(3000, 4, 0.0001)];
        assert_eq!(group_decision(&t, &pts, fake_extrapolate), Decision::More { index: 2, total: 8 });
    }

    #[test]
    fn group_met_and_max() {
        let t = Target { quantity: Quantity::CInf, goal: Goal::Rel(0.5), min_runs: 4, max_runs: 8 };
        let pts = [point(1000, 4, 0.01), point(3000, 4, 0.01)];
        assert_eq!(group_decision(&t, &pts, fake_extrapolate), Decision::Met);
        let t = Target { goal: Goal::Abs(1e-6), ..t };
        let pts = [point(1000, 8, 0.01), point(3000, 8, 0.01)];
        assert_eq!(group_decision(&t, &pts, fake_extrapolate), Decision::MaxRuns);
    }

    #[test]
    fn group_grows_the_point_that_reduces_the_intercept_error_most_per_cpu() {
        let t = Target { quantity: Quantity::CInf, goal: Goal::Abs(1e-4), min_runs: 4, max_runs: 64 };
        // Equal errors and runs: the large-N point pins the intercept (its
        // 1/N is nearest 0), and with these sizes that outweighs its 3x cost.
        let pts = [point(1000, 4, 0.01), point(1500, 4, 0.01), point(3000, 4, 0.01)];
        let d = group_decision(&t, &pts, fake_extrapolate);
        // Check the choice against a brute-force evaluation of the score.
        let (_, e0) =
            fake_extrapolate(&pts.iter().map(|p| (p.n, p.analysis.as_ref().unwrap())).collect::<Vec<_>>()).unwrap();
        let mut scores = Vec::new();
        for i in 0..pts.len() {
            let mut trial = pts.to_vec();
            trial[i] = point(pts[i].n, 8, 0.01 / 2f64.sqrt());
            let (_, e) =
                fake_extrapolate(&trial.iter().map(|p| (p.n, p.analysis.as_ref().unwrap())).collect::<Vec<_>>())
                    .unwrap();
            scores.push((e0 * e0 - e * e) / (4.0 * pts[i].n as f64));
        }
        let best = (0..3).max_by(|a, b| scores[*a].total_cmp(&scores[*b])).unwrap();
        assert_eq!(d, Decision::More { index: best, total: 8 });
        // A point already at the maximum is never chosen.
        let mut capped = pts.to_vec();
        capped[best].runs = 64;
        match group_decision(&t, &capped, fake_extrapolate) {
            Decision::More { index, .. } => assert_ne!(index, best),
            other => panic!("expected more runs, got {other:?}"),
        }
    }

    /// A group whose points follow err_i = s_i / sqrt(runs) exactly, with
    /// nu~' on a line in 1/N, and run cost `costs[i]`.
    fn exact_group(sizes: &[usize], per_run: &[f64], costs: &[f64], runs: &[u32]) -> Vec<GroupPoint> {
        sizes
            .iter()
            .zip(per_run)
            .zip(costs)
            .zip(runs)
            .map(|(((&n, &s), &c), &r)| GroupPoint { run_cost: c, ..point(n, r, s / f64::from(r).sqrt()) })
            .collect()
    }

    /// Two sizes: the closed form of the module docs. Intercept variance
    /// (x2^2 s1^2 / n1 + x1^2 s2^2 / n2) / (x1 - x2)^2; least CPU to eps
    /// B = (x2 s1 sqrt(c1) + x1 s2 sqrt(c2))^2 / ((x1 - x2)^2 eps^2) with
    /// n_i ~ x_j s_i / sqrt(c_i).
    fn two_size_optimum(x: [f64; 2], s: [f64; 2], c: [f64; 2], eps: f64) -> (f64, f64) {
        let a = [x[1] * s[0] * c[0].sqrt(), x[0] * s[1] * c[1].sqrt()];
        let b = (a[0] + a[1]).powi(2) / ((x[0] - x[1]).powi(2) * eps * eps);
        // Runs ratio n1 / n2 = (a1 / c1) / (a2 / c2).
        (b, (a[0] / c[0]) / (a[1] / c[1]))
    }

    #[test]
    fn design_of_two_sizes_is_the_closed_form_optimum() {
        // Unequal per-run errors and costs not proportional to N, so the
        // optimum is not a symmetric accident.
        let (sizes, s, c) = ([1000, 2000], [0.08, 0.15], [1000.0, 2600.0]);
        let x = [1e-3, 5e-4];
        // About 1300 and 3000 runs at the optimum.
        let eps = 0.006;
        let (b_opt, ratio_opt) = two_size_optimum(x, s, c, eps);
        let t = Target { quantity: Quantity::CInf, goal: Goal::Abs(eps), min_runs: 2, max_runs: 1 << 20 };
        let pts = exact_group(&sizes, &s, &c, &[2, 2]);
        let d = design(&t, &pts, fake_extrapolate).unwrap();
        assert!(d.meets_goal && d.projected_err <= eps, "{d:?}");
        let n = [f64::from(d.sizes[0].planned_runs), f64::from(d.sizes[1].planned_runs)];
        // The greedy steps are 1/8 of a point's runs (rounded up: at most
        // 1/8 + 1/n), so the marginal gains of both sizes stay within
        // (1 + 1/8 + 1/n)^2 of each other and the runs ratio within
        // q = 1 + 1/8 + 1/n of the optimum's (module docs).
        let q = 1.125 + 1.0 / n[0].min(n[1]);
        let ratio = n[0] / n[1];
        assert!(ratio / ratio_opt <= q && ratio_opt / ratio <= q, "runs ratio {ratio} against {ratio_opt} (q {q})");
        // CPU: never below the optimum (the goal is met), and above it by
        // at most the ratio's penalty (q + 1/q + 2) / 4 times the last step
        // (at most q of the CPU before it).
        let cost = n[0] * c[0] + n[1] * c[1];
        let bound = b_opt * (q + 1.0 / q + 2.0) / 4.0 * q;
        assert!(cost >= b_opt * (1.0 - 1e-9) && cost <= bound, "cost {cost}, optimum {b_opt}, bound {bound}");
    }

    #[test]
    fn design_efficiency_of_two_sizes_is_the_exact_finite_step_gain() {
        // Two sizes make Var(intercept) = sum A_i / n_i with
        // A_1 = x2^2 s1^2 / D^2, A_2 = x1^2 s2^2 / D^2 (D = x1 - x2), so a
        // step of k runs at size i gains A_i k / (n_i (n_i + k)), per cost
        // A_i / (n_i (n_i + k) c_i): the efficiencies are known exactly
        // (to rounding, 1e-9).
        let (sizes, s, c, runs) = ([1000, 3000], [0.05, 0.2], [1.0, 4.0], [16u32, 24u32]);
        let x: [f64; 2] = [1e-3, 1.0 / 3000.0];
        let dd = (x[0] - x[1]).powi(2);
        let a = [x[1] * x[1] * s[0] * s[0] / dd, x[0] * x[0] * s[1] * s[1] / dd];
        let k = [2.0, 3.0]; // 1/8 of 16 and 24
        let g: Vec<f64> = (0..2).map(|i| a[i] / (f64::from(runs[i]) * (f64::from(runs[i]) + k[i]) * c[i])).collect();
        let top = g[0].max(g[1]);
        // A goal already met: the plan adds nothing, so the efficiencies are
        // those of the current counts.
        let t = Target { quantity: Quantity::CInf, goal: Goal::Abs(1.0), min_runs: 2, max_runs: 64 };
        let d = design(&t, &exact_group(&sizes, &s, &c, &runs), fake_extrapolate).unwrap();
        assert_eq!((d.sizes[0].planned_runs, d.sizes[1].planned_runs), (16, 24));
        for (i, (size, gi)) in d.sizes.iter().zip(&g).enumerate() {
            assert!((size.efficiency - gi / top).abs() < 1e-9, "size {i}: {} against {}", size.efficiency, gi / top);
        }
    }

    #[test]
    fn design_holds_the_middle_size_and_splits_the_ends_as_the_closed_form() {
        // Equal per-run errors, cost ~ N, N = 1000, 1500, 2000: Elfving's
        // theorem puts the optimum on at most two sizes; of the three pairs
        // (1000, 2000) needs the least CPU (module docs), so the middle size
        // gets nothing and the ends split as the two-size closed form
        // (26% / 74% of the CPU).
        let sizes = [1000, 1500, 2000];
        let s = [0.1; 3];
        let c = [1000.0, 1500.0, 2000.0];
        // About 380 and 540 runs at the ends at the optimum.
        let eps = 0.01;
        let t = Target { quantity: Quantity::CInf, goal: Goal::Abs(eps), min_runs: 2, max_runs: 1 << 20 };
        let d = design(&t, &exact_group(&sizes, &s, &c, &[2, 2, 2]), fake_extrapolate).unwrap();
        assert!(d.meets_goal, "{d:?}");
        assert_eq!(d.sizes[1].planned_runs, 2, "{d:?}");
        assert_ne!(d.sizes[1].role, SizeRole::Grow);
        assert_eq!((d.sizes[0].role, d.sizes[2].role), (SizeRole::Grow, SizeRole::Grow));
        let n = [f64::from(d.sizes[0].planned_runs), f64::from(d.sizes[2].planned_runs)];
        let (b_opt, ratio_opt) = two_size_optimum([1e-3, 5e-4], [0.1, 0.1], [1000.0, 2000.0], eps);
        // The middle's 2 runs are still in the fit: they can only lower the
        // CPU the ends need, by at most their share of the information, 2
        // runs against the ends' hundreds (< 1%); the bounds of the
        // two-size test, widened by that.
        let q = 1.125 + 1.0 / n[0].min(n[1]);
        let held = 2.0 / n[0].min(n[1]);
        let ratio = n[0] / n[1];
        assert!(
            ratio / ratio_opt <= q * (1.0 + held) && ratio_opt / ratio <= q * (1.0 + held),
            "ratio {ratio} against {ratio_opt}"
        );
        let cost = n[0] * 1000.0 + n[1] * 2000.0;
        assert!(
            cost >= b_opt * (1.0 - held) && cost <= b_opt * (q + 1.0 / q + 2.0) / 4.0 * q,
            "cost {cost} against {b_opt}"
        );
    }

    #[test]
    fn design_flags_a_size_whose_information_costs_out_of_line() {
        // A near-critical N = 3000: per-run error 10x the others' (variance
        // 100x; tau0 and 1 + omega0 tau0 diverge there) at 3x the cost.
        let sizes = [1000, 2000, 3000];
        let s = [0.1, 0.1, 1.0];
        let c = [1000.0, 2000.0, 3000.0];
        let t = Target { quantity: Quantity::CInf, goal: Goal::Abs(0.01), min_runs: 2, max_runs: 4096 };
        let d = design(&t, &exact_group(&sizes, &s, &c, &[16; 3]), fake_extrapolate).unwrap();
        assert_eq!(d.sizes[2].role, SizeRole::Costly, "{d:?}");
        assert_eq!(d.sizes[2].planned_runs, 16);
        // Its efficiency at the planned counts n, by the envelope theorem:
        // dVar/dn_i = -u_i^2 s_i^2 / n_i^2, u_i the WLS intercept's
        // coefficient of point i, per cost c_i. The design's finite step
        // (1/8 of the runs) changes a point's weight in the fit by 12.5%
        // and its gain by about as much again against the derivative, so
        // the relative efficiencies agree within 2 x 12.5% = 25%; the
        // closed form is ~0.01, far below COSTLY_EFFICIENCY = 0.25.
        let n: Vec<f64> = d.sizes.iter().map(|z| f64::from(z.planned_runs)).collect();
        let w: Vec<f64> = (0..3).map(|i| n[i] / (s[i] * s[i])).collect();
        let x: Vec<f64> = sizes.iter().map(|n| 1.0 / *n as f64).collect();
        let (sw, swx, swxx) =
            (0..3).fold((0.0, 0.0, 0.0), |(a, b, cc), i| (a + w[i], b + w[i] * x[i], cc + w[i] * x[i] * x[i]));
        let det = sw * swxx - swx * swx;
        let eff: Vec<f64> = (0..3)
            .map(|i| {
                let u = w[i] * (swxx - swx * x[i]) / det;
                u * u * s[i] * s[i] / (n[i] * n[i] * c[i])
            })
            .collect();
        let top = eff.iter().copied().fold(0.0, f64::max);
        assert!(eff[2] / top < 0.05, "the case is not what it claims: {}", eff[2] / top);
        assert!(
            (d.sizes[2].efficiency / (eff[2] / top) - 1.0).abs() < 0.25,
            "{} against {}",
            d.sizes[2].efficiency,
            eff[2] / top
        );
        // The sizes it grows buy about equally at the optimum: within the
        // steps' (1 + 1/8 + 1/n)^2 (module docs).
        let q = (1.125 + 1.0 / n[0].min(n[1])).powi(2);
        assert!(d.sizes[0].efficiency >= 1.0 / q && d.sizes[1].efficiency >= 1.0 / q, "{d:?}");
    }

    #[test]
    fn group_rounds_follow_the_design_to_the_goal() {
        // The decision, round after round on a group whose errors follow
        // s / sqrt(runs) exactly: the middle size is never grown, the goal
        // is met, and the CPU stays within the design's bound of the
        // two-size optimum (test above), plus the runs every size started
        // with (sunk before any design).
        let sizes = [1000, 1500, 2000];
        let s = [0.1; 3];
        let c = [1000.0, 1500.0, 2000.0];
        let eps = 0.01;
        let t = Target { quantity: Quantity::CInf, goal: Goal::Abs(eps), min_runs: 16, max_runs: 1 << 16 };
        let mut runs = [16u32; 3];
        for _ in 0..200 {
            match group_decision(&t, &exact_group(&sizes, &s, &c, &runs), fake_extrapolate) {
                Decision::More { index, total } => {
                    assert!(total > runs[index] && total <= 2 * runs[index]);
                    runs[index] = total;
                }
                Decision::Met => break,
                Decision::MaxRuns => panic!("max_runs at {runs:?}"),
            }
        }
        assert_eq!(group_decision(&t, &exact_group(&sizes, &s, &c, &runs), fake_extrapolate), Decision::Met);
        assert_eq!(runs[1], 16, "{runs:?}");
        let (b_opt, _) = two_size_optimum([1e-3, 5e-4], [0.1, 0.1], [1000.0, 2000.0], eps);
        let q = 1.125 + 1.0 / f64::from(runs[0].min(runs[2]));
        let cost: f64 = runs.iter().zip(&c).map(|(r, c)| f64::from(*r) * c).sum();
        let sunk = 16.0 * c.iter().sum::<f64>();
        assert!(cost <= b_opt * (q + 1.0 / q + 2.0) / 4.0 * q + sunk, "cost {cost}, optimum {b_opt}, runs {runs:?}");
    }
}
