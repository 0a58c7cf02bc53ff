//! The covariance's structured propagation and its definiteness check (`docs/model.md`
//! §7.3, §7.6).
#![allow(non_snake_case)]

use super::{DU, Matrix8, U, Y};
use nalgebra::{SMatrix, SVector};

/// The rows where the Jacobian of the continuous dynamics has entries: the slide and TCP
/// positions (their velocities) and the slide acceleration. The TCP velocity is driven by
/// the measured acceleration and the parameters are random walks, so their rows are zero.
const ACTIVE: [usize; 3] = [U, Y, DU];

/// `Φ P Φᵀ` with `Φ = I + F + F²/2` (`F` the Jacobian times the period), using that `F`
/// has rows only in [`ACTIVE`]: `Φ = I + E` with `E` nonzero in those three rows, and
/// `Φ P Φᵀ = P + E P + (E P)ᵀ + E P Eᵀ`. About 300 multiplications instead of 1500.
pub(super) fn propagate(P: &Matrix8, F: &Matrix8) -> Matrix8 {
    // E's rows: F + F²/2, where (F²)[i, :] = Σ_k F[i, k] F[k, :] over the active k.
    let mut E = [[0.0; 8]; 3];
    for (r, &i) in ACTIVE.iter().enumerate() {
        for j in 0..8 {
            let f2: f64 = ACTIVE.iter().map(|&k| F[(i, k)] * F[(k, j)]).sum();
            E[r][j] = F[(i, j)] + 0.5 * f2;
        }
    }
    // A = E P (3 x 8).
    let mut A = [[0.0; 8]; 3];
    for r in 0..3 {
        for j in 0..8 {
            A[r][j] = (0..8).map(|k| E[r][k] * P[(k, j)]).sum();
        }
    }
    let mut out = *P;
    for (r, &i) in ACTIVE.iter().enumerate() {
        for j in 0..8 {
            out[(i, j)] += A[r][j];
            out[(j, i)] += A[r][j];
        }
        for (q, &j) in ACTIVE.iter().enumerate() {
            out[(i, j)] += (0..8).map(|k| A[r][k] * E[q][k]).sum::<f64>();
        }
    }
    out
}

/// Samples between two checks that the covariance is positive definite.
pub(super) const PD_CHECK_EVERY: u64 = 64;

/// Whether a covariance is finite and positive definite: its correlation matrix
/// `D^-1/2 P D^-1/2` has a Cholesky factor (scaled first: the states' variances span 1e-18
/// m² to 1). Extreme inputs (a scale jumping by 1e6 m a sample) can round an update out of
/// definiteness while every element stays finite.
pub(super) fn positive_definite<const N: usize>(P: &SMatrix<f64, N, N>) -> bool {
    if !P.iter().all(|v| v.is_finite()) || !(0..N).all(|i| P[(i, i)] > 0.0) {
        return false;
    }
    let d = SVector::<f64, N>::from_fn(|i, _| 1.0 / P[(i, i)].sqrt());
    let corr = SMatrix::<f64, N, N>::from_fn(|i, j| P[(i, j)] * d[i] * d[j]);
    corr.cholesky().is_some()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_structured_propagation_is_the_dense_product() {
        // A random symmetric positive definite P and a Jacobian with the EKF's pattern.
        let mut seed = 12345u64;
        let mut rnd = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        let B = Matrix8::from_fn(|_, _| rnd());
        let P = B * B.transpose() + Matrix8::identity() * 0.1;
        let mut F = Matrix8::zeros();
        for &i in &ACTIVE {
            for j in 0..8 {
                F[(i, j)] = rnd() * 0.1;
            }
        }
        let Phi = Matrix8::identity() + F + F * F * 0.5;
        let dense = Phi * P * Phi.transpose();
        let fast = propagate(&P, &F);
        let err = (dense - fast).abs().max() / dense.abs().max();
        assert!(err < 1e-14, "relative difference {err:e}");
    }
}
