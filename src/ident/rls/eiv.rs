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
}

impl<const N: usize> Eiv<N> {
    pub(super) fn new(memory_s: f64) -> Self {
        Self {
            moments: SMatrix::zeros(),
            memory_s,
            fix: None,
            unfixed_share: 0.0,
        }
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
            self.fix = self.correction(noise);
            let m = self.moments;
            self.unfixed_share = match self.fix {
                Some(_) => 0.0,
                None => (0..N.min(2))
                    .map(|i| noise.0[(i, i)] / m[(i, i)])
                    .filter(|s| s.is_finite())
                    .fold(0.0, f64::max)
                    .min(1.0),
            };
        }
    }

    fn correction(&self, (rnn, cross): &Noise<N>) -> Option<(SMatrix<f64, N, N>, SVector<f64, N>)> {
        let m = self.moments;
        if !(0..N).all(|i| rnn[(i, i)] <= MAX_NOISE_SHARE * m[(i, i)]) {
            return None;
        }
        let ch = nalgebra::Cholesky::new(m - rnn)?;
        let (k, b) = (ch.solve(&m), ch.solve(cross));
        (k.iter().chain(b.iter()).all(|v| v.is_finite())).then_some((k, b))
    }

    /// Where no correction is made for noise beyond [`MAX_NOISE_SHARE`], the estimate's
    /// attenuation by it (the largest noise share of the first two regressors); else 0.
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
