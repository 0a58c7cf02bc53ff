//! The flexible mode's errors-in-variables correction (`docs/model.md` §8.4).
//!
//! The accelerometer's noise is in the flexible mode's output and, with the opposite sign,
//! in its regressors; through the filter the two correlate, and least squares reads the
//! correlation as stiffness. With `M = E[φ φᵀ]` over the regression's updates (the same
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
pub(super) type Noise = (SMatrix<f64, 3, 3>, SVector<f64, 3>);

/// The moments of one regression and the correction they give.
#[derive(Debug, Clone, Copy)]
pub(super) struct Eiv {
    moments: SMatrix<f64, 3, 3>,
    /// Memory of the moments' average [s] (the regression's forgetting).
    memory_s: f64,
    fix: Option<(SMatrix<f64, 3, 3>, SVector<f64, 3>)>,
}

impl Eiv {
    pub(super) fn new(memory_s: f64) -> Self {
        Self {
            moments: SMatrix::zeros(),
            memory_s,
            fix: None,
        }
    }

    /// One applied update `phi` of the regression (its `updates`-th), at period `period`.
    pub(super) fn step(&mut self, phi: &SVector<f64, 3>, updates: u64, period: f64, noise: &Noise) {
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
        }
    }

    fn correction(&self, (rnn, cross): &Noise) -> Option<(SMatrix<f64, 3, 3>, SVector<f64, 3>)> {
        let m = self.moments;
        if !(0..2).all(|i| rnn[(i, i)] <= MAX_NOISE_SHARE * m[(i, i)]) {
            return None;
        }
        let ch = nalgebra::Cholesky::new(m - rnn)?;
        let (k, b) = (ch.solve(&m), ch.solve(cross));
        (k.iter().chain(b.iter()).all(|v| v.is_finite())).then_some((k, b))
    }

    /// `θ` corrected, and how much the correction widens its σ: the larger of `K`'s
    /// stiffness and damping diagonal entries (at least 1; at most about `1 / (1 -
    /// MAX_NOISE_SHARE)`).
    pub(super) fn apply(&self, th: SVector<f64, 3>) -> (SVector<f64, 3>, f64) {
        match &self.fix {
            Some((k, b)) => (k * th - b, k[(0, 0)].max(k[(1, 1)]).max(1.0)),
            None => (th, 1.0),
        }
    }
}
