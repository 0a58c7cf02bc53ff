//! The imperfections of a working machine, as scenario data: Stribeck friction, a second
//! structural mode, lost samples, and the force of a cutting process (`TcpForce::Machining`
//! lives with the other TCP forces in `scenario/types.rs`; its checks are here).
//!
//! Each type is plain serde data like the rest of a [`Scenario`](super::Scenario); the
//! checks name the offending field.

use super::scenario::ScenarioError;
use crate::model::{ParamError, check_damping_ratio, check_non_negative, check_positive};
use serde::{Deserialize, Serialize};

/// The Stribeck rise of the friction at low speed: the force needed to break the slide
/// loose (`static_n`) is above the Coulomb level and falls to it as the speed grows,
/// `Fc + (Fs - Fc) exp(-(v / vs)²)`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Stribeck {
    /// Break-away (static) friction `Fs` [N], at least the Coulomb level.
    pub static_n: f64,
    /// Stribeck velocity `vs` [m/s]: the speed over which the friction falls to Coulomb.
    pub velocity_m_s: f64,
}

/// A second structural mode: a third mass `M3 = mass_ratio M2` hanging on the TCP mass
/// through its own spring and damper (a tool holder, a spindle in its housing). Its own
/// frequency on that spring is `sqrt(K3 / M3) = frequency_ratio wn0`, `wn0` the first
/// spring's `2π plant.fn_hz`; `C3 = 2 xi sqrt(K3 M3)`. The spring does not change along
/// the travel. The sensors and the TCP force stay on `M2`.
///
/// The truth ([`Truth`](super::Truth)) then gives the first mode as the equivalent
/// two-mass axis that keeps the slide mass, the total mass and the first resonance with its
/// modal damping: `M1' = M1`, `mu' = (M2 + M3)/M1`, `wn' = w1 / sqrt(1 + mu')`,
/// `xi' = z1 / sqrt(1 + mu')`. Here `w1² < w2²` are the roots of the free-free chain's
/// `M1 M2 M3 λ² - (K M3 (M1+M2) + K3 M1 (M2+M3)) λ + K K3 (M1+M2+M3) = 0` and
/// `z1 = φᵀCφ / (2 w1 φᵀMφ)` with the undamped first shape
/// `φ = (1, 1 - w1² M1/K, K3 φ2 / (K3 - w1² M3))` (light damping). For `M3 -> 0` these are
/// the two-mass `wn, xi, M1, mu` (a two-mass resonance is `wn sqrt(1 + mu)` with damping
/// `xi sqrt(1 + mu)`). `Truth::second_mode_rad_s` is `w2`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SecondMode {
    /// `M3 / M2`.
    pub mass_ratio: f64,
    /// `sqrt(K3 / M3)` over `2π plant.fn_hz` (above 1).
    pub frequency_ratio: f64,
    /// Damping ratio of the third mass on its spring.
    pub xi: f64,
}

/// Samples lost on the way to the recording (acquisition, a field bus). The plant and the
/// controller run on; only the simulator's output records skip the lost samples, whose
/// time stamps keep their true `k T`. The pattern is drawn from its own seeded generator
/// (derived from `scenario.seed`), so the sensor noise of the kept samples is what it
/// would be without losses.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Dropouts {
    /// Fraction of the samples lost independently at random (0.02: 2 %).
    pub fraction: f64,
    /// Number of longer gaps, placed at random in the middle 80 % of the run.
    #[serde(default)]
    pub gaps: u32,
    /// Length of each gap [s].
    #[serde(default)]
    pub gap_s: f64,
}

pub(crate) fn check_stribeck(s: &Stribeck, coulomb_n: f64) -> Result<(), ScenarioError> {
    check_positive("plant.friction.stribeck.velocity_m_s", s.velocity_m_s)?;
    check_non_negative("plant.friction.stribeck.static_n", s.static_n)?;
    if s.static_n < coulomb_n {
        return Err(ParamError::new(
            "plant.friction.stribeck.static_n",
            s.static_n,
            "must be >= plant.friction.coulomb_n",
        )
        .into());
    }
    Ok(())
}

pub(crate) fn check_second_mode(m: &SecondMode) -> Result<(), ScenarioError> {
    check_positive("plant.second_mode.mass_ratio", m.mass_ratio)?;
    check_positive("plant.second_mode.frequency_ratio", m.frequency_ratio)?;
    if m.frequency_ratio <= 1.0 {
        return Err(ParamError::new(
            "plant.second_mode.frequency_ratio",
            m.frequency_ratio,
            "must be > 1 (the second mode lies above the first)",
        )
        .into());
    }
    check_damping_ratio("plant.second_mode.xi", m.xi)?;
    Ok(())
}

pub(crate) fn check_dropouts(d: &Dropouts) -> Result<(), ScenarioError> {
    check_non_negative("sensors.dropouts.fraction", d.fraction)?;
    if d.fraction >= 0.5 {
        return Err(
            ParamError::new("sensors.dropouts.fraction", d.fraction, "must be < 0.5").into(),
        );
    }
    if d.gaps > 1000 {
        return Err(
            ParamError::new("sensors.dropouts.gaps", d.gaps as f64, "must be <= 1000").into(),
        );
    }
    check_non_negative("sensors.dropouts.gap_s", d.gap_s)?;
    Ok(())
}

/// The checks of `TcpForce::Machining`, `field` naming its fields.
#[allow(clippy::too_many_arguments)]
pub(crate) fn check_machining(
    field: &dyn Fn(&str) -> String,
    start_s: f64,
    duration_s: f64,
    ramp_s: f64,
    mean_n: f64,
    tooth_hz: f64,
    harmonics_n: &[f64; 3],
    broadband_rms_n: f64,
    broadband_hz: f64,
) -> Result<(), ScenarioError> {
    check_non_negative(&field("start_s"), start_s)?;
    check_positive(&field("duration_s"), duration_s)?;
    check_non_negative(&field("ramp_s"), ramp_s)?;
    if 2.0 * ramp_s > duration_s {
        return Err(ParamError::new(
            field("ramp_s"),
            ramp_s,
            "must be at most half of duration_s (ramp in and out)",
        )
        .into());
    }
    if !mean_n.is_finite() {
        return Err(ParamError::new(field("mean_n"), mean_n, "must be finite").into());
    }
    check_positive(&field("tooth_hz"), tooth_hz)?;
    for (i, a) in harmonics_n.iter().enumerate() {
        if !a.is_finite() {
            return Err(
                ParamError::new(field(&format!("harmonics_n[{i}]")), *a, "must be finite").into(),
            );
        }
    }
    check_non_negative(&field("broadband_rms_n"), broadband_rms_n)?;
    check_positive(&field("broadband_hz"), broadband_hz)?;
    Ok(())
}
