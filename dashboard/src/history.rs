//! How a sweep's answer converged: c_inf of every extrapolated group with
//! its error against the CPU spent so far, observed while the dashboard
//! runs.
//!
//! The coordinator stores each group's latest extrapolation only, so
//! nothing on disk says what the error was earlier. The dashboard, which
//! lives as long as the coordinator that serves it, records an
//! observation whenever it sees a sweep's tables change: the CPU spent
//! (the engine seconds of every finished run, the `runs` table's
//! `wall_seconds`: one run is one core) and each group's `c_inf` and
//! `c_inf_err`. A sweep that ended before the coordinator started has one
//! observation, its last state. Plain functions over the tables; the
//! caller passes the tables in.

use std::collections::HashMap;

use crate::table::Table;

/// Most observations kept per sweep: past this, every other one of the
/// older half is dropped (the curve keeps its shape, memory stays bounded).
pub const MAX_OBSERVATIONS: usize = 512;

/// One group's extrapolated c_inf at one moment.
#[derive(Debug, Clone, PartialEq)]
pub struct GroupValue {
    /// The group key (`engine=md alpha=0.8`).
    pub group_key: String,
    /// c_inf.
    pub c_inf: f64,
    /// Its standard error.
    pub c_inf_err: f64,
}

/// What the sweep's tables said at one moment.
#[derive(Debug, Clone, PartialEq)]
pub struct Observation {
    /// CPU seconds of the finished runs.
    pub cpu_seconds: f64,
    /// Every group with a finite c_inf and error.
    pub groups: Vec<GroupValue>,
}

/// The observations of every sweep seen.
#[derive(Debug, Default)]
pub struct History {
    by_sweep: HashMap<u64, Vec<Observation>>,
}

impl History {
    /// Records `obs` for `sweep` unless it repeats the last observation
    /// (same CPU and values), replacing a last one with the same CPU.
    pub fn record(&mut self, sweep: u64, obs: Observation) {
        if obs.groups.is_empty() || !obs.cpu_seconds.is_finite() {
            return;
        }
        let list = self.by_sweep.entry(sweep).or_default();
        match list.last_mut() {
            Some(last) if *last == obs => return,
            Some(last) if last.cpu_seconds == obs.cpu_seconds => *last = obs,
            _ => list.push(obs),
        }
        if list.len() > MAX_OBSERVATIONS {
            let half = list.len() / 2;
            let older: Vec<Observation> = list.drain(..half).step_by(2).collect();
            list.splice(0..0, older);
        }
    }

    /// The observations of `sweep`, oldest first.
    pub fn of(&self, sweep: u64) -> &[Observation] {
        self.by_sweep.get(&sweep).map_or(&[], |v| v.as_slice())
    }
}

/// The observation the `runs` and `extrapolations` tables make now.
pub fn observe(runs: &Table, extrapolations: &Table) -> Observation {
    let cpu_seconds = (0..runs.len())
        .filter(|&r| runs.text(r, "state") == Some("done"))
        .filter_map(|r| runs.num(r, "wall_seconds"))
        .filter(|w| w.is_finite() && *w > 0.0)
        .sum();
    let groups = (0..extrapolations.len())
        .filter_map(|r| {
            let (c_inf, c_inf_err) = (extrapolations.num(r, "c_inf")?, extrapolations.num(r, "c_inf_err")?);
            (c_inf.is_finite() && c_inf_err.is_finite()).then(|| GroupValue {
                group_key: extrapolations.text(r, "group_key").unwrap_or("").to_string(),
                c_inf,
                c_inf_err,
            })
        })
        .collect();
    Observation { cpu_seconds, groups }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn obs(cpu: f64, err: f64) -> Observation {
        Observation {
            cpu_seconds: cpu,
            groups: vec![GroupValue { group_key: "engine=md alpha=0.8".into(), c_inf: 1.1, c_inf_err: err }],
        }
    }

    #[test]
    fn repeats_are_dropped_and_memory_is_bounded() {
        let mut h = History::default();
        h.record(1, obs(10.0, 0.1));
        h.record(1, obs(10.0, 0.1));
        assert_eq!(h.of(1).len(), 1);
        // Same CPU, a new value (a re-analysis): replaces the last.
        h.record(1, obs(10.0, 0.09));
        assert_eq!(h.of(1), &[obs(10.0, 0.09)]);
        h.record(1, obs(20.0, 0.07));
        assert_eq!(h.of(1).len(), 2);
        // Nothing extrapolated yet: nothing recorded.
        h.record(2, Observation { cpu_seconds: 5.0, groups: Vec::new() });
        assert!(h.of(2).is_empty());
        for k in 0..2000 {
            h.record(3, obs(f64::from(k), 1.0 / f64::from(k + 1)));
        }
        let kept = h.of(3);
        assert!(kept.len() <= MAX_OBSERVATIONS, "{}", kept.len());
        assert!(kept.windows(2).all(|w| w[0].cpu_seconds < w[1].cpu_seconds));
        assert_eq!(kept.last().map(|o| o.cpu_seconds), Some(1999.0));
    }
}
