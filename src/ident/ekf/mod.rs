//! The 8-state extended Kalman filter of `docs/model.md` §7 (the paper's equations
//! (4)–(5), corrected).
//!
//! State `X = [u, y, u', y', ln wn, ln xi, ln M1, ln mu]`; positions are kept relative to
//! the first scale reading, the parameters in logarithms so that they stay positive
//! (`xi` is also kept below 1). Inputs `F` and `y''_meas`; measurements `z = [u, y'']` with
//! `y'' = wn² (u - y) + 2 xi wn (u' - y')`.
//!
//! Math notes:
//! - Mean propagation: fourth-order Runge-Kutta over the sample interval with the inputs
//!   interpolated linearly between consecutive samples (first-order hold). Forward Euler
//!   with held inputs biases `xi` by some 20 % (`docs/model.md` §7.2); this does not.
//!   With the accelerometer's bandwidth given, the force inside the interval is the lag's
//!   exact response to it (`LagMatch::force_shape`) and the scale is lagged from the cubic
//!   through its readings (`CubicLag`, `docs/model.md` §10.3).
//! - Covariance: `P ← Φ P Φᵀ + Qd`, `Φ = I + Fc T + (Fc T)²/2` from the continuous
//!   Jacobian `Fc` (the Jacobian only feeds the gain). The two measurements are applied
//!   one at a time (their noises are independent), each in Joseph form
//!   `P ← (I - k h) P (I - k h)ᵀ + k r kᵀ`, expanded to `O(n²)` for a row `h`.
//! - Process noise: force noise and unmodelled slide forces `σF² + σd²` act on the slide
//!   acceleration, accelerometer noise on the TCP acceleration, each held over a sample;
//!   each parameter is a random walk with `σ` per square-root second on its logarithm.
//!
//! This file is the filter's state, its per-sample update and resets (read together: they
//! share the state indices and the covariance's structure). The inputs through the
//! accelerometer's lag and a band limit are in `inputs.rs`, the corrections (scale,
//! accelerometer, Joseph form) in `correct.rs`, the prediction in `predict.rs`, the structured covariance product in
//! `covariance.rs`, the innovation monitor (`disturbed`, the TCP force) in `monitor.rs`,
//! the settings in `config.rs`, the slide disturbance in `disturbance.rs`, the slide
//! mass's correction for the force's noise in `eiv.rs`, what it reports (σ, status) in
//! `report.rs`.
#![allow(non_snake_case)]

mod acc_noise;
mod config;
mod correct;
mod covariance;
mod disturbance;
mod eiv;
mod inputs;
mod lead;
mod matching;
mod monitor;
mod predict;
mod report;

pub use config::{EkfConfig, EkfPolicy};
use covariance::{PD_CHECK_EVERY, all_finite, positive_definite};
use disturbance::Disturbance;
use eiv::{ForceBand, ForceMoments};
use matching::ForceMatch;

use super::band::{BandLimit, SecondModeWatch};
use super::lag::{CubicLag, LagMatch};
use super::trend::{TrackingLag, Trend};
use super::{Estimate, Identifier};
use crate::model::{ModalParams, PerParam};
use crate::sample::Sample;
use nalgebra::{SMatrix, SVector};

type Vector8 = SVector<f64, 8>;
type Matrix8 = SMatrix<f64, 8, 8>;

/// The sample intervals whose shortest is taken as the period (as the lead force's gate).
pub(super) const FIRST_INTERVALS: u32 = 8;

const U: usize = 0;
const Y: usize = 1;
const DU: usize = 2;
const DY: usize = 3;
const WN: usize = 4;
const XI: usize = 5;
const M1: usize = 6;
const MU: usize = 7;

/// Where the accelerometer's row `∂y''/∂X` has entries.
const ACC_ROW: [usize; 6] = [U, Y, DU, DY, WN, XI];

/// After the band limit begins, the motion states settle on the filtered signals for this
/// long before the parameters learn again [s].
const BAND_SETTLE_S: f64 = 0.2;

