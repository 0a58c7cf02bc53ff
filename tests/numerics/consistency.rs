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

/// Every built-in scenario, four parameter draws each: healthy sensors are never flagged.
/// The check judges only where the slide accelerates (it compares the scale's second
/// difference with the accelerometer at low frequency): there — `traverse`'s travel and
/// `reversals`' short moves — it must decide, and find the gain 1 within 1 % (measured:
/// within 0.3 %). Parked axes and `machining`'s steady feed leave it `Undecided`, which
/// is asserted too: a verdict there would be a guess.
#[test]
fn healthy_sensors_are_never_flagged_and_an_accelerating_slide_is_judged() {
    for name in builtin::all_names() {
        for seed in 0..4 {
            let mut s = builtin::draw(name, seed).unwrap();
            s.duration_s = s.duration_s.min(10.0);
            let samples: Vec<Sample> = Simulator::new(&s).unwrap().map(|r| r.sample).collect();
            let mut c = AccelerometerCheck::new(ConsistencyConfig::default(), s.sample_period_s);
            for x in &samples {
                c.update(x.u, x.ddy.unwrap());
            }
            let v = c.verdict();
            println!("{name} draw {seed}: {v:?}");
            if ["traverse", "reversals"].contains(&name) {
                assert!(
                    matches!(v, Verdict::Consistent { correlation, gain }
                        if correlation > 0.95 && (gain - 1.0).abs() < 0.01),
                    "{name} draw {seed}: {v:?}"
                );
            } else {
                assert_eq!(v, Verdict::Undecided, "{name} draw {seed}");
            }
        }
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
