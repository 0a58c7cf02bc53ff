//! The errors-in-variables correction of a regression (`docs/model.md` §8.4, §8.2).
//!
//! The accelerometer's noise is in the flexible mode's output and, with the opposite sign,
//! in its regressors; through the filter the two correlate, and least squares reads the
//! correlation as stiffness. In the force balance the scale's noise is in `u''` and the
//! accelerometer's in `y''`, which attenuates `M1` and `M2`. With `M = E[φ φᵀ]` over the regression's updates (the same
//! weighting as its estimate), `Rnn = E[φn φnᵀ]` and `c = E[φn yn]` from the sensor figures,
//! least squares solves `M θ = (M - Rnn) θ* + c`, so `θ* = K θ - b` with
//! `K = (M - Rnn)⁻¹ M`, `b = (M - Rnn)⁻¹ c`.

use nalgebra::{SMatrix, SVector};

/// Flexible-mode updates between two refreshes of the correction (the moments have the
/// forgetting's memory, hundreds to thousands of updates).
const REFRESH_UPDATES: u64 = 16;
/// The noise may be at most this share of a regressor's second moment: beyond it the
/// correction (and its uncertainty) would be large, and `θ` is reported as it is.
const MAX_NOISE_SHARE: f64 = 0.2;

/// The noise's share of the moments: `Rnn` and `c`.
pub(super) type Noise<const N: usize> = (SMatrix<f64, N, N>, SVector<f64, N>);

/// The moments of one regression of `N` regressors and the correction they give.
#[derive(Debug, Clone, Copy)]
pub(super) struct Eiv<const N: usize> {
    moments: SMatrix<f64, N, N>,
    /// Memory of the moments' average [s] (the regression's forgetting).
    memory_s: f64,
    fix: Option<(SMatrix<f64, N, N>, SVector<f64, N>)>,
    /// Without a correction (the noise beyond [`MAX_NOISE_SHARE`]), the largest share of
    /// the noise in the first two regressors' second moments: the estimate's attenuation.
    unfixed_share: f64,
    /// Whether the noise's share is taken in every direction of the regressors (the
    /// largest eigenvalue of `M⁻¹ Rnn`), not in each regressor alone: where two regressors
    /// nearly coincide (the two masses' accelerations below the mode) the noise can be
    /// most of their difference while a ten-thousandth of each.
    joint: bool,
}

impl<const N: usize> Eiv<N> {
    pub(super) fn new(memory_s: f64) -> Self {
        Self {
            moments: SMatrix::zeros(),
            memory_s,
            fix: None,
            unfixed_share: 0.0,
            joint: false,
        }
    }

    /// The noise's share taken in every direction ([`Self::joint_share`]).
    pub(super) fn joint(self) -> Self {
        Self {
            joint: true,
            ..self
        }
    }

    /// The noise's share of the moments in every direction `v`, `vᵀ Rnn v / vᵀ M v`, at
    /// most: the trace of `M⁻¹ Rnn`, the sum of those shares over `M`'s own directions, an
    /// upper bound of the largest (close to it where one direction has nearly all the
    /// noise, as the masses' difference does). `None` where `M` is not positive definite
    /// (nothing learnt in some direction).
    fn joint_share(&self, rnn: &SMatrix<f64, N, N>) -> Option<f64> {
        let share = nalgebra::Cholesky::new(self.moments)?.solve(rnn).trace();
        share.is_finite().then_some(share.max(0.0))
    }

    /// One applied update `phi` of the regression (its `updates`-th), at period `period`.
    pub(super) fn step(
        &mut self,
        phi: &SVector<f64, N>,
        updates: u64,
        period: f64,
        noise: &Noise<N>,
    ) {
        let outer = phi * phi.transpose();
        if !outer.iter().all(|v| v.is_finite()) {
            return;
        }
        let w = (period / self.memory_s).max(1.0 / updates.max(1) as f64);
        self.moments += (outer - self.moments) * w;
        if !self.moments.iter().all(|v| v.is_finite()) {
            *self = Self::new(self.memory_s);
            return;
        }
        if updates.is_multiple_of(REFRESH_UPDATES) {
            let joint = if self.joint {
                self.joint_share(&noise.0)
            } else {
                None
            };
            self.fix = self.correction(noise, joint);
            let m = self.moments;
            self.unfixed_share = match self.fix {
                Some(_) => 0.0,
                None if self.joint => joint.unwrap_or(0.0).min(1.0),
                None => (0..N.min(2))
                    .map(|i| noise.0[(i, i)] / m[(i, i)])
                    .filter(|s| s.is_finite())
                    .fold(0.0, f64::max)
                    .min(1.0),
            };
        }
    }

