//! The settings of one axis, with the pipeline's policies as named figures (cadences, the
//! restart's uncertainty, the retuner's thresholds) and one `validate`.

use super::retune::RetuneConfig;
use super::sensors::FigureSource;
use crate::ident::ekf::EkfConfig;
use crate::ident::rls::RlsConfig;
use crate::model::{ModalParams, ParamError, PerParam, check_non_negative, check_positive};
use crate::observer::GainDesign;
use crate::sensors::{Measured, SensorNoise};

/// The sensor figures an axis was given; `None`: not stated, so read off its first samples
/// ([`AxisConfig::read_sensors_after_s`], `docs/model.md` §1.5), the default until then.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StatedSensors {
    /// The accelerometer's noise, standard deviation per sample [m/s²].
    pub acc_noise_m_s2: Option<f64>,
    /// The linear scale's resolution [m].
    pub scale_resolution_m: Option<f64>,
    /// The motor force's noise, standard deviation per sample [N].
    pub force_noise_n: Option<f64>,
}

impl StatedSensors {
    /// `base` with the sensor figures: each the stated one, else the one `read`, else
    /// `base`'s own.
    pub fn apply(&self, base: SensorNoise, read: Option<&Measured>) -> SensorNoise {
        SensorNoise {
            acc_noise_m_s2: self
                .acc_noise_m_s2
                .or(read.and_then(|m| m.acc_noise_m_s2))
                .unwrap_or(base.acc_noise_m_s2),
            scale_resolution_m: self
                .scale_resolution_m
                .or(read.and_then(|m| m.scale_resolution_m))
                .unwrap_or(base.scale_resolution_m),
            force_noise_n: self
                .force_noise_n
                .or(read.and_then(|m| m.force_noise_n))
                .unwrap_or(base.force_noise_n),
            ..base
        }
    }

    /// Whether the force noise [`apply`](Self::apply) gives was read (an upper bound,
    /// `EkfConfig::force_noise_read`).
    pub fn force_noise_read(&self, read: Option<&Measured>) -> bool {
        self.force_noise_n.is_none() && read.is_some_and(|m| m.force_noise_n.is_some())
    }

    /// Where each figure [`apply`](Self::apply) gives came from: the accelerometer's
    /// noise, the scale's resolution, the force noise.
    pub fn sources(&self, read: Option<&Measured>) -> [FigureSource; 3] {
        let source = |stated: bool, read: bool| match (stated, read) {
            (true, _) => FigureSource::Stated,
            (false, true) => FigureSource::Read,
            (false, false) => FigureSource::Default,
        };
        [
            source(
                self.acc_noise_m_s2.is_some(),
                read.is_some_and(|m| m.acc_noise_m_s2.is_some()),
            ),
            source(
                self.scale_resolution_m.is_some(),
                read.is_some_and(|m| m.scale_resolution_m.is_some()),
            ),
            source(
                self.force_noise_n.is_some(),
                read.is_some_and(|m| m.force_noise_n.is_some()),
            ),
        ]
    }
}

/// The settings of one axis.
#[derive(Debug, Clone, PartialEq)]
pub struct AxisConfig {
    /// Sample period [s].
    pub sample_period_s: f64,
    /// Initial parameters.
    pub initial: ModalParams,
    /// Run the EKF.
    pub ekf: bool,
    /// Run the RLS.
    pub rls: bool,
    /// Relative tolerance on the time step.
    pub period_tolerance: f64,
    /// Longest gap bridged by prediction [samples].
    pub max_bridge_samples: u64,
    /// Decimation of the estimate history [samples].
    pub history_every: u64,
    /// Estimates kept in the history.
    pub history_len: usize,
    /// Raw samples kept for the sensitivity analysis.
    pub recent_len: usize,
    /// A force or accelerometer reading that repeats, bit for bit, this long [s] is
    /// reported stuck ([`super::AxisPipeline::health`]).
    pub stuck_after_s: f64,
    /// How often the pipeline looks at the estimates.
    pub cadence: Cadence,
    /// Relative standard deviations the EKF restarts with after a long gap (the
    /// parameters are the last estimate's; the axis may have changed while unobserved).
    pub restart_rel_std: PerParam<f64>,
    /// When to swap the observer, and the gain design of the swapped-in sets.
    pub retune: RetuneConfig,
    /// The accelerometer's first-order bandwidth [Hz] (`None`: far above the resonance):
    /// the identifiers match its lag (`ident::lag`).
    pub acc_bandwidth_hz: Option<f64>,
    /// The drive's current loop as a first-order lag [s] (`None`: the force is taken as
    /// linear between samples): the force's shape between two samples, which the EKF
    /// integrates (at 1 kHz it decides the damping; `docs/model.md` §7.2).
    pub current_loop_time_constant_s: Option<f64>,
    /// The sensor figures stated for the axis.
    pub sensors: StatedSensors,
    /// After how long the figures not stated are read off the samples the identifiers
    /// saw since they started [s] (within [`READ_SENSORS_MIN_SAMPLES`] and
    /// [`READ_SENSORS_MAX_SAMPLES`]; 0: never, the defaults stand). The identifiers then
    /// start again on those samples with them.
    pub read_sensors_after_s: f64,
}

/// The fewest samples the sensor figures are read off.
pub const READ_SENSORS_MIN_SAMPLES: usize = 2000;
/// The most samples the sensor figures are read off (a fast axis reads them sooner).
pub const READ_SENSORS_MAX_SAMPLES: usize = 20_000;

/// How often, in samples, the pipeline acts on the active estimate.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Cadence {
    /// The retuner is offered the estimate every this many samples.
    pub retune_every: u64,
    /// The drift tracker gets the estimate every this many samples (a multiple of
    /// `retune_every`).
    pub drift_every: u64,
}

