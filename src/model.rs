//! The two-mass model of a feed axis (`docs/model.md` §§1–2).
//!
//! The slide (mass `M1`, measured by the linear scale, position `u`) is driven by the
//! motor force `F`; the headstock / tool centre point (mass `M2`, position `y`) hangs on
//! a spring `K` and a damper `C`. flexid identifies the *modal* parameters
//! [`ModalParams`] `wn, xi, M1, mu`; [`PhysicalParams`] is the same axis in `M1, M2, K, C`.
#![allow(non_snake_case)]

use nalgebra::{Complex, Matrix2x4, Matrix4, Matrix4x2};
use std::fmt;

/// A parameter value that is not physical, with the name of the offending field.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field} = {value}: {reason}")]
pub struct ParamError {
    /// The name of the field, as the user wrote it (`xi`, `m1_kg`, ...).
    pub field: String,
    /// The value that was refused.
    pub value: f64,
    /// Why it was refused.
    pub reason: &'static str,
}

impl ParamError {
    /// A new error for `field`.
    pub fn new(field: impl Into<String>, value: f64, reason: &'static str) -> Self {
        Self {
            field: field.into(),
            value,
            reason,
        }
    }
}

/// Checks that `value` is finite and strictly positive.
pub fn check_positive(field: &str, value: f64) -> Result<f64, ParamError> {
    if !value.is_finite() {
        Err(ParamError::new(field, value, "must be finite"))
    } else if value <= 0.0 {
        Err(ParamError::new(field, value, "must be > 0"))
    } else {
        Ok(value)
    }
}

/// Checks that `value` is finite and not negative.
pub fn check_non_negative(field: &str, value: f64) -> Result<f64, ParamError> {
    if !value.is_finite() {
        Err(ParamError::new(field, value, "must be finite"))
    } else if value < 0.0 {
        Err(ParamError::new(field, value, "must be >= 0"))
    } else {
        Ok(value)
    }
}

/// Checks a damping ratio: finite, `0 <= xi < 1`.
///
/// `xi = 0` (no damping) is accepted as the idealisation it is; the identifiers keep
/// their own estimates strictly positive.
pub fn check_damping_ratio(field: &str, value: f64) -> Result<f64, ParamError> {
    let value = check_non_negative(field, value)?;
    if value >= 1.0 {
        Err(ParamError::new(
            field,
            value,
            "must be < 1 (an underdamped mode)",
        ))
    } else {
        Ok(value)
    }
}

/// The modal parameters of the two-mass axis (`docs/model.md` §1).
///
/// The fields are private: a value of this type is always physical (finite, `wn, M1,
/// mu > 0`, `0 <= xi < 1`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ModalParams {
    wn: f64,
    xi: f64,
    m1: f64,
    mu: f64,
}

/// One value for each of the four modal parameters, in the order `wn, xi, M1, mu`: a
/// relative tolerance, a standard deviation, a random walk. What travelled as `[f64; 4]`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PerParam<T> {
    /// For the natural frequency `wn`.
    pub wn: T,
    /// For the damping ratio `xi`.
    pub xi: T,
    /// For the slide mass `M1`.
    pub m1: T,
    /// For the mass ratio `mu`.
    pub mu: T,
}

impl<T: Copy> PerParam<T> {
    /// The same value for all four.
    pub const fn splat(v: T) -> Self {
        Self {
            wn: v,
            xi: v,
            m1: v,
            mu: v,
        }
    }

    /// The four values in the order `wn, xi, M1, mu` (for loops over the parameters).
    pub const fn to_array(self) -> [T; 4] {
        [self.wn, self.xi, self.m1, self.mu]
    }

    /// Each value through `f`.
    pub fn map<U>(self, mut f: impl FnMut(T) -> U) -> PerParam<U> {
        PerParam {
            wn: f(self.wn),
            xi: f(self.xi),
            m1: f(self.m1),
            mu: f(self.mu),
        }
    }

