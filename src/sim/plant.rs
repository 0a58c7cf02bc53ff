//! The two-mass plant of `docs/model.md` §1 with position-dependent stiffness,
//! friction (Coulomb, viscous, Stribeck), TCP forces, an optional third mass (a second
//! mode), the current loop and the accelerometer's bandwidth, integrated by fixed-step
//! fourth-order Runge-Kutta.

use super::excitation::tcp_force;
use super::scenario::{Change, DampingLaw, Friction, PlantConfig, StiffnessProfile, TcpForce};
use super::working::SecondMode;
use std::f64::consts::PI;

/// Index of the continuous states: slide position and TCP position, their velocities,
/// the motor force (current-loop lag), the accelerometer's filter state, and the third
/// mass's position and velocity (at rest at the TCP's position without a second mode).
pub(crate) const U: usize = 0;
pub(crate) const Y: usize = 1;
pub(crate) const DU: usize = 2;
pub(crate) const DY: usize = 3;
pub(crate) const F: usize = 4;
pub(crate) const ACC: usize = 5;
pub(crate) const Z: usize = 6;
pub(crate) const DZ: usize = 7;

/// The continuous state.
pub(crate) type State = [f64; 8];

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
    /// The current broadband values of the `Machining` forces (held over a sample).
    broadband: Vec<f64>,
    /// The third mass `(M3, K3, C3)`, if any.
    third: Option<(f64, f64, f64)>,
    /// The white slide force of this sample [N] (`PlantConfig::slide_force_noise_n`).
    slide_noise_n: f64,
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
            broadband: Vec::new(),
            third: p.second_mode.map(|m: SecondMode| {
                let m3 = m.mass_ratio * m2_0;
                let w3 = m.frequency_ratio * wn0;
                (m3, m3 * w3 * w3, 2.0 * m.xi * w3 * m3)
            }),
            slide_noise_n: 0.0,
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

    /// Sets the white slide force for the coming sample [N].
    pub(crate) fn set_slide_noise(&mut self, force_n: f64) {
        self.slide_noise_n = force_n;
    }

    /// Sets the broadband values of the `Machining` forces for the coming sample.
    pub(crate) fn set_broadband(&mut self, values: &[f64]) {
        self.broadband.clear();
        self.broadband.extend_from_slice(values);
    }

    /// The modal truth at slide position `u`: `(wn, xi, mu, second mode)` [rad/s, -, -,
    /// rad/s]. Without a third mass these are the two-mass values `sqrt(K/M2)`,
    /// `C / (2 sqrt(K M2))`, `M2/M1`.
    ///
    /// With one (`M1 -K,C- M2 -K3,C3- M3`), the first mode's equivalent two-mass axis keeps
    /// the slide mass, the total mass and the first resonance: `M1' = M1`,
    /// `mu' = (M2 + M3)/M1`, `wn' = w1 / sqrt(1 + mu')` and `xi' = z1 / sqrt(1 + mu')`,
    /// where `w1² < w2²` are the roots of the free-free chain's
    /// `M1 M2 M3 λ² - (K M3 (M1+M2) + K3 M1 (M2+M3)) λ + K K3 (M1+M2+M3) = 0`, and
    /// `z1 = φᵀCφ / (2 w1 φᵀMφ)` the first mode's modal damping ratio from its undamped
    /// shape `φ = (1, 1 - w1² M1/K, K3 φ2 / (K3 - w1² M3))` (light damping). For `M3 -> 0`
    /// this is the two-mass axis (its resonance is `wn sqrt(1 + mu)` with damping
    /// `xi sqrt(1 + mu)`). The second mode is `w2`.
    pub(crate) fn modal_truth(&self, u: f64, slow: Slowly) -> (f64, f64, f64, Option<f64>) {
        let spring = self.spring(u, slow);
        let m2 = slow.m2;
        let Some((m3, k3, c3)) = self.third else {
            return (
                (spring.k / m2).sqrt(),
                spring.c / (2.0 * (spring.k * m2).sqrt()),
                m2 / self.m1,
                None,
            );
        };
        let (m1, k, c) = (self.m1, spring.k, spring.c);
        let a = m1 * m2 * m3;
        let b = k * m3 * (m1 + m2) + k3 * m1 * (m2 + m3);
        let q = k * k3 * (m1 + m2 + m3);
        let root = (b * b - 4.0 * a * q).max(0.0).sqrt();
        let l1 = 2.0 * q / (b + root);
        let l2 = (b + root) / (2.0 * a);
        let phi = [1.0, 1.0 - l1 * m1 / k, 0.0];
        let phi = [phi[0], phi[1], k3 * phi[1] / (k3 - l1 * m3)];
        let w1 = l1.sqrt();
        let damping = c * (phi[0] - phi[1]).powi(2) + c3 * (phi[1] - phi[2]).powi(2);
        let mass = m1 * phi[0].powi(2) + m2 * phi[1].powi(2) + m3 * phi[2].powi(2);
        let z1 = damping / (2.0 * w1 * mass);
        let mu = (m2 + m3) / m1;
        let s = (1.0 + mu).sqrt();
        (w1 / s, z1 / s, mu, Some(l2.sqrt()))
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
            tcp_force(&self.tcp_forces, t, &self.broadband)
        }
    }

    /// Time derivative of the state (`docs/model.md` §1), with the force command held.
    /// Returns it with the true TCP acceleration.
    #[inline]
    pub(crate) fn derivative(&self, t: f64, x: &State, f_cmd: f64, slow: Slowly) -> State {
        let spring = self.spring(x[U], slow);
        let link = spring.k * (x[U] - x[Y]) + spring.c * (x[DU] - x[DY]);
        let friction = match &self.friction {
            Some(fr) => {
                let level = match &fr.stribeck {
                    Some(st) => {
                        let r = x[DU] / st.velocity_m_s;
                        fr.coulomb_n + (st.static_n - fr.coulomb_n) * (-r * r).exp()
                    }
                    None => fr.coulomb_n,
                };
                fr.viscous_n_s_per_m * x[DU] + level * (x[DU] / fr.smoothing_m_per_s).tanh()
            }
            None => 0.0,
        };
        let p = self.tcp_force(t);
        let (third, ddz) = match self.third {
            Some((m3, k3, c3)) => {
                let l = k3 * (x[Y] - x[Z]) + c3 * (x[DY] - x[DZ]);
                (l, l / m3)
            }
            None => (0.0, 0.0),
        };
        let ddu = (x[F] - link - friction + self.slide_noise_n) / self.m1;
        let ddy = (link + p - third) / slow.m2;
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
        [x[DU], x[DY], ddu, ddy, df, dacc, x[DZ], ddz]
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
            for j in 0..8 {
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
