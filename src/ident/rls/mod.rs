//! Recursive least squares on state-variable-filtered signals (`docs/model.md` §8).
//!
//! Two regressions, linear in physical parameters, neither needing the TCP position:
//!
//! - force balance `F = M1 u'' + M2 y'' + Fv u' + Fc sgn(u') + c` (the friction terms are
//!   optional) gives `M1` and `M2`, hence `mu`;
//! - flexible mode `s² Y'' = wn² (s² U - Y'') + 2 xi wn s (s² U - Y'')` gives `wn²` and
//!   `2 xi wn`.
//!
//! Every signal passes through the same filter `λ⁴/(s + λ)⁴` ([`super::svf`]). Each
//! regression has exponential forgetting, a bound on its covariance (no wind-up) and an
//! excitation gate: when its regressors are not clearly above the noise floor that the
//! sensor figures give through the filter, the update is skipped — no forgetting either —
//! and the status says `insufficient_excitation`.
//!
//! [`RigidRls`] is the force balance of an axis without accelerometer:
//! `F = Mt u'' + Fv u' + Fc sgn(u') + offset` (what load-adaptive control identifies).
//!
//! This file is the two-mass RLS's state, its update and its gates; what it reports (σ,
//! the long memory's choice, status) is in `report.rs`, its settings in `config.rs`, the
//! residual monitor behind `disturbed` and the memories it goes back to in `monitor.rs`,
//! the errors-in-variables corrections in `eiv.rs`, the least squares, the filters (and
//! the force's shape inside the interval) and the rigid fit in their own files.
#![allow(non_snake_case)]

mod config;
mod eiv;
mod filtered;
mod least_squares;
mod long;
mod monitor;
mod report;
mod rigid;
mod travel;

pub use config::RlsConfig;

pub use least_squares::RlsCore;
pub use rigid::{RigidCheck, RigidConfig, RigidEstimate, RigidRls};

use super::band::{BandLimit, SecondModeWatch};
use super::lag::{CubicLag, LEAD_LOOP_PER_PERIOD, LagMatch, lead_matters};
use super::trend::{TrackingLag, Trend};
use super::{Estimate, Identifier};
use crate::model::ModalParams;
use crate::sample::Sample;
use eiv::{Eiv, Noise};
use filtered::Filtered;
use long::Long;
use nalgebra::{SMatrix, SVector};
use travel::Travel;

/// A residual ratio beyond this is an extreme reading, not a force: the filters restart.
const EXTREME_RATIO: f64 = 1e8;
/// Longest gap the filters bridge by interpolation [missing samples]; a longer one
/// restarts them.
pub const MAX_BRIDGED_SAMPLES: usize = 20;
/// The state-variable filter's default corner at most this share of the sample rate: the
/// regressions then learn from a band whose images of the content above the Nyquist
/// frequency (the motor force's steps) are small (`docs/model.md` §8.1; at 1 kHz a corner
/// of 150-250 Hz made the damping 2.5-11 % high, at several σ).
const MAX_CORNER_PER_RATE: f64 = 1.0 / 12.0;
/// Window of the fast residual monitor [s].
const DISTURBANCE_WINDOW_S: f64 = 0.02;

/// The force balance, the flexible mode and the parameters they gave; the long memory;
/// the flexible mode's and the force balance's moments.
type Snapshot = (
    RlsCore<5>,
    RlsCore<3>,
    ModalParams,
    Option<Long>,
    Eiv<3>,
    Eiv<2>,
);

/// One update of a flexible-mode regression and, where it was applied, of its moments.
fn learn_mode(
    core: &mut RlsCore<3>,
    eiv: &mut Eiv<3>,
    phi: &SVector<f64, 3>,
    y: f64,
    period: f64,
    noise: &Noise<3>,
) {
    let before = core.updates();
    core.update(phi, y);
    if core.updates() > before {
        eiv.step(phi, core.updates(), period, noise);
    }
}

