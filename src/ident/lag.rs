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
//! The RLS's flexible mode and the EKF take the scale through it (`docs/model.md` §10.3).
//!
//! Given the drive's current-loop time constant ([`LagMatch::with_current_loop`]), the
//! force is stepped with the lag's exact response to the loop's output for a command held
//! over the period, and [`LagMatch::force_shape`] gives that response inside the interval
//! for an integration over it (the EKF's prediction).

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

/// Where the drive's current loop is not stated, both identifiers take the force as
/// linear between samples and learn beside it the lead force: the next reading held,
/// reached through a loop of this share of the period; half their difference goes into
/// the σ (`docs/model.md` §7.2, §8.1).
pub(crate) const LEAD_LOOP_PER_PERIOD: f64 = 0.05;
/// The lead force is learnt only where the resonance times the period exceeds this
/// (1 kHz: 0.16-0.53 over the simulated draws; 10 kHz: a tenth of that, where the two
/// shapes agree for resonances under some 130 Hz and the second estimate would only cost).
const LEAD_GATE: f64 = 0.08;

/// Whether a force of unstated shape inside the interval matters enough at the
/// resonance `resonance_rad_s` and the period `period_s` to learn the lead force beside
/// the linear one ([`LEAD_GATE`]).
pub(crate) fn lead_matters(resonance_rad_s: f64, period_s: f64) -> bool {
    resonance_rad_s * period_s > LEAD_GATE
}

/// The lagged force over the last interval, `t` from the previous sample:
/// `p + q t + a exp(-t ra) + b exp(-t rb)` (`docs/model.md` §10.3).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ForceShape {
    p: f64,
    q: f64,
    a: f64,
    ra: f64,
    b: f64,
    rb: f64,
}

impl ForceShape {
    /// A current loop's force over an interval `dt` with no lag after it: the loop's
    /// response `c + (f0 - c) exp(-t/τc)` to the command `c = (f1 - β f0)/(1 - β)` held
    /// over the interval, `β = exp(-dt/τc)`, from the force `f0` at its start to `f1` at
    /// its end.
    pub fn current_loop(f0: f64, f1: f64, dt: f64, tau_c: f64) -> Self {
        let beta = (-dt / tau_c).exp();
        let c = (f1 - beta * f0) / (1.0 - beta);
        Self {
            p: c,
            q: 0.0,
            a: f0 - c,
            ra: 1.0 / tau_c,
            b: 0.0,
            rb: 0.0,
        }
    }

    /// `[p, q, a, ra, b, rb]`.
    pub fn terms(&self) -> [f64; 6] {
        [self.p, self.q, self.a, self.ra, self.b, self.rb]
    }

    /// The lagged force `t` after the previous sample.
    pub fn at(&self, t: f64) -> f64 {
        self.p + self.q * t + self.a * (-t * self.ra).exp() + self.b * (-t * self.rb).exp()
    }
}

/// The scale and the force passed through the accelerometer's lag.
#[derive(Debug, Clone, Copy)]
pub struct LagMatch {
    tau: f64,
    /// The drive's current-loop time constant, when the force is its response to a
    /// command held over each period; `None`: the force is linear between samples.
    current_loop: Option<f64>,
    /// The filters and the time of the previous sample; `None` before the first one.
    state: Option<(FirstOrder, FirstOrder, f64)>,
    /// `(dt, e, g)` of the last step (a constant period computes them once).
    coeffs: (f64, f64, f64),
    /// The lagged force between the last two samples; `None` after a (re)start.
    shape: Option<ForceShape>,
}

impl LagMatch {
    /// The matched filter of a first-order sensor with bandwidth `bandwidth_hz`.
    pub fn new(bandwidth_hz: f64) -> Self {
        Self {
            tau: 1.0 / (2.0 * std::f64::consts::PI * bandwidth_hz),
            current_loop: None,
            state: None,
            coeffs: (f64::NAN, 0.0, 0.0),
            shape: None,
        }
    }

    /// The force as a current loop with time constant `tau_s` gives it (`None` or not
    /// positive: linear between samples).
    pub fn with_current_loop(mut self, tau_s: Option<f64>) -> Self {
        self.current_loop = tau_s.filter(|&t| t > 0.0 && t.is_finite());
        self
    }

    /// Starts again at the next sample (after a gap the identifier does not bridge).
    pub fn restart(&mut self) {
        self.state = None;
        self.shape = None;
    }

    /// The lagged force between the previous sample and the last one, for an integration
    /// over that interval; `None` right after a (re)start.
    pub fn force_shape(&self) -> Option<ForceShape> {
        self.shape
    }

