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

/// One band of the rigid fit: the signals through a state-variable filter at one corner and
/// the regression on them.
#[derive(Debug, Clone)]
struct Band {
    filtered: Filtered,
    core: RlsCore<4>,
    samples: u64,
    correlation: f64,
    /// Sums of the a-priori residual's and the filtered force's squares, from the first
    /// second on.
    e2: f64,
    y2: f64,
}

impl Band {
    fn new(cfg: &RigidConfig, corner_hz: f64, period_s: f64) -> Self {
        let lambda_svf = 2.0 * std::f64::consts::PI * corner_hz;
        let forget = if cfg.forgetting_time_s.is_finite() {
            (-period_s / cfg.forgetting_time_s).exp()
        } else {
            1.0
        };
        Self {
            filtered: Filtered::new(lambda_svf, period_s, cfg.coulomb_smoothing_m_s),
            core: RlsCore::new(
                SVector::from([cfg.initial_mass_kg, 0.0, 0.0, 0.0]),
                SVector::from([cfg.initial_mass_kg, 100.0, 20.0, 10.0]),
                forget,
            )
            .with_block((8.0 / (lambda_svf * period_s)).ceil() as usize),
            samples: 0,
            correlation: 1.0 / (lambda_svf * period_s),
            e2: 0.0,
            y2: 0.0,
        }
    }

    fn update(&mut self, s: &Sample, period: f64) {
        if !self.filtered.step(s, None, period) {
            return;
        }
        self.samples += 1;
        if self.samples < (4.0 * self.correlation) as u64 + 1 {
            return;
        }
        let fl = &self.filtered;
        let phi = SVector::from([fl.u.d(2), fl.u.d(1), fl.sgn.d(0), 1.0]);
        let y = fl.f.d(0);
        let e = self.core.update(&phi, y);
        if self.samples as f64 * period > 1.0 {
            self.e2 += e * e;
            self.y2 += y * y;
        }
    }

    fn estimate(&self) -> RigidEstimate {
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

/// Whether the rigid model holds: a rigid axis has one mass at every frequency, and the
/// model explains its force. A flexible mode in or near the fit's band does neither: it
/// looks like extra mass, more the nearer the resonance (`Mt + M2 (w/wn)²` well below it),
/// and with the resonance inside the band it leaves much of the force unexplained.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RigidCheck {
    /// Corner of the lower band's filter [Hz].
    pub corner_hz: f64,
    /// The total mass fitted in the lower band [kg].
    pub mt_kg: f64,
    /// Its standard deviation [kg].
    pub std_kg: f64,
    /// The fit's residual over the filtered force, RMS, from the first second on.
    pub residual: f64,
    /// Whether the two bands agree, within two combined σ and 1 % of the mass.
    pub same_mass: bool,
    /// Whether the residual is at most [`MAX_RESIDUAL`] of the force.
    pub explained: bool,
}

impl RigidCheck {
    /// The rigid model holds.
    pub fn consistent(&self) -> bool {
        self.same_mass && self.explained
    }
}

/// How far below the fit's own corner the check's band lies.
const CHECK_BAND_RATIO: f64 = 4.0;

/// The largest relative residual of a rigid axis. Measured (`tests/ident_rls.rs`): 3.5 %
/// on the EMPS axis (real data), 1-6 % on simulated traverses, 8-24 % parked under a PRBS
/// with the resonance above 27 Hz, 34-54 % with it at 17-24 Hz, near the 20 Hz corner,
/// where the two bands' masses agree and are 6-8 % high.
pub const MAX_RESIDUAL: f64 = 0.3;

/// The rigid-axis RLS identifier (no accelerometer needed).
#[derive(Debug, Clone)]
pub struct RigidRls {
    period: f64,
    band: Band,
    low: Band,
    low_corner_hz: f64,
}

impl RigidRls {
    /// A rigid-axis RLS for samples at period `period_s`.
    pub fn new(cfg: RigidConfig, period_s: f64) -> Self {
        let low_corner_hz = cfg.svf_corner_hz / CHECK_BAND_RATIO;
        Self {
            period: period_s,
            band: Band::new(&cfg, cfg.svf_corner_hz, period_s),
            low: Band::new(&cfg, low_corner_hz, period_s),
            low_corner_hz,
        }
    }

    /// Uses one more sample (the accelerometer, if any, is ignored).
    pub fn update(&mut self, s: &Sample) {
        if !(s.t.is_finite() && s.u.is_finite() && s.f.is_finite()) {
            return;
        }
        self.band.update(s, self.period);
        self.low.update(s, self.period);
    }

    /// The current estimate. The σ of the mass is at least its difference from the lower
    /// band's ([`RigidRls::check`]): a flexible mode biases both the same way, the fit's own
    /// band more, so the difference is about the bias that the lower band takes out.
    pub fn estimate(&self) -> RigidEstimate {
        let mut e = self.band.estimate();
        let low = self.low.estimate();
        e.std[0] = e.std[0].max((e.mt_kg - low.mt_kg).abs());
        e
    }

    /// Whether the rigid model holds: the mass fitted a band lower against the estimate's,
    /// and the share of the force the fit leaves unexplained.
    pub fn check(&self) -> RigidCheck {
        let (a, b) = (self.band.estimate(), self.low.estimate());
        let gap = (a.mt_kg - b.mt_kg).abs();
        let allowed = 2.0 * a.std[0].hypot(b.std[0]) + 0.01 * a.mt_kg.abs();
        let residual = if self.band.y2 > 0.0 {
            (self.band.e2 / self.band.y2).sqrt()
        } else {
            0.0
        };
        RigidCheck {
            corner_hz: self.low_corner_hz,
            mt_kg: b.mt_kg,
            std_kg: b.std[0],
            residual,
            same_mass: gap <= allowed,
            explained: residual <= MAX_RESIDUAL,
        }
    }
}
