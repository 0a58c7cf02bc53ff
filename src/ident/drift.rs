//! Drift, the resonance map, and change detection.
//!
//! The [`DriftTracker`] takes an identifier's estimates at a modest rate (say every 10 ms)
//! together with the slide position, and keeps:
//!
//! - a bounded history of estimates (a ring buffer);
//! - drift rates of `wn`, `xi`, `mu` (least-squares slopes over the recent history);
//! - a map of `wn` and `xi` against slide position, learned on the fly: bins of fixed
//!   width along the travel, each with a count, a mean and its uncertainty;
//! - change detection that tells "the resonance moved because the slide moved" from "the
//!   axis changed at the same position".
//!
//! Math note (change detection): each bin keeps a *reference* (the inverse-variance
//! weighted mean of its first estimates, then frozen) and a *recent* value (an
//! exponentially weighted mean over `recent_window_s`). At every estimate the bin under the
//! slide gives `z = (recent - reference) / sqrt(σ_ref² + σ_recent²)`, the `σ` being the
//! estimator's own standard deviation combined with the spread of the bin's estimates. A
//! move along the travel changes `wn` but not `z` (each bin is compared with itself); a
//! load or ageing changes `z` at the position where it happens. An alarm is raised when
//! `|z|` exceeds `z_threshold` (a statistical threshold: 5 σ by default) for
//! `confirm` consecutive estimates. `mu` does not depend on the position in the two-mass
//! model: it has one global reference.

use super::Estimate;
use std::collections::{BTreeMap, VecDeque};

/// Most bins of the resonance map (memory stays bounded per axis).
pub const MAX_BINS: usize = 4096;
/// Most alarms kept (the first ones; later alarms are still returned by `add`).
pub const MAX_ALARMS: usize = 10_000;

/// Settings of the tracker.
#[derive(Debug, Clone, PartialEq)]
pub struct DriftConfig {
    /// Width of a map bin along the travel [m].
    pub bin_width_m: f64,
    /// Estimates a bin takes before its reference is frozen.
    pub reference_count: u32,
    /// Averaging window of the recent values [s].
    pub recent_window_s: f64,
    /// Alarm threshold on `|z|` [standard deviations].
    pub z_threshold: f64,
    /// Consecutive estimates over the threshold before an alarm.
    pub confirm: u32,
    /// Estimates kept in the history.
    pub history_len: usize,
    /// Window of the drift-rate regression [s].
    pub rate_window_s: f64,
    /// Time after an identifier starts converging (or resets) before its estimates feed
    /// the change detectors [s].
    pub warmup_s: f64,
}

impl Default for DriftConfig {
    fn default() -> Self {
        Self {
            bin_width_m: 0.02,
            reference_count: 50,
            recent_window_s: 0.3,
            z_threshold: 5.0,
            confirm: 10,
            history_len: 36_000,
            rate_window_s: 1.0,
            warmup_s: 2.0,
        }
    }
}

/// A running mean with its uncertainty: inverse-variance weights for the reference, an
/// exponential window for the recent value.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Stat {
    /// Estimates taken.
    pub count: u32,
    /// Mean.
    pub mean: f64,
    /// Spread of the estimates (standard deviation).
    pub spread: f64,
    /// Mean of the estimator's own variance.
    pub own_var: f64,
}

impl Stat {
    fn add(&mut self, v: f64, var: f64, alpha: Option<f64>) {
        self.count = self.count.saturating_add(1);
        let a = alpha
            .unwrap_or(1.0 / self.count as f64)
            .max(1.0 / self.count as f64);
        let delta = v - self.mean;
        self.mean += a * delta;
        let s2 = self.spread * self.spread;
        self.spread = ((1.0 - a) * (s2 + a * delta * delta)).sqrt();
        self.own_var += a * (var - self.own_var);
    }

    /// The variance that a comparison with this statistic must allow.
    fn var(&self) -> f64 {
        self.own_var + self.spread * self.spread
    }
}

/// One bin of the resonance map.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MapBin {
    /// Centre of the bin [m].
    pub position_m: f64,
    /// All estimates taken here: `wn` [rad/s].
    pub wn: Stat,
    /// All estimates taken here: `xi`.
    pub xi: Stat,
    /// The change detector of `wn` here (its reference and recent value).
    pub wn_change: Detector,
    /// Time of the last estimate [s].
    pub last_t: f64,
}

