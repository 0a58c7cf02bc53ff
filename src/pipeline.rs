//! One axis's processing chain, independent of how the samples arrive: validation, the
//! observer, the identifiers, the drift tracker and the hot swap of the observer.
//!
//! A batch is validated whole before anything is applied ([`AxisPipeline::validate`]),
//! so a rejected batch changes nothing. Short gaps (a whole number of missing periods up to
//! `max_bridge_samples`) are bridged by letting the observer predict; longer ones restart
//! the estimators from their last estimates and are reported.
//!
//! Architecture invariant: no IO, no async, no JSON here; the service wraps it.

use crate::ident::consistency::{AccelerometerCheck, ConsistencyConfig, Verdict};
use crate::ident::drift::{DriftConfig, DriftTracker};
use crate::ident::ekf::{Ekf, EkfConfig};
use crate::ident::retune::{RetuneConfig, Retuner, SwapRecord};
use crate::ident::rls::{Rls, RlsConfig};
use crate::ident::{Estimate, Identifier};
use crate::model::ModalParams;
use crate::observer::{ObserverSet, ObserverSlot, TcpEstimate, TcpObserver};
use crate::sample::Sample;
use std::collections::VecDeque;

/// Which identifier drives the observer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Active {
    /// The extended Kalman filter.
    Ekf,
    /// Recursive least squares.
    Rls,
}

impl Active {
    /// `ekf` or `rls`.
    pub fn as_str(self) -> &'static str {
        match self {
            Active::Ekf => "ekf",
            Active::Rls => "rls",
        }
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
    /// reported stuck ([`AxisPipeline::health`]).
    pub stuck_after_s: f64,
}

impl AxisConfig {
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
        }
    }
}

/// Why a batch was refused; `index` is the offending record's position in the batch.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum Rejection {
    /// A value is NaN or infinite.
    #[error("record {index}: {field} is not a finite number")]
    NonFinite {
        /// Record index in the batch.
        index: usize,
        /// The field.
        field: &'static str,
    },
    /// Time does not increase.
    #[error("record {index}: t = {t} does not increase (previous {previous})")]
    TimeNotIncreasing {
        /// Record index in the batch.
        index: usize,
        /// This record's time.
        t: f64,
        /// The previous time.
        previous: f64,
    },
    /// The time step is not a whole number of sample periods.
    #[error("record {index}: time step {dt} s is not a multiple of the axis period {period} s")]
    PeriodMismatch {
        /// Record index in the batch.
        index: usize,
        /// The step found.
        dt: f64,
        /// The axis's period.
        period: f64,
    },
    /// The time is so large that a double no longer resolves the sample period (its spacing
    /// there is over 1 % of a period): accepted, no later sample could follow it.
    #[error("record {index}: t = {t} s is too large to resolve the axis period {period} s")]
    TimeOutOfRange {
        /// Record index in the batch.
        index: usize,
        /// This record's time.
        t: f64,
        /// The axis's period.
        period: f64,
    },
}

impl Rejection {
    /// The record's index in its batch.
    pub fn index(&self) -> usize {
        match self {
            Rejection::NonFinite { index, .. }
            | Rejection::TimeNotIncreasing { index, .. }
            | Rejection::PeriodMismatch { index, .. }
            | Rejection::TimeOutOfRange { index, .. } => *index,
        }
    }

    /// A stable code for the reason (`non_finite`, `time_not_increasing`,
    /// `period_mismatch`, `time_out_of_range`).
    pub fn code(&self) -> &'static str {
        match self {
            Rejection::NonFinite { .. } => "non_finite",
            Rejection::TimeNotIncreasing { .. } => "time_not_increasing",
            Rejection::PeriodMismatch { .. } => "period_mismatch",
            Rejection::TimeOutOfRange { .. } => "time_out_of_range",
        }
    }

    fn set_index(&mut self, i: usize) {
        match self {
            Rejection::NonFinite { index, .. }
            | Rejection::TimeNotIncreasing { index, .. }
            | Rejection::PeriodMismatch { index, .. }
            | Rejection::TimeOutOfRange { index, .. } => *index = i,
        }
    }
}

/// What applying a batch did.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Applied {
    /// Records applied.
    pub accepted: usize,
    /// Gaps bridged by prediction.
    pub gaps_bridged: u64,
    /// Long gaps after which the estimators restarted.
    pub restarts: u64,
    /// Observer swaps during the batch.
    pub swaps: u64,
}

