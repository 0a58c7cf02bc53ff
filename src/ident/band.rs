//! A second structural mode above the first, found while identifying and then kept out of
//! the identifiers' band (`docs/model.md` §12.5).
//!
//! A tool holder or a spindle in its housing adds a mode above the two-mass axis's. The
//! identifiers' equations have no place for it, and its response biases what they learn of
//! the first mode, the damping most: on `second_mode` (a mode at about 3.2 times the first
//! resonance) the EKF's `xi` ends 3-8 % high with a σ of 2 %, the RLS's 14-55 % high. Both
//! are right once the mode is out of the data.
//!
//! [`SecondModeWatch`] estimates the accelerance `y''/F` by Welch's method on the
//! identifier's own (matched) signals and compares it with the identifier's two-mass model
//! by the rule the modal fit uses: a coherent bin above 1.5
//! times the model's resonance where the measured accelerance is twice the model's names a
//! mode. Named twice in a row, it stands.
//!
//! [`BandLimit`] then passes the scale, the force and the accelerometer through the same
//! low-pass (`ORDER` first-order stages at half the second mode's frequency). The axis is
//! linear, so the three filtered signals obey the two-mass equations as the raw ones do
//! (the same argument as the accelerometer's lag, [`super::lag`]); the second mode's
//! response is attenuated 11 times at its own frequency and more above. In the signal band
//! the noise's spectrum is unchanged, so the identifiers' noise models stay as they are.

use super::lag::FirstOrder;
use super::modal::fit::second_mode_among;
use crate::ident::modal::fit::SECOND_MODE_RATIO;
use crate::model::ModalParams;
use crate::sample::Sample;
use nalgebra::Complex;
use rustfft::{Fft, FftPlanner};
use std::f64::consts::PI;
use std::sync::Arc;

/// First-order stages of the band limit.
pub const ORDER: usize = 3;
/// The band limit's corner over the second mode's frequency.
pub const CORNER_OVER_SECOND_MODE: f64 = 0.5;

/// The length of one Welch segment [s] (rounded up to a power of two of samples).
const SEGMENT_S: f64 = 0.4;
/// Segments in the spectra's exponential average (their memory).
const MEMORY_SEGMENTS: f64 = 16.0;
/// Segments averaged before the first check.
const MIN_SEGMENTS: u32 = 8;
/// A check every this many new segments.
const CHECK_EVERY: u32 = 4;
/// Coherence a bin needs to be compared (the modal fit's default).
const MIN_COHERENCE: f64 = 0.8;
/// The band searched ends at this fraction of the sample rate (the modal fit's default).
const BAND_TOP_OVER_RATE: f64 = 0.25;
/// Missing samples up to this many in a row are filled by linear interpolation; a longer
/// gap starts the current segment again.
const MAX_FILLED: usize = 4;
/// The longest segment [samples]: a sample interval of nanoseconds must not ask for a
/// transform of millions of points.
const MAX_SEGMENT: usize = 1 << 16;
/// An interval this much shorter than the one planned for is the real sample period (the
/// first interval spanned a dropped sample): the watch plans again ...
const REPLAN_BELOW: f64 = 0.75;
/// ... after this many such intervals in a row.
const REPLAN_AFTER: u32 = 3;
/// How far the measured accelerance must rise above the identifier's model to name a mode:
/// lower than the modal fit's [`SECOND_MODE_RATIO`], because a mode that the fit of a
/// frequency response shrugs off still biases a time-domain identifier's damping (a ratio
/// of 1.95 left the EKF's `xi` 5 % high at 2σ of 1.3 %).
pub const WATCH_RATIO: f64 = 1.5;
const _: () = assert!(WATCH_RATIO < SECOND_MODE_RATIO);
/// Bins above the model's resonance times this are searched: higher than the modal fit's
/// 1.5, because the watch's spectra average over seconds in which a travelling slide's
/// resonance moves (on `traverse` the measured accelerance stood 1.4-1.7 times the model's
/// at 1.3-1.5 times its resonance).
pub const WATCH_ABOVE: f64 = 2.0;

/// How far the measured accelerance must rise to a mode's peak from its lowest point
/// between 0.6 times the peak's frequency and the peak. Measured on the simulated axes: a
/// second mode 1.5-3.2; without one, where the ratio alone named a mode, 1.0-1.53 (a
/// single check; two in a row at most 1.33).
pub const MIN_RISE: f64 = 1.4;

