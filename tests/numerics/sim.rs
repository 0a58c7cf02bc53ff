//! The simulated axis against closed forms (`docs/model.md` §1) and its own contracts.

use flexid::model::ModalParams;
use flexid::sim::scenario::*;
use flexid::sim::{Record, Scenario, Simulator, builtin};
use std::f64::consts::PI;

fn run(s: &Scenario) -> Vec<Record> {
    Simulator::new(s).expect("valid scenario").collect()
}

/// An open-loop axis at rest with ideal sensors, no lag, no excitation.
fn free_axis(plant: PlantConfig, position_m: f64, duration_s: f64) -> Scenario {
    let mut s = builtin::by_name("parked_prbs").unwrap();
    s.plant = plant;
    s.duration_s = duration_s;
    s.controller = None;
    s.excitation.clear();
    s.sensors = SensorConfig::ideal();
    s.drive.current_loop_time_constant_s = 0.0;
    s.setpoint.start_m = position_m;
    s.initial_deflection_m = 1e-5;
    s
}

/// Times where `x` crosses zero upwards, linearly interpolated.
fn upward_crossings(t: &[f64], x: &[f64]) -> Vec<f64> {
    (1..x.len())
        .filter(|&i| x[i - 1] < 0.0 && x[i] >= 0.0)
        .map(|i| t[i - 1] + (t[i] - t[i - 1]) * (-x[i - 1]) / (x[i] - x[i - 1]))
        .collect()
}

/// The frequency of the free oscillation of `u - y` [rad/s].
fn free_frequency(records: &[Record]) -> f64 {
    let t: Vec<f64> = records.iter().map(|r| r.truth.t).collect();
    let d: Vec<f64> = records.iter().map(|r| r.truth.u - r.truth.y).collect();
    let c = upward_crossings(&t, &d);
    assert!(c.len() > 10, "too few oscillations");
    2.0 * PI * (c.len() - 1) as f64 / (c[c.len() - 1] - c[0])
}

/// The damped frequency of the free two-mass mode: `wr sqrt(1 - zeta_r²)`.
fn predicted_free_frequency(wn: f64, xi: f64, mu: f64) -> f64 {
    let p = ModalParams::new(wn, xi, 50.0, mu).unwrap();
    p.resonance_rad_s() * (1.0 - p.resonance_damping().powi(2)).sqrt()
}

#[test]
fn free_response_oscillates_at_the_model_frequency_along_every_profile() {
    let profiles = [
        StiffnessProfile::Constant,
        StiffnessProfile::LinearFn { fn_end_hz: 25.0 },
        StiffnessProfile::Cantilever { a: 0.4 },
        StiffnessProfile::Table {
            points: vec![[0.0, 45.0], [0.3, 40.0], [0.8, 28.0]],
        },
    ];
    for profile in profiles {
        for s_norm in [0.0, 0.5, 1.0] {
            let plant = PlantConfig {
                xi: 0.02,
                profile: profile.clone(),
                ..builtin::machine()
            };
            let position = 0.8 * s_norm;
            let records = run(&free_axis(plant, position, 1.0));
            // The profile law written out independently of the simulator.
            let fn_hz = match &profile {
                StiffnessProfile::Constant => 45.0,
                StiffnessProfile::LinearFn { fn_end_hz } => 45.0 + (fn_end_hz - 45.0) * s_norm,
                StiffnessProfile::Cantilever { a } => 45.0 * (1.0 + a * s_norm).powf(-1.5),
                StiffnessProfile::Table { .. } => match s_norm {
                    0.0 => 45.0,
                    0.5 => 40.0 + (28.0 - 40.0) * (0.4 - 0.3) / 0.5,
                    _ => 28.0,
                },
            };
            let truth = records[0].truth;
            assert!(
                (truth.wn_rad_s / (2.0 * PI * fn_hz) - 1.0).abs() < 1e-12,
                "{profile:?} at s={s_norm}: truth {} vs law {fn_hz}",
                truth.wn_rad_s / (2.0 * PI)
            );
            let measured = free_frequency(&records);
            let predicted = predicted_free_frequency(2.0 * PI * fn_hz, truth.xi, truth.mu);
            let err = measured / predicted - 1.0;
            assert!(
                err.abs() < 0.005,
                "{profile:?} at s={s_norm}: error {err:e}"
            );
        }
    }
}

/// `sum x[k] e^{-j w t_k}` by a rotating phasor (Goertzel-like, O(N) per frequency).
fn dft(x: &[f64], w: f64, period: f64) -> (f64, f64) {
    let (s, c) = (w * period).sin_cos();
    let (mut re, mut im) = (0.0, 0.0);
    let (mut pr, mut pi) = (1.0, 0.0);
    for (k, &v) in x.iter().enumerate() {
        re += v * pr;
        im -= v * pi;
        let r = pr * c - pi * s;
        pi = pr * s + pi * c;
        pr = r;
        if k % 1024 == 0 {
            let n = (pr * pr + pi * pi).sqrt();
            pr /= n;
            pi /= n;
        }
    }
    (re, im)
}