/// The two-mass RLS identifier.
#[derive(Debug, Clone)]
pub struct Rls {
    cfg: RlsConfig,
    period: f64,
    filtered: Filtered,
    /// The scale and the force through the accelerometer's lag, when its bandwidth is given.
    lag: Option<LagMatch>,
    /// The same for the lead force, where the current loop is not stated and its shape
    /// matters ([`LEAD_LOOP_PER_PERIOD`], [`lead_matters`]).
    lead_lag: Option<LagMatch>,
    /// The scale through the lag as the sensor applies it, for the flexible mode (whose
    /// regression holds no force: `docs/model.md` §8.3), with its own band limit.
    mode_lag: Option<CubicLag>,
    mode_band: Option<BandLimit>,
    /// The accelerance watched for a second mode (`docs/model.md` §12.5), and, once one is
    /// named, the three signals kept below it.
    watch: SecondModeWatch,
    band: Option<BandLimit>,
    force: RlsCore<5>,
    mode: RlsCore<3>,
    /// The long memory's pair (`RlsConfig::long_memory_s`).
    long: Option<Long>,
    /// The flexible mode's moments and their errors-in-variables correction (`eiv.rs`),
    /// and what the sensors' white noise puts into the moments (`Rnn`, `c`).
    eiv: Eiv<3>,
    mode_noise: Noise<3>,
    /// The force balance's moments and its correction for the noise of `u''` (the scale's)
    /// and of `y''` (the accelerometer's), and what that noise puts into the moments.
    force_eiv: Eiv<2>,
    force_noise: Noise<2>,
    /// Noise floors of the regressors `u''_f`, `y''_f`, and the relative acceleration.
    floor: [f64; 3],
    /// Noise floors of `u'''_f - y'_f` and of `y'''_f`, the flexible mode's other
    /// regressor and its output (for its normalised residual).
    mode_floor: [f64; 2],
    /// The flexible mode's squared a-priori residual over its noise floor, averaged over
    /// `DISTURBANCE_WINDOW_S`: the fast monitor of forces the model does not explain.
    residual_ratio: f64,
    /// The accelerometer holds what the model does not explain: learning held.
    disturbed: bool,
    /// How long the monitor has been under `disturbed_ratio_below` while disturbed [s].
    calm_s: f64,
    /// The newest regressions remembered as consistent, and the one before (0.1–0.2 s
    /// older), with their parameters.
    last_good: Option<Snapshot>,
    older_good: Option<Snapshot>,
    power: [f64; 3],
    samples: u64,
    /// `samples` when the filters last started (they settle before anything is learnt).
    started_at: u64,
    /// Times the filters were restarted after overflowing.
    restarts: u64,
    t: f64,
    correlation: f64,
    last_valid: ModalParams,
    /// How fast the parameters move: the forgetting lags a moving parameter by about its
    /// memory times this rate, an allowance added to the stated σ.
    trend: Trend,
    /// That lag on a travelling slide, from the map's slope and the velocity.
    tracking: TrackingLag,
    /// Whether the slide has travelled, and is slow after it (the force balance's gate).
    travel: Travel,
    /// After a lapse of the excitation while the slide was stuck: how long every gate has
    /// been open since [s]; trust returns once that is the forgetting's memory (`None`: no
    /// lapse pending).
    regained_s: Option<f64>,
    /// How long the RLS has learnt with every gate open since the long memory was last set
    /// back (a lapse while stuck, a disturbance, a restart, a named second mode) [s]: the
    /// long memory is reported only once this is its memory.
    clean_s: f64,
}

fn logs(p: &ModalParams) -> [f64; 4] {
    [p.wn().ln(), p.xi().ln(), p.m1().ln(), p.mu().ln()]
}

fn sq(v: f64) -> f64 {
    v * v
}

