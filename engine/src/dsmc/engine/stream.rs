//! The streaming pass: every particle's exact flight over a step, its wrap
//! into the box, its new cell and the counts of the sort, and the sums that
//! give the drift and T_g.
//!
//! Two implementations that produce the same bits: a portable one, and one
//! for CPUs with AVX2 chosen at run time (the release build targets baseline
//! x86-64, so the binary stays portable). The AVX2 one streams four particles
//! per iteration in registers of two particles' positions or velocities,
//! made from the 32-byte records by lane shuffles, with the same operations
//! in the same order per particle (no fused multiply-add) and the sums in
//! particle order, so it is a faster way to compute the same numbers;
//! `tests::avx2_matches_portable` checks that bit for bit.

use super::Particle;

/// The streaming of one particle over a step, with everything it needs in
/// registers: drift removal, move, wrap, velocity growth, new cell.
#[derive(Debug, Clone, Copy)]
pub(super) struct Mover {
    pub(super) drift: (f64, f64),
    pub(super) displacement: f64,
    pub(super) growth: f64,
    pub(super) side: f64,
    pub(super) inv_cell: f64,
    /// M - 1 and M.
    pub(super) last: usize,
    pub(super) m: usize,
}

/// Sums over the streamed particles, in particle order: u_x, u_y, |u|^2.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub(super) struct FlowSums {
    pub(super) sx: f64,
    pub(super) sy: f64,
    pub(super) s2: f64,
}

impl FlowSums {
    #[inline(always)]
    fn add(&mut self, q: &Particle) {
        self.sx += q.vx;
        self.sy += q.vy;
        self.s2 += q.vx * q.vx + q.vy * q.vy;
    }
}

/// Where the streaming pass records cells: `cell_of[i]` gets particle i's
/// cell, and `cursor[cell * LANES + i % LANES]` counts it.
pub(super) struct CellCounts<'a> {
    pub(super) cell_of: &'a mut [u32],
    pub(super) cursor: &'a mut [u32],
}

/// Counters per cell of the sort (particle i counts in lane i mod LANES).
pub(super) const LANES: usize = 4;

impl Mover {
    /// The particle after the flight, and its cell.
    #[inline(always)]
    pub(super) fn advance(&self, p: &Particle) -> (Particle, u32) {
        let (mx, my) = self.drift;
        let (d, g, side) = (self.displacement, self.growth, self.side);
        let vx = p.vx - mx;
        let vy = p.vy - my;
        let x = wrap(p.x + vx * d, side);
        let y = wrap(p.y + vy * d, side);
        let cx = floor_index(x * self.inv_cell).min(self.last);
        let cy = floor_index(y * self.inv_cell).min(self.last);
        (Particle { x, y, vx: vx * g, vy: vy * g }, (cy * self.m + cx) as u32)
    }

    /// Streams `p` in place and returns the sums; with `cells`, records and
    /// counts every particle's new cell.
    pub(super) fn stream(&self, p: &mut [Particle], cells: Option<CellCounts<'_>>) -> FlowSums {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2 (checked on the line above), the only
            // requirement of `stream_avx2` beyond its safe signature.
            #[allow(unsafe_code)]
            return unsafe { avx2::stream_avx2(self, p, cells) };
        }
        self.stream_portable(p, cells, 0, FlowSums::default())
    }

    /// The portable pass over `p`, continuing `sums`; particle indices
    /// start at `first` (for the lanes of the counts).
    pub(super) fn stream_portable(
        &self,
        p: &mut [Particle],
        cells: Option<CellCounts<'_>>,
        first: usize,
        mut sums: FlowSums,
    ) -> FlowSums {
        match cells {
            None => {
                for p in p.iter_mut() {
                    let q = self.advance(p).0;
                    *p = q;
                    sums.add(&q);
                }
            }
            Some(CellCounts { cell_of, cursor }) => {
                for (i, (p, cell)) in p.iter_mut().zip(cell_of.iter_mut()).enumerate() {
                    let (q, c) = self.advance(p);
                    *p = q;
                    sums.add(&q);
                    *cell = c;
                    cursor[c as usize * LANES + (first + i) % LANES] += 1;
                }
            }
        }
        sums
    }
}