/// Largest damping ratio the filter will hold.
const XI_MAX: f64 = 0.99;

/// The extended Kalman filter.
#[derive(Debug, Clone)]
pub struct Ekf {
    disturbance: Option<Disturbance>,
    /// The scale and the force through the accelerometer's lag, when its bandwidth is given.
    lag: Option<LagMatch>,
    /// The scale through the same lag as the sensor applies it, to the cubic through the
    /// last four readings (`docs/model.md` §10.3): the linear hold of `lag` would carry its
    /// `sinc²(ωT/2)`, which the accelerometer's samples do not.
    scale_lag: Option<CubicLag>,
    /// The accelerance watched for a second mode (`docs/model.md` §12.5), and, once one is
    /// named, the three signals kept below it; the motion restarts at the next sample.
    watch: SecondModeWatch,
    band: Option<BandLimit>,
    band_engaged: bool,
    /// How long the parameters are still held after the band limit began [s]: the motion
    /// states settle on the filtered signals first.
    band_settle_s: f64,
    /// The share of a sensor's white-noise variance the band limit lets through (1
    /// without one).
    band_var: f64,
    cfg: EkfConfig,
    x: Vector8,
    P: Matrix8,
    /// The covariance of the estimate's error given the axis does not change: `P`'s
    /// recursion with the gains the filter actually applied but without the parameters'
    /// random walk (`docs/model.md` §6.4). `P` sets the gains (the filter must be ready for a
    /// change); `Pe`, with the lag behind a parameter that does move, is what is reported.
    Pe: Matrix8,
    /// The part of `Pe` that one N² of unmodelled slide force drives (the same recursion,
    /// that force its only noise): `Pe` less `σd² Pd` plus `θ̂ Pd` is reported, `θ̂` the
    /// variance the innovations show (`matching.rs`).
    Pd: Matrix8,
    /// The covariance of the estimate's error with the noise of the last accelerometer
    /// reading applied (`E[e n]`, `docs/model.md` §13.1): the same noise drives the TCP's
    /// motion (the measured acceleration is its input) and the accelerometer's row, and
    /// `Pe` carries the correlation (`acc_noise.rs`).
    acc_cross: Vector8,
    force_match: ForceMatch,
    /// The shortest of the first [`FIRST_INTERVALS`] sample intervals, and how many came.
    shortest_first_dt: f64,
    first_intervals: u32,
    /// How fast the parameters move (the tracking lag in the stated σ).
    trend: Trend,
    /// The lag behind parameters that move, from the slide's travel or the trend.
    tracking: TrackingLag,
    origin: f64,
    previous: Option<Sample>,
    samples: u64,
    t: f64,
    /// The last sample interval [s].
    dt: f64,
    nis: f64,
    excitation_power: f64,
    resets: u64,
    /// An outlier this sample: check the covariance is still positive definite.
    check_covariance: bool,
    /// An innovation beyond the outlier gate this sample (a disturbance).
    outlier: bool,
    /// Samples since the last reset (for the `diverged` status hold).
    since_reset: u64,
    /// The newest state remembered as consistent, and the one before it (0.1–0.2 s older:
    /// the newest may already hold the first samples of a disturbance).
    last_good: Option<(Vector8, Matrix8)>,
    older_good: Option<(Vector8, Matrix8)>,
    /// The newest state remembered while every σ was within `EkfPolicy::settled_factor`
    /// of its `converged` threshold: where a reset goes after a long disturbance
    /// (`EkfPolicy::disturbed_reset_s`).
    settled: Option<(Vector8, Matrix8)>,
    /// The innovations hold what the model does not explain: parameters held.
    disturbed: bool,
    /// How long the filter has been disturbed without a break [s].
    disturbed_s: f64,
    /// How long the innovations have been consistent again while disturbed [s].
    calm_s: f64,
    /// The mean NIS of the scale and of the accelerometer alone (same window as `nis`).
    nis_scale: f64,
    nis_acc: f64,
    /// An innovation of the accelerometer beyond the outlier gate this sample.
    acc_outlier: bool,
    /// A force on the TCP (`docs/model.md` §12.4): the accelerometer's innovations are
    /// inconsistent while the scale's are not. The accelerometer then only drives the TCP's
    /// motion; the parameters learn from the slide's equation, which that force does not
    /// enter.
    tcp_force: bool,
    /// How long the accelerometer has been consistent again under a TCP force [s].
    tcp_calm_s: f64,
    /// The variance of `ln mu` when the TCP force began, grown by `mu`'s random walk since:
    /// the slide's equation says nothing of how `mu` and `wn` share the stiffness, so
    /// neither may be reported better known than this (`docs/model.md` §12.4).
    ratio_var: f64,
    /// Time since the last interval longer than 1.5 times the one before [s]: across
    /// dropped samples the TCP's motion is integrated from an interpolated acceleration, so
    /// an inconsistent accelerometer just after a gap is no sign of a TCP force.
    since_gap_s: f64,
    /// The force regressor's moments over the samples the masses learnt from: the
    /// correction of `M1` for the force's noise (`eiv.rs`).
    force_moments: ForceMoments,
    /// The force's high band and its signal share, for the sensitivity to `M1` (`eiv.rs`).
    force_band: ForceBand,
    /// The second filter on the lead force, where the current loop is not stated and the
    /// period is long (`lead.rs`).
    lead: lead::Lead,
}

