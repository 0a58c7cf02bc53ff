//! The two-mass fit of the frequency responses: a linear Sanathanan–Koerner fit, then
//! Levenberg–Marquardt on the logarithms of the parameters against the responses as the
//! Hann window sees them (the model smeared by the window's leakage, `docs/model.md` §9.2),
//! and a second mode named where the measured accelerance rises above the fitted one.

use super::{Frf, ModalConfig, ModalError};
use crate::ident::ParamStd;
use crate::model::ModalParams;
use nalgebra::{Complex, DMatrix, DVector, Matrix4, Vector4};
use std::f64::consts::PI;

/// Singular values of the linearised fit's column-scaled matrix below this are taken as
/// zero.
const SINGULAR: f64 = 1e-12;
/// Iterations the decomposition may take (it takes a few tens on a 5-column matrix; a
/// bound, so that no input can make it loop).
const MAX_SVD_ITERATIONS: usize = 10_000;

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
/// `above` times the fitted resonance, when it reaches `ratio`.
/// `bins` are the coherent bins in the band: `(w, measured y''/F)`. Also the online watch's
/// rule ([`crate::ident::band::SecondModeWatch`]).
pub(crate) fn second_mode_among(
    bins: &[(f64, Complex<f64>)],
    p: &ModalParams,
    (ratio, above): (f64, f64),
) -> Option<f64> {
    let above = above * p.resonance_rad_s();
    let (w, _) = bins
        .iter()
        .filter(|b| b.0 > above)
        .map(|&(w, ga)| (w, ga.norm() / p.ddy_over_f(w).norm().max(f64::MIN_POSITIVE)))
        .filter(|(_, r)| *r >= ratio)
        .max_by(|a, b| a.1.total_cmp(&b.1))?;
    // The ratio peaks beside the mode (where the fitted response falls); the mode itself is
    // the peak of the measured accelerance near it.
    bins.iter()
        .filter(|b| (b.0 / w - 1.0).abs() <= 0.15)
        .max_by(|a, b| a.1.norm().total_cmp(&b.1.norm()))
        .map(|b| b.0)
}

