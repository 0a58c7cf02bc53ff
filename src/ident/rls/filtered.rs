//! The signals of one recording through the state-variable filter, stepped over the true
//! interval and bridged over short gaps.

use super::MAX_BRIDGED_SAMPLES;
use crate::ident::svf::{Svf, SvfDesign};
use crate::sample::Sample;

/// The signals of one recording through the filter.
#[derive(Debug, Clone)]
pub(super) struct Filtered {
    pub(super) design: SvfDesign,
    pub(super) u: Svf,
    pub(super) f: Svf,
    pub(super) a: Svf,
    pub(super) sgn: Svf,
    /// The scale as the flexible mode sees it, when it differs from `u` (through the
    /// accelerometer's lag as the sensor applies it, [`crate::ident::lag::CubicLag`]).
    pub(super) um: Option<Svf>,
    pub(super) origin: f64,
    pub(super) previous: Option<Sample>,
    pub(super) smoothing: f64,
    /// The previous `um` reading.
    pub(super) um_last: f64,
}

impl Filtered {
    pub(super) fn new(lambda: f64, period: f64, smoothing: f64) -> Self {
        Self {
            design: SvfDesign::new(lambda, period),
            u: Svf::default(),
            f: Svf::default(),
            a: Svf::default(),
            sgn: Svf::default(),
            um: None,
            origin: 0.0,
            previous: None,
            smoothing,
            um_last: 0.0,
        }
    }

    /// Steps every filter over the true interval since the previous sample; `false` when
    /// the filters (re)start at `s`: the first sample, or after a gap longer than
    /// [`MAX_BRIDGED_SAMPLES`] (or a time that does not increase). A shorter gap is bridged
    /// by stepping through the missing instants with the readings interpolated linearly.
    /// `um`: the flexible mode's own scale reading, if it has one.
    pub(super) fn step(&mut self, s: &Sample, um: Option<f64>, period: f64) -> bool {
        let a = s.ddy.unwrap_or(0.0);
        let missing = self
            .previous
            .map(|p| ((s.t - p.t) / period).round())
            .filter(|m| (1.0..=MAX_BRIDGED_SAMPLES as f64 + 1.0).contains(m));
        let (Some(prev), Some(steps)) = (self.previous, missing) else {
            self.origin = s.u;
            self.u.start(0.0);
            self.f.start(s.f);
            self.a.start(a);
            self.sgn.start(0.0);
            self.um = um.map(|v| {
                let mut f = Svf::default();
                f.start(v - s.u);
                f
            });
            self.um_last = um.unwrap_or(s.u);
            self.previous = Some(*s);
            return false;
        };
        let steps = steps as usize;
        let a_prev = prev.ddy.unwrap_or(a);
        let mut u_last = prev.u;
        let um_prev = self.um_last;
        for j in 1..=steps {
            let w = j as f64 / steps as f64;
            let (u, f, acc) = if j == steps {
                (s.u, s.f, a)
            } else {
                (
                    prev.u + w * (s.u - prev.u),
                    prev.f + w * (s.f - prev.f),
                    a_prev + w * (a - a_prev),
                )
            };
            if let (Some(f), Some(um)) = (&mut self.um, um) {
                let x = if j == steps {
                    um
                } else {
                    um_prev + w * (um - um_prev)
                };
                f.step(&self.design, x - self.origin);
            }
            let v = (u - u_last) / period;
            u_last = u;
            let d = &self.design;
            self.u.step(d, u - self.origin);
            self.f.step(d, f);
            self.a.step(d, acc);
            self.sgn.step(d, (v / self.smoothing).tanh());
        }
        self.um_last = um.unwrap_or(s.u);
        self.previous = Some(*s);
        true
    }

    /// Whether every filter state is finite (an extreme but finite input can overflow
    /// them, and a filter never recovers from infinity by itself).
    pub(super) fn finite(&self) -> bool {
        [&self.u, &self.f, &self.a, &self.sgn]
            .into_iter()
            .chain(&self.um)
            .all(|f| (0..4).all(|k| f.d(k).is_finite()))
    }

    /// The scale's derivative `k` as the flexible mode sees it.
    pub(super) fn um(&self, k: usize) -> f64 {
        self.um.as_ref().map_or(self.u.d(k), |f| f.d(k))
    }

    /// Starts the filters again at the next sample.
    pub(super) fn restart(&mut self) {
        self.previous = None;
    }
}
