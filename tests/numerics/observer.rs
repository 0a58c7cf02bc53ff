//! The observer's numerics against the independent reference (`tests/data/`, 50-digit
//! mpmath values) and closed forms.
#![allow(non_snake_case)]

use flexid::Sample;
use flexid::model::ModalParams;
use flexid::observer::{GainDesign, GainError, ObserverSet, TcpObserver, solve_dare, zoh};
use nalgebra::{Complex, DMatrix, Matrix2, Matrix4, Vector2, Vector4};
use serde_json::Value;

fn reference() -> Value {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/observer_reference.json"
    );
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

fn dmatrix(v: &Value) -> DMatrix<f64> {
    let rows: Vec<Vec<f64>> = v
        .as_array()
        .unwrap()
        .iter()
        .map(|r| {
            r.as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap())
                .collect()
        })
        .collect();
    DMatrix::from_fn(rows.len(), rows[0].len(), |i, j| rows[i][j])
}

/// Largest relative error over the non-zero reference entries, and the error on zero
/// entries relative to the largest entry.
fn rel_err<const R: usize, const C: usize>(
    got: &nalgebra::SMatrix<f64, R, C>,
    want: &DMatrix<f64>,
) -> f64 {
    assert_eq!((want.nrows(), want.ncols()), (R, C));
    let scale = want.amax();
    let mut worst: f64 = 0.0;
    for i in 0..R {
        for j in 0..C {
            let (g, w) = (got[(i, j)], want[(i, j)]);
            let e = if w != 0.0 {
                (g - w).abs() / w.abs()
            } else {
                (g - w).abs() / scale
            };
            worst = worst.max(e);
        }
    }
    worst
}

fn reference_params(r: &Value) -> (ModalParams, f64) {
    let p = &r["parameters"];
    let f = |k: &str| p[k].as_f64().unwrap();
    (
        ModalParams::new(f("wn"), f("xi"), f("M1"), f("mu")).unwrap(),
        f("T"),
    )
}

fn reference_set(r: &Value) -> ObserverSet {
    let (params, T) = reference_params(r);
    let Q = Matrix4::from_iterator(dmatrix(&r["Q"]).transpose().iter().copied());
    let R = Matrix2::from_iterator(dmatrix(&r["R"]).transpose().iter().copied());
    ObserverSet::design(params, T, &GainDesign::KalmanQR { Q, R }).unwrap()
}

#[test]
fn zoh_matches_the_50_digit_reference() {
    let r = reference();
    let (params, T) = reference_params(&r);
    let m = params.continuous();
    let (G, H) = zoh(&m.A, &m.B, T).unwrap();
    let hp = &r["high_precision"];
    let (eg, eh) = (
        rel_err(&G, &dmatrix(&hp["G"])),
        rel_err(&H, &dmatrix(&hp["H"])),
    );
    println!("G rel err {eg:e}, H rel err {eh:e}");
    assert!(eg < 1e-12 && eh < 1e-12);
}

