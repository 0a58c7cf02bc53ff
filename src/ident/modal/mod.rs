//! Modal analysis (`docs/model.md` §9, the paper's first method): frequency responses
//! from a sweep or PRBS recording, and a least-squares fit of the two-mass transfer
//! functions giving all four parameters.
//!
//! 1. Welch averaging (Hann windows, 50 % overlap, FFT by rustfft) gives the H1 estimates
//!    `U/F = S_fu / S_ff` and `Y''/F = S_fa / S_ff` and their coherences.
//! 2. A linear least-squares fit (nalgebra, singular value decomposition) of
//!    `Y''/F = (b1 s + b0) / (M1 s² + c1 s + c0)` and
//!    `U''/F = (s² + b1 s + b0) / (M1 s² + c1 s + c0)`, linearised by multiplying out the
//!    denominator and re-weighted by it (Sanathanan–Koerner), over the bins where both
//!    coherences are high.
//! 3. Levenberg–Marquardt on `ln [wn, xi, M1, mu]` for the relative complex errors of both
//!    responses as the Hann window sees them (the model smeared by the window's leakage),
//!    which makes the five coefficients one consistent two-mass model; the parameter
//!    standard deviations come from its Jacobian.
//!    [`analyse`]: where the fitted mode's half-power band spans fewer than
//!    [`MIN_BINS_ACROSS`] bins, the segments are made longer (as long as [`MIN_SEGMENTS`]
//!    remain) and the fit repeated.
//!
//! 4. The split-window check (`split.rs`): the recording cut into windows fitted alone,
//!    whose `wn` must agree within their standard deviations; a resonance that moved makes
//!    the status `disturbed` instead of `converged`.
//!
//! `welch.rs` holds step 1, `fit.rs` steps 2 and 3 and the second mode, `split.rs` step 4;
//! this file the errors, the settings and the streaming [`ModalIdentifier`].

pub(super) mod fit;
mod split;
mod welch;

pub use fit::{ModalFit, SECOND_MODE_RATIO, fit_two_mass};
// `analyse` below: the Welch estimate and the fit, segments lengthened for a narrow mode.
pub use split::{MIN_HALF_SEGMENTS, SplitCheck, WINDOW_SEGMENTS, WindowFit, split_check};
pub use welch::{Frf, welch_frf};

use super::{Estimate, Figures, Identifier, ParamStd, Status};
use crate::model::ModalParams;
use crate::sample::Sample;
use std::collections::VecDeque;

/// Why no fit could be made.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ModalError {
    /// The recording is shorter than one segment.
    #[error("recording too short: {got} samples, a segment needs {needed}")]
    TooShort {
        /// Samples needed.
        needed: usize,
        /// Samples given.
        got: usize,
    },
    /// The recording has no accelerometer.
    #[error("modal analysis needs the accelerometer (ddy) on every sample")]
    NoAccelerometer,
    /// Too few frequency bins are coherent enough to fit.
    #[error("only {bins} frequency bins with coherence >= {min_coherence}: not enough excitation")]
    NoBand {
        /// Coherent bins found.
        bins: usize,
        /// The threshold.
        min_coherence: f64,
    },
    /// The fit did not give a physical two-mass model.
    #[error("the frequency responses do not fit a two-mass model ({0})")]
    NotTwoMass(&'static str),
    /// The fitted flexible mode lies outside the coherent band: the data do not show it.
    #[error(
        "the fitted anti-resonance {antiresonance_hz:.1} Hz and resonance {resonance_hz:.1} Hz are not both inside the coherent band {lo_hz:.1}-{hi_hz:.1} Hz: excite through the resonance"
    )]
    ModeOutsideBand {
        /// Fitted `wn / 2π` [Hz].
        antiresonance_hz: f64,
        /// Fitted `wn sqrt(1 + mu) / 2π` [Hz].
        resonance_hz: f64,
        /// Lowest coherent bin [Hz].
        lo_hz: f64,
        /// Highest coherent bin [Hz].
        hi_hz: f64,
    },
}

