//! The paper's table 1 on the simulated axis: what acceleration feedback into the velocity
//! loop does to the stiffness against a TCP force and to the damping of the closed
//! velocity loop, with the raw accelerometer or the observer's estimate fed back.
//!
//! Both experiments run a parked axis of a [`Scenario`] (its plant, drive and sensors)
//! and measure the simulated truth, not the sensors:
//! - [`compliance`]: amplitude of the slide's motion under a slow sinusoidal TCP force.
//!   The stiffness of the control loops is its inverse; `docs/model.md` §5 predicts it
//!   rises by `1 + Ka/(M1+M2)` when the velocity gain is raised by the same factor (the
//!   rigid-body figure, valid well below the resonance).
//! - [`velocity_loop_mode`]: the flexible pole of the closed velocity loop (position loop
//!   open), fitted to the deflection `u - y` ringing after a TCP impact by an
//!   autoregressive model (exact for a noiseless linear response of that order). Of the
//!   fitted poles it is the one nearest the closed form's flexible pole: the model's
//!   other poles fit what is left (the slow rigid-body motion, noise) and may lie
//!   anywhere, e.g. a nearly real pair at 200 Hz.
//!
//! [`ideal_velocity_loop_poles`] is the closed form they are checked against: the
//! continuous two-mass plant, a PI velocity loop and an ideal TCP acceleration.

use crate::model::ModalParams;
use crate::observer::{GainDesign, ObserverError, ObserverFeedback, ObserverSet, TcpObserver};
use crate::sim::scenario::{ControllerConfig, Scenario, TcpForce};
use crate::sim::{FeedbackSource, Record, ScenarioError, Simulator};
use nalgebra::{Complex, DMatrix, DVector, SMatrix};

/// Which acceleration the velocity loop is given (with the gain `Ka`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AccelerationSource {
    /// No acceleration loop (and the velocity gain left as it is).
    None,
    /// The raw accelerometer at the TCP.
    Accelerometer,
    /// The observer's TCP acceleration with the external force, `C x̂` plus the low-passed accelerometer residual.
    Estimated,
    /// The second row of `C x̂` alone (the spring acceleration), as the paper writes it.
    EstimatedSpringOnly,
}

impl AccelerationSource {
    /// All of them, in the order reports list them.
    pub const ALL: [Self; 4] = [
        Self::None,
        Self::Accelerometer,
        Self::Estimated,
        Self::EstimatedSpringOnly,
    ];

    /// A short label.
    pub fn label(self) -> &'static str {
        match self {
            Self::None => "no acceleration loop",
            Self::Accelerometer => "raw accelerometer",
            Self::Estimated => "estimated TCP acceleration",
            Self::EstimatedSpringOnly => "estimated, spring only (C x)",
        }
    }
}

/// What one closed-loop experiment needs: the axis and the acceleration loop.
#[derive(Debug, Clone)]
pub struct LoopSetup {
    /// The axis (plant, drive, sensors, controller); its set-point and TCP forces are
    /// replaced by the experiment's.
    pub scenario: Scenario,
    /// The axis's parameters, for the observer.
    pub params: ModalParams,
    /// Acceleration feedback gain `Ka` [kg]; the velocity gain is raised by
    /// `1 + Ka/(M1+M2)` to keep the loop's bandwidth (table 1).
    pub ka_kg: f64,
}

impl LoopSetup {
    /// The `step_impact` test bed (40 Hz, M1 50 kg, mu 0.6) with `Ka = factor (M1+M2)`.
    pub fn test_bed(ka_over_total_mass: f64) -> Self {
        let scenario = crate::sim::builtin::by_name("step_impact").expect("built-in");
        let params = ModalParams::from_fn_hz(
            scenario.plant.fn_hz,
            scenario.plant.xi,
            scenario.plant.m1_kg,
            scenario.plant.mu,
        )
        .expect("built-in parameters are valid");
        Self {
            ka_kg: ka_over_total_mass * params.total_mass(),
            scenario,
            params,
        }
    }

    /// The predicted stiffness factor `1 + Ka/(M1+M2)`.
    pub fn stiffness_factor(&self) -> f64 {
        1.0 + self.ka_kg / self.params.total_mass()
    }

    fn controller(&self, source: AccelerationSource) -> ControllerConfig {
        let mut c = self.scenario.controller.unwrap_or_default();
        if source != AccelerationSource::None {
            c.acceleration_feedback_kg = self.ka_kg;
            c.velocity_gain_n_s_per_m *= self.stiffness_factor();
        } else {
            c.acceleration_feedback_kg = 0.0;
        }
        c
    }

