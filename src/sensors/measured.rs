//! The sensor figures read off a recording, for a user who does not state them
//! (`docs/model.md` §1.5): the accelerometer's white-noise floor and the linear scale's
//! quantisation step.
//!
//! - *Accelerometer*: the fourth difference of the readings, `Δ⁴a[k]`, is a high-pass
//!   whose gain at the frequencies an axis moves at is `(2 sin(π f T))⁴` (4·10⁻⁷ at 40 Hz
//!   and 10 kHz), while white noise of variance `σ²` comes through with variance `70 σ²`.
//!   `σ = median|Δ⁴a| / (0.6745 √70)`, the median so that the few samples around an
//!   impact or a gap do not count. It measures everything white above the axis's band:
//!   the sensor's noise and, under a cut, the process's broadband vibration; so it is
//!   taken over windows of 0.2 s (at 10 kHz) and the quieter ones stand (the median of
//!   the windows within 1.25 times the tenth percentile): a cut over part of a recording
//!   does not raise it.
//! - *Scale*: a quantised scale moves in whole steps `q`. The step is the largest `q`
//!   (the smallest non-zero first or second difference of the readings, or it divided by
//!   2, 3 or 4) of which nearly every non-zero increment is a whole multiple. A scale whose increments have no such lattice
//!   (interpolated, noisy, or re-sampled) gets the white-noise equivalent `√12 σ` of the
//!   fourth difference of its readings instead.
//! - *Motor force*: the fourth difference of the force, less what the slide's motion
//!   explains of it (a least-squares fit on seven neighbouring sixth differences of the
//!   scale, per window, where that leaves less than the difference itself; the quieter
//!   windows standing as above), read by its median as the accelerometer's. At 10 kHz a drive's force is smooth between samples and the figure
//!   is the sensor's (1.21 N for 1 N under a 50 N PRBS; white noise alone reads within a
//!   few per cent). Where the force itself is rough from sample to sample and the scale
//!   too coarse to show it (a 1 kHz drive under a PRBS of two-sample bits, a 50 nm scale:
//!   6.6 N for 1 N), it reads high: taken as an upper bound.

use crate::sample::Sample;

/// What a recording says about its sensors; `None` where it cannot say (too few samples,
/// no accelerometer, a scale that never moved).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measured {
    /// The accelerometer's noise, standard deviation per sample [m/s²].
    pub acc_noise_m_s2: Option<f64>,
    /// The scale's resolution (its step, or the step whose quantisation noise equals the
    /// readings' white noise) [m].
    pub scale_resolution_m: Option<f64>,
    /// Whether the scale's increments lie on a lattice (a quantised scale).
    pub scale_quantised: bool,
    /// The motor force's noise, standard deviation per sample [N] (high where the force
    /// is rough from sample to sample: module doc).
    pub force_noise_n: Option<f64>,
}

/// The smallest accelerometer noise read [m/s²]: below it a recording is smoother than
/// a sensor (interpolated, or written by a model), and a filter would take it for exact.
pub const ACC_NOISE_FLOOR_M_S2: f64 = 1e-4;
/// The smallest scale step read [m], for the same reason.
pub const SCALE_STEP_FLOOR_M: f64 = 1e-9;
/// The largest scale step read [m]: beyond it an increment is a jump, not a step.
const MAX_SCALE_STEP_M: f64 = 1e-4;
/// The smallest force noise read [N].
pub const FORCE_NOISE_FLOOR_N: f64 = 1e-3;
/// Fewest samples the figures are read from.
const MIN_SAMPLES: usize = 200;
/// Share of the non-zero increments that must be whole multiples of the step.
const LATTICE_SHARE: f64 = 0.95;
/// How near a whole multiple an increment must be, in steps.
const LATTICE_TOLERANCE: f64 = 0.05;
/// Samples per window of [`quiet_floor`].
const WINDOW: usize = 2000;
/// Which quantile of the windows' floors [`quiet_floor`] takes.
const QUIET_SHARE: f64 = 0.1;
/// How far above the quiet quantile a window still counts as quiet.
const QUIET_SPREAD: f64 = 1.25;
/// `0.6745 √70`: the median of `|Δ⁴n|` for unit white noise `n`.
const MAD_D4: f64 = 0.674_489_750_196_081_7 * 8.366_600_265_340_756;

