//! Analysis for granflux: kinetic theory of the homogeneous cooling state,
//! and (issue 4) autocorrelations, fits, transport coefficients, error bars
//! and N -> infinity extrapolations.
//!
//! Pure functions over slices and numbers: no I/O, no clock, no global state.
//!
//! ```
//! use granflux_analysis::theory::Theory;
//! let t = Theory::new(0.8, 1000, 0.01);
//! assert!((t.omega0 - 0.22467).abs() < 1e-5);
//! assert!(t.stable);
//! ```

pub mod theory;
