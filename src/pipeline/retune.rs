//! Keeping the observer tuned: when the identified parameters have moved by more than
//! their uncertainty justifies, or by more than the TCP estimate is sensitive to, a new
//! observer set is designed and published through the observer's hot swap.
//!
//! The decision is made per estimate ([`Retuner::offer`]): a parameter `p` triggers a
//! swap when `|p - p_published| > max(k σ_p, tolerance_p · p_published)`. The first term
//! keeps noise from causing swaps; the second skips changes too small to matter (by the
//! figure-5 sensitivity the estimate barely cares about a few percent of `M1` or `M2`, much
//! more about `wn`). The design (about 10 µs) runs inline, between two samples, at most
//! once per `min_interval_s`: deterministic, no thread, no lock.
//!
//! A swap never makes things worse: only a trusted estimate (`converging`, `converged`)
//! is acted on, and the candidate set must predict the scale and the accelerometer over
//! the last window of samples no worse than the running set does (a shadow run of both
//! from the window's start). Refusals are counted by reason ([`Refusals`]).

use super::ring::SeqRing;
use crate::ident::Estimate;
use crate::model::{ModalParams, ParamError, PerParam, check_non_negative};
use crate::observer::{GainDesign, ObserverSet, ObserverSlot, SensorNoise, TcpObserver};
use crate::sample::Sample;
use std::sync::Arc;

/// When to swap.
#[derive(Debug, Clone, PartialEq)]
pub struct RetuneConfig {
    /// How many standard deviations a change must exceed.
    pub sigma_factor: f64,
    /// Relative changes below which nothing is swapped.
    pub tolerance: PerParam<f64>,
    /// Shortest time between two swaps [s].
    pub min_interval_s: f64,
    /// The gain design of the published sets.
    pub gain: GainDesign,
    /// How long an estimate must have been trusted, without a break, before it is acted on
    /// [s]: an identifier converging from a guess can be briefly confident and wrong.
    pub settle_s: f64,
    /// The shadow run's window [s] (the newest contiguous samples; its first fifth lets
    /// both observers settle and is not scored).
    pub shadow_window_s: f64,
    /// A candidate whose normalised prediction error over the window exceeds the running
    /// set's by more than this factor is refused.
    pub shadow_tolerance: f64,
}

impl Default for RetuneConfig {
    fn default() -> Self {
        Self {
            sigma_factor: 2.0,
            tolerance: [0.005, 0.2, 0.05, 0.05].into(),
            min_interval_s: 0.01,
            // A moving axis has friction the observer's model leaves out: the sets the
            // pipeline publishes allow 20 N of it (see BENCHMARKS.md for the trade-off).
            gain: GainDesign::Kalman(SensorNoise {
                unmodelled_force_n: 20.0,
                ..SensorNoise::default()
            }),
            settle_s: 0.5,
            shadow_window_s: 0.1,
            shadow_tolerance: 1.05,
        }
    }
}

impl RetuneConfig {
    /// Checks every figure, naming the first bad one (`retune.sigma_factor`, …).
    pub fn validate(&self) -> Result<(), ParamError> {
        check_non_negative("retune.sigma_factor", self.sigma_factor)?;
        self.tolerance.check_non_negative("retune.tolerance")?;
        check_non_negative("retune.min_interval_s", self.min_interval_s)?;
        check_non_negative("retune.shadow_window_s", self.shadow_window_s)?;
        check_non_negative("retune.settle_s", self.settle_s)?;
        if !(self.shadow_tolerance >= 1.0) {
            return Err(ParamError::new(
                "retune.shadow_tolerance",
                self.shadow_tolerance,
                "must be at least 1 (a candidate may not be required to beat the running set)",
            ));
        }
        if let GainDesign::Kalman(noise) = &self.gain {
            noise.validate()?;
        }
        Ok(())
    }
}

/// A swap that was made.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SwapRecord {
    /// When the estimate that asked for it was made [s].
    pub t: f64,
    /// The version published.
    pub version: u64,
    /// The parameters of the new set.
    pub params: ModalParams,
}

/// Why a wanted swap was not made, counted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Refusals {
    /// The estimate asked for a change but was not trusted (`disturbed`, `diverged`,
    /// `insufficient_excitation`), or not yet for `settle_s`.
    pub untrusted: u64,
    /// No stabilising gain for the estimated parameters.
    pub design_failed: u64,
    /// The candidate predicted the last window worse than the running set.
    pub worse_in_shadow: u64,
}

impl Refusals {
    /// All refusals.
    pub fn total(&self) -> u64 {
        self.untrusted + self.design_failed + self.worse_in_shadow
    }
}

/// Swaps kept in the log (the newest; older ones are counted, not kept).
pub const SWAP_LOG_KEPT: usize = 1000;

/// Decides on swaps and publishes new sets into a slot.
#[derive(Debug)]
pub struct Retuner {
    cfg: RetuneConfig,
    slot: Arc<ObserverSlot>,
    period_s: f64,
    published: ModalParams,
    last_request_t: f64,
    log: SeqRing<SwapRecord>,
    refused: Refusals,
    /// Since when the offered estimates have been trusted without a break.
    trusted_since: Option<f64>,
}

