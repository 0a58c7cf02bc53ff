//! The covariance's structured propagation, the scalar Joseph update and the definiteness
//! check (`docs/model.md` §7.3, §7.5, §7.6).
//!
//! The covariances are symmetric and kept exactly so: every update below computes each
//! element `(i, j)` with an expression symmetric in `i` and `j` (floating-point addition
//! and multiplication commute), so no `(P + Pᵀ)/2` is needed, and a symmetric matrix's
//! column `j` is its row `j` (nalgebra stores columns: `P.data.0[j][i]` is `P[(i, j)]`).
//! The loops run over fixed-size arrays, the inner one along a column, so that the compiler
//! unrolls and vectorises them.
#![allow(non_snake_case)]

use super::{DU, DY, Matrix8, U, Y};
use nalgebra::{SMatrix, SVector};

/// The rows where the Jacobian of the continuous dynamics has entries: the slide and TCP
/// positions (their velocities) and the slide acceleration. The TCP velocity is driven by
/// the measured acceleration and the parameters are random walks, so their rows are zero.
pub(super) const ACTIVE: [usize; 3] = [U, Y, DU];

/// `Φ = I + F + F²/2` for the EKF's `F` (the Jacobian times the period `T`): `F[U, DU] =
/// F[Y, DY] = T`, the slide acceleration's row `f` at `DU`, zero elsewhere. Computed once
/// a sample, for `P` and `Pe` alike.
pub(super) struct Transition {
    T: f64,
    f: [f64; 8],
    /// The rows of `E = Φ - I` in [`ACTIVE`].
    E: [[f64; 8]; 3],
}

impl Transition {
    /// `(F²)[i, :] = Σ_k F[i, k] F[k, :]` over the active `k`: `T f` in row `U`, zero in row
    /// `Y` (`F[DY, :]` is zero), `f_U T e_DU + f_Y T e_DY + f_DU f` in row `DU`.
    pub(super) fn new(T: f64, f: [f64; 8]) -> Self {
        let mut E = [[0.0; 8]; 3];
        for j in 0..8 {
            E[0][j] = 0.5 * (T * f[j]);
            E[2][j] = f[j] + 0.5 * (f[DU] * f[j]);
        }
        E[0][DU] += T;
        E[1][DY] = T;
        E[2][DU] += 0.5 * (f[U] * T);
        E[2][DY] += 0.5 * (f[Y] * T);
        Self { T, f, E }
    }

    /// `v ← Φ v = v + E v` (only the active rows change).
    pub(super) fn apply(&self, v: &mut [f64; 8]) {
        let ev: [f64; 3] = std::array::from_fn(|r| (0..8).map(|k| self.E[r][k] * v[k]).sum());
        for (r, &i) in ACTIVE.iter().enumerate() {
            v[i] += ev[r];
        }
    }

    /// `P ← Φ P Φᵀ = P + E P + (E P)ᵀ + E P Eᵀ`. The rows of `A = E P` (3 x 8) from the one
    /// product `B = f P` (`P`'s row `k` is its column `k`): `A_U = T P_DU + T B / 2`,
    /// `A_Y = T P_DY`, `A_DU = B + (f_U T P_DU + f_Y T P_DY + f_DU B) / 2`. `A` is added to
    /// the active rows and columns (each element gets the same two terms in the same
    /// order, so the result stays symmetric), and `(A Eᵀ)[r, q]`, symmetric in exact
    /// arithmetic, is computed for `q ≥ r` only and added to both `(i, j)` and `(j, i)`.
    /// Some 170 multiplications instead of the dense product's 1500.
    pub(super) fn propagate(&self, P: &mut Matrix8) {
        let (T, f, E) = (self.T, &self.f, &self.E);
        let p = &mut P.data.0;
        let mut B = [0.0; 8];
        for k in 0..8 {
            for j in 0..8 {
                B[j] += f[k] * p[k][j];
            }
        }
        let mut A = [[0.0; 8]; 3];
        for j in 0..8 {
            let (du, dy) = (p[DU][j], p[DY][j]);
            A[0][j] = T * du + 0.5 * (T * B[j]);
            A[1][j] = T * dy;
            A[2][j] = B[j] + 0.5 * (f[U] * T * du + f[Y] * T * dy + f[DU] * B[j]);
        }
        for r in 0..3 {
            let i = ACTIVE[r];
            for j in 0..8 {
                p[i][j] += A[r][j];
                p[j][i] += A[r][j];
            }
        }
        for r in 0..3 {
            for q in r..3 {
                let c: f64 = (0..8).map(|k| A[r][k] * E[q][k]).sum();
                let (i, j) = (ACTIVE[r], ACTIVE[q]);
                p[i][j] += c;
                if i != j {
                    p[j][i] += c;
                }
            }
        }
    }
}