#[test]
fn sweep_frequency_response_has_antiresonance_at_wn_and_resonance_at_wr() {
    let scenario = builtin::by_name("sweep").unwrap();
    let records = run(&scenario);
    let period = scenario.sample_period_s;
    let truth = records[0].truth;
    let model = ModalParams::new(truth.wn_rad_s, truth.xi, truth.m1_kg, truth.mu).unwrap();
    let (wn, wr) = (model.antiresonance_rad_s(), model.resonance_rad_s());
    // Measured signals, as a user would have them: scale, accelerometer, motor force.
    let mean_u = records.iter().map(|r| r.sample.u).sum::<f64>() / records.len() as f64;
    let u: Vec<f64> = records.iter().map(|r| r.sample.u - mean_u).collect();
    let ddy: Vec<f64> = records.iter().map(|r| r.sample.ddy.unwrap()).collect();
    let f: Vec<f64> = records.iter().map(|r| r.sample.f).collect();
    // On a 0.1 % grid from 0.5 wn to 2 wr: the slide accelerance |U''/F| = w² |U/F|
    // (its minimum is the anti-resonance) and the TCP accelerance |Y''/F| (its maximum
    // is the resonance of the poles).
    let mut grid = vec![];
    let mut w = 0.5 * wn;
    while w < 2.0 * wr {
        let force = dft(&f, w, period);
        let force = force.0.hypot(force.1);
        let (ur, ui) = dft(&u, w, period);
        let (ar, ai) = dft(&ddy, w, period);
        grid.push((w, w * w * ur.hypot(ui) / force, ar.hypot(ai) / force));
        w *= 1.001;
    }
    let anti = grid.iter().min_by(|a, b| a.1.total_cmp(&b.1)).unwrap().0;
    let res = grid.iter().max_by(|a, b| a.2.total_cmp(&b.2)).unwrap().0;
    let slide_peak = grid.iter().max_by(|a, b| a.1.total_cmp(&b.1)).unwrap().0;
    // Where the model's own slide accelerance peaks (damping moves it above wr).
    let model_slide_peak = grid
        .iter()
        .map(|g| (g.0, g.0 * g.0 * model.u_over_f(g.0).norm()))
        .max_by(|a, b| a.1.total_cmp(&b.1))
        .unwrap()
        .0;
    let hz = |w: f64| w / 2.0 / PI;
    println!(
        "anti-resonance {:.2} Hz (wn {:.2} Hz); resonance {:.2} Hz (wr {:.2} Hz); \
         slide peak {:.2} Hz (model {:.2} Hz)",
        hz(anti),
        hz(wn),
        hz(res),
        hz(wr),
        hz(slide_peak),
        hz(model_slide_peak)
    );
    assert!(
        (anti / wn - 1.0).abs() < 0.02,
        "anti-resonance {anti} vs wn {wn}"
    );
    assert!((res / wr - 1.0).abs() < 0.02, "resonance {res} vs wr {wr}");
    assert!((slide_peak / model_slide_peak - 1.0).abs() < 0.01);
}

#[test]
fn static_deflection_under_a_constant_tcp_force_is_p_over_k() {
    let mut s = builtin::by_name("parked_prbs").unwrap();
    s.excitation.clear();
    s.sensors = SensorConfig::ideal();
    s.duration_s = 4.0;
    let p = 100.0;
    s.tcp_forces = vec![TcpForce::Step {
        t_s: 0.5,
        force_n: p,
    }];
    let records = run(&s);
    let tail = &records[records.len() - 5000..];
    let deflection = tail.iter().map(|r| r.truth.y - r.truth.u).sum::<f64>() / tail.len() as f64;
    let t = tail[0].truth;
    let k = t.mu * t.m1_kg * t.wn_rad_s * t.wn_rad_s;
    let err = deflection / (p / k) - 1.0;
    assert!(
        err.abs() < 1e-3,
        "deflection {deflection} vs P/K {}: {err:e}",
        p / k
    );
    // The controller holds the slide at its set-point.
    assert!((tail[tail.len() - 1].truth.u - builtin::PARK_M).abs() < 1e-9);
}

