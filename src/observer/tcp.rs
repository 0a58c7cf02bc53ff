//! The running TCP observer of equation (6) and the hot swap of its matrices.
//!
//! Per sample: `e = z - C x̂⁻`, the estimate `x̂ = x̂⁻ + Kf e`, the prediction
//! `x̂⁻ ← G x̂⁻ + H v + K_I e` (equation (6), predictor form; `K_I = G Kf`), with
//! `z = [u, y''_meas]` and `v = [F, y''_meas]`. No allocation and no lock: the current
//! [`ObserverSet`] is held in an `Arc`; a published new set is picked up at the next sample
//! boundary after one atomic load of the version, and the state carries over.
#![allow(non_snake_case)]

use super::set::ObserverSet;
use crate::sample::Sample;
use arc_swap::ArcSwap;
use nalgebra::{Vector2, Vector4};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

/// The observer state `x = [u, y, u', y']`.
pub type TcpState = Vector4<f64>;

/// What the observer knows at one sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TcpEstimate {
    /// Time of the sample [s].
    pub t: f64,
    /// TCP position `ŷ` [m].
    pub y: f64,
    /// TCP velocity [m/s].
    pub dy: f64,
    /// TCP acceleration, the second row of `C x̂` (noiseless: what the paper feeds back) [m/s²].
    pub ddy: f64,
    /// Slide position [m].
    pub u: f64,
    /// Slide velocity [m/s].
    pub du: f64,
    /// Innovation `z - C x̂⁻` (scale [m], accelerometer [m/s²]).
    pub innovation: [f64; 2],
    /// Version of the matrices that produced it.
    pub version: u64,
}

/// Where a producer publishes new observer sets for one running observer.
///
/// `publish` may be called from any thread; the observer picks the newest set up at its
/// next sample.
#[derive(Debug)]
pub struct ObserverSlot {
    version: AtomicU64,
    current: ArcSwap<ObserverSet>,
}

impl ObserverSlot {
    /// A slot holding `set` as version 1.
    pub fn new(mut set: ObserverSet) -> Arc<Self> {
        set.version = 1;
        Arc::new(Self {
            version: AtomicU64::new(1),
            current: ArcSwap::from_pointee(set),
        })
    }

    /// Publishes `set` as the next version and returns that version.
    pub fn publish(&self, mut set: ObserverSet) -> u64 {
        // One publisher at a time would not need the loop; several may race.
        loop {
            let current = self.current.load();
            let version = current.version + 1;
            set.version = version;
            let next = Arc::new(set);
            let previous = self.current.compare_and_swap(&*current, next.clone());
            if Arc::ptr_eq(&previous, &current) {
                self.version.store(version, Ordering::Release);
                return version;
            }
            set = Arc::try_unwrap(next).unwrap_or_else(|a| (*a).clone());
        }
    }

    /// The newest published version.
    pub fn version(&self) -> u64 {
        self.version.load(Ordering::Acquire)
    }

    /// The newest published set.
    pub fn load(&self) -> Arc<ObserverSet> {
        self.current.load_full()
    }
}

/// The running observer of equation (6).
#[derive(Debug, Clone)]
pub struct TcpObserver {
    set: Arc<ObserverSet>,
    slot: Option<Arc<ObserverSlot>>,
    /// A-priori state `x̂(k|k-1)`.
    x: TcpState,
    swaps: u64,
}

impl TcpObserver {
    /// An observer with fixed matrices, started at rest at the slide position `u0`.
    pub fn new(set: ObserverSet, u0: f64) -> Self {
        Self {
            set: Arc::new(set),
            slot: None,
            x: Vector4::new(u0, u0, 0.0, 0.0),
            swaps: 0,
        }
    }

    /// An observer that follows the sets published in `slot`.
    pub fn with_slot(slot: Arc<ObserverSlot>, u0: f64) -> Self {
        Self {
            set: slot.load(),
            slot: Some(slot),
            x: Vector4::new(u0, u0, 0.0, 0.0),
            swaps: 0,
        }
    }

    /// The matrices in use.
    pub fn set(&self) -> &ObserverSet {
        &self.set
    }

    /// How many times the matrices were swapped.
    pub fn swaps(&self) -> u64 {
        self.swaps
    }

    /// The a-priori state `x̂(k|k-1)` for the next sample.
    pub fn state(&self) -> TcpState {
        self.x
    }

    /// Restarts the state at rest at the slide position `u0`.
    pub fn reset(&mut self, u0: f64) {
        self.x = Vector4::new(u0, u0, 0.0, 0.0);
    }

    /// Predicts one sample ahead without a measurement (a missing sample), the inputs held
    /// (without an accelerometer reading, the model's own acceleration).
    pub fn coast(&mut self, f: f64, ddy: Option<f64>) {
        let m = &*self.set;
        let acc = ddy.unwrap_or_else(|| (m.C.row(1) * self.x)[0]);
        self.x = m.G * self.x + m.H * Vector2::new(f, acc);
    }

    /// Replaces the matrices now (between two samples); the state carries over.
    pub fn swap(&mut self, set: Arc<ObserverSet>) {
        self.set = set;
        self.swaps += 1;
    }

    /// One sample of equation (6). A sample without an accelerometer reading uses the
    /// model's own acceleration as the input and makes no accelerometer correction.
    #[inline]
    pub fn step(&mut self, s: &Sample) -> TcpEstimate {
        if let Some(slot) = &self.slot
            && slot.version.load(Ordering::Acquire) != self.set.version
        {
            let set = slot.load();
            self.swap(set);
        }
        let m = &*self.set;
        let x = self.x;
        let predicted = m.C * x;
        let (acc, e) = match s.ddy {
            Some(a) => (a, Vector2::new(s.u - predicted[0], a - predicted[1])),
            None => (predicted[1], Vector2::new(s.u - predicted[0], 0.0)),
        };
        let xf = x + m.Kf * e;
        self.x = m.G * x + m.H * Vector2::new(s.f, acc) + m.K * e;
        TcpEstimate {
            t: s.t,
            y: xf[1],
            dy: xf[3],
            ddy: (m.C.row(1) * xf)[0],
            u: xf[0],
            du: xf[2],
            innovation: [e[0], e[1]],
            version: m.version,
        }
    }
}