/// A reference (the first `reference_count` estimates, then frozen), a recent value, and
/// the run of estimates whose `z` is over the threshold.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Detector {
    /// The reference.
    pub reference: Stat,
    /// The recent value.
    pub recent: Stat,
    over: u32,
}

impl Detector {
    /// Takes one estimate `v` of variance `var`; returns `z` when an alarm is confirmed
    /// by this estimate.
    fn add(&mut self, v: f64, var: f64, alpha: Option<f64>, cfg: &DriftConfig) -> Option<f64> {
        if self.reference.count < cfg.reference_count {
            self.reference.add(v, var, None);
            self.recent = self.reference;
            return None;
        }
        self.recent.add(v, var, alpha);
        let z = (self.recent.mean - self.reference.mean)
            / (self.reference.var() / self.reference.count as f64 + var)
                .sqrt()
                .max(f64::MIN_POSITIVE);
        self.over = if z.abs() > cfg.z_threshold {
            self.over + 1
        } else {
            0
        };
        (self.over == cfg.confirm).then_some(z)
    }

    /// Starts the reference afresh.
    fn rebase(&mut self) {
        self.reference = Stat::default();
        self.over = 0;
    }
}

/// A raised alarm: the axis changed where it stands.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Alarm {
    /// When [s].
    pub t: f64,
    /// `"wn"` or `"mu"`.
    pub parameter: &'static str,
    /// Slide position [m].
    pub position_m: f64,
    /// The reference value.
    pub expected: f64,
    /// The recent value.
    pub observed: f64,
    /// The statistic.
    pub z: f64,
}

/// One entry of the history.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HistoryPoint {
    /// Time [s].
    pub t: f64,
    /// Slide position [m].
    pub position_m: f64,
    /// The estimate.
    pub estimate: Estimate,
}

/// Drift rates over the recent window, relative [1/s].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct DriftRates {
    /// `d ln wn / dt`.
    pub wn_per_s: f64,
    /// `d ln xi / dt`.
    pub xi_per_s: f64,
    /// `d ln mu / dt`.
    pub mu_per_s: f64,
}

/// The tracker of one axis.
#[derive(Debug, Clone)]
pub struct DriftTracker {
    cfg: DriftConfig,
    bins: BTreeMap<i64, MapBin>,
    mu_change: Detector,
    history: VecDeque<HistoryPoint>,
    alarms: Vec<Alarm>,
    last_t: Option<f64>,
    /// Since when (and after how many resets) the identifier has been converging.
    converging_since: Option<(f64, u64)>,
}

impl DriftTracker {
    /// An empty tracker.
    pub fn new(cfg: DriftConfig) -> Self {
        Self {
            cfg,
            bins: BTreeMap::new(),
            mu_change: Detector::default(),
            history: VecDeque::new(),
            alarms: Vec::new(),
            last_t: None,
            converging_since: None,
        }
    }