/// `P hᵀ` for a measurement row `h` whose nonzeros are at `nz` (the scale's one, the
/// accelerometer's six): `P`'s columns `nz` weighted, in the order of a dense product.
pub(super) fn times_row(P: &Matrix8, h: &[f64; 8], nz: &[usize]) -> [f64; 8] {
    let p = &P.data.0;
    let mut ph = [0.0; 8];
    for &j in nz {
        for i in 0..8 {
            ph[i] += p[j][i] * h[j];
        }
    }
    ph
}

/// The Joseph form of a scalar update with the applied gain `k`, `ph = P hᵀ` and
/// `s = h P hᵀ + r`: `(I - k h) P (I - k h)ᵀ + k r kᵀ = P - k phᵀ - ph kᵀ + k s kᵀ
/// = P - (k wᵀ + w kᵀ)` with `w = ph - s k / 2` (the `k s kᵀ` split evenly between the two
/// outer products), element `(i, j)`: `P_ij - (k_i w_j + w_i k_j)`, symmetric in `i`, `j`.
/// Exact for any `k` (a gain with held components is not optimal, nor is `Pe`'s). The three
/// covariances with the same gain in one pass, `ph`, `s` for `P`, `peh`, `se` for `Pe`,
/// `pdh`, `sd` for `Pd` (whose `sd = h Pd hᵀ` has no `r`: no measurement noise drives it),
/// over one triangle, mirrored.
pub(super) fn joseph_three(
    P: &mut Matrix8,
    (ph, s): (&[f64; 8], f64),
    Pe: &mut Matrix8,
    (peh, se): (&[f64; 8], f64),
    Pd: &mut Matrix8,
    (pdh, sd): (&[f64; 8], f64),
    k: &[f64; 8],
) {
    let w: [f64; 8] = std::array::from_fn(|i| ph[i] - 0.5 * s * k[i]);
    let we: [f64; 8] = std::array::from_fn(|i| peh[i] - 0.5 * se * k[i]);
    let wd: [f64; 8] = std::array::from_fn(|i| pdh[i] - 0.5 * sd * k[i]);
    let (p, pe, pd) = (&mut P.data.0, &mut Pe.data.0, &mut Pd.data.0);
    for j in 0..8 {
        for i in 0..=j {
            let v = p[j][i] - (k[i] * w[j] + w[i] * k[j]);
            p[j][i] = v;
            p[i][j] = v;
            let v = pe[j][i] - (k[i] * we[j] + we[i] * k[j]);
            pe[j][i] = v;
            pe[i][j] = v;
            let v = pd[j][i] - (k[i] * wd[j] + wd[i] * k[j]);
            pd[j][i] = v;
            pd[i][j] = v;
        }
    }
}

