//! Keeping the observer tuned: when the identified parameters have moved by more than
//! their uncertainty justifies, or by more than the TCP estimate is sensitive to, a new
//! observer set is designed and published through the observer's hot swap.
//!
//! The decision is made per estimate ([`Retuner::offer`]): a parameter `p` triggers a
//! swap when `|p - p_published| > max(k σ_p, tolerance_p · p_published)`. The first term
//! keeps noise from causing swaps; the second skips changes too small to matter (by the
//! figure-5 sensitivity the estimate barely cares about a few percent of `M1` or `M2`, much
//! more about `wn`). The design itself (7 µs here) runs either inline or on a worker
//! thread that always designs the newest request and drops the ones it did not get to.

use super::Estimate;
use crate::model::ModalParams;
use crate::observer::{GainDesign, ObserverSet, ObserverSlot, SensorNoise};
use std::sync::mpsc;
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;

/// When to swap.
#[derive(Debug, Clone, PartialEq)]
pub struct RetuneConfig {
    /// How many standard deviations a change must exceed.
    pub sigma_factor: f64,
    /// Relative changes below which nothing is swapped, `[wn, xi, M1, mu]`.
    pub tolerance: [f64; 4],
    /// Shortest time between two swaps [s].
    pub min_interval_s: f64,
    /// The gain design of the published sets.
    pub gain: GainDesign,
}

