//! The built-in scenarios, by name.
//!
//! All but `step_impact` run on one simulated machine: a 50 kg slide carrying a 30 kg
//! headstock (`mu = 0.6`) on a cantilever whose free length grows along the 0.8 m travel
//! (`K ∝ 1/(1 + 0.4 s)^3`), so `fn` falls from 45 Hz at `s = 0` to 27 Hz at `s = 1`
//! (-40 %). `step_impact` is the paper's test bed: a beam with a mass at its end,
//! 40 Hz everywhere.
//!
//! The last five are a *working* machine, each adding one hostile condition the
//! identifiers must survive (or say they cannot): `machining` (a cutting force with
//! tooth-passing harmonics and a broadband part), `reversals` (strong Coulomb and Stribeck
//! friction through ten direction changes), `slow_drive` (a 1 kHz drive with a slow,
//! biased accelerometer and a coarse scale), `dropouts` (lost samples and two gaps) and
//! `second_mode` (a third mass: a second mode at 3.2 times the first).
//! [`draw`] redraws the plant, the force levels and the noise of any of them.
//!
//! Some 500 lines: one short constructor per scenario, read as a catalogue.

use super::scenario::*;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The names of the built-in scenarios, in the order `flexid scenarios` lists them.
pub const NAMES: [&str; 8] = [
    "step_impact",
    "sweep",
    "parked_prbs",
    "parked_quiet",
    "traverse",
    "load_change",
    "ageing",
    "cutting",
];

/// The built-in scenarios of a working machine (also resolved by [`by_name`]). Kept apart
/// from [`NAMES`] for now: code that iterates `NAMES` assumes the default 100 µs period and
/// sensors, which `slow_drive` and `dropouts` break on purpose.
pub const WORKING: [&str; 5] = [
    "machining",
    "reversals",
    "slow_drive",
    "dropouts",
    "second_mode",
];

/// Every built-in name: [`NAMES`] then [`WORKING`].
pub fn all_names() -> impl Iterator<Item = &'static str> {
    NAMES.into_iter().chain(WORKING)
}

/// Where the parked scenarios hold the slide [m] (mid-travel).
pub const PARK_M: f64 = 0.4;

/// The built-in scenario `name`, if there is one.
pub fn by_name(name: &str) -> Option<Scenario> {
    let s = match name {
        "step_impact" => step_impact(),
        "sweep" => sweep(),
        "parked_prbs" => parked_prbs(),
        "parked_quiet" => parked_quiet(),
        "traverse" => traverse(),
        "load_change" => load_change(),
        "ageing" => ageing(),
        "cutting" => cutting(),
        "machining" => machining(),
        "reversals" => reversals(),
        "slow_drive" => slow_drive(),
        "dropouts" => dropouts(),
        "second_mode" => second_mode(),
        _ => return None,
    };
    debug_assert!(s.validate().is_ok(), "built-in scenario {name} is invalid");
    Some(s)
}

/// The machine of all built-in scenarios but `step_impact`.
pub fn machine() -> PlantConfig {
    PlantConfig {
        m1_kg: 50.0,
        mu: 0.6,
        fn_hz: 45.0,
        xi: 0.05,
        travel_m: [0.0, 0.8],
        profile: StiffnessProfile::Cantilever { a: 0.4 },
        damping: DampingLaw::ConstantRatio,
        friction: None,
        changes: vec![],
        second_mode: None,
        slide_force_noise_n: 0.0,
    }
}

fn base(name: &str, description: &str, duration_s: f64, plant: PlantConfig) -> Scenario {
    Scenario {
        name: name.into(),
        description: description.into(),
        duration_s,
        sample_period_s: 1e-4,
        substeps: 2,
        seed: 1,
        plant,
        drive: DriveConfig::default(),
        sensors: SensorConfig::default(),
        controller: Some(ControllerConfig::default()),
        setpoint: SetpointConfig {
            start_m: PARK_M,
            segments: vec![],
            repeat: false,
        },
        excitation: vec![],
        tcp_forces: vec![],
        initial_deflection_m: 0.0,
    }
}

fn prbs(amplitude_n: f64) -> Excitation {
    Excitation::Prbs {
        amplitude_n,
        bit_period_s: 1e-3,
        order: 15,
        start_s: 0.0,
        duration_s: None,
    }
}