fn sq(v: f64) -> f64 {
    v * v
}

/// Which parameters a measurement may not move.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Held {
    None,
    /// `M1` and `mu`: the slide's force balance is not to be trusted.
    Masses,
    /// All four.
    All,
}

impl Held {
    fn states(self) -> std::ops::Range<usize> {
        match self {
            Held::None => 8..8,
            Held::Masses => M1..8,
            Held::All => WN..8,
        }
    }
}

impl Ekf {
    /// A filter that starts from `cfg.initial`.
    pub fn new(cfg: EkfConfig) -> Self {
        let disturbance = cfg.disturbance_bandwidth_hz.map(|hz| {
            let w = 2.0 * std::f64::consts::PI * hz;
            Disturbance::new(w)
        });
        let mut ekf = Self {
            disturbance,
            lag: cfg
                .noise
                .acc_bandwidth_hz
                .map(|hz| LagMatch::new(hz).with_current_loop(cfg.current_loop_time_constant_s)),
            scale_lag: cfg.noise.acc_bandwidth_hz.map(CubicLag::new),
            watch: SecondModeWatch::new(),
            band: None,
            band_engaged: false,
            band_settle_s: 0.0,
            band_var: 1.0,
            x: Vector8::zeros(),
            P: Matrix8::zeros(),
            Pe: Matrix8::zeros(),
            Pd: Matrix8::zeros(),
            acc_cross: Vector8::zeros(),
            force_match: ForceMatch::new(sq(cfg.noise.unmodelled_force_n)),
            shortest_first_dt: f64::INFINITY,
            first_intervals: 0,
            trend: Trend::default(),
            tracking: TrackingLag::default(),
            origin: 0.0,
            previous: None,
            samples: 0,
            t: 0.0,
            dt: 1e-4,
            nis: 1.0,
            excitation_power: 0.0,
            resets: 0,
            check_covariance: false,
            outlier: false,
            since_reset: u64::MAX,
            last_good: None,
            older_good: None,
            settled: None,
            disturbed_s: 0.0,
            disturbed: false,
            calm_s: 0.0,
            nis_scale: 1.0,
            nis_acc: 1.0,
            acc_outlier: false,
            tcp_force: false,
            tcp_calm_s: 0.0,
            ratio_var: 0.0,
            since_gap_s: 0.0,
            force_moments: ForceMoments::default(),
            force_band: ForceBand::default(),
            lead: lead::Lead::new(cfg.current_loop_time_constant_s.is_some()),
            cfg,
        };
        ekf.set_parameters(ekf.cfg.initial, ekf.cfg.initial_rel_std);
        ekf
    }

