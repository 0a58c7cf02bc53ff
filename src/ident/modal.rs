//! Modal analysis (`docs/model.md` §9, the paper's first method): frequency responses
//! from a sweep or PRBS recording, and a least-squares fit of the two-mass transfer
//! functions giving all four parameters.
//!
//! 1. Welch averaging (Hann windows, 50 % overlap, FFT by rustfft) gives the H1 estimates
//!    `U/F = S_fu / S_ff` and `Y''/F = S_fa / S_ff` and their coherences.
//! 2. A linear least-squares fit (faer, column-pivoted QR) of
//!    `Y''/F = (b1 s + b0) / (M1 s² + c1 s + c0)` and
//!    `U''/F = (s² + b1 s + b0) / (M1 s² + c1 s + c0)`, linearised by multiplying out the
//!    denominator and re-weighted by it (Sanathanan–Koerner), over the bins where both
//!    coherences are high.
//! 3. Levenberg–Marquardt on `ln [wn, xi, M1, mu]` for the relative complex errors of both
//!    responses, which makes the five coefficients one consistent two-mass model; the
//!    parameter standard deviations come from its Jacobian.

use super::{Estimate, Figures, Identifier, ParamStd, Status};
use crate::model::ModalParams;
use crate::sample::Sample;
use faer::Mat;
use faer::prelude::SolveLstsq;
use nalgebra::{Complex, Matrix4, Vector4};
use rustfft::FftPlanner;
use std::collections::VecDeque;
use std::f64::consts::PI;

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

/// Frequency responses estimated by Welch's method.
#[derive(Debug, Clone, PartialEq)]
pub struct Frf {
    /// Bin frequencies [Hz].
    pub freq_hz: Vec<f64>,
    /// Slide receptance `U/F` [m/N].
    pub u_over_f: Vec<Complex<f64>>,
    /// TCP accelerance `Y''/F` [m/s²/N].
    pub ddy_over_f: Vec<Complex<f64>>,
    /// Coherence of `u` with `F`.
    pub coherence_u: Vec<f64>,
    /// Coherence of `y''` with `F`.
    pub coherence_ddy: Vec<f64>,
    /// Segments averaged.
    pub segments: usize,
}

/// The result of a two-mass fit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ModalFit {
    /// The parameters.
    pub params: ModalParams,
    /// Their standard deviations.
    pub std: ParamStd,
    /// RMS relative error of the fitted responses over the band (0: perfect).
    pub fit_error: f64,
    /// The band that was fitted [Hz].
    pub band_hz: (f64, f64),
    /// Bins used.
    pub bins: usize,
    /// A second resonance above the first that the two-mass model does not explain [Hz]:
    /// the peak of the measured over the fitted accelerance, when it is at least
    /// [`SECOND_MODE_RATIO`]. Found, the fit is repeated below it (the first mode's
    /// equivalent two-mass parameters).
    pub second_mode_hz: Option<f64>,
}

/// How far the measured accelerance must rise above the fitted two-mass one (a factor on
/// the magnitude) for a second mode to be named. Coherent bins of a clean two-mass axis
/// stay within about 20 % of the fit.
pub const SECOND_MODE_RATIO: f64 = 2.0;

/// Bins above the first resonance times this are searched for a second mode.
const SECOND_MODE_ABOVE: f64 = 1.5;

/// The bin frequency [rad/s] of the largest `|measured / fitted|` accelerance above
/// `SECOND_MODE_ABOVE` times the fitted resonance, when it reaches `SECOND_MODE_RATIO`.
fn second_mode(bins: &[Bin], p: &ModalParams) -> Option<f64> {
    let above = SECOND_MODE_ABOVE * p.resonance_rad_s();
    let (w, _) = bins
        .iter()
        .filter(|b| b.w > above)
        .map(|b| {
            (
                b.w,
                b.ga.norm() / p.ddy_over_f(b.w).norm().max(f64::MIN_POSITIVE),
            )
        })
        .filter(|(_, r)| *r >= SECOND_MODE_RATIO)
        .max_by(|a, b| a.1.total_cmp(&b.1))?;
    // The ratio peaks beside the mode (where the fitted response falls); the mode itself is
    // the peak of the measured accelerance near it.
    bins.iter()
        .filter(|b| (b.w / w - 1.0).abs() <= 0.15)
        .max_by(|a, b| a.ga.norm().total_cmp(&b.ga.norm()))
        .map(|b| b.w)
}

