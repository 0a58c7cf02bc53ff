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

    /// The kind of refusal, without its figures.
    pub fn reason(&self) -> RejectReason {
        match self {
            Rejection::NonFinite { .. } => RejectReason::NonFinite,
            Rejection::TimeNotIncreasing { .. } => RejectReason::TimeNotIncreasing,
            Rejection::PeriodMismatch { .. } => RejectReason::PeriodMismatch,
            Rejection::TimeOutOfRange { .. } => RejectReason::TimeOutOfRange,
        }
    }

    /// A stable code for the reason (`non_finite`, `time_not_increasing`,
    /// `period_mismatch`, `time_out_of_range`).
    pub fn code(&self) -> &'static str {
        self.reason().as_str()
    }

    pub(super) fn set_index(&mut self, i: usize) {
        match self {
            Rejection::NonFinite { index, .. }
            | Rejection::TimeNotIncreasing { index, .. }
            | Rejection::PeriodMismatch { index, .. }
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

impl Timeline {
    /// Checks a batch, record by record, without applying anything.
    pub fn check(&self, batch: &[Sample]) -> Result<(), Rejection> {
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
