//! Validation of samples against an axis's state: finite values, increasing time, steps
//! that are whole numbers of sample periods. Nothing is applied here, so a batch refused
//! changes nothing.

use crate::sample::Sample;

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
    /// The batch's first [`STEADY_STEPS`] steps are all the same multiple `m >= 2` of the
    /// axis's period, or the same fraction `1/m` of it: the recording was made at another
    /// period (a 1 kHz recording posted to a 10 kHz axis, or a 10 kHz one to a 1 kHz
    /// axis), not with gaps. Its wire code is `period_mismatch`.
    #[error(
        "record {index}: time steps of {} s: the recording's period, not the axis's {} s",
        short(*step),
        short(*period)
    )]
    ForeignPeriod {
        /// Record index in the batch (the first record: the whole batch is refused).
        index: usize,
        /// The step found.
        step: f64,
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
            | Rejection::ForeignPeriod { index, .. }
            | Rejection::TimeOutOfRange { index, .. } => *index,
        }
    }

    /// The kind of refusal, without its figures.
    pub fn reason(&self) -> RejectReason {
        match self {
            Rejection::NonFinite { .. } => RejectReason::NonFinite,
            Rejection::TimeNotIncreasing { .. } => RejectReason::TimeNotIncreasing,
            Rejection::PeriodMismatch { .. } | Rejection::ForeignPeriod { .. } => {
                RejectReason::PeriodMismatch
            }
            Rejection::TimeOutOfRange { .. } => RejectReason::TimeOutOfRange,
        }
    }

    /// A stable code for the reason (`non_finite`, `time_not_increasing`,
    /// `period_mismatch`, `time_out_of_range`).
    pub fn code(&self) -> &'static str {
        self.reason().as_str()
    }

    /// Sets the record's index in its batch.
    pub(super) fn set_index(&mut self, i: usize) {
        match self {
            Rejection::NonFinite { index, .. }
            | Rejection::TimeNotIncreasing { index, .. }
            | Rejection::PeriodMismatch { index, .. }
            | Rejection::ForeignPeriod { index, .. }
            | Rejection::TimeOutOfRange { index, .. } => *index = i,
        }
    }
}

/// The kind of a [`Rejection`], for counters and wire codes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[non_exhaustive]
pub enum RejectReason {
    /// A value is NaN or infinite.
    NonFinite,
    /// Time does not increase.
    TimeNotIncreasing,
    /// The time step is not a whole number of sample periods.
    PeriodMismatch,
    /// The time is too large to resolve the sample period.
    TimeOutOfRange,
}

impl RejectReason {
    /// Every reason, in a fixed order (for metrics).
    pub const ALL: [RejectReason; 4] = [
        RejectReason::NonFinite,
        RejectReason::TimeNotIncreasing,
        RejectReason::PeriodMismatch,
        RejectReason::TimeOutOfRange,
    ];

    /// The wire code.
    pub fn as_str(self) -> &'static str {
        match self {
            RejectReason::NonFinite => "non_finite",
            RejectReason::TimeNotIncreasing => "time_not_increasing",
            RejectReason::PeriodMismatch => "period_mismatch",
            RejectReason::TimeOutOfRange => "time_out_of_range",
        }
    }
}

/// What validation needs of the axis: its period and tolerance, the time of the last
/// applied sample and, after a restart of the process, the last time before it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Timeline {
    /// Sample period [s].
    pub period_s: f64,
    /// Relative tolerance on a step's multiple of the period.
    pub tolerance: f64,
    /// Time of the last sample applied in this process.
    pub last_t: Option<f64>,
    /// Time of the last sample before the process restarted (checked when `last_t` is
    /// absent).
    pub resumed_at: Option<f64>,
}

/// How many consecutive steps at the start of a batch, all the same multiple `m >= 2` of
/// the period, mean a recording made at another period (fewer could be a real gap).
pub const STEADY_STEPS: usize = 8;

/// A figure with six significant digits, in the shortest form (`1e-3`, not
/// `1.0000000000000002e-3`).
fn short(x: f64) -> String {
    let rounded: f64 = format!("{x:.5e}").parse().unwrap_or(x);
    format!("{rounded:e}")
}

impl Timeline {
    /// Checks a batch without applying anything: first that its steps are not steadily a
    /// multiple or a fraction of the period ([`Timeline::check_steady`]: the whole batch
    /// was recorded at another period), then record by record.
    pub fn check(&self, batch: &[Sample]) -> Result<(), Rejection> {
        self.check_steady(batch)?;
        self.check_records(batch)
    }

    /// Refuses a batch whose first [`STEADY_STEPS`] steps are all the same multiple
    /// `m >= 2` of the period, or all the same fraction `1/m` of it (within the
    /// tolerance): a recording made at another period (1 kHz posted to a 10 kHz axis, or
    /// 10 kHz to a 1 kHz one). A real gap (a few steps of `m >= 2` among steps of one
    /// period) passes, and so does a batch of [`STEADY_STEPS`] records or fewer (too few to
    /// tell). Checks nothing else.
    pub fn check_steady(&self, batch: &[Sample]) -> Result<(), Rejection> {
        let Some(head) = batch.get(..=STEADY_STEPS) else {
            return Ok(());
        };
        let period = self.period_s;
        // `m` for a step of `m` periods, `-m` for one of `1/m` of a period.
        let multiple = |w: &[Sample]| {
            let r = (w[1].t - w[0].t) / period;
            if !(r > 0.0 && r.is_finite()) {
                return None;
            }
            let (q, sign) = if r >= 1.0 { (r, 1.0) } else { (1.0 / r, -1.0) };
            let m = q.round();
            (m >= 2.0 && (q - m).abs() <= self.tolerance * m).then_some(sign * m)
        };
        let mut steps = head.windows(2).map(multiple);
        let Some(Some(m)) = steps.next() else {
            return Ok(());
        };
        if steps.all(|s| s == Some(m)) {
            let step = (head[STEADY_STEPS].t - head[0].t) / STEADY_STEPS as f64;
            return Err(Rejection::ForeignPeriod {
                index: 0,
                step,
                period,
            });
        }
        Ok(())
    }

    fn check_records(&self, batch: &[Sample]) -> Result<(), Rejection> {
        let mut previous = self.last_t;
        let resumed = self.resumed_at.filter(|_| previous.is_none());
        let period = self.period_s;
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
                if m < 1.0 || (dt / period - m).abs() > self.tolerance * m.max(1.0) {
                    return Err(Rejection::PeriodMismatch { index, dt, period });
                }
            }
            previous = Some(s.t);
        }
        Ok(())
    }
}
