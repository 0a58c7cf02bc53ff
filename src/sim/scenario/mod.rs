//! Scenario descriptions: what the simulated axis is, what it does and how it is measured.
//!
//! A [`Scenario`] is plain data (serde, TOML or JSON). [`Scenario::validate`] checks every
//! value once and names the offending field; the simulator only ever runs validated
//! scenarios.
//!
//! `mod.rs` holds [`Scenario`], its error and the loading (the one place in the numerics
//! that reads a file); `types.rs` the parts (plant, drive, sensors, controller,
//! set-point, excitation, TCP forces); `check.rs` the validation.

mod check;
mod types;

use std::path::Path;

pub use super::working::{Dropouts, SecondMode, Stribeck};
pub use types::{
    Change, ControllerConfig, DampingLaw, DriveConfig, Excitation, Friction, PlantConfig, Segment,
    SensorConfig, SetpointConfig, StiffnessProfile, TcpForce,
};

use crate::model::ParamError;
use serde::{Deserialize, Serialize};

/// Why a scenario could not be loaded or run.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ScenarioError {
    /// A value is not acceptable; `field` is its path in the scenario (`plant.xi`).
    #[error("invalid scenario: {0}")]
    Invalid(#[from] ParamError),
    /// A structural problem that is not a single number.
    #[error("invalid scenario: {field}: {reason}")]
    Inconsistent {
        /// The path of the field.
        field: String,
        /// What is wrong.
        reason: String,
    },
    /// The name is neither a built-in scenario nor an existing file.
    #[error("unknown scenario '{name}': not a built-in one ({known}) and not a file")]
    Unknown {
        /// What was asked for.
        name: String,
        /// The built-in names, comma separated.
        known: String,
    },
    /// The file could not be read.
    #[error("cannot read scenario file {path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The cause.
        source: std::io::Error,
    },
    /// The file is not a valid TOML or JSON scenario.
    #[error("cannot parse scenario file {path}: {message}")]
    Parse {
        /// The file.
        path: String,
        /// The parser's message (it names the field).
        message: String,
    },
}

/// A complete simulated experiment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Short name.
    pub name: String,
    /// One line saying what it shows.
    #[serde(default)]
    pub description: String,
    /// Length of the run [s].
    pub duration_s: f64,
    /// Sensor sample period `T` [s] (default 100 µs).
    #[serde(default = "default_period")]
    pub sample_period_s: f64,
    /// Integration steps per sample (fixed-step RK4; default 2: with `wr T <= 0.05`
    /// the TCP trace is then within 1e-8 of its range of the exact solution).
    #[serde(default = "default_substeps")]
    pub substeps: u32,
    /// Seed of every noise source.
    #[serde(default)]
    pub seed: u64,
    /// The mechanics.
    pub plant: PlantConfig,
    /// Amplifier / current loop.
    #[serde(default)]
    pub drive: DriveConfig,
    /// The sensors.
    #[serde(default)]
    pub sensors: SensorConfig,
    /// Cascade controller; absent means open loop (force = excitation only).
    #[serde(default)]
    pub controller: Option<ControllerConfig>,
    /// Position set-point sequence.
    #[serde(default)]
    pub setpoint: SetpointConfig,
    /// Excitation signals added to the force command.
    #[serde(default)]
    pub excitation: Vec<Excitation>,
    /// External forces on the TCP.
    #[serde(default)]
    pub tcp_forces: Vec<TcpForce>,
    /// Initial deflection `y - u` [m] (both masses at rest).
    #[serde(default)]
    pub initial_deflection_m: f64,
}

fn default_period() -> f64 {
    1e-4
}
fn default_substeps() -> u32 {
    2
}
impl Scenario {
    /// Loads a scenario from a `.toml` or `.json` file (by extension; TOML otherwise)
    /// and validates it.
    pub fn from_path(path: &Path) -> Result<Self, ScenarioError> {
        let shown = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::Io {
            path: shown.clone(),
            source,
        })?;
        let is_json = path
            .extension()
            .is_some_and(|e| e.eq_ignore_ascii_case("json"));
        let scenario: Scenario = if is_json {
            serde_json::from_str(&text).map_err(|e| ScenarioError::Parse {
                path: shown.clone(),
                message: e.to_string(),
            })?
        } else {
            toml::from_str(&text).map_err(|e| ScenarioError::Parse {
                path: shown.clone(),
                message: e.to_string(),
            })?
        };
        scenario.validate()?;
        Ok(scenario)
    }

    /// A built-in scenario by name, or a scenario file.
    pub fn resolve(name_or_path: &str) -> Result<Self, ScenarioError> {
        if let Some(s) = super::builtin::by_name(name_or_path) {
            return Ok(s);
        }
        let path = Path::new(name_or_path);
        if path.is_file() {
            return Self::from_path(path);
        }
        Err(ScenarioError::Unknown {
            name: name_or_path.to_string(),
            known: super::builtin::all_names().collect::<Vec<_>>().join(", "),
        })
    }
}
