//! The unmodelled slide force the innovations show (`docs/model.md` §13.1): covariance
//! matching of one variance.
//!
//! The filter's gains take an unmodelled slide force of `σd` (20 N by default) so that it
//! stays ready for friction transients and whatever the force's interpolation leaves; the
//! estimate's error covariance `Pe` is computed with that `σd` too. Where the axis has less,
//! `Pe` is too wide (on the simulated parked axis `M1`'s σ was some ten times the scatter).
//! `Pe` is linear in the variances that drive it, so with the gains fixed it splits as
//! `Pe = Pe₀ + σd² Pd`, `Pd` the part one N² of unmodelled force drives (`Ekf::Pd`). Every
//! innovation `e` of a row `h` then has the variance `s₀ + θ sd` with `s₀ = h Pe₀ hᵀ + r`,
//! `sd = h Pd hᵀ` and `θ` the variance the axis really has: weighted least squares of
//! `e² - s₀` on `sd` estimates it, and `Pe₀ + θ̂ Pd` is reported.

use super::sq;

/// The least-squares estimate of `θ`, exponentially weighted over [`MEMORY_S`].
#[derive(Clone, Copy, Debug)]
pub(super) struct ForceMatch {
    num: f64,
    den: f64,
    /// The variance of `num` (each `e²` of variance `2 s²`), its weights squared.
    num_var: f64,
    /// The innovations' effective count in the memory.
    count: f64,
    /// The estimate [N²]; the stated `σd²` until [`MIN_COUNT`] innovations are in.
    theta: f64,
    stated: f64,
    /// The last interval and its weight of the past (one exponential per new interval).
    last_dt: f64,
    keep: f64,
}

/// The memory of the estimate [s]: several times the parameters' own (0.1–0.3 s with the
/// default random walk), so that a force that comes and goes is still counted while the
/// estimate it moved is remembered.
pub(super) const MEMORY_S: f64 = 2.0;

/// The smallest share of the stated `σd` reported. The innovations show what of the slide's
/// unmodelled force is like a white force; a force correlated with the regressors biases
/// the estimate without showing in them. At 1 kHz the force's steps inside the interval
/// leave `M1` +0.2…+0.4 % high on every `slow_drive` draw (the current loop stated, the
/// accelerometer's lag, bias and the scale's steps ruled out one by one), where the
/// matched force alone gave a σ of 0.1–0.16 %: [`LONG_PERIOD_FLOOR`] there, where the
/// force's shape inside the interval matters (`ident::lag::lead_matters`). At 10 kHz a
/// smaller share does the same: with the matched force taken beyond its standard error
/// ([`ForceMatch::shown`]), `parked_prbs`'s `M1` ended at a median |error|/σ of 0.89 with
/// no floor and 0.77 with `σd/20` (20 seeds; 0.67 is calibrated), `σd/10` left `ageing`'s
/// `M1` RMS |error|/σ at 0.59, too wide.
pub(super) const FLOOR: f64 = 0.05;
/// The share where the period is long against the resonance.
pub(super) const LONG_PERIOD_FLOOR: f64 = 0.25;

/// How many times the matched variance counts. A real white slide force does more than
/// scatter the estimate: it biases the joint filter's `mu` and `M1` upwards by about twice
/// the σ it drives (a review's probe with 3, 10 and 20 N on `parked_prbs`: `mu` +0.5…+1.2,
/// +1.8…+3.2, +3.5…+6.1 %, median |error|/σ 1.7-2.1; the joint EKF's known bias under
/// process noise, its gain's dependence on the parameters left out). Stated as `1 + 2²`:
/// the scatter and a bias of twice it (`tests/numerics/production.rs`,
/// `with_a_white_slide_force_the_ekf_s_sigma_covers_its_bias`). It multiplies
/// [`ForceMatch::shown`], not `θ̂`: the estimate's own noise is no force.
pub(super) const BIAS_FACTOR: f64 = 5.0;

/// Innovations before the estimate replaces the stated variance.
const MIN_COUNT: f64 = 1000.0;

impl ForceMatch {
    pub(super) fn new(stated: f64) -> Self {
        Self {
            num: 0.0,
            den: 0.0,
            num_var: 0.0,
            count: 0.0,
            theta: stated,
            stated,
            last_dt: f64::NAN,
            keep: 1.0,
        }
    }

    /// A new sample `dt` [s] after the last: the past weighs `exp(-dt / MEMORY_S)`.
    pub(super) fn age(&mut self, dt: f64) {
        if dt != self.last_dt {
            (self.last_dt, self.keep) = (dt, (-dt / MEMORY_S).exp());
        }
        self.num *= self.keep;
        self.den *= self.keep;
        self.num_var *= self.keep * self.keep;
        self.count *= self.keep;
    }

