//! The accelerometer-against-scale check: silent on every built-in scenario's healthy
//! sensors, and it names a flipped sign, a wrong gain and an unrelated signal on a moving
//! axis; the pipeline reports it in its health.

use flexid::Sample;
use flexid::ident::consistency::{AccelerometerCheck, ConsistencyConfig, Verdict};
use flexid::pipeline::{AxisConfig, AxisPipeline, HealthIssue};
use flexid::sim::{Simulator, builtin};

fn samples(name: &str, duration: f64) -> Vec<Sample> {
    let s = flexid::sim::Scenario {
        duration_s: duration,
        ..builtin::by_name(name).unwrap()
    };
    Simulator::new(&s).unwrap().map(|r| r.sample).collect()
}

fn verdict(samples: &[Sample], ddy: impl Fn(usize, &Sample) -> f64) -> Verdict {
    let mut c = AccelerometerCheck::new(ConsistencyConfig::default(), 1e-4);
    for (k, s) in samples.iter().enumerate() {
        c.update(s.u, ddy(k, s));
    }
    c.verdict()
}

#[test]
fn healthy_sensors_are_never_flagged() {
    for name in builtin::NAMES {
        let s = samples(name, 10.0);
        let v = verdict(&s, |_, s| s.ddy.unwrap());
        println!("{name}: {v:?}");
        assert!(
            matches!(v, Verdict::Undecided | Verdict::Consistent { .. }),
            "{name}: {v:?}"
        );
    }
    // On the moving axis it decides, and finds gain 1.
    match verdict(&samples("traverse", 10.0), |_, s| s.ddy.unwrap()) {
        Verdict::Consistent { correlation, gain } => {
            assert!(
                correlation > 0.95 && (gain - 1.0).abs() < 0.05,
                "{correlation} {gain}"
            )
        }
        v => panic!("traverse: {v:?}"),
    }
}

#[test]
fn a_flipped_sign_a_wrong_gain_and_an_unrelated_signal_are_named() {
    let s = samples("traverse", 10.0);
    let quiet = samples("parked_prbs", 10.0);
    let flipped = verdict(&s, |_, s| -s.ddy.unwrap());
    let gain = verdict(&s, |_, s| 9.81 * s.ddy.unwrap()); // a sensitivity off by g
    let unrelated = verdict(&s, |k, _| quiet[k].ddy.unwrap());
    println!("flipped {flipped:?}, gain {gain:?}, unrelated {unrelated:?}");
    assert!(matches!(flipped, Verdict::SignFlipped { correlation } if correlation < -0.95));
    assert!(matches!(gain, Verdict::GainOff { gain } if (gain / 9.81 - 1.0).abs() < 0.05));
    assert!(matches!(unrelated, Verdict::Unrelated { .. }));
}

#[test]
fn the_pipeline_reports_a_flipped_accelerometer_in_its_health() {
    let s = samples("traverse", 6.0);
    let mut p = AxisPipeline::new(AxisConfig::new(
        1e-4,
        flexid::service::api::default_initial(),
    ))
    .unwrap();
    let flipped: Vec<Sample> = s
        .iter()
        .map(|s| Sample {
            ddy: s.ddy.map(|a| -a),
            ..*s
        })
        .collect();
    p.apply(&flipped).unwrap();
    let health = p.health();
    assert!(
        health.iter().any(|h| matches!(
            h,
            HealthIssue::Accelerometer {
                verdict: Verdict::SignFlipped { .. }
            }
        )),
        "{health:?}"
    );
    println!(
        "{}",
        health
            .iter()
            .map(|h| h.to_string())
            .collect::<Vec<_>>()
            .join("; ")
    );
}
