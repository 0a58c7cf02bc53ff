//! Split-window consistency of a modal fit: one fit of a whole recording is an average, and
//! over a moving resonance (a slide traversing its travel) a confident wrong one. The
//! recording is cut into consecutive windows, each fitted alone, and their `wn` compared
//! with their standard deviations: a resonance that moved makes them disagree beyond their
//! uncertainty.
//!
//! The windows are [`WINDOW_SEGMENTS`] Welch segments long (seven averages with the 50 %
//! overlap), as many as the recording holds, so that a resonance that moves and comes back
//! (a slide going to and fro) is seen as well as one that drifts; a recording too short
//! for two of them is cut into its two halves (each at least [`MIN_HALF_SEGMENTS`]
//! segments), and one too short for that is not checked (`windows` empty, `reason` says
//! so).

use super::{ModalConfig, ModalError, ModalFit, fit_two_mass, welch_frf};
use crate::sample::Sample;

/// Welch segments per window.
pub const WINDOW_SEGMENTS: usize = 4;

/// Welch segments in each half, at least, for the two-halves check.
pub const MIN_HALF_SEGMENTS: usize = 2;

/// The normal quantile of the χ² threshold: a consistent recording is called inconsistent
/// with probability 0.1 % (one-sided), if the standard deviations are honest.
pub const Z_THRESHOLD: f64 = 3.09;

/// One window of the check.
#[derive(Debug, Clone, PartialEq)]
pub struct WindowFit {
    /// First sample's time [s].
    pub t_start: f64,
    /// Last sample's time [s].
    pub t_end: f64,
    /// Its own fit, or why there is none.
    pub fit: Result<ModalFit, ModalError>,
}

/// The outcome of the split-window check.
#[derive(Debug, Clone, PartialEq)]
pub struct SplitCheck {
    /// The windows, in time order (empty: the recording is too short to check).
    pub windows: Vec<WindowFit>,
    /// `Σ ((wn_k - wn̄) / σ_k)²` over the windows that fitted, `wn̄` their weighted mean
    /// (`NaN` with fewer than two fits).
    pub chi2: f64,
    /// The χ² that a consistent recording exceeds with probability 0.1 % (`NaN` with fewer
    /// than two fits).
    pub threshold: f64,
    /// Whether the windows agree within their uncertainty (also `true` when nothing could
    /// be compared: see `reason`).
    pub consistent: bool,
    /// What the check found, in words, when it is not a plain agreement.
    pub reason: Option<String>,
}

impl SplitCheck {
    /// Whether at least two windows fitted, so that the comparison was made.
    pub fn checked(&self) -> bool {
        self.fitted().count() >= 2
    }

    /// The windows that fitted.
    pub fn fitted(&self) -> impl Iterator<Item = (&WindowFit, &ModalFit)> {
        self.windows
            .iter()
            .filter_map(|w| w.fit.as_ref().ok().map(|f| (w, f)))
    }
}

/// The χ² quantile for `dof` degrees of freedom at the normal quantile `z`
/// (Wilson–Hilferty).
fn chi2_quantile(dof: f64, z: f64) -> f64 {
    let a = 2.0 / (9.0 * dof);
    dof * (1.0 - a + z * a.sqrt()).powi(3)
}

/// Cuts `samples` into windows of [`WINDOW_SEGMENTS`] segments of `segment_len` (or two
/// halves), fits each and compares their `wn`.
pub fn split_check(
    samples: &[Sample],
    period: f64,
    segment_len: usize,
    cfg: &ModalConfig,
) -> SplitCheck {
    let window = WINDOW_SEGMENTS * segment_len;
    let count = if samples.len() >= 2 * window {
        samples.len() / window
    } else if samples.len() >= 2 * MIN_HALF_SEGMENTS * segment_len {
        2
    } else {
        return SplitCheck {
            windows: vec![],
            chi2: f64::NAN,
            threshold: f64::NAN,
            consistent: true,
            reason: Some(format!(
                "not checked: {:.1} s is too short to fit two halves of {} segments of {:.2} s",
                samples.len() as f64 * period,
                MIN_HALF_SEGMENTS,
                segment_len as f64 * period
            )),
        };
    };
    let len = samples.len() / count;
    let windows: Vec<WindowFit> = (0..count)
        .map(|k| {
            let part = &samples[k * len..(k + 1) * len];
            WindowFit {
                t_start: part[0].t,
                t_end: part[len - 1].t,
                fit: welch_frf(part, period, segment_len)
                    .and_then(|frf| fit_two_mass(&frf, cfg, 1.0 / period)),
            }
        })
        .collect();
    let fits: Vec<(f64, f64)> = windows
        .iter()
        .filter_map(|w| w.fit.as_ref().ok())
        .map(|f| (f.params.wn(), f.std.wn_rad_s))
        .filter(|(_, s)| *s > 0.0 && s.is_finite())
        .collect();
    let failed = count - fits.len();
    if fits.len() < 2 {
        return SplitCheck {
            windows,
            chi2: f64::NAN,
            threshold: f64::NAN,
            consistent: true,
            reason: Some(format!(
                "not checked: only {} of {count} windows could be fitted alone",
                fits.len()
            )),
        };
    }
    let weight: f64 = fits.iter().map(|(_, s)| s.powi(-2)).sum();
    let mean = fits.iter().map(|(w, s)| w / (s * s)).sum::<f64>() / weight;
    let chi2: f64 = fits.iter().map(|(w, s)| ((w - mean) / s).powi(2)).sum();
    let threshold = chi2_quantile((fits.len() - 1) as f64, Z_THRESHOLD);
    let consistent = chi2 <= threshold;
    let hz = |w: f64| w / std::f64::consts::TAU;
    let lo = fits.iter().map(|f| f.0).fold(f64::INFINITY, f64::min);
    let hi = fits.iter().map(|f| f.0).fold(f64::NEG_INFINITY, f64::max);
    let dropped = if failed > 0 {
        format!("; {failed} of {count} windows could not be fitted alone")
    } else {
        String::new()
    };
    let reason = if consistent {
        (failed > 0).then(|| dropped.trim_start_matches("; ").to_string())
    } else {
        Some(format!(
            "the resonance moved: wn / 2π {:.1} to {:.1} Hz over {} windows of {:.1} s \
             (chi2 {chi2:.1} against {threshold:.1} for agreement within their standard \
             deviations){dropped}; the fit of the whole recording is an average of a moving \
             resonance: fit a stretch where the slide is parked, or track it with ekf or rls",
            hz(lo),
            hz(hi),
            fits.len(),
            len as f64 * period
        ))
    };
    SplitCheck {
        windows,
        chi2,
        threshold,
        consistent,
        reason,
    }
}