/// Whether every value is finite (no short cut: the loop vectorises).
pub(super) fn all_finite(v: &[f64]) -> bool {
    v.iter().fold(true, |ok, v| ok & v.is_finite())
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

    /// A random symmetric positive definite matrix.
    fn random_spd(seed: &mut u64) -> Matrix8 {
        let B = Matrix8::from_fn(|_, _| rnd(seed));
        B * B.transpose() + Matrix8::identity() * 0.1
    }

    fn rnd(seed: &mut u64) -> f64 {
        *seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (*seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    }

    fn rel(a: &Matrix8, b: &Matrix8) -> f64 {
        (a - b).abs().max() / b.abs().max()
    }

    #[test]
    fn the_structured_propagation_is_the_dense_product() {
        // A Jacobian with the EKF's pattern: the velocities in rows U and Y, a full row DU.
        let mut seed = 12345u64;
        for _ in 0..20 {
            let P = random_spd(&mut seed);
            let T = rnd(&mut seed).abs() * 0.1 + 1e-3;
            let f: [f64; 8] = std::array::from_fn(|_| rnd(&mut seed) * 0.1);
            let mut F = Matrix8::zeros();
            F[(U, DU)] = T;
            F[(Y, DY)] = T;
            for j in 0..8 {
                F[(DU, j)] = f[j];
            }
            let Phi = Matrix8::identity() + F + F * F * 0.5;
            let dense = Phi * P * Phi.transpose();
            let mut fast = P;
            Transition::new(T, f).propagate(&mut fast);
            assert!(
                rel(&fast, &dense) < 1e-14,
                "relative difference {:e}",
                rel(&fast, &dense)
            );
            assert_eq!(fast, fast.transpose(), "exactly symmetric");
        }
    }

    #[test]
    fn the_expanded_joseph_form_is_the_dense_one() {
        let mut seed = 777u64;
        for trial in 0..20 {
            let P = random_spd(&mut seed);
            // The accelerometer's pattern, or the scale's single 1.
            let (h, nz): ([f64; 8], &[usize]) = if trial % 2 == 0 {
                let mut h = [0.0; 8];
                for j in [0, 1, 2, 3, 4, 5] {
                    h[j] = rnd(&mut seed) * 10.0;
                }
                (h, &[0, 1, 2, 3, 4, 5])
            } else {
                ([1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], &[0])
            };
            let hv = SMatrix::<f64, 1, 8>::from_row_slice(&h);
            let r = rnd(&mut seed).abs() + 1e-3;
            let ph = times_row(&P, &h, nz);
            let ph_dense = P * hv.transpose();
            assert!((0..8).all(|i| (ph[i] - ph_dense[i]).abs() <= 1e-14 * ph_dense.abs().max()));
            let s = (hv * ph_dense)[0] + r;
            // The optimal gain, the parameters' components held at zero every fourth trial.
            let mut k = ph_dense / s;
            if trial % 4 == 1 {
                for i in 4..8 {
                    k[i] = 0.0;
                }
            }
            // `Pe`: another covariance, the same gain (not its own optimal one); `Pd`: a
            // third, no measurement noise in it.
            let Pe = random_spd(&mut seed);
            let peh = times_row(&Pe, &h, nz);
            let se = (hv * Pe * hv.transpose())[0] + r;
            let Pd = random_spd(&mut seed);
            let pdh = times_row(&Pd, &h, nz);
            let sd = (hv * Pd * hv.transpose())[0];
            let I = Matrix8::identity();
            let joseph_dense = |C: &Matrix8, r: f64| {
                (I - k * hv) * C * (I - k * hv).transpose() + k * k.transpose() * r
            };
            let (dense, dense_e, dense_d) = (
                joseph_dense(&P, r),
                joseph_dense(&Pe, r),
                joseph_dense(&Pd, 0.0),
            );
            let (mut fast, mut fast_e, mut fast_d) = (P, Pe, Pd);
            let k: [f64; 8] = k.as_slice().try_into().unwrap();
            joseph_three(
                &mut fast,
                (&ph, s),
                &mut fast_e,
                (&peh, se),
                &mut fast_d,
                (&pdh, sd),
                &k,
            );
            for (fast, dense) in [(&fast, &dense), (&fast_e, &dense_e), (&fast_d, &dense_d)] {
                let err = rel(fast, dense);
                assert!(err < 1e-12, "relative difference {err:e}");
                assert_eq!(fast, &fast.transpose(), "exactly symmetric");
            }
        }
    }
}
