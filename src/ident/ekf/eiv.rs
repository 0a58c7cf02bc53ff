//! The slide mass's errors-in-variables correction (`docs/model.md` §7.7).
//!
//! The filter takes the measured motor force as exact: its noise `n` (σ per sample) is in
//! the regressor of `1/M1`, `f_mid = (f[k] + f[k+1]) / 2`, and the slide never moved with
//! it. Least squares then attenuates the coefficient by the noise's share of the
//! regressor's variance, `λ = Var(n_mid) / Var(f_mid)` with `Var(n_mid) = σ²/2` (σ² times
//! the band limit's share where one filters the force), so `M1` comes out `1/(1 - λ)`
//! high: 2 % at 10 N of noise under a 50 N PRBS, 9 % at 20 N (`BENCHMARKS.md`). `mu`,
//! `wn` and `xi` multiply the spring's force, which the accelerometer measures, and are
//! not attenuated. The reported `M1` is the filter's times `1 - λ`, with `Var(f_mid)` over
//! the samples the masses learnt from (about the last second), and its σ widened by a
//! quarter of the correction (the filter is not least squares: measured, the attenuation
//! is 0.85-0.9 of `λ`).

/// Memory of the force's moments [s].
const MEMORY_S: f64 = 1.0;
/// The largest correction made: beyond it the force is mostly noise, and the rest of the
/// attenuation goes into the σ.
const MAX_CORRECTION: f64 = 0.3;
/// The correction's own uncertainty, as a share of it.
const UNCERTAINTY_SHARE: f64 = 0.25;

/// The mean and the second moment of the force regressor over the samples the masses
/// learnt from.
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct ForceMoments {
    n: u64,
    mean: f64,
    mean_sq: f64,
}

impl ForceMoments {
    /// One sample's regressor `f_mid` over an interval `dt`.
    pub(super) fn step(&mut self, f_mid: f64, dt: f64) {
        if !f_mid.is_finite() || f_mid.abs() > 1e150 {
            return;
        }
        self.n += 1;
        let w = (dt / MEMORY_S).max(1.0 / self.n as f64);
        self.mean += w * (f_mid - self.mean);
        self.mean_sq += w * (f_mid * f_mid - self.mean_sq);
    }

    /// The relative correction of `M1` and the relative σ it adds, for a noise variance
    /// `noise_var` in the regressor: `(λ', σ)` with `M1 = M1_filter (1 - λ')`. With
    /// `bound`, the variance is an upper bound: the attenuation is anywhere from none to
    /// what it gives, so half of it is corrected and the σ covers the rest (uniform).
    pub(super) fn correction(&self, noise_var: f64, bound: bool) -> (f64, f64) {
        let var = self.mean_sq - self.mean * self.mean;
        if self.n < 2 || !(var > 0.0) || !(noise_var > 0.0) {
            return (0.0, 0.0);
        }
        let mut lambda = (noise_var / var).min(1.0);
        let spread = if bound {
            lambda *= 0.5;
            lambda / 3f64.sqrt()
        } else {
            0.0
        };
        let applied = lambda.min(MAX_CORRECTION);
        // The share beyond what is corrected stays as σ, relative to the corrected mass.
        let sigma = (UNCERTAINTY_SHARE * applied)
            .hypot(lambda - applied)
            .hypot(spread)
            / (1.0 - applied);
        (applied, sigma)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_noise_share_of_a_steady_force_is_read_and_capped() {
        let mut m = ForceMoments::default();
        // A ±50 N square wave about 10 N: variance 2500.
        for k in 0..20_000 {
            let f = 10.0 + if (k / 10) % 2 == 0 { 50.0 } else { -50.0 };
            m.step(f, 1e-4);
        }
        let (l, s) = m.correction(50.0, false);
        assert!((l - 0.02).abs() < 1e-3, "λ {l}");
        assert!((s - 0.25 * l / (1.0 - l)).abs() < 1e-9, "σ {s}");
        // An upper bound: half of it, ±2σ reaching from none to all of it.
        let (h, s) = m.correction(50.0, true);
        assert!((h - 0.5 * l).abs() < 1e-12, "λ {h}");
        let want = (0.25 * h).hypot(h / 3f64.sqrt()) / (1.0 - h);
        assert!((s - want).abs() < 1e-12, "σ {s}, want {want}");
        // Mostly noise: the correction stops at its cap, the rest is uncertainty.
        let (l, s) = m.correction(2000.0, false);
        assert_eq!(l, MAX_CORRECTION);
        assert!(s > 0.5 / 0.7, "σ {s}");
        // Nothing learnt, or no noise: nothing corrected.
        assert_eq!(ForceMoments::default().correction(50.0, false), (0.0, 0.0));
        assert_eq!(m.correction(0.0, false), (0.0, 0.0));
    }
}
