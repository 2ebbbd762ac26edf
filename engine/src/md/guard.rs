//! The collapse and clustering guard, and the diagnostics it reports (cell
//! occupancy, clustering, a brute-force overlap count for tests).

use super::MdEngine;
use super::pairs::OVERLAP_TOLERANCE;
use crate::EngineError;
use crate::driver::Engine;

/// Collapse guard: an `advance_to` fails once the gas has done more than this
/// many times the collisions (and events) that the Enskog rate at the
/// current temperature predicts for the interval, plus
/// [`COLLAPSE_SLACK_PER_DISK`] per disk.
///
/// Why 100: the Enskog rate per disk is chi(n) n sigma sqrt(4 pi T / m).
/// A cluster raises it locally by its density (at most ~115 times
/// n sigma^2 = 0.01, hexagonal packing) times its chi, but clustered
/// regions are also colder (they dissipate more), and only part of the gas
/// is in them; a whole-gas rate 100 times the dilute one at the global
/// temperature is beyond any cluster at finite temperature. Inelastic
/// collapse (infinitely many collisions in finite time, McNamara and Young)
/// passes any finite bound, so it is caught after a bounded amount of work
/// instead of hanging the event loop.
pub const COLLAPSE_RATE_FACTOR: f64 = 100.0;

/// Collisions (and events) per disk always allowed in one `advance_to`, so
/// short intervals with few expected collisions cannot trip the guard.
pub const COLLAPSE_SLACK_PER_DISK: f64 = 100.0;

/// Start of the message of the collapse error (see
/// [`crate::EngineError::is_collapse`]).
pub const COLLAPSE_PREFIX: &str = "inelastic collapse or clustering";

/// Range of T_g / T0 outside which a run with omega0 > 0 stops at a rebase
/// (the second half of the collapse guard). In the stationary
/// representation the anti-drag restores what the collisions take, so the
/// steady T_g stays near T0 (0.8 to 1.05 in every stable case measured,
/// STABILITY.md). Once clusters form, the disks outside them collide
/// rarely while the anti-drag heats every disk as e^{2 omega0 tau}: T_g
/// runs away (measured: 10^3 T0 within 20 t* at alpha = 0.3, N = 4000,
/// above the critical size), and the samples no longer describe a
/// homogeneous state. A factor 10 either way is far outside any
/// fluctuation of a homogeneous gas of a few hundred disks or more.
pub const HOMOGENEOUS_TEMPERATURE_RANGE: (f64, f64) = (0.1, 10.0);

/// Events between two checks of the collapse guard.
pub(super) const GUARD_CHECK_EVENTS: u64 = 4096;

/// Limits of one `advance_to` (see [`MdEngine::collapse_guard`]).
#[derive(Debug, Clone, Copy)]
pub(super) struct CollapseGuard {
    /// Internal-clock span of the advance.
    pub(super) ds: f64,
    /// The same span in t*.
    pub(super) dtau: f64,
    /// Expected collisions per disk per unit of s (Enskog).
    pub(super) per_disk: f64,
    /// Largest number of collisions and of events allowed.
    pub(super) collisions: f64,
    pub(super) events: f64,
}

/// Enskog pair correlation at contact for hard disks (Henderson):
/// chi = (1 - 7 phi / 16) / (1 - phi)^2 with phi = pi n sigma^2 / 4.
pub(super) fn enskog_chi(density: f64) -> f64 {
    let phi = std::f64::consts::PI * density / 4.0;
    (1.0 - 7.0 * phi / 16.0) / ((1.0 - phi) * (1.0 - phi))
}

impl MdEngine {
    /// Limits on the collisions and events of one `advance_to` over `ds` of
    /// the internal clock, from the Enskog rate at the temperature of the
    /// last rebase (see [`COLLAPSE_RATE_FACTOR`]).
    pub(super) fn collapse_guard(&self, ds: f64) -> CollapseGuard {
        let n = self.disks.len() as f64;
        let density = self.cfg.density.get();
        // Temperature of u at the last rebase: T = <|u|^2> / 2 (m = 1, the
        // mean is removed); the Enskog frequency per disk is
        // chi n sigma sqrt(4 pi T / m) (docs/physics.md section 4, times chi).
        let t_u = (self.rate_u2 / (2.0 * n)).max(0.0);
        let per_disk = enskog_chi(density) * density * (4.0 * std::f64::consts::PI * t_u).sqrt();
        let expected_collisions = 0.5 * n * per_disk * ds.max(0.0);
        let expected_crossings = self.rate_abs_u / self.cell_side * ds.max(0.0);
        let slack = COLLAPSE_SLACK_PER_DISK * n;
        CollapseGuard {
            ds,
            dtau: (self.tau_of(self.s_now + ds.max(0.0)) - self.tau_of(self.s_now)) / self.units.t_star,
            per_disk,
            collisions: COLLAPSE_RATE_FACTOR * expected_collisions + slack,
            // Each collision is one event plus about one stale event.
            events: COLLAPSE_RATE_FACTOR * (3.0 * expected_collisions + expected_crossings) + 3.0 * slack,
        }
    }

