//! Excitation signals added to the force command, and the external TCP forces.

use super::scenario::{Excitation, TcpForce};
use std::f64::consts::PI;

/// Feedback taps (1-based, from the output end) of maximal-length shift registers,
/// orders 2..=31 (the classic table of primitive trinomials / pentanomials).
const TAPS: [&[u32]; 30] = [
    &[2, 1],
    &[3, 2],
    &[4, 3],
    &[5, 3],
    &[6, 5],
    &[7, 6],
    &[8, 6, 5, 4],
    &[9, 5],
    &[10, 7],
    &[11, 9],
    &[12, 6, 4, 1],
    &[13, 4, 3, 1],
    &[14, 5, 3, 1],
    &[15, 14],
    &[16, 15, 13, 4],
    &[17, 14],
    &[18, 11],
    &[19, 6, 2, 1],
    &[20, 17],
    &[21, 19],
    &[22, 21],
    &[23, 18],
    &[24, 23, 22, 17],
    &[25, 22],
    &[26, 6, 2, 1],
    &[27, 5, 2, 1],
    &[28, 25],
    &[29, 27],
    &[30, 6, 4, 1],
    &[31, 28],
];

/// A maximal-length linear feedback shift register (period `2^order - 1`).
#[derive(Debug, Clone)]
pub struct Lfsr {
    state: u32,
    mask: u32,
    taps: u32,
}

impl Lfsr {
    /// A register of `order` bits (2..=31), started from all ones.
    pub fn new(order: u32) -> Self {
        let taps = TAPS[(order - 2) as usize]
            .iter()
            .fold(0u32, |acc, &t| acc | 1 << (t - 1));
        let mask = if order == 32 {
            u32::MAX
        } else {
            (1u32 << order) - 1
        };
        Self {
            state: mask,
            mask,
            taps,
        }
    }

    /// The next bit.
    pub fn next_bit(&mut self) -> bool {
        let bit = (self.state & self.taps).count_ones() & 1;
        self.state = ((self.state << 1) | bit) & self.mask;
        bit == 1
    }
}

/// A running excitation signal, evaluated once per sample in order.
#[derive(Debug, Clone)]
pub(crate) enum ExcitationGen {
    Prbs {
        amplitude: f64,
        samples_per_bit: u64,
        start_k: u64,
        end_k: u64,
        lfsr: Lfsr,
        level: f64,
    },
    Sweep {
        amplitude: f64,
        f0: f64,
        f1: f64,
        start: f64,
        duration: f64,
        log: bool,
    },
    Multisine {
        start: f64,
        end: f64,
        lines: Vec<(f64, f64, f64)>, // (amplitude, omega, phase)
    },
}

impl ExcitationGen {
    pub(crate) fn new(e: &Excitation, period: f64) -> Self {
        let to_k = |t: f64| (t / period).round() as u64;
        match *e {
            Excitation::Prbs {
                amplitude_n,
                bit_period_s,
                order,
                start_s,
                duration_s,
            } => Self::Prbs {
                amplitude: amplitude_n,
                samples_per_bit: to_k(bit_period_s).max(1),
                start_k: to_k(start_s),
                end_k: duration_s.map_or(u64::MAX, |d| to_k(start_s + d)),
                lfsr: Lfsr::new(order),
                level: 0.0,
            },
            Excitation::Sweep {
                amplitude_n,
                f_start_hz,
                f_end_hz,
                start_s,
                duration_s,
                logarithmic,
            } => Self::Sweep {
                amplitude: amplitude_n,
                f0: f_start_hz,
                f1: f_end_hz,
                start: start_s,
                duration: duration_s,
                log: logarithmic && f_start_hz != f_end_hz,
            },
            Excitation::Multisine {
                rms_n,
                f_min_hz,
                f_max_hz,
                lines,
                start_s,
                duration_s,
            } => {
                let n = lines as usize;
                let amp = rms_n * (2.0 / n as f64).sqrt();
                let lines = (1..=n)
                    .map(|k| {
                        let f = if n == 1 {
                            f_min_hz
                        } else {
                            f_min_hz + (f_max_hz - f_min_hz) * (k - 1) as f64 / (n - 1) as f64
                        };
                        // Schroeder phases: a low crest factor for a flat spectrum.
                        let phase = -PI * (k * (k - 1)) as f64 / n as f64;
                        (amp, 2.0 * PI * f, phase)
                    })
                    .collect();
                Self::Multisine {
                    start: start_s,
                    end: duration_s.map_or(f64::INFINITY, |d| start_s + d),
                    lines,
                }
            }
        }
    }

