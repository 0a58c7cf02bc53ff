//! The steady-state Kalman gain from the discrete algebraic Riccati equation
//! (`docs/model.md` §3.4), by the structure-preserving doubling algorithm.
//!
//! Math note: the filter DARE
//! `P = G P Gᵀ - G P Cᵀ (C P Cᵀ + R)⁻¹ C P Gᵀ + Q`
//! is the control DARE `X = AᵀX(I + 𝔊X)⁻¹A + Q` with `A = Gᵀ`, `𝔊 = Cᵀ R⁻¹ C`. The
//! doubling iteration (Chu, Fan, Lin 2005)
//! `W = I + 𝔊ₖHₖ`, `Aₖ₊₁ = Aₖ W⁻¹ Aₖ`, `𝔊ₖ₊₁ = 𝔊ₖ + Aₖ W⁻¹ 𝔊ₖ Aₖᵀ`,
//! `Hₖ₊₁ = Hₖ + Aₖᵀ Hₖ W⁻¹ Aₖ`, from `A₀ = A, 𝔊₀ = 𝔊, H₀ = Q`, converges quadratically
//! to `P` when a stabilising solution exists. The result is then checked: residual,
//! symmetry, and the closed-loop observer `G - K C` strictly inside the unit circle.
#![allow(non_snake_case)]

use super::linalg::{is_psd, is_spd, solve};
use nalgebra::SMatrix;

pub use super::linalg::spectral_radius;

/// Why no gain could be computed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum GainError {
    /// `R` is not symmetric positive definite.
    #[error("measurement noise R is not symmetric positive definite")]
    BadR,
    /// `Q` is not symmetric positive semi-definite.
    #[error("process noise Q is not symmetric positive semi-definite")]
    BadQ,
    /// A matrix has a NaN or an infinity.
    #[error("non-finite entry in the Riccati iteration")]
    NonFinite,
    /// The doubling iteration did not settle.
    #[error(
        "Riccati iteration did not converge in {iterations} steps (relative change {change:e})"
    )]
    NotConverged {
        /// Iterations run.
        iterations: usize,
        /// The last relative change of the solution.
        change: f64,
    },
    /// The iteration settled on a matrix that does not stabilise the observer: no
    /// stabilising solution exists (an unobservable mode on or outside the unit circle).
    #[error(
        "no stabilising solution: observer spectral radius {spectral_radius} (residual {residual:e})"
    )]
    NotStabilising {
        /// Largest closed-loop eigenvalue magnitude.
        spectral_radius: f64,
        /// Relative residual of the Riccati equation.
        residual: f64,
    },
    /// Pole placement is impossible: the pair is not observable from the chosen output.
    #[error("pole placement: the model is not observable from the chosen output")]
    Unobservable,
    /// Requested poles are not inside the unit circle or not in conjugate pairs.
    #[error("pole placement: {0}")]
    BadPoles(&'static str),
}

/// The Riccati solution and the gains derived from it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Dare<const N: usize, const P: usize> {
    /// A-priori error covariance `P`.
    pub P: SMatrix<f64, N, N>,
    /// Innovation covariance `S = C P Cᵀ + R`.
    pub S: SMatrix<f64, P, P>,
    /// Predictor gain `K = G P Cᵀ S⁻¹` (equation (6)'s `K_I`).
    pub K: SMatrix<f64, N, P>,
    /// Filter gain `Kf = P Cᵀ S⁻¹` (`x̂(k|k) = x̂(k|k-1) + Kf e`).
    pub Kf: SMatrix<f64, N, P>,
    /// Doubling iterations used.
    pub iterations: usize,
    /// Relative residual of the Riccati equation at the solution.
    pub residual: f64,
    /// Largest magnitude of the eigenvalues of `G - K C`.
    pub spectral_radius: f64,
}

const MAX_ITERATIONS: usize = 100;

/// Solves the filter DARE for `(G, C, Q, R)` and returns `P` and the Kalman gains.
pub fn solve_dare<const N: usize, const P: usize>(
    G: &SMatrix<f64, N, N>,
    C: &SMatrix<f64, P, N>,
    Q: &SMatrix<f64, N, N>,
    R: &SMatrix<f64, P, P>,
) -> Result<Dare<N, P>, GainError> {
    let finite = |s: &[f64]| s.iter().all(|v| v.is_finite());
    if !(finite(G.as_slice())
        && finite(C.as_slice())
        && finite(Q.as_slice())
        && finite(R.as_slice()))
    {
        return Err(GainError::NonFinite);
    }
    if !is_spd(R) {
        return Err(GainError::BadR);
    }
    if !is_psd(Q) {
        return Err(GainError::BadQ);
    }
    let R_inv = solve(R, &SMatrix::<f64, P, P>::identity()).ok_or(GainError::BadR)?;
    let R_inv = (R_inv + R_inv.transpose()) * 0.5;
    let identity = SMatrix::<f64, N, N>::identity();
    let mut A = G.transpose();
    let mut Gk = C.transpose() * R_inv * C;
    Gk = (Gk + Gk.transpose()) * 0.5;
    let mut H = *Q;
    let mut change = f64::INFINITY;
    let mut iterations = 0;
    while iterations < MAX_ITERATIONS {
        iterations += 1;
        let W = identity + Gk * H;
        let (Some(WA), Some(WG)) = (solve(&W, &A), solve(&W, &Gk)) else {
            return Err(GainError::NonFinite);
        };
        let H_next = H + A.transpose() * H * WA;
        let H_next = (H_next + H_next.transpose()) * 0.5;
        let G_next = Gk + A * WG * A.transpose();
        Gk = (G_next + G_next.transpose()) * 0.5;
        A *= WA;
        if H_next.iter().any(|v| !v.is_finite()) {
            return Err(GainError::NonFinite);
        }
        change = (H_next - H).norm() / H_next.norm().max(f64::MIN_POSITIVE);
        H = H_next;
        if change <= 1e-15 || A.norm() <= 1e-300 {
            break;
        }
    }
    if change > 1e-12 {
        return Err(GainError::NotConverged { iterations, change });
    }
    gains(G, C, Q, &H, R, iterations)
}

/// The gains for a given a-priori covariance, with the residual and stability checks.
fn gains<const N: usize, const P: usize>(
    G: &SMatrix<f64, N, N>,
    C: &SMatrix<f64, P, N>,
    Q: &SMatrix<f64, N, N>,
    Pm: &SMatrix<f64, N, N>,
    R: &SMatrix<f64, P, P>,
    iterations: usize,
) -> Result<Dare<N, P>, GainError> {
    let S = C * Pm * C.transpose() + R;
    let S = (S + S.transpose()) * 0.5;
    if !is_spd(&S) {
        return Err(GainError::NonFinite);
    }
    // Kf = P Cᵀ S⁻¹, i.e. S Kfᵀ = C P.
    let Kf = solve(&S, &(C * Pm))
        .ok_or(GainError::NonFinite)?
        .transpose();
    let K = G * Kf;
    let rhs = G * Pm * G.transpose() - G * (Kf * C * Pm) * G.transpose() + Q;
    let residual = (Pm - rhs).norm() / Pm.norm().max(f64::MIN_POSITIVE);
    let spectral_radius = spectral_radius(&(G - K * C));
    if !(spectral_radius < 1.0) || !(residual < 1e-6) {
        return Err(GainError::NotStabilising {
            spectral_radius,
            residual,
        });
    }
    Ok(Dare {
        P: *Pm,
        S,
        K,
        Kf,
        iterations,
        residual,
        spectral_radius,
    })
}