/// Something worth telling a listener about.
#[derive(Debug, Clone, PartialEq)]
pub enum Event {
    /// The observer matrices were swapped.
    Swap(SwapRecord),
    /// The drift tracker raised an alarm.
    Alarm(crate::ident::drift::Alarm),
    /// A gap in the stream: bridged, or the estimators restarted.
    Gap {
        /// Time of the sample after the gap [s].
        t: f64,
        /// Missing samples.
        missing: u64,
        /// Whether the estimators restarted.
        restarted: bool,
    },
}

/// Something wrong with an axis's data that validation cannot see (the values are finite
/// and on time), as far as the pipeline can tell ([`AxisPipeline::health`]).
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub enum HealthIssue {
    /// A channel (`f` or `ddy`) has read the same value, bit for bit, for `samples`
    /// samples since `since_t`. A live sensor's noise never does that; a frozen
    /// acquisition, a disconnected channel or a saturated converter does. The scale is
    /// not checked: a parked slide reads the same quantised position for long.
    Stuck {
        /// The channel.
        channel: &'static str,
        /// Time of the first of the repeated readings [s].
        since_t: f64,
        /// Readings so far.
        samples: u64,
    },
    /// The observer's state overflowed on extreme (finite) input, or the scale read more
    /// than [`OBSERVER_RESTART_INNOVATION_M`] from its prediction, and the observer was
    /// restarted at rest at the sample at `t` (reported for
    /// [`OBSERVER_RESTART_REPORTED_S`]).
    ObserverRestarted {
        /// Time of the sample [s].
        t: f64,
    },
    /// The accelerometer's low-frequency content does not match the scale's second
    /// derivative ([`crate::ident::consistency`]): a sign flipped, a wrong gain, or a
    /// signal unrelated to this axis's motion.
    Accelerometer {
        /// What the check concluded.
        verdict: Verdict,
    },
}

impl std::fmt::Display for HealthIssue {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            HealthIssue::Stuck {
                channel,
                since_t,
                samples,
            } => write!(
                f,
                "{channel} has read the same value for {samples} samples since t = {since_t} s: stuck sensor?"
            ),
            HealthIssue::ObserverRestarted { t } => {
                write!(f, "the observer overflowed and restarted at t = {t} s")
            }
            HealthIssue::Accelerometer { verdict } => match verdict {
                Verdict::SignFlipped { correlation } => write!(
                    f,
                    "ddy moves against the scale below 2 Hz (correlation {correlation:.2}): sign flipped?"
                ),
                Verdict::GainOff { gain } => write!(
                    f,
                    "ddy follows the scale with a gain of {gain:.3}: wrong sensitivity or units?"
                ),
                Verdict::Unrelated { correlation } => write!(
                    f,
                    "ddy does not follow the scale (correlation {correlation:.2}): another axis or a dead channel?"
                ),
                Verdict::Undecided | Verdict::Consistent { .. } => write!(f, "ddy is consistent"),
            },
        }
    }
}

/// A scale reading this far from the observer's one-sample prediction [m] is no motion of
/// any feed axis (1 m in one period is 10 km/s at 10 kHz): the observer restarts there.
pub const OBSERVER_RESTART_INNOVATION_M: f64 = 1.0;

/// How long an observer restart stays in the health report [s].
pub const OBSERVER_RESTART_REPORTED_S: f64 = 1.0;

/// A run of bit-identical readings of one channel.
#[derive(Debug, Clone, Copy)]
struct Repeat {
    bits: u64,
    since_t: f64,
    samples: u64,
}

impl Repeat {
    fn update(run: &mut Option<Repeat>, v: Option<f64>, t: f64) {
        *run = match (v, *run) {
            (None, _) => None,
            (Some(v), Some(r)) if r.bits == v.to_bits() => Some(Repeat {
                samples: r.samples + 1,
                ..r
            }),
            (Some(v), _) => Some(Repeat {
                bits: v.to_bits(),
                since_t: t,
                samples: 1,
            }),
        };
    }
}

/// A point of the decimated estimate history.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HistoryPoint {
    /// The TCP estimate.
    pub tcp: TcpEstimate,
    /// The sample it came from.
    pub sample: Sample,
}

