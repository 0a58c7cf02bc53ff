//! The paper's weaker alternatives to the equation (3) observer, kept as comparisons.
//!
//! Both use the TCP-only model of equation (1): state `w = [y, y']`, inputs the slide
//! position and velocity `[u, u']` (from the scale, the velocity by backward difference),
//! the TCP force `P` unknown and left out:
//! `w' = [[0, 1], [-wn², -2 xi wn]] w + [[0, 0], [wn², 2 xi wn]] [u, u']`,
//! `y'' = [-wn², -2 xi wn] w + [wn², 2 xi wn] [u, u']` (equation (2)).
//!
//! - [`Variant::AccelerometerCorrection`] (equations (1)/(2)): the accelerometer only
//!   corrects the state. Without `P` in the model it reacts late to forces on the TCP
//!   and cannot see a static deflection.
//! - [`Variant::Classical`] (equation (7)): the same model corrected by a TCP position
//!   measurement (a reference encoder), which machines do not have; its acceleration
//!   estimate misses the external force.
#![allow(non_snake_case)]

use crate::model::ModalParams;
use crate::observer::{ObserverError, TcpEstimate, solve_dare, zoh};
use crate::sample::Sample;
use nalgebra::{Matrix1, Matrix2, RowVector2, Vector2};

/// Which weaker observer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Variant {
    /// Equations (1)/(2): accelerometer as a correction only.
    AccelerometerCorrection,
    /// Equation (7): corrected by the TCP reference encoder.
    Classical,
}

/// The noise figures of the variants.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VariantNoise {
    /// Accelerometer noise [m/s²] (equations (1)/(2)).
    pub acc_noise_m_s2: f64,
    /// TCP encoder resolution [m] (equation (7)).
    pub encoder_resolution_m: f64,
    /// Standard deviation of the unknown TCP force, the process noise [N].
    pub tcp_force_n: f64,
}

impl Default for VariantNoise {
    fn default() -> Self {
        Self {
            acc_noise_m_s2: 0.1,
            encoder_resolution_m: 5e-9,
            tcp_force_n: 30.0,
        }
    }
}

/// A running observer of the TCP-only model.
#[derive(Debug, Clone)]
pub struct TcpOnlyObserver {
    variant: Variant,
    period: f64,
    G: Matrix2<f64>,
    H: Matrix2<f64>,
    /// Acceleration output `y'' = Ca w + Da r`.
    Ca: RowVector2<f64>,
    Da: RowVector2<f64>,
    /// Measured output row (accelerometer: `Ca`; encoder: `[1, 0]`).
    Cm: RowVector2<f64>,
    K: Vector2<f64>,
    Kf: Vector2<f64>,
    x: Vector2<f64>,
    previous_u: Option<f64>,
}

impl TcpOnlyObserver {
    /// Designs the variant for `params` at period `T` (Kalman gain for `noise`), started at
    /// rest at `u0`.
    pub fn new(
        variant: Variant,
        params: ModalParams,
        T: f64,
        noise: VariantNoise,
        u0: f64,
    ) -> Result<Self, ObserverError> {
        let (wn, xi) = (params.wn(), params.xi());
        let (w2, d) = (wn * wn, 2.0 * xi * wn);
        let A = Matrix2::new(0.0, 1.0, -w2, -d);
        let B = Matrix2::new(0.0, 0.0, w2, d);
        let (G, H) = zoh(&A, &B, T)?;
        // The unknown TCP force enters like the acceleration input of the second state.
        let (_, hp) = zoh(&A, &Vector2::new(0.0, 1.0 / params.m2()), T)?;
        let Q = hp * hp.transpose() * noise.tcp_force_n.powi(2);
        let Q = (Q + Q.transpose()) * 0.5;
        let (Ca, Da) = (RowVector2::new(-w2, -d), RowVector2::new(w2, d));
        let (Cm, r) = match variant {
            Variant::AccelerometerCorrection => (Ca, noise.acc_noise_m_s2.powi(2)),
            Variant::Classical => (
                RowVector2::new(1.0, 0.0),
                noise.encoder_resolution_m.powi(2) / 12.0,
            ),
        };
        let dare = solve_dare(&G, &Cm, &Q, &Matrix1::new(r))?;
        Ok(Self {
            variant,
            period: T,
            G,
            H,
            Ca,
            Da,
            Cm,
            K: dare.K,
            Kf: dare.Kf,
            x: Vector2::new(u0, 0.0),
            previous_u: None,
        })
    }

    /// One sample. Without the measurement the variant needs (the accelerometer, or the
    /// TCP encoder) the model runs uncorrected.
    pub fn step(&mut self, s: &Sample) -> TcpEstimate {
        let du = self.previous_u.map_or(0.0, |p| (s.u - p) / self.period);
        self.previous_u = Some(s.u);
        let r = Vector2::new(s.u, du);
        let measured = match self.variant {
            Variant::AccelerometerCorrection => s.ddy.map(|a| a - (self.Da * r)[0]),
            Variant::Classical => s.y,
        };
        let e = measured.map_or(0.0, |m| m - (self.Cm * self.x)[0]);
        let xf = self.x + self.Kf * e;
        self.x = self.G * self.x + self.H * r + self.K * e;
        TcpEstimate {
            t: s.t,
            y: xf[0],
            dy: xf[1],
            ddy: (self.Ca * xf + self.Da * r)[0],
            ddy_total: (self.Ca * xf + self.Da * r)[0],
            u: s.u,
            du,
            innovation: [e, 0.0],
            version: 0,
        }
    }
}