/// Settings of the modal analysis.
#[derive(Debug, Clone, PartialEq)]
pub struct ModalConfig {
    /// Welch segment length [samples] (absent: the power of two nearest 1.6 s).
    pub segment_len: Option<usize>,
    /// Minimum coherence of a bin to enter the fit.
    pub min_coherence: f64,
    /// Band to fit [Hz] (absent: 2 Hz to a quarter of the sample rate).
    pub band_hz: Option<(f64, f64)>,
}

impl Default for ModalConfig {
    fn default() -> Self {
        Self {
            segment_len: None,
            min_coherence: 0.8,
            band_hz: None,
        }
    }
}

/// The Welch segment length [samples] of `cfg` at `period`: its own, or the power of two
/// nearest 1.6 s (at least 256).
pub fn segment_length(period: f64, cfg: &ModalConfig) -> usize {
    cfg.segment_len.unwrap_or_else(|| {
        let n = (1.6 / period).max(256.0);
        1usize << (n.log2().round() as u32)
    })
}

/// Bins the narrowest half-power band of the fitted mode (the anti-resonance's, `2 ξ wn`)
/// should span; with fewer, even the leakage-aware fit leaves `wn` and `M1` biased (over
/// 20 draws, 1.6 s segments on a 20 Hz mode with ξ 0.03, 1.9 bins: `wn` +0.2 %, `M1` +0.6 %,
/// several σ; `docs/model.md` §9.2).
pub const MIN_BINS_ACROSS: f64 = 4.0;

/// Segments a lengthened Welch estimate must still average.
pub const MIN_SEGMENTS: usize = 8;

/// Welch's responses and the two-mass fit of `samples`: segments of `cfg`'s length (see
/// [`segment_length`], at most half the recording), made longer where the fitted mode is
/// narrow for them ([`MIN_BINS_ACROSS`]) unless `cfg` fixes the length.
pub fn analyse(
    samples: &[Sample],
    period: f64,
    cfg: &ModalConfig,
) -> Result<(Frf, ModalFit), ModalError> {
    let mut n = segment_length(period, cfg)
        .min(samples.len().next_power_of_two() / 2)
        .max(16);
    let mut frf = welch_frf(samples, period, n)?;
    let mut fit = fit_two_mass(&frf, cfg, 1.0 / period)?;
    if cfg.segment_len.is_some() {
        return Ok((frf, fit));
    }
    let segments = |n: usize| (samples.len().saturating_sub(n) / (n / 2)) + 1;
    loop {
        let bins_across =
            fit.params.xi() * fit.params.wn() / std::f64::consts::PI * n as f64 * period;
        if bins_across >= MIN_BINS_ACROSS || samples.len() < 2 * n || segments(2 * n) < MIN_SEGMENTS
        {
            break;
        }
        let longer = welch_frf(samples, period, 2 * n)?;
        match fit_two_mass(&longer, cfg, 1.0 / period) {
            Ok(f) => (frf, fit, n) = (longer, f, 2 * n),
            Err(_) => break,
        }
    }
    // The resolution allowance: what is left of a bias that falls as the square of the bin
    // width (Richardson: a quarter of it at the next finer), estimated from the fit with
    // half the segment length, `|θ(n) - θ(n/2)| / 3`, added to each σ.
    if n >= 512
        && let Ok(coarse) =
            welch_frf(samples, period, n / 2).and_then(|f| fit_two_mass(&f, cfg, 1.0 / period))
    {
        let p = &fit.params;
        let q = &coarse.params;
        let allow = |a: f64, b: f64| (a - b).abs() / 3.0;
        let s = &mut fit.std;
        s.wn_rad_s = s.wn_rad_s.hypot(allow(p.wn(), q.wn()));
        s.xi = s.xi.hypot(allow(p.xi(), q.xi()));
        s.m1_kg = s.m1_kg.hypot(allow(p.m1(), q.m1()));
        s.mu = s.mu.hypot(allow(p.mu(), q.mu()));
    }
    Ok((frf, fit))
}