/// One axis.
#[derive(Debug)]
pub struct AxisPipeline {
    cfg: AxisConfig,
    observer: TcpObserver,
    retuner: Retuner,
    ekf: Option<Ekf>,
    rls: Option<Rls>,
    tracker: DriftTracker,
    samples: u64,
    last: Option<Sample>,
    last_tcp: Option<TcpEstimate>,
    history: VecDeque<HistoryPoint>,
    /// The last raw samples (contiguous: cleared at a gap).
    recent: VecDeque<Sample>,
    events: VecDeque<Event>,
    /// Events ever pushed (the sequence number of the next one).
    events_pushed: u64,
    swaps_logged: u64,
    /// Time of the last sample before a restart of the process.
    resumed_at: Option<f64>,
    /// Repeated readings of `f` and `ddy`.
    repeats: [Option<Repeat>; 2],
    /// The accelerometer against the scale.
    acc_check: AccelerometerCheck,
    /// Time of the last observer restart after an overflow.
    observer_restarted_at: Option<f64>,
}

/// Events kept for listeners that poll.
const EVENTS_KEPT: usize = 1000;

impl AxisPipeline {
    /// A new axis at rest.
    pub fn new(cfg: AxisConfig) -> Result<Self, crate::observer::ObserverError> {
        let retune = RetuneConfig::default();
        let set = ObserverSet::design(cfg.initial, cfg.sample_period_s, &retune.gain)?;
        let slot = ObserverSlot::new(set);
        Ok(Self {
            observer: TcpObserver::with_slot(slot.clone(), 0.0),
            retuner: Retuner::new(retune, slot, cfg.initial, cfg.sample_period_s, false),
            ekf: cfg.ekf.then(|| Ekf::new(EkfConfig::new(cfg.initial))),
            rls: cfg
                .rls
                .then(|| Rls::new(RlsConfig::new(cfg.initial), cfg.sample_period_s)),
            tracker: DriftTracker::new(DriftConfig::default()),
            samples: 0,
            last: None,
            last_tcp: None,
            history: VecDeque::new(),
            recent: VecDeque::new(),
            events: VecDeque::new(),
            events_pushed: 0,
            swaps_logged: 0,
            resumed_at: None,
            repeats: [None; 2],
            acc_check: AccelerometerCheck::new(ConsistencyConfig::default(), cfg.sample_period_s),
            observer_restarted_at: None,
            cfg,
        })
    }

    /// Continues an axis restored from a snapshot: `samples` were applied before, the last
    /// at time `last_t`. The estimators start from `cfg.initial` (the snapshot's
    /// parameters); the next sample is taken as coming after a gap.
    pub fn resume(&mut self, samples: u64, last_t: f64) {
        self.samples = samples;
        self.resumed_at = Some(last_t);
    }

    /// The settings.
    pub fn config(&self) -> &AxisConfig {
        &self.cfg
    }

    /// Checks a batch against the axis's state without applying anything.
    pub fn validate(&self, batch: &[Sample]) -> Result<(), Rejection> {
        let mut previous = self.last.map(|s| s.t);
        let resumed = self.resumed_at.filter(|_| previous.is_none());
        let period = self.cfg.sample_period_s;
        for (index, s) in batch.iter().enumerate() {
            for (field, v) in [
                ("t", Some(s.t)),
                ("u", Some(s.u)),
                ("f", Some(s.f)),
                ("ddy", s.ddy),
                ("y", s.y),
            ] {
                if v.is_some_and(|v| !v.is_finite()) {
                    return Err(Rejection::NonFinite { index, field });
                }
            }
            if s.t.abs() * f64::EPSILON > 0.01 * period {
                return Err(Rejection::TimeOutOfRange {
                    index,
                    t: s.t,
                    period,
                });
            }
            if index == 0
                && let Some(p) = resumed
                && !(s.t > p)
            {
                return Err(Rejection::TimeNotIncreasing {
                    index,
                    t: s.t,
                    previous: p,
                });
            }
            if let Some(p) = previous {
                let dt = s.t - p;
                if !(dt > 0.0) {
                    return Err(Rejection::TimeNotIncreasing {
                        index,
                        t: s.t,
                        previous: p,
                    });
                }
                let m = (dt / period).round();
                if m < 1.0 || (dt / period - m).abs() > self.cfg.period_tolerance * m.max(1.0) {
                    return Err(Rejection::PeriodMismatch { index, dt, period });
                }
            }
            previous = Some(s.t);
        }
        Ok(())
    }

    /// Validates and applies a batch, all or nothing.
    pub fn apply(&mut self, batch: &[Sample]) -> Result<Applied, Rejection> {
        self.validate(batch)?;
        let swaps_before = self.observer.swaps();
        let mut applied = Applied::default();
        for s in batch {
            self.step(s, &mut applied);
        }
        applied.accepted = batch.len();
        applied.swaps = self.observer.swaps() - swaps_before;
        Ok(applied)
    }

