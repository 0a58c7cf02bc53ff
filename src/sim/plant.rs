//! The two-mass plant of `MODEL.md` section 1 with position-dependent stiffness,
//! friction, TCP forces, the current loop and the accelerometer's bandwidth, integrated
//! by fixed-step fourth-order Runge-Kutta.

use super::excitation::tcp_force;
use super::scenario::{Change, DampingLaw, Friction, PlantConfig, StiffnessProfile, TcpForce};
use std::f64::consts::PI;

/// Index of the continuous states: slide position and TCP position, their velocities,
/// the motor force (current-loop lag) and the accelerometer's filter state.
pub(crate) const U: usize = 0;
pub(crate) const Y: usize = 1;
pub(crate) const DU: usize = 2;
pub(crate) const DY: usize = 3;
pub(crate) const F: usize = 4;
pub(crate) const ACC: usize = 5;

/// The continuous state.
pub(crate) type State = [f64; 6];

/// Stiffness against position, as a factor on the stiffness `K0` at the start of travel.
#[derive(Debug, Clone)]
enum Law {
    Constant,
    LinearFn { ratio_end: f64 },
    Cantilever { a: f64 },
    Table { pos: Vec<f64>, fn_ratio: Vec<f64> },
}

/// What stays fixed over one sample: the mass `M2` and the ageing factor on `K`.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Slowly {
    pub m2: f64,
    pub ageing: f64,
}

/// The mechanics, ready to integrate.
#[derive(Debug, Clone)]
pub(crate) struct Plant {
    m1: f64,
    m2_0: f64,
    k0: f64,
    c0: f64,
    travel0: f64,
    inv_travel: f64,
    law: Law,
    damping: DampingLaw,
    friction: Option<Friction>,
    changes: Vec<Change>,
    tcp_forces: Vec<TcpForce>,
    /// Current-loop time constant (0: ideal).
    tau_i: f64,
    /// Accelerometer filter time constant (0: ideal).
    tau_a: f64,
}

/// The spring and damper at one position.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Spring {
    pub k: f64,
    pub c: f64,
}

impl Plant {
    pub(crate) fn new(
        p: &PlantConfig,
        tcp_forces: &[TcpForce],
        tau_i: f64,
        acc_bandwidth_hz: Option<f64>,
    ) -> Self {
        let m2_0 = p.mu * p.m1_kg;
        let wn0 = 2.0 * PI * p.fn_hz;
        let law = match &p.profile {
            StiffnessProfile::Constant => Law::Constant,
            StiffnessProfile::LinearFn { fn_end_hz } => Law::LinearFn {
                ratio_end: fn_end_hz / p.fn_hz,
            },
            StiffnessProfile::Cantilever { a } => Law::Cantilever { a: *a },
            StiffnessProfile::Table { points } => Law::Table {
                pos: points.iter().map(|q| q[0]).collect(),
                fn_ratio: points.iter().map(|q| q[1] / p.fn_hz).collect(),
            },
        };
        Self {
            m1: p.m1_kg,
            m2_0,
            k0: m2_0 * wn0 * wn0,
            c0: 2.0 * p.xi * wn0 * m2_0,
            travel0: p.travel_m[0],
            inv_travel: 1.0 / (p.travel_m[1] - p.travel_m[0]),
            law,
            damping: p.damping,
            friction: p.friction,
            changes: p.changes.clone(),
            tcp_forces: tcp_forces.to_vec(),
            tau_i,
            tau_a: acc_bandwidth_hz.map_or(0.0, |bw| 1.0 / (2.0 * PI * bw)),
        }
    }

    pub(crate) fn m1(&self) -> f64 {
        self.m1
    }

    pub(crate) fn has_current_lag(&self) -> bool {
        self.tau_i > 0.0
    }

    pub(crate) fn has_acc_filter(&self) -> bool {
        self.tau_a > 0.0
    }

    /// `K(u)/K0` for the unloaded, un-aged axis.
    fn stiffness_factor(&self, u: f64) -> f64 {
        let s = ((u - self.travel0) * self.inv_travel).clamp(0.0, 1.0);
        match &self.law {
            Law::Constant => 1.0,
            Law::LinearFn { ratio_end } => {
                let r = 1.0 + (ratio_end - 1.0) * s;
                r * r
            }
            Law::Cantilever { a } => {
                let l = 1.0 + a * s;
                1.0 / (l * l * l)
            }
            Law::Table { pos, fn_ratio } => {
                let r = interpolate(pos, fn_ratio, u);
                r * r
            }
        }
    }

