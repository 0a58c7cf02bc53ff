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

use super::ring::SeqRing;
use crate::ident::Estimate;
use crate::model::{ModalParams, ParamError, PerParam, check_non_negative};
use crate::observer::{GainDesign, ObserverSet, ObserverSlot, SensorNoise};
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
        }
    }
}

impl RetuneConfig {
    /// Checks every figure, naming the first bad one (`retune.sigma_factor`, …).
    pub fn validate(&self) -> Result<(), ParamError> {
        check_non_negative("retune.sigma_factor", self.sigma_factor)?;
        self.tolerance.check_non_negative("retune.tolerance")?;
        check_non_negative("retune.min_interval_s", self.min_interval_s)?;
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
    failures: u64,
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
            failures: 0,
        }
    }

    /// Whether `e` differs enough from the published parameters to swap.
    pub fn wants_swap(&self, e: &Estimate) -> bool {
        let now = e.params.per_param().to_array();
        let then = self.published.per_param().to_array();
        let std = [e.std.wn_rad_s, e.std.xi, e.std.m1_kg, e.std.mu];
        let tolerance = self.cfg.tolerance.to_array();
        (0..4).any(|i| {
            let d = (now[i] - then[i]).abs();
            d > self.cfg.sigma_factor * std[i] && d > tolerance[i] * then[i]
        })
    }

    /// Offers an estimate; designs and publishes a new set when it should. Returns the
    /// swap made, if any.
    pub fn offer(&mut self, e: &Estimate) -> Option<SwapRecord> {
        if !e.status.is_trusted()
            || e.t - self.last_request_t < self.cfg.min_interval_s
            || !self.wants_swap(e)
        {
            return None;
        }
        self.last_request_t = e.t;
        self.published = e.params;
        match ObserverSet::design(e.params, self.period_s, &self.cfg.gain) {
            Ok(set) => {
                let record = SwapRecord {
                    t: e.t,
                    version: self.slot.publish(set),
                    params: e.params,
                };
                self.log.push(record);
                Some(record)
            }
            Err(_) => {
                self.failures += 1;
                None
            }
        }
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
        self.failures
    }
}