    /// Applies records one by one until the first bad one (a stream); returns what was
    /// applied and the rejection, if any.
    pub fn apply_stream(&mut self, batch: &[Sample]) -> (Applied, Option<Rejection>) {
        let swaps_before = self.observer.swaps();
        let mut applied = Applied::default();
        let mut rejection = None;
        for (i, s) in batch.iter().enumerate() {
            if let Err(mut e) = self.validate(std::slice::from_ref(s)) {
                e.set_index(i);
                rejection = Some(e);
                break;
            }
            self.step(s, &mut applied);
            applied.accepted += 1;
        }
        applied.swaps = self.observer.swaps() - swaps_before;
        (applied, rejection)
    }

    fn step(&mut self, s: &Sample, applied: &mut Applied) {
        let period = self.cfg.sample_period_s;
        match self.last {
            None => {
                self.observer.reset(s.u);
                if let Some(t) = self.resumed_at.take() {
                    let missing = ((s.t - t) / period).round().max(1.0) as u64 - 1;
                    self.push_event(Event::Gap {
                        t: s.t,
                        missing,
                        restarted: true,
                    });
                }
            }
            Some(prev) => {
                let missing = ((s.t - prev.t) / period).round() as u64 - 1;
                if missing > 0 {
                    self.recent.clear();
                    let restarted = missing > self.cfg.max_bridge_samples;
                    if restarted {
                        self.restart(s);
                        applied.restarts += 1;
                    } else {
                        for _ in 0..missing {
                            self.observer.coast(prev.f, prev.ddy);
                        }
                        applied.gaps_bridged += 1;
                    }
                    self.push_event(Event::Gap {
                        t: s.t,
                        missing,
                        restarted,
                    });
                }
            }
        }
        if let Some(ekf) = &mut self.ekf {
            ekf.update(s);
        }
        if let Some(rls) = &mut self.rls {
            rls.update(s);
        }
        let mut tcp = self.observer.step(s);
        let state = self.observer.state();
        let finite = [tcp.y, tcp.dy, tcp.ddy, tcp.ddy_total, tcp.u, tcp.du]
            .iter()
            .chain(state.iter())
            .all(|v| v.is_finite());
        if !finite || tcp.innovation[0].abs() > OBSERVER_RESTART_INNOVATION_M {
            // Extreme but finite readings (1e300) overflow the observer, and a linear
            // filter never comes back from infinity; from a state some 1e40 m off it
            // takes longer than anyone waits: restart it at rest here.
            self.observer.reset(s.u);
            self.acc_check.restart();
            self.observer_restarted_at = Some(s.t);
            tcp = TcpEstimate {
                y: s.u,
                dy: 0.0,
                ddy: 0.0,
                ddy_total: 0.0,
                u: s.u,
                du: 0.0,
                innovation: [0.0; 2],
                ..tcp
            };
        }
        Repeat::update(&mut self.repeats[0], Some(s.f), s.t);
        Repeat::update(&mut self.repeats[1], s.ddy, s.t);
        if let Some(a) = s.ddy {
            self.acc_check.update(s.u, a);
        }
        if self.recent.len() == self.cfg.recent_len {
            self.recent.pop_front();
        }
        self.recent.push_back(*s);
        self.samples += 1;
        self.last = Some(*s);
        self.last_tcp = Some(tcp);
        if self.samples.is_multiple_of(10)
            && let Some(e) = self.active_estimate()
        {
            self.retuner.offer(&e);
            if self.retuner.swaps() != self.swaps_logged {
                let (new, total) = self.retuner.log_since(self.swaps_logged);
                for r in new {
                    self.events.push_back(Event::Swap(r));
                    self.events_pushed += 1;
                }
                self.swaps_logged = total;
            }
            if self.samples.is_multiple_of(100)
                && let Some(alarm) = self.tracker.add(s.u, &e)
            {
                self.push_event(Event::Alarm(alarm));
            }
        }
        if self.samples.is_multiple_of(self.cfg.history_every) {
            if self.history.len() == self.cfg.history_len {
                self.history.pop_front();
            }
            self.history.push_back(HistoryPoint { tcp, sample: *s });
        }
        while self.events.len() > EVENTS_KEPT {
            self.events.pop_front();
        }
    }

    fn push_event(&mut self, e: Event) {
        self.events.push_back(e);
        self.events_pushed += 1;
    }

