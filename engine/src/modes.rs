//! The transverse modes of every small wavevector (docs/physics.md 5b).
//!
//! The box holds every k = (2 pi / L)(m, n). The transverse velocity of k
//! is along t = (-n, m) / |(m, n)|, and W_k = sum_j (v_j . t) e^{i k . r_j}.
//! W_{-k} is conj(W_k) up to the sign of t, so only one vector of each pair
//! is sampled: the half plane m > 0, or m = 0 and n > 0. Shell
//! s = m^2 + n^2 collects the vectors of one |k|.
//!
//! Shell 1 is the [`crate::Sample`]'s `w` ((1, 0): v_y e^{i k_m x}) and
//! `wy` ((0, 1): v_x e^{i k_m y}, t = (1, 0) rather than (-1, 0); the sign
//! of t is a convention, C(tau) is quadratic in W). Every further vector of
//! the shells 2..=S is a [`WaveVector`] of a [`ModeSet`], and its W is
//! one entry of [`Modes`].
//!
//! The phases e^{i 2 pi (m x + n y) / L} are products of integer powers of
//! the shell-1 phases e^{i 2 pi x / L} and e^{i 2 pi y / L} that both
//! engines already compute: a few multiplications per disk and vector, no
//! transcendental. Each power p costs p - 1 complex products from the
//! shell-1 phase, so its error grows to about p times that phase's
//! (~5e-16, `crate::phase`): within 2e-15 for p <= 4 (tested against
//! `sin_cos` of the whole angle in `engine/tests/modes.rs`).

use crate::EngineError;
use crate::phase::BATCH;

/// Lanes of each vector's partial sums within a block (4: one AVX2
/// register of f64).
const LANES: usize = 4;

/// The shell-1 phases and velocities of a block of [`BATCH`] particles, as
/// [`ModeSet::add_block`] takes them.
#[derive(Debug, Clone)]
pub(crate) struct PhaseBlock {
    /// cos 2 pi x / L.
    pub cx: [f64; BATCH],
    /// sin 2 pi x / L.
    pub sx: [f64; BATCH],
    /// cos 2 pi y / L.
    pub cy: [f64; BATCH],
    /// sin 2 pi y / L.
    pub sy: [f64; BATCH],
    /// v_x (zeroed past the block's particles by `add_block`).
    pub vx: [f64; BATCH],
    /// v_y (zero past the block's particles).
    pub vy: [f64; BATCH],
}

impl Default for PhaseBlock {
    fn default() -> Self {
        let z = [0.0; BATCH];
        PhaseBlock { cx: z, sx: z, cy: z, sy: z, vx: z, vy: z }
    }
}

/// The largest shell a run may sample (k~^2 up to 18 times the first:
/// k lambda0 ~ 5 at the paper's sizes, far past hydrodynamics already).
pub const MAX_SHELL: u32 = 18;

/// Vectors of the shells 2..=[`MAX_SHELL`] in the half plane: the capacity
/// of [`Modes`].
pub const MAX_EXTRA_VECTORS: usize = 28;

/// The largest |m| or |n| of a vector in the shells up to [`MAX_SHELL`].
const MAX_ORDER: usize = 4;

/// One wavevector k = (2 pi / L)(m, n) of the half plane.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct WaveVector {
    /// Component along x, in units of 2 pi / L (>= 0).
    pub m: i32,
    /// Component along y, in units of 2 pi / L (> 0 when m = 0).
    pub n: i32,
}

impl WaveVector {
    /// The shell m^2 + n^2.
    pub fn shell(&self) -> u32 {
        (self.m * self.m + self.n * self.n) as u32
    }

    /// The name of its columns in run files: `w_{m}_{n}` (`w_2_-1`).
    pub fn column_stem(&self) -> String {
        format!("w_{}_{}", self.m, self.n)
    }

    /// Every vector of the shells 1..=`max_shell` in the half plane, shell
    /// by shell, within a shell by m then n descending ((1, 0) and (0, 1)
    /// first).
    pub fn up_to_shell(max_shell: u32) -> Vec<WaveVector> {
        let r = (max_shell as f64).sqrt().floor() as i32 + 1;
        let mut v: Vec<WaveVector> = (0..=r)
            .flat_map(|m| (-r..=r).map(move |n| WaveVector { m, n }))
            .filter(|k| (k.m > 0 || k.n > 0) && (1..=max_shell).contains(&k.shell()))
            .collect();
        v.sort_by_key(|k| (k.shell(), std::cmp::Reverse(k.m), std::cmp::Reverse(k.n)));
        v
    }
}

/// How many shells a run samples: every vector with m^2 + n^2 <= this.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Shells(u32);

impl Shells {
    /// Shell 1 only: the paper's mode and its twin.
    pub const ONE: Shells = Shells(1);

