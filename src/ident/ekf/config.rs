//! The EKF's settings: the figures of its model and its policies, with one `validate`.

use crate::model::{ModalParams, ParamError, PerParam, check_positive};
use crate::sensors::SensorNoise;

/// Settings of the EKF. The defaults suit a resonance that moves a few percent per second
/// at 10 kHz with the simulator's default sensors.
#[derive(Debug, Clone, PartialEq)]
pub struct EkfConfig {
    /// Initial guess of the parameters.
    pub initial: ModalParams,
    /// Relative standard deviation of the initial guess.
    pub initial_rel_std: PerParam<f64>,
    /// Random walk of each parameter's logarithm [1/√s]: how fast the filter follows a
    /// change (0.05: about 5 % in one second).
    pub random_walk_per_sqrt_s: PerParam<f64>,
    /// The sensor figures (accelerometer, force, scale, unmodelled slide forces).
    pub noise: SensorNoise,
    /// Relative standard deviations under which the estimate is `converged`.
    pub converged_rel_std: PerParam<f64>,
    /// Window of the innovation statistics [s].
    pub nis_window_s: f64,
    /// Mean normalised innovation squared above which the filter is reset. Each term is
    /// clipped at the outlier gate squared, so a short impact cannot trigger a reset but a
    /// lasting inconsistency (a broken or flipped sensor) does: keep it below
    /// `outlier_gate_sigma²`.
    pub nis_limit: f64,
    /// RMS TCP acceleration, in accelerometer-noise units, below which the data are called
    /// uninformative and the parameters are held.
    pub excitation_threshold: f64,
    /// Time constant of the drive's current loop [s], when known. The motor force between
    /// two samples is then the first-order response to a held command through both
    /// samples; otherwise it is interpolated linearly (first-order hold).
    pub current_loop_time_constant_s: Option<f64>,
    /// The force noise in `noise` was read off the recording (`sensors::measure`), not
    /// stated: an upper bound (the force's own roughness at a slow sample rate counts), so
    /// the slide mass's correction for it (`eiv.rs`) is half of what the figure gives,
    /// give or take the other half.
    pub force_noise_read: bool,
    /// Bandwidth of the slide-disturbance estimate [Hz] (absent: none). Friction and force
    /// offsets are not in the model; below this frequency they are estimated from the force
    /// balance `d = F - M1 u'' - M2 y''` (each signal through the same low-pass, `u''` from
    /// the filter's states) and taken off the motor force. The resonance, well above it,
    /// keeps all its information.
    pub disturbance_bandwidth_hz: Option<f64>,
    /// Velocity over which the Coulomb friction of the disturbance model changes sign
    /// [m/s] (`tanh(u' / v)`).
    pub coulomb_smoothing_m_s: f64,
    /// Memory of the friction fit [s]: how fast the learned friction follows a change.
    pub friction_memory_s: f64,
    /// Low-passed slide speed above which the slide travels [m/s]: the learned Coulomb
    /// friction then flips with the velocity's sign, and slowing below it after travel
    /// holds the parameters (stick and break-away at a reversal are in no model).
    pub reversal_gate_m_s: f64,
    /// Longest hold after the slide slowed below the gate [s]: a slide that stays parked
    /// gives `wn` and `xi` again after this; the masses stay held while it is slow (once
    /// it has travelled, friction is known to act, and stuck it is in no model).
    pub reversal_hold_s: f64,
    /// Innovations beyond this many standard deviations do not move the parameters (the
    /// motion states are still corrected): an impact or a cutting force on the TCP is not
    /// in the model and must not be explained by it.
    pub outlier_gate_sigma: f64,
    /// What the filter does when things go wrong or well: gaps, resets, remembering.
    pub policy: EkfPolicy,
}

/// The filter's decisions around its equations, each a named figure rather than a literal
/// in the code.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EkfPolicy {
    /// A sample interval this long or longer [s] (or not positive) restarts the motion
    /// states instead of being integrated over.
    pub max_step_s: f64,
    /// How often a consistent state is remembered as the last good one [s].
    pub remember_every_s: f64,
    /// The mean NIS under which a state counts as consistent enough to remember.
    pub remember_nis_below: f64,
    /// After a reset, the last good parameters' variances are multiplied by this.
    pub reset_param_variance_factor: f64,
    /// After a reset with sound motion states, their variances are multiplied by this.
    pub reset_motion_variance_factor: f64,
    /// How long a reset is reported as `diverged` [s].
    pub reset_reported_s: f64,
    /// A mean NIS above this says the innovations hold a force or a dynamic the model does
    /// not explain (a cutting force on the TCP, an unmodelled sensor lag): the filter is
    /// `disturbed`, its parameters go back to the last consistent state and are held.
    /// Clean data give 1.2–1.4 (parked), up to 2.4 at the traverse's reversals.
    pub disturbed_nis_above: f64,
    /// The mean NIS must stay under this for `disturbed_clear_s` before learning resumes.
    pub disturbed_nis_below: f64,
    /// How long the innovations must be consistent again before learning resumes [s].
    pub disturbed_clear_s: f64,
    /// Disturbed this long without a break [s] (no force on the TCP, the time the slide
    /// sticks or reverses not counted), the held model is taken to be what is wrong, not
    /// the data: the filter resets to its newest *settled* memory (one remembered while
    /// every relative σ was within `settled_factor` times its `converged` threshold), or to
    /// its initial guess if it has none, and says `diverged`. A wrong model held never
    /// explains the data, so without this it would stay `disturbed` for ever. Longer than
    /// a sensor's fault is likely to last unnoticed (the property tests hold a reading for
    /// 2 s): through those the filter holds, as it should. Infinite: never.
    pub disturbed_reset_s: f64,
    /// How far above the `converged` thresholds a memory's σ may be and the memory still
    /// count as settled (the reset target after a long disturbance).
    pub settled_factor: f64,
}

