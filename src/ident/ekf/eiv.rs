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

use std::f64::consts::SQRT_2;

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

/// The share of the force's noise in the regressor's high band, and the regressor with
/// that band shrunk by it (`docs/model.md` §7.8).
///
/// Under a slow excitation (a sweep below the resonance) the force above the mode is its
/// measurement noise alone. The slide never moved with it, and the filter, which takes
/// that noise into its sensitivity to `1/M1`, reads the still slide as a heavy one: `M1`
/// 14-43 % high at 1 N of noise, 33-81 % at 3 N with a σ of 2-16 % (simulated, 8 s into
/// `sweep`). The band is split at [`CUT`] times `wn` by a second-order Butterworth
/// high-pass (a state-variable filter, stable while `wn` and the interval change); the
/// high part enters the sensitivity times its signal share `1 - Var(noise)/Var(high part)`
/// over the last [`MEMORY_S`], the Wiener gain of a signal in white noise: a PRBS's wide
/// band keeps nearly all of it, a slow sweep's none.
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct ForceBand {
    n: u64,
    /// The filter's two integrator states (band-pass and low-pass).
    ic1: f64,
    ic2: f64,
    high: f64,
    high_var: f64,
    /// Half the cut's angle per interval the coefficients `coef` are for (0: no high band).
    angle: f64,
    coef: [f64; 3],
}

/// Where the band splits, in multiples of `wn`.
pub(super) const CUT: f64 = 3.0;

impl ForceBand {
    /// One force sample `f` after an interval `dt`, the split at `CUT wn`: the high part
    /// at the interval's middle (the mean of its two ends).
    pub(super) fn step(&mut self, f: f64, dt: f64, wn: f64) -> f64 {
        let half_angle = 0.5 * CUT * wn * dt;
        if !f.is_finite() || f.abs() > 1e150 || !(dt > 0.0) || !(half_angle > 0.0) {
            return 0.0;
        }
        if half_angle >= 1.4 {
            // The split lies near or above the Nyquist frequency: no high band.
            self.high = 0.0;
            self.angle = 0.0;
            return 0.0;
        }
        if self.n == 0 {
            self.ic2 = f;
        }
        self.n += 1;
        if (half_angle - self.angle).abs() > 1e-4 * half_angle {
            // The coefficients follow `wn` and the interval, recomputed only where they
            // moved (a cut 0.01 % off is no other filter).
            self.angle = half_angle;
            let g = half_angle.tan();
            let a1 = 1.0 / (1.0 + g * (g + SQRT_2));
            self.coef = [a1, g * a1, g * g * a1];
        }
        let [a1, a2, a3] = self.coef;
        let v3 = f - self.ic2;
        let v1 = a1 * self.ic1 + a2 * v3;
        let v2 = self.ic2 + a2 * self.ic1 + a3 * v3;
        self.ic1 = 2.0 * v1 - self.ic1;
        self.ic2 = 2.0 * v2 - self.ic2;
        let prev = self.high;
        self.high = f - SQRT_2 * v1 - v2;
        let w = (dt / MEMORY_S).max(1.0 / self.n as f64);
        self.high_var += w * (self.high * self.high - self.high_var);
        0.5 * (prev + self.high)
    }

    /// The white noise's variance gain into the high part, for the last step's filter: a
    /// Butterworth pair is power-complementary, and the low-pass's noise bandwidth is
    /// `π/(2√2)` times its cut, out of the `π/dt` white noise spreads over.
    fn noise_gain(&self) -> f64 {
        if self.angle > 0.0 {
            (1.0 - self.angle / SQRT_2).max(0.0)
        } else {
            0.0
        }
    }

    /// The share of the high part that is not the force's noise (variance `noise_var` per
    /// sample), in [0, 1].
    pub(super) fn signal_share(&self, noise_var: f64) -> f64 {
        if self.n < 2 || !(self.high_var > 0.0) || !(noise_var > 0.0) {
            return 1.0;
        }
        (1.0 - noise_var * self.noise_gain() / self.high_var).clamp(0.0, 1.0)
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

    /// The high band's signal share, against the noise it is told (`docs/model.md` §7.8):
    /// white noise alone has none, a slow sine in it none, a wide-band force nearly all.
    #[test]
    fn the_high_band_share_tells_noise_from_a_wide_band_force() {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let mut noise = |sd: f64| sd * rng.sample::<f64, _>(rand_distr::StandardNormal);
        let (dt, wn) = (1e-4, std::f64::consts::TAU * 35.0);
        let share_after = |force: &mut dyn FnMut(usize) -> f64, sd: f64| {
            let mut b = ForceBand::default();
            for k in 0..30_000 {
                b.step(force(k), dt, wn);
            }
            (
                b.signal_share(sd * sd),
                b.high_var / (sd * sd * b.noise_gain()),
            )
        };
        // 3 N of white noise: its variance in the band as the gain says, within 10 %.
        let (share, ratio) = share_after(&mut |_| noise(3.0), 3.0);
        assert!(share < 0.1 && (ratio - 1.0).abs() < 0.1, "{share} {ratio}");
        // A 100 N sine at a tenth of the cut (a sweep below the mode) in it: 1 % leaks.
        let w = 0.1 * CUT * wn;
        let (share, _) = share_after(&mut |k| 100.0 * (w * k as f64 * dt).sin() + noise(3.0), 3.0);
        assert!(share < 0.15, "{share}");
        // A ±50 N PRBS held 10 samples, 1 N of noise: nearly all signal.
        let mut level = 50.0;
        let mut prbs = |k: usize| {
            if k.is_multiple_of(10) && noise(1.0) < 0.0 {
                level = -level;
            }
            level + noise(1.0)
        };
        let (share, _) = share_after(&mut prbs, 1.0);
        assert!(share > 0.95, "{share}");
        // A split above the Nyquist frequency: no high band, the force as it is.
        let mut b = ForceBand::default();
        assert_eq!(b.step(10.0, 1e-2, 1e3), 0.0);
        assert_eq!(b.signal_share(1.0), 1.0);
        // A constant force has no high part once the filter has settled.
        let mut b = ForceBand::default();
        let last = (0..2000).map(|_| b.step(40.0, dt, wn)).last().unwrap();
        assert!(last.abs() < 1e-9, "{last}");
    }
}