    /// A constant in range (a compile-time error otherwise).
    pub const fn constant(max_shell: u32) -> Self {
        assert!(max_shell >= 1 && max_shell <= MAX_SHELL, "shells out of range");
        Shells(max_shell)
    }

    /// Validated: 1..=[`MAX_SHELL`].
    pub fn new(max_shell: u32) -> Result<Self, EngineError> {
        if !(1..=MAX_SHELL).contains(&max_shell) {
            return Err(EngineError::invalid(
                "shells",
                max_shell,
                format!("must be an integer in 1..={MAX_SHELL} (every wavevector with m^2 + n^2 <= shells)"),
            ));
        }
        Ok(Shells(max_shell))
    }

    /// The largest m^2 + n^2 sampled.
    pub fn get(self) -> u32 {
        self.0
    }

    /// The shells that hold at least one vector, in order (1, 2, 4, 5, 8, ...).
    pub fn occupied(self) -> Vec<u32> {
        let mut s: Vec<u32> = WaveVector::up_to_shell(self.0).iter().map(WaveVector::shell).collect();
        s.dedup();
        s
    }
}

impl Default for Shells {
    fn default() -> Self {
        Shells::ONE
    }
}

/// W of every vector of the shells 2..=S (the order of [`ModeSet::vectors`]),
/// (re, im) in the units of the sample's `w`. Fixed capacity, so that a
/// [`crate::Sample`] stays `Copy`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Modes {
    len: u8,
    values: [(f64, f64); MAX_EXTRA_VECTORS],
}

impl Modes {
    /// Modes from values in [`ModeSet::vectors`] order; None beyond capacity.
    pub fn from_slice(values: &[(f64, f64)]) -> Option<Modes> {
        if values.len() > MAX_EXTRA_VECTORS {
            return None;
        }
        let mut m = Modes { len: values.len() as u8, ..Modes::default() };
        m.values[..values.len()].copy_from_slice(values);
        Some(m)
    }

    /// The values, one (re, im) per vector.
    pub fn as_slice(&self) -> &[(f64, f64)] {
        &self.values[..self.len as usize]
    }

    /// Number of vectors.
    pub fn len(&self) -> usize {
        self.len as usize
    }

    /// True for a run of shell 1 only.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
}

/// The vectors of shells 2..=S that an engine samples beside shell 1, with
/// the unit transverse vector of each.
#[derive(Debug, Clone, PartialEq)]
pub struct ModeSet {
    shells: Shells,
    vectors: Vec<WaveVector>,
    /// (t_x, t_y) of each vector: (-n, m) / |(m, n)|.
    transverse: Vec<(f64, f64)>,
    /// The largest |m| or |n| among the vectors (the highest power needed).
    order: usize,
}

impl ModeSet {
    /// The vectors of the shells 2..=`shells`.
    pub fn new(shells: Shells) -> ModeSet {
        let vectors: Vec<WaveVector> =
            WaveVector::up_to_shell(shells.get()).into_iter().filter(|k| k.shell() > 1).collect();
        debug_assert!(vectors.len() <= MAX_EXTRA_VECTORS);
        let transverse = vectors
            .iter()
            .map(|k| {
                let norm = (k.shell() as f64).sqrt();
                (-k.n as f64 / norm, k.m as f64 / norm)
            })
            .collect();
        let order = vectors.iter().map(|k| k.m.unsigned_abs().max(k.n.unsigned_abs()) as usize).max().unwrap_or(0);
        debug_assert!(order <= MAX_ORDER);
        ModeSet { shells, vectors, transverse, order }
    }

    /// The shells sampled.
    pub fn shells(&self) -> Shells {
        self.shells
    }

    /// The vectors beyond shell 1, in the order of [`Modes`].
    pub fn vectors(&self) -> &[WaveVector] {
        &self.vectors
    }

    /// Empty sums, one per vector.
    #[inline(always)]
    pub(crate) fn zero(&self) -> [(f64, f64); MAX_EXTRA_VECTORS] {
        [(0.0, 0.0); MAX_EXTRA_VECTORS]
    }