#[test]
fn riccati_and_gains_match_the_50_digit_reference() {
    let r = reference();
    let set = reference_set(&r);
    let hp = &r["high_precision"];
    let (eK, eKf) = (
        rel_err(&set.K, &dmatrix(&hp["K"])),
        rel_err(&set.Kf, &dmatrix(&hp["Kf"])),
    );
    let d = solve_dare(&set.G, &set.C, &set.Q, &set.R).unwrap();
    let (eP, eS) = (
        rel_err(&d.P, &dmatrix(&hp["P"])),
        rel_err(&d.S, &dmatrix(&hp["S"])),
    );
    println!(
        "P {eP:e}, S {eS:e}, K {eK:e}, Kf {eKf:e}; {} doubling steps, residual {:e}",
        d.iterations, d.residual
    );
    for e in [eP, eS, eK, eKf] {
        assert!(e < 1e-11, "{e:e}");
    }
    // The observer poles: the reference's |eig(G - K C)|.
    let mut want: Vec<f64> = r["scipy"]["eig_G_minus_KC_abs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    let mut got: Vec<f64> = set.poles.iter().map(|p| p.norm()).collect();
    want.sort_by(f64::total_cmp);
    got.sort_by(f64::total_cmp);
    for (g, w) in got.iter().zip(&want) {
        assert!((g - w).abs() < 1e-9, "pole magnitude {g} vs {w}");
        assert!(*g < 1.0);
    }
}

#[test]
fn one_observer_step_matches_the_reference() {
    let r = reference();
    let set = reference_set(&r);
    let s = &r["observer_step"];
    let v = |k: &str| -> Vec<f64> {
        s[k].as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect()
    };
    let (x0, input, z, want) = (v("x0"), v("v"), v("z"), v("x1_high_precision"));
    let x0 = Vector4::from_column_slice(&x0);
    let x1 = set.G * x0
        + set.H * Vector2::new(input[0], input[1])
        + set.K * (Vector2::new(z[0], z[1]) - set.C * x0);
    for i in 0..4 {
        assert!(
            (x1[i] - want[i]).abs() <= 1e-11 * want[i].abs(),
            "x1[{i}] {} vs {}",
            x1[i],
            want[i]
        );
    }
    // The running observer applies the same formula, with y''_meas as both the
    // accelerometer input and measurement.
    let mut obs = TcpObserver::new(set.clone(), 0.0);
    let sample = Sample {
        t: 0.0,
        u: z[0],
        f: input[0],
        ddy: Some(z[1]),
        y: None,
    };
    let x0 = obs.state();
    let estimate = obs.step(&sample);
    let e = Vector2::new(z[0], z[1]) - set.C * x0;
    let want = set.G * x0 + set.H * Vector2::new(input[0], z[1]) + set.K * e;
    assert!((obs.state() - want).amax() <= 1e-15 * want.amax().max(1e-3));
    assert_eq!(estimate.innovation, [e[0], e[1]]);
    let filtered = x0 + set.Kf * e;
    assert_eq!(estimate.y, filtered[1]);
}

#[test]
fn riccati_refuses_what_has_no_stabilising_solution() {
    // An unstable mode that the output does not see: x1 grows by 2 every step, C sees x2.
    let G = Matrix2::new(2.0, 0.0, 0.0, 0.5);
    let C = nalgebra::RowVector2::new(0.0, 1.0);
    let Q = Matrix2::identity();
    let R = nalgebra::Matrix1::new(1.0);
    let e = solve_dare(&G, &C, &Q, &R).unwrap_err();
    assert!(
        matches!(
            e,
            GainError::NotConverged { .. }
                | GainError::NotStabilising { .. }
                | GainError::NonFinite
        ),
        "{e}"
    );
    // Singular measurement noise.
    let e = solve_dare(&G, &C, &Q, &nalgebra::Matrix1::new(0.0)).unwrap_err();
    assert_eq!(e, GainError::BadR);
}

#[test]
fn pole_placement_puts_the_poles_where_asked() {
    let params = ModalParams::from_fn_hz(40.0, 0.05, 50.0, 0.6).unwrap();
    let w = 2.0 * std::f64::consts::PI * 200.0;
    let s = [
        Complex::new(-0.7 * w, 0.7 * w),
        Complex::new(-0.7 * w, -0.7 * w),
        Complex::new(-w, 0.0),
        Complex::new(-1.5 * w, 0.0),
    ];
    let set = ObserverSet::design(params, 1e-4, &GainDesign::Poles(s)).unwrap();
    for want in s.iter().map(|p| (p * 1e-4).exp()) {
        let nearest = set
            .poles
            .iter()
            .map(|p| (p - want).norm())
            .fold(f64::MAX, f64::min);
        assert!(nearest < 1e-8, "pole {want} missing: {:?}", set.poles);
    }
    let bad = [Complex::new(1.0, 0.0); 4];
    assert!(ObserverSet::design(params, 1e-4, &GainDesign::Poles(bad)).is_err());
}

#[test]
fn default_kalman_design_is_stable_across_frequencies_and_periods() {
    for fn_hz in [5.0, 40.0, 300.0, 3000.0] {
        for T in [5e-5, 1e-4, 1e-3] {
            let wn_t = 2.0 * std::f64::consts::PI * fn_hz * T;
            if wn_t > 2.0 {
                continue;
            }
            let params = ModalParams::from_fn_hz(fn_hz, 0.05, 50.0, 0.6).unwrap();
            let set = ObserverSet::design(params, T, &GainDesign::default())
                .unwrap_or_else(|e| panic!("fn {fn_hz} Hz, T {T}: {e}"));
            assert!(
                set.poles.iter().all(|p| p.norm() < 1.0),
                "fn {fn_hz}, T {T}"
            );
        }
    }
}

/// Regression (issue 12): `ObserverSlot::publish` did a compare-and-swap of the set, then a
/// separate store of the version; two racing publishers could leave the announced version
/// below the set in place, and the observer then counted a swap on every sample.
#[test]
fn racing_publishers_never_make_the_version_go_backwards() {
    use flexid::observer::ObserverSlot;
    let p = ModalParams::from_fn_hz(40.0, 0.05, 50.0, 0.6).unwrap();
    let set = ObserverSet::design(p, 1e-4, &GainDesign::default()).unwrap();
    let slot = ObserverSlot::new(set.clone());
    let mut observer = TcpObserver::with_slot(slot.clone(), 0.0);
    const PUBLISHERS: u64 = 4;
    const EACH: u64 = 2000;
    let done = std::sync::atomic::AtomicBool::new(false);
    let mut seen = Vec::new();
    std::thread::scope(|scope| {
        let handles: Vec<_> = (0..PUBLISHERS)
            .map(|_| {
                let (slot, set) = (slot.clone(), set.clone());
                scope.spawn(move || {
                    (0..EACH)
                        .map(|_| slot.publish(set.clone()))
                        .collect::<Vec<u64>>()
                })
            })
            .collect();
        // The observer steps while the publishers race; the announced version it reads
        // must never decrease.
        scope.spawn(|| {
            let mut last = 0;
            while !done.load(std::sync::atomic::Ordering::Acquire) {
                let v = slot.version();
                assert!(v >= last, "announced version went from {last} to {v}");
                last = v;
            }
        });
        let mut t = 0.0;
        while handles.iter().any(|h| !h.is_finished()) {
            observer.step(&Sample {
                t,
                u: 0.0,
                f: 0.0,
                ddy: Some(0.0),
                y: None,
            });
            t += 1e-4;
        }
        for h in handles {
            seen.extend(h.join().unwrap());
        }
        done.store(true, std::sync::atomic::Ordering::Release);
    });
    // Every publish got its own version, 2 ..= 1 + PUBLISHERS * EACH.
    seen.sort_unstable();
    let expected: Vec<u64> = (2..=1 + PUBLISHERS * EACH).collect();
    assert_eq!(seen, expected);
    assert_eq!(slot.version(), 1 + PUBLISHERS * EACH);
    assert_eq!(slot.load().version, slot.version());
    // Once the publishers are done, the observer takes the last set once and then stops
    // swapping: at most one swap per published version, none per sample.
    let swaps_before = observer.swaps();
    for k in 0..100 {
        observer.step(&Sample {
            t: 1.0 + k as f64 * 1e-4,
            u: 0.0,
            f: 0.0,
            ddy: Some(0.0),
            y: None,
        });
    }
    assert_eq!(observer.set().version, slot.version());
    assert!(observer.swaps() - swaps_before <= 1);
    assert!(observer.swaps() <= PUBLISHERS * EACH);
}
