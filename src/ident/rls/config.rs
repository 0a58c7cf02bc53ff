//! The two-mass RLS's settings.

use crate::model::{ModalParams, ParamError, PerParam, check_positive};
use crate::sensors::SensorNoise;

/// Settings of the two-mass RLS.
#[derive(Debug, Clone, PartialEq)]
pub struct RlsConfig {
    /// Initial guess.
    pub initial: ModalParams,
    /// Memory of the forgetting, `T / (1 - λ)` [s].
    pub forgetting_time_s: f64,
    /// Memory of a second flexible-mode regression on the same data [s] (absent: none).
    /// Where the parameters hold still it states a σ about `sqrt(long / short)` times
    /// smaller; its `wn` and `xi` are reported only on a slide that has not travelled, where
    /// they agree with the short memory's within that one's ±2σ and their σ, the lag behind
    /// its own trend included, is the smaller (`docs/model.md` §8.4).
    pub long_memory_s: Option<f64>,
    /// Corner of the state-variable filter [Hz] (absent: three times the initial
    /// resonance, at least 50 Hz, at most a twelfth of the sample rate).
    pub svf_corner_hz: Option<f64>,
    /// The drive's current loop as a first-order lag [s]: the force inside each interval
    /// is its response to a command held over the interval (`docs/model.md` §8.1); `None`:
    /// linear between samples.
    pub current_loop_time_constant_s: Option<f64>,
    /// Sensor figures (for the noise floors of the excitation gates).
    pub noise: SensorNoise,
    /// Regressor RMS over its noise floor below which updates stop. Near the floor the
    /// regressors' own noise biases least squares (errors in variables), so the gate asks
    /// for a clear margin.
    pub excitation_threshold: f64,
    /// Averaging window of the excitation measure [s]: short, so that the gate closes as
    /// soon as the excitation stops.
    pub excitation_window_s: f64,
    /// Estimate slide friction and a force offset in the force balance.
    pub friction: bool,
    /// Velocity over which `sgn` changes sign [m/s].
    pub coulomb_smoothing_m_s: f64,
    /// Slide speed under which, once the slide has travelled faster, the force balance
    /// is not learnt from [m/s]: stuck or creeping, friction (stick, pre-sliding,
    /// break-away) is in no model here. The flexible mode is learnt on.
    pub reversal_gate_m_s: f64,
    /// Relative standard deviations under which the estimate is `converged`.
    pub converged_rel_std: PerParam<f64>,
    /// The smallest relative standard deviation stated once the slide has travelled. On a
    /// traversing axis the force
    /// balance's masses wander by a few tenths of a percent over seconds, with or without
    /// friction, while its statistics (batch means over the filter's correlation time)
    /// say a few hundredths: an error the data do not show (cause not found yet; see
    /// `docs/model.md` §8). The floor keeps the stated ±2σ honest there.
    pub min_rel_std: PerParam<f64>,
    /// The flexible mode's squared residual over its noise floor (averaged over 20 ms)
    /// above which the accelerometer holds a force the model does not explain: the RLS is
    /// `disturbed`, goes back to its last consistent regressions and stops learning.
    /// Clean data stay under about 3, up to 6 just after a 30 % load step (the
    /// regressions catch up); a cutting force gives 10–3000.
    pub disturbed_ratio_above: f64,
    /// The ratio must stay under this for `disturbed_clear_s` before learning resumes.
    pub disturbed_ratio_below: f64,
    /// How long the residual must be consistent again before learning resumes [s].
    pub disturbed_clear_s: f64,
    /// How often a consistent state is remembered [s].
    pub remember_every_s: f64,
}

impl RlsConfig {
    /// The defaults around an initial guess.
    pub fn new(initial: ModalParams) -> Self {
        Self {
            initial,
            forgetting_time_s: 0.25,
            long_memory_s: Some(1.0),
            svf_corner_hz: None,
            current_loop_time_constant_s: None,
            noise: SensorNoise::default(),
            excitation_threshold: 10.0,
            excitation_window_s: 0.05,
            friction: true,
            coulomb_smoothing_m_s: 1e-3,
            reversal_gate_m_s: 5e-3,
            // `mu` at 2.5 %: two σ within the retuner's 5 % tolerance, a change the
            // observer is insensitive to (figure 5; `docs/model.md` §13.2).
            converged_rel_std: [0.005, 0.1, 0.01, 0.025].into(),
            min_rel_std: [0.0, 0.0, 0.003, 0.006].into(),
            disturbed_ratio_above: 12.0,
            disturbed_ratio_below: 3.0,
            disturbed_clear_s: 0.2,
            remember_every_s: 0.1,
        }
    }

    /// Checks every figure, naming the first bad one (`rls.forgetting_time_s`, …).
    pub fn validate(&self) -> Result<(), ParamError> {
        check_positive("rls.forgetting_time_s", self.forgetting_time_s)?;
        if let Some(s) = self.long_memory_s {
            check_positive("rls.long_memory_s", s)?;
            if s <= self.forgetting_time_s {
                return Err(ParamError::new(
                    "rls.long_memory_s",
                    s,
                    "must be longer than rls.forgetting_time_s",
                ));
            }
        }
        if let Some(hz) = self.svf_corner_hz {
            check_positive("rls.svf_corner_hz", hz)?;
        }
        if let Some(tau) = self.current_loop_time_constant_s {
            check_positive("rls.current_loop_time_constant_s", tau)?;
        }
        self.noise.validate()?;
        crate::model::check_non_negative("rls.excitation_threshold", self.excitation_threshold)?;
        check_positive("rls.excitation_window_s", self.excitation_window_s)?;
        check_positive("rls.coulomb_smoothing_m_s", self.coulomb_smoothing_m_s)?;
        check_positive("rls.reversal_gate_m_s", self.reversal_gate_m_s)?;
        self.converged_rel_std
            .check_positive("rls.converged_rel_std")?;
        self.min_rel_std.check_non_negative("rls.min_rel_std")?;
        check_positive("rls.disturbed_ratio_below", self.disturbed_ratio_below)?;
        if !(self.disturbed_ratio_above > self.disturbed_ratio_below) {
            return Err(ParamError::new(
                "rls.disturbed_ratio_above",
                self.disturbed_ratio_above,
                "must be above disturbed_ratio_below",
            ));
        }
        crate::model::check_non_negative("rls.disturbed_clear_s", self.disturbed_clear_s)?;
        check_positive("rls.remember_every_s", self.remember_every_s)?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_long_memory_no_longer_than_the_short_one_is_refused_by_name() {
        let mut cfg = RlsConfig::new(ModalParams::new(200.0, 0.05, 50.0, 0.6).unwrap());
        assert!(cfg.validate().is_ok());
        cfg.long_memory_s = Some(cfg.forgetting_time_s);
        let e = cfg.validate().unwrap_err();
        assert!(e.to_string().contains("rls.long_memory_s"), "{e}");
        cfg.long_memory_s = None;
        assert!(cfg.validate().is_ok());
    }
}
