//! [`Scenario::validate`]: every value checked once, the error naming the offending field
//! (`plant.xi`, `setpoint.segments[2].duration_s`).

use super::{Change, Excitation, Scenario, ScenarioError, Segment, StiffnessProfile, TcpForce};
use crate::model::{ParamError, check_damping_ratio, check_non_negative, check_positive};
use crate::sim::working::{check_dropouts, check_machining, check_second_mode, check_stribeck};

impl Scenario {
    /// Checks every value; the error names the first offending field.
    pub fn validate(&self) -> Result<(), ScenarioError> {
        check_positive("duration_s", self.duration_s)?;
        check_positive("sample_period_s", self.sample_period_s)?;
        if self.substeps == 0 || self.substeps > 1000 {
            return Err(
                ParamError::new("substeps", self.substeps as f64, "must be in 1..=1000").into(),
            );
        }
        let p = &self.plant;
        check_positive("plant.m1_kg", p.m1_kg)?;
        check_positive("plant.mu", p.mu)?;
        check_positive("plant.fn_hz", p.fn_hz)?;
        check_damping_ratio("plant.xi", p.xi)?;
        check_non_negative("plant.slide_force_noise_n", p.slide_force_noise_n)?;
        finite("plant.travel_m[0]", p.travel_m[0])?;
        finite("plant.travel_m[1]", p.travel_m[1])?;
        if p.travel_m[1] <= p.travel_m[0] {
            return Err(inconsistent(
                "plant.travel_m",
                "max must be greater than min",
            ));
        }
        match &p.profile {
            StiffnessProfile::Constant => {}
            StiffnessProfile::LinearFn { fn_end_hz } => {
                check_positive("plant.profile.fn_end_hz", *fn_end_hz)?;
            }
            StiffnessProfile::Cantilever { a } => {
                check_non_negative("plant.profile.a", *a)?;
            }
            StiffnessProfile::Table { points } => {
                if points.is_empty() {
                    return Err(inconsistent(
                        "plant.profile.points",
                        "needs at least one point",
                    ));
                }
                for (i, [x, f]) in points.iter().enumerate() {
                    finite(&format!("plant.profile.points[{i}][0]"), *x)?;
                    check_positive(&format!("plant.profile.points[{i}][1]"), *f)?;
                    if i > 0 && *x <= points[i - 1][0] {
                        return Err(inconsistent(
                            "plant.profile.points",
                            "positions must increase strictly",
                        ));
                    }
                }
            }
        }
        if let Some(fr) = &p.friction {
            check_non_negative("plant.friction.viscous_n_s_per_m", fr.viscous_n_s_per_m)?;
            check_non_negative("plant.friction.coulomb_n", fr.coulomb_n)?;
            check_positive("plant.friction.smoothing_m_per_s", fr.smoothing_m_per_s)?;
            if let Some(st) = &fr.stribeck {
                check_stribeck(st, fr.coulomb_n)?;
            }
        }
        if let Some(m) = &p.second_mode {
            check_second_mode(m)?;
        }
        for (i, c) in p.changes.iter().enumerate() {
            match c {
                Change::LoadStep { t_s, m2_factor } => {
                    check_non_negative(&format!("plant.changes[{i}].t_s"), *t_s)?;
                    check_positive(&format!("plant.changes[{i}].m2_factor"), *m2_factor)?;
                }
                Change::Ageing {
                    start_s,
                    stiffness_rate_per_s,
                } => {
                    check_non_negative(&format!("plant.changes[{i}].start_s"), *start_s)?;
                    finite(
                        &format!("plant.changes[{i}].stiffness_rate_per_s"),
                        *stiffness_rate_per_s,
                    )?;
                }
            }
        }
        check_non_negative(
            "drive.current_loop_time_constant_s",
            self.drive.current_loop_time_constant_s,
        )?;
        check_positive("drive.force_limit_n", self.drive.force_limit_n)?;
        let s = &self.sensors;
        check_non_negative("sensors.scale_resolution_m", s.scale_resolution_m)?;
        check_non_negative("sensors.scale_noise_m", s.scale_noise_m)?;
        check_non_negative("sensors.acc_noise_m_s2", s.acc_noise_m_s2)?;
        finite("sensors.acc_bias_m_s2", s.acc_bias_m_s2)?;
        if let Some(bw) = s.acc_bandwidth_hz {
            check_positive("sensors.acc_bandwidth_hz", bw)?;
        }
        check_non_negative("sensors.force_noise_n", s.force_noise_n)?;
        check_non_negative(
            "sensors.tcp_encoder_resolution_m",
            s.tcp_encoder_resolution_m,
        )?;
        check_non_negative("sensors.tcp_encoder_noise_m", s.tcp_encoder_noise_m)?;
        if let Some(d) = &s.dropouts {
            check_dropouts(d)?;
        }
        if let Some(c) = &self.controller {
            check_non_negative("controller.position_gain_per_s", c.position_gain_per_s)?;
            check_non_negative(
                "controller.velocity_gain_n_s_per_m",
                c.velocity_gain_n_s_per_m,
            )?;
            check_positive(
                "controller.velocity_integral_time_s",
                c.velocity_integral_time_s,
            )?;
            finite("controller.velocity_feedforward", c.velocity_feedforward)?;
            check_non_negative(
                "controller.acceleration_feedforward_kg",
                c.acceleration_feedforward_kg,
            )?;
            check_non_negative(
                "controller.acceleration_feedback_kg",
                c.acceleration_feedback_kg,
            )?;
        }
        self.validate_setpoint()?;
        for (i, e) in self.excitation.iter().enumerate() {
            let f = |name: &str| format!("excitation[{i}].{name}");
            match e {
                Excitation::Prbs {
                    amplitude_n,
                    bit_period_s,
                    order,
                    start_s,
                    duration_s,
                } => {
                    finite(&f("amplitude_n"), *amplitude_n)?;
                    check_positive(&f("bit_period_s"), *bit_period_s)?;
                    if !(2..=31).contains(order) {
                        return Err(ParamError::new(
                            f("order"),
                            *order as f64,
                            "must be in 2..=31",
                        )
                        .into());
                    }
                    check_non_negative(&f("start_s"), *start_s)?;
                    if let Some(d) = duration_s {
                        check_positive(&f("duration_s"), *d)?;
                    }
                }
                Excitation::Sweep {
                    amplitude_n,
                    f_start_hz,
                    f_end_hz,
                    start_s,
                    duration_s,
                    ..
                } => {
                    finite(&f("amplitude_n"), *amplitude_n)?;
                    check_positive(&f("f_start_hz"), *f_start_hz)?;
                    check_positive(&f("f_end_hz"), *f_end_hz)?;
                    check_non_negative(&f("start_s"), *start_s)?;
                    check_positive(&f("duration_s"), *duration_s)?;
                }
                Excitation::Multisine {
                    rms_n,
                    f_min_hz,
                    f_max_hz,
                    lines,
                    start_s,
                    duration_s,
                } => {
                    check_non_negative(&f("rms_n"), *rms_n)?;
                    check_positive(&f("f_min_hz"), *f_min_hz)?;
                    check_positive(&f("f_max_hz"), *f_max_hz)?;
                    if f_max_hz < f_min_hz {
                        return Err(inconsistent(&f("f_max_hz"), "must be >= f_min_hz"));
                    }
                    if *lines == 0 || *lines > 10_000 {
                        return Err(ParamError::new(
                            f("lines"),
                            *lines as f64,
                            "must be in 1..=10000",
                        )
                        .into());
                    }
                    check_non_negative(&f("start_s"), *start_s)?;
                    if let Some(d) = duration_s {
                        check_positive(&f("duration_s"), *d)?;
                    }
                }
            }
        }
        for (i, force) in self.tcp_forces.iter().enumerate() {
            let f = |name: &str| format!("tcp_forces[{i}].{name}");
            match force {
                TcpForce::Impact {
                    t_s,
                    peak_n,
                    duration_s,
                } => {
                    check_non_negative(&f("t_s"), *t_s)?;
                    finite(&f("peak_n"), *peak_n)?;
                    check_positive(&f("duration_s"), *duration_s)?;
                }
                TcpForce::Step { t_s, force_n } => {
                    check_non_negative(&f("t_s"), *t_s)?;
                    finite(&f("force_n"), *force_n)?;
                }
                TcpForce::Cutting {
                    start_s,
                    duration_s,
                    mean_n,
                    amplitude_n,
                    frequency_hz,
                } => {
                    check_non_negative(&f("start_s"), *start_s)?;
                    check_positive(&f("duration_s"), *duration_s)?;
                    finite(&f("mean_n"), *mean_n)?;
                    finite(&f("amplitude_n"), *amplitude_n)?;
                    check_positive(&f("frequency_hz"), *frequency_hz)?;
                }
                TcpForce::Machining {
                    start_s,
                    duration_s,
                    ramp_s,
                    mean_n,
                    tooth_hz,
                    harmonics_n,
                    broadband_rms_n,
                    broadband_hz,
                } => check_machining(
                    &f,
                    *start_s,
                    *duration_s,
                    *ramp_s,
                    *mean_n,
                    *tooth_hz,
                    harmonics_n,
                    *broadband_rms_n,
                    *broadband_hz,
                )?,
            }
        }
        finite("initial_deflection_m", self.initial_deflection_m)?;
        Ok(())
    }