/// `|ga|` at the peak `w` over its lowest value in `[0.6 w, w]`.
fn rise_to(bins: &[(f64, Complex<f64>)], w: f64) -> f64 {
    let near = |b: &&(f64, Complex<f64>)| (b.0 / w - 1.0).abs() < 0.03;
    let peak = bins
        .iter()
        .filter(near)
        .map(|b| b.1.norm())
        .fold(0.0, f64::max);
    let dip = bins
        .iter()
        .filter(|b| b.0 >= 0.6 * w && b.0 <= w)
        .map(|b| b.1.norm())
        .fold(f64::INFINITY, f64::min);
    peak / dip
}

/// Two checks name the same mode when their frequencies agree within this fraction.
const SAME_MODE: f64 = 0.15;

/// Welch's estimate of `y''/F` over the recent past, checked against a two-mass model.
#[derive(Clone)]
pub struct SecondModeWatch {
    /// The sample interval, learnt from the first one [s].
    period: Option<f64>,
    fft: Option<Arc<dyn Fft<f64>>>,
    window: Vec<f64>,
    /// The current segment's scale, force and acceleration on the regular grid.
    u: Vec<f64>,
    f: Vec<f64>,
    a: Vec<f64>,
    last: Option<Sample>,
    /// Exponentially averaged `|F|²`, `|A|²`, `conj(F) A`, per bin.
    sff: Vec<f64>,
    saa: Vec<f64>,
    sfa: Vec<Complex<f64>>,
    segments: u32,
    scratch: Vec<Complex<f64>>,
    /// The mode the last check named [rad/s], and the one that stands.
    candidate: Option<f64>,
    named: Option<f64>,
    /// The last interval shorter than planned, and how many came in a row.
    shorter: Option<(f64, u32)>,
}

impl std::fmt::Debug for SecondModeWatch {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SecondModeWatch")
            .field("period", &self.period)
            .field("segment", &self.window.len())
            .field("segments", &self.segments)
            .field("candidate", &self.candidate)
            .field("named", &self.named)
            .finish_non_exhaustive()
    }
}

impl Default for SecondModeWatch {
    fn default() -> Self {
        Self::new()
    }
}

impl SecondModeWatch {
    /// A watch that learns the sample interval from its first two samples.
    pub fn new() -> Self {
        Self {
            period: None,
            fft: None,
            window: vec![],
            u: vec![],
            f: vec![],
            a: vec![],
            last: None,
            sff: vec![],
            saa: vec![],
            sfa: vec![],
            segments: 0,
            scratch: vec![],
            candidate: None,
            named: None,
            shorter: None,
        }
    }

    /// The second mode's frequency [Hz], once named.
    pub fn named_hz(&self) -> Option<f64> {
        self.named.map(|w| w / (2.0 * PI))
    }

    /// The mode the last check found but no second one has confirmed yet [Hz] (none once
    /// one is named).
    pub fn candidate_hz(&self) -> Option<f64> {
        self.candidate
            .filter(|_| self.named.is_none())
            .map(|w| w / (2.0 * PI))
    }

    /// Starts the current segment again at the next sample (a long gap, a restart); the
    /// averaged spectra are kept.
    pub fn restart(&mut self) {
        self.clear_segment();
        self.last = None;
    }

    fn clear_segment(&mut self) {
        self.u.clear();
        self.f.clear();
        self.a.clear();
    }

