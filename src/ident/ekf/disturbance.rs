//! The slide disturbance beside the filter: the low-passed force balance and the friction
//! fitted to it (`docs/model.md` §11).
#![allow(non_snake_case)]

/// A critically damped second-order low-pass `ω²/(s + ω)²` with its states, stepped with
/// the input held (exact discretisation of the 2x2 system).
#[derive(Debug, Clone, Copy)]
pub(super) struct LowPass2 {
    /// `[x, x']` of the filtered signal.
    pub(super) x: [f64; 2],
    pub(super) omega: f64,
    /// Transition and input matrices for the current step.
    pub(super) g: [[f64; 2]; 2],
    pub(super) h: [f64; 2],
    pub(super) dt: f64,
}

impl LowPass2 {
    pub(super) fn new(omega: f64) -> Self {
        Self {
            x: [0.0; 2],
            omega,
            g: [[1.0, 0.0], [0.0, 1.0]],
            h: [0.0; 2],
            dt: 0.0,
        }
    }

    pub(super) fn start(&mut self, v: f64) {
        self.x = [v, 0.0];
    }

    pub(super) fn step(&mut self, v: f64, dt: f64) {
        if dt != self.dt {
            // exp([[0, 1], [-w², -2w]] dt) in closed form (double pole at -w).
            let w = self.omega;
            let e = (-w * dt).exp();
            self.g = [
                [e * (1.0 + w * dt), e * dt],
                [-w * w * dt * e, e * (1.0 - w * dt)],
            ];
            self.h = [1.0 - e * (1.0 + w * dt), w * w * dt * e];
            self.dt = dt;
        }
        let [x0, x1] = self.x;
        self.x = [
            self.g[0][0] * x0 + self.g[0][1] * x1 + self.h[0] * v,
            self.g[1][0] * x0 + self.g[1][1] * x1 + self.h[1] * v,
        ];
    }

    /// The second derivative of the filtered signal for the current input `v`.
    pub(super) fn second_derivative(&self, v: f64) -> f64 {
        let w = self.omega;
        w * w * (v - self.x[0]) - 2.0 * w * self.x[1]
    }
}

/// The slide disturbance from the low-passed force balance: every signal through the same
/// low-pass `L`, the balance `L(F) - M1 L(u)'' - M2 L(y'')` is `L(d)` with `d` the forces
/// the model leaves out (`docs/model.md` §11). A Coulomb step at a reversal is faster than
/// `L`: `d` is modelled as `d0 + Fc sgn(u') + Fv u'`, its three figures fitted by least
/// squares to the balance against the same low-passed regressors `[1, L(sgn u'), L(u')]`
/// (`L` commutes with the fit), and the disturbance taken off the force is the balance plus
/// the part of the friction's flip the low-pass has not caught up with, `(Fc + Fv |u'|)
/// (sgn u' - L(sgn u'))` — only while the slide travels and once it has travelled both
/// ways (before a reversal the split between `d0` and `Fc` is not known).
#[derive(Debug, Clone, Copy)]
pub(super) struct Disturbance {
    pub(super) f: LowPass2,
    pub(super) u: LowPass2,
    pub(super) a: LowPass2,
    pub(super) sgn: LowPass2,
    pub(super) fit: FrictionFit,
    pub(super) value: f64,
    /// The slide travelled faster than the reversal gate since it last rested long enough.
    pub(super) travelled: bool,
    /// The direction of the last travel, and whether the slide has travelled both ways
    /// since the filter started (the fit has seen a reversal).
    pub(super) direction: Option<f64>,
    pub(super) both_ways: bool,
    /// The slide has travelled faster than the gate since the filter started.
    pub(super) moved: bool,
    /// How long the slide has been slow since it last travelled [s] (`None`: travelling,
    /// or parked since long enough): the parameters are held around a reversal.
    pub(super) slowed_s: Option<f64>,
    /// The slide is slow after it has travelled: friction is known to act on it, and below
    /// the gate (stick, pre-sliding, break-away) no model here holds it, so the masses are
    /// held (`wn`, `xi` come from the TCP equation, which slide friction does not enter).
    pub(super) stuck: bool,
    /// Travelling, the speed changes faster than the low-passed balance follows: the masses
    /// are held too, but the slide moves freely (the accelerometer's check for a force on
    /// the TCP goes on, unlike when [`Self::stuck`]).
    pub(super) speed_changing: bool,
    /// The interval of the last step and the friction fit's forgetting factor for it.
    forgetting: (f64, f64),
}

