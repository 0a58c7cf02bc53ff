//! The wire forms of the shapes the integration tests meet rarely.

use super::*;
use crate::ident::consistency::Verdict;
use crate::pipeline::Event;
use serde_json::json;

#[test]
fn health_entries_are_flat_with_their_issue_first_named() {
    let entry = |h: HealthIssue| serde_json::to_value(HealthEntry::from(&h)).unwrap();
    let stuck = HealthIssue::Stuck {
        channel: "ddy",
        since_t: 1.5,
        samples: 1200,
    };
    assert_eq!(
        entry(stuck),
        json!({"issue": "stuck", "channel": "ddy", "since_t": 1.5, "samples": 1200, "detail": stuck.to_string()})
    );
    let undecided = HealthIssue::Accelerometer {
        verdict: Verdict::Undecided,
    };
    assert_eq!(
        entry(undecided),
        json!({"issue": "accelerometer", "detail": undecided.to_string()})
    );
    let flipped = HealthIssue::Accelerometer {
        verdict: Verdict::SignFlipped { correlation: -0.9 },
    };
    assert_eq!(
        entry(flipped),
        json!({"issue": "accelerometer_sign_flipped", "correlation": -0.9, "detail": flipped.to_string()})
    );
}

#[test]
fn an_event_carries_its_kind() {
    let gap = Event::Gap {
        t: 2.0,
        missing: 3,
        restarted: false,
    };
    let e = EventWire::from(&gap);
    assert_eq!(e.name(), "gap");
    assert_eq!(
        serde_json::to_value(e).unwrap(),
        json!({"kind": "gap", "t": 2.0, "missing": 3, "restarted": false})
    );
    let p = ModalParams::from_fn_hz(40.0, 0.05, 40.0, 0.8).unwrap();
    let swap = Event::Swap(crate::pipeline::SwapRecord {
        t: 1.0,
        version: 4,
        params: p,
    });
    let v = serde_json::to_value(EventWire::from(&swap)).unwrap();
    assert_eq!(
        v,
        json!({"kind": "swap", "t": 1.0, "version": 4, "parameters": serde_json::to_value(Params::from(&p)).unwrap()})
    );
    assert!((v["parameters"]["fn_hz"].as_f64().unwrap() - 40.0).abs() < 1e-12);
}