    /// The samples of the current segment before the newest one pushed, oldest first
    /// (missing ones filled in): what a band limit is started on.
    pub fn history(&self) -> impl Iterator<Item = Sample> + '_ {
        let (period, n) = (self.period.unwrap_or(0.0), self.u.len());
        let n_before = n.saturating_sub(1);
        let t_last = self.last.map_or(0.0, |s| s.t);
        (0..n_before).map(move |i| Sample {
            t: t_last - (n - 1 - i) as f64 * period,
            u: self.u[i],
            f: self.f[i],
            ddy: Some(self.a[i]),
            y: None,
        })
    }

    /// Feeds one sample (the identifier's matched signals; ignored without an
    /// accelerometer). Returns whether a check is due: then call
    /// [`SecondModeWatch::check`].
    pub fn push(&mut self, s: &Sample) -> bool {
        if self.named.is_some() {
            return false;
        }
        let Some(a) = s.ddy else {
            return false;
        };
        let Some(prev) = self.last.replace(*s) else {
            return false;
        };
        let dt = s.t - prev.t;
        if !(dt > 0.0 && dt.is_finite()) {
            self.restart();
            return false;
        }
        let period = match self.period {
            Some(p) if dt >= REPLAN_BELOW * p => {
                self.shorter = None;
                p
            }
            Some(p) => {
                // Shorter than planned: the real period only when it repeats
                // (`REPLAN_AFTER` intervals in a row within 10 % of each other); one early
                // sample of a jittery clock is off the grid, no more.
                let run = match self.shorter {
                    Some((d, n)) if (dt / d - 1.0).abs() <= 0.1 => n + 1,
                    _ => 1,
                };
                self.shorter = Some((dt, run));
                if run >= REPLAN_AFTER {
                    self.shorter = None;
                    self.plan(dt);
                    self.clear_segment();
                    dt
                } else {
                    p
                }
            }
            None => {
                // The first interval: the grid is planned on it.
                self.plan(dt);
                self.clear_segment();
                dt
            }
        };
        let steps = (dt / period).round();
        if steps < 1.0 || (dt / period - steps).abs() > 0.25 || steps as usize > MAX_FILLED + 1 {
            // Off the grid, or too long to fill: this sample begins a new segment.
            self.clear_segment();
        } else {
            // Missing samples in between, linearly.
            let k = steps as usize;
            let a0 = prev.ddy.unwrap_or(a);
            for i in 1..k {
                let w = i as f64 / k as f64;
                self.u.push(prev.u + w * (s.u - prev.u));
                self.f.push(prev.f + w * (s.f - prev.f));
                self.a.push(a0 + w * (a - a0));
            }
        }
        self.u.push(s.u);
        self.f.push(s.f);
        self.a.push(a);
        let n = self.window.len();
        let mut due = false;
        while self.f.len() >= n {
            self.add_segment();
            // 50 % overlap.
            self.u.drain(..n / 2);
            self.f.drain(..n / 2);
            self.a.drain(..n / 2);
            due |= self.segments >= MIN_SEGMENTS && self.segments.is_multiple_of(CHECK_EVERY);
        }
        due
    }

    fn plan(&mut self, period: f64) {
        self.period = Some(period);
        let n = ((SEGMENT_S / period).ceil().min(MAX_SEGMENT as f64) as usize)
            .next_power_of_two()
            .clamp(64, MAX_SEGMENT);
        self.segments = 0;
        self.candidate = None;
        self.fft = Some(FftPlanner::<f64>::new().plan_fft_forward(n));
        self.window = (0..n)
            .map(|i| 0.5 - 0.5 * (2.0 * PI * i as f64 / n as f64).cos())
            .collect();
        let bins = n / 2;
        self.sff = vec![0.0; bins];
        self.saa = vec![0.0; bins];
        self.sfa = vec![Complex::new(0.0, 0.0); bins];
        self.scratch = vec![Complex::new(0.0, 0.0); n];
    }

    /// One segment into the averages: force and acceleration (their means off) as the real
    /// and imaginary parts of one transform, separated by symmetry.
    fn add_segment(&mut self) {
        let n = self.window.len();
        let mean = |v: &[f64]| v[..n].iter().sum::<f64>() / n as f64;
        let (mf, ma) = (mean(&self.f), mean(&self.a));
        for i in 0..n {
            let w = self.window[i];
            self.scratch[i] = Complex::new(w * (self.f[i] - mf), w * (self.a[i] - ma));
        }
        if let Some(fft) = &self.fft {
            fft.process(&mut self.scratch);
        }
        let split = |k: usize| {
            let (x, y) = (self.scratch[k], self.scratch[n - k].conj());
            (0.5 * (x + y), Complex::new(0.0, -0.5) * (x - y))
        };
        let finite = (1..n / 2).all(|k| {
            let (fk, ak) = split(k);
            fk.norm_sqr().is_finite() && ak.norm_sqr().is_finite()
        });
        if !finite {
            // An extreme (finite) reading overflowed the transform: the segment is left
            // out, the averages stay as they were.
            return;
        }
        self.segments = self.segments.saturating_add(1);
        let keep = 1.0 - 1.0 / MEMORY_SEGMENTS.min(self.segments as f64);
        for k in 1..n / 2 {
            let (fk, ak) = split(k);
            self.sff[k] = keep * self.sff[k] + (1.0 - keep) * fk.norm_sqr();
            self.saa[k] = keep * self.saa[k] + (1.0 - keep) * ak.norm_sqr();
            self.sfa[k] = keep * self.sfa[k] + (1.0 - keep) * fk.conj() * ak;
        }
    }

    /// A due check was not made (the identifier's estimate was not trusted): the next one
    /// names nothing on its own.
    pub fn skip(&mut self) {
        self.candidate = None;
    }

    /// Compares the averaged accelerance with `model` (the identifier's estimate, trusted):
    /// the second mode's frequency [Hz] when it stands from this check on.
    pub fn check(&mut self, model: &ModalParams) -> Option<f64> {
        let period = self.period?;
        let n = self.window.len();
        let top = 2.0 * PI * BAND_TOP_OVER_RATE / period;
        let bins: Vec<(f64, Complex<f64>)> = (1..n / 2)
            .filter_map(|k| {
                let w = 2.0 * PI * k as f64 / (n as f64 * period);
                let (sff, saa, sfa) = (self.sff[k], self.saa[k], self.sfa[k]);
                let coherent =
                    sfa.norm_sqr() >= MIN_COHERENCE * sff * saa && sff > 0.0 && saa > 0.0;
                (w <= top && coherent).then(|| (w, sfa / sff))
            })
            .collect();
        let found = second_mode_among(&bins, model, (WATCH_RATIO, WATCH_ABOVE));
        // A mode is a resonance: the measured accelerance rises to it from a dip below
        // (the chain's anti-resonance). A model whose damping is still off, or a closed
        // loop feeding sensor noise into the force, gives a ratio but no rise.
        let found = found.filter(|&w| rise_to(&bins, w) >= MIN_RISE);
        let agrees = matches!((found, self.candidate), (Some(w), Some(c)) if (w / c - 1.0).abs() <= SAME_MODE);
        self.candidate = found;
        if agrees {
            self.named = found;
        }
        self.named_hz()
    }
}