    /// The sample with its scale and force passed through the lag (the accelerometer and
    /// the time stamp unchanged). The first sample, or one whose time does not increase,
    /// (re)starts the filters at its own values.
    pub fn apply(&mut self, s: &Sample) -> Sample {
        self.shape = None;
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
        let (x0, v0) = (f.x, f.last_in);
        let u = u.step(s.u, e, g);
        let shape = match self.current_loop {
            Some(tc) => {
                // The command held over the interval, `c = (F1 - β F0)/(1 - β)`, and the
                // loop's `F(t) = c + (F0 - c) exp(-t/τc)`; `τ x' + x = F` then has the
                // particular solution `c + A exp(-t/τc)`, `A = (F0 - c) τc/(τc - τ)`
                // (`τc` kept 0.1 % away from `τ`: the cancellation costs three digits).
                let tc = if (tc / self.tau - 1.0).abs() < 1e-3 {
                    self.tau * if tc >= self.tau { 1.001 } else { 0.999 }
                } else {
                    tc
                };
                let beta = (-dt / tc).exp();
                let c = (s.f - beta * v0) / (1.0 - beta);
                let a = (v0 - c) * tc / (tc - self.tau);
                ForceShape {
                    p: c,
                    q: 0.0,
                    a,
                    ra: 1.0 / tc,
                    b: x0 - c - a,
                    rb: 1.0 / self.tau,
                }
            }
            None => {
                // A ramp `v0 + r t`: `x(t) = v0 + r t - τ r + (x0 - v0 + τ r) exp(-t/τ)`.
                let r = (s.f - v0) / dt;
                ForceShape {
                    p: v0 - self.tau * r,
                    q: r,
                    a: 0.0,
                    ra: 0.0,
                    b: x0 - v0 + self.tau * r,
                    rb: 1.0 / self.tau,
                }
            }
        };
        let fv = match self.current_loop {
            Some(_) => {
                f.x = shape.at(dt);
                f.last_in = s.f;
                f.x
            }
            None => f.step(s.f, e, g),
        };
        if !(u.is_finite() && fv.is_finite()) {
            // Overflowed on an extreme (finite) reading: start again at it.
            self.state = Some((FirstOrder::start(s.u), FirstOrder::start(s.f), s.t));
            return *s;
        }
        self.shape = Some(shape);
        Sample { u, f: fv, ..*s }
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
    fn the_lag_of_a_current_loop_force_is_its_closed_form() {
        // A command held over each 1 ms period through a current loop (τc = 0.2 ms) and a
        // 300 Hz lag (τ = 0.53 ms): each change of command `Δc` at `t_k` adds
        // `Δc (1 - (τc exp(-s/τc) - τ exp(-s/τ))/(τc - τ))`, `s = t - t_k`. The matched force
        // at the samples and its shape inside the interval follow it to 1e-9 N (3e-14 and
        // 3e-12 measured); the linear hold of the samples errs by 21 N of the ±50 N.
        let (bw, tc, dt) = (300.0, 2e-4, 1e-3);
        let tau = 1.0 / (2.0 * std::f64::consts::PI * bw);
        let command = |k: usize| if (k * 7919) % 5 < 2 { 50.0 } else { -50.0 };
        let step = |s: f64| {
            if s <= 0.0 {
                0.0
            } else {
                1.0 - (tc * (-s / tc).exp() - tau * (-s / tau).exp()) / (tc - tau)
            }
        };
        // Loop force and its lag at `t` for the commands from sample 0 on, starting at rest
        // at the first command's value.
        let exact = |t: f64, lagged: bool| {
            let mut v = command(0);
            for k in 1..=(t / dt).ceil() as usize {
                let s = t - k as f64 * dt;
                let r = if lagged {
                    step(s)
                } else if s > 0.0 {
                    1.0 - (-s / tc).exp()
                } else {
                    0.0
                };
                v += (command(k) - command(k - 1)) * r;
            }
            v
        };
        let mut lag = LagMatch::new(bw).with_current_loop(Some(tc));
        let mut linear = LagMatch::new(bw);
        let (mut worst, mut worst_inside, mut worst_linear) = (0.0_f64, 0.0_f64, 0.0_f64);
        for k in 0..200 {
            let t = k as f64 * dt;
            let f = exact(t, false);
            let s = Sample {
                t,
                u: 0.0,
                f,
                ddy: None,
                y: None,
            };
            let out = lag.apply(&s).f;
            let lin = linear.apply(&s).f;
            if k > 0 {
                worst = worst.max((out - exact(t, true)).abs());
                worst_linear = worst_linear.max((lin - exact(t, true)).abs());
                let shape = lag.force_shape().expect("a shape after the first sample");
                for w in [0.1, 0.37, 0.5, 0.9] {
                    let inside = shape.at(w * dt) - exact(t - dt + w * dt, true);
                    worst_inside = worst_inside.max(inside.abs());
                }
                assert!((shape.at(dt) - out).abs() < 1e-9);
            }
        }
        assert!(
            worst < 1e-9 && worst_inside < 1e-9 && worst_linear > 10.0,
            "samples {worst}, inside {worst_inside}, linear hold {worst_linear} (N)"
        );
        // A restart leaves no shape until the next interval.
        lag.restart();
        assert!(lag.force_shape().is_none());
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