/// Reads the sensor figures off `samples` (in time order).
pub fn measure(samples: &[Sample]) -> Measured {
    let acc: Vec<f64> = samples.iter().filter_map(|s| s.ddy).collect();
    let acc_noise_m_s2 = (acc.len() == samples.len())
        .then(|| quiet_floor(&acc))
        .flatten();
    let u: Vec<f64> = samples.iter().map(|s| s.u).collect();
    let (scale_resolution_m, scale_quantised) = match lattice_step(&u) {
        Some(q) => (Some(q), true),
        None => (white_floor(&u).map(|s| s * 12f64.sqrt()), false),
    };
    let f: Vec<f64> = samples.iter().map(|s| s.f).collect();
    Measured {
        acc_noise_m_s2: acc_noise_m_s2.map(|a| a.max(ACC_NOISE_FLOOR_M_S2)),
        scale_resolution_m: scale_resolution_m.map(|q| q.max(SCALE_STEP_FLOOR_M)),
        scale_quantised,
        force_noise_n: force_floor(&f, &u).map(|n| n.max(FORCE_NOISE_FLOOR_N)),
    }
}

/// Neighbouring sixth differences of the scale the force's fourth difference is fitted on.
const FORCE_LAGS: usize = 7;

/// The force's white floor less what the slide's motion explains of it: per window, the
/// median `|r| / (0.6745 √70)` of `r = Δ⁴f - X b`, `X` the scale's sixth differences at
/// the same centre and three samples either side, `b` by least squares; the quieter
/// windows as [`quiet_floor`].
fn force_floor(f: &[f64], u: &[f64]) -> Option<f64> {
    let n = f.len().min(u.len());
    if n < MIN_SAMPLES + 16 {
        return None;
    }
    // y[k]: centred at k + 2; x[k]: centred at k + 3, so x[k - 1] is y[k]'s centre.
    let y: Vec<f64> = f[..n]
        .windows(5)
        .map(|w| w[4] - 4.0 * w[3] + 6.0 * w[2] - 4.0 * w[1] + w[0])
        .collect();
    let x: Vec<f64> = u[..n]
        .windows(7)
        .map(|w| w[6] - 6.0 * w[5] + 15.0 * w[4] - 20.0 * w[3] + 15.0 * w[2] - 6.0 * w[1] + w[0])
        .collect();
    // y[k] with x[k - 4 ..= k + 2]: k from 4 while k + 2 < x.len().
    let ks: Vec<usize> = (4..x.len().saturating_sub(2)).collect();
    let window = WINDOW.min(ks.len() / 4).max(MIN_SAMPLES);
    let mut floors: Vec<f64> = ks
        .chunks_exact(window)
        .filter_map(|chunk| fitted_floor(chunk, &y, &x))
        .collect();
    if floors.is_empty() {
        return white_floor(f);
    }
    floors.sort_by(f64::total_cmp);
    let quiet = floors[((floors.len() - 1) as f64 * QUIET_SHARE) as usize];
    let near = floors.partition_point(|&v| v <= QUIET_SPREAD * quiet);
    let s = floors[(near - 1) / 2];
    // The readings' own rounding is not noise.
    (s.is_finite() && s > rounding(&f[..n]).unwrap_or(0.0)).then_some(s)
}

/// What the readings' own rounding gives: their typical size (the median of the finite
/// ones, so that a few extreme readings, 1e300, do not make the rest look exact) times
/// 1e-13; `None` without a finite reading.
fn rounding(x: &[f64]) -> Option<f64> {
    let mut size: Vec<f64> = x
        .iter()
        .map(|v| v.abs())
        .filter(|v| v.is_finite())
        .collect();
    let half = size.len() / 2;
    (!size.is_empty()).then(|| *size.select_nth_unstable_by(half, f64::total_cmp).1 * 1e-13)
}