    /// One innovation `e` of variance `s0 + θ sd` (`s0`, `sd` before its correction).
    pub(super) fn observe(&mut self, e: f64, s0: f64, sd: f64) {
        if !(s0 > 0.0 && sd > 0.0 && e.is_finite()) {
            return;
        }
        let s = s0 + self.theta.max(0.0) * sd;
        let w = 1.0 / (s * s);
        self.num += w * sd * (e * e - s0);
        self.den += w * sd * sd;
        self.num_var += 2.0 * sq(w * sd * s);
        self.count += 1.0;
        if !(self.num.is_finite() && self.den.is_finite()) {
            // Never stuck on a NaN: the stated variance, and the match starts again.
            *self = Self::new(self.stated);
            return;
        }
        if self.estimated() {
            self.theta = (self.num / self.den).max(0.0);
        }
    }

    /// Whether enough innovations are in for `θ̂` to replace the stated variance.
    fn estimated(&self) -> bool {
        self.count >= MIN_COUNT && self.den > 0.0
    }

    /// The standard error of `θ̂` [N²] (0 while the stated variance stands).
    pub(super) fn standard_error(&self) -> f64 {
        if self.estimated() {
            self.num_var.sqrt() / self.den
        } else {
            0.0
        }
    }

    /// What the innovations show beyond their own scatter: `θ̂` less its standard error,
    /// at least 0 [N²]. With no slide force `θ̂` (clipped at 0) is its noise alone, 0 to
    /// 1.7 standard errors on 16 parked draws (2-5 N² against 2-3.7), and counted
    /// [`BIAS_FACTOR`] times it made `M1`'s and `mu`'s σ two to three times their scatter
    /// on those draws.
    pub(super) fn shown(&self) -> f64 {
        (self.theta - self.standard_error()).max(0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Standard normal draws from `seed`: Box–Muller on a 64-bit LCG.
    fn normals(mut seed: u64) -> impl FnMut() -> f64 {
        move || {
            let mut u = || {
                seed = seed
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                ((seed >> 11) as f64 + 0.5) / (1u64 << 53) as f64
            };
            let (a, b) = (u(), u());
            (-2.0 * a.ln()).sqrt() * (std::f64::consts::TAU * b).cos()
        }
    }

    /// Innovations drawn with a known `θ`: the estimate finds it.
    #[test]
    fn the_matched_variance_is_the_one_the_innovations_have() {
        let mut normal = normals(99);
        for theta in [0.0f64, 4.0, 400.0, 2500.0] {
            let mut m = ForceMatch::new(400.0);
            for _ in 0..100_000 {
                m.age(1e-4);
                // Two rows a sample, of different make-up.
                for (s0, sd) in [(1e-18f64, 2e-21f64), (1e-2, 1e-5)] {
                    let e = (s0 + theta * sd).sqrt() * normal();
                    m.observe(e, s0, sd);
                }
            }
            let got = m.theta;
            assert!(
                (got - theta).abs() <= 0.1 * theta + 10.0,
                "θ {theta}: estimated {got}"
            );
        }
    }

    /// The standard error is the scatter of `θ̂` over independent runs, and what is shown
    /// of no force is mostly nothing, of a real one most of it.
    #[test]
    fn the_standard_error_is_the_estimate_s_scatter() {
        let mut normal = normals(7);
        for theta in [0.0f64, 100.0] {
            let runs = 60;
            let (mut est, mut se, mut shown) = (vec![], vec![], vec![]);
            for _ in 0..runs {
                let mut m = ForceMatch::new(400.0);
                for _ in 0..40_000 {
                    m.age(1e-4);
                    // The scale's row: the force some 1e-3 of the noise (parked_prbs).
                    let (s0, sd) = (1e-16f64, 1e-19f64);
                    m.observe((s0 + theta * sd).sqrt() * normal(), s0, sd);
                }
                est.push(m.num / m.den);
                se.push(m.standard_error());
                shown.push(m.shown());
            }
            let mean = est.iter().sum::<f64>() / runs as f64;
            let scatter =
                (est.iter().map(|e| (e - mean).powi(2)).sum::<f64>() / (runs - 1) as f64).sqrt();
            let se_mean = se.iter().sum::<f64>() / runs as f64;
            let none = shown.iter().filter(|&&s| s == 0.0).count();
            let shown_mean = shown.iter().sum::<f64>() / runs as f64;
            println!(
                "θ {theta}: θ̂ {mean:.1} scatter {scatter:.1}, standard error {se_mean:.1}; \
                 shown 0 in {none}/{runs}, mean {shown_mean:.1}"
            );
            assert!(
                (0.75..=1.33).contains(&(scatter / se_mean)),
                "θ {theta}: scatter {scatter} against {se_mean}"
            );
            if theta == 0.0 {
                // `θ̂ > se` about one run in six.
                assert!(none >= runs * 2 / 3, "{none}");
            } else {
                assert!(shown_mean >= theta - 2.0 * se_mean, "{shown_mean}");
            }
        }
    }
}
