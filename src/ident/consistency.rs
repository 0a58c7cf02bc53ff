//! Does the accelerometer measure this axis? Below the flexible mode the TCP moves with the
//! slide, so the accelerometer's low-frequency content must equal the scale's second
//! derivative. Both go through the same low-pass `L(s) = wc² / (s² + 2 ζ wc s + wc²)`
//! (the scale's as `s² L(s) U`, from the filter's own states, so nothing is differentiated
//! numerically), and an exponentially weighted regression of one on the other gives their
//! correlation and the accelerometer's gain. A sign flipped shows as a correlation near
//! -1, a wrong scale factor as a gain far from 1.
//!
//! It decides only when the slide really accelerates at low frequency (the filtered
//! scale acceleration above [`ConsistencyConfig::min_rms_m_s2`]): a parked axis says
//! nothing about its accelerometer's sign.

/// Settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ConsistencyConfig {
    /// Corner of the low-pass [Hz]; well below any flexible mode of a feed axis.
    pub corner_hz: f64,
    /// Memory of the weighted regression [s].
    pub memory_s: f64,
    /// Filtered scale acceleration needed to decide, rms [m/s²].
    pub min_rms_m_s2: f64,
}

impl Default for ConsistencyConfig {
    fn default() -> Self {
        Self {
            corner_hz: 2.0,
            memory_s: 5.0,
            min_rms_m_s2: 0.05,
        }
    }
}

/// What the check concludes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Verdict {
    /// Not enough low-frequency motion to tell.
    Undecided,
    /// The accelerometer follows the scale (correlation, gain).
    Consistent {
        /// Correlation coefficient.
        correlation: f64,
        /// Accelerometer over scale acceleration.
        gain: f64,
    },
    /// It moves against the scale: a sign flipped (mounting or wiring).
    SignFlipped {
        /// Correlation coefficient.
        correlation: f64,
    },
    /// It follows the scale with a gain far from 1 (wrong sensitivity or units).
    GainOff {
        /// Accelerometer over scale acceleration.
        gain: f64,
    },
    /// It does not follow the scale at all (another axis, a dead channel with noise).
    Unrelated {
        /// Correlation coefficient.
        correlation: f64,
    },
}

/// Second-order low-pass state `(x, x')`, semi-implicit Euler (`wc T` is small).
#[derive(Debug, Clone, Copy, Default)]
struct Lowpass {
    x: f64,
    dx: f64,
}

impl Lowpass {
    /// One step; returns the filtered second derivative `x''`.
    fn step(&mut self, input: f64, wc: f64, zeta: f64, dt: f64) -> f64 {
        let ddx = wc * wc * (input - self.x) - 2.0 * zeta * wc * self.dx;
        self.dx += ddx * dt;
        self.x += self.dx * dt;
        ddx
    }
}

/// The running check.
#[derive(Debug, Clone)]
pub struct AccelerometerCheck {
    cfg: ConsistencyConfig,
    dt: f64,
    scale: Lowpass,
    acc: Lowpass,
    started: bool,
    /// Weighted sums: scale acceleration², accelerometer², product; and the weight.
    sxx: f64,
    syy: f64,
    sxy: f64,
    samples: u64,
}

const ZETA: f64 = std::f64::consts::FRAC_1_SQRT_2;

impl AccelerometerCheck {
    /// A check for samples `dt` apart.
    pub fn new(cfg: ConsistencyConfig, dt: f64) -> Self {
        Self {
            cfg,
            dt,
            scale: Lowpass::default(),
            acc: Lowpass::default(),
            started: false,
            sxx: 0.0,
            syy: 0.0,
            sxy: 0.0,
            samples: 0,
        }
    }

    /// Forgets everything (after a restart of the stream).
    pub fn restart(&mut self) {
        *self = Self::new(self.cfg, self.dt);
    }

    /// One sample: the scale position and the accelerometer.
    pub fn update(&mut self, u: f64, ddy: f64) {
        if !(u.is_finite() && ddy.is_finite()) {
            return;
        }
        if !self.started {
            self.scale.x = u;
            self.acc.x = ddy;
            self.started = true;
        }
        let wc = std::f64::consts::TAU * self.cfg.corner_hz;
        let scale_acc = self.scale.step(u, wc, ZETA, self.dt);
        // The accelerometer through the same L(s): its state, not its second derivative.
        self.acc.step(ddy, wc, ZETA, self.dt);
        let acc = self.acc.x;
        let a = (self.dt / self.cfg.memory_s).min(1.0);
        let clip = |v: f64| v.clamp(-1e150, 1e150);
        let (x, y) = (clip(scale_acc), clip(acc));
        self.sxx += a * (x * x - self.sxx);
        self.syy += a * (y * y - self.syy);
        self.sxy += a * (x * y - self.sxy);
        self.samples += 1;
        if !(self.sxx + self.syy < 1e200 && self.scale.dx.is_finite() && self.acc.x.is_finite()) {
            // Extreme input (a scale jumping by metres a sample): what the sums hold says
            // nothing of the sensors any more.
            self.restart();
        }
    }

    /// The verdict now.
    pub fn verdict(&self) -> Verdict {
        // Wait for the filters to settle and the memory to fill.
        let settled = self.samples as f64 * self.dt > self.cfg.memory_s.min(2.0);
        if !settled || !(self.sxx.sqrt() >= self.cfg.min_rms_m_s2) || !(self.syy > 0.0) {
            return Verdict::Undecided;
        }
        let correlation = self.sxy / (self.sxx * self.syy).sqrt();
        let gain = self.sxy / self.sxx;
        if !(correlation.is_finite() && gain.is_finite()) {
            return Verdict::Undecided;
        }
        if correlation < -0.8 {
            Verdict::SignFlipped { correlation }
        } else if correlation.abs() < 0.3 {
            Verdict::Unrelated { correlation }
        } else if correlation > 0.8 && !(0.5..=2.0).contains(&gain) {
            Verdict::GainOff { gain }
        } else {
            Verdict::Consistent { correlation, gain }
        }
    }
}