    /// Takes one estimate made with the slide at `position_m`. Estimates that are not
    /// `converging` or `converged` go into the history only. Returns an alarm raised now.
    pub fn add(&mut self, position_m: f64, e: &Estimate) -> Option<Alarm> {
        if !(position_m.is_finite() && e.t.is_finite()) {
            return None;
        }
        if self.history.len() == self.cfg.history_len {
            self.history.pop_front();
        }
        self.history.push_back(HistoryPoint {
            t: e.t,
            position_m,
            estimate: *e,
        });
        let dt = self.last_t.map_or(0.0, |t| (e.t - t).max(0.0));
        self.last_t = Some(e.t);
        if !e.status.is_trusted() {
            self.converging_since = None;
            return None;
        }
        // The first `warmup_s` after an identifier starts (or resets) are its convergence,
        // not the axis: they go into the map, not into the change detectors' references.
        let since = match self.converging_since {
            Some((t, resets)) if resets == e.figures.resets => t,
            _ => {
                self.converging_since = Some((e.t, e.figures.resets));
                e.t
            }
        };
        let settled = e.t - since >= self.cfg.warmup_s;
        let alpha = Some((dt / self.cfg.recent_window_s).clamp(0.0, 1.0));
        let (wn, xi, mu) = (e.params.wn(), e.params.xi(), e.params.mu());
        let (var_wn, var_xi, var_mu) = (e.std.wn_rad_s.powi(2), e.std.xi.powi(2), e.std.mu.powi(2));
        let key = (position_m / self.cfg.bin_width_m).floor() as i64;
        let width = self.cfg.bin_width_m;
        let cfg = &self.cfg;
        let alarm = |parameter, d: &Detector, z| Alarm {
            t: e.t,
            parameter,
            position_m,
            expected: d.reference.mean,
            observed: d.recent.mean,
            z,
        };
        let mu_alarm = settled
            .then(|| {
                self.mu_change
                    .add(mu, var_mu, alpha, cfg)
                    .map(|z| alarm("mu", &self.mu_change, z))
            })
            .flatten();
        // Memory stays bounded whatever the positions: a new bin beyond the cap is not
        // mapped (82 m of travel at 20 mm bins); the mass ratio is still watched.
        let mapped = self.bins.len() < MAX_BINS || self.bins.contains_key(&key);
        let wn_alarm = mapped
            .then(|| {
                let bin = self.bins.entry(key).or_insert(MapBin {
                    position_m: (key as f64 + 0.5) * width,
                    wn: Stat::default(),
                    xi: Stat::default(),
                    wn_change: Detector::default(),
                    last_t: e.t,
                });
                bin.wn.add(wn, var_wn, None);
                bin.xi.add(xi, var_xi, None);
                bin.last_t = e.t;
                settled
                    .then(|| {
                        bin.wn_change
                            .add(wn, var_wn, alpha, cfg)
                            .map(|z| alarm("wn", &bin.wn_change, z))
                    })
                    .flatten()
            })
            .flatten();
        let alarm = wn_alarm.or(mu_alarm);
        if let Some(a) = alarm
            && self.alarms.len() < MAX_ALARMS
        {
            self.alarms.push(a);
        }
        alarm
    }

    /// Accepts the axis as it is now: every reference restarts from the recent values (after
    /// an alarm has been dealt with, e.g. a new tool clamped on).
    pub fn rebase(&mut self) {
        for bin in self.bins.values_mut() {
            bin.wn_change.rebase();
        }
        self.mu_change.rebase();
    }

    /// The map, ordered along the travel.
    pub fn map(&self) -> impl Iterator<Item = &MapBin> {
        self.bins.values()
    }

    /// The map's `wn` at a position, if that bin has estimates.
    pub fn wn_at(&self, position_m: f64) -> Option<f64> {
        let key = (position_m / self.cfg.bin_width_m).floor() as i64;
        self.bins
            .get(&key)
            .filter(|b| b.wn.count > 0)
            .map(|b| b.wn.mean)
    }

    /// Every alarm raised so far.
    pub fn alarms(&self) -> &[Alarm] {
        &self.alarms
    }

    /// The history, oldest first.
    pub fn history(&self) -> impl DoubleEndedIterator<Item = &HistoryPoint> {
        self.history.iter()
    }

    /// Least-squares slopes of `ln wn`, `ln xi`, `ln mu` over the last `rate_window_s`.
    pub fn rates(&self) -> DriftRates {
        let Some(last) = self.history.back() else {
            return DriftRates::default();
        };
        let points: Vec<&HistoryPoint> = self
            .history
            .iter()
            .rev()
            .take_while(|p| last.t - p.t <= self.cfg.rate_window_s)
            .collect();
        let slope = |f: &dyn Fn(&HistoryPoint) -> f64| -> f64 {
            let n = points.len() as f64;
            if n < 3.0 {
                return 0.0;
            }
            let mt = points.iter().map(|p| p.t).sum::<f64>() / n;
            let mv = points.iter().map(|p| f(p)).sum::<f64>() / n;
            let (mut sxy, mut sxx) = (0.0, 0.0);
            for p in &points {
                sxy += (p.t - mt) * (f(p) - mv);
                sxx += (p.t - mt).powi(2);
            }
            if sxx > 0.0 { sxy / sxx } else { 0.0 }
        };
        DriftRates {
            wn_per_s: slope(&|p| p.estimate.params.wn().ln()),
            xi_per_s: slope(&|p| p.estimate.params.xi().ln()),
            mu_per_s: slope(&|p| p.estimate.params.mu().ln()),
        }
    }
}
