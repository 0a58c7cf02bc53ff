//! The simulated axis: a two-mass plant whose resonance follows the slide, its sensors,
//! a cascade controller and the set-points and excitation of a [`Scenario`].
//!
//! ```
//! use flexid::sim::{Scenario, Simulator};
//! let mut scenario = Scenario::resolve("parked_prbs").unwrap();
//! scenario.duration_s = 0.01;
//! let mut sim = Simulator::new(&scenario).unwrap();
//! let records: Vec<_> = sim.by_ref().collect();
//! assert_eq!(records.len(), 100); // 10 ms at 100 µs
//! ```
//!
//! Architecture invariant: `sim` does not import the observer or the identifiers. The
//! observer feeds back through the [`FeedbackSource`] trait.

pub mod builtin;
mod controller;
mod excitation;
mod plant;
pub mod scenario;
mod setpoint;
mod working;

pub use controller::{AccelerometerFeedback, Feedback, FeedbackSource, ScaleFeedback};
pub use excitation::Lfsr;
pub use scenario::{Scenario, ScenarioError};
pub use setpoint::{Reference, Setpoint};

use crate::sample::Sample;
use controller::Controller;
use excitation::{Broadband, ExcitationGen};
use plant::{ACC, DU, DY, F, Plant, State, U, Y};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use scenario::SensorConfig;

/// What the simulated axis really did at one sample instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Truth {
    /// Time [s].
    pub t: f64,
    /// Natural frequency `wn` at this position and time [rad/s]. With a second mode, the
    /// first mode's equivalent two-mass values (`wn`, `xi`, `M1`, `mu`: see
    /// [`SecondMode`](scenario::SecondMode) and the simulator's documentation).
    pub wn_rad_s: f64,
    /// Damping ratio.
    pub xi: f64,
    /// Slide mass [kg].
    pub m1_kg: f64,
    /// Mass ratio `M2/M1` (with a second mode `(M2 + M3)/M1`).
    pub mu: f64,
    /// The second structural mode's undamped frequency [rad/s], when the plant has one.
    pub second_mode_rad_s: Option<f64>,
    /// Slide position [m].
    pub u: f64,
    /// Slide velocity [m/s].
    pub du: f64,
    /// TCP position [m].
    pub y: f64,
    /// TCP velocity [m/s].
    pub dy: f64,
    /// TCP acceleration [m/s²].
    pub ddy: f64,
    /// External force on the TCP [N].
    pub tcp_force_n: f64,
    /// Motor force actually applied [N].
    pub motor_force_n: f64,
}

/// One simulated sample: what the sensors gave, what really happened, and the force
/// command the controller then issued.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Record {
    /// The sensors.
    pub sample: Sample,
    /// The truth.
    pub truth: Truth,
    /// Force command for the following period [N].
    pub command_n: f64,
}

/// A running simulated axis. Iterating yields one [`Record`] per sample with the scale
/// as feedback; [`Simulator::step_with`] lets an observer close the loop instead.
#[derive(Debug, Clone)]
pub struct Simulator {
    plant: Plant,
    sensors: SensorConfig,
    controller: Option<Controller>,
    setpoint: Setpoint,
    excitation: Vec<ExcitationGen>,
    force_limit: f64,
    period: f64,
    substeps: u32,
    samples: u64,
    k: u64,
    x: State,
    rng: ChaCha8Rng,
    broadband: Broadband,
    /// The white slide force's standard deviation [N] (`PlantConfig::slide_force_noise_n`).
    slide_force_noise_n: f64,
    /// Per sample of the run, whether the recording loses it (empty: none lost).
    dropped: Vec<bool>,
    /// Lost samples at or after `k`.
    dropped_ahead: u64,
}

impl Simulator {
    /// Validates the scenario and builds the simulator at rest at `setpoint.start_m`.
    pub fn new(scenario: &Scenario) -> Result<Self, ScenarioError> {
        scenario.validate()?;
        let s = scenario;
        let plant = Plant::new(
            &s.plant,
            &s.tcp_forces,
            s.drive.current_loop_time_constant_s,
            s.sensors.acc_bandwidth_hz,
        );
        let u0 = s.setpoint.start_m;
        let y0 = u0 + s.initial_deflection_m;
        let mut x: State = [u0, y0, 0.0, 0.0, 0.0, 0.0, y0, 0.0];
        // Start in static equilibrium of the slide and TCP accelerometer.
        let slow = plant.slowly(0.0);
        let ddy0 = plant.derivative(0.0, &x, 0.0, slow)[DY];
        x[ACC] = ddy0;
        let samples = (s.duration_s / s.sample_period_s).round() as u64;
        let dropped = s.sensors.dropouts.map_or_else(Vec::new, |d| {
            dropout_pattern(&d, samples, s.sample_period_s, s.seed)
        });
        let dropped_ahead = dropped.iter().filter(|&&d| d).count() as u64;
        Ok(Self {
            plant,
            sensors: s.sensors,
            controller: s.controller.map(|c| Controller::new(c, s.sample_period_s)),
            setpoint: Setpoint::new(&s.setpoint),
            excitation: s
                .excitation
                .iter()
                .map(|e| ExcitationGen::new(e, s.sample_period_s))
                .collect(),
            force_limit: s.drive.force_limit_n,
            period: s.sample_period_s,
            substeps: s.substeps,
            samples,
            k: 0,
            x,
            rng: ChaCha8Rng::seed_from_u64(s.seed),
            broadband: Broadband::new(&s.tcp_forces, s.sample_period_s),
            slide_force_noise_n: s.plant.slide_force_noise_n,
            dropped,
            dropped_ahead,
        })
    }

