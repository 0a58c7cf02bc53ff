//! The prediction: the mean by Runge–Kutta with first-order-hold inputs, the covariance
//! through the Jacobian, the process noise (`docs/model.md` §7.2–§7.4).
#![allow(non_snake_case)]

use super::acc_noise;
use super::covariance::Transition;
use super::{DU, DY, Ekf, Held, M1, MU, U, Vector8, WN, XI, Y, sq};
use crate::ident::lag::ForceShape;
use crate::sample::Sample;

impl Ekf {
    /// The first four state derivatives for inputs `f`, `a`.
    #[inline]
    fn motion(&self, m: &[f64; 4], f: f64, a: f64, k: (f64, f64, f64, f64)) -> [f64; 4] {
        let (wn, xi, m1, mu) = k;
        let spring = wn * wn * (m[U] - m[Y]) + 2.0 * xi * wn * (m[DU] - m[DY]);
        [m[DU], m[DY], f / m1 - mu * spring, a]
    }

    /// Propagates the mean and the covariance from the previous sample to `s`, with the
    /// parameters `k = (wn, xi, M1, mu)` of the current state; `shape`: the lagged force
    /// inside the interval (`LagMatch::force_shape`) and the slide disturbance at its ends.
    pub(super) fn predict(
        &mut self,
        prev: &Sample,
        s: &Sample,
        excited: bool,
        held: Held,
        k: (f64, f64, f64, f64),
        shape: Option<(ForceShape, f64, f64)>,
    ) {
        let (wn, xi, m1, mu) = k;
        let dt = s.t - prev.t;
        let model_acc = |x: &Vector8| wn * wn * (x[U] - x[Y]) + 2.0 * xi * wn * (x[DU] - x[DY]);
        let a0 = prev.ddy.unwrap_or_else(|| model_acc(&self.x));
        let a1 = s.ddy.unwrap_or(a0);
        let (f0, f1) = (prev.f, s.f);
        // RK4 with first-order-hold inputs; substeps keep wr h <= 0.2.
        let wr = wn * (1.0 + mu).sqrt();
        let n = ((wr * dt / 0.2).ceil() as usize).clamp(1, 64);
        let h = dt / n as f64;
        let mut m = [self.x[U], self.x[Y], self.x[DU], self.x[DY]];
        // The motor force inside the interval: linear, or the current loop's exponential;
        // with the accelerometer's lag matched, the lag's exact response to either
        // (`shape`, less the slide disturbance, linear between its two values).
        let lag = self
            .cfg
            .current_loop_time_constant_s
            .filter(|&tau| tau > 0.0);
        let (beta, f_cmd) = match lag {
            Some(tau) => {
                let beta = (-dt / tau).exp();
                (Some(tau), (f1 - f0 * beta) / (1.0 - beta))
            }
            None => (None, 0.0),
        };
        for i in 0..n {
            let at = |t: f64| {
                let w = t / dt;
                let f = match (shape, beta) {
                    (Some((lagged, d0, d1)), _) => lagged.at(t) - (d0 + (d1 - d0) * w),
                    (None, Some(tau)) => f_cmd + (f0 - f_cmd) * (-t / tau).exp(),
                    (None, None) => f0 + (f1 - f0) * w,
                };
                (f, a0 + (a1 - a0) * w)
            };
            let t0 = i as f64 * h;
            let add = |m: &[f64; 4], d: &[f64; 4], c: f64| -> [f64; 4] {
                [
                    m[0] + c * d[0],
                    m[1] + c * d[1],
                    m[2] + c * d[2],
                    m[3] + c * d[3],
                ]
            };
            let (fa, aa) = at(t0);
            let (fb, ab) = at(t0 + 0.5 * h);
            let (fc, ac) = at(t0 + h);
            let k1 = self.motion(&m, fa, aa, k);
            let k2 = self.motion(&add(&m, &k1, 0.5 * h), fb, ab, k);
            let k3 = self.motion(&add(&m, &k2, 0.5 * h), fb, ab, k);
            let k4 = self.motion(&add(&m, &k3, h), fc, ac, k);
            for j in 0..4 {
                m[j] += h / 6.0 * (k1[j] + 2.0 * (k2[j] + k3[j]) + k4[j]);
            }
        }
        // Jacobian of the continuous dynamics at the start of the step.
        let x = &self.x;
        let (d, v) = (x[U] - x[Y], x[DU] - x[DY]);
        let spring = wn * wn * d + 2.0 * xi * wn * v;
        let f_mid = 0.5 * (f0 + f1);
        if held == Held::None {
            self.force_moments.step(f_mid, dt);
        }
        // Its only row besides the velocities' (`covariance::Transition`), times the period.
        let mut f = [0.0; 8];
        f[U] = -mu * wn * wn * dt;
        f[Y] = mu * wn * wn * dt;
        f[DU] = -2.0 * mu * xi * wn * dt;
        f[DY] = 2.0 * mu * xi * wn * dt;
        f[WN] = -mu * (2.0 * wn * wn * d + 2.0 * xi * wn * v) * dt;
        f[XI] = -mu * 2.0 * xi * wn * v * dt;
        // The force's high band, where it is mostly noise the slide never moved with, in
        // the sensitivity only by its signal share (`eiv::ForceBand`).
        let high = self.force_band.step(f1, dt, wn);
        let share = self
            .force_band
            .signal_share(sq(self.cfg.noise.force_noise_n));
        f[M1] = -(f_mid - (1.0 - share) * high) / m1 * dt;
        f[MU] = -mu * spring * dt;
        let phi = Transition::new(dt, f);
        phi.propagate(&mut self.P);
        phi.propagate(&mut self.Pe);
        phi.propagate(&mut self.Pd);
        // `Pe`: the accelerometer's noise as it enters, correlated with its row
        // (`acc_noise.rs`).
        // Below a second mode the band-limited noise is not white: its correlation is not
        // followed, and `Pe` holds it as `P` does (a held random acceleration, the wider).
        let q_tcp = sq(self.cfg.noise.acc_noise_m_s2);
        let white = self.band.is_none();
        if white {
            let g = acc_noise::gains(dt, prev.ddy.is_some(), s.ddy.is_some());
            self.propagate_acc_noise(&phi, g, q_tcp);
        } else {
            self.acc_cross.fill(0.0);
        }
        // Process noise, each acceleration held over the sample (for `P`, which sets the
        // gains, the TCP's too).
        let noise = &self.cfg.noise;
        let q_slide = (sq(noise.force_noise_n) + sq(noise.unmodelled_force_n)) / sq(m1);
        let (d4, d3, d2) = (dt.powi(4) / 4.0, dt.powi(3) / 2.0, dt * dt);
        // `Pd`: one N² of unmodelled slide force, nothing else.
        let q_unit = 1.0 / sq(m1);
        for (p, v, q, qe, qd) in [
            (U, DU, q_slide, q_slide, q_unit),
            (Y, DY, q_tcp, if white { 0.0 } else { q_tcp }, 0.0),
        ] {
            for (C, q) in [(&mut self.P, q), (&mut self.Pe, qe), (&mut self.Pd, qd)] {
                C[(p, p)] += q * d4;
                C[(p, v)] += q * d3;
                C[(v, p)] += q * d3;
                C[(v, v)] += q * d2;
            }
        }
        if excited {
            let walk = self.cfg.random_walk_per_sqrt_s.to_array();
            for i in 0..4 {
                self.P[(4 + i, 4 + i)] += sq(walk[i]) * dt;
            }
            // A held parameter is not watched: what the axis may have done meanwhile
            // widens the estimate's error too.
            for i in held.states() {
                self.Pe[(i, i)] += sq(walk[i - 4]) * dt;
            }
        }
        // Both still exactly symmetric (`covariance.rs`): no `(P + Pᵀ)/2`.
        self.x[U] = m[0];
        self.x[Y] = m[1];
        self.x[DU] = m[2];
        self.x[DY] = m[3];
    }
}