    fn set_parameters(&mut self, p: ModalParams, rel_std: PerParam<f64>) {
        let rel_std = rel_std.to_array();
        self.x[WN] = p.wn().ln();
        self.x[XI] = p.xi().max(1e-4).ln();
        self.x[M1] = p.m1().ln();
        self.x[MU] = p.mu().ln();
        for i in 0..4 {
            for j in 0..8 {
                self.P[(4 + i, j)] = 0.0;
                self.P[(j, 4 + i)] = 0.0;
            }
            // Relative std s on θ is about s on ln θ for small s; ln(1 + s) otherwise.
            self.P[(4 + i, 4 + i)] = sq((1.0 + rel_std[i]).ln());
        }
        self.copy_block(4..8);
    }

    /// `Pe` takes `P`'s rows and columns `block` (after `P` was set there), a prior that
    /// no unmodelled force has driven yet (`Pd` zero there).
    fn copy_block(&mut self, block: std::ops::Range<usize>) {
        for i in block.clone() {
            for j in 0..8 {
                self.Pe[(i, j)] = self.P[(i, j)];
                self.Pe[(j, i)] = self.P[(j, i)];
                self.Pd[(i, j)] = 0.0;
                self.Pd[(j, i)] = 0.0;
            }
            self.acc_cross[i] = 0.0;
        }
        self.prior_as_stated(block);
    }

    fn motion_reset(&mut self, s: &Sample) {
        if let Some(d) = &mut self.disturbance {
            d.f.start(s.f);
            d.u.start(s.u);
            d.a.start(s.ddy.unwrap_or(0.0));
            d.sgn.start(0.0);
            d.value = 0.0;
            d.travelled = false;
            d.moved = false;
            d.slowed_s = None;
        }
        self.origin = s.u;
        self.x[U] = 0.0;
        self.x[Y] = 0.0;
        self.x[DU] = 0.0;
        self.x[DY] = 0.0;
        let noise = &self.cfg.noise;
        let var = [sq(noise.scale_resolution_m).max(1e-18), 1e-8, 1e-4, 1e-4];
        for i in 0..4 {
            for j in 0..8 {
                self.P[(i, j)] = 0.0;
                self.P[(j, i)] = 0.0;
            }
            self.P[(i, i)] = var[i];
        }
        self.copy_block(0..4);
    }

    /// The accelerometer's noise in the band the filter sees [m/s²]: the sensor's, or, below
    /// a second mode, what the band limit lets through (the excitation is measured against
    /// it).
    pub(super) fn acc_noise_in_band(&self) -> f64 {
        let noise = self.cfg.noise.acc_noise_m_s2;
        self.band
            .as_ref()
            .map_or(noise, |b| noise * b.noise_gain(self.dt))
    }

    fn params(&self) -> (f64, f64, f64, f64) {
        (
            self.x[WN].exp(),
            self.x[XI].exp(),
            self.x[M1].exp(),
            self.x[MU].exp(),
        )
    }

    /// The parameters and their covariance from a remembered state, the variances
    /// multiplied by `widen`; the motion states keep theirs (cross terms dropped).
    fn restore_parameters(&mut self, (x, P): &(Vector8, Matrix8), widen: f64) {
        for i in 4..8 {
            self.x[i] = x[i];
            for j in 0..8 {
                self.P[(i, j)] = if j >= 4 { P[(i, j)] } else { 0.0 };
                self.P[(j, i)] = self.P[(i, j)];
            }
            self.P[(i, i)] *= widen;
        }
        self.copy_block(4..8);
    }

    fn healthy(&self) -> bool {
        all_finite(self.x.as_slice()) && positive_definite(&self.P)
    }