    /// The parameters' wire names with their values: `wn_rad_s, xi, m1_kg, mu`.
    pub fn named(self) -> [(&'static str, T); 4] {
        [
            ("wn_rad_s", self.wn),
            ("xi", self.xi),
            ("m1_kg", self.m1),
            ("mu", self.mu),
        ]
    }
}

impl<T: Copy> From<[T; 4]> for PerParam<T> {
    fn from([wn, xi, m1, mu]: [T; 4]) -> Self {
        Self { wn, xi, m1, mu }
    }
}

impl PerParam<f64> {
    /// Checks that every value is finite and `>= 0`, naming `what.wn_rad_s` etc. otherwise.
    pub fn check_non_negative(&self, what: &str) -> Result<(), ParamError> {
        for (name, v) in self.named() {
            check_non_negative(&format!("{what}.{name}"), v)?;
        }
        Ok(())
    }

    /// Checks that every value is finite and `> 0`.
    pub fn check_positive(&self, what: &str) -> Result<(), ParamError> {
        for (name, v) in self.named() {
            check_positive(&format!("{what}.{name}"), v)?;
        }
        Ok(())
    }
}

/// The same axis in physical terms: masses, stiffness and damping coefficient.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PhysicalParams {
    /// Slide mass `M1` [kg].
    pub m1: f64,
    /// Headstock / TCP mass `M2` [kg].
    pub m2: f64,
    /// Stiffness `K` between them [N/m].
    pub k: f64,
    /// Damping coefficient `C` between them [N s/m].
    pub c: f64,
}

/// The continuous matrices of the paper's equation (3) (`docs/model.md` §2).
///
/// State `x = [u, y, u', y']`, input `v = [F, y''_meas]`, output `z = [u, y'']`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContinuousModel {
    /// State matrix (4x4).
    pub A: Matrix4<f64>,
    /// Input matrix (4x2).
    pub B: Matrix4x2<f64>,
    /// Output matrix (2x4).
    pub C: Matrix2x4<f64>,
}

impl ModalParams {
    /// Validated modal parameters: `wn` [rad/s], `xi` [-], `M1` [kg], `mu = M2/M1` [-].
    pub fn new(wn_rad_s: f64, xi: f64, m1_kg: f64, mu: f64) -> Result<Self, ParamError> {
        Ok(Self {
            wn: check_positive("wn_rad_s", wn_rad_s)?,
            xi: check_damping_ratio("xi", xi)?,
            m1: check_positive("m1_kg", m1_kg)?,
            mu: check_positive("mu", mu)?,
        })
    }

    /// As [`ModalParams::new`], with the natural frequency in hertz.
    pub fn from_fn_hz(fn_hz: f64, xi: f64, m1_kg: f64, mu: f64) -> Result<Self, ParamError> {
        check_positive("fn_hz", fn_hz)?;
        Self::new(2.0 * std::f64::consts::PI * fn_hz, xi, m1_kg, mu)
    }

    /// From physical parameters: `wn = sqrt(K/M2)`, `xi = C / (2 sqrt(K M2))`, `mu = M2/M1`.
    pub fn from_physical(p: &PhysicalParams) -> Result<Self, ParamError> {
        let m1 = check_positive("m1_kg", p.m1)?;
        let m2 = check_positive("m2_kg", p.m2)?;
        let k = check_positive("k_n_per_m", p.k)?;
        let c = check_non_negative("c_n_s_per_m", p.c)?;
        Self::new((k / m2).sqrt(), c / (2.0 * (k * m2).sqrt()), m1, m2 / m1)
    }

    /// Natural frequency `wn` of `Y(s)/U(s)` [rad/s] (the slide-side anti-resonance).
    pub fn wn(&self) -> f64 {
        self.wn
    }
    /// Natural frequency in hertz.
    pub fn fn_hz(&self) -> f64 {
        self.wn / (2.0 * std::f64::consts::PI)
    }
    /// Damping ratio `xi` of `Y(s)/U(s)`.
    pub fn xi(&self) -> f64 {
        self.xi
    }
    /// Slide mass `M1` [kg].
    pub fn m1(&self) -> f64 {
        self.m1
    }
    /// Mass ratio `mu = M2/M1`.
    pub fn mu(&self) -> f64 {
        self.mu
    }
    /// The four parameters as a [`PerParam`].
    pub fn per_param(&self) -> PerParam<f64> {
        PerParam {
            wn: self.wn,
            xi: self.xi,
            m1: self.m1,
            mu: self.mu,
        }
    }
    /// Headstock mass `M2 = mu M1` [kg].
    pub fn m2(&self) -> f64 {
        self.mu * self.m1
    }
    /// Total moving mass `Mt = M1 (1 + mu)` [kg].
    pub fn total_mass(&self) -> f64 {
        self.m1 * (1.0 + self.mu)
    }