/// floor(t) for 0 <= t < 2^51 without a float-to-int conversion (Rust's
/// saturating `as usize` costs about ten instructions on x86-64): adding
/// 1.5 * 2^52 rounds t to the nearest integer, which sits in the low
/// mantissa bits, and one comparison turns rounding into floor.
#[inline(always)]
pub(super) fn floor_index(t: f64) -> usize {
    const MAGIC: f64 = 6_755_399_441_055_744.0; // 1.5 * 2^52
    let shifted = t + MAGIC;
    let rounded = shifted - MAGIC;
    let index = (shifted.to_bits() & ((1u64 << 51) - 1)) as usize;
    index - usize::from(rounded > t)
}

/// Periodic wrap into [0, side) for a coordinate at most a few boxes out.
#[inline(always)]
fn wrap(x: f64, side: f64) -> f64 {
    if x >= side {
        let w = x - side;
        if w < side { w } else { wrap_far(x, side) }
    } else if x < 0.0 {
        let w = x + side;
        // x + side can round to side for x = -tiny.
        if (0.0..side).contains(&w) { w } else { wrap_far(x, side) }
    } else {
        x
    }
}

#[cold]
fn wrap_far(x: f64, side: f64) -> f64 {
    let w = x.rem_euclid(side);
    if w < side { w } else { 0.0 }
}

#[cfg(target_arch = "x86_64")]
#[allow(unsafe_code)]
mod avx2 {
    use std::arch::x86_64::*;

    use super::{CellCounts, FlowSums, LANES, Mover, Particle, wrap};

    /// Loads one 32-byte record (x, y, vx, vy) into a register.
    #[inline]
    #[target_feature(enable = "avx2")]
    fn load(p: &Particle) -> __m256d {
        // SAFETY: `Particle` is `repr(C, align(32))` with four f64 fields,
        // so the reference points to 32 readable, aligned bytes.
        unsafe { _mm256_load_pd(std::ptr::from_ref(p).cast::<f64>()) }
    }

    /// Stores a register (x, y, vx, vy) into one record.
    #[inline]
    #[target_feature(enable = "avx2")]
    fn store(p: &mut Particle, v: __m256d) {
        // SAFETY: as in `load`, 32 writable, aligned bytes.
        unsafe { _mm256_store_pd(std::ptr::from_mut(p).cast::<f64>(), v) }
    }

    /// The lanes of a register, in order.
    #[inline]
    #[target_feature(enable = "avx2")]
    fn lanes(v: __m256d) -> [f64; 4] {
        let mut out = [0.0; 4];
        // SAFETY: `out` is 32 writable bytes; the store is unaligned.
        unsafe { _mm256_storeu_pd(out.as_mut_ptr(), v) };
        out
    }

    /// The wrapped positions of two particles (x0, y0, x1, y1), exactly as
    /// [`wrap`] gives them: in the box by one test of the four lanes,
    /// anything else (about 1 pair in 50 at dt = 0.02 t*) by `wrap` itself,
    /// out of line.
    #[inline]
    #[target_feature(enable = "avx2")]
    fn wrap2(raw: __m256d, side: __m256d, side_f: f64) -> __m256d {
        let zero = _mm256_setzero_pd();
        let inside = _mm256_and_pd(_mm256_cmp_pd::<_CMP_GE_OQ>(raw, zero), _mm256_cmp_pd::<_CMP_LT_OQ>(raw, side));
        // Most steps move no coordinate of a pair out of the box.
        if _mm256_movemask_pd(inside) == 0b1111 { raw } else { wrap_lanes(raw, side_f) }
    }

    #[cold]
    #[inline(never)]
    #[target_feature(enable = "avx2")]
    fn wrap_lanes(raw: __m256d, side: f64) -> __m256d {
        let r = lanes(raw);
        _mm256_setr_pd(wrap(r[0], side), wrap(r[1], side), wrap(r[2], side), wrap(r[3], side))
    }

