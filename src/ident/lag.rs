//! The accelerometer's bandwidth, matched: a sensor with a first-order bandwidth reports
//! `a_m = L(y'')`, `L(s) = 1/(1 + τ s)`, `τ = 1/(2π f_bw)`. The axis is linear in its
//! states, so passing the scale and the motor force through the same `L` gives three
//! signals `L(u), L(F), a_m` that obey the two-mass equations exactly as `u, F, y''` do
//! (`docs/model.md`, "The accelerometer's bandwidth"). The identifiers then run their own
//! equations unchanged on the matched signals: no extra state, no phase error (a 300 Hz
//! sensor lags a 40 Hz resonance by 7.6°, which the damping reads as a 50-90 % error).
//!
//! Every signal is stepped with the exact response of `L` to an input linear between two
//! samples (first-order hold), over the true interval since the previous sample, so
//! dropped samples and irregular time stamps are integrated over, not assumed away.
//! Friction and other slide forces are filtered with the force: they stay unknown inputs,
//! now low-passed, and the identifiers treat them as before.
//!
//! [`CubicLag`] steps one smooth signal with the response to the cubic through its last
//! four readings instead: the linear hold multiplies a smooth signal by `sinc²(ωT/2)`
//! besides the lag, which the sensor's own samples do not carry (2 % at 80 Hz at 1 kHz).
//! The RLS's flexible mode takes the scale through it (`docs/model.md` §10.3).

use crate::sample::Sample;

/// One first-order low-pass `1/(1 + τ s)` on a signal linear between samples.
#[derive(Debug, Clone, Copy)]
pub(super) struct FirstOrder {
    x: f64,
    last_in: f64,
}

impl FirstOrder {
    pub(super) fn start(v: f64) -> Self {
        Self { x: v, last_in: v }
    }

    /// `x(t + dt)` for an input going linearly from the last one to `v`; `e = exp(-dt/τ)`,
    /// `g = τ (1 - e) / dt`.
    pub(super) fn step(&mut self, v: f64, e: f64, g: f64) -> f64 {
        let v0 = self.last_in;
        self.x = e * self.x + v - e * v0 - g * (v - v0);
        self.last_in = v;
        self.x
    }
}

/// The scale and the force passed through the accelerometer's lag.
#[derive(Debug, Clone, Copy)]
pub struct LagMatch {
    tau: f64,
    /// The filters and the time of the previous sample; `None` before the first one.
    state: Option<(FirstOrder, FirstOrder, f64)>,
    /// `(dt, e, g)` of the last step (a constant period computes them once).
    coeffs: (f64, f64, f64),
}

impl LagMatch {
    /// The matched filter of a first-order sensor with bandwidth `bandwidth_hz`.
    pub fn new(bandwidth_hz: f64) -> Self {
        Self {
            tau: 1.0 / (2.0 * std::f64::consts::PI * bandwidth_hz),
            state: None,
            coeffs: (f64::NAN, 0.0, 0.0),
        }
    }

    /// Starts again at the next sample (after a gap the identifier does not bridge).
    pub fn restart(&mut self) {
        self.state = None;
    }

    /// The sample with its scale and force passed through the lag (the accelerometer and
    /// the time stamp unchanged). The first sample, or one whose time does not increase,
    /// (re)starts the filters at its own values.
    pub fn apply(&mut self, s: &Sample) -> Sample {
        let Some((u, f, t)) = &mut self.state else {
            self.state = Some((FirstOrder::start(s.u), FirstOrder::start(s.f), s.t));
            return *s;
        };
        let dt = s.t - *t;
        if !(dt > 0.0 && dt.is_finite()) {
            self.state = Some((FirstOrder::start(s.u), FirstOrder::start(s.f), s.t));
            return *s;
        }
        if dt != self.coeffs.0 {
            let e = (-dt / self.tau).exp();
            self.coeffs = (dt, e, self.tau * (1.0 - e) / dt);
        }
        let (_, e, g) = self.coeffs;
        *t = s.t;
        let (u, f) = (u.step(s.u, e, g), f.step(s.f, e, g));
        if !(u.is_finite() && f.is_finite()) {
            // Overflowed on an extreme (finite) reading: start again at it.
            self.state = Some((FirstOrder::start(s.u), FirstOrder::start(s.f), s.t));
            return *s;
        }
        Sample { u, f, ..*s }
    }
}