    /// The value at sample `k` (time `t = k T`). Must be called with `k = 0, 1, 2, ...`.
    pub(crate) fn next(&mut self, k: u64, t: f64) -> f64 {
        match self {
            Self::Prbs {
                amplitude,
                samples_per_bit,
                start_k,
                end_k,
                lfsr,
                level,
            } => {
                if k < *start_k || k >= *end_k {
                    return 0.0;
                }
                if (k - *start_k).is_multiple_of(*samples_per_bit) {
                    *level = if lfsr.next_bit() {
                        *amplitude
                    } else {
                        -*amplitude
                    };
                }
                *level
            }
            Self::Sweep {
                amplitude,
                f0,
                f1,
                start,
                duration,
                log,
            } => {
                let tau = t - *start;
                if tau < 0.0 || tau >= *duration {
                    return 0.0;
                }
                let phase = if *log {
                    let r = (*f1 / *f0).ln() / *duration;
                    2.0 * PI * *f0 * ((r * tau).exp_m1() / r)
                } else {
                    2.0 * PI * (*f0 * tau + 0.5 * (*f1 - *f0) * tau * tau / *duration)
                };
                *amplitude * phase.sin()
            }
            Self::Multisine { start, end, lines } => {
                if t < *start || t >= *end {
                    return 0.0;
                }
                let tau = t - *start;
                lines
                    .iter()
                    .map(|&(a, w, ph)| a * (w * tau + ph).sin())
                    .sum()
            }
        }
    }
}

/// The sum of the external TCP forces at time `t` [N]. `broadband` holds the current
/// broadband value of each `Machining` force, in their order (see [`Broadband`]).
pub(crate) fn tcp_force(forces: &[TcpForce], t: f64, broadband: &[f64]) -> f64 {
    let mut p = 0.0;
    let mut machining = 0;
    for f in forces {
        p += match *f {
            TcpForce::Impact {
                t_s,
                peak_n,
                duration_s,
            } => {
                let tau = t - t_s;
                if (0.0..duration_s).contains(&tau) {
                    peak_n * (PI * tau / duration_s).sin()
                } else {
                    0.0
                }
            }
            TcpForce::Step { t_s, force_n } => {
                if t >= t_s {
                    force_n
                } else {
                    0.0
                }
            }
            TcpForce::Cutting {
                start_s,
                duration_s,
                mean_n,
                amplitude_n,
                frequency_hz,
            } => {
                let tau = t - start_s;
                if (0.0..duration_s).contains(&tau) {
                    mean_n + amplitude_n * (2.0 * PI * frequency_hz * tau).sin()
                } else {
                    0.0
                }
            }
            TcpForce::Machining {
                start_s,
                duration_s,
                ramp_s,
                mean_n,
                tooth_hz,
                harmonics_n,
                ..
            } => {
                let random = broadband.get(machining).copied().unwrap_or(0.0);
                machining += 1;
                let tau = t - start_s;
                if (0.0..duration_s).contains(&tau) {
                    let w = 2.0 * PI * tooth_hz * tau;
                    let teeth: f64 = harmonics_n
                        .iter()
                        .enumerate()
                        .map(|(h, a)| a * ((h + 1) as f64 * w).sin())
                        .sum();
                    engagement(tau, duration_s, ramp_s) * (mean_n + teeth + random)
                } else {
                    0.0
                }
            }
        };
    }
    p
}

/// The cutter's engagement at `tau` into a window of length `duration`: a raised cosine
/// from 0 to 1 over `ramp` at the start, 1, and back to 0 over `ramp` at the end.
fn engagement(tau: f64, duration: f64, ramp: f64) -> f64 {
    if ramp <= 0.0 {
        return 1.0;
    }
    let rise = |x: f64| 0.5 * (1.0 - (PI * x.clamp(0.0, 1.0)).cos());
    rise(tau / ramp) * rise((duration - tau) / ramp)
}

