//! The built-in scenarios, by name.
//!
//! All but `step_impact` run on one simulated machine: a 50 kg slide carrying a 30 kg
//! headstock (`mu = 0.6`) on a cantilever whose free length grows along the 0.8 m travel
//! (`K ∝ 1/(1 + 0.4 s)^3`), so `fn` falls from 45 Hz at `s = 0` to 27 Hz at `s = 1`
//! (-40 %). `step_impact` is the paper's test bed: a beam with a mass at its end,
//! 40 Hz everywhere.

use super::scenario::*;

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
