//! What looks wrong with an axis's data that validation cannot see: a channel stuck, the
//! accelerometer against the scale, an observer restarted after extreme input, a force on
//! the TCP.

use crate::ident::consistency::{AccelerometerCheck, ConsistencyConfig, Verdict};
use crate::sample::Sample;

/// Something wrong with an axis's data that validation cannot see (the values are finite
/// and on time), as far as the pipeline can tell ([`super::AxisPipeline::health`]).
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
    /// A force acts on the TCP (a cut, an impact) since `since_t`: the EKF's accelerometer
    /// innovations are inconsistent and its scale's are not (`docs/model.md` §12.4). The
    /// EKF learns from the slide's equation alone and says `disturbed`; nothing is retuned
    /// on it meanwhile.
    TcpForce {
        /// When the EKF first saw it [s].
        since_t: f64,
    },
    /// A second structural mode above the first at `hz` (`docs/model.md` §12.5): the
    /// accelerance rises to a resonance the two-mass model does not have. The identifiers
    /// learn from the signals below it; their parameters are the first mode's equivalent
    /// two-mass axis, and the observer does not model the second mode.
    SecondMode {
        /// Its frequency [Hz].
        hz: f64,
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
            HealthIssue::SecondMode { hz } => write!(
                f,
                "a second mode at {hz:.1} Hz, above the two-mass model's: the identifiers learn the first mode from the signals below it, and the observer does not model it"
            ),
            HealthIssue::TcpForce { since_t } => write!(
                f,
                "a force acts on the TCP since t = {since_t} s (a cut, an impact): the EKF learns M1 and the stiffness over M1 from the slide alone and nothing is retuned meanwhile"
            ),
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

/// A TCP force the EKF sees within this long of the accelerometer's last reported fault
/// (stuck, sign, gain, unrelated) is that fault's doing — the filter re-syncing its TCP
/// motion — and not named as a force [s].
pub const TCP_FORCE_AFTER_SENSOR_FAULT_S: f64 = 0.5;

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

/// Watches one axis's samples for what [`HealthIssue`] names.
#[derive(Debug, Clone)]
pub(super) struct HealthMonitor {
    /// Repeated readings of `f` and `ddy`.
    repeats: [Option<Repeat>; 2],
    /// The accelerometer against the scale.
    acc_check: AccelerometerCheck,
    /// Time of the last observer restart after an overflow.
    observer_restarted_at: Option<f64>,
    /// Since when the EKF sees a force on the TCP, while it does.
    tcp_force_since: Option<f64>,
    /// The last sample at which an accelerometer fault was reported.
    acc_fault_t: Option<f64>,
    /// A second mode an identifier named [Hz].
    second_mode_hz: Option<f64>,
    /// Readings a stuck channel repeats before it is reported.
    stuck_samples: u64,
}

impl HealthMonitor {
    pub(super) fn new(period_s: f64, stuck_after_s: f64) -> Self {
        Self {
            repeats: [None; 2],
            acc_check: AccelerometerCheck::new(ConsistencyConfig::default(), period_s),
            observer_restarted_at: None,
            tcp_force_since: None,
            acc_fault_t: None,
            second_mode_hz: None,
            stuck_samples: (stuck_after_s / period_s).ceil().max(2.0) as u64,
        }
    }

    /// One more sample.
    pub(super) fn update(&mut self, s: &Sample) {
        Repeat::update(&mut self.repeats[0], Some(s.f), s.t);
        Repeat::update(&mut self.repeats[1], s.ddy, s.t);
        if let Some(a) = s.ddy {
            self.acc_check.update(s.u, a);
        }
        // A wrong verdict lasts its check's memory (seconds), so it is asked for when a TCP
        // force begins ([`Self::tcp_force`]), not every sample.
        if self.repeats[1].is_some_and(|r| r.samples >= self.stuck_samples) {
            self.acc_fault_t = Some(s.t);
        }
    }

    /// The observer restarted at the sample at `t`.
    pub(super) fn observer_restarted(&mut self, t: f64) {
        self.acc_check.restart();
        self.observer_restarted_at = Some(t);
    }

    /// The estimators restarted (a long gap): the accelerometer check starts over.
    pub(super) fn restart(&mut self) {
        self.acc_check.restart();
        self.tcp_force_since = None;
    }

    /// Whether the EKF sees a force on the TCP at the sample at `t`.
    /// A second mode an identifier named (the first one named stands).
    pub(super) fn second_mode(&mut self, hz: Option<f64>) {
        if self.second_mode_hz.is_none() {
            self.second_mode_hz = hz;
        }
    }

    pub(super) fn tcp_force(&mut self, t: f64, on: bool) {
        if !on {
            self.tcp_force_since = None;
        } else if self.tcp_force_since.is_none() {
            self.tcp_force_since = Some(t);
            if !matches!(
                self.acc_check.verdict(),
                Verdict::Undecided | Verdict::Consistent { .. }
            ) {
                self.acc_fault_t = Some(t);
            }
        }
    }

    /// What looks wrong at time `now` (empty: nothing). Not latched.
    pub(super) fn issues(&self, now: Option<f64>) -> Vec<HealthIssue> {
        let mut issues = Vec::new();
        for (channel, run) in ["f", "ddy"].into_iter().zip(self.repeats) {
            if let Some(r) = run.filter(|r| r.samples >= self.stuck_samples) {
                issues.push(HealthIssue::Stuck {
                    channel,
                    since_t: r.since_t,
                    samples: r.samples,
                });
            }
        }
        if let (Some(t), Some(now)) = (self.observer_restarted_at, now)
            && now - t < OBSERVER_RESTART_REPORTED_S
        {
            issues.push(HealthIssue::ObserverRestarted { t });
        }
        let acc_wrong = match self.acc_check.verdict() {
            Verdict::Undecided | Verdict::Consistent { .. } => false,
            verdict => {
                issues.push(HealthIssue::Accelerometer { verdict });
                true
            }
        };
        if let Some(since_t) = self.tcp_force_since
            && !acc_wrong
            && self
                .acc_fault_t
                .is_none_or(|f| since_t > f + TCP_FORCE_AFTER_SENSOR_FAULT_S)
        {
            issues.push(HealthIssue::TcpForce { since_t });
        }
        if let Some(hz) = self.second_mode_hz {
            issues.push(HealthIssue::SecondMode { hz });
        }
        issues
    }
}
