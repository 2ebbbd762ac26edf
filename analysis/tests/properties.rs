//! Exact properties of the estimators (no statistics involved): the
//! tolerances are rounding bounds, stated with each test.

use granflux_analysis::AnalysisError;
use granflux_analysis::correlation::{autocorrelation, lag_sums, lag_sums_direct};
use granflux_analysis::extrapolate::weighted_line_fit;
use granflux_analysis::fit::{FitWindow, MIN_WINDOW_LAGS, fit_exponential};
use proptest::prelude::*;

fn series(max_len: usize) -> impl Strategy<Value = (Vec<f64>, Vec<f64>)> {
    (1..max_len).prop_flat_map(|n| (prop::collection::vec(-10.0..10.0f64, n), prop::collection::vec(-10.0..10.0f64, n)))
}

/// C(l) = c0 exp(-l dt / tau0) over 5 tau0 plus 10 lags, and the window of
/// the case: the default 0.8:0.2 fractions, or explicit lags 0.5 .. 1.5 tau0.
fn exact_exponential(tau0: f64, c0: f64, dt: f64, explicit: bool) -> (Vec<f64>, FitWindow) {
    let n = (5.0 * tau0 / dt) as usize + 10;
    let c: Vec<f64> = (0..n).map(|l| c0 * (-(l as f64) * dt / tau0).exp()).collect();
    let window = if explicit { FitWindow::lags(0.5 * tau0, 1.5 * tau0).unwrap() } else { FitWindow::default() };
    (c, window)
}

