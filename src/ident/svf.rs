//! The state-variable filter `L(s) = λ⁴ / (s + λ)⁴` of `docs/model.md` §8.1: a low-pass
//! whose states are the filtered signal and its first three derivatives, so that
//! regressions can use derivatives of noisy measurements without differentiating them.
//!
//! Math note: companion form `ż = A z + b x`, `z = [x_f, x_f', x_f'', x_f''']`, the last row
//! of `A` the coefficients of `(s + λ)⁴`; discretised with the input interpolated linearly
//! between samples (first-order hold, one matrix exponential at construction). A
//! zero-order hold would make the third derivative at the sample instants carry the
//! images of the hold's staircase (some tens of percent at low frequency); the linear
//! hold leaves only its curvature. The same filter applied to every signal keeps linear
//! relations between them (`F = M1 u'' + M2 y''` holds between the filtered signals).
#![allow(non_snake_case)]

use crate::lti::foh;
use nalgebra::{Matrix4, Vector4};

/// The discretised filter, shared by all the signals of one identifier.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SvfDesign {
    lambda: f64,
    period: f64,
    G: Matrix4<f64>,
    H0: Vector4<f64>,
    H1: Vector4<f64>,
    /// Standard deviation of each output for unit white noise at the input.
    noise_gain: [f64; 4],
    /// The outputs' covariance for unit white noise at the input.
    noise_cov: Matrix4<f64>,
}

impl SvfDesign {
    /// The filter with corner `lambda` [rad/s] at sample period `T` [s].
    pub fn new(lambda: f64, T: f64) -> Self {
        let l = lambda;
        #[rustfmt::skip]
        let A = Matrix4::new(
            0.0, 1.0, 0.0, 0.0,
            0.0, 0.0, 1.0, 0.0,
            0.0, 0.0, 0.0, 1.0,
            -l.powi(4), -4.0 * l.powi(3), -6.0 * l * l, -4.0 * l,
        );
        let B = Vector4::new(0.0, 0.0, 0.0, l.powi(4));
        let (G, H0, H1) = foh(&A, &B, T).expect("a valid filter and period");
        // Noise gain: the response to a unit sample (input 1 at k = 0, then 0), its energy
        // summed until it has died out.
        let mut z = H1;
        let mut first = Some(G * z + H0 - H1);
        let mut cov = Matrix4::zeros();
        let n = ((20.0 / (l * T)).ceil() as usize).clamp(100, 1_000_000);
        for _ in 0..n {
            cov += z * z.transpose();
            z = first.take().unwrap_or(G * z);
        }
        Self {
            lambda,
            period: T,
            G,
            H0,
            H1,
            noise_gain: std::array::from_fn(|i| cov[(i, i)].sqrt()),
            noise_cov: cov,
        }
    }

    /// The period the filter was discretised for [s].
    pub fn period(&self) -> f64 {
        self.period
    }

    /// The filter's response over one period to the input `exp(-r t)`, `t` from the
    /// previous sample: `∫₀ᵀ exp(A (T - s)) B exp(-r s) ds`, from the exponential of the
    /// filter augmented by that input's own first-order state.
    pub fn exponential_gain(&self, r: f64) -> Vector4<f64> {
        let l = self.lambda;
        if r * self.period > 30.0 {
            // Over by the period's end (within e^-30): `exp(A T) (A + r)⁻¹ B`, which holds
            // for any rate far above the corner (a loop of 1e-300 s), where the exponential
            // of the augmented matrix does not.
            #[rustfmt::skip]
            let a = Matrix4::new(
                r, 1.0, 0.0, 0.0,
                0.0, r, 1.0, 0.0,
                0.0, 0.0, r, 1.0,
                -l.powi(4), -4.0 * l.powi(3), -6.0 * l * l, r - 4.0 * l,
            );
            let b = Vector4::new(0.0, 0.0, 0.0, l.powi(4));
            return self.G * a.lu().solve(&b).unwrap_or_else(Vector4::zeros);
        }
        let mut a = nalgebra::SMatrix::<f64, 5, 5>::zeros();
        for i in 0..3 {
            a[(i, i + 1)] = 1.0;
        }
        let row = [-l.powi(4), -4.0 * l.powi(3), -6.0 * l * l, -4.0 * l];
        for (j, v) in row.into_iter().enumerate() {
            a[(3, j)] = v;
        }
        a[(3, 4)] = l.powi(4);
        a[(4, 4)] = -r;
        let (g, _) = crate::lti::zoh(&a, &nalgebra::SMatrix::<f64, 5, 1>::zeros(), self.period)
            .expect("a valid filter, period and rate");
        Vector4::new(g[(0, 4)], g[(1, 4)], g[(2, 4)], g[(3, 4)])
    }

