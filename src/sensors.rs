//! The sensor figures of an axis: what the observer's `Q, R` and the identifiers' noise
//! models are computed from. A plain value on the ground floor, shared by `observer` and
//! `ident` so that neither imports the other.

use crate::model::{ParamError, check_non_negative, check_positive};

mod measured;
pub use measured::{Measured, measure};

/// The sensor figures the default `Q, R` are computed from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorNoise {
    /// Accelerometer noise, standard deviation per sample [m/s²] (default 0.1).
    pub acc_noise_m_s2: f64,
    /// Motor-force noise, standard deviation per sample [N] (default 1).
    pub force_noise_n: f64,
    /// Linear-scale resolution (quantisation step) [m] (default 5 nm).
    pub scale_resolution_m: f64,
    /// Forces on the slide that the model leaves out (friction, cogging, force ripple),
    /// standard deviation per sample [N] (default 2). They enter like force noise. The
    /// default is a compromise, measured in `BENCHMARKS.md`: smaller trusts the force
    /// model more (quieter, sees more static deflection, more sensitive to `M1`, `M2`).
    pub unmodelled_force_n: f64,
    /// The accelerometer's bandwidth, a first-order low-pass [Hz] (`None`: far above the
    /// resonance). Given, the identifiers pass the scale and the force through the same
    /// lag ([`crate::ident::lag`]).
    pub acc_bandwidth_hz: Option<f64>,
}

impl Default for SensorNoise {
    fn default() -> Self {
        Self {
            acc_noise_m_s2: 0.1,
            force_noise_n: 1.0,
            scale_resolution_m: 5e-9,
            unmodelled_force_n: 2.0,
            acc_bandwidth_hz: None,
        }
    }
}

impl SensorNoise {
    /// Checks the figures: finite, the force noise `>= 0`, the accelerometer noise and
    /// the scale resolution `> 0` (they make `R` definite).
    pub fn validate(&self) -> Result<(), ParamError> {
        check_positive("acc_noise_m_s2", self.acc_noise_m_s2)?;
        check_non_negative("force_noise_n", self.force_noise_n)?;
        check_non_negative("unmodelled_force_n", self.unmodelled_force_n)?;
        check_positive("scale_resolution_m", self.scale_resolution_m)?;
        if let Some(hz) = self.acc_bandwidth_hz {
            check_positive("acc_bandwidth_hz", hz)?;
        }
        Ok(())
    }
}
