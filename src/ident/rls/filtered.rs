//! The signals of one recording through the state-variable filter, stepped over the true
//! interval and bridged over short gaps; the force with its shape inside the interval where
//! that is known (`docs/model.md` §8.1).

use super::{MAX_BRIDGED_SAMPLES, Rls};
use crate::ident::lag::{ForceShape, LEAD_LOOP_PER_PERIOD};
use crate::ident::svf::{Svf, SvfDesign};
use crate::sample::Sample;
use nalgebra::Vector4;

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
    /// The filter's response to the force shape's two exponentials, for their rates.
    shape_gains: Option<Gains>,
    /// The force, and the lead force, were filtered with their shapes at the last step.
    shaped: bool,
    lead_shaped: bool,
    /// The force as it would be if the drive held each next reading over the interval
    /// before it (a current loop far faster than the period), where the loop is not
    /// stated: the other end of what the linear force stands for (`docs/model.md` §8.1).
    pub(super) f_lead: Option<Svf>,
    lead_gains: Option<Gains>,
}

/// The filter's responses to two exponentials, with their rates.
type Gains = ([f64; 2], (Vector4<f64>, Vector4<f64>));

/// The force inside the interval, where it is known: as the stated current loop gives it,
/// and as a loop far faster than the period would give it (with the reading at the end).
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct ForceShapes {
    pub(super) stated: Option<ForceShape>,
    pub(super) lead: Option<(ForceShape, f64)>,
}

/// `gains` for the rates of `terms`, computed again only where they changed.
fn gains_for(cache: &mut Option<Gains>, design: &SvfDesign, terms: &[f64; 6]) {
    let rates = [terms[3], terms[5]];
    if cache.is_none_or(|(r, _)| r != rates) {
        let gains = (
            design.exponential_gain(rates[0]),
            design.exponential_gain(rates[1]),
        );
        *cache = Some((rates, gains));
    }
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
            shape_gains: None,
            shaped: false,
            lead_shaped: false,
            f_lead: None,
            lead_gains: None,
        }
    }

    /// The lead force of the last step as the force balance takes it (the hold's `T²/12`
    /// added, as to the stated loop's force), where one is kept and that step filtered it
    /// with its shape (else, bridged or below a second mode, it is the linear force's).
    pub(super) fn force_lead(&self) -> Option<f64> {
        let t = self.design.period();
        self.f_lead
            .as_ref()
            .filter(|_| self.lead_shaped)
            .map(|f| with_hold(f, t))
    }

    /// The filtered force as the force balance takes it. Filtered with its shape, it is
    /// the continuous force's; the scale and the accelerometer, sampled and linear between
    /// samples, reach the filter times the hold's `sinc²(ωT/2) ≈ 1 + T² s²/12`: the force is
    /// given the same (its filtered second derivative times `T²/12`), so that the three keep
    /// their relation.
    pub(super) fn force(&self) -> f64 {
        let t = self.design.period();
        if self.shaped {
            with_hold(&self.f, t)
        } else {
            self.f.d(0)
        }
    }

    /// Steps every filter over the true interval since the previous sample; `false` when
    /// the filters (re)start at `s`: the first sample, or after a gap longer than
    /// [`MAX_BRIDGED_SAMPLES`] (or a time that does not increase). A shorter gap is bridged
    /// by stepping through the missing instants with the readings interpolated linearly.
    /// `um`: the flexible mode's own scale reading, if it has one. `shapes`: the force
    /// inside the interval, where it is known (a current loop given, `docs/model.md`
    /// §8.1, and the lead force where it is not); it is filtered exactly, over an
    /// interval of one period, and the force is taken as linear between samples otherwise.
    pub(super) fn step(
        &mut self,
        s: &Sample,
        um: Option<f64>,
        shapes: ForceShapes,
        period: f64,
    ) -> bool {
        let a = s.ddy.unwrap_or(0.0);
        let missing = self
            .previous
            .map(|p| ((s.t - p.t) / period).round())
            .filter(|m| (1.0..=MAX_BRIDGED_SAMPLES as f64 + 1.0).contains(m));
        let (Some(prev), Some(steps)) = (self.previous, missing) else {
            self.origin = s.u;
            self.u.start(0.0);
            self.f.start(s.f);
            if let Some(f) = &mut self.f_lead {
                f.start(shapes.lead.map_or(s.f, |(_, end)| end));
            }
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
        // One period within 1 % (time stamps of an epoch carry some 1e-4 of a millisecond).
        let one_period = (s.t - prev.t - self.design.period()).abs() <= 1e-2 * period;
        let exact = steps == 1 && one_period;
        let shaped = shapes.stated.filter(|_| exact).map(|shape| {
            let terms = shape.terms();
            gains_for(&mut self.shape_gains, &self.design, &terms);
            terms
        });
        self.shaped = shaped.is_some();
        let lead = shapes.lead.filter(|_| exact).map(|(shape, end)| {
            let terms = shape.terms();
            gains_for(&mut self.lead_gains, &self.design, &terms);
            (terms, end)
        });
        self.lead_shaped = lead.is_some();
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
            match (shaped, &self.shape_gains) {
                (Some(terms), Some((_, gains))) => self.f.step_shaped(d, terms, gains, f),
                _ => self.f.step(d, f),
            }
            // The lead force: its shape over one period; bridged, the readings linear.
            if let Some(fl) = &mut self.f_lead {
                match (lead, &self.lead_gains) {
                    (Some((terms, end)), Some((_, gains))) => fl.step_shaped(d, terms, gains, end),
                    _ => fl.step(d, f),
                }
            }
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
            .chain(&self.f_lead)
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

impl Rls {
    /// The force inside the interval ending at `s` (the sample as the filters take it),
    /// where the current loop says what it is; where it is not stated, the lead force's
    /// (`lead_lagged`: its shape and value through the accelerometer's lag, where that is
    /// matched). None below a second mode: the band limit has filtered the force since.
    pub(super) fn force_shapes(
        &self,
        s: &Sample,
        lead_lagged: Option<(Option<ForceShape>, f64)>,
    ) -> ForceShapes {
        let loop_shape = |tau: f64| {
            self.filtered
                .previous
                .map(|p| ForceShape::current_loop(p.f, s.f, s.t - p.t, tau))
        };
        match (&self.lag, self.cfg.current_loop_time_constant_s) {
            _ if self.band.is_some() => ForceShapes::default(),
            (Some(lag), Some(_)) => ForceShapes {
                stated: lag.force_shape(),
                lead: None,
            },
            (None, Some(tau)) => ForceShapes {
                stated: loop_shape(tau),
                lead: None,
            },
            (_, None) if self.filtered.f_lead.is_none() => ForceShapes::default(),
            (_, None) => ForceShapes {
                stated: None,
                lead: match lead_lagged {
                    Some((shape, f)) => shape.map(|sh| (sh, f)),
                    None => loop_shape(LEAD_LOOP_PER_PERIOD * self.period).map(|sh| (sh, s.f)),
                },
            },
        }
    }
}

/// A force filtered with its shape as the force balance takes it: its value plus the
/// hold's `T²/12` times its second derivative, `period` `T` (see [`Filtered::force`]).
fn with_hold(f: &Svf, period: f64) -> f64 {
    f.d(0) + period * period / 12.0 * f.d(2)
}
