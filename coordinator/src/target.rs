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
//! - For the `c_inf` target of a group, the candidate batches are "double
//!   the runs of point i" (capped at `max_runs`); each is scored by the
//!   reduction of the variance of c_inf it would bring (the extrapolation
//!   redone with point i's errors scaled by sqrt(n_i / (n_i + b_i))) per
//!   unit of CPU (b_i runs of cost proportional to N_i), and the best one
//!   is queued; if fewer runs than a doubling are projected to meet the
//!   goal, only those are (the last round does not overshoot). Small N points are cheap but far from 1/N = 0; large N
//!   points pin the intercept: the score weighs both.
//! - A goal that is met, or `max_runs` reached everywhere it could help, ends
//!   the target; the latter is reported as `max_runs`, never as met.

use serde::{Deserialize, Serialize};
use serde_json::Value;

/// The quantity a target constrains.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Quantity {
    /// Reduced viscosity nu~ of a point.
    NuTilde,
    /// Fluctuation-dissipation coefficient c (fitted C(0)) of a point.
    C,
    /// c from the raw C(0).
    CRaw,
    /// nu~' = c nu~ of a point.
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
pub enum Decision {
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

/// The value and error of `quantity` in a point's analysis JSON (NaN when
/// missing).
pub fn estimate(analysis: &Value, quantity: Quantity) -> (f64, f64) {
    let get = |k: &str| analysis.get(k).and_then(Value::as_f64).unwrap_or(f64::NAN);
    let name = quantity.as_str();
    (get(name), get(&format!("{name}_err")))
}

/// The decision for a point-level target after an analysis of `runs` runs
/// that gave `value +- err`.
pub fn point_decision(target: &Target, runs: u32, value: f64, err: f64) -> Decision {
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

/// One point of a group for the `c_inf` decision.
#[derive(Debug, Clone)]
pub struct GroupPoint {
    /// Its N.
    pub n: usize,
    /// Runs analysed.
    pub runs: u32,
    /// Its analysis JSON (nu_tilde, nu_tilde_prime, their errors and covariance).
    pub analysis: Value,
}

/// The decision for a group-level (`c_inf`) target. `extrapolate` maps
/// (N, analysis) pairs to the c_inf estimate (value, err); it is passed in so
/// this stays a pure function testable with any fit.
pub fn group_decision(
    target: &Target,
    points: &[GroupPoint],
    extrapolate: impl Fn(&[(usize, &Value)]) -> Option<(f64, f64)>,
) -> Decision {
    let pairs: Vec<(usize, &Value)> = points.iter().map(|p| (p.n, &p.analysis)).collect();
    let Some((value, err)) = extrapolate(&pairs) else {
        // No usable extrapolation: grow the smallest point that may grow.
        return match points.iter().enumerate().filter(|(_, p)| p.runs < target.max_runs).min_by_key(|(_, p)| p.runs) {
            Some((i, p)) => Decision::More { index: i, total: p.runs.saturating_mul(2).min(target.max_runs) },
            None => Decision::MaxRuns,
        };
    };
    if target.met(value, err) {
        return Decision::Met;
    }
    // The projected c_inf error with point i grown to `total` runs.
    let projected = |i: usize, total: u32| -> Option<f64> {
        let p = &points[i];
        let shrink = f64::from(p.runs) / f64::from(total);
        // Every error of every route falls as 1/sqrt(runs), every
        // covariance as 1/runs: whichever estimator the extrapolation uses.
        let mut scaled = p.analysis.clone();
        if let Some(map) = scaled.as_object_mut() {
            for (k, v) in map.iter_mut() {
                let Some(x) = v.as_f64() else { continue };
                if k.ends_with("_err") {
                    *v = serde_json::json!(x * shrink.sqrt());
                } else if k.starts_with("cov_") {
                    *v = serde_json::json!(x * shrink);
                }
            }
        }
        let trial: Vec<(usize, &Value)> =
            points.iter().enumerate().map(|(j, q)| (q.n, if j == i { &scaled } else { &q.analysis })).collect();
        extrapolate(&trial).map(|(_, e)| e)
    };
    // Keep the error estimates comparable: a point with fewer than a quarter
    // of the group's largest run count is grown first. A jackknife error from
    // n runs is itself uncertain by about 1/sqrt(2(n - 1)) (40% at n = 4);
    // an underestimated one would win the fit's weight and never be grown
    // (measured: a 4-run point at N = 400 kept while its neighbours took 500).
    let most = points.iter().map(|p| p.runs).max().unwrap_or(0);
    if let Some((i, p)) = points
        .iter()
        .enumerate()
        .filter(|(_, p)| p.runs < target.max_runs && p.runs.saturating_mul(4) < most)
        .min_by_key(|(_, p)| p.runs)
    {
        return Decision::More { index: i, total: p.runs.saturating_mul(2).max(p.runs + 1).min(target.max_runs) };
    }
    let mut best: Option<(f64, usize, u32)> = None;
    for (i, p) in points.iter().enumerate() {
        if p.runs >= target.max_runs {
            continue;
        }
        let total = p.runs.saturating_mul(2).max(p.runs + 1).min(target.max_runs);
        let added = total - p.runs;
        let Some(new_err) = projected(i, total) else { continue };
        let gain = (err * err - new_err * new_err) / (f64::from(added) * p.n as f64);
        if best.is_none_or(|(g, _, _)| gain > g) {
            best = Some((gain, i, total));
        }
    }
    let Some((_, index, doubled)) = best else { return Decision::MaxRuns };
    // If growing the chosen point alone is projected to meet the goal before
    // doubling, take the smallest such count (no overshoot in the last round).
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
        doubled
    };
    Decision::More { index, total }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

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
    fn fake_extrapolate(points: &[(usize, &Value)]) -> Option<(f64, f64)> {
        let (mut sw, mut swx, mut swxx, mut swy, mut swxy) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for (n, a) in points {
            let x = 1.0 / *n as f64;
            let y = a["nu_tilde_prime"].as_f64()?;
            let e = a["nu_tilde_prime_err"].as_f64()?;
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
        GroupPoint { n, runs, analysis: json!({"nu_tilde_prime": 1.0 + 100.0 / n as f64, "nu_tilde_prime_err": err}) }
    }

    #[test]
    fn group_last_round_takes_only_the_runs_projected_to_meet_the_goal() {
        // With err ~ 1/sqrt(runs) at the chosen point, the goal sits between
        // the current error and the doubled one: the count is the smallest
        // whose projection meets it, checked against the projection itself.
        let pts = [point(1000, 16, 0.01), point(3000, 16, 0.01)];
        let pairs: Vec<(usize, &Value)> = pts.iter().map(|p| (p.n, &p.analysis)).collect();
        let (_, e0) = fake_extrapolate(&pairs).unwrap();
        let t = Target { quantity: Quantity::CInf, goal: Goal::Abs(0.93 * e0), min_runs: 4, max_runs: 64 };
        let Decision::More { index, total } = group_decision(&t, &pts, fake_extrapolate) else { panic!() };
        assert!(total > 16 && total < 32, "total {total}");
        let err_at = |runs: u32| {
            let mut trial = pts.to_vec();
            trial[index] = point(pts[index].n, runs, 0.01 * (16.0 / f64::from(runs)).sqrt());
            fake_extrapolate(&trial.iter().map(|p| (p.n, &p.analysis)).collect::<Vec<_>>()).unwrap().1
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
        let (_, e0) = fake_extrapolate(&pts.iter().map(|p| (p.n, &p.analysis)).collect::<Vec<_>>()).unwrap();
        let mut scores = Vec::new();
        for i in 0..pts.len() {
            let mut trial = pts.to_vec();
            trial[i] = point(pts[i].n, 8, 0.01 / 2f64.sqrt());
            let (_, e) = fake_extrapolate(&trial.iter().map(|p| (p.n, &p.analysis)).collect::<Vec<_>>()).unwrap();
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
}