/// One signal through the accelerometer's lag as the sensor applies it: to the continuous
/// signal, not to its linear interpolation (`docs/model.md` §10.3). The linear hold of
/// [`LagMatch`] multiplies a smooth signal by the hold's `sinc²(ωT/2)` besides the lag
/// (0.8 % at 50 Hz, 2 % at 80 Hz at 1 kHz), while the sensor's own samples carry none; the
/// cubic through the last four readings leaves 0.03 % and 0.004° at 50 Hz there. For a
/// smooth signal (the scale): a force held over each period is not one. On an irregular
/// grid (the last three intervals not equal within 1 %: a gap) the step is the linear one.
#[derive(Debug, Clone, Copy)]
pub struct CubicLag {
    tau: f64,
    /// The output, and the last three readings `(t, v)`, oldest first, `n` of them valid.
    x: f64,
    last: [(f64, f64); 3],
    n: usize,
}

impl CubicLag {
    /// The lag of a first-order sensor with bandwidth `bandwidth_hz`.
    pub fn new(bandwidth_hz: f64) -> Self {
        Self {
            tau: 1.0 / (2.0 * std::f64::consts::PI * bandwidth_hz),
            x: 0.0,
            last: [(0.0, 0.0); 3],
            n: 0,
        }
    }

    /// Starts again at the next reading.
    pub fn restart(&mut self) {
        self.n = 0;
    }