/// The scale, the force and the accelerometer through the same low-pass: `ORDER`
/// first-order stages, each stepped exactly for an input linear between samples.
#[derive(Debug, Clone)]
pub struct BandLimit {
    corner_hz: f64,
    tau: f64,
    /// Per stage: scale, force, accelerometer; and the previous sample's time.
    state: Option<([[FirstOrder; 3]; ORDER], f64)>,
    coeffs: (f64, f64, f64),
}

impl BandLimit {
    /// The band limit for a second mode at `second_mode_hz`.
    pub fn below(second_mode_hz: f64) -> Self {
        let corner_hz = CORNER_OVER_SECOND_MODE * second_mode_hz;
        Self {
            corner_hz,
            tau: 1.0 / (2.0 * PI * corner_hz),
            state: None,
            coeffs: (f64::NAN, 0.0, 0.0),
        }
    }

    /// The band limit for a second mode at `second_mode_hz`, run over `history` (the
    /// samples before the current one, oldest first) so that its output is settled when the
    /// current one is applied.
    pub fn warmed(second_mode_hz: f64, history: impl Iterator<Item = Sample>) -> Self {
        let mut band = Self::below(second_mode_hz);
        for s in history {
            band.apply(&s);
        }
        band
    }

    /// The corner frequency [Hz].
    pub fn corner_hz(&self) -> f64 {
        self.corner_hz
    }

    /// The standard deviation of white noise sampled every `period` after the band limit,
    /// over its own: `sqrt(∫ |H|² df / (1 / 2T))` with `∫ |H|² df = 3π/16 f_c` for three
    /// stages (`f_c` well under the Nyquist frequency; at most 1).
    pub fn noise_gain(&self, period: f64) -> f64 {
        const _: () = assert!(ORDER == 3, "the closed form is for three stages");
        (3.0 * PI / 8.0 * self.corner_hz * period).sqrt().min(1.0)
    }

    /// Starts again at the next sample.
    pub fn restart(&mut self) {
        self.state = None;
    }

