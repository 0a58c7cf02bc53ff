//! The parts of a scenario: the plant and how it changes, the drive, the sensors, the
//! controller, the set-point, the excitation and the TCP forces (plain serde data; checked
//! in `check.rs`).

use super::{Dropouts, SecondMode, Stribeck};
use serde::{Deserialize, Serialize};

/// The two-mass mechanics and how they change along the travel and over time.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlantConfig {
    /// Slide mass `M1` [kg].
    pub m1_kg: f64,
    /// Mass ratio `mu = M2/M1` (before any load change).
    pub mu: f64,
    /// Natural frequency `fn = wn/2π` at the start of the travel [Hz].
    pub fn_hz: f64,
    /// Damping ratio at the start of the travel.
    pub xi: f64,
    /// The travel `[min, max]` [m]; the profile's normalised position is
    /// `s = (u - min) / (max - min)`, clamped to `[0, 1]`.
    #[serde(default = "default_travel")]
    pub travel_m: [f64; 2],
    /// How the stiffness depends on the slide position.
    #[serde(default)]
    pub profile: StiffnessProfile,
    /// How the damping follows the stiffness along the travel.
    #[serde(default)]
    pub damping: DampingLaw,
    /// Slide friction (none by default).
    #[serde(default)]
    pub friction: Option<Friction>,
    /// Changes over time: load steps, ageing.
    #[serde(default)]
    pub changes: Vec<Change>,
    /// A second structural mode above the first (absent: two masses).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub second_mode: Option<SecondMode>,
    /// A white force on the slide [N, standard deviation], drawn per sample and held over
    /// it, that no identifier models (drive ripple, guideway forces): the unmodelled slide
    /// force of `docs/model.md` §7.4. None by default.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub slide_force_noise_n: f64,
}

fn is_zero(v: &f64) -> bool {
    *v == 0.0
}

fn default_travel() -> [f64; 2] {
    [0.0, 0.8]
}

/// Stiffness against normalised slide position `s` in `[0, 1]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum StiffnessProfile {
    /// The same stiffness everywhere.
    #[default]
    Constant,
    /// `fn` linear from `plant.fn_hz` at `s = 0` to `fn_end_hz` at `s = 1`.
    LinearFn {
        /// `fn` at the end of the travel [Hz].
        fn_end_hz: f64,
    },
    /// A cantilever whose free length grows with the position: `K ∝ 1/(1 + a s)^3`.
    Cantilever {
        /// Growth of the free length over the travel.
        a: f64,
    },
    /// `fn` interpolated linearly in a table of `[position_m, fn_hz]` points (sorted by
    /// position, held constant beyond the ends). `plant.fn_hz` is only the reference for
    /// damping.
    Table {
        /// `[position_m, fn_hz]` pairs.
        points: Vec<[f64; 2]>,
    },
}

/// How the damping coefficient `C` follows the stiffness along the travel.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum DampingLaw {
    /// `C = 2 xi sqrt(K M2)`: the damping ratio stays `plant.xi` along the travel.
    #[default]
    ConstantRatio,
    /// `C` stays at its value at `s = 0`: the damping ratio falls where the axis stiffens.
    ConstantCoefficient,
}

/// Slide friction: viscous plus a smoothed Coulomb term `Fc tanh(u' / v_s)`, with an
/// optional Stribeck rise at low speed (then `(Fc + (Fs - Fc) exp(-(u'/vs)²)) tanh(u' / v_s)`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Friction {
    /// Viscous coefficient [N s/m].
    pub viscous_n_s_per_m: f64,
    /// Coulomb level [N].
    pub coulomb_n: f64,
    /// Velocity over which the Coulomb term changes sign [m/s].
    #[serde(default = "default_friction_smoothing")]
    pub smoothing_m_per_s: f64,
    /// Break-away friction above the Coulomb level at low speed (absent: none).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stribeck: Option<Stribeck>,
}

fn default_friction_smoothing() -> f64 {
    1e-3
}

/// A change of the mechanics over time (applied at sample boundaries).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Change {
    /// `M2` multiplied by `m2_factor` from `t_s` on (a load clamped to the headstock).
    LoadStep {
        /// When [s].
        t_s: f64,
        /// Factor on `M2` (1.3 = +30 %).
        m2_factor: f64,
    },
    /// Stiffness drifting linearly from `start_s`: `K` times `1 + rate (t - start)`,
    /// never below 10 % of its initial value (ageing, compressed in time).
    Ageing {
        /// When the drift starts [s].
        start_s: f64,
        /// Relative stiffness change per second (negative: softening).
        stiffness_rate_per_s: f64,
    },
}