fn step_impact() -> Scenario {
    let mut s = base(
        "step_impact",
        "paper's figure 4: 1 mm position step at 0.2 s, 300 N impact on the TCP 1 s later (40 Hz test bed)",
        2.5,
        PlantConfig {
            fn_hz: 40.0,
            profile: StiffnessProfile::Constant,
            ..machine()
        },
    );
    s.setpoint = SetpointConfig {
        start_m: 0.1,
        segments: vec![
            Segment::Dwell { duration_s: 0.2 },
            Segment::Step { to_m: 0.101 },
        ],
        repeat: false,
    };
    s.tcp_forces = vec![TcpForce::Impact {
        t_s: 1.2,
        peak_n: 300.0,
        duration_s: 2e-3,
    }];
    s
}

fn sweep() -> Scenario {
    let mut s = base(
        "sweep",
        "axis parked mid-travel, 100 N logarithmic sine sweep 5-120 Hz over 20 s through the resonance",
        21.0,
        machine(),
    );
    s.excitation = vec![Excitation::Sweep {
        amplitude_n: 100.0,
        f_start_hz: 5.0,
        f_end_hz: 120.0,
        start_s: 0.5,
        duration_s: 20.0,
        logarithmic: true,
    }];
    s
}

fn parked_prbs() -> Scenario {
    let mut s = base(
        "parked_prbs",
        "axis parked mid-travel, 50 N PRBS (1 ms bits) on the force command, no TCP force",
        10.0,
        machine(),
    );
    s.excitation = vec![prbs(50.0)];
    s
}

fn parked_quiet() -> Scenario {
    base(
        "parked_quiet",
        "axis parked mid-travel with no excitation at all: the data carry no information",
        10.0,
        machine(),
    )
}

fn traverse() -> Scenario {
    let mut plant = machine();
    plant.friction = Some(Friction {
        viscous_n_s_per_m: 50.0,
        coulomb_n: 20.0,
        smoothing_m_per_s: 1e-3,
        stribeck: None,
    });
    let mut s = base(
        "traverse",
        "slide crosses its 0.8 m travel and back at 0.1 m/s under 40 N PRBS; fn falls 45 -> 27 Hz",
        20.0,
        plant,
    );
    let mv = |to_m| Segment::Move {
        to_m,
        max_velocity_m_s: 0.1,
        max_acceleration_m_s2: 1.0,
        max_jerk_m_s3: Some(20.0),
    };
    s.setpoint = SetpointConfig {
        start_m: 0.0,
        segments: vec![
            Segment::Dwell { duration_s: 0.5 },
            mv(0.8),
            Segment::Dwell { duration_s: 0.5 },
            mv(0.0),
        ],
        repeat: true,
    };
    s.excitation = vec![prbs(40.0)];
    s
}

fn load_change() -> Scenario {
    let mut plant = machine();
    plant.changes = vec![Change::LoadStep {
        t_s: 5.0,
        m2_factor: 1.3,
    }];
    let mut s = base(
        "load_change",
        "axis parked mid-travel under 50 N PRBS; M2 +30 % at 5 s (a load clamped on)",
        10.0,
        plant,
    );
    s.excitation = vec![prbs(50.0)];
    s
}

fn ageing() -> Scenario {
    let mut plant = machine();
    plant.changes = vec![Change::Ageing {
        start_s: 2.0,
        stiffness_rate_per_s: -0.01,
    }];
    let mut s = base(
        "ageing",
        "axis parked mid-travel under 50 N PRBS; stiffness drifts -1 %/s from 2 s (ageing, compressed)",
        20.0,
        plant,
    );
    s.excitation = vec![prbs(50.0)];
    s
}

fn cutting() -> Scenario {
    let mut plant = machine();
    plant.friction = Some(Friction {
        viscous_n_s_per_m: 100.0,
        coulomb_n: 30.0,
        smoothing_m_per_s: 1e-3,
        stribeck: None,
    });
    let mut s = base(
        "cutting",
        "feed move 0.2 -> 0.4 m at 20 mm/s while milling: 150 N mean + 80 N at 120 Hz on the TCP, 20 N PRBS",
        12.0,
        plant,
    );
    s.setpoint = SetpointConfig {
        start_m: 0.2,
        segments: vec![
            Segment::Dwell { duration_s: 0.5 },
            Segment::Move {
                to_m: 0.4,
                max_velocity_m_s: 0.02,
                max_acceleration_m_s2: 0.5,
                max_jerk_m_s3: Some(10.0),
            },
        ],
        repeat: false,
    };
    s.tcp_forces = vec![TcpForce::Cutting {
        start_s: 1.0,
        duration_s: 10.0,
        mean_n: 150.0,
        amplitude_n: 80.0,
        frequency_hz: 120.0,
    }];
    s.excitation = vec![prbs(20.0)];
    s
}