    /// The sample period `T` [s].
    pub fn period(&self) -> f64 {
        self.period
    }

    /// Whether the recording loses sample `k` (`sensors.dropouts`): the iterator skips
    /// it; [`Simulator::step`] and [`Simulator::step_with`] still return it.
    pub fn is_dropped(&self, k: u64) -> bool {
        self.dropped.get(k as usize).copied().unwrap_or(false)
    }

    /// Number of samples in the whole run, lost ones included.
    pub fn len(&self) -> u64 {
        self.samples
    }

    /// Whether the run has no samples at all.
    pub fn is_empty(&self) -> bool {
        self.samples == 0
    }

    /// Samples produced so far.
    pub fn position(&self) -> u64 {
        self.k
    }

    /// Produces the next sample with the scale as feedback, ignoring the scenario's end.
    pub fn step(&mut self) -> Record {
        self.step_with(&mut ScaleFeedback)
    }

    /// Produces the next sample, letting `feedback` replace the fed-back signals, and
    /// advances the plant by one period. Runs past the scenario's duration if asked.
    pub fn step_with(&mut self, feedback: &mut dyn FeedbackSource) -> Record {
        let t = self.k as f64 * self.period;
        let slow = self.plant.slowly(t);
        let x = self.x;
        let d = self.plant.derivative(t, &x, 0.0, slow);
        let (wn, xi, mu, second) = self.plant.modal_truth(x[U], slow);
        let truth = Truth {
            t,
            wn_rad_s: wn,
            xi,
            m1_kg: self.plant.m1(),
            mu,
            second_mode_rad_s: second,
            u: x[U],
            du: x[DU],
            y: x[Y],
            dy: x[DY],
            ddy: d[DY],
            tcp_force_n: self.plant.tcp_force(t),
            motor_force_n: x[F],
        };
        let sample = self.measure(&truth);
        let fb = feedback.feedback(&sample);
        let extra: f64 = self.excitation.iter_mut().map(|e| e.next(self.k, t)).sum();
        let limit = self.force_limit;
        let command = match &mut self.controller {
            Some(c) => c.command(self.setpoint.at(t), &sample, fb, extra, limit),
            None => extra.clamp(-limit, limit),
        };
        if !self.plant.has_current_lag() {
            self.x[F] = command;
        }
        let h = self.period / self.substeps as f64;
        self.plant
            .integrate(t, &mut self.x, command, slow, h, self.substeps);
        if !self.broadband.is_empty() {
            // Drawn after the sensor noise: the fixed per-sample order.
            let rng = &mut self.rng;
            self.broadband.advance(|| rng.sample(StandardNormal));
            self.plant.set_broadband(&self.broadband.values);
        }
        if self.slide_force_noise_n > 0.0 {
            // Drawn last: scenarios without it keep their noise sequence.
            let f = self.noise(self.slide_force_noise_n);
            self.plant.set_slide_noise(f);
        }
        if self.is_dropped(self.k) {
            self.dropped_ahead -= 1;
        }
        self.k += 1;
        Record {
            sample,
            truth,
            command_n: command,
        }
    }

    /// The sensors at the current instant (noise drawn in a fixed order).
    fn measure(&mut self, truth: &Truth) -> Sample {
        let s = self.sensors;
        let acc = if self.plant.has_acc_filter() {
            self.x[ACC]
        } else {
            truth.ddy
        };
        let scale = quantise(truth.u + self.noise(s.scale_noise_m), s.scale_resolution_m);
        let ddy = acc + s.acc_bias_m_s2 + self.noise(s.acc_noise_m_s2);
        let f = truth.motor_force_n + self.noise(s.force_noise_n);
        let y = quantise(
            truth.y + self.noise(s.tcp_encoder_noise_m),
            s.tcp_encoder_resolution_m,
        );
        Sample {
            t: truth.t,
            u: scale,
            f,
            ddy: Some(ddy),
            y: Some(y),
        }
    }

    fn noise(&mut self, sigma: f64) -> f64 {
        if sigma > 0.0 {
            let n: f64 = self.rng.sample(StandardNormal);
            sigma * n
        } else {
            0.0
        }
    }
}

impl Iterator for Simulator {
    type Item = Record;

    /// The next recorded sample: lost samples (`sensors.dropouts`) are simulated and
    /// skipped.
    fn next(&mut self) -> Option<Record> {
        while self.k < self.samples {
            let lost = self.is_dropped(self.k);
            let r = self.step();
            if !lost {
                return Some(r);
            }
        }
        None
    }

    fn size_hint(&self) -> (usize, Option<usize>) {
        let n = (self.samples - self.k.min(self.samples) - self.dropped_ahead) as usize;
        (n, Some(n))
    }
}

/// Which of `samples` samples the recording loses: each with probability `fraction`, and
/// `gaps` runs of `gap_s` starting at random in the middle 80 % of the run. Drawn from a
/// generator of its own, so the sensor noise does not depend on it.
fn dropout_pattern(d: &scenario::Dropouts, samples: u64, period: f64, seed: u64) -> Vec<bool> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x6472_6f70_6f75_7473); // "dropouts"
    let n = samples as usize;
    let mut lost: Vec<bool> = (0..n).map(|_| rng.random::<f64>() < d.fraction).collect();
    let len = (d.gap_s / period).round() as usize;
    for _ in 0..d.gaps {
        let start = ((0.1 + 0.8 * rng.random::<f64>()) * n as f64) as usize;
        for l in lost.iter_mut().skip(start).take(len) {
            *l = true;
        }
    }
    lost
}

fn quantise(x: f64, q: f64) -> f64 {
    if q > 0.0 { (x / q).round() * q } else { x }
}