    /// Adds a block of [`BATCH`] particles, at shell-1 phases
    /// (cx, sx) = e^{i 2 pi x / L} and (cy, sy) = e^{i 2 pi y / L} with
    /// velocities (vx, vy), to every vector's sum: the first `len` entries
    /// hold particles; the velocities past them are zeroed here, so a short
    /// last block's stale entries add exact zeros. The powers are formed for the whole block and each
    /// vector's sum is kept in four lanes (particle k in lane k mod 4,
    /// folded at the end of the block), so the loops vectorise; every code
    /// path calls this in particle order, so the sums are the same bits on
    /// each.
    #[inline(always)]
    pub(crate) fn add_block(&self, sums: &mut [(f64, f64); MAX_EXTRA_VECTORS], block: &mut PhaseBlock, len: usize) {
        if self.vectors.is_empty() {
            return;
        }
        block.vx[len..].fill(0.0);
        block.vy[len..].fill(0.0);
        let PhaseBlock { cx, sx, cy, sy, vx, vy } = &*block;
        // Powers 0..=order of each shell-1 phase, per particle.
        let mut pxr = [[1.0; BATCH]; MAX_ORDER + 1];
        let mut pxi = [[0.0; BATCH]; MAX_ORDER + 1];
        let mut pyr = [[1.0; BATCH]; MAX_ORDER + 1];
        let mut pyi = [[0.0; BATCH]; MAX_ORDER + 1];
        for p in 1..=self.order {
            for k in 0..BATCH {
                let (xr, xi) = (pxr[p - 1][k], pxi[p - 1][k]);
                pxr[p][k] = xr * cx[k] - xi * sx[k];
                pxi[p][k] = xr * sx[k] + xi * cx[k];
                let (yr, yi) = (pyr[p - 1][k], pyi[p - 1][k]);
                pyr[p][k] = yr * cy[k] - yi * sy[k];
                pyi[p][k] = yr * sy[k] + yi * cy[k];
            }
        }
        for (j, (vector, &(tx, ty))) in self.vectors.iter().zip(&self.transverse).enumerate() {
            let (xr, xi) = (&pxr[vector.m as usize], &pxi[vector.m as usize]);
            let q = vector.n.unsigned_abs() as usize;
            let (yr, yi) = (&pyr[q], &pyi[q]);
            // e^{-i theta} = conj(e^{i theta}) for n < 0.
            let sign = if vector.n < 0 { -1.0 } else { 1.0 };
            let (mut lane_re, mut lane_im) = ([0.0; LANES], [0.0; LANES]);
            for k0 in (0..BATCH).step_by(LANES) {
                for l in 0..LANES {
                    let k = k0 + l;
                    let amplitude = tx * vx[k] + ty * vy[k];
                    let yik = sign * yi[k];
                    lane_re[l] += amplitude * (xr[k] * yr[k] - xi[k] * yik);
                    lane_im[l] += amplitude * (xr[k] * yik + xi[k] * yr[k]);
                }
            }
            sums[j].0 += (lane_re[0] + lane_re[1]) + (lane_re[2] + lane_re[3]);
            sums[j].1 += (lane_im[0] + lane_im[1]) + (lane_im[2] + lane_im[3]);
        }
    }

    /// The sums as [`Modes`], each multiplied by `scale`.
    #[inline(always)]
    pub(crate) fn finish(&self, sums: &[(f64, f64); MAX_EXTRA_VECTORS], scale: f64) -> Modes {
        let mut m = Modes { len: self.vectors.len() as u8, ..Modes::default() };
        for (value, sum) in m.values.iter_mut().zip(sums).take(self.vectors.len()) {
            *value = (sum.0 * scale, sum.1 * scale);
        }
        m
    }
}

impl Default for ModeSet {
    fn default() -> Self {
        ModeSet::new(Shells::ONE)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The half plane up to the largest shell: one of each +-k pair, the
    /// counts of the lattice-point theorem (r_2(s) / 2 vectors in shell s),
    /// and the capacity of [`Modes`] exactly filled.
    #[test]
    fn vectors_of_the_half_plane() {
        let all = WaveVector::up_to_shell(MAX_SHELL);
        assert_eq!(&all[..2], &[WaveVector { m: 1, n: 0 }, WaveVector { m: 0, n: 1 }]);
        for k in &all {
            assert!(!all.contains(&WaveVector { m: -k.m, n: -k.n }), "{k:?} and its negative");
        }
        // r_2(s) / 2 for s = 1..=18: the representations of s as a sum of
        // two squares, halved.
        let expected = [2, 2, 0, 2, 4, 0, 0, 2, 2, 4, 0, 0, 4, 0, 0, 2, 4, 2];
        for (s, want) in (1..=MAX_SHELL).zip(expected) {
            assert_eq!(all.iter().filter(|k| k.shell() == s).count(), want, "shell {s}");
        }
        assert_eq!(all.len() - 2, MAX_EXTRA_VECTORS);
        assert_eq!(Shells::new(8).unwrap().occupied(), vec![1, 2, 4, 5, 8]);
        assert_eq!(ModeSet::new(Shells::new(5).unwrap()).vectors().len(), 8);
    }

    #[test]
    fn shells_out_of_range_name_the_key() {
        for bad in [0, MAX_SHELL + 1] {
            let e = Shells::new(bad).unwrap_err().to_string();
            assert!(e.contains("shells") && e.contains(&bad.to_string()), "{e}");
        }
    }
}