fn segment_length(period: f64, cfg: &ModalConfig) -> usize {
    cfg.segment_len.unwrap_or_else(|| {
        let n = (1.6 / period).max(256.0);
        1usize << (n.log2().round() as u32)
    })
}

/// Welch estimates of `U/F`, `Y''/F` and their coherences.
pub fn welch_frf(samples: &[Sample], period: f64, segment_len: usize) -> Result<Frf, ModalError> {
    let n = segment_len;
    if samples.len() < n || n < 16 {
        return Err(ModalError::TooShort {
            needed: n.max(16),
            got: samples.len(),
        });
    }
    if samples.iter().any(|s| s.ddy.is_none()) {
        return Err(ModalError::NoAccelerometer);
    }
    let fft = FftPlanner::<f64>::new().plan_fft_forward(n);
    let window: Vec<f64> = (0..n)
        .map(|i| 0.5 - 0.5 * (2.0 * PI * i as f64 / n as f64).cos())
        .collect();
    let bins = n / 2;
    let (mut sff, mut suu, mut saa) = (vec![0.0; bins], vec![0.0; bins], vec![0.0; bins]);
    let (mut sfu, mut sfa) = (
        vec![Complex::new(0.0, 0.0); bins],
        vec![Complex::new(0.0, 0.0); bins],
    );
    let hop = n / 2;
    let mut segments = 0;
    let mut start = 0;
    let mut buffers = [
        vec![Complex::new(0.0, 0.0); n],
        vec![Complex::new(0.0, 0.0); n],
        vec![Complex::new(0.0, 0.0); n],
    ];
    while start + n <= samples.len() {
        let seg = &samples[start..start + n];
        // Mean off the force and acceleration, a straight line off the position.
        let mean = |f: &dyn Fn(&Sample) -> f64| seg.iter().map(f).sum::<f64>() / n as f64;
        let (mf, ma) = (mean(&|s| s.f), mean(&|s| s.ddy.unwrap_or(0.0)));
        let (u0, u1) = (seg[0].u, seg[n - 1].u);
        for (i, s) in seg.iter().enumerate() {
            let trend = u0 + (u1 - u0) * i as f64 / (n - 1) as f64;
            buffers[0][i] = Complex::new((s.f - mf) * window[i], 0.0);
            buffers[1][i] = Complex::new((s.u - trend) * window[i], 0.0);
            buffers[2][i] = Complex::new((s.ddy.unwrap_or(0.0) - ma) * window[i], 0.0);
        }
        for b in &mut buffers {
            fft.process(b);
        }
        for k in 1..bins {
            let (f, u, a) = (buffers[0][k], buffers[1][k], buffers[2][k]);
            sff[k] += f.norm_sqr();
            suu[k] += u.norm_sqr();
            saa[k] += a.norm_sqr();
            sfu[k] += f.conj() * u;
            sfa[k] += f.conj() * a;
        }
        segments += 1;
        start += hop;
    }
    let df = 1.0 / (n as f64 * period);
    let ratio = |s: Complex<f64>, d: f64| {
        if d > 0.0 {
            s / d
        } else {
            Complex::new(0.0, 0.0)
        }
    };
    let coherence = |s: Complex<f64>, a: f64, b: f64| {
        if a > 0.0 && b > 0.0 {
            s.norm_sqr() / (a * b)
        } else {
            0.0
        }
    };
    Ok(Frf {
        freq_hz: (1..bins).map(|k| k as f64 * df).collect(),
        u_over_f: (1..bins).map(|k| ratio(sfu[k], sff[k])).collect(),
        ddy_over_f: (1..bins).map(|k| ratio(sfa[k], sff[k])).collect(),
        coherence_u: (1..bins)
            .map(|k| coherence(sfu[k], sff[k], suu[k]))
            .collect(),
        coherence_ddy: (1..bins)
            .map(|k| coherence(sfa[k], sff[k], saa[k]))
            .collect(),
        segments,
    })
}

