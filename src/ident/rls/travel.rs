//! Whether the slide has travelled, and whether it is slow after travel: the force
//! balance's gate (`docs/model.md` §8.4, §8.7). Friction through a stop or a reversal
//! (stick, pre-sliding, break-away) is in no model here, so once the slide has travelled
//! the force balance waits while it is slow.

/// Averaging window of the slide's travel speed [s], which tells a stop after travel
/// within tens of milliseconds.
const SPEED_WINDOW_S: f64 = 0.03;
/// The corner of the low-pass that decides whether the slide has travelled at all [Hz]:
/// the EKF's (`EkfConfig::disturbance_bandwidth_hz`'s default). The 0.03 s window passes
/// a 5 Hz oscillation at 0.73: a parked axis under a sweep's first seconds (100 N at 5 Hz,
/// some 20 mm/s) read as travel, and the force balance then waited at every zero crossing
/// of its velocity for the rest of the run (`docs/model.md` §8.7).
const TRAVEL_HZ: f64 = 2.0;

/// The slide's travel as the RLS sees it, one sample at a time.
#[derive(Debug, Clone, Copy)]
pub(super) struct Travel {
    /// The slide's velocity low-passed over [`SPEED_WINDOW_S`] [m/s].
    speed_m_s: f64,
    /// The slide's velocity through a critically damped low-pass at [`TRAVEL_HZ`] (two
    /// first-order stages) [m/s]: what decides that the slide has travelled.
    travelled_m_s: [f64; 2],
    /// Each stage's gain per sample, `1 - exp(-2π TRAVEL_HZ T)`.
    beta: f64,
    /// The slide has travelled faster than the gate.
    pub(super) moved: bool,
    /// The slide was slow after travel at the last sample stepped.
    pub(super) stuck: bool,
}

impl Travel {
    /// At rest, for samples `period` [s] apart.
    pub(super) fn new(period: f64) -> Self {
        Self {
            speed_m_s: 0.0,
            travelled_m_s: [0.0; 2],
            beta: -(-2.0 * std::f64::consts::PI * TRAVEL_HZ * period).exp_m1(),
            moved: false,
            stuck: false,
        }
    }

    /// Forgets what it saw (a restart: whatever looked like travel may have been an
    /// extreme reading).
    pub(super) fn reset(&mut self) {
        *self = Self {
            beta: self.beta,
            ..Self::new(0.0)
        };
    }

    /// One sample of the slide's velocity `v` [m/s], `period` after the last, against the
    /// speed `gate` [m/s]: whether the slide is slow after travel, by its travel speed (a
    /// stop) or by its own (a reversal's zero crossing).
    pub(super) fn step(&mut self, v: f64, period: f64, gate: f64) -> bool {
        self.speed_m_s += (period / SPEED_WINDOW_S).min(1.0) * (v - self.speed_m_s);
        let [a, b] = &mut self.travelled_m_s;
        *a += self.beta * (v - *a);
        *b += self.beta * (*a - *b);
        self.moved |= b.abs() > gate;
        self.stuck = self.moved && (self.speed_m_s.abs() <= gate || v.abs() <= gate);
        self.stuck
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A parked slide oscillating at 5 Hz and 20 mm/s (a sweep's start) has not travelled;
    /// a traverse at 20 mm/s has, and its stop then holds the gate.
    #[test]
    fn an_oscillation_is_no_travel_and_a_traverse_is() {
        let (period, gate) = (1e-4, 5e-3);
        let mut parked = Travel::new(period);
        for k in 0..20_000 {
            let t = k as f64 * period;
            parked.step(0.02 * (std::f64::consts::TAU * 5.0 * t).cos(), period, gate);
        }
        assert!(!parked.moved);
        let mut traverse = Travel::new(period);
        for _ in 0..5_000 {
            assert!(!traverse.step(0.02, period, gate));
        }
        assert!(traverse.moved);
        assert!(traverse.step(0.0, period, gate), "stopped after travel");
    }
}
