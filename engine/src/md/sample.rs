//! The sample of the MD state: the transverse-velocity Fourier modes, the
//! temperature and the momentum, one disk at a time or in blocks with AVX2.

use super::MdEngine;
use crate::driver::StateSample;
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
            self.modes.add(&mut sums, [cx, sx, cy, sy], vx, vy);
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
        let (mut cxs, mut sxs, mut cys, mut sys) = ([0.0; BATCH], [0.0; BATCH], [0.0; BATCH], [0.0; BATCH]);
        for block in self.flights.chunks(BATCH) {
            for (k, d) in block.iter().enumerate() {
                (xs[k], ys[k]) = d.at(self.s_now);
            }
            self.phase.cis_batch(&xs, &mut cxs, &mut sxs);
            self.phase.cis_batch(&ys, &mut cys, &mut sys);
            for (k, d) in block.iter().enumerate() {
                let (vx, vy) = (d.ux * g, d.uy * g);
                wr += vy * cxs[k];
                wi += vy * sxs[k];
                wyr += vx * cys[k];
                wyi += vx * sys[k];
                px += vx;
                py += vy;
                v2 += vx * vx + vy * vy;
                self.modes.add(&mut sums, [cxs[k], sxs[k], cys[k], sys[k]], vx, vy);
            }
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
