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

/// Window of the regression of the logarithms on the slide's position [s].
pub const LAG_WINDOW_S: f64 = 2.0;

/// Travel (standard deviation of the position over the window) below which the
/// parameters' rate is taken from time, not from position [m].
pub const MIN_TRAVEL_M: f64 = 2e-3;

/// The lag of a tracking filter behind parameters that move (`docs/model.md` §13.1).
///
/// A filter whose memory for a parameter is `τ` follows it like a first-order lag,
/// `e' = ṙ - e/τ` while it learns and `e' = ṙ` while it is held (no excitation, a reversal,
/// a disturbance), `ṙ` the parameter's own rate. The estimate's rate is a poor stand-in for
/// `ṙ` exactly where it matters: at a reversal the resonance turns at once while the
/// estimate turns a memory later, and a held estimate does not move at all while the
/// truth goes on. On a slide whose resonance follows its position the rate is instead the
/// slope of the estimate against the position (a regression over the last
/// [`LAG_WINDOW_S`] of learning) times the slide's velocity; on a slide that stays put,
/// `τ` times the estimate's own trend ([`Trend`]), which for a first-order follower is its lag. Before: at the end of every `traverse` draw the EKF's
/// `wn` was 0.6-3 % low with |error|/σ up to 4.9.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct TrackingLag {
    /// The last point: time, position, logarithms.
    from: Option<(f64, f64, [f64; 4])>,
    /// Exponentially weighted moments of the learning points: weight, means of the
    /// position and of the logarithms, `Σ w (u - ū)²`, `Σ w (u - ū)(y - ȳ)`.
    weight: f64,
    mean_u: f64,
    mean_y: [f64; 4],
    s_uu: f64,
    s_uy: [f64; 4],
    /// Time learning since the last point [s] (the rest of the interval was held).
    learning_s: f64,
    /// The signed lags of the logarithms (estimate below the truth: positive).
    lag: [f64; 4],
    /// Whether the slide travelled enough over the window for the rate to come from it.
    by_travel: bool,
}

impl TrackingLag {
    /// Counts one sample's interval `dt`, learning or held (what is not counted as
    /// learning between two points was held: a gap, a sample skipped).
    pub fn step(&mut self, dt: f64, learning: bool) {
        if learning {
            self.learning_s += dt;
        }
    }

    /// Takes a point at time `t`: the slide at `u`, the logarithms `logs`, the estimate's
    /// own trend `time_rate` and the filter's memories `memory_s` (0: the parameter is not
    /// tracked, no lag).
    pub fn follow(
        &mut self,
        t: f64,
        u: f64,
        logs: [f64; 4],
        time_rate: [f64; 4],
        memory_s: [f64; 4],
    ) {
        let Some((t0, u0, _)) = self.from else {
            self.from = Some((t, u, logs));
            return;
        };
        let dt = t - t0;
        if dt <= 0.0 {
            return;
        }
        let learning = self.learning_s.min(dt);
        let held = dt - learning;
        self.learning_s = 0.0;
        if learning > held {
            let a = (dt / LAG_WINDOW_S).min(1.0);
            self.weight += a * (1.0 - self.weight);
            let w = a / self.weight.max(f64::MIN_POSITIVE);
            let du = u - self.mean_u;
            self.mean_u += w * du;
            self.s_uu = (1.0 - a) * self.s_uu + a * (1.0 - w) * du * du;
            for i in 0..4 {
                let dy = logs[i] - self.mean_y[i];
                self.mean_y[i] += w * dy;
                self.s_uy[i] = (1.0 - a) * self.s_uy[i] + a * (1.0 - w) * du * dy;
            }
        }
        let travel = (self.s_uu / self.weight.max(f64::MIN_POSITIVE)).sqrt();
        let v = (u - u0) / dt;
        self.by_travel = travel >= MIN_TRAVEL_M;
        for i in 0..4 {
            let tau = memory_s[i];
            self.lag[i] = if tau <= 0.0 || !tau.is_finite() {
                0.0
            } else if self.by_travel {
                // The truth's rate from the map; held, the truth moves on; learning, the
                // first-order lag.
                let rate = self.s_uy[i] / self.s_uu * v;
                let moved = self.lag[i] + rate * held;
                let k = (-learning / tau).exp();
                moved * k + rate * tau * (1.0 - k)
            } else {
                time_rate[i] * tau
            };
        }
        self.from = Some((t, u, logs));
    }

    /// Forgets the regression on position (its points, its moments) where the estimate
    /// jumped (a reset, a roll-back, new regressors), keeping the lag: a jump is no slope.
    pub fn restart_regression(&mut self) {
        *self = Self {
            lag: self.lag,
            ..Self::default()
        };
    }

    /// The lags' magnitudes (relative, as the logarithms'), for the filter's memories now
    /// `memory_s`: on a slide that stays put, a first-order follower's lag, its memory times
    /// the estimate's own trend `time_rate`.
    pub fn allowance(&self, time_rate: [f64; 4], memory_s: [f64; 4]) -> [f64; 4] {
        if self.by_travel {
            self.lag.map(f64::abs)
        } else {
            std::array::from_fn(|i| (time_rate[i] * memory_s[i]).abs())
        }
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

    /// A parameter linear in the slide's position, `ln r = 0.5 u`, the slide going out at
    /// 0.1 m/s and back, followed by a first-order filter of memory `τ` = 0.2 s (integrated
    /// here at 1 ms) that is held for 0.3 s on the way out: the allowance is the
    /// follower's actual error within 10 % of the lag once the regression has the slope,
    /// through the reversal and the hold; with the estimate's rate instead (the `Trend`), it
    /// was near zero while held.
    #[test]
    fn the_lag_follows_a_reversal_and_grows_while_held() {
        let (tau, dt, slope) = (0.2, 1e-3, 0.5);
        let mut lag = TrackingLag::default();
        let mut trend = Trend::default();
        let mut est = 0.0;
        let (mut worst, mut held_err, mut old_worst) = (0.0f64, 0.0f64, 0.0f64);
        for k in 0..=6000 {
            let t = k as f64 * dt;
            // Out for 3 s, back for 3 s.
            let u = if t < 3.0 { 0.1 * t } else { 0.6 - 0.1 * t };
            let truth = slope * u;
            let held = (2.4..2.7).contains(&t);
            if !held {
                est += dt / tau * (truth - est);
            }
            lag.step(dt, !held);
            let logs = [est, 0.0, 0.0, 0.0];
            let due = trend.due(t);
            trend.follow(t, logs);
            if due {
                lag.follow(t, u, logs, trend.rate(), [tau, 0.0, 0.0, 0.0]);
                if t >= 2.0 {
                    let got = lag.allowance(trend.rate(), [tau, 0.0, 0.0, 0.0])[0];
                    let err = (truth - est).abs();
                    worst = worst.max((got - err).abs());
                    if held {
                        held_err = held_err.max(err);
                        // The estimate's own rate says nothing of it.
                        let by_time = (trend.rate()[0] * tau).abs();
                        old_worst = old_worst.max(err - by_time);
                    }
                }
            }
        }
        let ramp_lag = slope * 0.1 * tau;
        assert!(
            worst < 0.1 * ramp_lag,
            "allowance off by {worst} against a lag of {ramp_lag}"
        );
        // Held, the error grew beyond the ramp's lag: the allowance followed it.
        assert!(held_err > 1.2 * ramp_lag, "{held_err}");
        assert!(
            old_worst > ramp_lag,
            "the trend's allowance short by {old_worst}"
        );
    }
}