    /// The lagged signal at time `t` for the reading `v`. The first reading, one whose time
    /// does not increase, or an overflow (re)starts the lag at its own value.
    pub fn apply(&mut self, t: f64, v: f64) -> f64 {
        let start = |me: &mut Self| {
            me.x = v;
            me.last = [(0.0, 0.0), (0.0, 0.0), (t, v)];
            me.n = 1;
            v
        };
        if self.n == 0 {
            return start(self);
        }
        let [(ta, va), (tb, vb), (t0, v0)] = self.last;
        let h = t - t0;
        if !(h > 0.0 && h.is_finite()) {
            return start(self);
        }
        let e = (-h / self.tau).exp();
        // Near-regular spacing (jitter, or the rounding of epoch-stamped times: 1.7e9 s at
        // 1 kHz is 4e-4 of a step) takes the cubic on the actual nodes; a gap the linear hold.
        let (sa, sb) = (ta - t0, tb - t0);
        let regular =
            self.n >= 3 && ((-sb) / h - 1.0).abs() < 1e-2 && ((sb - sa) / h - 1.0).abs() < 1e-2;
        let x = if regular {
            // The cubic through the four readings in Newton's form on the nodes sa ≈ -2h,
            // sb ≈ -h, 0, h (times from t0). x_p = p - τ p' + τ² p'' - τ³ p''' solves
            // τ x' + x = p, and x(h) = x_p(h) + e (x(0) - x_p(0)).
            let d1 = [(vb - va) / (sb - sa), (v0 - vb) / (-sb), (v - v0) / h];
            let d2 = [(d1[1] - d1[0]) / (-sa), (d1[2] - d1[1]) / (h - sb)];
            let d3 = (d2[1] - d2[0]) / (h - sa);
            let (a0, a1, a2, a3, tau) = (va, d1[0], d2[0], d3, self.tau);
            let xp = |s: f64| {
                let (q1, q2, q3) = (s - sa, s - sb, s);
                let p = a0 + a1 * q1 + a2 * q1 * q2 + a3 * q1 * q2 * q3;
                let p1 = a1 + a2 * (q1 + q2) + a3 * (q1 * q2 + q1 * q3 + q2 * q3);
                let p2 = 2.0 * a2 + 2.0 * a3 * (q1 + q2 + q3);
                let p3 = 6.0 * a3;
                p - tau * p1 + tau * tau * p2 - tau * tau * tau * p3
            };
            xp(h) + e * (self.x - xp(0.0))
        } else {
            let g = self.tau * (1.0 - e) / h;
            e * self.x + v - e * v0 - g * (v - v0)
        };
        if !x.is_finite() {
            return start(self);
        }
        self.x = x;
        self.last = [self.last[1], self.last[2], (t, v)];
        self.n = (self.n + 1).min(3);
        x
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(t: f64, u: f64) -> Sample {
        Sample {
            t,
            u,
            f: 2.0 * u,
            ddy: None,
            y: None,
        }
    }

    #[test]
    fn a_ramp_lags_by_tau_and_a_sine_by_its_closed_form() {
        // Ramp: in steady state the output is v(t) - τ v'.
        let bw = 50.0;
        let tau = 1.0 / (2.0 * std::f64::consts::PI * bw);
        let mut lag = LagMatch::new(bw);
        let dt = 1e-3;
        let mut out = sample(0.0, 0.0);
        for k in 0..2000 {
            let t = k as f64 * dt;
            out = lag.apply(&sample(t, 3.0 * t));
        }
        let t = 1999.0 * dt;
        assert!(
            (out.u - 3.0 * (t - tau)).abs() < 1e-12,
            "{} vs {}",
            out.u,
            3.0 * (t - tau)
        );
        assert!((out.f - 2.0 * out.u).abs() < 1e-12);
        // Sine at 30 Hz, sampled at 1 kHz with irregular steps: the steady-state response
        // of 1/(1 + τ s) is |H| sin(w t - atan(w τ)); linear interpolation between samples
        // errs by O((w dt)²).
        let w = 2.0 * std::f64::consts::PI * 30.0;
        let mut lag = LagMatch::new(bw);
        let mut t = 0.0;
        let mut worst: f64 = 0.0;
        for k in 0..4000 {
            t += if k % 3 == 0 { 0.5e-3 } else { 1.0e-3 };
            let o = lag.apply(&sample(t, (w * t).sin()));
            if t > 0.5 {
                let exact = (w * t - (w * tau).atan()).sin() / (1.0 + (w * tau).powi(2)).sqrt();
                worst = worst.max((o.u - exact).abs());
            }
        }
        assert!(worst < 5e-3, "worst error {worst} (amplitude 0.73)");
    }

    #[test]
    fn the_cubic_lag_of_a_sampled_sine_is_the_sensor_s() {
        // 80 Hz at 1 kHz through a 300 Hz lag: the linear hold is 2 % low, the cubic
        // within 0.2 % of |L| sin(w t - atan(w τ)).
        let (bw, dt, w) = (300.0, 1e-3, 2.0 * std::f64::consts::PI * 80.0);
        let tau = 1.0 / (2.0 * std::f64::consts::PI * bw);
        let (mut cubic, mut linear) = (CubicLag::new(bw), LagMatch::new(bw));
        let (mut worst_c, mut worst_l) = (0.0_f64, 0.0_f64);
        for k in 0..2000 {
            let t = k as f64 * dt;
            let c = cubic.apply(t, (w * t).sin());
            let l = linear.apply(&sample(t, (w * t).sin())).u;
            if t > 0.5 {
                let exact = (w * t - (w * tau).atan()).sin() / (1.0 + (w * tau).powi(2)).sqrt();
                worst_c = worst_c.max((c - exact).abs());
                worst_l = worst_l.max((l - exact).abs());
            }
        }
        assert!(
            worst_c < 2e-3 && worst_l > 1e-2,
            "cubic {worst_c}, linear {worst_l}"
        );
    }

    #[test]
    fn the_cubic_lag_holds_on_epoch_stamped_and_jittered_times() {
        // Times of 1.7e9 s (a Unix epoch) at 1 kHz carry a rounding of 4e-4 of a step, and
        // a drive's clock a jitter of 0.3 %: the cubic on the actual nodes stays within
        // 0.2 % of the sensor's output.
        let (bw, dt, w) = (300.0, 1e-3, 2.0 * std::f64::consts::PI * 80.0);
        let tau = 1.0 / (2.0 * std::f64::consts::PI * bw);
        for (t0, jitter) in [(1.7e9, 0.0), (0.0, 3e-3)] {
            let mut cubic = CubicLag::new(bw);
            let mut worst = 0.0_f64;
            for k in 0..2000 {
                let s = k as f64 * dt + jitter * dt * ((k * 7919 % 13) as f64 / 6.0 - 1.0);
                let c = cubic.apply(t0 + s, (w * s).sin());
                if s > 0.5 {
                    let exact = (w * s - (w * tau).atan()).sin() / (1.0 + (w * tau).powi(2)).sqrt();
                    worst = worst.max((c - exact).abs());
                }
            }
            assert!(worst < 2e-3, "t0 {t0}, jitter {jitter}: {worst}");
        }
    }

    #[test]
    fn an_overflow_starts_the_lag_again_at_the_reading() {
        let mut lag = LagMatch::new(300.0);
        let dt = 1e-4;
        for k in 0..3000 {
            // The force reads twice the scale: ±1.7e308, whose difference overflows.
            let u = match k {
                100 => 0.85e308,
                101 => -0.85e308,
                _ => 1.0,
            };
            let out = lag.apply(&sample(k as f64 * dt, u));
            assert!(out.u.is_finite() && out.f.is_finite(), "{k}: {out:?}");
            if k == 101 {
                assert_eq!((out.u, out.f), (u, 2.0 * u), "not started again");
            }
        }
    }
}