    /// The correction, where every noise share is at most [`MAX_NOISE_SHARE`]: each
    /// regressor's, and the joint one where it is taken (`joint`, none where `M` is not
    /// positive definite: then no correction either).
    fn correction(
        &self,
        (rnn, cross): &Noise<N>,
        joint: Option<f64>,
    ) -> Option<(SMatrix<f64, N, N>, SVector<f64, N>)> {
        let m = self.moments;
        if !(0..N).all(|i| rnn[(i, i)] <= MAX_NOISE_SHARE * m[(i, i)]) {
            return None;
        }
        if self.joint && !joint.is_some_and(|s| s <= MAX_NOISE_SHARE) {
            return None;
        }
        let ch = nalgebra::Cholesky::new(m - rnn)?;
        let (k, b) = (ch.solve(&m), ch.solve(cross));
        (k.iter().chain(b.iter()).all(|v| v.is_finite())).then_some((k, b))
    }

    /// Where no correction is made for noise beyond [`MAX_NOISE_SHARE`], the estimate's
    /// attenuation by it (the joint share where it is taken, else the largest noise share
    /// of the first two regressors); else 0.
    pub(super) fn unfixed_share(&self) -> f64 {
        self.unfixed_share
    }

    /// `θ` corrected, and how much the correction widens its σ: the larger of `K`'s first
    /// two diagonal entries (the stiffness and the damping, or the two masses; at least 1,
    /// at most about `1 / (1 - MAX_NOISE_SHARE)`).
    pub(super) fn apply(&self, th: SVector<f64, N>) -> (SVector<f64, N>, f64) {
        match &self.fix {
            Some((k, b)) => (k * th - b, k[(0, 0)].max(k[(1, 1)]).max(1.0)),
            None => (th, 1.0),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};

    /// Two regressors that nearly coincide, `(a, a + δ)`, the noise in the second a
    /// twenty-thousandth of its second moment but half of their difference's: taken per
    /// regressor the noise is negligible and the correction multiplies the difference's
    /// coefficient by about two; taken jointly it is refused and its share reported.
    #[test]
    fn the_noise_of_two_nearly_coinciding_regressors_is_taken_jointly() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let mut normal = || rng.sample::<f64, _>(rand_distr::StandardNormal);
        let rnn = SMatrix::<f64, 2, 2>::from_diagonal(&SVector::from([0.0, 0.005]));
        let noise: Noise<2> = (rnn, SVector::zeros());
        let (mut each, mut joint) = (Eiv::<2>::new(1e9), Eiv::<2>::new(1e9).joint());
        let (mut apart, mut apart_joint) = (Eiv::<2>::new(1e9), Eiv::<2>::new(1e9).joint());
        for k in 1..=20_000u64 {
            let a = 10.0 * normal();
            let near = SVector::from([a, a + 0.1 * normal()]);
            each.step(&near, k, 1e-4, &noise);
            joint.step(&near, k, 1e-4, &noise);
            let far = SVector::from([a, 10.0 * normal()]);
            apart.step(&far, k, 1e-4, &noise);
            apart_joint.step(&far, k, 1e-4, &noise);
        }
        // Per regressor: corrected, the gain on the second about 1 / (1 - 0.5).
        let (_, widen) = each.apply(SVector::from([1.0, 1.0]));
        assert!((1.7..2.3).contains(&widen), "{widen}");
        assert_eq!(each.unfixed_share(), 0.0);
        // Jointly: refused, the share about a half (the trace bound, within 10 %).
        assert_eq!(
            joint.apply(SVector::from([1.0, 1.0])),
            (SVector::from([1.0, 1.0]), 1.0)
        );
        let s = joint.unfixed_share();
        assert!((0.45..0.55).contains(&s), "{s}");
        // Regressors apart: both ways the same small correction.
        let (x, wx) = apart.apply(SVector::from([1.0, 1.0]));
        let (y, wy) = apart_joint.apply(SVector::from([1.0, 1.0]));
        assert!(
            (x - y).norm() < 1e-12 && wx == wy && wx < 1.001,
            "{x} {y} {wx}"
        );
    }
}
