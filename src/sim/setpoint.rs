//! Position set-points: steps, trapezoidal and jerk-limited moves, dwells, sequences.
//!
//! Every move is evaluated in closed form at any time (position, velocity,
//! acceleration), so the set-point never depends on the sample period. A jerk-limited
//! move is the trapezoid through a moving average of length `Tw = a_max / j_max`,
//! computed exactly from the trapezoid's integral: the acceleration then ramps with
//! jerk `j_max` and the limits on velocity and acceleration still hold.

use super::scenario::{Segment, SetpointConfig};

/// Position, velocity and acceleration of the set-point at one instant.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Reference {
    /// Position [m].
    pub p: f64,
    /// Velocity [m/s].
    pub v: f64,
    /// Acceleration [m/s²].
    pub a: f64,
}

/// A rest-to-rest trapezoidal velocity profile over the distance `d >= 0`.
#[derive(Debug, Clone, Copy)]
struct Trapezoid {
    amax: f64,
    vpeak: f64,
    ta: f64,
    tc: f64,
    d: f64,
}

impl Trapezoid {
    fn new(d: f64, vmax: f64, amax: f64) -> Self {
        let (vpeak, ta, tc) = if d * amax < vmax * vmax {
            let vpeak = (d * amax).sqrt();
            (vpeak, vpeak / amax, 0.0)
        } else {
            (vmax, vmax / amax, (d - vmax * vmax / amax) / vmax)
        };
        Self {
            amax,
            vpeak,
            ta,
            tc,
            d,
        }
    }

    fn duration(&self) -> f64 {
        2.0 * self.ta + self.tc
    }

    /// `(x, v, a, X)` at time `tau`: displacement, velocity, acceleration and the
    /// integral of the displacement from 0 to `tau`.
    fn eval(&self, tau: f64) -> (f64, f64, f64, f64) {
        let (am, vp, ta, tc) = (self.amax, self.vpeak, self.ta, self.tc);
        if tau <= 0.0 {
            return (0.0, 0.0, 0.0, 0.0);
        }
        let x1 = 0.5 * am * ta * ta;
        let big_x1 = am * ta * ta * ta / 6.0;
        if tau < ta {
            return (
                0.5 * am * tau * tau,
                am * tau,
                am,
                am * tau * tau * tau / 6.0,
            );
        }
        let s = tau - ta;
        if s < tc {
            return (x1 + vp * s, vp, 0.0, big_x1 + x1 * s + 0.5 * vp * s * s);
        }
        let x2 = x1 + vp * tc;
        let big_x2 = big_x1 + x1 * tc + 0.5 * vp * tc * tc;
        let s = tau - ta - tc;
        if s < ta {
            return (
                x2 + vp * s - 0.5 * am * s * s,
                vp - am * s,
                -am,
                big_x2 + x2 * s + 0.5 * vp * s * s - am * s * s * s / 6.0,
            );
        }
        let big_x3 = big_x2 + x2 * ta + 0.5 * vp * ta * ta - am * ta * ta * ta / 6.0;
        (self.d, 0.0, 0.0, big_x3 + self.d * (s - ta))
    }
}

#[derive(Debug, Clone, Copy)]
enum Shape {
    Hold,
    Move {
        trap: Trapezoid,
        sign: f64,
        /// Moving-average window for the jerk limit (0: trapezoidal).
        window: f64,
    },
}

#[derive(Debug, Clone, Copy)]
struct Piece {
    t0: f64,
    duration: f64,
    p0: f64,
    shape: Shape,
}

impl Piece {
    fn eval(&self, t: f64) -> Reference {
        match self.shape {
            Shape::Hold => Reference {
                p: self.p0,
                v: 0.0,
                a: 0.0,
            },
            Shape::Move { trap, sign, window } => {
                let tau = t - self.t0;
                if window > 0.0 {
                    let (x, v, _, xi) = trap.eval(tau);
                    let (xb, vb, _, xib) = trap.eval(tau - window);
                    Reference {
                        p: self.p0 + sign * (xi - xib) / window,
                        v: sign * (x - xb) / window,
                        a: sign * (v - vb) / window,
                    }
                } else {
                    let (x, v, a, _) = trap.eval(tau);
                    Reference {
                        p: self.p0 + sign * x,
                        v: sign * v,
                        a: sign * a,
                    }
                }
            }
        }
    }
}

/// A set-point sequence built from a validated [`SetpointConfig`].
#[derive(Debug, Clone)]
pub struct Setpoint {
    pieces: Vec<Piece>,
    end: f64,
    cycle_s: f64,
    repeat: bool,
    cursor: usize,
}