    /// Back to the last good estimate (or the initial guess), motion restarted at `s`.
    fn reset(&mut self, s: &Sample) {
        self.resets += 1;
        self.since_reset = 0;
        self.tracking.restart_regression();
        // Whatever looked like travel may have been the fault.
        if let Some(d) = &mut self.disturbance {
            d.moved = false;
            d.stuck = false;
            d.speed_changing = false;
        }
        let motion_ok = (0..4).all(|i| self.x[i].is_finite())
            && positive_definite(&self.P.fixed_view::<4, 4>(0, 0).into_owned());
        match self.last_good {
            Some(good) => {
                // The parameters (and their covariance) of the last good estimate, widened:
                // whatever went wrong may have been a change of the axis.
                self.restore_parameters(&good, self.cfg.policy.reset_param_variance_factor);
            }
            None => {
                let initial = self.cfg.initial;
                self.set_parameters(initial, self.cfg.initial_rel_std);
            }
        }
        if motion_ok {
            // The motion goes on: keep its states, make them less certain.
            for i in 0..4 {
                self.P[(i, i)] *= self.cfg.policy.reset_motion_variance_factor;
            }
        } else {
            self.motion_reset(s);
        }
        self.Pe = self.P;
        self.prior_as_stated(0..8);
        self.Pd = Matrix8::zeros();
        self.acc_cross = Vector8::zeros();
        self.nis = 1.0;
        self.nis_scale = 1.0;
        self.nis_acc = 1.0;
        self.tcp_force = false;
    }

    /// The a-posteriori state, positions in absolute coordinates: `[u, y, u', y']`.
    pub fn motion_state(&self) -> [f64; 4] {
        [
            self.x[U] + self.origin,
            self.x[Y] + self.origin,
            self.x[DU],
            self.x[DY],
        ]
    }

    /// The covariance of the estimate's error for an axis that does not change (`Pe`:
    /// the filter's recursion with the gains it applied, the noises as they enter, the
    /// stated unmodelled slide force; `docs/model.md` §13.1), in the state's units (the
    /// parameters' logarithms). What is reported is built on it (`Estimate::std`).
    pub fn error_covariance(&self) -> Matrix8 {
        self.Pe
    }

    /// The covariance of the state (for checks: symmetric positive definite).
    pub fn covariance(&self) -> Matrix8 {
        self.P
    }
}