proptest! {
    #![proptest_config(granflux_testkit::proptest_config(64, 0x7072_6f70))]

    /// C(0) = mean |W|^2. Tolerance 1e-12 relative: the FFT's rounding error
    /// is about eps log2(p) ~ 3e-15 relative to sum |W|^2 for p <= 2^14.
    #[test]
    fn lag0_is_mean_square((re, im) in series(9000)) {
        let c = autocorrelation(&re, &im, 0).unwrap();
        let n = re.len() as f64;
        let ms = re.iter().zip(&im).map(|(a, b)| a * a + b * b).sum::<f64>() / n;
        prop_assert!((c[0] - ms).abs() <= 1e-12 * ms, "C(0) {} vs mean square {}", c[0], ms);
    }

    /// FFT and direct O(n lags) sums agree for any series, sub-range of
    /// origins and max lag (segments of the FFT included: n up to 12000 spans
    /// several 4096-point transforms). Tolerance 1e-10 relative to S(0): the
    /// FFT error of every lag is bounded by eps log2(p) ||a|| ||b|| <= ~1e-14
    /// S(0) (Cauchy-Schwarz), so 1e-10 leaves four orders of margin.
    #[test]
    fn fft_matches_direct(
        (re, im) in series(12000),
        lag_frac in 0.0..1.0f64,
        start_frac in 0.0..1.0f64,
        len_frac in 0.0..1.0f64,
    ) {
        let n = re.len();
        let max_lag = ((lag_frac * (n.min(3000)) as f64) as usize).min(n - 1);
        let start = ((start_frac * n as f64) as usize).min(n - 1);
        let end = start + 1 + ((len_frac * (n - start - 1) as f64) as usize);
        let fft = lag_sums(&re, &im, start, end, max_lag).unwrap();
        let direct = lag_sums_direct(&re, &im, start, end, max_lag).unwrap();
        prop_assert_eq!(&fft.pairs, &direct.pairs);
        let scale = direct.sums[0].abs().max(f64::MIN_POSITIVE);
        for (l, (a, b)) in fft.sums.iter().zip(&direct.sums).enumerate() {
            prop_assert!((a - b).abs() <= 1e-10 * scale, "lag {l}: fft {a} direct {b} (S(0) {scale})");
        }
    }

    /// A noise-free exponential is recovered to rounding (1e-9 relative: ln
    /// and the centred sums lose a few digits at most) for any tau0, C0 and
    /// either window kind, whenever the window holds the lags a fit needs.
    /// The domain is the one `fit_exponential` promises: the sample interval
    /// is drawn relative to tau0, dt / tau0 <= 0.3. The fraction window
    /// 0.8:0.2 spans tau0 ln(1.25) .. tau0 ln(5), 1.386 tau0 wide, so it holds
    /// at least floor(1.386 / 0.3) = 4 lags; the explicit window 0.5 .. 1.5
    /// tau0 holds at least round(1 / 0.3) = 3 (MIN_WINDOW_LAGS). Coarser
    /// sampling is the next property's business.
    #[test]
    fn fit_recovers_exact_exponential(tau0 in 0.3..30.0f64, c0 in 1e-3..1e6f64, ratio in 0.003..0.3f64, explicit in any::<bool>()) {
        let dt = ratio * tau0;
        let (c, window) = exact_exponential(tau0, c0, dt, explicit);
        let fit = fit_exponential(&c, dt, &window).unwrap();
        prop_assert!((fit.tau0 / tau0 - 1.0).abs() < 1e-9);
        prop_assert!((fit.c0_fit / c0 - 1.0).abs() < 1e-9);
        prop_assert_eq!(fit.c0_raw, c0);
        prop_assert!(fit.n_points() >= MIN_WINDOW_LAGS);
        // The fraction window spans ln(0.8) .. ln(0.2) in units of tau0.
        if !explicit {
            prop_assert!(c[fit.first_lag] <= 0.8 * c0 && c[fit.last_lag] >= 0.2 * c0);
            prop_assert!(c[fit.last_lag + 1] < 0.2 * c0 && (fit.first_lag == 0 || c[fit.first_lag - 1] > 0.8 * c0));
        }
    }

    /// Over any sampling, fine or far too coarse (dt up to 3 tau0), the fit
    /// succeeds exactly when the window holds MIN_WINDOW_LAGS lags and
    /// otherwise returns `WindowTooShort` with the count it found: the lags
    /// are counted here independently from the definition of each window.
    #[test]
    fn fit_refuses_exactly_the_windows_too_short(tau0 in 0.3..30.0f64, c0 in 1e-3..1e6f64, ratio in 0.003..3.0f64, explicit in any::<bool>()) {
        let dt = ratio * tau0;
        let (c, window) = exact_exponential(tau0, c0, dt, explicit);
        let in_window = if explicit {
            // Lags round(start / dt) ..= round(end / dt).
            let (first, last) = ((0.5 * tau0 / dt).round() as usize, (1.5 * tau0 / dt).round() as usize);
            last - first + 1
        } else {
            // C decreases, so the lags with 0.2 C0 <= C <= 0.8 C0 are one stretch.
            c.iter().filter(|&&x| x <= 0.8 * c0 && x >= 0.2 * c0).count()
        };
        match fit_exponential(&c, dt, &window) {
            Ok(fit) => {
                prop_assert!(in_window >= MIN_WINDOW_LAGS, "fit accepted a window of {in_window} lags");
                prop_assert_eq!(fit.n_points(), in_window);
            }
            Err(AnalysisError::WindowTooShort { found, needed, .. }) => {
                prop_assert!(in_window < MIN_WINDOW_LAGS, "refused a window of {in_window} lags");
                prop_assert_eq!(needed, MIN_WINDOW_LAGS);
                prop_assert_eq!(found, in_window);
            }
            Err(e) => prop_assert!(false, "unexpected error {e}"),
        }
    }

    /// Weighted least squares reproduces an exact line, and the reported
    /// intercept coefficients u_i satisfy intercept = sum u_i y_i (the basis of
    /// the c_inf covariance). Tolerance 1e-9 relative: the fit uses centred
    /// sums, whose rounding error in the intercept is ~ eps |y| xbar /
    /// spread(x); two sizes among 100..10000 differ in 1/N by at least 1e-8
    /// at 1/N <= 1e-2, so the loss is at most ~4 digits. (The raw normal
    /// equations failed this for N = 5529 and 5690, and centring on the
    /// weighted mean alone for N = 5560 and 5712 with errors 1e-4 and 0.6.)
    #[test]
    fn line_fit_is_exact_on_a_line(
        a in -5.0..5.0f64,
        b in -500.0..500.0f64,
        ns in prop::collection::btree_set(100u32..10000, 2..6),
        errs in prop::collection::vec(1e-4..1.0f64, 6),
    ) {
        let x: Vec<f64> = ns.iter().map(|&n| 1.0 / n as f64).collect();
        let y: Vec<f64> = x.iter().map(|x| a + b * x).collect();
        let fit = weighted_line_fit(&x, &y, &errs[..x.len()]).unwrap();
        let scale = a.abs() + b.abs() * x.iter().cloned().fold(0.0, f64::max) + 1e-3;
        prop_assert!((fit.intercept.value - a).abs() < 1e-9 * scale);
        let via_u: f64 = fit.intercept_coefficients.iter().zip(&y).map(|(u, y)| u * y).sum();
        prop_assert!((via_u - fit.intercept.value).abs() < 1e-9 * scale);
        // Variance of the intercept equals sum u_i^2 err_i^2 (linear propagation).
        let var_u: f64 = fit.intercept_coefficients.iter().zip(&errs).map(|(u, e)| (u * e).powi(2)).sum();
        prop_assert!((var_u.sqrt() / fit.intercept.err - 1.0).abs() < 1e-9);
    }
}