    /// Spring and damper at slide position `u`.
    pub(crate) fn spring(&self, u: f64, slow: Slowly) -> Spring {
        let factor = self.stiffness_factor(u);
        let c = match self.damping {
            DampingLaw::ConstantRatio => self.c0 * factor.sqrt(),
            DampingLaw::ConstantCoefficient => self.c0,
        };
        Spring {
            k: self.k0 * factor * slow.ageing,
            c,
        }
    }

    /// `M2` and the ageing factor at time `t` (the changes of the scenario).
    pub(crate) fn slowly(&self, t: f64) -> Slowly {
        let mut s = Slowly {
            m2: self.m2_0,
            ageing: 1.0,
        };
        for c in &self.changes {
            match *c {
                Change::LoadStep { t_s, m2_factor } if t >= t_s => s.m2 *= m2_factor,
                Change::Ageing {
                    start_s,
                    stiffness_rate_per_s,
                } if t > start_s => {
                    s.ageing *= (1.0 + stiffness_rate_per_s * (t - start_s)).max(0.1);
                }
                _ => {}
            }
        }
        s
    }

    /// The external force on the TCP at time `t` [N].
    #[inline]
    pub(crate) fn tcp_force(&self, t: f64) -> f64 {
        if self.tcp_forces.is_empty() {
            0.0
        } else {
            tcp_force(&self.tcp_forces, t)
        }
    }

    /// Time derivative of the state (`MODEL.md` section 1), with the force command held.
    /// Returns it with the true TCP acceleration.
    #[inline]
    pub(crate) fn derivative(&self, t: f64, x: &State, f_cmd: f64, slow: Slowly) -> State {
        let spring = self.spring(x[U], slow);
        let link = spring.k * (x[U] - x[Y]) + spring.c * (x[DU] - x[DY]);
        let friction = match &self.friction {
            Some(fr) => {
                fr.viscous_n_s_per_m * x[DU] + fr.coulomb_n * (x[DU] / fr.smoothing_m_per_s).tanh()
            }
            None => 0.0,
        };
        let p = self.tcp_force(t);
        let ddu = (x[F] - link - friction) / self.m1;
        let ddy = (link + p) / slow.m2;
        let df = if self.tau_i > 0.0 {
            (f_cmd - x[F]) / self.tau_i
        } else {
            0.0
        };
        let dacc = if self.tau_a > 0.0 {
            (ddy - x[ACC]) / self.tau_a
        } else {
            0.0
        };
        [x[DU], x[DY], ddu, ddy, df, dacc]
    }

    /// Advances the state by `n` RK4 steps of length `h`, the force command held.
    pub(crate) fn integrate(
        &self,
        t0: f64,
        x: &mut State,
        f_cmd: f64,
        slow: Slowly,
        h: f64,
        n: u32,
    ) {
        for i in 0..n {
            let t = t0 + i as f64 * h;
            let k1 = self.derivative(t, x, f_cmd, slow);
            let k2 = self.derivative(t + 0.5 * h, &axpy(x, 0.5 * h, &k1), f_cmd, slow);
            let k3 = self.derivative(t + 0.5 * h, &axpy(x, 0.5 * h, &k2), f_cmd, slow);
            let k4 = self.derivative(t + h, &axpy(x, h, &k3), f_cmd, slow);
            for j in 0..6 {
                x[j] += h / 6.0 * (k1[j] + 2.0 * (k2[j] + k3[j]) + k4[j]);
            }
        }
    }
}

#[inline]
fn axpy(x: &State, a: f64, k: &State) -> State {
    std::array::from_fn(|j| x[j] + a * k[j])
}

/// Piecewise-linear interpolation in a strictly increasing table, held beyond the ends.
fn interpolate(xs: &[f64], ys: &[f64], x: f64) -> f64 {
    let i = xs.partition_point(|&p| p <= x);
    if i == 0 {
        ys[0]
    } else if i == xs.len() {
        ys[xs.len() - 1]
    } else {
        let w = (x - xs[i - 1]) / (xs[i] - xs[i - 1]);
        ys[i - 1] + w * (ys[i] - ys[i - 1])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn interpolation_holds_ends_and_is_linear_inside() {
        let xs = [0.0, 1.0, 3.0];
        let ys = [10.0, 20.0, 0.0];
        assert_eq!(interpolate(&xs, &ys, -1.0), 10.0);
        assert_eq!(interpolate(&xs, &ys, 0.5), 15.0);
        assert_eq!(interpolate(&xs, &ys, 2.0), 10.0);
        assert_eq!(interpolate(&xs, &ys, 5.0), 0.0);
    }
}