impl Default for Cadence {
    fn default() -> Self {
        Self {
            retune_every: 10,
            drift_every: 100,
        }
    }
}

impl AxisConfig {
    /// The EKF's settings for this axis around `initial`, with the sensor figures stated.
    pub fn ekf_config(&self, initial: ModalParams) -> EkfConfig {
        self.ekf_config_with(initial, None)
    }

    /// The EKF's settings around `initial`, the figures not stated taken from `read`.
    pub fn ekf_config_with(&self, initial: ModalParams, read: Option<&Measured>) -> EkfConfig {
        let mut cfg = EkfConfig::new(initial);
        cfg.noise = self.sensors.apply(cfg.noise, read);
        cfg.noise.acc_bandwidth_hz = self.acc_bandwidth_hz;
        cfg.current_loop_time_constant_s = self.current_loop_time_constant_s;
        cfg.force_noise_read = self.sensors.force_noise_read(read);
        cfg
    }

    /// The RLS's settings for this axis around `initial`, with the sensor figures stated.
    pub fn rls_config(&self, initial: ModalParams) -> RlsConfig {
        self.rls_config_with(initial, None)
    }

    /// The RLS's settings around `initial`, the figures not stated taken from `read`.
    pub fn rls_config_with(&self, initial: ModalParams, read: Option<&Measured>) -> RlsConfig {
        let mut cfg = RlsConfig::new(initial);
        cfg.noise = self.sensors.apply(cfg.noise, read);
        cfg.noise.acc_bandwidth_hz = self.acc_bandwidth_hz;
        cfg.current_loop_time_constant_s = self.current_loop_time_constant_s;
        cfg
    }

    /// The observer's gain design with the axis's sensor figures (the stated, else `read`).
    pub fn observer_gain(&self, read: Option<&Measured>) -> GainDesign {
        match &self.retune.gain {
            GainDesign::Kalman(n) => GainDesign::Kalman(self.sensors.apply(*n, read)),
            other => other.clone(),
        }
    }

    /// How many samples the figures not stated are read off; `None`: none to read.
    pub fn read_sensors_after(&self) -> Option<usize> {
        let s = &self.sensors;
        let unstated = s.acc_noise_m_s2.is_none()
            || s.scale_resolution_m.is_none()
            || s.force_noise_n.is_none();
        (unstated && self.read_sensors_after_s > 0.0).then(|| {
            ((self.read_sensors_after_s / self.sample_period_s).ceil() as usize)
                .clamp(READ_SENSORS_MIN_SAMPLES, READ_SENSORS_MAX_SAMPLES)
        })
    }

    /// The defaults for an axis sampled at `sample_period_s`.
    pub fn new(sample_period_s: f64, initial: ModalParams) -> Self {
        Self {
            sample_period_s,
            initial,
            ekf: true,
            rls: true,
            period_tolerance: 0.01,
            max_bridge_samples: 100,
            history_every: 100,
            history_len: 6000,
            recent_len: 20_000,
            stuck_after_s: 0.1,
            cadence: Cadence::default(),
            restart_rel_std: [0.05, 0.5, 0.05, 0.1].into(),
            retune: RetuneConfig::default(),
            acc_bandwidth_hz: None,
            current_loop_time_constant_s: None,
            sensors: StatedSensors::default(),
            read_sensors_after_s: 1.0,
        }
    }

    /// Checks every setting, naming the first bad one (`axis.history_every`, …).
    pub fn validate(&self) -> Result<(), ParamError> {
        check_positive("axis.sample_period_s", self.sample_period_s)?;
        let positive_count = |name: &str, v: u64| {
            if v == 0 {
                Err(ParamError::new(name, 0.0, "must be at least 1"))
            } else {
                Ok(())
            }
        };
        check_positive("axis.period_tolerance", self.period_tolerance)?;
        if !(self.period_tolerance < 0.5) {
            return Err(ParamError::new(
                "axis.period_tolerance",
                self.period_tolerance,
                "must be below 0.5 (a step would match two multiples of the period)",
            ));
        }
        positive_count("axis.history_every", self.history_every)?;
        positive_count("axis.history_len", self.history_len as u64)?;
        positive_count("axis.recent_len", self.recent_len as u64)?;
        check_positive("axis.stuck_after_s", self.stuck_after_s)?;
        if let Some(hz) = self.acc_bandwidth_hz {
            check_positive("axis.acc_bandwidth_hz", hz)?;
        }
        if let Some(tau) = self.current_loop_time_constant_s {
            check_positive("axis.current_loop_time_constant_s", tau)?;
        }
        if let Some(v) = self.sensors.acc_noise_m_s2 {
            check_positive("axis.sensors.acc_noise_m_s2", v)?;
        }
        if let Some(v) = self.sensors.scale_resolution_m {
            check_positive("axis.sensors.scale_resolution_m", v)?;
        }
        if let Some(v) = self.sensors.force_noise_n {
            check_non_negative("axis.sensors.force_noise_n", v)?;
        }
        check_non_negative("axis.read_sensors_after_s", self.read_sensors_after_s)?;
        positive_count("axis.cadence.retune_every", self.cadence.retune_every)?;
        positive_count("axis.cadence.drift_every", self.cadence.drift_every)?;
        if !self
            .cadence
            .drift_every
            .is_multiple_of(self.cadence.retune_every)
        {
            return Err(ParamError::new(
                "axis.cadence.drift_every",
                self.cadence.drift_every as f64,
                "must be a multiple of retune_every",
            ));
        }
        self.restart_rel_std
            .check_positive("axis.restart_rel_std")?;
        self.retune.validate()?;
        Ok(())
    }
}
