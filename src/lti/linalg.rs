//! Small dense helpers over fixed-size matrices of any size, where nalgebra's
//! decompositions would need dimension trait bounds in generic code. The checks (Cholesky,
//! eigenvalues) go through nalgebra's dynamic matrices: they are off the per-sample path.

use nalgebra::{Complex, DMatrix, SMatrix};

/// Solves `A X = B` by Gaussian elimination with partial pivoting; `None` when `A` is
/// singular to working precision.
pub fn solve<const N: usize, const M: usize>(
    a: &SMatrix<f64, N, N>,
    b: &SMatrix<f64, N, M>,
) -> Option<SMatrix<f64, N, M>> {
    let (mut a, mut x) = (*a, *b);
    let scale = a.amax();
    if !(scale > 0.0) {
        return None;
    }
    for col in 0..N {
        let pivot = (col..N).max_by(|&i, &j| a[(i, col)].abs().total_cmp(&a[(j, col)].abs()))?;
        if !(a[(pivot, col)].abs() > f64::EPSILON * scale * 1e-3) {
            return None;
        }
        a.swap_rows(col, pivot);
        x.swap_rows(col, pivot);
        for row in col + 1..N {
            let f = a[(row, col)] / a[(col, col)];
            if f != 0.0 {
                for k in col..N {
                    a[(row, k)] -= f * a[(col, k)];
                }
                for k in 0..M {
                    x[(row, k)] -= f * x[(col, k)];
                }
            }
        }
    }
    for col in (0..N).rev() {
        for k in 0..M {
            let mut v = x[(col, k)];
            for j in col + 1..N {
                v -= a[(col, j)] * x[(j, k)];
            }
            x[(col, k)] = v / a[(col, col)];
        }
    }
    Some(x)
}

fn dynamic<const R: usize, const C: usize>(m: &SMatrix<f64, R, C>) -> DMatrix<f64> {
    DMatrix::from_column_slice(R, C, m.as_slice())
}

/// Eigenvalues of a square matrix.
pub fn eigenvalues<const N: usize>(m: &SMatrix<f64, N, N>) -> Vec<Complex<f64>> {
    dynamic(m).complex_eigenvalues().iter().copied().collect()
}

/// Largest eigenvalue magnitude of a square matrix.
pub fn spectral_radius<const N: usize>(m: &SMatrix<f64, N, N>) -> f64 {
    eigenvalues(m).iter().map(|z| z.norm()).fold(0.0, f64::max)
}

/// Whether `m` is symmetric (to rounding) and positive definite.
pub fn is_spd<const N: usize>(m: &SMatrix<f64, N, N>) -> bool {
    is_symmetric(m) && dynamic(m).cholesky().is_some()
}

/// Whether `m` is symmetric (to rounding) and positive semi-definite.
pub fn is_psd<const N: usize>(m: &SMatrix<f64, N, N>) -> bool {
    is_symmetric(m) && dynamic(m).symmetric_eigenvalues().min() >= -1e-12 * m.amax()
}

fn is_symmetric<const N: usize>(m: &SMatrix<f64, N, N>) -> bool {
    (m - m.transpose()).amax() <= 1e-12 * m.amax()
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix3, Vector3};

    #[test]
    fn solves_and_detects_singular() {
        let a = Matrix3::new(0.0, 2.0, 1.0, 1.0, 1.0, 0.0, 3.0, 0.0, 1e-9);
        let x = Vector3::new(1.0, -2.0, 3.0);
        let b = a * x;
        let got = solve(&a, &b).unwrap();
        assert!((got - x).amax() < 1e-12);
        let singular = Matrix3::new(1.0, 2.0, 3.0, 2.0, 4.0, 6.0, 0.0, 1.0, 1.0);
        assert!(solve(&singular, &b).is_none());
    }
}