/// Milling while feeding: the slide feeds 0.2 -> 0.44 m at 20 mm/s (friction as in
/// `cutting`) while a 4-tooth cutter at 3000 rpm engages over 0.5 s, cuts for 9 s and
/// disengages over 0.5 s: 120 N mean force on the TCP, tooth passing at 200 Hz with
/// 60 / 30 / 15 N at 200 / 400 / 600 Hz, and a 25 N RMS broadband part (white noise
/// through a 1 kHz low-pass); a 30 N PRBS on the force command throughout.
fn machining() -> Scenario {
    let mut plant = machine();
    plant.friction = Some(Friction {
        viscous_n_s_per_m: 100.0,
        coulomb_n: 30.0,
        smoothing_m_per_s: 1e-3,
        stribeck: None,
    });
    let mut s = base(
        "machining",
        "milling while feeding at 20 mm/s: 120 N mean, 200/400/600 Hz tooth passing, 25 N broadband on the TCP, ramped in and out; 30 N PRBS",
        12.0,
        plant,
    );
    s.setpoint = SetpointConfig {
        start_m: 0.2,
        segments: vec![
            Segment::Dwell { duration_s: 0.5 },
            Segment::Move {
                to_m: 0.44,
                max_velocity_m_s: 0.02,
                max_acceleration_m_s2: 0.5,
                max_jerk_m_s3: Some(10.0),
            },
        ],
        repeat: false,
    };
    s.tcp_forces = vec![TcpForce::Machining {
        start_s: 1.0,
        duration_s: 10.0,
        ramp_s: 0.5,
        mean_n: 120.0,
        tooth_hz: 200.0,
        harmonics_n: [60.0, 30.0, 15.0],
        broadband_rms_n: 25.0,
        broadband_hz: 1000.0,
    }];
    s.excitation = vec![prbs(30.0)];
    s
}

/// Ten short back-and-forth moves (0.40 <-> 0.42 m at 50 mm/s, 0.2 s dwells) at mid-travel
/// under strong friction: 40 N Coulomb, 80 N break-away falling to Coulomb over 5 mm/s
/// (Stribeck), 50 N s/m viscous; a 40 N PRBS throughout.
fn reversals() -> Scenario {
    let mut plant = machine();
    plant.friction = Some(Friction {
        viscous_n_s_per_m: 50.0,
        coulomb_n: 40.0,
        smoothing_m_per_s: 1e-3,
        stribeck: Some(Stribeck {
            static_n: 80.0,
            velocity_m_s: 5e-3,
        }),
    });
    let mut s = base(
        "reversals",
        "ten 20 mm back-and-forth moves at 50 mm/s around mid-travel; 40 N Coulomb + 80 N Stribeck break-away; 40 N PRBS",
        10.0,
        plant,
    );
    let mv = |to_m| Segment::Move {
        to_m,
        max_velocity_m_s: 0.05,
        max_acceleration_m_s2: 1.0,
        max_jerk_m_s3: Some(20.0),
    };
    let mut segments = vec![Segment::Dwell { duration_s: 0.5 }];
    for _ in 0..5 {
        segments.extend([
            mv(0.42),
            Segment::Dwell { duration_s: 0.2 },
            mv(PARK_M),
            Segment::Dwell { duration_s: 0.2 },
        ]);
    }
    s.setpoint = SetpointConfig {
        start_m: PARK_M,
        segments,
        repeat: false,
    };
    s.excitation = vec![prbs(40.0)];
    s
}

/// A slower drive: samples at 1 kHz (integrated in 10 steps each), an accelerometer with
/// a 300 Hz first-order bandwidth and a 0.05 m/s² bias, a 50 nm scale; parked mid-travel
/// under a 50 N PRBS (2 ms bits).
fn slow_drive() -> Scenario {
    let mut s = base(
        "slow_drive",
        "1 kHz drive: accelerometer 300 Hz bandwidth and 0.05 m/s² bias, 50 nm scale; parked, 50 N PRBS",
        10.0,
        machine(),
    );
    s.sample_period_s = 1e-3;
    s.substeps = 10;
    s.sensors.acc_bandwidth_hz = Some(300.0);
    s.sensors.acc_bias_m_s2 = 0.05;
    s.sensors.scale_resolution_m = 5e-8;
    s.excitation = vec![Excitation::Prbs {
        amplitude_n: 50.0,
        bit_period_s: 2e-3,
        order: 15,
        start_s: 0.0,
        duration_s: None,
    }];
    s
}