/// Modal analysis behind the [`Identifier`] interface: keeps the last `window_s` of
/// samples and refits every `refit_s` of new data.
#[derive(Debug, Clone)]
pub struct ModalIdentifier {
    cfg: ModalConfig,
    period: f64,
    capacity: usize,
    refit_every: usize,
    buffer: VecDeque<Sample>,
    since_fit: usize,
    samples: u64,
    last: Option<ModalFit>,
    last_error: Option<ModalError>,
    last_split: Option<SplitCheck>,
    initial: ModalParams,
    t: f64,
}

impl ModalIdentifier {
    /// An identifier over the last `window_s` seconds, refitting every `refit_s`.
    pub fn new(
        cfg: ModalConfig,
        period_s: f64,
        window_s: f64,
        refit_s: f64,
        initial: ModalParams,
    ) -> Self {
        Self {
            capacity: ((window_s / period_s) as usize).max(segment_length(period_s, &cfg)),
            refit_every: ((refit_s / period_s) as usize).max(1),
            cfg,
            period: period_s,
            buffer: VecDeque::new(),
            since_fit: 0,
            samples: 0,
            last: None,
            last_error: None,
            last_split: None,
            initial,
            t: 0.0,
        }
    }

    /// Fits now on the buffered samples, and checks the fit over split windows.
    pub fn refit(&mut self) {
        self.since_fit = 0;
        let samples: Vec<Sample> = self.buffer.iter().copied().collect();
        let segment = segment_length(self.period, &self.cfg);
        match analyse(&samples, self.period, &self.cfg) {
            Ok((_, fit)) => {
                self.last = Some(fit);
                self.last_error = None;
                self.last_split = Some(split_check(&samples, self.period, segment, &self.cfg));
            }
            Err(e) => self.last_error = Some(e),
        }
    }

    /// The split-window check of the last fit, if any.
    pub fn split(&self) -> Option<&SplitCheck> {
        self.last_split.as_ref()
    }

    /// The last fit, if any.
    pub fn fit(&self) -> Option<&ModalFit> {
        self.last.as_ref()
    }

    /// Why the last attempt failed, if it did.
    pub fn error(&self) -> Option<&ModalError> {
        self.last_error.as_ref()
    }
}

impl Identifier for ModalIdentifier {
    fn update(&mut self, s: &Sample) {
        if !(s.t.is_finite()
            && s.u.is_finite()
            && s.f.is_finite()
            && s.ddy.is_some_and(f64::is_finite))
        {
            return;
        }
        if self.buffer.len() == self.capacity {
            self.buffer.pop_front();
        }
        self.buffer.push_back(*s);
        self.samples += 1;
        self.t = s.t;
        self.since_fit += 1;
        if self.since_fit >= self.refit_every {
            self.refit();
        }
    }

    fn estimate(&self) -> Estimate {
        let (params, std, status, excitation) = match (&self.last, &self.last_error) {
            (Some(fit), None) => {
                // A resonance that moved within the window: the fit is an average.
                let moved = self.last_split.as_ref().is_some_and(|c| !c.consistent);
                let status = if moved {
                    Status::Disturbed
                } else {
                    Status::Converged
                };
                (fit.params, fit.std, status, 1.0 - fit.fit_error)
            }
            (Some(fit), Some(_)) => (fit.params, fit.std, Status::InsufficientExcitation, 0.0),
            (None, Some(_)) => (
                self.initial,
                ParamStd::default(),
                Status::InsufficientExcitation,
                0.0,
            ),
            (None, None) => (self.initial, ParamStd::default(), Status::Converging, 0.0),
        };
        Estimate {
            t: self.t,
            samples: self.samples,
            status,
            params,
            std,
            figures: Figures {
                nis: self.last.map_or(f64::NAN, |f| f.fit_error),
                excitation,
                excitation_threshold: 0.0,
                tcp_force: false,
                resets: 0,
                second_mode_hz: self.last.and_then(|f| f.second_mode_hz),
                tracking_std: ParamStd::default(),
            },
        }
    }
}
