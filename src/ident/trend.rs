//! How fast an identifier's parameters move: the rate of change of their logarithms,
//! sampled every [`TREND_STEP_S`] and averaged over [`TREND_WINDOW_S`]. An identifier lags
//! a moving parameter by about its memory times this rate; the EKF and the RLS add that lag
//! to the σ they state (`docs/model.md` §13.1).

/// Interval between two points of the trend [s].
pub const TREND_STEP_S: f64 = 0.1;
/// Averaging window of the trend [s].
pub const TREND_WINDOW_S: f64 = 1.0;

/// The trend of four log-parameters `[ln wn, ln xi, ln M1, ln mu]`.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Trend {
    /// The time and the logarithms at the last point.
    from: Option<(f64, [f64; 4])>,
    /// The averaged rates [1/s].
    rate: [f64; 4],
}

impl Trend {
    /// Takes the logarithms `now` at time `t` (a point every `TREND_STEP_S`).
    pub fn follow(&mut self, t: f64, now: [f64; 4]) {
        match self.from {
            None => self.from = Some((t, now)),
            Some((t0, from)) if t - t0 >= TREND_STEP_S => {
                let dt = t - t0;
                let w = (dt / TREND_WINDOW_S).min(1.0);
                for i in 0..4 {
                    self.rate[i] += w * ((now[i] - from[i]) / dt - self.rate[i]);
                }
                self.from = Some((t, now));
            }
            Some(_) => {}
        }
    }

    /// Whether [`Self::follow`] at time `t` would take a point (callers that must compute
    /// the logarithms first can skip the other samples).
    pub fn due(&self, t: f64) -> bool {
        self.from.is_none_or(|(t0, _)| t - t0 >= TREND_STEP_S)
    }

    /// The rates of change of the logarithms [1/s].
    pub fn rate(&self) -> [f64; 4] {
        self.rate
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_steady_ramp_gives_its_rate_and_a_constant_none() {
        let mut ramp = Trend::default();
        let mut still = Trend::default();
        for k in 0..=300 {
            let t = k as f64 * 0.01;
            ramp.follow(t, [0.05 * t, 0.0, -0.02 * t, 1.0]);
            still.follow(t, [1.0, 2.0, 3.0, 4.0]);
        }
        let r = ramp.rate();
        // After 3 s of a 1 s average the rate is within exp(-3) of the ramp's.
        assert!((r[0] - 0.05).abs() < 0.05 * 0.06, "{r:?}");
        assert!((r[2] + 0.02).abs() < 0.02 * 0.06, "{r:?}");
        assert_eq!(r[1], 0.0);
        assert_eq!(still.rate(), [0.0; 4]);
    }
}
