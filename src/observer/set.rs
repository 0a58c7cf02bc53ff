//! The immutable set of observer matrices `{params, T, Q, R, G, H, C, K_I}` that the
//! running observer uses, and how it is designed from the modal parameters.
#![allow(non_snake_case)]

use crate::lti::discretise::{DiscretiseError, zoh};
use crate::lti::linalg::{eigenvalues, solve, spectral_radius};
use crate::lti::place::place_observer;
use crate::lti::riccati::{GainError, solve_dare};
use crate::model::{ModalParams, ParamError};
use crate::sensors::SensorNoise;
use nalgebra::{Complex, Matrix2, Matrix2x4, Matrix4, Matrix4x2, RowVector4};

// `SensorNoise` lives on the ground floor (`crate::sensors`); what the observer makes of
// it, its `Q, R`, is here.
impl SensorNoise {
    /// The default noise covariances for the equation (3) observer.
    ///
    /// Math note: the inputs `v = [F, y''_meas]` are measured with noise
    /// `Σv = diag(σF² + σd², σa²)` (`σd`: the unmodelled slide forces), which enters the
    /// state through the held-input matrix:
    /// `Q = H Σv Hᵀ`. The outputs `z = [u, y'']` are the scale, whose quantisation is a
    /// uniform error of variance `q²/12`, and the accelerometer: `R = diag(q²/12, σa²)`.
    /// The accelerometer appears twice (input and output); the cross-correlation this
    /// creates is neglected.
    pub fn covariances(&self, H: &Matrix4x2<f64>) -> (Matrix4<f64>, Matrix2<f64>) {
        let sv = Matrix2::new(
            self.force_noise_n.powi(2) + self.unmodelled_force_n.powi(2),
            0.0,
            0.0,
            self.acc_noise_m_s2.powi(2),
        );
        let Q = H * sv * H.transpose();
        let Q = (Q + Q.transpose()) * 0.5;
        let R = Matrix2::new(
            self.scale_resolution_m.powi(2) / 12.0,
            0.0,
            0.0,
            self.acc_noise_m_s2.powi(2),
        );
        (Q, R)
    }
}

/// How the observer gain `K_I` is chosen.
#[derive(Debug, Clone, PartialEq)]
pub enum GainDesign {
    /// Steady-state Kalman gain for the noise figures (`Q, R` from [`SensorNoise`]).
    Kalman(SensorNoise),
    /// Steady-state Kalman gain for explicit covariances.
    KalmanQR {
        /// Process noise (4x4, positive semi-definite).
        Q: Matrix4<f64>,
        /// Measurement noise (2x2, positive definite).
        R: Matrix2<f64>,
    },
    /// Poles of `G - K_I C` placed at `exp(s T)` for the given continuous poles [rad/s]
    /// (conjugate pairs), correcting from the scale only (the accelerometer column of
    /// `K_I` is zero).
    Poles([Complex<f64>; 4]),
}

impl Default for GainDesign {
    fn default() -> Self {
        Self::Kalman(SensorNoise::default())
    }
}

/// Why an observer set could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ObserverError {
    /// A sensor figure is not acceptable.
    #[error(transparent)]
    Param(#[from] ParamError),
    /// Discretisation failed.
    #[error(transparent)]
    Discretise(#[from] DiscretiseError),
    /// No gain could be computed.
    #[error(transparent)]
    Gain(#[from] GainError),
}

/// Everything the running observer needs, computed once and never changed.
#[derive(Debug, Clone, PartialEq)]
pub struct ObserverSet {
    /// Version: 0 for a set not yet published; the publisher numbers them 1, 2, ...
    pub version: u64,
    /// The modal parameters the matrices come from.
    pub params: ModalParams,
    /// Sample period `T` [s].
    pub period_s: f64,
    /// Process noise behind `K_I` (zero for pole placement).
    pub Q: Matrix4<f64>,
    /// Measurement noise behind `K_I` (zero for pole placement).
    pub R: Matrix2<f64>,
    /// State transition `G = exp(A T)`.
    pub G: Matrix4<f64>,
    /// Input matrix (zero-order hold).
    pub H: Matrix4x2<f64>,
    /// Output matrix.
    pub C: Matrix2x4<f64>,
    /// Predictor gain `K_I` of equation (6).
    pub K: Matrix4x2<f64>,
    /// Filter gain `Kf` (`K_I = G Kf`): the estimate at `k` given `z(k)`.
    pub Kf: Matrix4x2<f64>,
    /// Eigenvalues of `G - K_I C` (the observer poles, z-plane).
    pub poles: [Complex<f64>; 4],
}

impl ObserverSet {
    /// Discretises equation (3) for `params` at period `T` and designs the gain.
    pub fn design(params: ModalParams, T: f64, gain: &GainDesign) -> Result<Self, ObserverError> {
        let m = params.continuous();
        let (G, H) = zoh(&m.A, &m.B, T)?;
        let C = m.C;
        let (Q, R, K, Kf) = match gain {
            GainDesign::Kalman(noise) => {
                noise.validate()?;
                let (Q, R) = noise.covariances(&H);
                let d = solve_dare(&G, &C, &Q, &R)?;
                (Q, R, d.K, d.Kf)
            }
            GainDesign::KalmanQR { Q, R } => {
                let d = solve_dare(&G, &C, Q, R)?;
                (*Q, *R, d.K, d.Kf)
            }
            GainDesign::Poles(poles_s) => {
                let z = poles_s.map(|s| (s * T).exp());
                let c: RowVector4<f64> = C.row(0).into_owned();
                let k = place_observer(&G, &c, &z, T)?;
                let mut K = Matrix4x2::zeros();
                K.set_column(0, &k);
                let Kf = solve(&G, &K).ok_or(GainError::NonFinite)?;
                (Matrix4::zeros(), Matrix2::zeros(), K, Kf)
            }
        };
        let closed = G - K * C;
        let eig = eigenvalues(&closed);
        let poles = [eig[0], eig[1], eig[2], eig[3]];
        let radius = spectral_radius(&closed);
        if !(radius < 1.0) {
            return Err(GainError::NotStabilising {
                spectral_radius: radius,
                residual: 0.0,
            }
            .into());
        }
        Ok(Self {
            version: 0,
            params,
            period_s: T,
            Q,
            R,
            G,
            H,
            C,
            K,
            Kf,
            poles,
        })
    }
}