    fn validate_setpoint(&self) -> Result<(), ScenarioError> {
        let sp = &self.setpoint;
        finite("setpoint.start_m", sp.start_m)?;
        let mut end = sp.start_m;
        let mut cycle_s = 0.0;
        for (i, seg) in sp.segments.iter().enumerate() {
            let f = |name: &str| format!("setpoint.segments[{i}].{name}");
            match seg {
                Segment::Dwell { duration_s } => {
                    check_positive(&f("duration_s"), *duration_s)?;
                    cycle_s += duration_s;
                }
                Segment::Step { to_m } => {
                    finite(&f("to_m"), *to_m)?;
                    end = *to_m;
                }
                Segment::Move {
                    to_m,
                    max_velocity_m_s,
                    max_acceleration_m_s2,
                    max_jerk_m_s3,
                } => {
                    finite(&f("to_m"), *to_m)?;
                    check_positive(&f("max_velocity_m_s"), *max_velocity_m_s)?;
                    check_positive(&f("max_acceleration_m_s2"), *max_acceleration_m_s2)?;
                    if let Some(j) = max_jerk_m_s3 {
                        check_positive(&f("max_jerk_m_s3"), *j)?;
                    }
                    end = *to_m;
                    cycle_s += 1.0; // any move takes time
                }
            }
        }
        if sp.repeat {
            if end != sp.start_m {
                return Err(inconsistent(
                    "setpoint.repeat",
                    "a repeating sequence must end at setpoint.start_m",
                ));
            }
            if cycle_s <= 0.0 {
                return Err(inconsistent(
                    "setpoint.repeat",
                    "a repeating sequence must take time (add a dwell or a move)",
                ));
            }
        }
        Ok(())
    }
}

fn finite(field: &str, value: f64) -> Result<f64, ParamError> {
    if value.is_finite() {
        Ok(value)
    } else {
        Err(ParamError::new(field, value, "must be finite"))
    }
}

fn inconsistent(field: &str, reason: &str) -> ScenarioError {
    ScenarioError::Inconsistent {
        field: field.to_string(),
        reason: reason.to_string(),
    }
}
