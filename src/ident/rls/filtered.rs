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
    pub(super) origin: f64,
    pub(super) previous: Option<Sample>,
    pub(super) smoothing: f64,
}

impl Filtered {
    pub(super) fn new(lambda: f64, period: f64, smoothing: f64) -> Self {
        Self {
            design: SvfDesign::new(lambda, period),
            u: Svf::default(),
            f: Svf::default(),
            a: Svf::default(),
            sgn: Svf::default(),
            origin: 0.0,
            previous: None,
            smoothing,
        }
    }

    /// Steps every filter over the true interval since the previous sample; `false` when
    /// the filters (re)start at `s`: the first sample, or after a gap longer than
    /// [`MAX_BRIDGED_SAMPLES`] (or a time that does not increase). A shorter gap is bridged
    /// by stepping through the missing instants with the readings interpolated linearly.
    pub(super) fn step(&mut self, s: &Sample, period: f64) -> bool {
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
            self.previous = Some(*s);
            return false;
        };
        let steps = steps as usize;
        let a_prev = prev.ddy.unwrap_or(a);
        let mut u_last = prev.u;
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
            let v = (u - u_last) / period;
            u_last = u;
            let d = &self.design;
            self.u.step(d, u - self.origin);
            self.f.step(d, f);
            self.a.step(d, acc);
            self.sgn.step(d, (v / self.smoothing).tanh());
        }
        self.previous = Some(*s);
        true
    }

    /// Whether every filter state is finite (an extreme but finite input can overflow
    /// them, and a filter never recovers from infinity by itself).
    pub(super) fn finite(&self) -> bool {
        [&self.u, &self.f, &self.a, &self.sgn]
            .iter()
            .all(|f| (0..4).all(|k| f.d(k).is_finite()))
    }

    /// Starts the filters again at the next sample.
    pub(super) fn restart(&mut self) {
        self.previous = None;
    }
}