    /// Fails with the collapse error when the collisions or events since
    /// `start` exceed the guard's limits.
    pub(super) fn check_guard(&self, guard: &CollapseGuard, events: u64, start: u64) -> Result<(), EngineError> {
        let collisions = self.stats.collisions - start;
        if (collisions as f64) <= guard.collisions && (events as f64) <= guard.events {
            return Ok(());
        }
        let n = self.disks.len() as f64;
        // Both rates over the whole interval (the collisions seen so far
        // give a lower bound on the rate).
        let dtau = guard.dtau.max(f64::MIN_POSITIVE);
        let expected = guard.per_disk * guard.ds / dtau;
        let seen = 2.0 * collisions as f64 / n / dtau;
        Err(EngineError::Collapse {
            tau: self.tau(),
            what: format!(
                "{collisions} collisions and {events} events in an advance of {:.4} t*, \
                 over {COLLAPSE_RATE_FACTOR} times the Enskog rate ({expected:.3} collisions per particle per t* \
                 expected at the temperature of the last rebase, at least {seen:.1} seen); largest cell holds {} \
                 disks, {:.1} times the mean; alpha = {}, density = {}, N = {} are beyond what this event-driven \
                 dynamics can run (raise alpha, lower the density or N)",
                guard.dtau,
                self.max_cell_occupancy(),
                self.clustering(),
                self.cfg.alpha.get(),
                self.cfg.density.get(),
                self.disks.len(),
            ),
        })
    }

    /// Fails with the collapse error when, with omega0 > 0, the kinetic
    /// temperature now (from the energy at the last rebase minus what the
    /// collisions took since, times the clock's growth: O(1), no pass over
    /// the disks) is outside [`HOMOGENEOUS_TEMPERATURE_RANGE`]. Checked at
    /// the end of every `advance_to`, so no sample outside it is ever
    /// taken.
    pub(super) fn check_homogeneous(&self) -> Result<(), EngineError> {
        let g = 1.0 + self.omega * self.s_now;
        let t = (0.5 * self.rate_u2 - self.u_energy_lost) * g * g / self.disks.len() as f64;
        let (lo, hi) = HOMOGENEOUS_TEMPERATURE_RANGE;
        if self.omega == 0.0 || (lo..=hi).contains(&t) {
            return Ok(());
        }
        Err(EngineError::Collapse {
            tau: self.tau(),
            what: format!(
                "T_g = {t:.4e} T0, outside [{lo}, {hi}] T0: the homogeneous state is lost \
                 (the stationary representation keeps T_g near T0 only while the gas stays homogeneous); \
                 largest cell holds {} disks, {:.1} times the mean; alpha = {}, density = {}, N = {} \
                 (raise alpha, lower the density or N)",
                self.max_cell_occupancy(),
                self.clustering(),
                self.cfg.alpha.get(),
                self.cfg.density.get(),
                self.disks.len(),
            ),
        })
    }

    /// Slots per cell of the cell lists (a power of two; one more than the
    /// most disks a cell can hold before the lists grow).
    pub fn cell_stride(&self) -> usize {
        self.cells.stride
    }

    /// Largest number of disks in one cell right now.
    pub fn max_cell_occupancy(&self) -> usize {
        (0..self.m * self.m).map(|c| self.cells.members(c).len()).max().unwrap_or(0)
    }

    /// Clustering indicator: the largest cell occupancy over the mean
    /// (N / cells). For a homogeneous gas it is the maximum of about
    /// N / occupancy Poisson counts, 5 to 7 at N = 1000 and the default
    /// occupancy of 1; clusters raise it.
    pub fn clustering(&self) -> f64 {
        let mean = self.disks.len() as f64 / (self.m * self.m) as f64;
        self.max_cell_occupancy() as f64 / mean
    }

    /// Number of pairs closer than sigma (1 - 1e-9) right now, by an
    /// O(N^2) check independent of the cell lists (for tests).
    pub fn count_overlaps_brute_force(&self) -> usize {
        let pos = self.positions_now();
        let mut count = 0;
        for i in 0..pos.len() {
            for j in i + 1..pos.len() {
                let mut dx = pos[i].0 - pos[j].0;
                let mut dy = pos[i].1 - pos[j].1;
                dx -= self.side * (dx / self.side).round();
                dy -= self.side * (dy / self.side).round();
                if dx * dx + dy * dy < 1.0 - OVERLAP_TOLERANCE {
                    count += 1;
                }
            }
        }
        count
    }
}