impl Default for RetuneConfig {
    fn default() -> Self {
        Self {
            sigma_factor: 2.0,
            tolerance: [0.005, 0.2, 0.05, 0.05],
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

enum Mode {
    Inline,
    Background {
        requests: Option<mpsc::Sender<(f64, ModalParams)>>,
        worker: Option<JoinHandle<()>>,
    },
}

/// Decides on swaps and publishes new sets into a slot.
pub struct Retuner {
    cfg: RetuneConfig,
    slot: Arc<ObserverSlot>,
    period_s: f64,
    published: ModalParams,
    last_request_t: f64,
    mode: Mode,
    log: Arc<Mutex<SwapLog>>,
    failures: Arc<Mutex<u64>>,
}

/// Swaps kept in the log (the newest; older ones are counted, not kept).
pub const SWAP_LOG_KEPT: usize = 1000;

/// The newest swaps, numbered from 0 in the order they were made.
#[derive(Debug, Default)]
struct SwapLog {
    records: std::collections::VecDeque<SwapRecord>,
    total: u64,
}

impl SwapLog {
    fn push(&mut self, r: SwapRecord) {
        if self.records.len() == SWAP_LOG_KEPT {
            self.records.pop_front();
        }
        self.records.push_back(r);
        self.total += 1;
    }

    /// The kept records numbered `n` or later, and the number of the next one.
    fn since(&self, n: u64) -> (Vec<SwapRecord>, u64) {
        let first = self.total - self.records.len() as u64;
        let skip = n.saturating_sub(first).min(self.records.len() as u64) as usize;
        (
            self.records.iter().skip(skip).copied().collect(),
            self.total,
        )
    }
}

fn design_and_publish(
    slot: &ObserverSlot,
    params: ModalParams,
    period: f64,
    gain: &GainDesign,
    t: f64,
    log: &Mutex<SwapLog>,
    failures: &Mutex<u64>,
) {
    match ObserverSet::design(params, period, gain) {
        Ok(set) => {
            let version = slot.publish(set);
            if let Ok(mut log) = log.lock() {
                log.push(SwapRecord { t, version, params });
            }
        }
        Err(_) => {
            if let Ok(mut f) = failures.lock() {
                *f += 1;
            }
        }
    }
}

impl Retuner {
    /// A retuner for `slot`, which currently holds a set for `published`. `background`
    /// puts the design on a worker thread.
    pub fn new(
        cfg: RetuneConfig,
        slot: Arc<ObserverSlot>,
        published: ModalParams,
        period_s: f64,
        background: bool,
    ) -> Self {
        let log = Arc::new(Mutex::new(SwapLog::default()));
        let failures = Arc::new(Mutex::new(0));
        let mode = if background {
            let (tx, rx) = mpsc::channel::<(f64, ModalParams)>();
            let (slot, gain, log, failures) = (
                slot.clone(),
                cfg.gain.clone(),
                log.clone(),
                failures.clone(),
            );
            let worker = std::thread::Builder::new()
                .name("flexid-retune".into())
                .spawn(move || {
                    while let Ok(mut request) = rx.recv() {
                        // Only the newest request matters.
                        while let Ok(newer) = rx.try_recv() {
                            request = newer;
                        }
                        design_and_publish(
                            &slot, request.1, period_s, &gain, request.0, &log, &failures,
                        );
                    }
                })
                .expect("spawning the retune worker");
            Mode::Background {
                requests: Some(tx),
                worker: Some(worker),
            }
        } else {
            Mode::Inline
        };
        Self {
            cfg,
            slot,
            period_s,
            published,
            last_request_t: f64::NEG_INFINITY,
            mode,
            log,
            failures,
        }
    }

    /// Whether `e` differs enough from the published parameters to swap.
    pub fn wants_swap(&self, e: &Estimate) -> bool {
        let (p, q) = (&e.params, &self.published);
        let now = [p.wn(), p.xi(), p.m1(), p.mu()];
        let then = [q.wn(), q.xi(), q.m1(), q.mu()];
        let std = [e.std.wn_rad_s, e.std.xi, e.std.m1_kg, e.std.mu];
        (0..4).any(|i| {
            let d = (now[i] - then[i]).abs();
            d > self.cfg.sigma_factor * std[i] && d > self.cfg.tolerance[i] * then[i]
        })
    }

    /// Offers an estimate; swaps when it should. Returns whether a swap was requested.
    pub fn offer(&mut self, e: &Estimate) -> bool {
        use super::Status;
        if !matches!(e.status, Status::Converging | Status::Converged)
            || e.t - self.last_request_t < self.cfg.min_interval_s
            || !self.wants_swap(e)
        {
            return false;
        }
        self.last_request_t = e.t;
        self.published = e.params;
        match &self.mode {
            Mode::Inline => design_and_publish(
                &self.slot,
                e.params,
                self.period_s,
                &self.cfg.gain,
                e.t,
                &self.log,
                &self.failures,
            ),
            Mode::Background { requests, .. } => {
                if let Some(tx) = requests {
                    let _ = tx.send((e.t, e.params));
                }
            }
        }
        true
    }

    /// The parameters last asked for.
    pub fn published(&self) -> ModalParams {
        self.published
    }

    /// The newest swaps (at most [`SWAP_LOG_KEPT`]), oldest first.
    pub fn log(&self) -> Vec<SwapRecord> {
        self.log_since(0).0
    }

    /// The kept swaps numbered `n` or later (numbered from 0 in the order made), and the
    /// number the next swap will have (the count so far).
    pub fn log_since(&self, n: u64) -> (Vec<SwapRecord>, u64) {
        self.log.lock().map(|l| l.since(n)).unwrap_or_default()
    }

    /// Swaps made so far.
    pub fn swaps(&self) -> u64 {
        self.log.lock().map(|l| l.total).unwrap_or(0)
    }

    /// Designs that failed (no stabilising gain for the estimated parameters).
    pub fn failures(&self) -> u64 {
        self.failures.lock().map(|f| *f).unwrap_or(0)
    }

    /// Waits for the worker to finish what it was asked (no-op inline).
    pub fn finish(&mut self) {
        if let Mode::Background { requests, worker } = &mut self.mode {
            requests.take();
            if let Some(w) = worker.take() {
                let _ = w.join();
            }
        }
    }
}

impl Drop for Retuner {
    fn drop(&mut self) {
        self.finish();
    }
}

impl std::fmt::Debug for Retuner {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Retuner")
            .field("published", &self.published)
            .field("swaps", &self.swaps())
            .finish()
    }
}
