//! Zero-order-hold discretisation (`docs/model.md` §3.1).
//!
//! Math note: with the input held over one period,
//! `exp([[A, B], [0, 0]] T) = [[G, H], [0, I]]`, `G = exp(A T)`,
//! `H = ∫_0^T exp(A s) ds B`. One matrix exponential (nalgebra's scaling-and-squaring
//! Padé, Higham 2009) gives both. The block matrix is badly scaled (`wn² T` next to `T`),
//! so it is first balanced by a diagonal similarity of powers of two (Parlett-Reinsch,
//! as LAPACK's `gebal`): `exp(M) = D exp(D⁻¹ M D) D⁻¹`, exact in floating point, and
//! the exponential of the balanced matrix is accurate to rounding.
#![allow(non_snake_case)]

use nalgebra::{DMatrix, SMatrix};

/// Why a model could not be discretised.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum DiscretiseError {
    /// The period is not a finite positive number.
    #[error("sample period {0} s: must be finite and > 0")]
    BadPeriod(f64),
    /// A matrix entry is NaN or infinite.
    #[error("the continuous model has a non-finite entry")]
    NonFinite,
}

/// `G, H` of the zero-order-hold discretisation of `x' = A x + B v` with period `T`.
pub fn zoh<const N: usize, const M: usize>(
    A: &SMatrix<f64, N, N>,
    B: &SMatrix<f64, N, M>,
    T: f64,
) -> Result<(SMatrix<f64, N, N>, SMatrix<f64, N, M>), DiscretiseError> {
    if !(T.is_finite() && T > 0.0) {
        return Err(DiscretiseError::BadPeriod(T));
    }
    if A.iter().chain(B.iter()).any(|v| !v.is_finite()) {
        return Err(DiscretiseError::NonFinite);
    }
    let mut block = DMatrix::<f64>::zeros(N + M, N + M);
    block.view_mut((0, 0), (N, N)).copy_from(&(A * T));
    block.view_mut((0, N), (N, M)).copy_from(&(B * T));
    let scale = balance(&mut block);
    let mut e = block.exp();
    for i in 0..N + M {
        for j in 0..N + M {
            e[(i, j)] *= scale[i] / scale[j];
        }
    }
    let G = SMatrix::<f64, N, N>::from_fn(|i, j| e[(i, j)]);
    let H = SMatrix::<f64, N, M>::from_fn(|i, j| e[(i, N + j)]);
    if G.iter().chain(H.iter()).any(|v| !v.is_finite()) {
        return Err(DiscretiseError::NonFinite);
    }
    Ok((G, H))
}

/// First-order-hold discretisation of `x' = A x + B v` with `v` linear between samples:
/// `x(k+1) = G x(k) + H0 v(k) + H1 (v(k+1) - v(k))`.
///
/// Math note: `exp([[A T, B T, 0], [0, 0, I], [0, 0, 0]]) = [[G, H0, H1], [0, I, I], [0, 0, I]]`
/// with `H0 = ∫_0^T exp(A s) ds B` and `H1 = (1/T) ∫_0^T exp(A s) (T - s) ds B`.
#[allow(clippy::type_complexity)]
pub fn foh<const N: usize, const M: usize>(
    A: &SMatrix<f64, N, N>,
    B: &SMatrix<f64, N, M>,
    T: f64,
) -> Result<(SMatrix<f64, N, N>, SMatrix<f64, N, M>, SMatrix<f64, N, M>), DiscretiseError> {
    if !(T.is_finite() && T > 0.0) {
        return Err(DiscretiseError::BadPeriod(T));
    }
    if A.iter().chain(B.iter()).any(|v| !v.is_finite()) {
        return Err(DiscretiseError::NonFinite);
    }
    let n = N + 2 * M;
    let mut block = DMatrix::<f64>::zeros(n, n);
    block.view_mut((0, 0), (N, N)).copy_from(&(A * T));
    block.view_mut((0, N), (N, M)).copy_from(&(B * T));
    for i in 0..M {
        block[(N + i, N + M + i)] = 1.0;
    }
    let scale = balance(&mut block);
    let mut e = block.exp();
    for i in 0..n {
        for j in 0..n {
            e[(i, j)] *= scale[i] / scale[j];
        }
    }
    let G = SMatrix::<f64, N, N>::from_fn(|i, j| e[(i, j)]);
    let H0 = SMatrix::<f64, N, M>::from_fn(|i, j| e[(i, N + j)]);
    let H1 = SMatrix::<f64, N, M>::from_fn(|i, j| e[(i, N + M + j)]);
    if G.iter()
        .chain(H0.iter())
        .chain(H1.iter())
        .any(|v| !v.is_finite())
    {
        return Err(DiscretiseError::NonFinite);
    }
    Ok((G, H0, H1))
}

