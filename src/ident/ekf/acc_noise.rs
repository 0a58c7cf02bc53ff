//! The accelerometer's noise in the estimate's error covariance `Pe` (`docs/model.md`
//! §13.1).
//!
//! The measured acceleration is both the TCP's input (it drives `y'`, §7.1) and the
//! accelerometer's row's measurement. One reading's noise `n` therefore enters the error
//! twice: through the TCP's motion integrated from it, and through the innovation of the
//! row that compares it with the spring's acceleration. `P`, which sets the gains, treats
//! the two as independent (a held random acceleration in `Q` and `r` in the row), and so
//! did `Pe`: at the resonance the two cancel (the TCP's position integrated from the noise
//! is what the spring's acceleration turns back into it), and `Pe` stated the `wn` and `xi`
//! the accelerometer's noise leaves some three times wider than their scatter. `Pe` now
//! follows the error exactly, with the cross-covariance `c = E[e n]` of the error with the
//! last reading's noise:
//!
//! - over an interval with the acceleration linear between readings `n0`, `n1` the TCP's
//!   error gains `g0 n0 + g1 n1`, `g0 = (T²/3, T/2)`, `g1 = (T²/6, T/2)` in `(y, y')`
//!   (a reading missing: the other held, or the model's acceleration, noiseless), so
//!   `Pe ← Φ Pe Φᵀ + Φ c g0ᵀ + g0 (Φ c)ᵀ + r (g0 g0ᵀ + g1 g1ᵀ)` and `c ← r g1`;
//! - the accelerometer's row, innovation `n - h e`, gain `k`: `e ← (I - k h) e + k n`, so
//!   `Pe ← (I - k h) Pe (I - k h)ᵀ + k r kᵀ + (I - k h) c kᵀ + k cᵀ (I - k h)ᵀ` (the Joseph
//!   form with `Pe hᵀ - c` and `h Pe hᵀ + r - 2 h c`) and `c ← (I - k h) c + k r`;
//! - the scale's row (its own noise): `c ← (I - k h) c`.

use super::covariance::Transition;
use super::{DY, Ekf, WN, XI, Y};

/// How many times `Pe` counts in the reported variance of `wn` and `xi` (below a second
/// mode too, where `Pe` keeps the wider independent treatment): the joint filter's
/// estimates of them are biased by the accelerometer's noise (the bias grows with its
/// variance, the scatter with its standard deviation: 16 noise seeds on each of three
/// parked draws, `wn` -0.09…-0.13 %, `xi` -0.34…-0.67 % against a
/// scatter of 0.09-0.15 % and 0.5-0.63 %; on an `ageing` draw `xi` 1.5-1.8 times its
/// scatter low). `1 + 1²`: the scatter and a bias as large.
pub(super) const BIAS_FACTOR: f64 = 2.0;

/// The TCP error's gains `(g0, g1)` in `(y, y')` on the noises of the interval's first and
/// last accelerometer readings, as the mean's propagation uses them (`predict.rs`: linear
/// between two readings; the first held where the last is missing; the model's spring
/// acceleration, noiseless, where the first is missing).
pub(super) fn gains(dt: f64, first: bool, last: bool) -> ([f64; 2], [f64; 2]) {
    let t2 = dt * dt;
    match (first, last) {
        (true, true) => ([t2 / 3.0, dt / 2.0], [t2 / 6.0, dt / 2.0]),
        (true, false) => ([t2 / 2.0, dt], [0.0; 2]),
        (false, true) => ([0.0; 2], [t2 / 6.0, dt / 2.0]),
        (false, false) => ([0.0; 2], [0.0; 2]),
    }
}

impl Ekf {
    /// `Pe`'s accelerometer noise over one interval (after `Φ Pe Φᵀ`): the two readings'
    /// noises and the first one's correlation with the error, `r` the reading's variance.
    pub(super) fn propagate_acc_noise(
        &mut self,
        phi: &Transition,
        (g0, g1): ([f64; 2], [f64; 2]),
        r: f64,
    ) {
        let mut c: [f64; 8] = self.acc_cross.into();
        phi.apply(&mut c);
        let at = [Y, DY];
        for (a, &i) in at.iter().enumerate() {
            for j in 0..8 {
                // `Φ c g0ᵀ + g0 (Φ c)ᵀ`, element (i, j) and (j, i).
                let v = c[j] * g0[a];
                self.Pe[(j, i)] += v;
                self.Pe[(i, j)] += v;
            }
            for (b, &j) in at.iter().enumerate() {
                self.Pe[(i, j)] += r * (g0[a] * g0[b] + g1[a] * g1[b]);
            }
        }
        self.acc_cross.fill(0.0);
        self.acc_cross[Y] = r * g1[0];
        self.acc_cross[DY] = r * g1[1];
    }

    /// A prior in `Pe` is reported as stated: `wn`'s and `xi`'s variances count
    /// [`BIAS_FACTOR`] times in the report, for the bias the accelerometer's
    /// noise drives, which a prior (a restart's, a snapshot's) does not hold; their rows
    /// and columns in `block` are scaled down by its root here.
    pub(super) fn prior_as_stated(&mut self, block: std::ops::Range<usize>) {
        let f = BIAS_FACTOR.sqrt().recip();
        for i in [WN, XI].into_iter().filter(|i| block.contains(i)) {
            for j in 0..8 {
                self.Pe[(i, j)] *= f;
                self.Pe[(j, i)] *= f;
            }
        }
    }
}