/// The current loop and amplifier.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DriveConfig {
    /// Time constant of the current loop, a first-order lag [s] (0: ideal).
    pub current_loop_time_constant_s: f64,
    /// Limit on the force command [N].
    pub force_limit_n: f64,
}

impl Default for DriveConfig {
    fn default() -> Self {
        Self {
            current_loop_time_constant_s: 2e-4,
            force_limit_n: 5000.0,
        }
    }
}

/// The sensors and their imperfections. All noise is white, Gaussian, seeded.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorConfig {
    /// Linear-scale quantisation step [m] (0: none).
    pub scale_resolution_m: f64,
    /// Linear-scale noise, standard deviation [m].
    pub scale_noise_m: f64,
    /// Accelerometer noise, standard deviation per sample [m/s²].
    pub acc_noise_m_s2: f64,
    /// Accelerometer bias [m/s²].
    pub acc_bias_m_s2: f64,
    /// Accelerometer bandwidth, a first-order low-pass [Hz] (absent: ideal).
    pub acc_bandwidth_hz: Option<f64>,
    /// Motor-force noise, standard deviation [N].
    pub force_noise_n: f64,
    /// TCP reference encoder quantisation step [m] (0: none).
    pub tcp_encoder_resolution_m: f64,
    /// TCP reference encoder noise, standard deviation [m].
    pub tcp_encoder_noise_m: f64,
    /// Samples lost before the recording (absent: none).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub dropouts: Option<Dropouts>,
}

impl Default for SensorConfig {
    fn default() -> Self {
        Self {
            scale_resolution_m: 5e-9,
            scale_noise_m: 0.0,
            acc_noise_m_s2: 0.1,
            acc_bias_m_s2: 0.0,
            acc_bandwidth_hz: None,
            force_noise_n: 1.0,
            tcp_encoder_resolution_m: 5e-9,
            tcp_encoder_noise_m: 0.0,
            dropouts: None,
        }
    }
}

impl SensorConfig {
    /// Ideal sensors: no noise, no quantisation, no bias, no bandwidth limit.
    pub fn ideal() -> Self {
        Self {
            scale_resolution_m: 0.0,
            scale_noise_m: 0.0,
            acc_noise_m_s2: 0.0,
            acc_bias_m_s2: 0.0,
            acc_bandwidth_hz: None,
            force_noise_n: 0.0,
            tcp_encoder_resolution_m: 0.0,
            tcp_encoder_noise_m: 0.0,
            dropouts: None,
        }
    }
}

/// The cascade controller: position P, velocity PI on the scale, feed-forward.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControllerConfig {
    /// Position-loop gain `Kv` [1/s].
    pub position_gain_per_s: f64,
    /// Velocity-loop proportional gain `Kp` [N s/m].
    pub velocity_gain_n_s_per_m: f64,
    /// Velocity-loop integral time `Ti` [s].
    pub velocity_integral_time_s: f64,
    /// Velocity feed-forward factor (1: full).
    pub velocity_feedforward: f64,
    /// Acceleration feed-forward mass [kg] (typically `M1 + M2`).
    pub acceleration_feedforward_kg: f64,
    /// Acceleration feedback gain `Ka` [kg], applied to whatever acceleration the
    /// feedback source gives (none with the plain scale feedback).
    pub acceleration_feedback_kg: f64,
}

impl Default for ControllerConfig {
    fn default() -> Self {
        Self {
            position_gain_per_s: 40.0,
            velocity_gain_n_s_per_m: 8000.0,
            velocity_integral_time_s: 0.03,
            velocity_feedforward: 1.0,
            acceleration_feedforward_kg: 80.0,
            acceleration_feedback_kg: 0.0,
        }
    }
}

/// A position set-point sequence, starting at `start_m`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct SetpointConfig {
    /// Where the slide starts [m].
    #[serde(default)]
    pub start_m: f64,
    /// Played in order; after the last the set-point holds.
    #[serde(default)]
    pub segments: Vec<Segment>,
    /// Play the sequence again and again (it must end at `start_m`).
    #[serde(default)]
    pub repeat: bool,
}