/// One bin of the fit: `jw`, the two measured responses (`Y''/F` and `U''/F`), a weight.
#[derive(Debug, Clone, Copy)]
struct Bin {
    w: f64,
    ga: Complex<f64>,
    gu: Complex<f64>,
    weight: f64,
}

/// Fits the two-mass model to the frequency responses.
pub fn fit_two_mass(
    frf: &Frf,
    cfg: &ModalConfig,
    sample_rate_hz: f64,
) -> Result<ModalFit, ModalError> {
    let (lo, hi) = cfg.band_hz.unwrap_or((2.0, 0.25 * sample_rate_hz));
    let bins: Vec<Bin> = (0..frf.freq_hz.len())
        .filter(|&i| {
            let f = frf.freq_hz[i];
            f >= lo
                && f <= hi
                && frf.coherence_u[i] >= cfg.min_coherence
                && frf.coherence_ddy[i] >= cfg.min_coherence
        })
        .map(|i| {
            let w = 2.0 * PI * frf.freq_hz[i];
            Bin {
                w,
                ga: frf.ddy_over_f[i],
                gu: frf.u_over_f[i] * (-w * w),
                weight: (frf.coherence_u[i] * frf.coherence_ddy[i]).sqrt(),
            }
        })
        .collect();
    if bins.len() < 8 {
        return Err(ModalError::NoBand {
            bins: bins.len(),
            min_coherence: cfg.min_coherence,
        });
    }
    let first = linear_fit(&bins)?;
    let (mut params, mut jtj, mut rss) = refine(&bins, first);
    // A second mode in the band: named, and the first mode fitted again below it (up to
    // 0.6 times its frequency, where its own response has not risen yet).
    let second = second_mode(&bins, &params);
    let mut bins = bins;
    if let Some(w2) = second {
        let below: Vec<Bin> = bins.iter().copied().filter(|b| b.w < 0.6 * w2).collect();
        if below.len() >= 8
            && let Ok(start) = linear_fit(&below)
        {
            (params, jtj, rss) = refine(&below, start);
            bins = below;
        }
    }
    // The flexible mode must be in the data: the anti-resonance (wn) and the resonance
    // (wn sqrt(1 + mu)) inside the coherent band. Outside it, wn and mu are extrapolations
    // of a curve that never bends there (a sweep that stops short of the resonance).
    let (band_lo, band_hi) = (bins[0].w, bins[bins.len() - 1].w);
    let (wa, wr) = (params.antiresonance_rad_s(), params.resonance_rad_s());
    if wa < band_lo || wr > band_hi {
        return Err(ModalError::ModeOutsideBand {
            antiresonance_hz: wa / (2.0 * PI),
            resonance_hz: wr / (2.0 * PI),
            lo_hz: band_lo / (2.0 * PI),
            hi_hz: band_hi / (2.0 * PI),
        });
    }
    let n_res = (4 * bins.len()) as f64;
    // Hann-windowed bins at 50 % overlap are correlated over about two neighbours.
    let sigma2 = 2.0 * rss / (n_res - 4.0).max(1.0);
    let cov = jtj.try_inverse().ok_or(ModalError::NotTwoMass(
        "the fit's information matrix is singular",
    ))? * sigma2;
    let rel: Vec<f64> = (0..4).map(|i| cov[(i, i)].max(0.0).sqrt()).collect();
    let fit_error = (rss / (2.0 * bins.len() as f64)).sqrt();
    Ok(ModalFit {
        params,
        std: ParamStd {
            wn_rad_s: params.wn() * rel[0],
            xi: params.xi() * rel[1],
            m1_kg: params.m1() * rel[2],
            mu: params.mu() * rel[3],
        },
        fit_error,
        band_hz: (bins[0].w / (2.0 * PI), bins[bins.len() - 1].w / (2.0 * PI)),
        bins: bins.len(),
        second_mode_hz: second.map(|w| w / (2.0 * PI)),
    })
}