    fn run(
        &self,
        mut s: Scenario,
        source: AccelerationSource,
        keep: impl Fn(f64) -> bool,
    ) -> Result<Vec<Record>, ExperimentError> {
        s.setpoint.segments.clear();
        let mut sim = Simulator::new(&s)?;
        let mut fb: Box<dyn FeedbackSource> = match source {
            AccelerationSource::None => Box::new(crate::sim::ScaleFeedback),
            AccelerationSource::Accelerometer => Box::new(crate::sim::AccelerometerFeedback),
            AccelerationSource::Estimated | AccelerationSource::EstimatedSpringOnly => {
                let set =
                    ObserverSet::design(self.params, s.sample_period_s, &GainDesign::default())?;
                let mut f =
                    ObserverFeedback::new(TcpObserver::new(set, s.setpoint.start_m), false, true);
                f.spring_only = source == AccelerationSource::EstimatedSpringOnly;
                Box::new(f)
            }
        };
        let mut out = vec![];
        while sim.position() < sim.len() {
            let r = sim.step_with(fb.as_mut());
            if keep(r.truth.t) {
                out.push(r);
            }
        }
        Ok(out)
    }
}

/// Why an experiment could not run.
#[derive(Debug, thiserror::Error)]
pub enum ExperimentError {
    /// The scenario is not valid.
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
    /// No observer could be designed for the parameters.
    #[error(transparent)]
    Observer(#[from] ObserverError),
    /// The fitted ringing had no oscillatory pole.
    #[error("no oscillatory pole in the ringing after the impact")]
    NoMode,
}

/// Amplitude of the slide position [m] at `frequency_hz` under a TCP force
/// `amplitude_n · sin(2π f t)`, over whole periods after `settle_s`. The stiffness of the
/// control loops at that frequency is `amplitude_n` over it.
pub fn compliance(
    setup: &LoopSetup,
    source: AccelerationSource,
    amplitude_n: f64,
    frequency_hz: f64,
) -> Result<f64, ExperimentError> {
    let settle_s = 1.0;
    let periods = (2.0 * frequency_hz).ceil();
    let mut s = setup.scenario.clone();
    s.controller = Some(setup.controller(source));
    s.duration_s = settle_s + periods / frequency_hz;
    s.tcp_forces = vec![TcpForce::Cutting {
        start_s: 0.0,
        duration_s: s.duration_s,
        mean_n: 0.0,
        amplitude_n,
        frequency_hz,
    }];
    let records = setup.run(s, source, |t| t >= settle_s)?;
    Ok(amplitude_at(&records, frequency_hz, |r| r.truth.u))
}

fn amplitude_at(records: &[Record], frequency_hz: f64, signal: impl Fn(&Record) -> f64) -> f64 {
    let (mut c, mut s) = (0.0, 0.0);
    for r in records {
        let w = std::f64::consts::TAU * frequency_hz * r.truth.t;
        let v = signal(r);
        c += v * w.cos();
        s += v * w.sin();
    }
    2.0 * c.hypot(s) / records.len() as f64
}

/// One oscillatory pole: natural frequency [Hz] and damping ratio.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mode {
    /// `|s| / 2π` [Hz].
    pub frequency_hz: f64,
    /// `-Re(s) / |s|`.
    pub damping: f64,
}

impl Mode {
    fn of(s: Complex<f64>) -> Self {
        Self {
            frequency_hz: s.norm() / std::f64::consts::TAU,
            damping: -s.re / s.norm(),
        }
    }

    /// The pole in the upper half plane [rad/s]: `|s| (-ζ + j √(1 - ζ²))`.
    pub fn pole(&self) -> Complex<f64> {
        let w = std::f64::consts::TAU * self.frequency_hz;
        let d = self.damping.clamp(-1.0, 1.0);
        Complex::new(-d * w, (1.0 - d * d).sqrt() * w)
    }
}

/// The mode of `modes` whose pole lies nearest that of `reference` in the s-plane.
pub fn nearest_mode(modes: impl IntoIterator<Item = Mode>, reference: Mode) -> Option<Mode> {
    let at = reference.pole();
    modes
        .into_iter()
        .min_by(|a, b| (a.pole() - at).norm().total_cmp(&(b.pole() - at).norm()))
}

/// Length of the impact pulse of the velocity-loop experiments [s].
const IMPACT_PULSE_S: f64 = 2e-3;

