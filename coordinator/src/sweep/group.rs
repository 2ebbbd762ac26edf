//! What N -> infinity extrapolations group by: every setting of a point
//! but N, as a key that prints and parses.

use granflux_engine::dsmc::CollisionScheme;
use granflux_format::EngineKind;

use crate::CoordinatorError;

/// What N -> infinity extrapolations group by: everything but N.
#[derive(Debug, Clone, PartialEq)]
pub struct GroupKey {
    /// Method.
    pub engine: EngineKind,
    /// Restitution coefficient.
    pub alpha: f64,
    /// DSMC f.
    pub f: Option<f64>,
    /// DSMC cells per side, when given directly.
    pub cells: Option<usize>,
    /// DSMC target N~_c, when M is derived from it.
    pub fictive_per_cell: Option<f64>,
    /// DSMC time step.
    pub dt: Option<f64>,
    /// DSMC scheme.
    pub scheme: Option<CollisionScheme>,
}

impl GroupKey {
    /// Stable text form (stored in SQLite, shown to users).
    pub fn text(&self) -> String {
        let mut s = format!("engine={} alpha={}", self.engine, self.alpha);
        if let Some(f) = self.f {
            s.push_str(&format!(" f={f}"));
        }
        if let Some(c) = self.cells {
            s.push_str(&format!(" cells={c}"));
        }
        if let Some(c) = self.fictive_per_cell {
            s.push_str(&format!(" fictive_per_cell={c}"));
        }
        if let Some(dt) = self.dt {
            s.push_str(&format!(" dt={dt}"));
        }
        if let Some(sc) = self.scheme {
            s.push_str(&format!(" collisions={}", sc.as_str()));
        }
        s
    }
}

impl std::str::FromStr for GroupKey {
    type Err = CoordinatorError;

    /// Reads the text [`GroupKey::text`] writes (from the store), so the
    /// service works with the typed key and never picks the text apart.
    fn from_str(text: &str) -> Result<Self, Self::Err> {
        let bad = |what: &str| CoordinatorError::Storage(format!("group key {text:?}: {what}"));
        let num = |k: &str, v: &str| v.parse::<f64>().map_err(|_| bad(&format!("{k} = {v:?} is not a number")));
        let mut key = GroupKey {
            engine: EngineKind::Md,
            alpha: f64::NAN,
            f: None,
            cells: None,
            fictive_per_cell: None,
            dt: None,
            scheme: None,
        };
        let (mut engine, mut alpha) = (false, false);
        for field in text.split(' ') {
            let (k, v) = field.split_once('=').ok_or_else(|| bad(&format!("{field:?} is not key=value")))?;
            match k {
                "engine" => {
                    key.engine = v.parse().map_err(|_| bad(&format!("engine {v:?}")))?;
                    engine = true;
                }
                "alpha" => {
                    key.alpha = num(k, v)?;
                    alpha = true;
                }
                "f" => key.f = Some(num(k, v)?),
                "cells" => key.cells = Some(v.parse().map_err(|_| bad(&format!("cells = {v:?}")))?),
                "fictive_per_cell" => key.fictive_per_cell = Some(num(k, v)?),
                "dt" => key.dt = Some(num(k, v)?),
                "collisions" => key.scheme = Some(v.parse().map_err(|_| bad(&format!("collisions = {v:?}")))?),
                other => return Err(bad(&format!("unknown key {other:?}"))),
            }
        }
        if !(engine && alpha) {
            return Err(bad("needs engine and alpha"));
        }
        Ok(key)
    }
}