/// The linearised fit with Sanathanan–Koerner re-weighting; `p = [M1, c1, c0, b1, b0]`.
fn linear_fit(bins: &[Bin]) -> Result<ModalParams, ModalError> {
    let mut den_weight: Vec<f64> = bins.iter().map(|b| 1.0 / (b.w * b.w)).collect();
    let mut p = [0.0; 5];
    for _ in 0..8 {
        let rows = 4 * bins.len();
        let mut a = Mat::<f64>::zeros(rows, 5);
        let mut y = Mat::<f64>::zeros(rows, 1);
        for (i, b) in bins.iter().enumerate() {
            let s = Complex::new(0.0, b.w);
            for (k, (g, rhs)) in [(b.ga, Complex::new(0.0, 0.0)), (b.gu, s * s)]
                .into_iter()
                .enumerate()
            {
                // g (M1 s² + c1 s + c0) - (b1 s + b0) = rhs, each side weighted by
                // weight / (|g| |D_prev|).
                let scale = b.weight * den_weight[i] / g.norm().max(f64::MIN_POSITIVE);
                let cols = [g * s * s, g * s, g, -s, Complex::new(-1.0, 0.0)];
                let r = 4 * i + 2 * k;
                for (j, c) in cols.iter().enumerate() {
                    a[(r, j)] = c.re * scale;
                    a[(r + 1, j)] = c.im * scale;
                }
                y[(r, 0)] = rhs.re * scale;
                y[(r + 1, 0)] = rhs.im * scale;
            }
        }
        // Column scaling for conditioning.
        let norms: Vec<f64> = (0..5)
            .map(|j| {
                (0..rows)
                    .map(|i| a[(i, j)] * a[(i, j)])
                    .sum::<f64>()
                    .sqrt()
                    .max(f64::MIN_POSITIVE)
            })
            .collect();
        for j in 0..5 {
            for i in 0..rows {
                a[(i, j)] /= norms[j];
            }
        }
        let x = a.col_piv_qr().solve_lstsq(&y);
        for j in 0..5 {
            p[j] = x[(j, 0)] / norms[j];
        }
        if p.iter().any(|v| !v.is_finite()) {
            return Err(ModalError::NotTwoMass("singular least-squares problem"));
        }
        for (i, b) in bins.iter().enumerate() {
            let s = Complex::new(0.0, b.w);
            let d = s * s * p[0] + s * p[1] + p[2];
            den_weight[i] = 1.0 / d.norm().max(f64::MIN_POSITIVE);
        }
    }
    let [m1, _c1, c0, b1, b0] = p;
    if !(m1 > 0.0 && b0 > 0.0 && b1 > 0.0 && c0 > m1 * b0) {
        return Err(ModalError::NotTwoMass(
            "coefficients not those of two masses on a damped spring",
        ));
    }
    let wn = b0.sqrt();
    let mu = c0 / (m1 * b0) - 1.0;
    ModalParams::new(wn, (b1 / (2.0 * wn)).min(0.99), m1, mu)
        .map_err(|_| ModalError::NotTwoMass("non-physical parameters"))
}

