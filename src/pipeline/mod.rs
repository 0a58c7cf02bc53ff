//! One axis's processing chain, independent of how the samples arrive: validation, the
//! observer, the identifiers, the drift tracker and the hot swap of the observer.
//!
//! A batch is validated whole before anything is applied ([`AxisPipeline::validate`],
//! [`validate`]), so a rejected batch changes nothing. Short gaps (a whole number of
//! missing periods up to `max_bridge_samples`) are bridged by letting the observer predict;
//! longer ones restart the estimators from their last estimates and are reported. Every
//! cadence and threshold is a named setting of [`AxisConfig`] ([`config`]); what looks
//! wrong with the data is [`health`]; the observer is kept tuned by [`retune`]; events and
//! swaps are kept in numbered rings ([`ring`]).
//!
//! Architecture invariant: no IO, no async, no JSON here; the service wraps it. The
//! pipeline is where the identifiers and the observer meet: neither imports the other.
//!
//! Some 570 lines: the per-sample chain and what it decides on (gaps, restarts, which
//! identifier is active) share the pipeline's state and are read together; how two
//! estimates are told apart or fused into the one acted on (`fuse.rs`, no state of its
//! own), configuration, validation, health, the retuner, the ring and the reading of the
//! sensor figures ([`sensors`]) are in their own files.

pub mod config;
mod fuse;
pub mod health;
pub mod retune;
pub mod ring;
pub mod sensors;
pub mod validate;

pub use config::{AxisConfig, Cadence, StatedSensors};
pub use fuse::DISAGREEMENT_SIGMA;
pub use health::{HealthIssue, OBSERVER_RESTART_INNOVATION_M, OBSERVER_RESTART_REPORTED_S};
pub use retune::{Refusals, RetuneConfig, Retuner, SWAP_LOG_KEPT, SwapRecord};
pub use ring::SeqRing;
pub use sensors::{FigureSource, SensorFigures};
pub use validate::{RejectReason, Rejection, Timeline};

use crate::ident::drift::{DriftConfig, DriftTracker};
use crate::ident::ekf::{Ekf, EkfConfig};
use crate::ident::rls::Rls;
use crate::ident::{Estimate, Identifier};
use crate::model::{ModalParams, PerParam};
use crate::observer::{ObserverSet, ObserverSlot, TcpEstimate, TcpObserver};
use crate::sample::Sample;
use health::HealthMonitor;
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

/// A point of the decimated estimate history.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HistoryPoint {
    /// The TCP estimate.
    pub tcp: TcpEstimate,
    /// The sample it came from.
    pub sample: Sample,
}

/// Where the identifiers of a resumed axis start ([`AxisPipeline::resume`]): their own
/// last estimates, kept by the snapshot.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Warm {
    /// The EKF's parameters and the relative σ of its prior. (The RLS starts afresh from
    /// the observer's parameters: its estimate is a regression over its memory, which a
    /// snapshot does not keep.)
    pub ekf: Option<(ModalParams, PerParam<f64>)>,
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
    events: SeqRing<Event>,
    /// Time of the last sample before a restart of the process.
    resumed_at: Option<f64>,
    health: HealthMonitor,
    /// The sensor figures read off the samples ([`sensors`]), once read.
    read: Option<crate::sensors::Measured>,
    /// Whether figures not stated are still to be read.
    read_pending: bool,
    /// What the EKF started from last (new, resumed or restarted): where it starts again
    /// once the figures are read.
    ekf_start: Option<EkfConfig>,
    /// What the RLS started from last.
    rls_start: ModalParams,
    /// The samples since the identifiers started, while the figures are to be read.
    since_start: Vec<Sample>,
}

/// Events kept for listeners that poll.
pub const EVENTS_KEPT: usize = 1000;

