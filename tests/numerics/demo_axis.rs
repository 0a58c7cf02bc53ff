//! What `flexid demo` shows a new user (issue 15): the simulated `traverse` axis, looped,
//! into an axis created as the demo creates it (the generic initial guess, 10 kHz, both
//! identifiers). For ten minutes of simulated time: no axis-change alarm (its M1 and mu never
//! change and its resonance follows the slide as the drift map learns it), and no observer
//! swapped in more than 2 % off the simulated truth in M1 or mu — at the travel reversals
//! too, where friction used to pull the masses off (56.7 kg and 0.736 against 50 and 0.6).

use flexid::pipeline::{AxisConfig, AxisPipeline, Event};
use flexid::sim::{Simulator, Truth, builtin};

/// Simulated minutes (`FLEXID_DEMO_MINUTES`, default 10, the figure).
fn minutes() -> f64 {
    std::env::var("FLEXID_DEMO_MINUTES")
        .ok()
        .and_then(|s| s.parse().ok())
        .filter(|&m: &f64| m > 0.0)
        .unwrap_or(10.0)
}

#[test]
fn the_demo_axis_raises_no_alarm_and_swaps_in_no_wrong_observer() {
    let scenario = builtin::by_name("traverse").unwrap();
    let mut sim = Simulator::new(&scenario).unwrap();
    let cfg = AxisConfig::new(
        scenario.sample_period_s,
        flexid::service::api::default_initial(),
    );
    let mut axis = AxisPipeline::new(cfg).unwrap();
    let chunk = 1000;
    let total = (minutes() * 60.0 / scenario.sample_period_s) as usize;
    let mut seen = 0u64;
    let mut checked = 0usize;
    let mut worst = [0.0f64; 2];
    let mut wrong = vec![];
    for _ in 0..total / chunk {
        let records: Vec<_> = (0..chunk).map(|_| sim.step()).collect();
        let batch: Vec<_> = records.iter().map(|r| r.sample).collect();
        axis.apply(&batch).unwrap();
        let (swaps, next) = axis.swaps_since(seen);
        seen = next;
        for swap in swaps {
            // The truth when the estimate behind the swap was made (within this chunk or
            // just before it: the truth's masses move slowly if at all).
            let truth: &Truth = &records
                .iter()
                .min_by(|a, b| {
                    (a.truth.t - swap.t)
                        .abs()
                        .total_cmp(&(b.truth.t - swap.t).abs())
                })
                .unwrap()
                .truth;
            let err = [
                swap.params.m1() / truth.m1_kg - 1.0,
                swap.params.mu() / truth.mu - 1.0,
            ];
            for (w, e) in worst.iter_mut().zip(err) {
                *w = w.max(e.abs());
            }
            checked += 1;
            // The first swaps are made while the identifiers converge from the generic
            // guess (50 Hz, 100 kg, mu 0.5); the gate lets them through once trusted.
            if truth.t > 5.0 && err.iter().any(|e| e.abs() > 0.02) {
                let e = axis.ekf().unwrap();
                wrong.push(format!(
                    "t {:.2} s at u {:.3} m, v {:+.4}: M1 {:+.2} %, mu {:+.2} % (EKF now {} M1 {:+.2} % ±{:.2}, mu {:+.2} % ±{:.2}; active {:?})",
                    swap.t,
                    truth.u,
                    truth.du,
                    100.0 * err[0],
                    100.0 * err[1],
                    e.status.as_str(),
                    100.0 * (e.params.m1() / truth.m1_kg - 1.0),
                    100.0 * e.std.m1_kg / truth.m1_kg,
                    100.0 * (e.params.mu() / truth.mu - 1.0),
                    100.0 * e.std.mu / truth.mu,
                    axis.active().map(|a| format!("{a:?}"))
                ));
            }
        }
    }
    let alarms: Vec<_> = axis
        .events()
        .filter_map(|e| match e {
            Event::Alarm(a) => Some(format!("{a:?}")),
            _ => None,
        })
        .collect();
    println!(
        "demo axis, {} min: {checked} swaps, worst M1 {:.2} %, mu {:.2} % (after 5 s); {} alarms; refused {:?}",
        minutes(),
        100.0 * worst[0],
        100.0 * worst[1],
        alarms.len(),
        axis.retuner().refused()
    );
    assert!(checked > 0, "no swap at all in {} min", minutes());
    assert!(alarms.is_empty(), "{} alarms: {alarms:?}", alarms.len());
    let shown = wrong.len().min(20);
    assert!(
        wrong.is_empty(),
        "{} swaps more than 2 % off in M1 or mu; the first {shown}:\n{}",
        wrong.len(),
        wrong[..shown].join("\n")
    );
}