    /// The standard deviation of derivative `k` (0..=3) of the output for white noise of
    /// unit standard deviation per sample at the input.
    pub fn noise_gain(&self, k: usize) -> f64 {
        self.noise_gain[k]
    }

    /// The covariance of derivatives `i` and `j` of the output for white noise of unit
    /// standard deviation per sample at the input (`noise_gain(k)²` on the diagonal).
    pub fn noise_cov(&self, i: usize, j: usize) -> f64 {
        self.noise_cov[(i, j)]
    }
}

/// One signal through the filter.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Svf {
    z: Vector4<f64>,
    last: f64,
}

impl Svf {
    /// Starts the filter at rest on the constant `x` (all derivatives zero).
    pub fn start(&mut self, x: f64) {
        self.z = Vector4::new(x, 0.0, 0.0, 0.0);
        self.last = x;
    }

    /// Advances to the next sample, whose input is `x` (the input is taken as linear
    /// between the previous sample and this one).
    #[inline]
    pub fn step(&mut self, d: &SvfDesign, x: f64) {
        self.z = d.G * self.z + d.H0 * self.last + d.H1 * (x - self.last);
        self.last = x;
    }

    /// Advances over one period of the design for the input
    /// `p + q t + a exp(-ra t) + b exp(-rb t)` (`t` from the previous sample), whose value
    /// at the end is `x`; `gains`: [`SvfDesign::exponential_gain`] at `ra` and `rb`.
    #[inline]
    pub fn step_shaped(
        &mut self,
        d: &SvfDesign,
        terms: [f64; 6],
        gains: &(Vector4<f64>, Vector4<f64>),
        x: f64,
    ) {
        let [p, q, a, _, b, _] = terms;
        self.z = d.G * self.z + d.H0 * p + d.H1 * (q * d.period) + gains.0 * a + gains.1 * b;
        self.last = x;
    }

