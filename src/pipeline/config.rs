//! The settings of one axis, with the pipeline's policies as named figures (cadences, the
//! restart's uncertainty, the retuner's thresholds) and one `validate`.

use super::retune::RetuneConfig;
use crate::ident::ekf::EkfConfig;
use crate::ident::rls::RlsConfig;
use crate::model::{ModalParams, ParamError, PerParam, check_positive};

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
}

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
    /// The EKF's settings for this axis around `initial`.
    pub fn ekf_config(&self, initial: ModalParams) -> EkfConfig {
        let mut cfg = EkfConfig::new(initial);
        cfg.noise.acc_bandwidth_hz = self.acc_bandwidth_hz;
        cfg.current_loop_time_constant_s = self.current_loop_time_constant_s;
        cfg
    }

    /// The RLS's settings for this axis around `initial`.
    pub fn rls_config(&self, initial: ModalParams) -> RlsConfig {
        let mut cfg = RlsConfig::new(initial);
        cfg.noise.acc_bandwidth_hz = self.acc_bandwidth_hz;
        cfg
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