/// One window's floor of [`force_floor`].
fn fitted_floor(ks: &[usize], y: &[f64], x: &[f64]) -> Option<f64> {
    use nalgebra::{SMatrix, SVector};
    // A window with a reading that overflows its differences says nothing; the others do.
    if ks
        .iter()
        .any(|&k| !y[k].is_finite() || !x[k - 4..=k + 2].iter().all(|v| v.is_finite()))
    {
        return None;
    }
    let row = |k: usize| -> SVector<f64, FORCE_LAGS> { SVector::from_fn(|j, _| x[k + j - 4]) };
    // Columns scaled to unit size: a scale's sixth differences are some 1e-8 m.
    let mut scale = SVector::<f64, FORCE_LAGS>::zeros();
    for &k in ks {
        scale += row(k).map(|v| v * v);
    }
    let scale = scale.map(|v| {
        let r = (v / ks.len() as f64).sqrt();
        if r > 0.0 && r.is_finite() {
            1.0 / r
        } else {
            0.0
        }
    });
    let mut ata = SMatrix::<f64, FORCE_LAGS, FORCE_LAGS>::identity() * 1e-9;
    let mut aty = SVector::<f64, FORCE_LAGS>::zeros();
    for &k in ks {
        let r = row(k).component_mul(&scale);
        ata += r * r.transpose();
        aty += r * y[k];
    }
    let b = nalgebra::Cholesky::new(ata)
        .map(|c| c.solve(&aty))
        .filter(|b| b.iter().all(|v| v.is_finite()))
        .unwrap_or_else(SVector::zeros);
    let mut r: Vec<f64> = ks
        .iter()
        .map(|&k| (y[k] - row(k).component_mul(&scale).dot(&b)).abs())
        .collect();
    let mid = r.len() / 2;
    let fitted = *r.select_nth_unstable_by(mid, f64::total_cmp).1 / MAD_D4;
    // A fit to a few steps of the force adds the scale's noise everywhere: the plain
    // floor where it is lower.
    let mut plain: Vec<f64> = ks.iter().map(|&k| y[k].abs()).collect();
    let plain = *plain.select_nth_unstable_by(mid, f64::total_cmp).1 / MAD_D4;
    let m = fitted.min(plain);
    m.is_finite().then_some(m)
}

/// The white floor of the quieter windows: the [`QUIET_SHARE`] quantile of
/// [`white_floor`] over windows of [`WINDOW`] samples (fewer where the recording is short:
/// at least four windows). A process that adds broadband vibration to part of a recording
/// (a cut) does not raise it; one that runs throughout does.
fn quiet_floor(x: &[f64]) -> Option<f64> {
    let window = WINDOW.min(x.len() / 4).max(MIN_SAMPLES);
    let mut floors: Vec<f64> = x.chunks_exact(window).filter_map(white_floor).collect();
    if floors.is_empty() {
        return white_floor(x);
    }
    floors.sort_by(f64::total_cmp);
    // The quantile of a stationary floor's windows is low by their scatter (5 % at 2000
    // samples): the median of the windows near it stands.
    let quiet = floors[((floors.len() - 1) as f64 * QUIET_SHARE) as usize];
    let near = floors.partition_point(|&f| f <= QUIET_SPREAD * quiet);
    Some(floors[(near - 1) / 2])
}

/// `median|Δ⁴x| / (0.6745 √70)`; `None` below [`MIN_SAMPLES`] or where it is not a
/// positive finite number.
fn white_floor(x: &[f64]) -> Option<f64> {
    if x.len() < MIN_SAMPLES {
        return None;
    }
    let mut d4: Vec<f64> = x
        .windows(5)
        .map(|w| (w[4] - 4.0 * w[3] + 6.0 * w[2] - 4.0 * w[1] + w[0]).abs())
        .filter(|d| d.is_finite())
        .collect();
    if d4.len() < MIN_SAMPLES {
        return None;
    }
    let mid = d4.len() / 2;
    let (_, m, _) = d4.select_nth_unstable_by(mid, f64::total_cmp);
    let s = *m / MAD_D4;
    // The readings' own rounding is not noise.
    (s.is_finite() && s > rounding(x).unwrap_or(0.0)).then_some(s)
}