/// `parked_prbs` with a lossy acquisition: 2 % of the samples lost at random and two
/// 40 ms gaps (`sensors.dropouts`); the records keep their true time stamps.
fn dropouts() -> Scenario {
    let mut s = parked_prbs();
    s.name = "dropouts".into();
    s.description =
        "parked_prbs with 2 % of the samples lost at random and two 40 ms gaps in the recording"
            .into();
    s.sensors.dropouts = Some(Dropouts {
        fraction: 0.02,
        gaps: 2,
        gap_s: 0.04,
    });
    s
}

/// A second structural mode: a 3 kg mass (`0.1 M2`) on the TCP whose own frequency is
/// 2.8 times the first spring's at the start of the travel (`xi = 0.03`), parked
/// mid-travel under a 50 N PRBS. The first resonance (given in the truth as the equivalent
/// two-mass `wn, xi, M1, mu`, see `Plant::modal_truth`) is at 42 Hz there, the second mode
/// at 133 Hz (3.2 times; 2.8-3.5 times over the `mu` of `draw`).
fn second_mode() -> Scenario {
    let mut plant = machine();
    plant.second_mode = Some(SecondMode {
        mass_ratio: 0.1,
        frequency_ratio: 2.8,
        xi: 0.03,
    });
    let mut s = base(
        "second_mode",
        "parked_prbs on an axis with a second mode: 3 kg on the TCP, 133 Hz, 3.2 times the first resonance (42 Hz)",
        10.0,
        plant,
    );
    s.excitation = vec![prbs(50.0)];
    s
}

/// The built-in scenario `name` with its plant, force levels and noise redrawn from
/// `seed`: `M1` uniform in 30-80 kg, `mu` in 0.3-1.0, `fn` (at the start of the travel)
/// in 25-60 Hz, `xi` in 0.02-0.08; the excitation amplitudes and the TCP forces each
/// scaled by one factor in 0.7-1.3; a new noise seed. The controller follows the mass
/// (acceleration feed-forward `M1 + M2 (+ M3)`, velocity gain 100/s times that mass, as the
/// built-in machine's 8000 N s/m for 80 kg). Everything else is the scenario's own.
pub fn draw(name: &str, seed: u64) -> Option<Scenario> {
    let mut s = by_name(name)?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let p = &mut s.plant;
    p.m1_kg = rng.random_range(30.0..80.0);
    p.mu = rng.random_range(0.3..1.0);
    p.fn_hz = rng.random_range(25.0..60.0);
    p.xi = rng.random_range(0.02..0.08);
    if let StiffnessProfile::Table { points } = &mut p.profile {
        // Keep the table's shape around the new frequency.
        let r = p.fn_hz / points[0][1];
        points.iter_mut().for_each(|q| q[1] *= r);
    }
    let excitation = rng.random_range(0.7..1.3);
    let forces = rng.random_range(0.7..1.3);
    s.seed = rng.random();
    let third = p.second_mode.map_or(0.0, |m| m.mass_ratio);
    let mass = p.m1_kg * (1.0 + p.mu * (1.0 + third));
    if let Some(c) = &mut s.controller {
        c.acceleration_feedforward_kg = mass;
        c.velocity_gain_n_s_per_m = 100.0 * mass;
    }
    for e in &mut s.excitation {
        match e {
            Excitation::Prbs { amplitude_n, .. } | Excitation::Sweep { amplitude_n, .. } => {
                *amplitude_n *= excitation
            }
            Excitation::Multisine { rms_n, .. } => *rms_n *= excitation,
        }
    }
    for f in &mut s.tcp_forces {
        match f {
            TcpForce::Impact { peak_n, .. } => *peak_n *= forces,
            TcpForce::Step { force_n, .. } => *force_n *= forces,
            TcpForce::Cutting {
                mean_n,
                amplitude_n,
                ..
            } => {
                *mean_n *= forces;
                *amplitude_n *= forces;
            }
            TcpForce::Machining {
                mean_n,
                harmonics_n,
                broadband_rms_n,
                ..
            } => {
                *mean_n *= forces;
                harmonics_n.iter_mut().for_each(|a| *a *= forces);
                *broadband_rms_n *= forces;
            }
        }
    }
    debug_assert!(s.validate().is_ok(), "drawn scenario {name} is invalid");
    Some(s)
}