/// The closed velocity loop (position loop open) from 0 to `end_s` with a `peak_n` impact
/// on the TCP at `impact_s`: every record (the paper's figures 7/8).
pub fn velocity_loop_response(
    setup: &LoopSetup,
    source: AccelerationSource,
    peak_n: f64,
    impact_s: f64,
    end_s: f64,
) -> Result<Vec<Record>, ExperimentError> {
    let mut s = setup.scenario.clone();
    let mut c = setup.controller(source);
    c.position_gain_per_s = 0.0;
    s.controller = Some(c);
    s.duration_s = end_s;
    s.tcp_forces = vec![TcpForce::Impact {
        t_s: impact_s,
        peak_n,
        duration_s: IMPACT_PULSE_S,
    }];
    setup.run(s, source, |_| true)
}

/// The flexible mode of the closed velocity loop, from the deflection ringing after a
/// `peak_n` TCP impact: the position loop is opened, an AR(4) model is fitted by least
/// squares to `u - y` over 0.15 s after the impact, and of its oscillatory poles the one
/// nearest the closed form's flexible pole ([`ideal_velocity_loop_mode`]) is returned.
pub fn velocity_loop_mode(
    setup: &LoopSetup,
    source: AccelerationSource,
    peak_n: f64,
) -> Result<Mode, ExperimentError> {
    let impact_s = 0.5;
    let window = (impact_s + IMPACT_PULSE_S + 1e-3)..(impact_s + 0.15);
    let records = velocity_loop_response(setup, source, peak_n, impact_s, window.end + 1e-3)?;
    let d: Vec<f64> = records
        .iter()
        .filter(|r| window.contains(&r.truth.t))
        .map(|r| r.truth.u - r.truth.y)
        .collect();
    let flexible = ideal_velocity_loop_mode(setup, source).ok_or(ExperimentError::NoMode)?;
    let period = setup.scenario.sample_period_s;
    nearest_mode(autoregressive_poles(&d, 4, period), flexible).ok_or(ExperimentError::NoMode)
}

/// The oscillatory poles (upper half plane, continuous time) of an AR(`order`) model
/// fitted to `x` by least squares.
pub fn autoregressive_poles(x: &[f64], order: usize, period_s: f64) -> Vec<Mode> {
    if x.len() <= 2 * order {
        return vec![];
    }
    let rows = x.len() - order;
    let a = DMatrix::from_fn(rows, order, |r, c| x[r + order - 1 - c]);
    let b = DVector::from_fn(rows, |r, _| x[r + order]);
    let Ok(coef) = a.svd(true, true).solve(&b, 1e-14) else {
        return vec![];
    };
    let mut companion = DMatrix::zeros(order, order);
    for c in 0..order {
        companion[(0, c)] = coef[c];
    }
    for r in 1..order {
        companion[(r, r - 1)] = 1.0;
    }
    companion
        .complex_eigenvalues()
        .iter()
        .filter(|z| z.im > 1e-12)
        .map(|z| Mode::of(z.ln() / period_s))
        .collect()
}

/// Poles of the closed velocity loop in continuous time: the two-mass plant of `p`, a PI
/// velocity controller `kv (1 + 1/(ti s))` on the slide velocity and `Ka` times the ideal
/// TCP acceleration subtracted from the force (no current loop, no sampling).
pub fn ideal_velocity_loop_poles(p: &ModalParams, kv: f64, ti: f64, ka: f64) -> Vec<Mode> {
    let (wn, xi, m1, m2) = (p.wn(), p.xi(), p.m1(), p.m2());
    // x = [u, y, u', y', ∫(v_ref - u')] with v_ref = 0.
    let ddy = [wn * wn, -wn * wn, 2.0 * xi * wn, -2.0 * xi * wn, 0.0];
    let mut a = SMatrix::<f64, 5, 5>::zeros();
    a[(0, 2)] = 1.0;
    a[(1, 3)] = 1.0;
    a[(4, 2)] = -1.0;
    for j in 0..5 {
        a[(3, j)] = ddy[j];
        // M1 u'' = F - M2 y'',  F = -kv u' + kv/ti ∫ - Ka y''
        a[(2, j)] = -(ka + m2) * ddy[j] / m1;
    }
    a[(2, 2)] -= kv / m1;
    a[(2, 4)] += kv / ti / m1;
    a.complex_eigenvalues()
        .iter()
        .filter(|s| s.im > 1e-9)
        .map(|&s| Mode::of(s))
        .collect()
}