impl Rls {
    /// A two-mass RLS for samples at period `period_s`.
    pub fn new(cfg: RlsConfig, period_s: f64) -> Self {
        let p = cfg.initial;
        let corner = cfg.svf_corner_hz.unwrap_or(
            (3.0 * p.resonance_rad_s() / (2.0 * std::f64::consts::PI))
                .max(50.0)
                .min(MAX_CORNER_PER_RATE / period_s),
        );
        let lambda_svf = 2.0 * std::f64::consts::PI * corner;
        let mut filtered = Filtered::new(lambda_svf, period_s, cfg.coulomb_smoothing_m_s);
        // Where the loop is not stated and its shape matters, the lead force beside the
        // linear one (half their masses' difference goes into the masses' σ).
        let lead = cfg.current_loop_time_constant_s.is_none()
            && lead_matters(p.resonance_rad_s(), period_s);
        if lead {
            filtered.f_lead = Some(crate::ident::svf::Svf::default());
        }
        let forget = (-period_s / cfg.forgetting_time_s).exp();
        // Batch-means blocks of eight filter time constants.
        let block = (8.0 / (lambda_svf * period_s)).ceil() as usize;
        let force = RlsCore::new(
            SVector::from([p.m1(), p.m2(), 0.0, 0.0, 0.0]),
            SVector::from([p.m1(), p.m2(), 100.0, 20.0, 10.0]),
            forget,
        )
        .with_block(block);
        let force = if lead { force.with_shadow() } else { force };
        let mode = RlsCore::new(
            SVector::from([sq(p.wn()), 2.0 * p.xi() * p.wn(), 0.0]),
            // The third figure is `wn² b` for an accelerometer bias `b` (0.1 m/s² scale).
            SVector::from([sq(p.wn()), 2.0 * p.xi() * p.wn(), 0.1 * sq(p.wn())]),
            forget,
        )
        .with_block(block);
        let long = cfg
            .long_memory_s
            .map(|memory_s| Long::from_short(mode, period_s, memory_s));
        let d = &filtered.design;
        let su = (sq(cfg.noise.scale_resolution_m) / 12.0).sqrt();
        let sa = cfg.noise.acc_noise_m_s2;
        let floor = [
            su * d.noise_gain(2),
            sa * d.noise_gain(0),
            (sq(su * d.noise_gain(2)) + sq(sa * d.noise_gain(0))).sqrt(),
        ];
        let mode_floor = [
            (sq(su * d.noise_gain(3)) + sq(sa * d.noise_gain(1))).sqrt(),
            sa * d.noise_gain(2),
        ];
        // The flexible mode's regressors `[rel.0, rel.1, 1]` and output `a2` (`update`):
        // derivatives 2, 3 of the filtered scale less derivatives 0, 1 of the filtered
        // acceleration, and derivative 2 of the latter; scale noise q, accelerometer noise n.
        let (qq, nn) = (sq(su), sq(sa));
        let c = |i: usize, j: usize| d.noise_cov(i, j);
        let mut rnn = SMatrix::<f64, 3, 3>::zeros();
        rnn[(0, 0)] = qq * c(2, 2) + nn * c(0, 0);
        rnn[(1, 1)] = qq * c(3, 3) + nn * c(1, 1);
        rnn[(0, 1)] = qq * c(2, 3) + nn * c(0, 1);
        rnn[(1, 0)] = rnn[(0, 1)];
        let cross = SVector::from([-nn * c(2, 0), -nn * c(2, 1), 0.0]);
        // The force balance's masses, regressors `u''_f` and `y''_f`: the scale's noise in
        // the first, the accelerometer's in the second; the force's noise is in its output
        // alone and biases nothing. Corrected on their own block of the moments: the
        // friction's regressors hardly correlate with the accelerations, and on a parked
        // slide they are collinear with each other (the smoothed sign is the velocity).
        let frn = SMatrix::<f64, 2, 2>::from_diagonal(&SVector::from([qq * c(2, 2), nn * c(0, 0)]));
        Self {
            period: period_s,
            correlation: 1.0 / (lambda_svf * period_s),
            filtered,
            lag: cfg
                .noise
                .acc_bandwidth_hz
                .map(|hz| LagMatch::new(hz).with_current_loop(cfg.current_loop_time_constant_s)),
            lead_lag: cfg.noise.acc_bandwidth_hz.filter(|_| lead).map(|hz| {
                LagMatch::new(hz).with_current_loop(Some(LEAD_LOOP_PER_PERIOD * period_s))
            }),
            mode_lag: cfg.noise.acc_bandwidth_hz.map(CubicLag::new),
            mode_band: None,
            watch: SecondModeWatch::new(),
            band: None,
            force,
            mode,
            long,
            eiv: Eiv::new(cfg.forgetting_time_s),
            mode_noise: (rnn, cross),
            force_eiv: Eiv::new(cfg.forgetting_time_s).joint(),
            force_noise: (frn, SVector::zeros()),
            floor,
            mode_floor,
            residual_ratio: 1.0,
            disturbed: false,
            calm_s: 0.0,
            last_good: None,
            older_good: None,
            power: [0.0; 3],
            samples: 0,
            started_at: 0,
            restarts: 0,
            t: 0.0,
            last_valid: p,
            trend: Trend::default(),
            tracking: TrackingLag::default(),
            travel: Travel::new(period_s),
            regained_s: None,
            clean_s: 0.0,
            cfg,
        }
    }