    /// Derivative `k` (0..=3) of the filtered signal.
    #[inline]
    pub fn d(&self, k: usize) -> f64 {
        self.z[k]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn derivatives_of_a_filtered_sine_match_closed_form() {
        // Far below the corner the filter passes x and its derivatives with phase ~ 4w/λ.
        let (lambda, t, w) = (
            2.0 * std::f64::consts::PI * 200.0,
            1e-4,
            2.0 * std::f64::consts::PI * 5.0,
        );
        let d = SvfDesign::new(lambda, t);
        let mut f = Svf::default();
        f.start(0.0);
        let mut worst = [0.0f64; 4];
        for k in 0..40_000 {
            let time = k as f64 * t;
            f.step(&d, (w * time).sin());
            // The state is at `time` (first-order hold: no half-sample delay).
            if k > 20_000 {
                // Exact steady state of L(jw) applied to sin, derivative by derivative.
                let l = nalgebra::Complex::new(lambda, w);
                let gain = nalgebra::Complex::new(lambda, 0.0).powi(4) / l.powi(4);
                let shifted = time;
                for (order, worst) in worst.iter_mut().enumerate() {
                    let jw = nalgebra::Complex::new(0.0, w).powi(order as i32);
                    let h = gain * jw;
                    let want = h.norm() * (w * shifted + h.arg()).sin();
                    *worst = worst.max((f.d(order) - want).abs() / w.powi(order as i32));
                }
            }
        }
        for (order, e) in worst.iter().enumerate() {
            assert!(*e < 1e-4, "derivative {order}: relative error {e}");
        }
    }

    /// A step over one period with the input's shape against the same input followed
    /// through a thousand linear sub-steps: `p + q t + a exp(-ra t) + b exp(-rb t)` as a
    /// current loop through a sensor's lag gives it; and a rate of zero is a constant.
    #[test]
    fn a_shaped_step_is_the_filter_s_exact_response_to_that_input() {
        let (lambda, t) = (2.0 * std::f64::consts::PI * 80.0, 1e-3);
        let coarse = SvfDesign::new(lambda, t);
        let fine = SvfDesign::new(lambda, t / 1000.0);
        let terms = [3.0, -800.0, -2.5, 1.0 / 2e-4, 1.2, 1.0 / 5.3e-4];
        let [p, q, a, ra, b, rb] = terms;
        let x = |s: f64| p + q * s + a * (-ra * s).exp() + b * (-rb * s).exp();
        let gains = (coarse.exponential_gain(ra), coarse.exponential_gain(rb));
        let (mut exact, mut sub) = (Svf::default(), Svf::default());
        exact.start(0.7);
        exact.z = Vector4::new(0.7, 12.0, -3e3, 4e5);
        sub.z = exact.z;
        sub.last = x(0.0);
        exact.step_shaped(&coarse, terms, &gains, x(t));
        for k in 1..=1000 {
            sub.step(&fine, x(k as f64 * t / 1000.0));
        }
        for k in 0..4 {
            let scale = sub.d(k).abs().max(1.0);
            // The sub-steps' own error is that of a line over a thousandth of the period.
            assert!(
                (exact.d(k) - sub.d(k)).abs() <= 1e-5 * scale,
                "derivative {k}: {} against {}",
                exact.d(k),
                sub.d(k)
            );
        }
        let constant = coarse.exponential_gain(0.0);
        assert!((constant - coarse.H0).norm() <= 1e-12 * coarse.H0.norm());
        // The closed form for fast rates meets the augmented exponential at the switch,
        // and holds (finite, tiny) for a loop of 1e-300 s.
        let r = 30.0 / t;
        let (below, above) = (
            coarse.exponential_gain(r * 0.999),
            coarse.exponential_gain(r),
        );
        assert!(
            (below - above).norm() <= 2e-3 * above.norm(),
            "{below} against {above}"
        );
        let fastest = coarse.exponential_gain(1e300);
        assert!(
            fastest.iter().all(|v| v.is_finite() && v.abs() < 1e-290),
            "{fastest}"
        );
    }

    /// The noise covariance against a simulation of seeded white noise through the filter,
    /// and against what holds for any stationary signal, `E[x'' x] = -E[x'²]` (integration
    /// by parts), the identity behind the RLS's errors-in-variables correction.
    #[test]
    fn the_noise_covariance_matches_white_noise_through_the_filter() {
        use rand::{RngExt, SeedableRng};
        let (lambda, t) = (2.0 * std::f64::consts::PI * 150.0, 1e-3);
        let d = SvfDesign::new(lambda, t);
        for k in 0..4 {
            assert!((d.noise_cov(k, k).sqrt() - d.noise_gain(k)).abs() <= 1e-12 * d.noise_gain(k));
        }
        let rel = |a: f64, b: f64| (a - b).abs() / (d.noise_cov(0, 0) * d.noise_cov(2, 2)).sqrt();
        assert!(
            rel(d.noise_cov(2, 0), -d.noise_cov(1, 1)) < 0.02,
            "E[x'' x] {} against -E[x'^2] {}",
            d.noise_cov(2, 0),
            -d.noise_cov(1, 1)
        );
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let mut f = Svf::default();
        f.start(0.0);
        let n = 400_000;
        let mut sum = [[0.0; 4]; 4];
        for i in 0..n + 1000 {
            // Uniform on ±√3: unit variance.
            let x: f64 = (rng.random_range(0.0..1.0) - 0.5) * 12f64.sqrt();
            f.step(&d, x);
            if i >= 1000 {
                for a in 0..4 {
                    for b in 0..4 {
                        sum[a][b] += f.d(a) * f.d(b);
                    }
                }
            }
        }
        for a in 0..4 {
            for b in 0..4 {
                let measured = sum[a][b] / n as f64;
                let scale = (d.noise_cov(a, a) * d.noise_cov(b, b)).sqrt();
                assert!(
                    (measured - d.noise_cov(a, b)).abs() < 0.03 * scale,
                    "({a}, {b}): simulated {measured:.4e}, computed {:.4e}",
                    d.noise_cov(a, b)
                );
            }
        }
    }
}
