//! Analysis for granflux: kinetic theory of the homogeneous cooling state,
//! the transverse-mode autocorrelation C_perp, its exponential fit, the
//! transport numbers nu~, c, nu~' with jackknife errors, and the N -> infinity
//! extrapolation (docs/physics.md sections 5 and 6).
//!
//! Pure functions over slices and numbers: no I/O, no clock, no global state,
//! no serialization (reading Parquet and printing JSON live in the binary).
//! Units: times in t* = lambda0 / v_th, rates in 1 / t*, W in v_th(0).
//!
//! Modules, in pipeline order: [`correlation`] (lag sums by FFT), [`fit`]
//! (ln C straight line), [`transport`] ((2.10), (2.11)), [`jackknife`],
//! [`pipeline`] (all of it for the runs of one point), [`extrapolate`]
//! (1/N fits and c_inf), [`klimit`] (the k -> 0 limit over (N, shell)
//! points with its model error; [`kspectrum`]: its default cutoff and
//! curves, shared by every view), and [`theory`].
//!
//! ```
//! use granflux_analysis::theory::Theory;
//! let t = Theory::new(0.8, 1000, 0.01);
//! assert!((t.omega0 - 0.22467).abs() < 1e-5);
//! assert!(t.stable);
//! ```
//!
//! ```
//! use granflux_analysis::correlation::autocorrelation;
//! use granflux_analysis::fit::{FitWindow, fit_exponential};
//! // W(t) = exp(-t / 4) e^{i t / 10}: C(l) = Re <W(t) W*(t + l)> decays, and a fit finds it.
//! let (re, im): (Vec<f64>, Vec<f64>) =
//!     (0..200).map(|t| { let t = t as f64; ((-t / 4.0).exp() * (t / 10.0).cos(), (-t / 4.0).exp() * (t / 10.0).sin()) }).unzip();
//! let c = autocorrelation(&re, &im, 50).unwrap();
//! assert!(c[0] > c[5] && c[5] > c[10]);
//! let fit = fit_exponential(&c, 1.0, &FitWindow::default()).unwrap();
//! assert!(fit.tau0 > 0.0);
//! ```

#![warn(missing_docs)]

pub mod binning;
pub mod correlation;
pub mod extrapolate;
pub mod fit;
pub mod jackknife;
pub mod klimit;
pub mod kspectrum;
pub mod pipeline;
pub mod report;
pub mod theory;
pub mod transport;

mod error;

pub use error::AnalysisError;