/// One piece of a set-point sequence.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Segment {
    /// Hold the position.
    Dwell {
        /// How long [s].
        duration_s: f64,
    },
    /// Jump to a position (an ideal step).
    Step {
        /// Target [m].
        to_m: f64,
    },
    /// A point-to-point move: trapezoidal velocity, or jerk-limited when `max_jerk_m_s3`
    /// is given (the trapezoid through a moving average of length `max_acc / max_jerk`).
    Move {
        /// Target [m].
        to_m: f64,
        /// Velocity limit [m/s].
        max_velocity_m_s: f64,
        /// Acceleration limit [m/s²].
        max_acceleration_m_s2: f64,
        /// Jerk limit [m/s³] (absent: trapezoidal).
        #[serde(default)]
        max_jerk_m_s3: Option<f64>,
    },
}

/// An excitation signal added to the force command during `[start_s, start_s + duration_s)`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Excitation {
    /// Pseudo-random binary sequence `±amplitude_n` from a maximal-length shift register.
    Prbs {
        /// Level [N].
        amplitude_n: f64,
        /// Length of one bit [s] (rounded to whole samples, at least one).
        bit_period_s: f64,
        /// Shift-register length (2..=31; default 15).
        #[serde(default = "default_prbs_order")]
        order: u32,
        /// Start [s].
        #[serde(default)]
        start_s: f64,
        /// Length [s] (absent: to the end of the run).
        #[serde(default)]
        duration_s: Option<f64>,
    },
    /// Sine sweep from `f_start_hz` to `f_end_hz`, linear or logarithmic in frequency.
    Sweep {
        /// Amplitude [N].
        amplitude_n: f64,
        /// Start frequency [Hz].
        f_start_hz: f64,
        /// End frequency [Hz].
        f_end_hz: f64,
        /// Start [s].
        #[serde(default)]
        start_s: f64,
        /// Length of the sweep [s].
        duration_s: f64,
        /// Logarithmic (exponential) sweep instead of linear.
        #[serde(default)]
        logarithmic: bool,
    },
    /// Sum of `lines` sines evenly spaced over `[f_min_hz, f_max_hz]`, Schroeder phases
    /// (low crest factor), total RMS `rms_n`.
    Multisine {
        /// Total RMS [N].
        rms_n: f64,
        /// Lowest line [Hz].
        f_min_hz: f64,
        /// Highest line [Hz].
        f_max_hz: f64,
        /// Number of lines.
        lines: u32,
        /// Start [s].
        #[serde(default)]
        start_s: f64,
        /// Length [s] (absent: to the end of the run).
        #[serde(default)]
        duration_s: Option<f64>,
    },
}

fn default_prbs_order() -> u32 {
    15
}

/// An external force on the TCP (the disturbance `P` of `docs/model.md` §1).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum TcpForce {
    /// A half-sine impact (a hammer blow).
    Impact {
        /// When it starts [s].
        t_s: f64,
        /// Peak force [N].
        peak_n: f64,
        /// Length of the pulse [s].
        duration_s: f64,
    },
    /// A constant force from `t_s` on.
    Step {
        /// When [s].
        t_s: f64,
        /// Level [N].
        force_n: f64,
    },
    /// A periodic cutting force `mean + amplitude sin(2π f t)` during a window.
    Cutting {
        /// Start [s].
        start_s: f64,
        /// Length [s].
        duration_s: f64,
        /// Mean force [N].
        mean_n: f64,
        /// Amplitude of the tooth-passing component [N].
        amplitude_n: f64,
        /// Tooth-passing frequency [Hz].
        frequency_hz: f64,
    },
    /// Milling while feeding: a mean force, the tooth-passing fundamental and two
    /// harmonics, and a broadband part (white noise through a first-order low-pass at
    /// `broadband_hz`, RMS `broadband_rms_n`, drawn once per sample after the sensor noise
    /// and held over the sample). The cutter engages and disengages over `ramp_s` (a
    /// raised cosine on the whole force) at both ends of the window.
    Machining {
        /// Start of the engagement [s].
        start_s: f64,
        /// Length of the window, ramps included [s].
        duration_s: f64,
        /// Length of the ramp in and of the ramp out [s].
        ramp_s: f64,
        /// Mean force [N].
        mean_n: f64,
        /// Tooth-passing frequency (teeth × spindle speed) [Hz].
        tooth_hz: f64,
        /// Amplitudes of the fundamental, second and third harmonic [N].
        harmonics_n: [f64; 3],
        /// RMS of the broadband part [N].
        broadband_rms_n: f64,
        /// Corner of the broadband part's low-pass [Hz].
        broadband_hz: f64,
    },
}
