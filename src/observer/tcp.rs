//! The running TCP observer of equation (6) and the hot swap of its matrices.
//!
//! Per sample: `e = z - C x̂⁻`, the estimate `x̂ = x̂⁻ + Kf e`, the prediction
//! `x̂⁻ ← G x̂⁻ + H v + K_I e` (equation (6), predictor form; `K_I = G Kf`), with
//! `z = [u, y''_meas]` and `v = [F, y''_meas]`. No allocation and no lock: the current
//! [`ObserverSet`] is held in an `Arc`; a published new set is picked up at the next sample
//! boundary after one atomic load of the version, and the state carries over.
//!
//! The second row of `C x̂` is the *spring* acceleration `(K(u-y) + C(u'-y'))/M2`: the
//! external TCP force `P` is not in the model, and the Kalman correction absorbs only part
//! of it. What is left shows in the accelerometer residual `y''_meas - C x̂`; its
//! first-order low-pass (bandwidth [`EXTERNAL_FORCE_BANDWIDTH_HZ`]) added to `C x̂` is the
//! TCP acceleration with the external force in it (a complementary filter: the model
//! above the bandwidth, the accelerometer below). The residual is not `P/M2` itself:
//! statically a TCP force and a slide force are indistinguishable from `u, F, y''`, and
//! the share of `P` the correction put into the deflection is not in it.
#![allow(non_snake_case)]

use super::set::ObserverSet;
use crate::sample::Sample;
use arc_swap::ArcSwap;
use nalgebra::{Vector2, Vector4};
use std::sync::Arc;

/// Default bandwidth of the external TCP force estimate [Hz]: wide enough for a cutting
/// force's slow part and a step, narrow enough to keep the accelerometer's noise out.
pub const EXTERNAL_FORCE_BANDWIDTH_HZ: f64 = 50.0;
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
    /// TCP acceleration from the spring, the second row of `C x̂` (noiseless: what the
    /// paper feeds back; it lacks the external force `P/M2`) [m/s²].
    pub ddy: f64,
    /// TCP acceleration with the external force: `C x̂` plus the low-passed accelerometer
    /// residual [m/s²]. What an acceleration loop should feed back.
    pub ddy_total: f64,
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
/// next sample. Versions are strictly increasing: a set in place is never replaced by an
/// older one, and each published version is counted as one swap at most.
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
                // Racing publishers finish in any order: the announced version only ever
                // grows, so it never falls behind the set in place.
                self.version.fetch_max(version, Ordering::AcqRel);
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
    /// Low-passed accelerometer residual `y''_meas - C x̂` [m/s²].
    external: f64,
    external_bandwidth_hz: f64,
    /// Smoothing factor of the residual filter for the current period.
    external_alpha: f64,
}

fn smoothing(bandwidth_hz: f64, period_s: f64) -> f64 {
    1.0 - (-std::f64::consts::TAU * bandwidth_hz * period_s).exp()
}

impl TcpObserver {
    /// An observer with fixed matrices, started at rest at the slide position `u0`.
    pub fn new(set: ObserverSet, u0: f64) -> Self {
        Self::start(Arc::new(set), None, u0)
    }

    fn start(set: Arc<ObserverSet>, slot: Option<Arc<ObserverSlot>>, u0: f64) -> Self {
        let external_alpha = smoothing(EXTERNAL_FORCE_BANDWIDTH_HZ, set.period_s);
        Self {
            set,
            slot,
            x: Vector4::new(u0, u0, 0.0, 0.0),
            swaps: 0,
            external: 0.0,
            external_bandwidth_hz: EXTERNAL_FORCE_BANDWIDTH_HZ,
            external_alpha,
        }
    }

    /// Sets the bandwidth of the external TCP force estimate [Hz] (finite, positive).
    pub fn with_external_force_bandwidth(mut self, hz: f64) -> Self {
        assert!(
            hz.is_finite() && hz > 0.0,
            "bandwidth must be positive, got {hz}"
        );
        self.external_bandwidth_hz = hz;
        self.external_alpha = smoothing(hz, self.set.period_s);
        self
    }

    /// An observer that follows the sets published in `slot`.
    pub fn with_slot(slot: Arc<ObserverSlot>, u0: f64) -> Self {
        Self::start(slot.load(), Some(slot), u0)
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
        self.external = 0.0;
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
        if set.period_s != self.set.period_s {
            self.external_alpha = smoothing(self.external_bandwidth_hz, set.period_s);
        }
        self.set = set;
        self.swaps += 1;
    }

    /// One sample of equation (6). A sample without an accelerometer reading uses the
    /// model's own acceleration as the input and makes no accelerometer correction.
    #[inline]
    pub fn step(&mut self, s: &Sample) -> TcpEstimate {
        if let Some(slot) = &self.slot
            && slot.version.load(Ordering::Acquire) > self.set.version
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
        let ddy = (m.C.row(1) * xf)[0];
        if s.ddy.is_some() {
            self.external += self.external_alpha * (acc - ddy - self.external);
        }
        TcpEstimate {
            t: s.t,
            y: xf[1],
            dy: xf[3],
            ddy,
            ddy_total: ddy + self.external,
            u: xf[0],
            du: xf[2],
            innovation: [e[0], e[1]],
            version: m.version,
        }
    }
}