impl Identifier for Ekf {
    fn update(&mut self, s: &Sample) {
        let finite = s.t.is_finite()
            && s.u.is_finite()
            && s.f.is_finite()
            && s.ddy.is_none_or(f64::is_finite);
        if !finite {
            return;
        }
        let mut lead = std::mem::replace(&mut self.lead, lead::Lead::Off);
        lead.step(self, s);
        self.lead = lead;
        let dt = self.previous.map_or(f64::NAN, |p| s.t - p.t);
        let bridged = dt > 0.0 && dt < self.cfg.policy.max_step_s;
        let conditioned = self.condition(s, bridged);
        let s = &conditioned;
        if std::mem::take(&mut self.band_engaged) && self.previous.is_some() {
            // The filters start at this sample: so does the motion, as after a gap.
            self.motion_reset(s);
            self.previous = Some(*s);
            self.since_gap_s = 0.0;
            self.band_settle_s = BAND_SETTLE_S;
            self.band_var = self
                .band
                .as_ref()
                .map_or(1.0, |b| b.noise_gain(self.dt).powi(2));
            return;
        }
        let Some(prev) = self.previous else {
            self.motion_reset(s);
            self.previous = Some(*s);
            self.samples = 1;
            self.t = s.t;
            return;
        };
        let dt = s.t - prev.t;
        if !(dt > 0.0 && dt < self.cfg.policy.max_step_s) {
            // Out of order, repeated, or a long gap: restart the motion states here.
            self.motion_reset(s);
            self.previous = Some(*s);
            return;
        }
        self.samples += 1;
        self.t = s.t;
        if self.first_intervals < FIRST_INTERVALS {
            self.first_intervals += 1;
            self.shortest_first_dt = self.shortest_first_dt.min(dt);
        }
        self.since_gap_s = if dt > 1.5 * self.dt {
            0.0
        } else {
            self.since_gap_s + dt
        };
        self.dt = dt;
        self.since_reset = self.since_reset.saturating_add(1);
        let alpha = (dt / self.cfg.nis_window_s).min(1.0);
        if let Some(a) = s.ddy {
            // A finite reading can still overflow its square (|a| > 1e154): the measure
            // would stay infinite, then NaN.
            self.excitation_power += alpha * ((a * a).min(f64::MAX) - self.excitation_power);
        }
        let excited = self.excitation_power.sqrt() / self.acc_noise_in_band()
            >= self.cfg.excitation_threshold;
        // The parameters before this sample's corrections, for the disturbance and the
        // prediction alike (four exponentials a sample, not six).
        let params = self.params();
        let d_prev = self.disturbance.map_or(0.0, |d| d.value);
        if let Some(d) = &mut self.disturbance {
            let masses = (params.2, params.3);
            d.step(s, dt, self.x[DU], masses, &self.cfg);
        }
        let d_now = self.disturbance.map_or(0.0, |d| d.value);
        let prev_eff = Sample {
            f: prev.f - d_prev,
            ..prev
        };
        let now_eff = Sample {
            f: s.f - d_now,
            ..*s
        };
        let stuck = self.disturbance.is_some_and(|d| d.holds_masses());
        // Under a TCP force the slide's equation is all there is: not trusted, nothing moves.
        self.band_settle_s = (self.band_settle_s - dt).max(0.0);
        let settling = self.band_settle_s > 0.0;
        let hold = if !excited
            || self.disturbed
            || self.reversing()
            || (self.tcp_force && stuck)
            || settling
        {
            Held::All
        } else if stuck {
            Held::Masses
        } else {
            Held::None
        };
        self.tracking.step(dt, hold != Held::All);
        // The lagged force between the two samples as the lag made it (not after a band
        // limit, which reshapes it).
        let shape = match (&self.lag, &self.band) {
            (Some(lag), None) => lag.force_shape().map(|sh| (sh, d_prev, d_now)),
            _ => None,
        };
        self.predict(&prev_eff, &now_eff, excited, hold, params, shape);
        let (nis, scale_outlier) = self.measure(s, hold, alpha);
        self.keep_physical();
        self.previous = Some(*s);
        // Finite every sample; positive definite (an 8x8 Cholesky, about 80 ns) after an
        // outlier, every `PD_CHECK_EVERY` samples and before a state is remembered as good.
        let every = ((self.cfg.policy.remember_every_s / dt) as u64).max(1);
        let remember = self.samples.is_multiple_of(every);
        let finite = all_finite(self.x.as_slice()) & all_finite(self.P.as_slice());
        let check = std::mem::take(&mut self.check_covariance)
            || remember
            || self.samples.is_multiple_of(PD_CHECK_EVERY);
        if !finite || (check && !self.healthy()) {
            self.reset(s);
            return;
        }
        self.nis += alpha * (nis - self.nis);
        self.watch_tcp_force(dt, scale_outlier);
        self.watch_disturbance(dt);
        if self.held_too_long() {
            // The held model, not the data: back to what had settled (or the guess).
            self.last_good = self.settled;
            self.older_good = None;
            (self.disturbed, self.disturbed_s, self.calm_s) = (false, 0.0, 0.0);
            self.reset(s);
            return;
        }
        let logs = [self.x[WN], self.x[XI], self.x[M1], self.x[MU]];
        let due = self.trend.due(self.t);
        self.trend.follow(self.t, logs);
        if due {
            let memory = self.memory_s();
            self.tracking
                .follow(self.t, s.u, logs, self.trend.rate(), memory);
        }
        if self.nis > self.cfg.nis_limit {
            self.reset(s);
            return;
        }
        // Remember a good state at the policy's cadence, when the innovations are consistent.
        if !self.disturbed && self.nis < self.cfg.policy.remember_nis_below && remember {
            self.older_good = self.last_good.replace((self.x, self.P));
            if !self.tcp_force
                && self.within_converged(&self.rel_std().0, self.cfg.policy.settled_factor)
            {
                self.settled = Some((self.x, self.P));
            }
        }
    }

    fn estimate(&self) -> Estimate {
        self.report()
    }
}
