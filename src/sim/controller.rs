//! The cascade controller of a CNC axis: position P, velocity PI, feed-forward, force limit,
//! and the seam through which an observer can replace the fed-back signals.

use super::scenario::ControllerConfig;
use super::setpoint::Reference;
use crate::sample::Sample;

/// What an outside estimator feeds back in place of (or on top of) the scale.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Feedback {
    /// Position for the position loop [m]; `None`: the linear scale.
    pub position_m: Option<f64>,
    /// Acceleration fed to the velocity loop with the gain `Ka`
    /// (`controller.acceleration_feedback_kg`) [m/s²]; `None`: no acceleration loop.
    pub acceleration_m_s2: Option<f64>,
}

/// The seam between the simulated axis and whatever estimates the TCP.
///
/// Called once per sample with what the sensors just gave, before the controller
/// computes the next force command. `sim` knows nothing of the observer: the observer
/// (or a test) implements this trait.
pub trait FeedbackSource {
    /// The signals to feed back for this sample.
    fn feedback(&mut self, sample: &Sample) -> Feedback;
}

/// The classical configuration: the scale closes the position loop, no acceleration loop.
#[derive(Debug, Clone, Copy, Default)]
pub struct ScaleFeedback;

impl FeedbackSource for ScaleFeedback {
    fn feedback(&mut self, _: &Sample) -> Feedback {
        Feedback::default()
    }
}

/// The raw accelerometer fed to the velocity loop (the noisy alternative to an observer).
#[derive(Debug, Clone, Copy, Default)]
pub struct AccelerometerFeedback;

impl FeedbackSource for AccelerometerFeedback {
    fn feedback(&mut self, sample: &Sample) -> Feedback {
        Feedback {
            position_m: None,
            acceleration_m_s2: sample.ddy,
        }
    }
}

/// The discrete cascade controller, run once per sample.
#[derive(Debug, Clone)]
pub(crate) struct Controller {
    cfg: ControllerConfig,
    period: f64,
    integral: f64,
    previous_scale: Option<f64>,
}

impl Controller {
    pub(crate) fn new(cfg: ControllerConfig, period: f64) -> Self {
        Self {
            cfg,
            period,
            integral: 0.0,
            previous_scale: None,
        }
    }

    /// The force command for the next sample period, `extra` (the excitation) added,
    /// limited to `±limit`. The velocity integrator stops while the command saturates
    /// in the direction it would push (anti-windup).
    pub(crate) fn command(
        &mut self,
        r: Reference,
        sample: &Sample,
        fb: Feedback,
        extra: f64,
        limit: f64,
    ) -> f64 {
        let c = &self.cfg;
        let position = fb.position_m.unwrap_or(sample.u);
        let velocity = match self.previous_scale {
            Some(prev) => (sample.u - prev) / self.period,
            None => 0.0,
        };
        self.previous_scale = Some(sample.u);
        let v_cmd = c.position_gain_per_s * (r.p - position) + c.velocity_feedforward * r.v;
        let v_err = v_cmd - velocity;
        let integral = self.integral + v_err * self.period;
        let acc_fb = fb
            .acceleration_m_s2
            .map_or(0.0, |a| c.acceleration_feedback_kg * a);
        let f = c.velocity_gain_n_s_per_m * (v_err + integral / c.velocity_integral_time_s)
            + c.acceleration_feedforward_kg * r.a
            - acc_fb
            + extra;
        let saturated = f.abs() > limit && f.signum() == v_err.signum();
        if !saturated {
            self.integral = integral;
        }
        f.clamp(-limit, limit)
    }
}
