//! Online identification of the modal parameters `wn, xi, M1, mu` (`docs/model.md` §§6–13):
//! the 8-state extended Kalman filter, recursive least squares, and modal analysis, behind
//! one interface.
//!
//! Architecture invariant: no IO, no async, no JSON here. Identifiers take [`Sample`]s and
//! give [`Estimate`]s; what to do with them (swap observers, store, serve) is decided
//! elsewhere (the pipeline). `ident` builds on `lti` and `sensors`, never on `observer`.

pub mod band;
pub mod consistency;
pub mod drift;
pub mod ekf;
pub mod lag;
pub mod modal;
pub mod rls;
pub mod svf;
pub mod trend;

use crate::model::ModalParams;
use crate::sample::Sample;

/// What an identifier says about its own estimate.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Status {
    /// Still learning: the uncertainty is above the convergence thresholds.
    Converging,
    /// The uncertainty is below the thresholds.
    Converged,
    /// The data carry too little information; the estimate is held, not updated.
    InsufficientExcitation,
    /// The innovations were inconsistent with the model; the estimator was reset to its
    /// last good estimate.
    Diverged,
    /// The data hold a force or a dynamic the model does not explain (a cutting force on
    /// the TCP, an impact, an unmodelled sensor lag): the estimate is held at its last
    /// consistent value and is not to be acted on until the status changes. (The RLS also
    /// says so, learning on, beside a second mode so near that its mass split may be off by
    /// more than its ±2σ: `docs/model.md` §12.5.)
    Disturbed,
}

impl Status {
    /// Whether an estimate with this status may be acted on (an observer swapped in, a
    /// drift alarm raised): it is still learning or it has converged, and the data agree
    /// with the model.
    pub fn is_trusted(self) -> bool {
        matches!(self, Status::Converging | Status::Converged)
    }

    /// The wire name (`converging`, `converged`, `insufficient_excitation`, `diverged`,
    /// `disturbed`).
    pub fn as_str(self) -> &'static str {
        match self {
            Status::Converging => "converging",
            Status::Converged => "converged",
            Status::InsufficientExcitation => "insufficient_excitation",
            Status::Diverged => "diverged",
            Status::Disturbed => "disturbed",
        }
    }
}

/// Standard deviations of the four modal parameters, in their own units.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ParamStd {
    /// [rad/s]
    pub wn_rad_s: f64,
    /// [-]
    pub xi: f64,
    /// [kg]
    pub m1_kg: f64,
    /// [-]
    pub mu: f64,
}

impl ParamStd {
    /// From `[wn, xi, M1, mu]`.
    pub const fn from_array(v: [f64; 4]) -> Self {
        Self {
            wn_rad_s: v[0],
            xi: v[1],
            m1_kg: v[2],
            mu: v[3],
        }
    }

    /// As `[wn, xi, M1, mu]`.
    pub const fn to_array(self) -> [f64; 4] {
        [self.wn_rad_s, self.xi, self.m1_kg, self.mu]
    }
}

/// The figures behind a status.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Figures {
    /// Mean normalised innovation squared over the recent window (1 when consistent): the
    /// EKF's innovations over their predicted variance (50 ms); for the RLS, the flexible
    /// mode's a-priori residual over what the sensor noise alone would give (20 ms).
    pub nis: f64,
    /// Excitation measure (identifier-specific; compared with `excitation_threshold`).
    pub excitation: f64,
    /// The threshold below which the excitation is called insufficient.
    pub excitation_threshold: f64,
    /// Times the identifier was reset after a divergence.
    pub resets: u64,
    /// A force on the TCP (a cut, an impact) keeps the accelerometer out of the parameters'
    /// update (EKF, `docs/model.md` §12.4): the status says `disturbed`, and what the slide's
    /// equation gives (`M1`, the stiffness and damping over `M1`) is still learnt.
    pub tcp_force: bool,
    /// A second structural mode above the first [Hz], named from the accelerance the
    /// two-mass model does not explain (`docs/model.md` §12.5). Named, the identifier learns
    /// from the signals below it only: the parameters are then the first mode's equivalent
    /// two-mass axis.
    pub second_mode_hz: Option<f64>,
    /// The part of `std` that allows for a parameter that moves (the identifier's lag
    /// behind it, from the slide's travel or the estimate's trend: `docs/model.md` §13.1),
    /// in the parameters' units. The rest, `sqrt(std² - tracking_std²)`, is the estimation
    /// part: the error if the axis holds still. Zero for the modal fit; all of `std` where the
    /// RLS's floor for a travelled slide or its memories' difference sets it.
    pub tracking_std: ParamStd,
}

/// An identifier's estimate at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    /// Time of the last sample used [s].
    pub t: f64,
    /// Samples used so far.
    pub samples: u64,
    /// Status.
    pub status: Status,
    /// The parameters.
    pub params: ModalParams,
    /// Their standard deviations.
    pub std: ParamStd,
    /// The figures behind the status.
    pub figures: Figures,
}

/// The one interface over the identifiers: feed samples, read the estimate.
pub trait Identifier {
    /// Uses one more sample (in time order).
    fn update(&mut self, sample: &Sample);
    /// The current estimate.
    fn estimate(&self) -> Estimate;
}

/// Leaving a state after `clear_s` of calm (`disturbed`, the EKF's TCP force): adds `dt` to
/// `calm_s` when `calm`, starts it over otherwise; whether `clear_s` has been reached.
pub(crate) fn calm_for(calm_s: &mut f64, calm: bool, dt: f64, clear_s: f64) -> bool {
    if calm {
        *calm_s += dt;
        *calm_s >= clear_s
    } else {
        *calm_s = 0.0;
        false
    }
}
