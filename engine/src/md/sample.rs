//! The sample of the MD state: the transverse-velocity Fourier modes, the
//! temperature and the momentum, one disk at a time or in blocks with AVX2.

use super::MdEngine;
use crate::driver::StateSample;
use crate::modes::PhaseBlock;
use crate::phase::BATCH;
use crate::units::V_TH;

impl MdEngine {
    /// [`crate::Engine::sample`] one disk at a time.
    pub(super) fn sample_scalar(&self) -> StateSample {
        // e^{i k_m x} by the table-and-polynomial phases shared with DSMC
        // (within ~5e-16 of sin_cos per term, no data-dependent branch), much
        // cheaper than the library sin_cos (docs/benchmarks-log.md, "Notes moved
        // from the engine's code comments").
        let g = (1.0 + self.omega * self.s_now) / V_TH;
        let (mut wr, mut wi, mut wyr, mut wyi) = (0.0, 0.0, 0.0, 0.0);
        let (mut px, mut py, mut v2) = (0.0, 0.0, 0.0);
        let mut sums = self.modes.zero();
        let (mut b, mut in_block) = (PhaseBlock::default(), 0);
        for d in &self.flights {
            let (x, y) = d.at(self.s_now);
            let (cx, sx) = self.phase.cis(x);
            let (cy, sy) = self.phase.cis(y);
            let (vx, vy) = (d.ux * g, d.uy * g);
            wr += vy * cx;
            wi += vy * sx;
            wyr += vx * cy;
            wyi += vx * sy;
            px += vx;
            py += vy;
            v2 += vx * vx + vy * vy;
            (b.cx[in_block], b.sx[in_block], b.cy[in_block], b.sy[in_block]) = (cx, sx, cy, sy);
            (b.vx[in_block], b.vy[in_block]) = (vx, vy);
            in_block += 1;
            if in_block == BATCH {
                self.modes.add_block(&mut sums, &mut b, BATCH);
                in_block = 0;
            }
        }
        if in_block > 0 {
            self.modes.add_block(&mut sums, &mut b, in_block);
        }
        let n = self.disks.len() as f64;
        // T = m <|v - v_mean|^2> / 2 in 2D; v is in v_th = sqrt(2 T0), so
        // T / T0 = <|v - v_mean|^2>_{v_th units}.
        let temperature = v2 / n - (px * px + py * py) / (n * n);
        StateSample {
            w: (wr, wi),
            wy: (wyr, wyi),
            temperature,
            momentum: (px * px + py * py).sqrt() / n,
            modes: self.modes.finish(&sums, 1.0),
        }
    }

    /// [`crate::Engine::sample`] with the phases of [`BATCH`] disks at a time,
    /// compiled for AVX2: the same values and sums in the same order as
    /// [`MdEngine::sample_scalar`], bit for bit.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    pub(super) fn sample_avx2(&self) -> StateSample {
        let g = (1.0 + self.omega * self.s_now) / V_TH;
        let (mut wr, mut wi, mut wyr, mut wyi) = (0.0, 0.0, 0.0, 0.0);
        let (mut px, mut py, mut v2) = (0.0, 0.0, 0.0);
        let mut sums = self.modes.zero();
        let (mut xs, mut ys) = ([0.0; BATCH], [0.0; BATCH]);
        let mut b = PhaseBlock::default();
        for block in self.flights.chunks(BATCH) {
            for (k, d) in block.iter().enumerate() {
                (xs[k], ys[k]) = d.at(self.s_now);
            }
            self.phase.cis_batch(&xs, &mut b.cx, &mut b.sx);
            self.phase.cis_batch(&ys, &mut b.cy, &mut b.sy);
            for (k, d) in block.iter().enumerate() {
                let (vx, vy) = (d.ux * g, d.uy * g);
                wr += vy * b.cx[k];
                wi += vy * b.sx[k];
                wyr += vx * b.cy[k];
                wyi += vx * b.sy[k];
                px += vx;
                py += vy;
                v2 += vx * vx + vy * vy;
                (b.vx[k], b.vy[k]) = (vx, vy);
            }
            self.modes.add_block(&mut sums, &mut b, block.len());
        }
        let n = self.disks.len() as f64;
        let temperature = v2 / n - (px * px + py * py) / (n * n);
        StateSample {
            w: (wr, wi),
            wy: (wyr, wyi),
            temperature,
            momentum: (px * px + py * py).sqrt() / n,
            modes: self.modes.finish(&sums, 1.0),
        }
    }
}

#[cfg(all(test, target_arch = "x86_64"))]
mod tests {
    use crate::md::{MdConfig, MdEngine};
    use crate::{Engine, MAX_SHELL, Shells};

    /// The scalar path (baseline CPUs) gives the AVX2 path's bits, modes of
    /// every shell included, on a disk count that leaves a short last block.
    #[test]
    fn scalar_and_avx2_samples_are_the_same_bits() {
        if !std::arch::is_x86_feature_detected!("avx2") {
            return;
        }
        let mut cfg = MdConfig::new(333, 0.01, 0.8, 0.224_67, 9).unwrap();
        cfg.shells = Shells::new(MAX_SHELL).unwrap();
        let mut e = MdEngine::new(&cfg).unwrap();
        for tau in [0.0, 1.3, 4.0] {
            e.advance_to(tau).unwrap();
            // SAFETY: the CPU has AVX2 (checked above).
            #[allow(unsafe_code)]
            let fast = unsafe { e.sample_avx2() };
            let slow = e.sample_scalar();
            assert_eq!(format!("{fast:?}"), format!("{slow:?}"));
            assert_eq!(fast, slow);
        }
    }
}