impl Retuner {
    /// A retuner for `slot`, which currently holds a set for `published`.
    pub fn new(
        cfg: RetuneConfig,
        slot: Arc<ObserverSlot>,
        published: ModalParams,
        period_s: f64,
    ) -> Self {
        Self {
            cfg,
            slot,
            period_s,
            published,
            last_request_t: f64::NEG_INFINITY,
            log: SeqRing::new(SWAP_LOG_KEPT),
            refused: Refusals::default(),
            trusted_since: None,
        }
    }

    /// The gain design of the sets designed from now on (the axis's sensor figures, once
    /// read off its samples).
    pub fn set_gain(&mut self, gain: GainDesign) {
        self.cfg.gain = gain;
    }

    /// Whether `e` differs enough from the published parameters to swap.
    pub fn wants_swap(&self, e: &Estimate) -> bool {
        let now = e.params.per_param().to_array();
        let then = self.published.per_param().to_array();
        let std = e.std.to_array();
        let tolerance = self.cfg.tolerance.to_array();
        (0..4).any(|i| {
            let d = (now[i] - then[i]).abs();
            d > self.cfg.sigma_factor * std[i] && d > tolerance[i] * then[i]
        })
    }

    /// Offers an estimate; designs and publishes a new set when it should, `window`
    /// giving the newest contiguous samples for the shadow run (asked for only when a
    /// candidate is designed). Returns the swap made, if any.
    pub fn offer<'a>(
        &mut self,
        e: &Estimate,
        window: impl FnOnce() -> &'a [Sample],
    ) -> Option<SwapRecord> {
        let trusted = e.status.is_trusted();
        if !trusted {
            self.trusted_since = None;
        } else if self.trusted_since.is_none() {
            self.trusted_since = Some(e.t);
        }
        if e.t - self.last_request_t < self.cfg.min_interval_s || !self.wants_swap(e) {
            return None;
        }
        self.last_request_t = e.t;
        let settled = self
            .trusted_since
            .is_some_and(|since| e.t - since >= self.cfg.settle_s);
        if !(trusted && settled) {
            self.refused.untrusted += 1;
            return None;
        }
        let Ok(candidate) = ObserverSet::design(e.params, self.period_s, &self.cfg.gain) else {
            self.refused.design_failed += 1;
            return None;
        };
        let n = (self.cfg.shadow_window_s / self.period_s).round() as usize;
        let samples = window();
        let samples = &samples[samples.len().saturating_sub(n)..];
        if !shadow_no_worse(
            &candidate,
            &self.slot.load(),
            samples,
            self.cfg.shadow_tolerance,
        ) {
            self.refused.worse_in_shadow += 1;
            return None;
        }
        self.published = e.params;
        let record = SwapRecord {
            t: e.t,
            version: self.slot.publish(candidate),
            params: e.params,
        };
        self.log.push(record);
        Some(record)
    }

    /// The parameters last asked for.
    pub fn published(&self) -> ModalParams {
        self.published
    }

    /// The newest swaps (at most [`SWAP_LOG_KEPT`]), oldest first.
    pub fn log(&self) -> Vec<SwapRecord> {
        self.log.iter().copied().collect()
    }

    /// The kept swaps numbered `n` or later (numbered from 0 in the order made), and the
    /// number the next swap will have (the count so far).
    pub fn log_since(&self, n: u64) -> (Vec<SwapRecord>, u64) {
        (
            self.log.since(n).map(|(_, r)| *r).collect(),
            self.log.total(),
        )
    }

    /// Swaps made so far.
    pub fn swaps(&self) -> u64 {
        self.log.total()
    }

    /// Designs that failed (no stabilising gain for the estimated parameters).
    pub fn failures(&self) -> u64 {
        self.refused.design_failed
    }

    /// The wanted swaps that were refused, by reason.
    pub fn refused(&self) -> Refusals {
        self.refused
    }
}

/// The shadow run: both sets' observers from rest at the window's first sample, scored on
/// the one-step prediction errors of the scale and the accelerometer normalised by each
/// set's `R` (the first fifth of the window not scored: the start from rest). Whether the
/// candidate's score is within `tolerance` times the running set's. Too short a window
/// (under 50 samples) decides nothing: the candidate goes in, as before shadow runs.
fn shadow_no_worse(
    candidate: &ObserverSet,
    running: &ObserverSet,
    window: &[Sample],
    tolerance: f64,
) -> bool {
    if window.len() < 50 {
        return true;
    }
    let score = |set: &ObserverSet| {
        let (ru, ra) = (running.R[(0, 0)], running.R[(1, 1)]);
        let mut observer = TcpObserver::new(set.clone(), window[0].u);
        let skip = window.len() / 5;
        let mut sum = 0.0;
        for (k, s) in window.iter().enumerate() {
            let e = observer.step(s).innovation;
            if k >= skip {
                sum += e[0] * e[0] / ru + e[1] * e[1] / ra;
            }
        }
        sum
    };
    let (new, old) = (score(candidate), score(running));
    // NaN (an overflow) refuses the candidate unless the running set overflowed too.
    new <= tolerance * old || (!old.is_finite() && new.is_finite())
}