    /// Physical parameters: `K = M2 wn²`, `C = 2 xi wn M2`.
    pub fn physical(&self) -> PhysicalParams {
        let m2 = self.m2();
        PhysicalParams {
            m1: self.m1,
            m2,
            k: m2 * self.wn * self.wn,
            c: 2.0 * self.xi * self.wn * m2,
        }
    }

    /// Anti-resonance of the slide side `U/F`: `wn` [rad/s].
    pub fn antiresonance_rad_s(&self) -> f64 {
        self.wn
    }
    /// Resonance of the slide side: `wr = wn sqrt(1 + mu)` [rad/s].
    pub fn resonance_rad_s(&self) -> f64 {
        self.wn * (1.0 + self.mu).sqrt()
    }
    /// Damping ratio of the resonance: `xi sqrt(1 + mu)`.
    pub fn resonance_damping(&self) -> f64 {
        self.xi * (1.0 + self.mu).sqrt()
    }

    /// The continuous matrices `A, B, C` of equation (3) (`docs/model.md` §2).
    pub fn continuous(&self) -> ContinuousModel {
        let (wn, xi, mu) = (self.wn, self.xi, self.mu);
        let w2 = wn * wn;
        let d = 2.0 * xi * wn;
        #[rustfmt::skip]
        let A = Matrix4::new(
            0.0,      0.0,     1.0,     0.0,
            0.0,      0.0,     0.0,     1.0,
            -w2 * mu, w2 * mu, -d * mu, d * mu,
            0.0,      0.0,     0.0,     0.0,
        );
        #[rustfmt::skip]
        let B = Matrix4x2::new(
            0.0,           0.0,
            0.0,           0.0,
            1.0 / self.m1, 0.0,
            0.0,           1.0,
        );
        #[rustfmt::skip]
        let C = Matrix2x4::new(
            1.0, 0.0, 0.0, 0.0,
            w2,  -w2, d,   -d,
        );
        ContinuousModel { A, B, C }
    }

    /// `Y/U (jw) = (2 xi wn s + wn²) / (s² + 2 xi wn s + wn²)` at `s = jw`.
    pub fn y_over_u(&self, w: f64) -> Complex<f64> {
        let s = Complex::new(0.0, w);
        self.numerator(s) / self.zeros_poly(s)
    }

    /// Slide receptance `U/F (jw)` [m/N] (`docs/model.md` §1).
    pub fn u_over_f(&self, w: f64) -> Complex<f64> {
        let s = Complex::new(0.0, w);
        self.zeros_poly(s) / (self.poles_poly(s) * s * s * self.m1)
    }

    /// TCP accelerance `Y''/F (jw)` [m/s²/N] (`docs/model.md` §1).
    pub fn ddy_over_f(&self, w: f64) -> Complex<f64> {
        let s = Complex::new(0.0, w);
        self.numerator(s) / (self.poles_poly(s) * self.m1)
    }

    fn numerator(&self, s: Complex<f64>) -> Complex<f64> {
        s * (2.0 * self.xi * self.wn) + self.wn * self.wn
    }
    fn zeros_poly(&self, s: Complex<f64>) -> Complex<f64> {
        s * s + self.numerator(s)
    }
    fn poles_poly(&self, s: Complex<f64>) -> Complex<f64> {
        let r = 1.0 + self.mu;
        s * s + s * (2.0 * self.xi * self.wn * r) + self.wn * self.wn * r
    }
}

impl fmt::Display for ModalParams {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "fn = {:.3} Hz, xi = {:.4}, M1 = {:.3} kg, mu = {:.4}",
            self.fn_hz(),
            self.xi,
            self.m1,
            self.mu
        )
    }
}