    /// The excitation of each regressor over its noise floor: `[u''_f, y''_f, u''_f - y''_f]`.
    pub fn excitations(&self) -> [f64; 3] {
        std::array::from_fn(|i| self.power[i].sqrt() / self.floor[i].max(f64::MIN_POSITIVE))
    }

    /// A second mode above the first, once named [Hz] (`docs/model.md` §12.5).
    pub fn second_mode_hz(&self) -> Option<f64> {
        self.watch.named_hz()
    }

    /// Friction and offset from the force balance: `[Fv, Fc, offset]`.
    pub fn friction(&self) -> [f64; 3] {
        let th = self.force_corrected(self.force.theta()).0;
        [th[2], th[3], th[4]]
    }

    /// Starts the filters again at the next sample, the excitation and residual measures
    /// with them; the estimate is held.
    fn restart_filters(&mut self) {
        self.filtered.restart();
        if let Some(lag) = &mut self.lag {
            lag.restart();
        }
        if let Some(lag) = &mut self.mode_lag {
            lag.restart();
        }
        if let Some(lag) = &mut self.lead_lag {
            lag.restart();
        }
        self.power = [0.0; 3];
        self.residual_ratio = 1.0;
        self.started_at = self.samples;
        self.restarts += 1;
        // Whatever looked like travel may have been the extreme reading.
        self.travel.reset();
        self.regained_s = None;
        self.reseed_long();
    }

    /// The flexible mode's estimate `θ` with the errors-in-variables bias taken out by the
    /// moments `eiv` of its regression, and the factor that widens its σ (`eiv.rs`); as it
    /// is below a second mode (the band limit colours the noise).
    fn corrected(&self, th: SVector<f64, 3>, eiv: &Eiv<3>) -> (SVector<f64, 3>, f64) {
        if self.band.is_some() {
            (th, 1.0)
        } else {
            eiv.apply(th)
        }
    }

    /// The force balance's estimate `θ` with the errors-in-variables bias of the masses
    /// taken out (`eiv.rs`), and the factor that widens their σ; as it is below a second
    /// mode.
    fn force_corrected(&self, th: SVector<f64, 5>) -> (SVector<f64, 5>, f64) {
        if self.band.is_some() {
            return (th, 1.0);
        }
        let (masses, widen) = self.force_eiv.apply(SVector::from([th[0], th[1]]));
        let mut out = th;
        out[0] = masses[0];
        out[1] = masses[1];
        (out, widen)
    }

    /// The covariances of both regressions (scaled units; for checks).
    pub fn covariances(&self) -> (SMatrix<f64, 5, 5>, SMatrix<f64, 3, 3>) {
        (self.force.covariance(), self.mode.covariance())
    }
}

