//! The force's shape inside the interval where the drive's current loop is not stated
//! (`docs/model.md` §7.2): the filter takes it as linear between samples, the middle of
//! what it can be, from the reading before held over the interval (a trace of the
//! commanded force) to the next one held (a measured force behind a loop far faster than
//! the period). At 1 kHz that choice decides the damping: on `slow_drive` draws the linear
//! force left `xi` up to 14 % high (median 4 %) and `mu` 1-8 % high, the truth within ±2σ
//! in 66 % and 81 % of the trusted looks. A second filter on the same samples takes the next reading held
//! (a loop of [`LEAD_LOOP_PER_PERIOD`] of the period); half the two filters' difference
//! is added to each parameter's σ (at most [`MAX_ALLOWANCE`]). Run only where the period
//! is long against the resonance ([`lead_matters`], judged on the shortest of the first
//! [`INTERVALS`] intervals, so that a dropout there does not decide it): at 10 kHz the
//! shapes agree for resonances under some 130 Hz, and the second filter would double the
//! cost.

use super::{Ekf, M1, MU, Vector8, WN, XI};
use crate::ident::Identifier;
use crate::ident::lag::{LEAD_LOOP_PER_PERIOD, lead_matters};
use crate::sample::Sample;

/// Intervals whose shortest is taken as the period.
const INTERVALS: usize = 8;
/// The largest relative allowance (a second filter that reset or diverged on its own
/// would otherwise widen the σ without bound).
const MAX_ALLOWANCE: f64 = 0.5;

/// The second filter, once the first interval has said whether it is needed.
#[derive(Debug, Clone)]
pub(super) enum Lead {
    /// Before [`INTERVALS`] intervals: the samples so far.
    Undecided(Vec<Sample>),
    /// Not needed: the loop is stated, or the period is short.
    Off,
    On(Box<Ekf>),
}

impl Lead {
    /// The state of a filter started with `stated` true when its loop is given.
    pub(super) fn new(stated: bool) -> Self {
        if stated {
            Self::Off
        } else {
            Self::Undecided(Vec::new())
        }
    }

    /// Steps the second filter with the raw sample `s`; `main`: the first filter, whose
    /// settings it copies.
    pub(super) fn step(&mut self, main: &Ekf, s: &Sample) {
        match self {
            Self::Off => {}
            Self::On(ekf) => ekf.update(s),
            Self::Undecided(kept) => {
                if kept.last().is_some_and(|last| {
                    !(s.t > last.t && s.t - last.t < main.cfg.policy.max_step_s)
                }) {
                    // Out of order or a long gap: start counting again here.
                    kept.clear();
                }
                kept.push(*s);
                if kept.len() <= INTERVALS {
                    return;
                }
                let shortest = kept
                    .windows(2)
                    .map(|w| w[1].t - w[0].t)
                    .fold(f64::INFINITY, f64::min);
                if !lead_matters(main.cfg.initial.resonance_rad_s(), shortest) {
                    *self = Self::Off;
                    return;
                }
                let mut cfg = main.cfg.clone();
                cfg.current_loop_time_constant_s = Some(LEAD_LOOP_PER_PERIOD * shortest);
                let mut ekf = Ekf::new(cfg);
                kept.iter().for_each(|k| ekf.update(k));
                *self = Self::On(Box::new(ekf));
            }
        }
    }

    /// Half the relative difference of the two filters' parameters `(wn, xi, M1, mu)`
    /// (on the logarithms the states are), for the first filter's state `x`; zero where
    /// the second does not run.
    pub(super) fn allowance(&self, x: &Vector8) -> [f64; 4] {
        match self {
            Self::On(lead) => std::array::from_fn(|i| {
                (0.5 * (lead.x[WN + i] - x[WN + i]).abs()).min(MAX_ALLOWANCE)
            }),
            _ => [0.0; 4],
        }
    }
}

const _: () = assert!(XI == WN + 1 && M1 == WN + 2 && MU == WN + 3);