/// How close the low-passed `sgn u'` must be to `sgn u'` (of 2) before the masses are
/// learnt again after a reversal: 5 % of the Coulomb step left to the low-pass.
const COULOMB_SETTLED: f64 = 0.1;

/// How far the slide's speed may be off its low-passed value, in reversal gates, while the
/// masses are learnt after travel: further, the balance lags the friction's change with
/// the speed (on `reversals`, 1 gate: too little left to learn `M1` from, 5.6 % off; 2:
/// `mu` 3.6 %, `M1` 2.1 %; 3: `mu` 3.7 %, `M1` 1.5 %; none: `mu` 6.4 %).
const SPEED_CHANGE_GATES: f64 = 3.0;

impl Disturbance {
    /// At rest, every low-pass at corner `omega` [rad/s].
    pub(super) fn new(omega: f64) -> Self {
        Self {
            f: LowPass2::new(omega),
            u: LowPass2::new(omega),
            a: LowPass2::new(omega),
            sgn: LowPass2::new(omega),
            fit: FrictionFit::new(),
            value: 0.0,
            travelled: false,
            direction: None,
            both_ways: false,
            moved: false,
            slowed_s: None,
            stuck: false,
            speed_changing: false,
            forgetting: (f64::NAN, 1.0),
        }
    }

    /// One sample `s`, `dt` after the last, with the filter's slide velocity `v` and masses
    /// `(M1, mu)`: the low-passes, the friction fit, the disturbance `value` to take off
    /// the force, and whether the parameters are held around a reversal (`slowed_s`) or
    /// the masses while the slide is slow (`stuck`).
    pub(super) fn step(
        &mut self,
        s: &crate::sample::Sample,
        dt: f64,
        v: f64,
        (m1, mu): (f64, f64),
        cfg: &super::EkfConfig,
    ) {
        let gate = cfg.reversal_gate_m_s;
        let sgn = (v / cfg.coulomb_smoothing_m_s).tanh();
        self.f.step(s.f, dt);
        self.u.step(s.u, dt);
        self.a.step(s.ddy.unwrap_or(0.0), dt);
        self.sgn.step(sgn, dt);
        let balance = self.f.x[0] - m1 * self.u.second_derivative(s.u) - m1 * mu * self.a.x[0];
        let phi = nalgebra::Vector3::new(1.0, self.sgn.x[0], self.u.x[1]);
        // The forgetting factor for this interval (a constant period computes it once).
        if dt != self.forgetting.0 {
            self.forgetting = (dt, (-dt / cfg.friction_memory_s).exp());
        }
        self.fit.update(&phi, balance, self.forgetting.1);
        // The low-passed balance, plus the part of the friction's flip the low-pass has
        // not caught up with yet: `(Fc + Fv |u'|) (sgn - L(sgn))`. While the slide travels,
        // `sgn` is settled and this is the low-pass's lag after a reversal; parked, `sgn`
        // follows the excitation's micro-motion and the Coulomb model says nothing (a small
        // axis motion sticks or rolls).
        let moving = self.u.x[1].abs() > gate;
        // The split between the offset and the Coulomb level is learnt at a reversal:
        // before the slide has travelled both ways, `Fc` is not known.
        let direction = self.u.x[1].signum();
        if moving {
            self.both_ways |= self.direction.is_some_and(|w| w != direction);
            self.direction = Some(direction);
        }
        // The friction that flips at a reversal is the fitted level at the speed travelled,
        // `Fc + Fv |u'|`, not `Fc` alone: a Stribeck curve (friction falling with speed) is
        // read by the linear model as a large `Fc` and a negative `Fv`, and `Fc` alone
        // over-compensated the low-pass's lag by up to `-Fv |u'|` (`docs/model.md` §11.2).
        self.value = balance
            + if moving && self.both_ways {
                let level = (self.fit.theta[1] + self.fit.theta[2] * v.abs()).max(0.0);
                level * (sgn - self.sgn.x[0])
            } else {
                0.0
            };
        // Slowing down after travel (a stop or a reversal): friction passes through stick
        // and break-away, which no smooth model follows; the parameters are held until the
        // slide travels again or `reversal_hold_s` has passed.
        if moving {
            self.slowed_s = None;
        } else if self.travelled {
            let held = self.slowed_s.get_or_insert(0.0);
            *held += dt;
            if *held > cfg.reversal_hold_s {
                self.travelled = false;
                self.slowed_s = None;
            }
        }
        self.travelled |= moving;
        self.moved |= moving;
        // The low-passed speed lags a stop by tens of milliseconds, the slide's own does
        // not: slow by either, the masses are held. After a reversal the low-passed
        // balance lags the Coulomb step for a few tenths of a second: the masses wait
        // until it has caught up.
        let settled = (sgn - self.sgn.x[0]).abs() < COULOMB_SETTLED;
        // Speeding up or slowing down, the friction changes with the speed (viscous,
        // Stribeck) and the low-passed balance lags the change; the fitted slope `Fv` may
        // be a Stribeck curve's, not the viscous one, so it cannot bridge the lag. The
        // masses wait while the speed is more than `SPEED_CHANGE_GATES` gates off its
        // low-passed value: the lagged friction would be read as inertia (`docs/model.md`
        // §11.2).
        let steady = (v - self.u.x[1]).abs() < SPEED_CHANGE_GATES * gate;
        let sliding = moving && v.abs() > gate && settled;
        self.stuck = self.moved && !sliding;
        self.speed_changing = self.moved && sliding && !steady;
    }