#[test]
fn undamped_free_axis_conserves_energy() {
    let plant = PlantConfig {
        xi: 0.0,
        profile: StiffnessProfile::Constant,
        ..builtin::machine()
    };
    let records = run(&free_axis(plant, 0.4, 10.0));
    let energy = |r: &Record| {
        let t = r.truth;
        let m2 = t.mu * t.m1_kg;
        let k = m2 * t.wn_rad_s * t.wn_rad_s;
        0.5 * t.m1_kg * t.du * t.du + 0.5 * m2 * t.dy * t.dy + 0.5 * k * (t.u - t.y).powi(2)
    };
    let e0 = energy(&records[0]);
    let drift = records
        .iter()
        .map(|r| (energy(r) / e0 - 1.0).abs())
        .fold(0.0, f64::max);
    println!("relative energy drift over 10 s: {drift:e}");
    assert!(drift < 1e-6, "energy drift {drift:e}");
}

#[test]
fn halving_the_integration_step_changes_the_tcp_trace_by_less_than_1e_6_of_its_range() {
    let coarse = builtin::by_name("traverse").unwrap();
    let fine = Scenario {
        substeps: coarse.substeps * 2,
        ..coarse.clone()
    };
    let (a, b) = (run(&coarse), run(&fine));
    let (lo, hi) = a.iter().fold((f64::MAX, f64::MIN), |(lo, hi), r| {
        (lo.min(r.truth.y), hi.max(r.truth.y))
    });
    let diff = a
        .iter()
        .zip(&b)
        .map(|(x, y)| (x.truth.y - y.truth.y).abs())
        .fold(0.0, f64::max);
    println!(
        "max |y(h) - y(h/2)| = {diff:e} m over a range of {} m",
        hi - lo
    );
    assert!(hi - lo > 0.7);
    assert!(diff < 1e-6 * (hi - lo), "{diff:e}");
}

#[test]
fn same_seed_same_output_bit_for_bit() {
    let s = builtin::by_name("traverse").unwrap();
    let s = Scenario {
        duration_s: 2.0,
        ..s
    };
    let bits = |records: &[Record]| -> Vec<u64> {
        records
            .iter()
            .flat_map(|r| {
                let s = r.sample;
                [
                    s.t,
                    s.u,
                    s.f,
                    s.ddy.unwrap(),
                    s.y.unwrap(),
                    r.truth.y,
                    r.command_n,
                ]
            })
            .map(f64::to_bits)
            .collect()
    };
    let (a, b) = (run(&s), run(&s));
    assert_eq!(bits(&a), bits(&b));
    let other = run(&Scenario { seed: 2, ..s });
    assert_ne!(bits(&a), bits(&other), "another seed gives other noise");
}