/// The scale's step, if its non-zero increments lie on a lattice.
fn lattice_step(u: &[f64]) -> Option<f64> {
    // Increments below what the readings' own rounding gives are not moves (readings of
    // at least 1 mm in size).
    let eps = rounding(u)?.max(1e-16);
    let steps: Vec<f64> = u
        .windows(2)
        .map(|w| (w[1] - w[0]).abs())
        .filter(|d| d.is_finite() && *d > eps)
        .collect();
    // A reading that stays exactly put over most of its samples and moves now and then
    // is a quantised scale whatever the number of moves (a parked slide whose motion is
    // about one step: seen with a 0.8 µm step under a PRBS, read as nothing, the default
    // 5 nm stood and the RLS said `converged` with `M1` 2.4 % low at 76σ).
    // At least a few moves, and no step a scale has (a glitch or a repositioning jump in
    // a reading that is otherwise still is no step).
    let sitting = steps.len() * 2 < u.len().saturating_sub(1);
    if steps.len() < 3 || u.len() < MIN_SAMPLES || (steps.len() < MIN_SAMPLES / 2 && !sitting) {
        return None;
    }
    // A slide that travels may never move by a single step between two samples; the
    // changes of its increments (whole steps too) are small where its speed is steady.
    let smallest = u
        .windows(3)
        .map(|w| (w[2] - 2.0 * w[1] + w[0]).abs())
        .chain(steps.iter().copied())
        .filter(|d| d.is_finite() && *d > eps)
        .fold(f64::INFINITY, f64::min);
    if !(smallest <= MAX_SCALE_STEP_M) {
        return None;
    }
    (1..=4).map(|k| smallest / k as f64).find(|&q| {
        let on = steps
            .iter()
            .filter(|&&d| {
                let r = d / q;
                (r - r.round()).abs() < LATTICE_TOLERANCE
            })
            .count();
        // And the increments are not all one multiple: a ramp written without noise (a
        // commanded position) has every increment the same, and no step to read; a reading
        // that sits between its moves is no ramp.
        let first = (steps[0] / q).round();
        let varied = sitting || steps.iter().any(|&d| (d / q).round() != first);
        varied && on as f64 >= LATTICE_SHARE * steps.len() as f64
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A deterministic uniform in [-1, 1) (splitmix64), so the test needs no crate.
    fn noise(n: usize, seed: u64) -> Vec<f64> {
        let mut x = seed;
        (0..n)
            .map(|_| {
                x = x.wrapping_add(0x9e37_79b9_7f4a_7c15);
                let mut z = x;
                z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
                z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
                z ^= z >> 31;
                (z >> 11) as f64 / (1u64 << 52) as f64 - 1.0
            })
            .collect()
    }

    fn gaussian(n: usize, seed: u64) -> Vec<f64> {
        // Sum of 12 uniforms on [-1, 1): variance 12 / 3 = 4, so halve it.
        let parts: Vec<Vec<f64>> = (0..12).map(|k| noise(n, seed * 1000 + k)).collect();
        (0..n)
            .map(|i| parts.iter().map(|p| p[i]).sum::<f64>() / 2.0)
            .collect()
    }

    fn recording(u: &[f64], ddy: &[f64]) -> Vec<Sample> {
        u.iter()
            .zip(ddy)
            .enumerate()
            .map(|(k, (&u, &a))| Sample {
                t: k as f64 * 1e-4,
                u,
                f: 0.0,
                ddy: Some(a),
                y: None,
            })
            .collect()
    }

    #[test]
    fn white_noise_under_a_slow_signal_is_read_within_three_percent() {
        let n = 50_000;
        let w = gaussian(n, 7);
        for sigma in [0.01, 0.1, 1.0] {
            // A 40 Hz oscillation of 20 m/s² and a step: neither is noise.
            let ddy: Vec<f64> = (0..n)
                .map(|k| {
                    let t = k as f64 * 1e-4;
                    20.0 * (2.0 * std::f64::consts::PI * 40.0 * t).sin()
                        + if k > n / 2 { 5.0 } else { 0.0 }
                        + sigma * w[k]
                })
                .collect();
            let u = vec![0.4; n];
            let m = measure(&recording(&u, &ddy));
            let got = m.acc_noise_m_s2.unwrap();
            assert!((got / sigma - 1.0).abs() < 0.03, "σ {sigma}: read {got}");
        }
    }

    #[test]
    fn broadband_vibration_over_part_of_a_recording_does_not_count() {
        let n = 100_000;
        let w = gaussian(n, 11);
        // Sensor noise 0.1 throughout, and from a fifth of the way on a process adding
        // white vibration of 0.3.
        let ddy: Vec<f64> = (0..n)
            .map(|k| {
                0.1 * w[k]
                    + if k > n / 5 {
                        0.3 * w[(k * 7919) % n]
                    } else {
                        0.0
                    }
            })
            .collect();
        let m = measure(&recording(&vec![0.4; n], &ddy));
        let got = m.acc_noise_m_s2.unwrap();
        assert!((got / 0.1 - 1.0).abs() < 0.03, "read {got}");
    }

    #[test]
    fn a_quantised_scale_gives_its_step_moving_or_parked() {
        let n = 20_000;
        let w = gaussian(n, 3);
        for q in [5e-9, 5e-8, 1e-6] {
            // Parked: micro-motion of a few steps; travelling: 0.1 m/s, many steps each.
            for v in [0.0, 0.1] {
                let u: Vec<f64> = (0..n)
                    .map(|k| {
                        let x = 0.4 + v * k as f64 * 1e-4 + 3.0 * q * w[k];
                        (x / q).round() * q
                    })
                    .collect();
                let m = measure(&recording(&u, &vec![0.0; n]));
                let got = m.scale_resolution_m.unwrap();
                assert!(m.scale_quantised, "q {q}, v {v}");
                assert!((got / q - 1.0).abs() < 1e-3, "q {q}, v {v}: read {got}");
            }
        }
    }

    #[test]
    fn a_scale_that_moves_now_and_then_gives_its_step() {
        let n = 20_000;
        // A parked slide whose micro-motion is about a step of 0.8 µm: a few dozen moves.
        let q = 8e-7;
        let u: Vec<f64> = (0..n)
            .map(|k| {
                let x = 0.4 + 0.3 * q + 0.25 * q * (k as f64 * 0.003).sin();
                (x / q).round() * q
            })
            .collect();
        let moves = u.windows(2).filter(|w| w[1] != w[0]).count();
        assert!(moves > 2 && moves < MIN_SAMPLES / 2, "{moves} moves");
        let m = measure(&recording(&u, &vec![0.0; n]));
        assert!(m.scale_quantised, "{m:?}");
        let got = m.scale_resolution_m.unwrap();
        assert!((got / q - 1.0).abs() < 1e-6, "read {got}");
    }

    #[test]
    fn a_scale_without_steps_gets_the_step_its_noise_is_worth() {
        let n = 20_000;
        let w = gaussian(n, 5);
        let sigma = 1e-7;
        let u: Vec<f64> = (0..n).map(|k| 0.4 + sigma * w[k]).collect();
        let m = measure(&recording(&u, &vec![0.0; n]));
        assert!(!m.scale_quantised);
        let got = m.scale_resolution_m.unwrap() / 12f64.sqrt();
        assert!((got / sigma - 1.0).abs() < 0.05, "read σ {got}");
    }

    #[test]
    fn a_noiseless_ramp_has_no_step_and_nothing_reads_finer_than_a_sensor() {
        let n = 5000;
        // A commanded position (every increment the same) and a smooth model output.
        let u: Vec<f64> = (0..n).map(|k| 0.1 + 1e-5 * k as f64).collect();
        let ddy: Vec<f64> = (0..n).map(|k| (k as f64 * 1e-3).sin()).collect();
        let m = measure(&recording(&u, &ddy));
        // No step and no noise to read: nothing said (the default stands).
        assert!(!m.scale_quantised);
        assert_eq!(m.scale_resolution_m, None, "{m:?}");
        assert_eq!(m.acc_noise_m_s2, Some(ACC_NOISE_FLOOR_M_S2), "{m:?}");
    }

    #[test]
    fn a_few_extreme_readings_do_not_make_a_step() {
        let n = 20_000;
        let w = gaussian(n, 19);
        let q = 5e-9;
        let mut u: Vec<f64> = (0..n)
            .map(|k| ((0.4 + 3.0 * q * w[k]) / q).round() * q)
            .collect();
        for k in [1000, 1001, 7000, 15_000] {
            u[k] = if k % 2 == 0 { 1e300 } else { -1e300 };
        }
        let m = measure(&recording(&u, &vec![0.0; n]));
        let got = m.scale_resolution_m.unwrap();
        assert!((got / q - 1.0).abs() < 1e-3, "read {got}");
    }

    #[test]
    fn one_extreme_reading_does_not_silence_the_floor() {
        let n = 20_000;
        let w = gaussian(n, 13);
        let mut ddy: Vec<f64> = w.iter().map(|x| 0.1 * x).collect();
        ddy[500] = 1e300;
        let m = measure(&recording(&vec![0.4; n], &ddy));
        let got = m.acc_noise_m_s2.unwrap();
        assert!((got / 0.1 - 1.0).abs() < 0.05, "read {got}");
    }

    /// A force of ±50 N bits of `bit` samples through a first-order lag of `tau` samples,
    /// white noise `sigma` on its readings; the slide a free 50 kg mass read by a scale of
    /// step `q` (0: exact).
    fn drive(n: usize, bit: usize, tau: f64, sigma: f64, q: f64, dt: f64) -> Vec<Sample> {
        let w = gaussian(n, 17);
        let bits = noise(n / bit + 1, 23);
        let (mut f, mut v, mut x) = (0.0, 0.0, 0.4);
        (0..n)
            .map(|k| {
                let cmd = if bits[k / bit] > 0.0 { 50.0 } else { -50.0 };
                f += (cmd - f) * (1.0 - (-1.0 / tau).exp());
                v += f / 50.0 * dt;
                x += v * dt;
                Sample {
                    t: k as f64 * dt,
                    u: if q > 0.0 { (x / q).round() * q } else { x },
                    f: f + sigma * w[k],
                    ddy: Some(0.0),
                    y: None,
                }
            })
            .collect()
    }

    #[test]
    fn a_smooth_force_s_noise_is_read_high_by_a_quarter_at_most() {
        // 10 kHz, 1 ms bits, a 0.2 ms current loop, a 5 nm scale: the loop's response to
        // each bit's edge shows in the fourth difference for a few samples (a sixth of
        // them), and the median reads 23 % high at 1 N, 3.9 % at 10 N.
        for (sigma, within) in [(1.0, 0.25), (10.0, 0.05)] {
            let m = measure(&drive(50_000, 10, 2.0, sigma, 5e-9, 1e-4));
            let got = m.force_noise_n.unwrap();
            assert!(
                got >= sigma && got <= (1.0 + within) * sigma,
                "σ {sigma}: read {got}"
            );
        }
        // No noise at all: little is read (the bits' edges are not noise).
        let got = measure(&drive(50_000, 10, 2.0, 0.0, 5e-9, 1e-4))
            .force_noise_n
            .unwrap();
        assert!(got < 0.2, "read {got}");
    }

    #[test]
    fn a_rough_force_the_slide_follows_is_mostly_not_read_as_noise() {
        // 1 kHz, a new bit every sample, no current loop to speak of, a 1 nm scale: the
        // force's fourth difference is some 100 N, the slide's motion explains it.
        let rec = drive(20_000, 1, 0.05, 1.0, 1e-9, 1e-3);
        let got = measure(&rec).force_noise_n.unwrap();
        let f: Vec<f64> = rec.iter().map(|s| s.f).collect();
        let plain = white_floor(&f).unwrap();
        assert!(plain > 20.0, "plain floor {plain}");
        assert!(got < 3.0, "read {got}");
        // Read high, never low: a bound.
        assert!(got >= 0.9, "read {got}");
    }

    #[test]
    fn too_little_or_no_accelerometer_says_nothing() {
        let short = recording(&[0.0; 50], &[0.0; 50]);
        assert_eq!(measure(&short).acc_noise_m_s2, None);
        let mut rec = recording(&vec![0.4; 1000], &vec![0.1; 1000]);
        rec[10].ddy = None;
        let m = measure(&rec);
        assert_eq!(m.acc_noise_m_s2, None);
        // A scale that never moves has no step to read.
        assert_eq!(m.scale_resolution_m, None);
    }
}