impl Default for EkfPolicy {
    fn default() -> Self {
        Self {
            max_step_s: 1.0,
            remember_every_s: 0.1,
            remember_nis_below: 3.0,
            reset_param_variance_factor: 4.0,
            reset_motion_variance_factor: 100.0,
            reset_reported_s: 0.1,
            disturbed_nis_above: 5.0,
            disturbed_nis_below: 2.5,
            disturbed_clear_s: 0.2,
            disturbed_reset_s: 5.0,
            settled_factor: 4.0,
        }
    }
}

impl EkfConfig {
    /// The defaults around an initial guess.
    pub fn new(initial: ModalParams) -> Self {
        Self {
            initial,
            initial_rel_std: [0.3, 1.0, 0.3, 0.5].into(),
            random_walk_per_sqrt_s: [0.02, 0.02, 0.0125, 0.05].into(),
            // Unmodelled slide forces: 20 N, an order above the observer's, covers friction
            // transients and the error of interpolating the force inside a sample (which
            // otherwise biases xi).
            noise: SensorNoise {
                unmodelled_force_n: 20.0,
                ..SensorNoise::default()
            },
            // `mu` at 2.5 %: two σ within the retuner's 5 % tolerance, a change the
            // observer is insensitive to (figure 5; `docs/model.md` §13.2).
            converged_rel_std: [0.005, 0.1, 0.01, 0.025].into(),
            nis_window_s: 0.05,
            nis_limit: 20.0,
            excitation_threshold: 2.0,
            current_loop_time_constant_s: None,
            force_noise_read: false,
            disturbance_bandwidth_hz: Some(2.0),
            coulomb_smoothing_m_s: 1e-3,
            friction_memory_s: 5.0,
            reversal_gate_m_s: 5e-3,
            reversal_hold_s: 0.3,
            outlier_gate_sigma: 5.0,
            policy: EkfPolicy::default(),
        }
    }

    /// Checks every figure, naming the first bad one (`ekf.nis_limit`, …).
    pub fn validate(&self) -> Result<(), ParamError> {
        self.initial_rel_std.check_positive("ekf.initial_rel_std")?;
        self.random_walk_per_sqrt_s
            .check_non_negative("ekf.random_walk_per_sqrt_s")?;
        self.converged_rel_std
            .check_positive("ekf.converged_rel_std")?;
        self.noise.validate()?;
        check_positive("ekf.nis_window_s", self.nis_window_s)?;
        check_positive("ekf.nis_limit", self.nis_limit)?;
        check_positive("ekf.outlier_gate_sigma", self.outlier_gate_sigma)?;
        crate::model::check_non_negative("ekf.excitation_threshold", self.excitation_threshold)?;
        if let Some(tau) = self.current_loop_time_constant_s {
            check_positive("ekf.current_loop_time_constant_s", tau)?;
        }
        if let Some(hz) = self.disturbance_bandwidth_hz {
            check_positive("ekf.disturbance_bandwidth_hz", hz)?;
        }
        check_positive("ekf.coulomb_smoothing_m_s", self.coulomb_smoothing_m_s)?;
        check_positive("ekf.friction_memory_s", self.friction_memory_s)?;
        check_positive("ekf.reversal_gate_m_s", self.reversal_gate_m_s)?;
        crate::model::check_non_negative("ekf.reversal_hold_s", self.reversal_hold_s)?;
        if !(self.nis_limit < self.outlier_gate_sigma * self.outlier_gate_sigma) {
            return Err(ParamError::new(
                "ekf.nis_limit",
                self.nis_limit,
                "must be below outlier_gate_sigma² (clipped terms could never reach it)",
            ));
        }
        let p = &self.policy;
        check_positive("ekf.policy.max_step_s", p.max_step_s)?;
        check_positive("ekf.policy.remember_every_s", p.remember_every_s)?;
        check_positive("ekf.policy.remember_nis_below", p.remember_nis_below)?;
        check_positive(
            "ekf.policy.reset_param_variance_factor",
            p.reset_param_variance_factor,
        )?;
        check_positive(
            "ekf.policy.reset_motion_variance_factor",
            p.reset_motion_variance_factor,
        )?;
        crate::model::check_non_negative("ekf.policy.reset_reported_s", p.reset_reported_s)?;
        check_positive("ekf.policy.disturbed_nis_below", p.disturbed_nis_below)?;
        if !(p.disturbed_nis_above > p.disturbed_nis_below) {
            return Err(ParamError::new(
                "ekf.policy.disturbed_nis_above",
                p.disturbed_nis_above,
                "must be above disturbed_nis_below",
            ));
        }
        crate::model::check_non_negative("ekf.policy.disturbed_clear_s", p.disturbed_clear_s)?;
        // Infinite: never (the filter holds through any disturbance).
        if !(p.disturbed_reset_s > 0.0) {
            return Err(ParamError::new(
                "ekf.policy.disturbed_reset_s",
                p.disturbed_reset_s,
                "must be positive (infinite: never reset)",
            ));
        }
        check_positive("ekf.policy.settled_factor", p.settled_factor)?;
        Ok(())
    }
}