fn second_mode(bins: &[Bin], p: &ModalParams) -> Option<f64> {
    let pairs: Vec<(f64, Complex<f64>)> = bins.iter().map(|b| (b.w, b.ga)).collect();
    second_mode_among(&pairs, p, (SECOND_MODE_RATIO, SECOND_MODE_ABOVE))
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
    // The leakage model reaches `LEAKAGE_BINS` either side of a bin: the bins that close to
    // DC (where the rigid receptance is infinite and the segments' mean and line were taken
    // off) are not fitted.
    let df = frf
        .freq_hz
        .get(1)
        .zip(frf.freq_hz.first())
        .map_or(0.0, |(b, a)| b - a);
    let lo = lo.max((LEAKAGE_BINS + 1.0) * df);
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
    let leakage = Leakage::hann(2.0 * PI * (frf.freq_hz[1] - frf.freq_hz[0]));
    let first = linear_fit(&bins)?;
    let (mut params, mut jtj, mut rss) = refine(&bins, first, &leakage);
    // A second mode in the band: named, and the first mode fitted again below it (up to
    // 0.6 times its frequency, where its own response has not risen yet).
    let second = second_mode(&bins, &params);
    let mut bins = bins;
    if let Some(w2) = second {
        let below: Vec<Bin> = bins.iter().copied().filter(|b| b.w < 0.6 * w2).collect();
        if below.len() >= 8
            && let Ok(start) = linear_fit(&below)
        {
            (params, jtj, rss) = refine(&below, start, &leakage);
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
    let inv = jtj
        .try_inverse()
        .filter(|m| m.iter().all(|v| v.is_finite()))
        .ok_or(ModalError::NotTwoMass(
            "the fit's information matrix is singular",
        ))?;
    let omega = long_run_scores(&bins, &params, &leakage).ok_or(ModalError::NotTwoMass(
        "the fit's residuals cannot be evaluated at its parameters",
    ))?;
    let cov = inv * omega * inv;
    if (0..4).any(|i| !(cov[(i, i)].is_finite() && cov[(i, i)] > 0.0)) {
        return Err(ModalError::NotTwoMass(
            "the fit's covariance is not positive",
        ));
    }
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
        let mut a = DMatrix::<f64>::zeros(rows, 5);
        let mut y = DVector::<f64>::zeros(rows);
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
                y[r] = rhs.re * scale;
                y[r + 1] = rhs.im * scale;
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
        // Least squares through the singular value decomposition: the columns have unit
        // norm, so a singular value under `SINGULAR` is a direction the bins do not fix
        // (left out: the minimum-norm solution, which the checks below then judge).
        if !(a.iter().all(|v| v.is_finite()) && y.iter().all(|v| v.is_finite())) {
            return Err(ModalError::NotTwoMass("non-finite least-squares problem"));
        }
        let x = a
            .try_svd(true, true, f64::EPSILON, MAX_SVD_ITERATIONS)
            .and_then(|svd| svd.solve(&y, SINGULAR).ok())
            .ok_or(ModalError::NotTwoMass("singular least-squares problem"))?;
        for j in 0..5 {
            p[j] = x[j] / norms[j];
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

/// What a Hann-windowed estimate of a response is on average: for a stationary input whose
/// spectrum is smooth over a few bins, the true response convolved with the window's power
/// spectrum, `E[H1(w_k)] = Σ_j c_j H(w_k + δ_j)`. Fitting the model itself instead
/// broadened the resonance: the damping came out up to 4.6 % high where the half-power
/// band spans two bins (a 20 Hz mode, ξ 0.03, 1.6 s segments), ten times its stated σ.
struct Leakage {
    /// `(δ_j [rad/s], c_j)`, the `c_j` summing to 1.
    taps: Vec<(f64, f64)>,
}

impl Leakage {
    /// Taps every 1/8 bin over ±[`LEAKAGE_BINS`] bins of width `dw` [rad/s] (the power
    /// beyond is under 10⁻⁴ of the whole): `|W(δ)|²` with `W(δ) = sinc(δ) / (1 - δ²)`, the
    /// Hann window's transform (δ in bins).
    fn hann(dw: f64) -> Self {
        let w = |d: f64| {
            if (d.abs() - 1.0).abs() < 1e-9 {
                0.5
            } else if d == 0.0 {
                1.0
            } else {
                (PI * d).sin() / (PI * d) / (1.0 - d * d)
            }
        };
        let reach = (8.0 * LEAKAGE_BINS) as i32;
        let mut taps: Vec<(f64, f64)> = (-reach..=reach)
            .map(|j| {
                let d = j as f64 / 8.0;
                (d * dw, w(d) * w(d))
            })
            .collect();
        let sum: f64 = taps.iter().map(|t| t.1).sum();
        taps.iter_mut().for_each(|t| t.1 /= sum);
        Self { taps }
    }

    /// The two responses at `w` as the window sees them: `(Y''/F, U''/F)`.
    fn responses(&self, p: &ModalParams, w: f64) -> (Complex<f64>, Complex<f64>) {
        let mut a = Complex::new(0.0, 0.0);
        let mut u = Complex::new(0.0, 0.0);
        for &(d, c) in &self.taps {
            a += p.ddy_over_f(w + d) * c;
            u += p.u_over_f(w + d) * c;
        }
        // The measured `U''/F` is the measured `U/F` times `-w²` at the bin's centre.
        (a, u * (-w * w))
    }
}

/// How far either side of a bin the leakage model reaches [bins].
const LEAKAGE_BINS: f64 = 3.0;

/// Weighted relative residuals of both responses for `q = ln [wn, xi, M1, mu]` (false
/// where the parameters are not physical or a residual is not finite).
fn residuals(bins: &[Bin], q: &Vector4<f64>, leakage: &Leakage, out: &mut Vec<f64>) -> bool {
    out.clear();
    let Ok(p) = ModalParams::new(q[0].exp(), q[1].exp().min(0.99), q[2].exp(), q[3].exp()) else {
        return false;
    };
    for b in bins {
        let (ma, mu) = leakage.responses(&p, b.w);
        for (m, g) in [(ma, b.ga), (mu, b.gu)] {
            let r = (m - g) * (b.weight / g.norm().max(f64::MIN_POSITIVE));
            out.push(r.re);
            out.push(r.im);
        }
    }
    out.iter().all(|v| v.is_finite())
}

/// The long-run covariance of the fit's scores `Σ_i g_i`, `g_i = J_iᵀ r_i` the four-vector
/// of bin `i` at `p`: Newey–West with Bartlett weights over [`HAC_LAG_FRACTION`] of the
/// bins. The residuals of neighbouring bins are correlated (the Hann window and 50 %
/// overlap make the estimates of neighbours share data, and a misfit such as a bias of the
/// estimator bends the residuals over tens of bins); `σ² (JᵀJ)⁻¹` with white residuals had
/// the truth of `M1` and `xi` within ±2σ in 6 and 10 of 20 draws. The sandwich
/// `(JᵀJ)⁻¹ Ω (JᵀJ)⁻¹` states what such residuals can move.
fn long_run_scores(bins: &[Bin], p: &ModalParams, leakage: &Leakage) -> Option<Matrix4<f64>> {
    let q = Vector4::new(p.wn().ln(), p.xi().ln(), p.m1().ln(), p.mu().ln());
    let (mut r, mut rp, mut rm) = (Vec::new(), Vec::new(), Vec::new());
    if !residuals(bins, &q, leakage, &mut r) {
        return None;
    }
    let mut g = vec![Vector4::<f64>::zeros(); bins.len()];
    let h = 1e-6;
    for k in 0..4 {
        let (mut qp, mut qm) = (q, q);
        qp[k] += h;
        qm[k] -= h;
        if !(residuals(bins, &qp, leakage, &mut rp) && residuals(bins, &qm, leakage, &mut rm)) {
            return None;
        }
        for (i, gi) in g.iter_mut().enumerate() {
            gi[k] = (4 * i..4 * i + 4)
                .map(|e| (rp[e] - rm[e]) / (2.0 * h) * r[e])
                .sum();
        }
    }
    let lags = ((bins.len() as f64 * HAC_LAG_FRACTION) as usize).max(2);
    let mut omega = Matrix4::zeros();
    for l in 0..=lags.min(bins.len() - 1) {
        let w = 1.0 - l as f64 / (lags + 1) as f64;
        let mut c = Matrix4::zeros();
        for i in l..bins.len() {
            c += g[i] * g[i - l].transpose();
        }
        omega += if l == 0 { c } else { (c + c.transpose()) * w };
    }
    Some(omega)
}

/// The Newey–West bandwidth as a share of the fitted bins.
const HAC_LAG_FRACTION: f64 = 0.1;

/// Levenberg–Marquardt from `start`; returns the parameters, `JᵀJ` and the residual sum of
/// squares.
fn refine(bins: &[Bin], start: ModalParams, leakage: &Leakage) -> (ModalParams, Matrix4<f64>, f64) {
    let mut q = Vector4::new(
        start.wn().ln(),
        start.xi().ln(),
        start.m1().ln(),
        start.mu().ln(),
    );
    let mut r = Vec::new();
    residuals(bins, &q, leakage, &mut r);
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
            if !(residuals(bins, &qp, leakage, &mut rp) && residuals(bins, &qm, leakage, &mut rm)) {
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
            if residuals(bins, &trial, leakage, &mut rp) {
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
