//! A sweep file's `target` (precision targets, `crate::target`), validated.

use serde::Deserialize;

use super::{MAX_SEEDS, bad};
use crate::CoordinatorError;
use crate::target::{Goal, Quantity, Target};

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct TargetFile {
    quantity: String,
    rel_error: Option<f64>,
    abs_error: Option<f64>,
    min_runs: Option<u32>,
    max_runs: Option<u32>,
}

/// Default `min_runs` of a target.
pub(crate) const DEFAULT_MIN_RUNS: u32 = 4;
/// Default `max_runs` of a target.
pub(crate) const DEFAULT_MAX_RUNS: u32 = 64;

pub(super) fn check_target(source: &str, key: &str, t: &TargetFile) -> Result<Target, CoordinatorError> {
    let quantity = Quantity::parse(&t.quantity).ok_or_else(|| {
        bad(
            source,
            &format!("{key}.quantity"),
            format!("{:?}", t.quantity),
            &format!("must be one of {}", Quantity::NAMES),
        )
    })?;
    let goal = match (t.rel_error, t.abs_error) {
        (Some(r), None) => {
            if !(r.is_finite() && r > 0.0 && r < 1.0) {
                return Err(bad(source, &format!("{key}.rel_error"), r, "must be in (0, 1)"));
            }
            Goal::Rel(r)
        }
        (None, Some(a)) => {
            if !(a.is_finite() && a > 0.0) {
                return Err(bad(source, &format!("{key}.abs_error"), a, "must be a finite number > 0"));
            }
            Goal::Abs(a)
        }
        (Some(_), Some(_)) => {
            return Err(bad(source, key, "rel_error and abs_error", "give one of rel_error or abs_error, not both"));
        }
        (None, None) => return Err(bad(source, key, "(no error goal)", "give rel_error or abs_error")),
    };
    let min_runs = t.min_runs.unwrap_or(DEFAULT_MIN_RUNS);
    let max_runs = t.max_runs.unwrap_or(DEFAULT_MAX_RUNS.max(min_runs));
    if !(2..=MAX_SEEDS).contains(&min_runs) {
        return Err(bad(
            source,
            &format!("{key}.min_runs"),
            min_runs,
            &format!("must be in [2, {MAX_SEEDS}] (the jackknife needs two runs)"),
        ));
    }
    if !(min_runs..=MAX_SEEDS).contains(&max_runs) {
        return Err(bad(
            source,
            &format!("{key}.max_runs"),
            max_runs,
            &format!("must be in [min_runs = {min_runs}, {MAX_SEEDS}]"),
        ));
    }
    Ok(Target { quantity, goal, min_runs, max_runs })
}