/// Weighted relative residuals of both responses for `q = ln [wn, xi, M1, mu]`.
fn residuals(bins: &[Bin], q: &Vector4<f64>, out: &mut Vec<f64>) -> bool {
    out.clear();
    let Ok(p) = ModalParams::new(q[0].exp(), q[1].exp().min(0.99), q[2].exp(), q[3].exp()) else {
        return false;
    };
    for b in bins {
        let ma = p.ddy_over_f(b.w);
        let mu = p.u_over_f(b.w) * (-b.w * b.w);
        for (m, g) in [(ma, b.ga), (mu, b.gu)] {
            let r = (m - g) * (b.weight / g.norm().max(f64::MIN_POSITIVE));
            out.push(r.re);
            out.push(r.im);
        }
    }
    true
}

/// Levenberg–Marquardt from `start`; returns the parameters, `JᵀJ` and the residual sum of
/// squares.
fn refine(bins: &[Bin], start: ModalParams) -> (ModalParams, Matrix4<f64>, f64) {
    let mut q = Vector4::new(
        start.wn().ln(),
        start.xi().ln(),
        start.m1().ln(),
        start.mu().ln(),
    );
    let mut r = Vec::new();
    residuals(bins, &q, &mut r);
    let mut rss: f64 = r.iter().map(|v| v * v).sum();
    let mut lambda = 1e-3;
    let mut jtj = Matrix4::zeros();
    let mut rp = Vec::new();
    for _ in 0..50 {
        // Numerical Jacobian (central differences).
        let m = r.len();
        let mut jac = vec![[0.0; 4]; m];
        for k in 0..4 {
            let h = 1e-6;
            let (mut qp, mut qm) = (q, q);
            qp[k] += h;
            qm[k] -= h;
            let mut rm = Vec::new();
            if !(residuals(bins, &qp, &mut rp) && residuals(bins, &qm, &mut rm)) {
                break;
            }
            for i in 0..m {
                jac[i][k] = (rp[i] - rm[i]) / (2.0 * h);
            }
        }
        let mut jtr = Vector4::zeros();
        jtj = Matrix4::zeros();
        for i in 0..m {
            for a in 0..4 {
                jtr[a] += jac[i][a] * r[i];
                for b in 0..4 {
                    jtj[(a, b)] += jac[i][a] * jac[i][b];
                }
            }
        }
        let mut improved = false;
        for _ in 0..10 {
            let mut damped = jtj;
            for a in 0..4 {
                damped[(a, a)] *= 1.0 + lambda;
            }
            let Some(step) = damped.lu().solve(&(-jtr)) else {
                break;
            };
            let trial = q + step;
            if residuals(bins, &trial, &mut rp) {
                let trial_rss: f64 = rp.iter().map(|v| v * v).sum();
                if trial_rss < rss {
                    let converged = (rss - trial_rss) <= 1e-12 * rss;
                    q = trial;
                    std::mem::swap(&mut r, &mut rp);
                    rss = trial_rss;
                    lambda = (lambda / 3.0).max(1e-9);
                    improved = !converged;
                    break;
                }
            }
            lambda *= 4.0;
        }
        if !improved {
            break;
        }
    }
    let p =
        ModalParams::new(q[0].exp(), q[1].exp().min(0.99), q[2].exp(), q[3].exp()).unwrap_or(start);
    (p, jtj, rss)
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
            initial,
            t: 0.0,
        }
    }

    /// Fits now on the buffered samples.
    pub fn refit(&mut self) {
        self.since_fit = 0;
        let samples: Vec<Sample> = self.buffer.iter().copied().collect();
        let result = welch_frf(
            &samples,
            self.period,
            segment_length(self.period, &self.cfg),
        )
        .and_then(|frf| fit_two_mass(&frf, &self.cfg, 1.0 / self.period));
        match result {
            Ok(fit) => {
                self.last = Some(fit);
                self.last_error = None;
            }
            Err(e) => self.last_error = Some(e),
        }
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
            (Some(fit), None) => (fit.params, fit.std, Status::Converged, 1.0 - fit.fit_error),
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
                resets: 0,
            },
        }
    }
}