#[test]
fn every_builtin_scenario_round_trips_through_toml_and_json() {
    let dir = std::env::temp_dir().join(format!("flexid-roundtrip-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for name in builtin::all_names() {
        let s = builtin::by_name(name).unwrap();
        s.validate().unwrap();
        let toml_text = toml::to_string(&s).unwrap();
        assert_eq!(
            toml::from_str::<Scenario>(&toml_text).unwrap(),
            s,
            "{name} via TOML"
        );
        let json_text = serde_json::to_string_pretty(&s).unwrap();
        assert_eq!(
            serde_json::from_str::<Scenario>(&json_text).unwrap(),
            s,
            "{name} via JSON"
        );
        let path = dir.join(format!("{name}.toml"));
        std::fs::write(&path, &toml_text).unwrap();
        assert_eq!(Scenario::resolve(path.to_str().unwrap()).unwrap(), s);
        let path = dir.join(format!("{name}.json"));
        std::fs::write(&path, &json_text).unwrap();
        assert_eq!(Scenario::from_path(&path).unwrap(), s);
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

fn error_of(mutate: impl FnOnce(&mut Scenario)) -> String {
    let mut s = builtin::by_name("traverse").unwrap();
    mutate(&mut s);
    Simulator::new(&s).expect_err("must be refused").to_string()
}

#[test]
fn bad_scenario_values_are_refused_with_the_field_named() {
    type Mutation = Box<dyn FnOnce(&mut Scenario)>;
    let cases: Vec<(&str, Mutation)> = vec![
        (
            "plant.m1_kg = -50: must be > 0",
            Box::new(|s| s.plant.m1_kg = -50.0),
        ),
        ("plant.xi = 1: must be < 1", Box::new(|s| s.plant.xi = 1.0)),
        (
            "plant.xi = -0.1: must be >= 0",
            Box::new(|s| s.plant.xi = -0.1),
        ),
        (
            "sample_period_s = 0: must be > 0",
            Box::new(|s| s.sample_period_s = 0.0),
        ),
        (
            "plant.fn_hz = NaN: must be finite",
            Box::new(|s| s.plant.fn_hz = f64::NAN),
        ),
        (
            "plant.mu = inf: must be finite",
            Box::new(|s| s.plant.mu = f64::INFINITY),
        ),
        (
            "setpoint.segments[1].max_velocity_m_s",
            Box::new(|s| {
                if let Segment::Move {
                    max_velocity_m_s, ..
                } = &mut s.setpoint.segments[1]
                {
                    *max_velocity_m_s = 0.0;
                }
            }),
        ),
        (
            "setpoint.repeat: a repeating sequence must end",
            Box::new(|s| {
                s.setpoint.segments.pop();
            }),
        ),
        (
            "excitation[0].order",
            Box::new(|s| {
                if let Excitation::Prbs { order, .. } = &mut s.excitation[0] {
                    *order = 40;
                }
            }),
        ),
        (
            "plant.profile.points: positions must increase",
            Box::new(|s| {
                s.plant.profile = StiffnessProfile::Table {
                    points: vec![[0.5, 40.0], [0.2, 30.0]],
                };
            }),
        ),
        (
            "plant.travel_m",
            Box::new(|s| s.plant.travel_m = [1.0, 1.0]),
        ),
        (
            "tcp_forces[0].duration_s",
            Box::new(|s| {
                s.tcp_forces.push(TcpForce::Impact {
                    t_s: 1.0,
                    peak_n: 10.0,
                    duration_s: 0.0,
                });
            }),
        ),
        ("substeps", Box::new(|s| s.substeps = 0)),
    ];
    for (expected, mutate) in cases {
        let msg = error_of(mutate);
        assert!(
            msg.contains(expected),
            "'{msg}' does not contain '{expected}'"
        );
    }
}

#[test]
fn unknown_names_and_malformed_files_are_clear_errors() {
    let e = Scenario::resolve("no_such_scenario")
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("unknown scenario 'no_such_scenario'") && e.contains("traverse"),
        "{e}"
    );
    let path = std::env::temp_dir().join(format!("flexid-bad-{}.toml", std::process::id()));
    let mut text = toml::to_string(&builtin::by_name("sweep").unwrap()).unwrap();
    text = text.replace("m1_kg = 50.0", "m1_kg = 50.0\nstiffnes = 3.0");
    std::fs::write(&path, text).unwrap();
    let e = Scenario::from_path(&path).unwrap_err().to_string();
    std::fs::remove_file(&path).unwrap();
    assert!(e.contains("stiffnes"), "{e}");
}

#[test]
fn traverse_resonance_falls_by_more_than_30_percent_along_the_travel() {
    let records = run(&builtin::by_name("traverse").unwrap());
    let at = |u: f64| {
        records
            .iter()
            .min_by(|a, b| (a.truth.u - u).abs().total_cmp(&(b.truth.u - u).abs()))
            .unwrap()
            .truth
    };
    let (start, end) = (at(0.0), at(0.8));
    assert!(
        start.u.abs() < 1e-3 && (end.u - 0.8).abs() < 1e-3,
        "the slide crosses its travel"
    );
    let drop = 1.0 - end.wn_rad_s / start.wn_rad_s;
    assert!(drop >= 0.30, "wn drops by {drop}");
    // Everywhere the truth follows the cantilever law of the slide position.
    for r in records.iter().step_by(997) {
        let s = (r.truth.u / 0.8).clamp(0.0, 1.0);
        let law = 2.0 * PI * 45.0 * (1.0 + 0.4 * s).powf(-1.5);
        assert!((r.truth.wn_rad_s / law - 1.0).abs() < 1e-12);
    }
}

#[test]
fn load_step_and_ageing_change_the_truth_as_declared() {
    let records = run(&builtin::by_name("load_change").unwrap());
    let before = records[49_990].truth;
    let after = records[50_010].truth;
    assert!((after.mu / before.mu - 1.3).abs() < 1e-9);
    // The slide moves by micrometres under the PRBS, so the profile moves wn by ~1e-5.
    assert!((after.wn_rad_s / before.wn_rad_s - 1.0 / 1.3f64.sqrt()).abs() < 1e-4);
    let records = run(&builtin::by_name("ageing").unwrap());
    let (t2, t12) = (records[20_000].truth, records[120_000].truth);
    // -1 %/s on K for 10 s: wn scales by sqrt(0.9).
    assert!((t12.wn_rad_s / t2.wn_rad_s - 0.9f64.sqrt()).abs() < 1e-4);
}

#[test]
fn controller_settles_after_the_step_and_tracks_the_traverse() {
    let records = run(&builtin::by_name("step_impact").unwrap());
    let settled = records[11_000].truth; // 1.1 s: 0.9 s after the step
    assert!((settled.u - 0.101).abs() < 1e-6, "slide at {}", settled.u);
    assert!(
        records
            .iter()
            .all(|r| r.truth.u.is_finite() && r.truth.y.is_finite())
    );
    let records = run(&builtin::by_name("traverse").unwrap());
    let max_speed = records.iter().map(|r| r.truth.du.abs()).fold(0.0, f64::max);
    assert!((0.09..0.13).contains(&max_speed), "speed {max_speed}");
}

#[test]
fn sensor_noise_and_bias_have_the_configured_statistics() {
    let mut s = builtin::by_name("parked_prbs").unwrap();
    s.duration_s = 5.0;
    s.sensors.acc_bias_m_s2 = 0.3;
    s.sensors.scale_resolution_m = 0.0;
    s.sensors.scale_noise_m = 2e-8;
    let records = run(&s);
    let stats = |e: Vec<f64>| {
        let n = e.len() as f64;
        let m = e.iter().sum::<f64>() / n;
        (
            m,
            (e.iter().map(|x| (x - m).powi(2)).sum::<f64>() / n).sqrt(),
        )
    };
    let (m, sd) = stats(
        records
            .iter()
            .map(|r| r.sample.ddy.unwrap() - r.truth.ddy)
            .collect(),
    );
    assert!(
        (m - 0.3).abs() < 0.01 && (sd / 0.1 - 1.0).abs() < 0.03,
        "acc {m} {sd}"
    );
    let (_, sd) = stats(
        records
            .iter()
            .map(|r| r.sample.f - r.truth.motor_force_n)
            .collect(),
    );
    assert!((sd / 1.0 - 1.0).abs() < 0.03, "force {sd}");
    let (_, sd) = stats(records.iter().map(|r| r.sample.u - r.truth.u).collect());
    assert!((sd / 2e-8 - 1.0).abs() < 0.03, "scale {sd}");
    // Quantisation: every scale reading on the 5 nm grid by default.
    let records = run(&Scenario {
        duration_s: 0.1,
        ..builtin::by_name("parked_prbs").unwrap()
    });
    for r in &records {
        let steps = r.sample.u / 5e-9;
        assert!((steps - steps.round()).abs() < 1e-6);
    }
}

#[test]
fn accelerometer_bandwidth_delays_the_measured_acceleration() {
    let mut s = builtin::by_name("sweep").unwrap();
    s.duration_s = 3.0;
    s.sensors = SensorConfig {
        acc_bandwidth_hz: Some(50.0),
        ..SensorConfig::ideal()
    };
    s.excitation = vec![Excitation::Sweep {
        amplitude_n: 100.0,
        f_start_hz: 50.0,
        f_end_hz: 50.0,
        start_s: 0.0,
        duration_s: 3.0,
        logarithmic: false,
    }];
    let records = run(&s);
    // At the corner frequency a first-order low-pass has gain 1/sqrt(2).
    let tail = &records[10_000..];
    let rms = |f: &dyn Fn(&Record) -> f64| {
        (tail.iter().map(|r| f(r).powi(2)).sum::<f64>() / tail.len() as f64).sqrt()
    };
    let ratio = rms(&|r| r.sample.ddy.unwrap()) / rms(&|r| r.truth.ddy);
    assert!((ratio - 0.5f64.sqrt()).abs() < 0.02, "gain {ratio}");
}

// ---- The working machine: machining, Stribeck friction, slow drive, dropouts, second
// mode, random draws.

/// `(a, b)` of the least-squares fit `x ≈ a sin(w t) + b cos(w t)` over whole samples.
fn amplitude_at(t: &[f64], x: &[f64], w: f64) -> f64 {
    let n = x.len() as f64;
    let s: f64 = t.iter().zip(x).map(|(t, x)| x * (w * t).sin()).sum::<f64>() * 2.0 / n;
    let c: f64 = t.iter().zip(x).map(|(t, x)| x * (w * t).cos()).sum::<f64>() * 2.0 / n;
    s.hypot(c)
}

#[test]
fn machining_force_has_its_mean_tooth_harmonics_broadband_and_ramps() {
    let s = builtin::by_name("machining").unwrap();
    let records = run(&Scenario {
        duration_s: 11.5,
        ..s.clone()
    });
    let at = |t: f64| {
        records[(t / s.sample_period_s).round() as usize]
            .truth
            .tcp_force_n
    };
    // Nothing before the engagement, nothing after it.
    assert_eq!(at(0.99), 0.0);
    assert_eq!(at(11.01), 0.0);
    // Fully engaged over 2-10 s: whole periods of 200 Hz (every 5 ms).
    let full: Vec<&Record> = records
        .iter()
        .filter(|r| (2.0..10.0).contains(&r.truth.t))
        .collect();
    let t: Vec<f64> = full.iter().map(|r| r.truth.t - 1.0).collect();
    let p: Vec<f64> = full.iter().map(|r| r.truth.tcp_force_n).collect();
    let mean = p.iter().sum::<f64>() / p.len() as f64;
    assert!((mean - 120.0).abs() < 1.0, "mean {mean}");
    let w = 2.0 * PI * 200.0;
    for (h, a) in [60.0, 30.0, 15.0].iter().enumerate() {
        let got = amplitude_at(&t, &p, (h + 1) as f64 * w);
        assert!((got - a).abs() < 1.0, "harmonic {}: {got} for {a}", h + 1);
    }
    // What is left is the broadband part: 25 N RMS (±5 %), band-limited (neighbouring
    // samples correlated as exp(-2π 1 kHz T) = 0.53).
    let rest: Vec<f64> = t
        .iter()
        .zip(&p)
        .map(|(t, p)| {
            p - 120.0
                - (1..=3)
                    .zip([60.0, 30.0, 15.0])
                    .map(|(h, a)| a * (h as f64 * w * t).sin())
                    .sum::<f64>()
        })
        .collect();
    let rms = (rest.iter().map(|x| x * x).sum::<f64>() / rest.len() as f64).sqrt();
    assert!((rms - 25.0).abs() < 1.25, "broadband RMS {rms}");
    let lag1 =
        rest.windows(2).map(|w| w[0] * w[1]).sum::<f64>() / rest.iter().map(|x| x * x).sum::<f64>();
    let expected = (-2.0 * PI * 1000.0 * 1e-4f64).exp();
    assert!((lag1 - expected).abs() < 0.05, "lag-1 correlation {lag1}");
    // Half-way up the ramp in and down the ramp out, the mean force is half engaged.
    let window_mean = |from: f64| {
        let v: Vec<f64> = records
            .iter()
            .filter(|r| (from..from + 0.01).contains(&r.truth.t))
            .map(|r| r.truth.tcp_force_n)
            .collect();
        v.iter().sum::<f64>() / v.len() as f64
    };
    for from in [1.245, 10.745] {
        let m = window_mean(from);
        assert!((m - 60.0).abs() < 15.0, "at {from} s: {m}");
    }
    // Seeded: the same scenario twice is the same force, another seed another one.
    let again = run(&Scenario {
        duration_s: 1.5,
        ..s.clone()
    });
    assert!(again.iter().zip(&records).all(|(a, b)| a == b));
    let other = run(&Scenario {
        duration_s: 1.5,
        seed: 7,
        ..s
    });
    assert_ne!(
        other.last().unwrap().truth.tcp_force_n,
        again.last().unwrap().truth.tcp_force_n
    );
}

/// Open-loop slide pushed by a constant TCP force under `friction`: its speed after 0.5 s.
fn speed_under_push(push_n: f64, friction: Friction) -> f64 {
    let plant = PlantConfig {
        friction: Some(friction),
        ..builtin::machine()
    };
    let mut s = free_axis(plant, 0.4, 0.5);
    s.initial_deflection_m = 0.0;
    s.tcp_forces = vec![TcpForce::Step {
        t_s: 0.0,
        force_n: push_n,
    }];
    run(&s).last().unwrap().truth.du
}

#[test]
fn stribeck_friction_holds_the_slide_between_coulomb_and_break_away() {
    let coulomb = Friction {
        viscous_n_s_per_m: 50.0,
        coulomb_n: 40.0,
        smoothing_m_per_s: 1e-3,
        stribeck: None,
    };
    let stribeck = Friction {
        stribeck: Some(Stribeck {
            static_n: 80.0,
            velocity_m_s: 5e-3,
        }),
        ..coulomb
    };
    // 60 N: above Coulomb, the slide runs away; below break-away, it only creeps (the
    // smoothed sign lets it creep at 1 mm/s atanh(60/80) at most).
    let free = speed_under_push(60.0, coulomb);
    let held = speed_under_push(60.0, stribeck);
    assert!(free > 0.05, "without Stribeck: {free} m/s");
    assert!(held.abs() < 1.5e-3, "with Stribeck: {held} m/s");
    // Above break-away it runs as with Coulomb alone, less the extra friction at low speed.
    let broken = speed_under_push(120.0, stribeck);
    let plain = speed_under_push(120.0, coulomb);
    assert!(
        broken > 0.5 * plain && broken <= plain,
        "{broken} vs {plain}"
    );
    // The reversals scenario carries it.
    let r = builtin::by_name("reversals").unwrap();
    let fr = r.plant.friction.unwrap();
    assert!(fr.stribeck.unwrap().static_n > fr.coulomb_n);
}

#[test]
fn reversals_move_back_and_forth_ten_times() {
    let records = run(&builtin::by_name("reversals").unwrap());
    let v: Vec<f64> = records.iter().map(|r| r.truth.du).collect();
    // Moves: stretches faster than 25 mm/s, counted with their direction.
    let mut moves = vec![];
    for w in v.windows(2) {
        if w[0].abs() < 0.025 && w[1].abs() >= 0.025 {
            moves.push(w[1].signum());
        }
    }
    assert_eq!(moves.len(), 10, "{moves:?}");
    assert!(moves.windows(2).all(|m| m[0] == -m[1]), "{moves:?}");
    let last = records.last().unwrap();
    assert!(
        (last.truth.u - builtin::PARK_M).abs() < 1e-4,
        "{}",
        last.truth.u
    );
}

#[test]
fn slow_drive_samples_at_1_khz_with_a_slow_biased_accelerometer_and_a_coarse_scale() {
    let s = builtin::by_name("slow_drive").unwrap();
    let records = run(&s);
    assert_eq!(records.len(), 10_000);
    assert_eq!(records[1].sample.t, 1e-3);
    for r in &records {
        let steps = r.sample.u / 5e-8;
        assert!((steps - steps.round()).abs() < 1e-6);
    }
    // Parked and stable: the slide stays within 0.1 mm of its place.
    let worst = records
        .iter()
        .map(|r| (r.truth.u - builtin::PARK_M).abs())
        .fold(0.0, f64::max);
    assert!(worst < 1e-4, "{worst} m");
    // The bias is the mean of the measured minus the true acceleration (the lag averages
    // out over 10 s of a bounded signal).
    let bias = records
        .iter()
        .map(|r| r.sample.ddy.unwrap() - r.truth.ddy)
        .sum::<f64>()
        / records.len() as f64;
    assert!((bias - 0.05).abs() < 0.01, "bias {bias}");
}

#[test]
fn dropouts_skip_samples_but_keep_true_time_stamps_and_the_noise() {
    let s = builtin::by_name("dropouts").unwrap();
    let mut sim = Simulator::new(&s).unwrap();
    let expected = sim.size_hint().0;
    let kept: Vec<Record> = sim.by_ref().collect();
    assert_eq!(kept.len(), expected, "size_hint is exact");
    let total = 100_000;
    let lost = total - kept.len();
    // 2 % at random plus two gaps of 400 samples.
    assert!((2400..=3000).contains(&lost), "{lost} lost");
    let gaps: Vec<f64> = kept
        .windows(2)
        .map(|w| w[1].sample.t - w[0].sample.t)
        .filter(|&d| d > 0.01)
        .collect();
    assert_eq!(gaps.len(), 2, "{gaps:?}");
    assert!(gaps.iter().all(|g| (0.04..0.0405).contains(g)), "{gaps:?}");
    // Every kept record is the no-loss record of its sample, bit for bit.
    let mut whole = s.clone();
    whole.sensors.dropouts = None;
    let all = run(&whole);
    for r in &kept {
        let k = (r.sample.t / 1e-4).round() as usize;
        assert_eq!(r.sample.t, k as f64 * 1e-4);
        assert_eq!(*r, all[k]);
    }
    // `is_dropped` names the lost ones.
    let sim = Simulator::new(&s).unwrap();
    assert_eq!(
        (0..total as u64).filter(|&k| sim.is_dropped(k)).count(),
        lost
    );
}

/// The free-free undamped frequencies of the chain `M1 -K- M2 -K3- M3`, from the symmetric
/// eigenproblem `M^-1/2 K M^-1/2` (independent of the simulator's closed form).
fn chain_frequencies(m: [f64; 3], k: f64, k3: f64) -> [f64; 2] {
    let stiffness = nalgebra::Matrix3::new(k, -k, 0.0, -k, k + k3, -k3, 0.0, -k3, k3);
    let d = nalgebra::Matrix3::from_diagonal(&nalgebra::Vector3::new(
        1.0 / m[0].sqrt(),
        1.0 / m[1].sqrt(),
        1.0 / m[2].sqrt(),
    ));
    let mut l: Vec<f64> = (d * stiffness * d)
        .symmetric_eigenvalues()
        .iter()
        .copied()
        .collect();
    l.sort_by(f64::total_cmp);
    [l[1].sqrt(), l[2].sqrt()]
}

#[test]
fn second_mode_truth_is_the_chain_s_first_resonance_as_a_two_mass_axis() {
    let s = builtin::by_name("second_mode").unwrap();
    let mode = s.plant.second_mode.unwrap();
    let truth = Simulator::new(&s).unwrap().next().unwrap().truth;
    // The chain at mid-travel: K from the cantilever law.
    let (m1, m2) = (50.0, 30.0);
    let m3 = mode.mass_ratio * m2;
    let wn0 = 2.0 * PI * 45.0;
    let k = m2 * wn0 * wn0 / (1.0f64 + 0.4 * 0.5).powi(3);
    let w3 = mode.frequency_ratio * wn0;
    let [w1, w2] = chain_frequencies([m1, m2, m3], k, m3 * w3 * w3);
    let second = truth.second_mode_rad_s.unwrap();
    assert!((second / w2 - 1.0).abs() < 1e-9, "{second} vs {w2}");
    assert!((truth.mu - (m2 + m3) / m1).abs() < 1e-12);
    assert_eq!(truth.m1_kg, m1);
    let wr = truth.wn_rad_s * (1.0 + truth.mu).sqrt();
    assert!((wr / w1 - 1.0).abs() < 1e-9, "{wr} vs {w1}");
    let ratio = w2 / w1;
    assert!(
        (2.5..4.0).contains(&ratio),
        "second mode at {ratio} x the first"
    );
    // Lightly damped; the equivalent xi near the first spring's.
    assert!((0.03..0.06).contains(&truth.xi), "{}", truth.xi);
    // The free response rings at the first resonance (damped frequency).
    let mut plant = s.plant.clone();
    plant.xi = 0.01;
    plant.second_mode = Some(SecondMode { xi: 0.01, ..mode });
    let records = run(&free_axis(plant, 0.4, 1.0));
    let t = records[0].truth;
    let got = free_frequency(&records);
    let want = predicted_free_frequency(t.wn_rad_s, t.xi, t.mu);
    assert!((got / want - 1.0).abs() < 5e-3, "{got} vs {want}");
    // Without the third mass nothing changes: no second mode in the truth.
    let plain = Simulator::new(&builtin::by_name("parked_prbs").unwrap())
        .unwrap()
        .next()
        .unwrap()
        .truth;
    assert_eq!(plain.second_mode_rad_s, None);
}

#[test]
fn new_scenario_values_are_refused_with_the_field_named() {
    type Mutation = Box<dyn FnOnce(&mut Scenario)>;
    let cases: Vec<(&str, Mutation)> = vec![
        (
            "plant.friction.stribeck.static_n = 10: must be >= plant.friction.coulomb_n",
            Box::new(|s| {
                s.plant.friction.as_mut().unwrap().stribeck = Some(Stribeck {
                    static_n: 10.0,
                    velocity_m_s: 1e-3,
                })
            }),
        ),
        (
            "plant.second_mode.frequency_ratio = 0.5",
            Box::new(|s| {
                s.plant.second_mode = Some(SecondMode {
                    mass_ratio: 0.1,
                    frequency_ratio: 0.5,
                    xi: 0.02,
                })
            }),
        ),
        (
            "sensors.dropouts.fraction = 0.7: must be < 0.5",
            Box::new(|s| {
                s.sensors.dropouts = Some(Dropouts {
                    fraction: 0.7,
                    gaps: 0,
                    gap_s: 0.0,
                })
            }),
        ),
        (
            "tcp_forces[0].ramp_s = 6",
            Box::new(|s| {
                s.tcp_forces = builtin::by_name("machining").unwrap().tcp_forces;
                if let TcpForce::Machining { ramp_s, .. } = &mut s.tcp_forces[0] {
                    *ramp_s = 6.0;
                }
            }),
        ),
    ];
    for (expected, mutate) in cases {
        let e = error_of(mutate);
        assert!(e.contains(expected), "{e} does not contain {expected}");
    }
}

#[test]
fn random_draws_stay_in_their_ranges_valid_and_bounded() {
    for name in builtin::all_names() {
        let base = builtin::by_name(name).unwrap();
        for seed in 0..6 {
            let s = builtin::draw(name, seed).unwrap();
            s.validate().unwrap();
            assert_eq!(s, builtin::draw(name, seed).unwrap(), "{name}: seeded");
            let p = &s.plant;
            assert!((30.0..80.0).contains(&p.m1_kg), "{name}: {}", p.m1_kg);
            assert!((0.3..1.0).contains(&p.mu) && (25.0..60.0).contains(&p.fn_hz));
            assert!((0.02..0.08).contains(&p.xi));
            assert_ne!(s.seed, base.seed);
            // Force levels within ±30 % of the scenario's.
            for (e, e0) in s.excitation.iter().zip(&base.excitation) {
                if let (
                    Excitation::Prbs { amplitude_n: a, .. },
                    Excitation::Prbs {
                        amplitude_n: a0, ..
                    },
                ) = (e, e0)
                {
                    assert!((0.7..1.3).contains(&(a / a0)), "{name}: {a} vs {a0}");
                }
            }
            // A second of it stays bounded: the slide within 5 mm of its set-point path's
            // range, everything finite.
            let records = run(&Scenario {
                duration_s: 1.0,
                ..s.clone()
            });
            for r in &records {
                let t = r.truth;
                assert!(t.u.is_finite() && t.y.is_finite() && t.ddy.is_finite());
                assert!(
                    (-0.005..0.805).contains(&t.u),
                    "{name} seed {seed}: u {}",
                    t.u
                );
            }
        }
    }
    assert!(builtin::draw("no_such", 1).is_none());
}