/// Balances `m` in place by `m ← D⁻¹ m D`, `D` diagonal with powers of two, so that
/// each row and column have comparable norms; returns the diagonal of `D`.
fn balance(m: &mut DMatrix<f64>) -> Vec<f64> {
    let n = m.nrows();
    let mut scale = vec![1.0; n];
    let mut done = false;
    let mut sweeps = 0;
    while !done && sweeps < 100 {
        done = true;
        sweeps += 1;
        for i in 0..n {
            let (mut c, mut r) = (0.0, 0.0);
            for j in (0..n).filter(|&j| j != i) {
                c += m[(j, i)].abs();
                r += m[(i, j)].abs();
            }
            if c == 0.0 || r == 0.0 {
                continue;
            }
            let s = c + r;
            let mut f = 1.0;
            while c < r / 2.0 {
                f *= 2.0;
                c *= 4.0;
            }
            while c > r * 2.0 {
                f /= 2.0;
                c /= 4.0;
            }
            if (c + r) / f < 0.95 * s {
                done = false;
                scale[i] *= f;
                for j in 0..n {
                    m[(i, j)] /= f;
                    m[(j, i)] *= f;
                }
            }
        }
    }
    scale
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix2, Vector2};

    #[test]
    fn double_integrator_in_closed_form() {
        let A = Matrix2::new(0.0, 1.0, 0.0, 0.0);
        let B = Vector2::new(0.0, 1.0);
        for T in [1e-4, 0.01, 1.0, 7.5] {
            let (G, H) = zoh(&A, &B, T).unwrap();
            assert_eq!(G, Matrix2::new(1.0, T, 0.0, 1.0));
            assert!((H[0] - T * T / 2.0).abs() <= 1e-15 * T * T);
            assert!((H[1] - T).abs() <= 1e-15 * T);
        }
    }

    #[test]
    fn harmonic_oscillator_in_closed_form_up_to_wt_2() {
        // x'' = -w² x + v: G = [[cos, sin/w], [-w sin, cos]], H = [(1-cos)/w², sin/w].
        let w = 250.0;
        for wt in [0.025, 0.5, 1.0, 2.0] {
            let T = wt / w;
            let A = Matrix2::new(0.0, 1.0, -w * w, 0.0);
            let B = Vector2::new(0.0, 1.0);
            let (G, H) = zoh(&A, &B, T).unwrap();
            let (s, c) = wt.sin_cos();
            let want = Matrix2::new(c, s / w, -w * s, c);
            for i in 0..4 {
                let scale = want[i].abs().max(1.0 / w);
                assert!((G[i] - want[i]).abs() <= 4e-15 * scale, "wT={wt} G[{i}]");
            }
            assert!((H[0] - (1.0 - c) / (w * w)).abs() <= 4e-15 / (w * w));
            assert!((H[1] - s / w).abs() <= 4e-15 / w);
        }
    }

    #[test]
    fn first_order_hold_is_exact_for_a_ramp() {
        // x'' = v with v = t (a ramp): x(T) = T³/6, x'(T) = T²/2 from rest.
        let A = Matrix2::new(0.0, 1.0, 0.0, 0.0);
        let B = Vector2::new(0.0, 1.0);
        let T = 0.3;
        let (G, H0, H1) = foh(&A, &B, T).unwrap();
        let x = G * Vector2::zeros() + H0 * 0.0 + H1 * T;
        assert!((x[0] - T.powi(3) / 6.0).abs() < 1e-15 && (x[1] - T * T / 2.0).abs() < 1e-15);
        let (Gz, Hz) = zoh(&A, &B, T).unwrap();
        assert_eq!(G, Gz);
        assert!((H0 - Hz).amax() < 1e-16);
    }

    #[test]
    fn refuses_bad_periods() {
        let A = Matrix2::<f64>::zeros();
        let B = Vector2::new(0.0, 1.0);
        assert_eq!(zoh(&A, &B, 0.0), Err(DiscretiseError::BadPeriod(0.0)));
        assert_eq!(
            zoh(&A, &B, f64::NAN).unwrap_err().to_string(),
            "sample period NaN s: must be finite and > 0"
        );
    }
}
