//! The two-mass model against the independent reference (`tests/data/observer_reference.json`,
//! copied from the project's shared reference: scipy and 50-digit mpmath) and closed forms.

use flexid::model::{ModalParams, PhysicalParams};
use serde_json::Value;

fn reference() -> Value {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/observer_reference.json"
    ))
    .unwrap();
    serde_json::from_str(&text).unwrap()
}

fn matrix(v: &Value) -> Vec<Vec<f64>> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|row| {
            row.as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap())
                .collect()
        })
        .collect()
}

fn assert_close<const R: usize, const C: usize>(
    name: &str,
    got: &nalgebra::SMatrix<f64, R, C>,
    want: &[Vec<f64>],
) {
    assert_eq!(want.len(), R, "{name} rows");
    for (i, row) in want.iter().enumerate() {
        assert_eq!(row.len(), C, "{name} columns");
        for (j, &w) in row.iter().enumerate() {
            let g = got[(i, j)];
            assert!(
                (g - w).abs() <= 1e-14 * w.abs().max(1.0),
                "{name}[{i}][{j}] = {g}, reference {w}"
            );
        }
    }
}

#[test]
fn continuous_matrices_match_the_reference() {
    let r = reference();
    let p = &r["parameters"];
    let params = ModalParams::new(
        p["wn"].as_f64().unwrap(),
        p["xi"].as_f64().unwrap(),
        p["M1"].as_f64().unwrap(),
        p["mu"].as_f64().unwrap(),
    )
    .unwrap();
    let m = params.continuous();
    assert_close("A", &m.A, &matrix(&r["A"]));
    assert_close("B", &m.B, &matrix(&r["B"]));
    assert_close("C", &m.C, &matrix(&r["C"]));
}

#[test]
fn physical_and_modal_forms_round_trip() {
    let p = ModalParams::from_fn_hz(40.0, 0.05, 50.0, 0.6).unwrap();
    let phys = p.physical();
    assert!((phys.m2 - 30.0).abs() < 1e-12);
    assert!((phys.k - 30.0 * p.wn().powi(2)).abs() < 1e-6);
    assert!((phys.c - 2.0 * 0.05 * p.wn() * 30.0).abs() < 1e-9);
    let back = ModalParams::from_physical(&phys).unwrap();
    for (a, b) in [
        (back.wn(), p.wn()),
        (back.xi(), p.xi()),
        (back.m1(), p.m1()),
        (back.mu(), p.mu()),
    ] {
        assert!((a / b - 1.0).abs() < 1e-14);
    }
    assert!((p.total_mass() - 80.0).abs() < 1e-12);
}

#[test]
fn transfer_functions_have_their_closed_form_features() {
    let p = ModalParams::from_fn_hz(40.0, 0.05, 50.0, 0.6).unwrap();
    // Y/U is 1 at DC and has magnitude 1/(2 xi) * sqrt(1 + 4 xi²) at wn.
    assert!((p.y_over_u(1e-6).norm() - 1.0).abs() < 1e-9);
    let at_wn = p.y_over_u(p.wn()).norm();
    assert!((at_wn - (1.0 + 4.0 * 0.0025f64).sqrt() / 0.1).abs() < 1e-9);
    // Far below the modes the slide is a rigid body 1/(Mt s²).
    let w = 1e-3;
    assert!((p.u_over_f(w).norm() * 80.0 * w * w - 1.0).abs() < 1e-6);
    // U/F = (Y''/F) / (s² Y/U).
    let w = 300.0;
    let s2 = nalgebra::Complex::new(-w * w, 0.0);
    let ratio = p.ddy_over_f(w) / (s2 * p.y_over_u(w));
    assert!((ratio - p.u_over_f(w)).norm() < 1e-12 * p.u_over_f(w).norm());
}

#[test]
fn unphysical_parameters_are_refused_with_the_field_named() {
    let e = |r: Result<ModalParams, flexid::ParamError>| r.unwrap_err().to_string();
    assert_eq!(
        e(ModalParams::new(-1.0, 0.05, 50.0, 0.6)),
        "wn_rad_s = -1: must be > 0"
    );
    assert_eq!(
        e(ModalParams::new(250.0, 1.0, 50.0, 0.6)),
        "xi = 1: must be < 1 (an underdamped mode)"
    );
    assert_eq!(
        e(ModalParams::new(250.0, 0.05, f64::NAN, 0.6)),
        "m1_kg = NaN: must be finite"
    );
    assert_eq!(
        e(ModalParams::new(250.0, 0.05, 50.0, 0.0)),
        "mu = 0: must be > 0"
    );
    let bad = PhysicalParams {
        m1: 50.0,
        m2: 30.0,
        k: -1.0,
        c: 10.0,
    };
    assert!(e(ModalParams::from_physical(&bad)).starts_with("k_n_per_m"));
}
