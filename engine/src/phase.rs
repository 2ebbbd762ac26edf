//! Fast and accurate e^{i 2 pi x / L} for the W_perp sums.
//!
//! A sample needs cos and sin of k_m x and k_m y for every fictive particle;
//! with `f64::sin_cos` that costs as much as several time steps of dynamics.
//! Here 256 x / L is split as j + r with j the nearest integer (any x with
//! |x| < 2^40 L works, also slightly outside [0, L)) and r in [-1/2, 1/2],
//! and e^{i 2 pi x / L} = e^{i 2 pi j / 256} e^{i 2 pi r / 256}. The first
//! factor comes from a 256-entry table filled with `sin_cos`; the second
//! has |angle| <= pi / 256 = 0.0123, where the Taylor series truncated
//! after r^5 (sin) and r^6 (cos) errs by at most 0.0123^7 / 7! < 1e-17 and
//! 0.0123^8 / 8! < 1e-20. What remains is rounding:
//! a few ulps per factor and about 1e-16 rad from forming x / L, so each
//! term is within ~5e-16 of the exact value (tested against `sin_cos` in
//! this module and on whole W sums in `engine/tests/dsmc.rs`).

use std::f64::consts::TAU;

/// Table size (a power of two, so the index wraps with a mask).
const TABLE_LEN: usize = 256;

/// Table of e^{i 2 pi j / 256} and the scale x -> 256 x / L.
#[derive(Debug, Clone)]
pub(crate) struct Phase {
    /// 256 / L.
    scale: f64,
    /// (cos, sin) of 2 pi j / 256.
    table: Box<[(f64, f64); TABLE_LEN]>,
}

impl Phase {
    /// Phases e^{i 2 pi x / side}.
    pub(crate) fn new(side: f64) -> Self {
        let mut table = Box::new([(0.0, 0.0); TABLE_LEN]);
        for (j, entry) in table.iter_mut().enumerate() {
            let (s, c) = (TAU * j as f64 / TABLE_LEN as f64).sin_cos();
            *entry = (c, s);
        }
        Phase { scale: TABLE_LEN as f64 / side, table }
    }

    /// (cos, sin) of 2 pi x / side (MD's samples; [`Phase::cis_batch`]
    /// gives the same bits for blocks).
    #[inline(always)]
    pub(crate) fn cis(&self, x: f64) -> (f64, f64) {
        // Round u to the nearest integer j by the 1.5 * 2^52 trick (no
        // float-to-int conversion); j's low bits index the table and
        // r = u - j is in [-1/2, 1/2].
        const MAGIC: f64 = 6_755_399_441_055_744.0;
        let u = x * self.scale;
        let shifted = u + MAGIC;
        let j = shifted - MAGIC;
        let r = (u - j) * (TAU / TABLE_LEN as f64);
        let r2 = r * r;
        let sin_r = r * (1.0 + r2 * (-1.0 / 6.0 + r2 * (1.0 / 120.0)));
        let cos_r = 1.0 + r2 * (-0.5 + r2 * (1.0 / 24.0 + r2 * (-1.0 / 720.0)));
        let index = (shifted.to_bits() as usize) & (TABLE_LEN - 1);
        let (cj, sj) = self.table[index];
        (cj * cos_r - sj * sin_r, sj * cos_r + cj * sin_r)
    }
}

impl Phase {
    /// `cis` of every `x[k]` into `(cos[k], sin[k])`, the same values bit for
    /// bit. In two loops without data-dependent branches, so that the
    /// compiler vectorises the reduction and the polynomials (one `cis` at a
    /// time is a chain of ~20 dependent scalar operations per coordinate);
    /// only the table lookup stays scalar. Callers pass blocks of
    /// [`BATCH`] values, which stay in L1.
    #[inline(always)]
    pub(crate) fn cis_batch(&self, x: &[f64; BATCH], cos: &mut [f64; BATCH], sin: &mut [f64; BATCH]) {
        const MAGIC: f64 = 6_755_399_441_055_744.0;
        let mut index = [0u32; BATCH];
        for k in 0..BATCH {
            let u = x[k] * self.scale;
            let shifted = u + MAGIC;
            let j = shifted - MAGIC;
            let r = (u - j) * (TAU / TABLE_LEN as f64);
            let r2 = r * r;
            sin[k] = r * (1.0 + r2 * (-1.0 / 6.0 + r2 * (1.0 / 120.0)));
            cos[k] = 1.0 + r2 * (-0.5 + r2 * (1.0 / 24.0 + r2 * (-1.0 / 720.0)));
            index[k] = (shifted.to_bits() as u32) & (TABLE_LEN as u32 - 1);
        }
        for k in 0..BATCH {
            let (cj, sj) = self.table[index[k] as usize & (TABLE_LEN - 1)];
            let (cos_r, sin_r) = (cos[k], sin[k]);
            cos[k] = cj * cos_r - sj * sin_r;
            sin[k] = sj * cos_r + cj * sin_r;
        }
    }
}

/// Block length of [`Phase::cis_batch`].
pub(crate) const BATCH: usize = 64;

#[cfg(test)]
mod tests {
    use super::*;

    /// Absolute error against `sin_cos` over many turns, negative arguments
    /// and the points where the table index changes. The bound 2e-15 is
    /// about 8 ulps at 1 (observed: ~4e-16).
    #[test]
    fn matches_std_sin_cos() {
        let side = 316.227_766_016_837_94;
        let phase = Phase::new(side);
        let k = TAU / side;
        let mut worst: f64 = 0.0;
        let n = 200_000;
        for i in 0..n {
            // Covers [-side, 2 side) densely, plus exact table points.
            let x = -side + 3.0 * side * (i as f64 + 0.123) / n as f64;
            for x in [x, side * (i % 512) as f64 / 256.0] {
                let (c, s) = phase.cis(x);
                let (se, ce) = (k * x).sin_cos();
                worst = worst.max((c - ce).abs()).max((s - se).abs());
            }
        }
        assert!(worst < 2e-15, "worst absolute error {worst:e}");
    }

    /// The batched phases are the scalar ones, bit for bit (the samples of
    /// both engines must not change with the batching).
    #[test]
    fn batch_matches_scalar_bit_for_bit() {
        let side = 316.227_766_016_837_94;
        let phase = Phase::new(side);
        let mut x = [0.0; BATCH];
        let (mut c, mut s) = ([0.0; BATCH], [0.0; BATCH]);
        for round in 0..1000 {
            for (k, v) in x.iter_mut().enumerate() {
                *v = -side + 3.0 * side * ((round * BATCH + k) as f64 * 0.618_033_988_749_895).fract();
            }
            phase.cis_batch(&x, &mut c, &mut s);
            for k in 0..BATCH {
                let (ce, se) = phase.cis(x[k]);
                assert_eq!((c[k].to_bits(), s[k].to_bits()), (ce.to_bits(), se.to_bits()), "x = {}", x[k]);
            }
        }
    }
}
