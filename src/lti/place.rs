//! Pole placement, the alternative to the Kalman gain that the paper names.
//!
//! Math note: Ackermann's formula for the observer of `(G, c)` with one output row `c`:
//! `k = φ(G) O⁻¹ e_N`, `O = [c; cG; ...; cG^{N-1}]`, `φ` the desired characteristic
//! polynomial. With `T` small, `O` is nearly singular (all rows close to `c`), so the
//! formula is applied to `Ã = (G - I)/T` with the poles mapped by `s̃ = (z - 1)/T`:
//! `G - k c = I + T (Ã - (k/T) c)`, the same placement, well conditioned.
#![allow(non_snake_case)]

use super::linalg::solve;
use super::riccati::GainError;
use nalgebra::{Complex, SMatrix, SVector};

/// The gain `k` (N x 1) that puts the eigenvalues of `G - k c` at `poles_z`
/// (z-plane, conjugate pairs, inside the unit circle).
pub fn place_observer<const N: usize>(
    G: &SMatrix<f64, N, N>,
    c: &SMatrix<f64, 1, N>,
    poles_z: &[Complex<f64>; N],
    T: f64,
) -> Result<SVector<f64, N>, GainError> {
    if poles_z.iter().any(|p| !(p.norm() < 1.0)) {
        return Err(GainError::BadPoles(
            "every pole must be strictly inside the unit circle",
        ));
    }
    let A = (G - SMatrix::<f64, N, N>::identity()) / T;
    let shifted: Vec<Complex<f64>> = poles_z.iter().map(|z| (z - 1.0) / T).collect();
    // Characteristic polynomial coefficients, highest power first: prod (s - p).
    let mut coeffs = vec![Complex::new(1.0, 0.0)];
    for p in &shifted {
        let mut next = vec![Complex::new(0.0, 0.0); coeffs.len() + 1];
        for (i, a) in coeffs.iter().enumerate() {
            next[i] += a;
            next[i + 1] -= a * p;
        }
        coeffs = next;
    }
    let scale = coeffs.iter().map(|c| c.norm()).fold(0.0, f64::max);
    if coeffs.iter().any(|c| c.im.abs() > 1e-9 * scale) {
        return Err(GainError::BadPoles(
            "complex poles must come in conjugate pairs",
        ));
    }
    // φ(A) by Horner.
    let mut phi = SMatrix::<f64, N, N>::zeros();
    for a in &coeffs {
        phi = phi * A + SMatrix::<f64, N, N>::identity() * a.re;
    }
    let mut O = SMatrix::<f64, N, N>::zeros();
    let mut row = *c;
    for i in 0..N {
        O.set_row(i, &row);
        row *= A;
    }
    let mut e = SVector::<f64, N>::zeros();
    e[N - 1] = 1.0;
    let l = phi * solve(&O, &e).ok_or(GainError::Unobservable)?;
    Ok(l * T)
}