    /// The masses are held: the slide is slow after travel, or its speed changes faster
    /// than the balance follows.
    pub(super) fn holds_masses(&self) -> bool {
        self.stuck || self.speed_changing
    }
}

/// Least squares with forgetting for `d = d0 + Fc sgn(u') + Fv u'` (3 figures).
#[derive(Debug, Clone, Copy)]
pub(super) struct FrictionFit {
    pub(super) theta: nalgebra::Vector3<f64>,
    pub(super) P: nalgebra::Matrix3<f64>,
}

/// Initial (and largest) variances of the friction figures: (100 N)², (100 N)²,
/// (1000 N s/m)².
const FRICTION_P0: [f64; 3] = [1e4, 1e4, 1e6];

impl FrictionFit {
    pub(super) fn new() -> Self {
        Self {
            theta: nalgebra::Vector3::zeros(),
            P: nalgebra::Matrix3::from_diagonal(&FRICTION_P0.into()),
        }
    }

    pub(super) fn update(&mut self, phi: &nalgebra::Vector3<f64>, y: f64, lambda: f64) {
        let pphi = self.P * phi;
        let s = lambda + phi.dot(&pphi);
        let e = y - phi.dot(&self.theta);
        if !(s > 0.0 && s.is_finite() && e.is_finite()) {
            return;
        }
        let k = pphi / s;
        self.theta += k * e;
        let mut P = (self.P - k * pphi.transpose()) / lambda;
        P = (P + P.transpose()) * 0.5;
        // No wind-up along a direction the data do not excite (no reversal yet).
        for i in 0..3 {
            if P[(i, i)] > FRICTION_P0[i] {
                let r = (FRICTION_P0[i] / P[(i, i)]).sqrt();
                for j in 0..3 {
                    P[(i, j)] *= r;
                    P[(j, i)] *= r;
                }
            }
        }
        self.P = P;
    }
}