/// The flexible pole of [`ideal_velocity_loop_poles`] for `setup` and the source's gains:
/// of the oscillatory poles, the one whose motion is most a deflection between slide and
/// TCP. For a pole `s` the mode's TCP motion is `g` times its deflection `d = u - y`, with
/// `g = (wn² + 2 xi wn s) / s²` (the TCP row of the plant), and its slide motion `1 + g`
/// times; the share `|d| / (|u| + |y|) = 1 / (|g| + |1 + g|)` is near 0 for the slow
/// rigid-body pair of the PI loop (slide and TCP move together) and of order 1 for the
/// flexible pole.
pub fn ideal_velocity_loop_mode(setup: &LoopSetup, source: AccelerationSource) -> Option<Mode> {
    let c = setup.controller(source);
    let (wn, xi) = (setup.params.wn(), setup.params.xi());
    let deflection_share = |m: &Mode| {
        let s = m.pole();
        let g = (s * (2.0 * xi * wn) + wn * wn) / (s * s);
        1.0 / (g.norm() + (g + 1.0).norm())
    };
    ideal_velocity_loop_poles(
        &setup.params,
        c.velocity_gain_n_s_per_m,
        c.velocity_integral_time_s,
        c.acceleration_feedback_kg,
    )
    .into_iter()
    .max_by(|a, b| deflection_share(a).total_cmp(&deflection_share(b)))
}

/// Standard deviation of the force command [N] on the parked axis without a TCP force,
/// over 0.5 s after 0.1 s: the noise an acceleration loop injects.
pub fn command_noise(
    setup: &LoopSetup,
    source: AccelerationSource,
) -> Result<f64, ExperimentError> {
    let mut s = setup.scenario.clone();
    s.controller = Some(setup.controller(source));
    s.duration_s = 0.6;
    s.tcp_forces.clear();
    let cmd: Vec<f64> = setup
        .run(s, source, |t| t >= 0.1)?
        .iter()
        .map(|r| r.command_n)
        .collect();
    let m = cmd.iter().sum::<f64>() / cmd.len() as f64;
    Ok((cmd.iter().map(|x| (x - m).powi(2)).sum::<f64>() / cmd.len() as f64).sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mode(frequency_hz: f64, damping: f64) -> Mode {
        Mode {
            frequency_hz,
            damping,
        }
    }

    #[test]
    fn a_mode_round_trips_through_its_pole() {
        let m = mode(84.96, 0.4907);
        let back = Mode::of(m.pole());
        assert!((back.frequency_hz - m.frequency_hz).abs() < 1e-9);
        assert!((back.damping - m.damping).abs() < 1e-12);
    }

    #[test]
    fn the_nearest_mode_is_the_flexible_one_not_the_highest_frequency() {
        // What an AR(4) fit of seed 3's ringing gives: the flexible pole and a nearly real
        // pair at 200 Hz that "the highest frequency under 500 Hz" used to pick.
        let fitted = [mode(84.65, 0.4932), mode(199.0, 0.996)];
        let closed_form = mode(83.55, 0.4722);
        assert_eq!(nearest_mode(fitted, closed_form), Some(fitted[0]));
        assert_eq!(nearest_mode([], closed_form), None);
    }

    #[test]
    fn the_closed_forms_flexible_pole_is_the_deflection_mode_not_the_pi_pair() {
        let setup = LoopSetup::test_bed(2.0);
        for source in [AccelerationSource::None, AccelerationSource::Estimated] {
            let c = setup.controller(source);
            let all = ideal_velocity_loop_poles(
                &setup.params,
                c.velocity_gain_n_s_per_m,
                c.velocity_integral_time_s,
                c.acceleration_feedback_kg,
            );
            let flexible = ideal_velocity_loop_mode(&setup, source).unwrap();
            // Two oscillatory pairs: the PI loop's rigid-body pair (slide and TCP together,
            // far below the 40 Hz mode) and the flexible pole above it.
            assert_eq!(all.len(), 2, "{all:?}");
            let slow = all.iter().find(|m| **m != flexible).unwrap();
            assert!(slow.frequency_hz < 30.0, "{slow:?}");
            assert!(flexible.frequency_hz > 45.0, "{flexible:?}");
        }
        let none = ideal_velocity_loop_mode(&setup, AccelerationSource::None).unwrap();
        // BENCHMARKS.md: 0.158 at 49.5 Hz.
        assert!((none.damping - 0.1575).abs() < 5e-4 && (none.frequency_hz - 49.55).abs() < 0.01);
    }
}