/// The broadband parts of the `Machining` forces: per force, white noise through the
/// exact discretisation of a first-order low-pass, `x+ = a x + sqrt(1 - a²) rms n`,
/// `a = exp(-2π f_c T)` (stationary RMS `rms`), one draw per sample.
#[derive(Debug, Clone)]
pub(crate) struct Broadband {
    /// `(a, sqrt(1 - a²) rms)` per `Machining` force.
    filters: Vec<(f64, f64)>,
    /// The current value of each (held over the sample).
    pub(crate) values: Vec<f64>,
}

impl Broadband {
    pub(crate) fn new(forces: &[TcpForce], period: f64) -> Self {
        let filters: Vec<(f64, f64)> = forces
            .iter()
            .filter_map(|f| match *f {
                TcpForce::Machining {
                    broadband_rms_n,
                    broadband_hz,
                    ..
                } => {
                    let a = (-2.0 * PI * broadband_hz * period).exp();
                    Some((a, (1.0 - a * a).sqrt() * broadband_rms_n))
                }
                _ => None,
            })
            .collect();
        let values = vec![0.0; filters.len()];
        Self { filters, values }
    }

    /// Whether there is nothing to draw.
    pub(crate) fn is_empty(&self) -> bool {
        self.filters.is_empty()
    }

    /// Advances every filter by one sample with the standard normal draws of `draw`.
    pub(crate) fn advance(&mut self, mut draw: impl FnMut() -> f64) {
        for (x, &(a, b)) in self.values.iter_mut().zip(&self.filters) {
            *x = a * *x + b * draw();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lfsr_is_maximal_length() {
        for order in 2..=16 {
            let mut r = Lfsr::new(order);
            let start = r.state;
            let mut period = 0u64;
            loop {
                r.next_bit();
                period += 1;
                if r.state == start {
                    break;
                }
                assert!(period < 1 << order, "order {order} does not cycle");
            }
            assert_eq!(period, (1u64 << order) - 1, "order {order}");
        }
    }

    #[test]
    fn prbs_is_balanced_and_holds_bits() {
        let e = Excitation::Prbs {
            amplitude_n: 10.0,
            bit_period_s: 3e-4,
            order: 10,
            start_s: 0.0,
            duration_s: None,
        };
        let mut g = ExcitationGen::new(&e, 1e-4);
        let v: Vec<f64> = (0..3 * 1023).map(|k| g.next(k, k as f64 * 1e-4)).collect();
        // One full period: 512 ones and 511 zeros, each held for three samples.
        let sum: f64 = v.iter().sum();
        assert!((sum - 30.0).abs() < 1e-9, "sum {sum}");
        assert!(v.chunks(3).all(|c| c[0] == c[1] && c[1] == c[2]));
    }

    #[test]
    fn multisine_has_the_requested_rms() {
        let e = Excitation::Multisine {
            rms_n: 5.0,
            f_min_hz: 10.0,
            f_max_hz: 100.0,
            lines: 10,
            start_s: 0.0,
            duration_s: None,
        };
        let mut g = ExcitationGen::new(&e, 1e-4);
        // Lines on a 10 Hz grid: 0.1 s is a whole period of the sum.
        let n = 1000;
        let ms: f64 = (0..n)
            .map(|k| g.next(k, k as f64 * 1e-4).powi(2))
            .sum::<f64>()
            / n as f64;
        assert!((ms.sqrt() - 5.0).abs() < 1e-9, "rms {}", ms.sqrt());
    }

    #[test]
    fn sweep_instantaneous_frequency() {
        for log in [false, true] {
            let e = Excitation::Sweep {
                amplitude_n: 1.0,
                f_start_hz: 10.0,
                f_end_hz: 100.0,
                start_s: 0.0,
                duration_s: 10.0,
                logarithmic: log,
            };
            let mut g = ExcitationGen::new(&e, 1e-5);
            // Zero crossings over the whole sweep: twice the number of cycles, which is
            // the integral of the instantaneous frequency.
            let v: Vec<f64> = (0..1_000_000).map(|k| g.next(k, k as f64 * 1e-5)).collect();
            let crossings = v.windows(2).filter(|w| w[0] * w[1] < 0.0).count() as f64;
            let cycles = if log {
                90.0 * 10.0 / 10f64.ln()
            } else {
                55.0 * 10.0
            };
            assert!(
                (crossings / 2.0 - cycles).abs() <= 1.0,
                "log={log}: {crossings}"
            );
        }
    }
}