    /// The AVX2 pass: the same results as `Mover::stream_portable`, bit
    /// for bit.
    #[target_feature(enable = "avx2")]
    pub(super) fn stream_avx2(mover: &Mover, p: &mut [Particle], cells: Option<CellCounts<'_>>) -> FlowSums {
        const { assert!(LANES == 4) };
        let n_groups = p.len() / 4;
        let (head, tail) = p.split_at_mut(n_groups * 4);
        let drift = _mm256_setr_pd(mover.drift.0, mover.drift.1, mover.drift.0, mover.drift.1);
        let d = _mm256_set1_pd(mover.displacement);
        let g = _mm256_set1_pd(mover.growth);
        let side = _mm256_set1_pd(mover.side);
        let inv_cell = _mm256_set1_pd(mover.inv_cell);
        let last = _mm256_set1_pd(mover.last as f64);
        let row = _mm256_setr_pd(1.0, mover.m as f64, 1.0, mover.m as f64);
        // [sx, sy] as one pair of lanes (the same additions, in the same
        // order, as the two scalar sums) and s2.
        let mut sxy = _mm_setzero_pd();
        let mut s2 = 0.0;
        let mut cells = cells;
        for (k, group) in head.chunks_exact_mut(4).enumerate() {
            // (x0, y0, x1, y1), (vx0, vy0, vx1, vy1) and the same for 2, 3
            // (a pair at a time: the rare out-of-line wrap then has fewer
            // registers to save).
            let (p0, p1) = (load(&group[0]), load(&group[1]));
            let pos_a = _mm256_permute2f128_pd::<0x20>(p0, p1);
            let vel_a = _mm256_sub_pd(_mm256_permute2f128_pd::<0x31>(p0, p1), drift);
            let pos_a = wrap2(_mm256_add_pd(pos_a, _mm256_mul_pd(vel_a, d)), side, mover.side);
            let (p2, p3) = (load(&group[2]), load(&group[3]));
            let pos_b = _mm256_permute2f128_pd::<0x20>(p2, p3);
            let vel_b = _mm256_sub_pd(_mm256_permute2f128_pd::<0x31>(p2, p3), drift);
            let pos_b = wrap2(_mm256_add_pd(pos_b, _mm256_mul_pd(vel_b, d)), side, mover.side);
            let vel_a = _mm256_mul_pd(vel_a, g);
            let vel_b = _mm256_mul_pd(vel_b, g);
            store(&mut group[0], _mm256_permute2f128_pd::<0x20>(pos_a, vel_a));
            store(&mut group[1], _mm256_permute2f128_pd::<0x31>(pos_a, vel_a));
            store(&mut group[2], _mm256_permute2f128_pd::<0x20>(pos_b, vel_b));
            store(&mut group[3], _mm256_permute2f128_pd::<0x31>(pos_b, vel_b));
            // Sums in particle order: [sx, sy] += [vx_i, vy_i] for i = 0..3,
            // s2 += vx_i^2 + vy_i^2 (the horizontal add sums each pair in
            // the scalar order); the lanes come out as (q0, q2, q1, q3).
            sxy = _mm_add_pd(sxy, _mm256_castpd256_pd128(vel_a));
            sxy = _mm_add_pd(sxy, _mm256_extractf128_pd::<1>(vel_a));
            sxy = _mm_add_pd(sxy, _mm256_castpd256_pd128(vel_b));
            sxy = _mm_add_pd(sxy, _mm256_extractf128_pd::<1>(vel_b));
            let q = lanes(_mm256_hadd_pd(_mm256_mul_pd(vel_a, vel_a), _mm256_mul_pd(vel_b, vel_b)));
            s2 += q[0];
            s2 += q[2];
            s2 += q[1];
            s2 += q[3];
            if let Some(CellCounts { cell_of, cursor }) = cells.as_mut() {
                // floor(t), then min with M - 1: the same integers as
                // `floor_index(t).min(last)` for t >= 0; then cy M + cx,
                // exact in f64, lanes (c0, c2, c1, c3) put in order.
                let fa = _mm256_min_pd(_mm256_floor_pd(_mm256_mul_pd(pos_a, inv_cell)), last);
                let fb = _mm256_min_pd(_mm256_floor_pd(_mm256_mul_pd(pos_b, inv_cell)), last);
                let c = _mm256_cvttpd_epi32(_mm256_hadd_pd(_mm256_mul_pd(fa, row), _mm256_mul_pd(fb, row)));
                let c = _mm_shuffle_epi32::<0b11_01_10_00>(c);
                // One 16-byte store of the four cells, read back as
                // integers (forwarded from the store) for the counts:
                // cheaper than extracting each lane twice.
                let out: &mut [u32; 4] = (&mut cell_of[4 * k..4 * k + 4]).try_into().expect("four cells");
                // SAFETY: `out` is 16 writable bytes; the store is unaligned.
                unsafe { _mm_storeu_si128(out.as_mut_ptr().cast::<__m128i>(), c) };
                for (lane, &cell) in out.iter().enumerate() {
                    cursor[cell as usize * LANES + lane] += 1;
                }
            }
        }
        let mut pair = [0.0; 2];
        // SAFETY: `pair` is 16 writable bytes; the store is unaligned.
        unsafe { _mm_storeu_pd(pair.as_mut_ptr(), sxy) };
        // The tail continues the same sums, in order.
        let sums = FlowSums { sx: pair[0], sy: pair[1], s2 };
        let first = n_groups * 4;
        let cells = cells.map(|c| CellCounts { cell_of: &mut c.cell_of[first..], cursor: c.cursor });
        mover.stream_portable(tail, cells, first, sums)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Particles spread over the box and a few boxes out, with the edge
    /// cases of the wrap (exact sides, -tiny, a NaN-free far particle).
    fn particles(n: usize, side: f64) -> Vec<Particle> {
        let mut state = 0x9E37_79B9_7F4A_7C15u64;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        let mut p: Vec<Particle> = (0..n)
            .map(|_| Particle { x: next() * side, y: next() * side, vx: 4.0 * next() - 2.0, vy: 4.0 * next() - 2.0 })
            .collect();
        let edge = [side, 0.0, -1e-300, side - 1e-13, 3.5 * side, -2.2 * side, side * (1.0 - f64::EPSILON)];
        for (k, &x) in edge.iter().enumerate() {
            p[3 * k + 1].x = x;
            p[5 * k + 2].y = x;
            p[7 * k].vx = 0.0;
        }
        p
    }

    #[test]
    fn avx2_matches_portable() {
        let side = 316.227_766_016_837_94;
        for (n, m, displacement) in [(1003, 20, 0.7), (64, 1, 3.0), (4099, 7, 150.0), (3, 20, 0.1)] {
            let mover = Mover {
                drift: (0.013, -0.021),
                displacement,
                growth: 1.0045,
                side,
                inv_cell: m as f64 / side,
                last: m - 1,
                m,
            };
            let start = particles(n.max(64), side);
            let n = start.len();
            let (mut a, mut b) = (start.clone(), start.clone());
            let (mut cell_a, mut cell_b) = (vec![0; n], vec![0; n]);
            let (mut cur_a, mut cur_b) = (vec![0; m * m * LANES], vec![0; m * m * LANES]);
            let sums_a = mover.stream_portable(
                &mut a,
                Some(CellCounts { cell_of: &mut cell_a, cursor: &mut cur_a }),
                0,
                FlowSums::default(),
            );
            let sums_b = mover.stream(&mut b, Some(CellCounts { cell_of: &mut cell_b, cursor: &mut cur_b }));
            let bits =
                |p: &[Particle]| p.iter().flat_map(|q| [q.x, q.y, q.vx, q.vy].map(f64::to_bits)).collect::<Vec<_>>();
            assert_eq!(bits(&a), bits(&b), "particles, n = {n}, m = {m}");
            assert_eq!(cell_a, cell_b, "cells, n = {n}, m = {m}");
            assert_eq!(cur_a, cur_b, "counts, n = {n}, m = {m}");
            assert_eq!(
                [sums_a.sx, sums_a.sy, sums_a.s2].map(f64::to_bits),
                [sums_b.sx, sums_b.sy, sums_b.s2].map(f64::to_bits)
            );
            let (mut c, mut d) = (start.clone(), start);
            let sums_c = mover.stream_portable(&mut c, None, 0, FlowSums::default());
            let sums_d = mover.stream(&mut d, None);
            assert_eq!(bits(&c), bits(&d));
            assert_eq!(sums_c, sums_d);
        }
    }
}
