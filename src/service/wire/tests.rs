//! The wire forms of the shapes the integration tests meet rarely.

use super::*;
use crate::pipeline::Event;
use serde_json::json;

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
