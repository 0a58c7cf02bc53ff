//! The request bodies of `/v1`.

use crate::model::ModalParams;
use crate::service::error::ApiError;
use serde::{Deserialize, Serialize};

/// Initial parameters on the wire.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InitialWire {
    /// Natural frequency [Hz] (or `wn_rad_s`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fn_hz: Option<f64>,
    /// Natural frequency [rad/s] (or `fn_hz`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub wn_rad_s: Option<f64>,
    /// Damping ratio.
    pub xi: f64,
    /// Slide mass [kg].
    pub m1_kg: f64,
    /// Mass ratio.
    pub mu: f64,
}

impl InitialWire {
    /// The parameters, validated (400 `bad_request` naming the field otherwise).
    pub fn params(&self) -> Result<ModalParams, ApiError> {
        let wn = match (self.fn_hz, self.wn_rad_s) {
            (Some(f), None) => 2.0 * std::f64::consts::PI * f,
            (None, Some(w)) => w,
            _ => {
                return Err(ApiError::bad_request(
                    "initial: give exactly one of fn_hz, wn_rad_s",
                ));
            }
        };
        ModalParams::new(wn, self.xi, self.m1_kg, self.mu)
            .map_err(|e| ApiError::bad_request(format!("initial.{e}")))
    }
}

/// `POST /v1/axes`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CreateAxis {
    /// Axis id: 1 to 64 characters from `[A-Za-z0-9_.-]`.
    pub id: String,
    /// Sample period [s].
    pub sample_period_s: f64,
    /// Initial parameters (default: 50 Hz, 0.05, 100 kg, 0.5, a generic guess).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub initial: Option<InitialWire>,
    /// Identifiers to run (default both).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub identifiers: Option<Vec<String>>,
    /// What the identifiers should know of the sensors (default: ideal bandwidth).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sensors: Option<SensorsWire>,
    /// The column mapping of this axis's CSV bodies (the `--columns` syntax,
    /// `t=t_s,u=qm_m,f=vir_V*35.15`), used where a request sends no `X-Flexid-Columns`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub columns: Option<String>,
    /// What the EKF should know of the drive (default: the force linear between samples).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub drive: Option<DriveWire>,
}

/// The drive of an axis, as far as the identifiers model it.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DriveWire {
    /// The current loop as a first-order lag [s]: the force's shape between two samples,
    /// which the EKF integrates and the RLS filters (at 1 kHz it decides the damping and
    /// the masses).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub current_loop_time_constant_s: Option<f64>,
}

/// The sensors of an axis, as far as the identifiers model them.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorsWire {
    /// The accelerometer's first-order bandwidth [Hz]: the EKF and the RLS match its lag.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub acc_bandwidth_hz: Option<f64>,
    /// The accelerometer's noise, standard deviation per sample [m/s²] (left out: read off
    /// the axis's first second of samples).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub acc_noise_m_s2: Option<f64>,
    /// The linear scale's resolution [m] (left out: read off the first second).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scale_resolution_m: Option<f64>,
    /// The motor force's noise, standard deviation per sample [N] (left out: 1 N).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub force_noise_n: Option<f64>,
}

/// `POST /v1/axes/{id}/simulate`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimulateRequest {
    /// A built-in scenario name.
    pub scenario: String,
    /// Simulated seconds per real second (default 1: real time).
    #[serde(default = "one")]
    pub speed: f64,
    /// How long to run [simulated s] (default: the scenario's duration; with `loop`, forever).
    #[serde(default)]
    pub duration_s: Option<f64>,
    /// Keep going past the scenario's end (a repeating scenario keeps moving).
    #[serde(default, rename = "loop")]
    pub looped: bool,
    /// Noise seed (default: the scenario's).
    #[serde(default)]
    pub seed: Option<u64>,
}

fn one() -> f64 {
    1.0
}
