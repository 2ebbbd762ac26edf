//! Collisions inside one cell: candidate pairs, the acceptance bound and the
//! two ways of fixing how many collisions happen (module docs of
//! [`crate::dsmc`] give the reasoning).

use rand::Rng;
use rand_xoshiro::Xoshiro256PlusPlus;

use super::engine::Particle;

/// Counters one cell's collision step adds to.
#[derive(Debug, Default, Clone, Copy)]
pub(crate) struct CellTally {
    pub(crate) collisions: u64,
    pub(crate) candidates: u64,
    pub(crate) bound_raises: u64,
    pub(crate) cap_hits: u64,
    /// Sum of (s . v_ij)^2 over accepted pairs; times (1 - alpha^2) / 4 it
    /// is the kinetic energy dissipated (m = 1).
    pub(crate) normal_speed2: f64,
}

/// Uniform f64 in [0, 1) from the top 53 bits.
#[inline(always)]
pub(crate) fn unit(rng: &mut Xoshiro256PlusPlus) -> f64 {
    (rng.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// Uniform integer in [0, n) by a 64 x 64 -> 128 bit multiply (Lemire,
/// without the rejection step: the bias is below n / 2^64 < 1e-10 for any
/// cell we can hold).
#[inline(always)]
pub(crate) fn below(rng: &mut Xoshiro256PlusPlus, n: usize) -> usize {
    ((rng.next_u64() as u128 * n as u128) >> 64) as usize
}

/// "paper": adds the collisions N~_k omega_k dt / 2 of this step to a
/// cell's `remainder` and returns how many to perform now (its whole
/// part); `rate_factor` = sigma sqrt(4 pi) dt / (2 f l_c^2) in internal
/// units, so the step's share is rate_factor N~_k^2 sqrt(T_k). Cells of
/// fewer than two particles owe nothing. Reads only the cell's own
/// particles, so the engine runs it for every cell before any collision
/// (a simple loop whose summation chains of successive cells overlap)
/// with the same result as just before each cell's collisions.
#[inline]
pub(crate) fn paper_target(particles: &[Particle], rate_factor: f64, remainder: &mut f64) -> u64 {
    let n = particles.len();
    if n < 2 {
        return 0;
    }
    let (mut sx, mut sy, mut s2) = (0.0, 0.0, 0.0);
    for p in particles {
        sx += p.vx;
        sy += p.vy;
        s2 += p.vx * p.vx + p.vy * p.vy;
    }
    let nf = n as f64;
    // T_k = <|v - v_mean|^2> / 2 over the cell (docs/physics.md: "the
    // velocity variance in the cell", the plain 1 / N~_k mean).
    let t_k = ((s2 - (sx * sx + sy * sy) / nf) / (2.0 * nf)).max(0.0);
    *remainder += rate_factor * nf * nf * t_k.sqrt();
    *remainder as u64
}

/// The particles of one cell and the per-cell state that persists between
/// steps.
pub(crate) struct Cell<'a> {
    pub(crate) particles: &'a mut [Particle],
    /// Acceptance bound on |v_ij| (internal units), raised when exceeded.
    pub(crate) g_max: &'a mut f64,
    /// Fractional collisions (paper) or candidates (ntc) carried over.
    pub(crate) remainder: &'a mut f64,
}

impl Cell<'_> {
    /// Draws a candidate pair (i != j, uniform among the cell's pairs) and
    /// accepts it with probability |v_ij| / g_max, raising the bound when
    /// |v_ij| exceeds it (then the pair is accepted). On acceptance draws
    /// the impact parameter and applies rule (2.1). Returns true if the pair
    /// collided.
    #[inline(always)]
    fn try_pair(&mut self, rng: &mut Xoshiro256PlusPlus, restitution_factor: f64, tally: &mut CellTally) -> bool {
        let n = self.particles.len();
        let i = below(rng, n);
        let j = (i + 1 + below(rng, n - 1)) % n;
        tally.candidates += 1;
        let (a, b) = (self.particles[i], self.particles[j]);
        let gx = a.vx - b.vx;
        let gy = a.vy - b.vy;
        let g2 = gx * gx + gy * gy;
        let g_max = *self.g_max;
        if g2 > g_max * g_max {
            *self.g_max = g2.sqrt();
            tally.bound_raises += 1;
        } else {
            let u = unit(rng) * g_max;
            if g2 <= u * u {
                return false;
            }
        }
        // Impact parameter b uniform in [-1, 1): s = -(g_hat cos + g_perp_hat b)
        // with cos = sqrt(1 - b^2), so s . v_ij = -|v_ij| cos < 0 and
        // (s . v_ij) s = cos (v_ij cos + v_ij_perp b), v_ij_perp = (-gy, gx).
        let b = 2.0 * unit(rng) - 1.0;
        let cos = (1.0 - b * b).sqrt();
        let dvx = restitution_factor * cos * (gx * cos - gy * b);
        let dvy = restitution_factor * cos * (gy * cos + gx * b);
        self.particles[i].vx -= dvx;
        self.particles[i].vy -= dvy;
        self.particles[j].vx += dvx;
        self.particles[j].vy += dvy;
        tally.collisions += 1;
        tally.normal_speed2 += g2 * cos * cos;
        true
    }

    /// "paper": performs the `target` collisions that [`paper_target`]
    /// fixed from the cell's density and temperature estimate at the start
    /// of its collision step (the remainder already holds them).
    pub(crate) fn collide_paper(
        &mut self,
        rng: &mut Xoshiro256PlusPlus,
        target: u64,
        restitution_factor: f64,
        tally: &mut CellTally,
    ) {
        if target == 0 {
            return;
        }
        // Expected candidates per collision are g_max / <|v_ij|>, a few; the
        // cap only stops a pathological cell (all pairs nearly at rest
        // relative to a large bound) from stalling the step. Collisions not
        // done stay in the remainder, so none are lost.
        let cap = 10_000 + 100 * target;
        let mut done = 0;
        let mut tries = 0;
        while done < target {
            if tries == cap {
                tally.cap_hits += 1;
                break;
            }
            tries += 1;
            if self.try_pair(rng, restitution_factor, tally) {
                done += 1;
            }
        }
        *self.remainder -= done as f64;
    }

    /// "ntc": Bird's no-time-counter scheme. Candidates
    /// N~_k (N~_k - 1) sigma g_max dt / (f l_c^2) (the fractional part
    /// carried), each accepted with probability |v_ij| / g_max;
    /// `pair_factor` = sigma dt / (f l_c^2) in internal units.
    pub(crate) fn collide_ntc(
        &mut self,
        rng: &mut Xoshiro256PlusPlus,
        pair_factor: f64,
        restitution_factor: f64,
        tally: &mut CellTally,
    ) {
        let n = self.particles.len();
        if n < 2 {
            return;
        }
        let nf = n as f64;
        // Candidates owed, in units of the current bound. A raise mid-step
        // rescales what is still owed by g_new / g_old, so the expected
        // number of collisions of the step does not drop with the
        // acceptance probability.
        let mut owed = *self.remainder + pair_factor * nf * (nf - 1.0) * *self.g_max;
        while owed >= 1.0 {
            owed -= 1.0;
            let before = *self.g_max;
            self.try_pair(rng, restitution_factor, tally);
            if *self.g_max > before {
                owed *= *self.g_max / before;
            }
        }
        *self.remainder = owed;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn energy(p: &[Particle]) -> f64 {
        p.iter().map(|p| 0.5 * (p.vx * p.vx + p.vy * p.vy)).sum()
    }

    /// Each accepted pair conserves momentum to rounding and loses exactly
    /// (1 - alpha^2) / 4 (s . v_ij)^2 = (1 - alpha^2) / 4 |v_ij|^2 cos^2;
    /// over many collisions the mean of cos^2 must be E[1 - b^2] = 2/3, the
    /// value for the kernel (-s . v_ij)_+ of docs/physics.md (the density of
    /// the angle is cos / 2, so E[cos^2] = (1/2) int cos^3 = 2/3).
    #[test]
    fn collision_rule_conserves_momentum_and_dissipates_the_right_energy() {
        let alpha: f64 = 0.8;
        let h = 0.5 * (1.0 + alpha);
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(3);
        let mut ratio_sum = 0.0;
        let trials = 200_000;
        let mut collided = 0;
        for t in 0..trials {
            let mut pair = [
                Particle { x: 0.0, y: 0.0, vx: 1.0 + 0.001 * (t % 7) as f64, vy: 0.3 },
                Particle { x: 5.0, y: 1.0, vx: -0.5, vy: 0.2 },
            ];
            let (mut g_max, mut rem) = (10.0, 0.0);
            let g2 = (pair[0].vx - pair[1].vx).powi(2) + (pair[0].vy - pair[1].vy).powi(2);
            let e0 = energy(&pair);
            let (px, py) = (pair[0].vx + pair[1].vx, pair[0].vy + pair[1].vy);
            let mut cell = Cell { particles: &mut pair, g_max: &mut g_max, remainder: &mut rem };
            let mut tally = CellTally::default();
            if cell.try_pair(&mut rng, h, &mut tally) {
                collided += 1;
                let (qx, qy) = (pair[0].vx + pair[1].vx, pair[0].vy + pair[1].vy);
                assert!((qx - px).abs() < 1e-15 && (qy - py).abs() < 1e-15);
                let loss = e0 - energy(&pair);
                // loss = (1 - alpha^2)/4 g^2 cos^2 -> cos^2 = loss / ((1-alpha^2)/4 g^2)
                ratio_sum += loss / ((1.0 - alpha * alpha) / 4.0 * g2);
            }
        }
        // Acceptance g / g_max with g = 1.54, g_max = 10: about 15% of trials.
        assert!(collided > trials / 10);
        let mean_cos2 = ratio_sum / collided as f64;
        // Var(cos^2) = E[(1-b^2)^2] - 4/9 = 8/15 - 4/9 = 0.0889; with ~3e4
        // collisions the standard error is 0.0017; 5 sigma = 0.009.
        assert!((mean_cos2 - 2.0 / 3.0).abs() < 0.009, "E[cos^2] = {mean_cos2}");
    }

    /// The two-stage draw (accept on |v_ij| / g_max, then b uniform) has the
    /// same law of accepted (pair, s) as docs/physics.md's uniform angle accepted
    /// with (-s . v_ij)_+ / g_max: compare the accepted fraction of
    /// (-s . v_ij)_+ moments by brute force on the literal scheme.
    #[test]
    fn impact_parameter_draw_matches_uniform_angle_acceptance() {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(9);
        let n = 400_000;
        // Literal: theta uniform, accept with max(0, cos theta) (g = g_max = 1):
        // accepted cos theta has mean E[cos^2]/E[cos_+] over the half circle.
        let (mut acc, mut sum_c, mut sum_c2) = (0usize, 0.0, 0.0);
        for _ in 0..n {
            let c = (std::f64::consts::TAU * unit(&mut rng)).cos();
            if unit(&mut rng) < c {
                acc += 1;
                sum_c += c;
                sum_c2 += c * c;
            }
        }
        let (lit_c, lit_c2) = (sum_c / acc as f64, sum_c2 / acc as f64);
        let (mut sum_c, mut sum_c2) = (0.0, 0.0);
        for _ in 0..n {
            let b = 2.0 * unit(&mut rng) - 1.0;
            let c = (1.0 - b * b).sqrt();
            sum_c += c;
            sum_c2 += c * c;
        }
        let (two_c, two_c2) = (sum_c / n as f64, sum_c2 / n as f64);
        // Exact values pi/4 and 2/3; acceptance of the literal scheme is
        // 1/pi, so it has ~1.3e5 samples: standard errors ~6e-4 (cos) and
        // ~8e-4 (cos^2); 5 sigma bounds.
        assert!((lit_c - std::f64::consts::FRAC_PI_4).abs() < 3e-3, "{lit_c}");
        assert!((two_c - std::f64::consts::FRAC_PI_4).abs() < 3e-3, "{two_c}");
        assert!((lit_c2 - 2.0 / 3.0).abs() < 4e-3, "{lit_c2}");
        assert!((two_c2 - 2.0 / 3.0).abs() < 4e-3, "{two_c2}");
        assert!((acc as f64 / n as f64 - std::f64::consts::FRAC_1_PI).abs() < 4e-3);
    }
}
