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
    /// The regression, made at the first sample it learns from (its offset starts at that
    /// sample's filtered force: a vertical axis carries its weight).
    core: Option<RlsCore<4>>,
    initial_mass_kg: f64,
    lambda: f64,
    block: usize,
    /// Samples through the filter, and since it last (re)started.
    samples: u64,
    since_start: u64,
    correlation: f64,
    fit: FitSums,
}

/// How much of the filtered force the fit explains: exponentially weighted (the fit's own
/// forgetting) sums of the a-priori residual's square and of the force's variation about
/// its running mean, from a second after the filter (re)started.
#[derive(Debug, Clone, Copy, Default)]
struct FitSums {
    weight: f64,
    e2: f64,
    mean: f64,
    var: f64,
    /// Of the mass's regressor (the filtered acceleration): zero if nothing moved.
    acc2: f64,
}

/// A residual beyond this many times its running RMS enters the sums clipped (one spike
/// does not decide the check).
const RESIDUAL_CLIP: f64 = 5.0;

impl FitSums {
    fn add(&mut self, e: f64, y: f64, acc: f64, lambda: f64) {
        let clip = if self.weight > 100.0 {
            RESIDUAL_CLIP * RESIDUAL_CLIP * self.e2 / self.weight
        } else {
            f64::INFINITY
        };
        self.weight = lambda * self.weight + 1.0;
        self.e2 = lambda * self.e2 + (e * e).min(clip);
        let before = self.mean;
        self.mean += (y - before) / self.weight;
        self.var = lambda * self.var + (y - before) * (y - self.mean);
        self.acc2 = lambda * self.acc2 + acc * acc;
    }
}

impl Band {
    fn new(cfg: &RigidConfig, corner_hz: f64, period_s: f64) -> Self {
        let lambda_svf = 2.0 * std::f64::consts::PI * corner_hz;
        let lambda = if cfg.forgetting_time_s.is_finite() {
            (-period_s / cfg.forgetting_time_s).exp()
        } else {
            1.0
        };
        Self {
            filtered: Filtered::new(lambda_svf, period_s, cfg.coulomb_smoothing_m_s),
            core: None,
            initial_mass_kg: cfg.initial_mass_kg,
            lambda,
            block: (8.0 / (lambda_svf * period_s)).ceil() as usize,
            samples: 0,
            since_start: 0,
            correlation: 1.0 / (lambda_svf * period_s),
            fit: FitSums::default(),
        }
    }

    /// The regression starting from `offset_n`.
    fn core(&self, offset_n: f64) -> RlsCore<4> {
        let m = self.initial_mass_kg;
        RlsCore::new(
            SVector::from([m, 0.0, 0.0, offset_n]),
            SVector::from([m, 100.0, 20.0, 10.0_f64.max(offset_n.abs())]),
            self.lambda,
        )
        .with_block(self.block)
    }

    fn update(&mut self, s: &Sample, period: f64) {
        if !self.filtered.step(s, None, Default::default(), period) {
            // (Re)started: the filters settle again, the fit's sums start over.
            self.since_start = 0;
            self.fit = FitSums::default();
            return;
        }
        self.samples += 1;
        self.since_start += 1;
        if self.since_start < (4.0 * self.correlation) as u64 + 1 {
            return;
        }
        let fl = &self.filtered;
        let phi = SVector::from([fl.u.d(2), fl.u.d(1), fl.sgn.d(0), 1.0]);
        let y = fl.f.d(0);
        let core = match &mut self.core {
            Some(core) => core,
            None => {
                let core = self.core(y);
                self.core.insert(core)
            }
        };
        let e = core.update(&phi, y);
        if self.since_start as f64 * period > 1.0 {
            self.fit.add(e, y, phi[0], self.lambda);
        }
    }

    fn estimate(&self) -> RigidEstimate {
        let core = self.core.unwrap_or_else(|| self.core(0.0));
        let th = core.theta();
        let sd = core.std(self.correlation);
        RigidEstimate {
            samples: self.samples,
            mt_kg: th[0],
            fv_n_s_per_m: th[1],
            fc_n: th[2],
            offset_n: th[3],
            std: [sd[0], sd[1], sd[2], sd[3]],
        }
    }

    /// The fit's relative RMS residual over the force's variation; none before a second of
    /// sums, or where neither the force nor the slide varied.
    fn residual(&self, period: f64) -> Option<f64> {
        let f = &self.fit;
        (f.weight * period >= 1.0 && f.var > 0.0 && f.acc2 > 0.0).then(|| (f.e2 / f.var).sqrt())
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
    /// The fit's RMS residual over the RMS variation of the filtered force (about its
    /// running mean: an offset such as an axis's weight does not count as explained),
    /// weighted as the fit's forgetting, from a second after its filter started; none
    /// before that, or where neither the force nor the slide varied.
    pub residual: Option<f64>,
    /// Whether the two bands agree, within two combined σ and 1 % of the mass.
    pub same_mass: bool,
}

impl RigidCheck {
    /// Whether the fit leaves at most [`MAX_RESIDUAL`] of the force unexplained (none: not
    /// known yet).
    pub fn explained(&self) -> Option<bool> {
        self.residual.map(|r| r <= MAX_RESIDUAL)
    }

    /// The rigid model holds: both checks made and passed.
    pub fn consistent(&self) -> bool {
        self.same_mass && self.explained() == Some(true)
    }
}

/// How far below the fit's own corner the check's band lies.
const CHECK_BAND_RATIO: f64 = 4.0;

/// The largest relative residual of a rigid axis. Measured (`tests/numerics/ident_rls.rs`): 3.5 %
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
        RigidCheck {
            corner_hz: self.low_corner_hz,
            mt_kg: b.mt_kg,
            std_kg: b.std[0],
            residual: self.band.residual(self.period),
            same_mass: gap <= allowed,
        }
    }
}
