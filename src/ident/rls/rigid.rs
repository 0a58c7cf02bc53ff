//! The rigid-axis RLS: `F = Mt u'' + Fv u' + Fc sgn(u') + offset`, for an axis without
//! accelerometer (what load-adaptive control identifies).

use super::filtered::Filtered;
use super::least_squares::RlsCore;
use crate::sample::Sample;
use nalgebra::SVector;

/// Settings of the rigid-axis RLS.
#[derive(Debug, Clone, PartialEq)]
pub struct RigidConfig {
    /// Initial guess of the total mass [kg].
    pub initial_mass_kg: f64,
    /// Memory of the forgetting [s] (infinite: plain least squares).
    pub forgetting_time_s: f64,
    /// Corner of the state-variable filter [Hz].
    pub svf_corner_hz: f64,
    /// Velocity over which `sgn` changes sign [m/s].
    pub coulomb_smoothing_m_s: f64,
}

impl Default for RigidConfig {
    fn default() -> Self {
        Self {
            initial_mass_kg: 100.0,
            forgetting_time_s: f64::INFINITY,
            svf_corner_hz: 20.0,
            coulomb_smoothing_m_s: 1e-3,
        }
    }
}

/// The rigid-axis estimate: `F = Mt u'' + Fv u' + Fc sgn(u') + offset`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RigidEstimate {
    /// Samples used.
    pub samples: u64,
    /// Total moving mass [kg].
    pub mt_kg: f64,
    /// Viscous friction [N s/m].
    pub fv_n_s_per_m: f64,
    /// Coulomb friction [N].
    pub fc_n: f64,
    /// Force offset [N].
    pub offset_n: f64,
    /// Standard deviations, in the same order.
    pub std: [f64; 4],
}

/// The rigid-axis RLS identifier (no accelerometer needed).
#[derive(Debug, Clone)]
pub struct RigidRls {
    period: f64,
    filtered: Filtered,
    core: RlsCore<4>,
    samples: u64,
    correlation: f64,
}

impl RigidRls {
    /// A rigid-axis RLS for samples at period `period_s`.
    pub fn new(cfg: RigidConfig, period_s: f64) -> Self {
        let lambda_svf = 2.0 * std::f64::consts::PI * cfg.svf_corner_hz;
        let forget = if cfg.forgetting_time_s.is_finite() {
            (-period_s / cfg.forgetting_time_s).exp()
        } else {
            1.0
        };
        Self {
            period: period_s,
            filtered: Filtered::new(lambda_svf, period_s, cfg.coulomb_smoothing_m_s),
            core: RlsCore::new(
                SVector::from([cfg.initial_mass_kg, 0.0, 0.0, 0.0]),
                SVector::from([cfg.initial_mass_kg, 100.0, 20.0, 10.0]),
                forget,
            )
            .with_block((8.0 / (lambda_svf * period_s)).ceil() as usize),
            samples: 0,
            correlation: 1.0 / (lambda_svf * period_s),
        }
    }

    /// Uses one more sample (the accelerometer, if any, is ignored).
    pub fn update(&mut self, s: &Sample) {
        if !(s.t.is_finite() && s.u.is_finite() && s.f.is_finite()) {
            return;
        }
        if !self.filtered.step(s, None, self.period) {
            return;
        }
        self.samples += 1;
        if self.samples < (4.0 * self.correlation) as u64 + 1 {
            return;
        }
        let fl = &self.filtered;
        let phi = SVector::from([fl.u.d(2), fl.u.d(1), fl.sgn.d(0), 1.0]);
        self.core.update(&phi, fl.f.d(0));
    }

    /// The current estimate.
    pub fn estimate(&self) -> RigidEstimate {
        let th = self.core.theta();
        let sd = self.core.std(self.correlation);
        RigidEstimate {
            samples: self.samples,
            mt_kg: th[0],
            fv_n_s_per_m: th[1],
            fc_n: th[2],
            offset_n: th[3],
            std: [sd[0], sd[1], sd[2], sd[3]],
        }
    }
}