    /// The sample with its scale, force and acceleration filtered (the time stamp
    /// unchanged). The first sample, or one whose time does not increase, (re)starts the
    /// filters at its own values.
    pub fn apply(&mut self, s: &Sample) -> Sample {
        let start = |s: &Sample| {
            let stage = [
                FirstOrder::start(s.u),
                FirstOrder::start(s.f),
                FirstOrder::start(s.ddy.unwrap_or(0.0)),
            ];
            ([stage; ORDER], s.t)
        };
        let Some((stages, t)) = &mut self.state else {
            self.state = Some(start(s));
            return *s;
        };
        let dt = s.t - *t;
        if !(dt > 0.0 && dt.is_finite()) {
            self.state = Some(start(s));
            return *s;
        }
        if dt != self.coeffs.0 {
            let e = (-dt / self.tau).exp();
            self.coeffs = (dt, e, self.tau * (1.0 - e) / dt);
        }
        let (_, e, g) = self.coeffs;
        *t = s.t;
        let (mut u, mut f, mut a) = (s.u, s.f, s.ddy);
        for [su, sf, sa] in stages.iter_mut() {
            u = su.step(u, e, g);
            f = sf.step(f, e, g);
            a = a.map(|a| sa.step(a, e, g));
        }
        if !(u.is_finite() && f.is_finite() && a.is_none_or(f64::is_finite)) {
            // Overflowed on an extreme (finite) reading: start again at it.
            self.state = Some(start(s));
            return *s;
        }
        Sample { u, f, ddy: a, ..*s }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_band_limit_passes_dc_and_attenuates_its_corner_as_three_first_orders() {
        let mut b = BandLimit::below(200.0);
        let dt = 1e-4;
        let w = 2.0 * PI * b.corner_hz();
        let (mut peak_in, mut peak_out) = (0.0_f64, 0.0_f64);
        for k in 0..40_000 {
            let t = k as f64 * dt;
            let v = 1.0 + (w * t).sin();
            let out = b.apply(&Sample {
                t,
                u: v,
                f: v,
                ddy: Some(v),
                y: None,
            });
            if k > 20_000 {
                peak_in = peak_in.max(v - 1.0);
                peak_out = peak_out.max(out.ddy.unwrap() - 1.0);
                assert_eq!(out.u, out.f);
            }
        }
        // |1 / (1 + j)|^3 = 2^-1.5.
        let expected = 2f64.powf(-1.5);
        assert!(
            (peak_out / peak_in - expected).abs() < 2e-3,
            "{peak_out} / {peak_in} vs {expected}"
        );
    }

    fn at(t: f64, v: f64) -> Sample {
        Sample {
            t,
            u: v,
            f: v,
            ddy: Some(v),
            y: None,
        }
    }

    #[test]
    fn an_overflow_starts_the_band_limit_again_at_the_reading() {
        let mut b = BandLimit::below(100.0);
        let dt = 1e-4;
        let mut k = 0;
        let mut next = |v: f64| {
            k += 1;
            b.apply(&at(k as f64 * dt, v))
        };
        for _ in 0..100 {
            next(1.0);
        }
        // The second reading's difference from the first overflows.
        for (i, v) in [1.7e308, -1.7e308, 1.0].into_iter().enumerate() {
            let o = next(v);
            assert!(o.u.is_finite() && o.f.is_finite() && o.ddy.unwrap().is_finite());
            if i == 1 {
                assert_eq!((o.u, o.f, o.ddy), (v, v, Some(v)), "not started again");
            }
        }
    }

    #[test]
    fn the_watch_plans_on_the_sample_period_and_never_past_its_longest_segment() {
        // The first interval spans a dropped sample: planned again on the real period.
        let mut w = SecondModeWatch::new();
        for t in [0.0, 2e-4, 3e-4, 4e-4, 5e-4] {
            w.push(&at(t, 0.0));
        }
        assert!((w.period.unwrap() - 1e-4).abs() < 1e-12, "{:?}", w.period);
        // A jittery clock (one early sample among regular ones) does not re-plan.
        let mut w = SecondModeWatch::new();
        for k in 0..200 {
            let jitter = if k % 10 == 5 { -0.3e-4 } else { 0.0 };
            w.push(&at(k as f64 * 1e-4 + jitter, 0.0));
        }
        assert!((w.period.unwrap() - 1e-4).abs() < 1e-12, "{:?}", w.period);
        assert_eq!(w.window.len(), 4096);
        // A nanosecond interval asks for no more than `MAX_SEGMENT` points.
        let mut w = SecondModeWatch::new();
        for k in 0..3 {
            w.push(&at(k as f64 * 1e-9, 0.0));
        }
        assert_eq!(w.window.len(), MAX_SEGMENT);
    }

    #[test]
    fn an_overflowing_segment_leaves_the_averages_as_they_were() {
        let mut w = SecondModeWatch::new();
        let n = 4096;
        let mut t = 0.0;
        for k in 0..2 * n {
            w.push(&at(t, (k as f64 * 0.3).sin()));
            t += 1e-4;
        }
        let (segments, saa) = (w.segments, w.saa.clone());
        assert!(segments > 0);
        for k in 0..n {
            let v = if k % 2 == 0 { 1.7e308 } else { -1.7e308 };
            w.push(&at(t, v));
            t += 1e-4;
        }
        assert!(w.saa.iter().all(|v| v.is_finite()));
        assert_eq!(w.segments, segments);
        assert_eq!(w.saa, saa);
    }
}