/// Why an axis could not be set up.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum PipelineError {
    /// A setting is out of range.
    #[error(transparent)]
    Config(#[from] crate::model::ParamError),
    /// No observer could be designed for the initial parameters.
    #[error(transparent)]
    Observer(#[from] crate::observer::ObserverError),
}

impl AxisPipeline {
    /// A new axis at rest.
    pub fn new(cfg: AxisConfig) -> Result<Self, PipelineError> {
        cfg.validate()?;
        let gain = cfg.observer_gain(None);
        let set = ObserverSet::design(cfg.initial, cfg.sample_period_s, &gain)?;
        let slot = ObserverSlot::new(set);
        let retune = RetuneConfig {
            gain,
            ..cfg.retune.clone()
        };
        let ekf_start = cfg.ekf.then(|| cfg.ekf_config(cfg.initial));
        Ok(Self {
            observer: TcpObserver::with_slot(slot.clone(), 0.0),
            retuner: Retuner::new(retune, slot, cfg.initial, cfg.sample_period_s),
            ekf: ekf_start.clone().map(Ekf::new),
            rls: cfg
                .rls
                .then(|| Rls::new(cfg.rls_config(cfg.initial), cfg.sample_period_s)),
            tracker: DriftTracker::new(DriftConfig::default()),
            samples: 0,
            last: None,
            last_tcp: None,
            history: VecDeque::new(),
            recent: VecDeque::new(),
            events: SeqRing::new(EVENTS_KEPT),
            resumed_at: None,
            health: HealthMonitor::new(cfg.sample_period_s, cfg.stuck_after_s),
            read: None,
            read_pending: cfg.read_sensors_after().is_some(),
            ekf_start,
            rls_start: cfg.initial,
            since_start: Vec::new(),
            cfg,
        })
    }

    /// Continues an axis restored from a snapshot: `samples` were applied before, the last
    /// at time `last_t`. The observer and the RLS start from `cfg.initial` (the snapshot's
    /// observer), the EKF from its own last estimate where `warm` gives one, with the σ
    /// given as its prior; the next sample is taken as coming after a gap.
    pub fn resume(&mut self, samples: u64, last_t: f64, warm: &Warm) {
        self.samples = samples;
        self.resumed_at = Some(last_t);
        self.since_start.clear();
        if let (Some(ekf), Some((p, rel_std))) = (&mut self.ekf, warm.ekf) {
            let start = EkfConfig {
                initial_rel_std: rel_std,
                ..self.cfg.ekf_config_with(p, self.read.as_ref())
            };
            *ekf = Ekf::new(start.clone());
            self.ekf_start = Some(start);
        }
    }

    /// The settings.
    pub fn config(&self) -> &AxisConfig {
        &self.cfg
    }

    fn timeline(&self) -> Timeline {
        Timeline {
            period_s: self.cfg.sample_period_s,
            tolerance: self.cfg.period_tolerance,
            last_t: self.last.map(|s| s.t),
            resumed_at: self.resumed_at,
        }
    }

    /// Checks a batch against the axis's state without applying anything.
    pub fn validate(&self, batch: &[Sample]) -> Result<(), Rejection> {
        self.timeline().check(batch)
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
        if let Err(e) = self.timeline().check_steady(batch) {
            return (applied, Some(e));
        }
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

    /// Handles the time since the previous sample: the first sample (or the first after a
    /// restart of the process), a gap bridged by prediction, or a gap that restarts.
    fn bridge(&mut self, s: &Sample, applied: &mut Applied) {
        let period = self.cfg.sample_period_s;
        match self.last {
            None => {
                self.observer.reset(s.u);
                if let Some(t) = self.resumed_at.take() {
                    let missing = ((s.t - t) / period).round().max(1.0) as u64 - 1;
                    let restarted = missing > self.cfg.max_bridge_samples;
                    if restarted {
                        // Resumed after a gap longer than a bridge: the snapshot's σ no
                        // longer holds (the axis may have moved, been loaded): the wide
                        // restart prior, as after any such gap.
                        self.restart(s);
                        applied.restarts += 1;
                    } else if missing > 0 {
                        // The EKF steps over it from its snapshot as over any short gap
                        // (the RLS and the observer start again at every resume): a gap
                        // bridged, not a restart of the estimators.
                        applied.gaps_bridged += 1;
                    }
                    // Every resume is on the event stream (missing 0: none lost).
                    self.events.push(Event::Gap {
                        t: s.t,
                        missing,
                        restarted,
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
                    self.events.push(Event::Gap {
                        t: s.t,
                        missing,
                        restarted,
                    });
                }
            }
        }
    }

    /// The observer's step, restarted at rest when extreme input overflowed it.
    fn observe(&mut self, s: &Sample) -> TcpEstimate {
        let tcp = self.observer.step(s);
        let state = self.observer.state();
        let finite = [tcp.y, tcp.dy, tcp.ddy, tcp.ddy_total, tcp.u, tcp.du]
            .iter()
            .chain(state.iter())
            .all(|v| v.is_finite());
        if finite && tcp.innovation[0].abs() <= OBSERVER_RESTART_INNOVATION_M {
            return tcp;
        }
        // Extreme but finite readings (1e300) overflow the observer, and a linear filter
        // never comes back from infinity; from a state some 1e40 m off it takes longer
        // than anyone waits: restart it at rest here.
        self.observer.reset(s.u);
        self.health.observer_restarted(s.t);
        TcpEstimate {
            y: s.u,
            dy: 0.0,
            ddy: 0.0,
            ddy_total: 0.0,
            u: s.u,
            du: 0.0,
            innovation: [0.0; 2],
            ..tcp
        }
    }

    fn step(&mut self, s: &Sample, applied: &mut Applied) {
        self.bridge(s, applied);
        if let Some(ekf) = &mut self.ekf {
            ekf.update(s);
            self.health.tcp_force(s.t, ekf.tcp_force());
            self.health.second_mode(ekf.second_mode_hz());
        }
        if let Some(rls) = &mut self.rls {
            rls.update(s);
            self.health.second_mode(rls.second_mode_hz());
        }
        let tcp = self.observe(s);
        self.health.update(s);
        if self.recent.len() == self.cfg.recent_len {
            self.recent.pop_front();
        }
        self.recent.push_back(*s);
        self.read_sensors_when_due(s);
        self.samples += 1;
        self.last = Some(*s);
        self.last_tcp = Some(tcp);
        let cadence = self.cfg.cadence;
        // Nothing acts on estimates computed with figures still to be read.
        if self.samples.is_multiple_of(cadence.retune_every)
            && !self.read_pending
            && let Some((mut e, disagree)) = self.acted_estimate()
        {
            // A disturbance is a property of the data: when either identifier sees one,
            // the active estimate is not acted on either (the EKF notices a slowly rising
            // cutting force later than the RLS's residual monitor does).
            if self.data_disturbed() || disagree {
                e.status = crate::ident::Status::Disturbed;
            }
            let recent = &mut self.recent;
            if let Some(swap) = self.retuner.offer(&e, || &*recent.make_contiguous()) {
                self.events.push(Event::Swap(swap));
            }
            if self.samples.is_multiple_of(cadence.drift_every)
                && let Some(alarm) = self.tracker.add(s.u, &e)
            {
                self.events.push(Event::Alarm(alarm));
            }
        }
        if self.samples.is_multiple_of(self.cfg.history_every) {
            if self.history.len() == self.cfg.history_len {
                self.history.pop_front();
            }
            self.history.push_back(HistoryPoint { tcp, sample: *s });
        }
    }

    /// Events with sequence number `>= from` still kept, with their numbers, and the
    /// number of the next event.
    pub fn events_since(&self, from: u64) -> (Vec<(u64, Event)>, u64) {
        (
            self.events
                .since(from)
                .map(|(n, e)| (n, e.clone()))
                .collect(),
            self.events.total(),
        )
    }

    /// Restarts the estimators from their current estimates (after a long gap).
    fn restart(&mut self, s: &Sample) {
        let period = self.cfg.sample_period_s;
        self.since_start.clear();
        let read = self.read.as_ref();
        if let Some(ekf) = &mut self.ekf {
            let p = ekf.own_params();
            let start = EkfConfig {
                initial_rel_std: self.cfg.restart_rel_std,
                ..self.cfg.ekf_config_with(p, read)
            };
            *ekf = Ekf::new(start.clone());
            self.ekf_start = Some(start);
        }
        if let Some(rls) = &mut self.rls {
            self.rls_start = rls.estimate().params;
            *rls = Rls::new(self.cfg.rls_config_with(self.rls_start, read), period);
        }
        self.observer.reset(s.u);
        self.health.restart();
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

    /// What the retuner and the drift tracker act on: the active estimate, or — when both
    /// identifiers run, both are trusted and they agree ([`Self::identifiers_disagree`]) —
    /// each parameter from the identifier that states the smaller σ for it, with that σ
    /// (both see the same data, so the σ's are not combined). On a traversing axis the
    /// EKF knows `wn` best and the RLS the masses (its force balance is not lagged by a
    /// low-passed friction estimate at the reversals; `docs/model.md` §13.3).
    /// Also says whether the identifiers disagree (each estimate is computed once).
    fn acted_estimate(&self) -> Option<(Estimate, bool)> {
        let (ekf, rls) = (self.ekf(), self.rls());
        let active = match self.active()? {
            Active::Ekf => ekf?,
            Active::Rls => rls?,
        };
        let (Some(a), Some(b)) = (ekf, rls) else {
            return Some((active, false));
        };
        Some(fuse::fuse(active, &a, &b))
    }

    /// Whether any identifier says the data hold what the model does not explain.
    pub fn data_disturbed(&self) -> bool {
        self.ekf.as_ref().is_some_and(|e| e.disturbed())
            || self.rls.as_ref().is_some_and(|r| r.disturbed())
    }

    /// Whether the EKF and a trusted RLS disagree on `wn`, `M1` or `mu` by more than
    /// [`DISAGREEMENT_SIGMA`] combined standard deviations plus 1 %: one of them is wrong
    /// (the EKF's friction model learns the Coulomb level only at a reversal and knows no
    /// Stribeck break-away, so a start of motion or a reversal can still throw its `M1`
    /// off), and neither is acted on.
    pub fn identifiers_disagree(&self) -> bool {
        match (self.ekf(), self.rls()) {
            (Some(a), Some(b)) => fuse::disagree(&a, &b),
            _ => false,
        }
    }

    /// The EKF's estimate when it may seed a resumed EKF ([`Self::resume`]): trusted, the
    /// data undisturbed and the identifiers agreeing — what the retuner would act on. A
    /// snapshot of a vetoed estimate keeps no σ, and a restore starts from the wide
    /// restart prior (the resumed prior is never below a tenth of it either).
    pub fn ekf_resumable(&self) -> Option<Estimate> {
        self.ekf()
            .filter(|e| e.status.is_trusted())
            .filter(|_| !self.data_disturbed() && !self.identifiers_disagree())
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

    /// The retuner (the swap log, failed designs, the parameters last published).
    pub fn retuner(&self) -> &Retuner {
        &self.retuner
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
        self.health.issues(self.last.map(|s| s.t))
    }

    /// The recent events, oldest first.
    pub fn events(&self) -> impl DoubleEndedIterator<Item = &Event> {
        self.events.iter()
    }
}
