//! Welch's H1 estimates of the slide receptance and the TCP accelerance, with coherences.

use super::ModalError;
use crate::sample::Sample;
use nalgebra::Complex;
use rustfft::FftPlanner;
use std::f64::consts::PI;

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
    /// Samples per segment.
    pub segment_len: usize,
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
        segment_len: n,
    })
}