impl Identifier for Rls {
    fn update(&mut self, s: &Sample) {
        let finite = s.t.is_finite()
            && s.u.is_finite()
            && s.f.is_finite()
            && s.ddy.is_none_or(f64::is_finite);
        if !finite || s.ddy.is_none() {
            return;
        }
        let mut um = self.mode_lag.as_mut().map(|lag| lag.apply(s.t, s.u));
        // The lead force through the lag (before the sample is replaced by its lagged one).
        let lead_lagged = self.lead_lag.as_mut().map(|lag| {
            let f = lag.apply(s).f;
            (lag.force_shape(), f)
        });
        let matched;
        let s = match &mut self.lag {
            Some(lag) => {
                matched = lag.apply(s);
                &matched
            }
            None => s,
        };
        // The matched force and acceleration watched for a second mode; once one is
        // named, all three signals below it, the filters started again on them.
        if self.watch.push(s) {
            // The watch's own sighting is not a reason to skip its check.
            let e = self.estimate_with(false);
            if !e.status.is_trusted() {
                self.watch.skip();
            } else if let Some(hz) = self.watch.check(&e.params) {
                self.band = Some(BandLimit::warmed(hz, self.watch.history()));
                // Below the mode the regressors change: new moments, a new long memory.
                self.eiv = Eiv::new(self.cfg.forgetting_time_s);
                self.force_eiv = Eiv::new(self.cfg.forgetting_time_s).joint();
                self.tracking.restart_regression();
                self.reseed_long();
                self.mode_band = um.map(|_| BandLimit::warmed(hz, self.watch.history()));
                self.filtered.restart();
                self.power = [0.0; 3];
                self.residual_ratio = 1.0;
                self.started_at = self.samples;
            }
        }
        if let (Some(band), Some(v)) = (&mut self.mode_band, um) {
            um = Some(band.apply(&Sample { u: v, ..*s }).u);
        }
        let banded;
        let s = match &mut self.band {
            Some(band) => {
                banded = band.apply(s);
                &banded
            }
            None => s,
        };
        let shapes = self.force_shapes(s, lead_lagged);
        if !self.filtered.step(s, um, shapes, self.period) {
            // Started again (a long gap): the filters settle before anything is learnt.
            if let Some(band) = &mut self.band {
                band.restart();
            }
            if let Some(band) = &mut self.mode_band {
                band.restart();
            }
            self.started_at = self.samples;
            self.power = [0.0; 3];
            return;
        }
        self.samples += 1;
        self.t = s.t;
        let fl = &self.filtered;
        let u2 = fl.u.d(2);
        let (a0, a1, a2) = (fl.a.d(0), fl.a.d(1), fl.a.d(2));
        let rel = (fl.um(2) - a0, fl.um(3) - a1);
        let alpha = (self.period / self.cfg.excitation_window_s).min(1.0);
        for (p, v) in self.power.iter_mut().zip([u2, a0, rel.0]) {
            *p += alpha * ((v * v).min(f64::MAX) - *p);
        }
        if !(self.filtered.finite() && self.power.iter().all(|p| p.is_finite())) {
            // Overflowed on extreme (finite) input: the filters restart at the next
            // sample, the excitation measure with them; the estimate is held.
            self.restart_filters();
            return;
        }
        let exc = self.excitations();
        let threshold = self.cfg.excitation_threshold;
        // Stuck after travel, the slide's micro-motion in the friction's stick keeps the
        // regressors about their gates; the flexible mode learns on whenever its own gate
        // is open, also while another's is closed. After such a lapse the estimate is not
        // trusted again until every gate has been open for the forgetting's memory.
        if exc.iter().all(|&x| x >= threshold) {
            if let Some(t) = &mut self.regained_s {
                *t += self.period;
                if *t >= self.cfg.forgetting_time_s {
                    self.regained_s = None;
                }
            }
        } else if self.travel.stuck {
            self.regained_s = Some(0.0);
        }
        // Wait for the filters to settle (four time constants) before learning.
        if self.samples - self.started_at < (4.0 * self.correlation) as u64 + 1 {
            return;
        }
        if exc[2] >= threshold {
            // The flexible mode's a-priori residual against what the noise alone gives.
            let th = self.mode.theta();
            let e = a2 - (th[0] * rel.0 + th[1] * rel.1 + th[2]);
            let ratio = (e * e / self.mode_noise_variance()).min(1e12);
            let beta = (self.period / DISTURBANCE_WINDOW_S).min(1.0);
            if ratio.is_finite() {
                self.residual_ratio += beta * (ratio - self.residual_ratio);
            }
            if self.residual_ratio > EXTREME_RATIO {
                // No force on a machine does this: an extreme reading (1e300) rings in the
                // filters for seconds. Start them again, as after an overflow.
                self.restart_filters();
                self.disturbed = true;
                self.calm_s = 0.0;
                return;
            }
            self.watch_disturbance();
        }
        if self.disturbed {
            self.clean_s = 0.0;
            // Held at the last consistent state; with none yet (a start far off, whose
            // residuals are large before anything is learnt), there is nothing to hold
            // and it learns on, `disturbed` until its residuals are consistent.
            if self.last_good.is_some() {
                return;
            }
        }
        // Once the slide has travelled, the force balance waits while it is slow by its
        // travel speed (a stop) or by its own (a reversal's zero crossing).
        let v = self.filtered.u.d(1);
        let stuck = self.travel.step(v, self.period, self.cfg.reversal_gate_m_s);
        let fl = &self.filtered;
        if exc[0] >= threshold && exc[1] >= threshold && !stuck {
            let friction = if self.cfg.friction { 1.0 } else { 0.0 };
            // The scale as the sensor's lag applies it (the cubic's, not the linear
            // hold's `sinc²` on top of the lag), as the flexible mode takes it
            // (`docs/model.md` §8.1).
            let u2 = fl.um(2);
            let phi = SVector::from([
                u2,
                a0,
                friction * fl.u.d(1),
                friction * fl.sgn.d(0),
                friction,
            ]);
            let before = self.force.updates();
            let y = fl.force();
            self.force
                .update_pair(&phi, y, fl.force_lead().unwrap_or(y));
            let updates = self.force.updates();
            // The moments of the updates applied (an outlier's is not).
            if updates > before {
                let masses = SVector::from([phi[0], phi[1]]);
                self.force_eiv
                    .step(&masses, updates, self.period, &self.force_noise);
            }
        }
        if exc[2] >= threshold {
            self.tracking.step(self.period, true);
            let phi = SVector::from([rel.0, rel.1, 1.0]);
            let (period, noise) = (self.period, &self.mode_noise);
            learn_mode(&mut self.mode, &mut self.eiv, &phi, a2, period, noise);
            // Reported only on a slide that has not travelled: not stepped once it has.
            if let Some(long) = self.long.as_mut().filter(|_| !self.travel.moved) {
                learn_mode(&mut long.mode, &mut long.eiv, &phi, a2, period, noise);
            }
        }
        // The long memory's clock: time learning with every gate open. A lapse while stuck
        // (the micro-motion's marginal data), a disturbance, a restart and a named second
        // mode set it back; a plain lapse of the excitation does not (neither memory learns
        // from it, and both hold what they had).
        if stuck && exc.iter().any(|&x| x < threshold) {
            self.clean_s = 0.0;
        } else if exc.iter().all(|&x| x >= threshold) {
            self.clean_s += self.period;
        }
        let th_f = self.force_corrected(self.force.theta()).0;
        let th_m = self.corrected(self.mode.theta(), &self.eiv).0;
        if th_m[0] > 0.0 {
            let wn = th_m[0].sqrt();
            if let Ok(p) = ModalParams::new(
                wn,
                (th_m[1] / (2.0 * wn)).clamp(1e-4, 0.99),
                th_f[0],
                th_f[1] / th_f[0],
            ) {
                self.last_valid = p;
            }
        }
        let due = self.trend.due(self.t);
        self.trend.follow(self.t, logs(&self.last_valid));
        if due {
            let memory = [self.cfg.forgetting_time_s; 4];
            let rate = self.trend.rate();
            self.tracking
                .follow(self.t, s.u, logs(&self.last_valid), rate, memory);
        }
        // The long memory's parameters only where its trend takes a point (every 0.1 s).
        let long_params = self
            .long
            .filter(|l| !self.travel.moved && l.trend.due(self.t))
            .and_then(|l| l.params(&self.last_valid, self));
        if let (Some(long), Some(p)) = (&mut self.long, long_params) {
            long.follow(self.t, &p, &self.last_valid);
        }
        let every = ((self.cfg.remember_every_s / self.period) as u64).max(1);
        if self.mode.updates() > 0
            && !self.disturbed
            && self.residual_ratio < self.cfg.disturbed_ratio_below
            && self.samples.is_multiple_of(every)
        {
            self.older_good = self.last_good.replace(self.snapshot());
        }
    }

    fn estimate(&self) -> Estimate {
        self.estimate_with(true)
    }
}