    /// Events with sequence number `>= from` still kept, with their numbers, and the
    /// number of the next event.
    pub fn events_since(&self, from: u64) -> (Vec<(u64, Event)>, u64) {
        let first = self.events_pushed - self.events.len() as u64;
        let skip = from.saturating_sub(first) as usize;
        let out = self
            .events
            .iter()
            .enumerate()
            .skip(skip)
            .map(|(i, e)| (first + i as u64, e.clone()))
            .collect();
        (out, self.events_pushed)
    }

    /// Restarts the estimators from their current estimates (after a long gap).
    fn restart(&mut self, s: &Sample) {
        let period = self.cfg.sample_period_s;
        if let Some(ekf) = &mut self.ekf {
            let p = ekf.estimate().params;
            *ekf = Ekf::new(EkfConfig {
                initial_rel_std: [0.05, 0.5, 0.05, 0.1],
                ..EkfConfig::new(p)
            });
        }
        if let Some(rls) = &mut self.rls {
            *rls = Rls::new(RlsConfig::new(rls.estimate().params), period);
        }
        self.observer.reset(s.u);
        self.acc_check.restart();
    }

    /// The identifier that drives the observer: the EKF when it runs.
    pub fn active(&self) -> Option<Active> {
        if self.ekf.is_some() {
            Some(Active::Ekf)
        } else if self.rls.is_some() {
            Some(Active::Rls)
        } else {
            None
        }
    }

    fn active_estimate(&self) -> Option<Estimate> {
        match self.active()? {
            Active::Ekf => self.ekf.as_ref().map(|e| e.estimate()),
            Active::Rls => self.rls.as_ref().map(|e| e.estimate()),
        }
    }

    /// Samples applied so far.
    pub fn samples(&self) -> u64 {
        self.samples
    }

    /// The last sample applied.
    pub fn last_sample(&self) -> Option<Sample> {
        self.last
    }

    /// Time of the last sample applied, also across a restart of the process.
    pub fn last_t(&self) -> Option<f64> {
        self.last.map(|s| s.t).or(self.resumed_at)
    }

    /// The EKF's estimate, if it runs.
    pub fn ekf(&self) -> Option<Estimate> {
        self.ekf.as_ref().map(|e| e.estimate())
    }

    /// The RLS's estimate, if it runs.
    pub fn rls(&self) -> Option<Estimate> {
        self.rls.as_ref().map(|e| e.estimate())
    }

    /// The observer.
    pub fn observer(&self) -> &TcpObserver {
        &self.observer
    }

    /// The swap log.
    pub fn swap_log(&self) -> Vec<SwapRecord> {
        self.retuner.log()
    }

    /// The kept swaps numbered `n` or later, and the count of swaps so far.
    pub fn swaps_since(&self, n: u64) -> (Vec<SwapRecord>, u64) {
        self.retuner.log_since(n)
    }

    /// The latest TCP estimate.
    pub fn last_tcp(&self) -> Option<TcpEstimate> {
        self.last_tcp
    }

    /// The decimated estimate history.
    pub fn history(&self) -> impl DoubleEndedIterator<Item = &HistoryPoint> {
        self.history.iter()
    }

    /// The last contiguous raw samples (for the sensitivity analysis).
    pub fn recent_samples(&self) -> Vec<Sample> {
        self.recent.iter().copied().collect()
    }

    /// The drift tracker.
    pub fn tracker(&self) -> &DriftTracker {
        &self.tracker
    }

    /// What looks wrong with the data now (empty: nothing). Not latched: a sensor that
    /// comes back clears its issue.
    pub fn health(&self) -> Vec<HealthIssue> {
        let mut issues = Vec::new();
        let needed = (self.cfg.stuck_after_s / self.cfg.sample_period_s)
            .ceil()
            .max(2.0) as u64;
        for (channel, run) in ["f", "ddy"].into_iter().zip(self.repeats) {
            if let Some(r) = run.filter(|r| r.samples >= needed) {
                issues.push(HealthIssue::Stuck {
                    channel,
                    since_t: r.since_t,
                    samples: r.samples,
                });
            }
        }
        if let (Some(t), Some(now)) = (self.observer_restarted_at, self.last.map(|s| s.t))
            && now - t < OBSERVER_RESTART_REPORTED_S
        {
            issues.push(HealthIssue::ObserverRestarted { t });
        }
        match self.acc_check.verdict() {
            Verdict::Undecided | Verdict::Consistent { .. } => {}
            verdict => issues.push(HealthIssue::Accelerometer { verdict }),
        }
        issues
    }

    /// The recent events, oldest first.
    pub fn events(&self) -> impl DoubleEndedIterator<Item = &Event> {
        self.events.iter()
    }
}