impl Setpoint {
    /// Builds the sequence (the configuration must have been validated).
    pub fn new(cfg: &SetpointConfig) -> Self {
        let mut pieces = Vec::new();
        let mut t = 0.0;
        let mut p = cfg.start_m;
        for seg in &cfg.segments {
            match *seg {
                Segment::Dwell { duration_s } => {
                    pieces.push(Piece {
                        t0: t,
                        duration: duration_s,
                        p0: p,
                        shape: Shape::Hold,
                    });
                    t += duration_s;
                }
                Segment::Step { to_m } => p = to_m,
                Segment::Move {
                    to_m,
                    max_velocity_m_s,
                    max_acceleration_m_s2,
                    max_jerk_m_s3,
                } => {
                    let trap =
                        Trapezoid::new((to_m - p).abs(), max_velocity_m_s, max_acceleration_m_s2);
                    let window = max_jerk_m_s3.map_or(0.0, |j| max_acceleration_m_s2 / j);
                    let duration = trap.duration() + window;
                    pieces.push(Piece {
                        t0: t,
                        duration,
                        p0: p,
                        shape: Shape::Move {
                            trap,
                            sign: if to_m >= p { 1.0 } else { -1.0 },
                            window,
                        },
                    });
                    t += duration;
                    p = to_m;
                }
            }
        }
        Self {
            pieces,
            end: p,
            cycle_s: t,
            repeat: cfg.repeat && t > 0.0,
            cursor: 0,
        }
    }

    /// The duration of one pass through the sequence [s].
    pub fn cycle_s(&self) -> f64 {
        self.cycle_s
    }

    /// The set-point at time `t` (fastest when called with increasing times).
    pub fn at(&mut self, t: f64) -> Reference {
        let t = if self.repeat {
            t.rem_euclid(self.cycle_s)
        } else {
            t
        };
        if self.pieces.is_empty() {
            return Reference {
                p: self.end,
                ..Reference::default()
            };
        }
        if t < self.pieces[self.cursor].t0 {
            self.cursor = 0;
        }
        while self.cursor + 1 < self.pieces.len() && t >= self.pieces[self.cursor + 1].t0 {
            self.cursor += 1;
        }
        let piece = &self.pieces[self.cursor];
        if t >= piece.t0 + piece.duration && self.cursor + 1 == self.pieces.len() {
            return Reference {
                p: self.end,
                ..Reference::default()
            };
        }
        piece.eval(t.max(piece.t0))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mv(to: f64, jerk: Option<f64>) -> Segment {
        Segment::Move {
            to_m: to,
            max_velocity_m_s: 0.2,
            max_acceleration_m_s2: 2.0,
            max_jerk_m_s3: jerk,
        }
    }

    /// Numerical derivative check and limits over a whole move.
    fn check_move(jerk: Option<f64>) {
        let cfg = SetpointConfig {
            start_m: 0.1,
            segments: vec![
                mv(0.5, jerk),
                Segment::Dwell { duration_s: 0.1 },
                mv(0.1, jerk),
            ],
            repeat: false,
        };
        let mut sp = Setpoint::new(&cfg);
        let h = 1e-6;
        let mut t = 0.0;
        let mut max_jerk: f64 = 0.0;
        let mut prev_a = sp.at(0.0).a;
        while t < sp.cycle_s() + 0.1 {
            let r = sp.at(t);
            assert!(r.v.abs() <= 0.2 + 1e-12, "velocity limit at t={t}");
            assert!(r.a.abs() <= 2.0 + 1e-9, "acceleration limit at t={t}");
            let (r0, r1) = (sp.at(t - h), sp.at(t + h));
            assert!(
                ((r1.p - r0.p) / (2.0 * h) - r.v).abs() < 1e-6,
                "dp/dt at t={t}"
            );
            if jerk.is_some() {
                assert!(
                    ((r1.v - r0.v) / (2.0 * h) - r.a).abs() < 1e-4,
                    "dv/dt at t={t}"
                );
                max_jerk = max_jerk.max((r.a - prev_a).abs() / 1e-4);
            }
            prev_a = r.a;
            t += 1e-4;
        }
        assert_eq!(sp.at(1e3).p, 0.1);
        if let Some(j) = jerk {
            assert!(max_jerk <= j * 1.0001, "jerk {max_jerk} over the limit {j}");
        }
    }

    #[test]
    fn trapezoidal_move_is_consistent_and_within_limits() {
        check_move(None);
    }

    #[test]
    fn jerk_limited_move_is_consistent_and_within_limits() {
        check_move(Some(100.0));
    }

    #[test]
    fn triangular_move_reaches_target() {
        let cfg = SetpointConfig {
            start_m: 0.0,
            segments: vec![mv(0.001, Some(500.0))],
            repeat: false,
        };
        let mut sp = Setpoint::new(&cfg);
        let peak = (0..10_000)
            .map(|k| sp.at(k as f64 * 1e-5).v)
            .fold(0.0, f64::max);
        assert!(peak < (0.001f64 * 2.0).sqrt());
        assert!((sp.at(sp.cycle_s()).p - 0.001).abs() < 1e-15);
    }

    #[test]
    fn steps_dwells_and_repeats() {
        let cfg = SetpointConfig {
            start_m: 0.0,
            segments: vec![
                Segment::Dwell { duration_s: 0.2 },
                Segment::Step { to_m: 0.001 },
                Segment::Dwell { duration_s: 0.3 },
                Segment::Step { to_m: 0.0 },
            ],
            repeat: true,
        };
        let mut sp = Setpoint::new(&cfg);
        assert_eq!(sp.at(0.1).p, 0.0);
        assert_eq!(sp.at(0.25).p, 0.001);
        assert_eq!(sp.at(0.6).p, 0.0);
        assert_eq!(sp.at(0.75).p, 0.001);
        assert_eq!(sp.at(0.1).p, 0.0, "going back in time works too");
    }
}
