//! `tests/data/observer_reference.json` against the script that makes it
//! (`tests/data/regenerate_observer_reference.py`, scipy and 50-digit mpmath).
//!
//! The file's numbers come from tools independent of flexid, so they are not recomputed
//! here with the crate's own numerics (that is what `tests/numerics/model.rs` and
//! `tests/numerics/observer.rs` check against them). Two checks keep the file and the script from
//! drifting apart:
//! - always: every number the script derives by a closed form or a product (the inputs
//!   of docs/model.md §2 from `parameters`; `S`, `K`, `Kf`, `P_post` from `G` and `P`;
//!   the DARE residual of the 50-digit `P`; the observer step; the error statistics of
//!   scipy against the 50-digit figures) is recomputed here in plain float64 from the
//!   file's own inputs, with the script's formulas, within the tolerances stated below;
//! - with Python (`--ignored`): the script itself is run with `--check`, recomputing
//!   everything (the exponentials and the Riccati solutions included) and comparing within
//!   its stated tolerances (exact inputs, 2.3e-16 on the 50-digit figures, 1e-9 on scipy's):
//!
//! ```text
//! python3 -m venv /tmp/ref && /tmp/ref/bin/pip install -r tests/data/requirements.txt
//! FLEXID_REFERENCE_PYTHON=/tmp/ref/bin/python cargo test --test numerics reference_data:: -- --ignored
//! ```

use nalgebra::{DMatrix, DVector};
use serde_json::Value;
use std::f64::consts::PI;

/// The file, its numbers kept as their text: serde_json's default float parser (the crate
/// does not enable `float_roundtrip`) can be one ulp off, and these checks are to the bit.
fn reference() -> Value {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/observer_reference.json"
    ))
    .unwrap();
    serde_json::from_str(&quote_numbers(&text)).unwrap()
}

/// Every number outside a string wrapped in quotes, to be read by `str::parse` (correctly
/// rounded).
fn quote_numbers(text: &str) -> String {
    let mut out = String::with_capacity(text.len() * 2);
    let (mut in_string, mut escape, mut in_number) = (false, false, false);
    for c in text.chars() {
        if in_number && !(c.is_ascii_digit() || "+-.eE".contains(c)) {
            out.push('"');
            in_number = false;
        }
        if in_string {
            if escape {
                escape = false;
            } else if c == '\\' {
                escape = true;
            } else if c == '"' {
                in_string = false;
            }
        } else if c == '"' {
            in_string = true;
        } else if !in_number && (c.is_ascii_digit() || c == '-') {
            out.push('"');
            in_number = true;
        }
        out.push(c);
    }
    out
}

fn num(v: &Value) -> f64 {
    v.as_str()
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| panic!("not a number: {v}"))
}

fn m(v: &Value) -> DMatrix<f64> {
    let rows: Vec<Vec<f64>> = v
        .as_array()
        .expect("a matrix")
        .iter()
        .map(|r| r.as_array().unwrap().iter().map(num).collect())
        .collect();
    DMatrix::from_fn(rows.len(), rows[0].len(), |i, j| rows[i][j])
}

fn v(v: &Value) -> DVector<f64> {
    let a = v.as_array().unwrap();
    DVector::from_iterator(a.len(), a.iter().map(num))
}

/// Largest entry-wise difference over the largest entry of `want`.
fn rel_dev(got: &DMatrix<f64>, want: &DMatrix<f64>) -> f64 {
    assert_eq!(got.shape(), want.shape());
    (got - want).amax() / want.amax()
}

#[test]
fn inputs_are_the_closed_forms_of_model_md_at_the_papers_axis() {
    let r = reference();
    let p = &r["parameters"];
    let f = |k: &str| num(&p[k]);
    // Exactly the script's inputs (bit for bit: the same operations in the same order).
    assert_eq!(f("wn"), 2.0 * PI * 40.0);
    assert_eq!((f("xi"), f("M1"), f("mu"), f("T")), (0.05, 50.0, 0.6, 1e-4));
    let (wn, xi, m1, mu) = (f("wn"), f("xi"), f("M1"), f("mu"));
    let w2 = wn.powi(2);
    let a = DMatrix::from_row_slice(
        4,
        4,
        &[
            0.0,
            0.0,
            1.0,
            0.0,
            0.0,
            0.0,
            0.0,
            1.0,
            -w2 * mu,
            w2 * mu,
            -2.0 * xi * wn * mu,
            2.0 * xi * wn * mu,
            0.0,
            0.0,
            0.0,
            0.0,
        ],
    );
    let b = DMatrix::from_row_slice(4, 2, &[0.0, 0.0, 0.0, 0.0, 1.0 / m1, 0.0, 0.0, 1.0]);
    let c = DMatrix::from_row_slice(
        2,
        4,
        &[1.0, 0.0, 0.0, 0.0, w2, -w2, 2.0 * xi * wn, -2.0 * xi * wn],
    );
    assert_eq!(m(&r["A"]), a);
    assert_eq!(m(&r["B"]), b);
    assert_eq!(m(&r["C"]), c);
    assert_eq!(
        m(&r["Q"]),
        DMatrix::from_diagonal(&DVector::from_vec(vec![1e-12, 1e-12, 1e-6, 1e-6]))
    );
    assert_eq!(
        m(&r["R"]),
        DMatrix::from_diagonal(&DVector::from_vec(vec![1e-12, 1e-4]))
    );
    let s = &r["observer_step"];
    assert_eq!(v(&s["x0"]).as_slice(), [1e-3, 0.98e-3, 2e-3, 1.5e-3]);
    assert_eq!(v(&s["v"]).as_slice(), [40.0, 0.3]);
    assert_eq!(v(&s["z"]).as_slice(), [1.01e-3, 0.5]);
}

/// `S = C P Cᵀ + R`, `Kf = P Cᵀ S⁻¹`, `K = G Kf`, `P_post = P − Kf S Kfᵀ` of one block.
fn check_gains(r: &Value, block: &str, tol: f64) -> f64 {
    let b = &r[block];
    let (c, rr) = (m(&r["C"]), m(&r["R"]));
    let (g, p) = (m(&b["G"]), m(&b["P"]));
    let s = &c * &p * c.transpose() + &rr;
    let kf = &p * c.transpose() * s.clone().try_inverse().unwrap();
    let k = &g * &kf;
    let p_post = &p - &kf * &s * kf.transpose();
    let mut worst: f64 = 0.0;
    for (name, got) in [("S", s), ("Kf", kf), ("K", k), ("P_post", p_post)] {
        let e = rel_dev(&got, &m(&b[name]));
        worst = worst.max(e);
        assert!(
            e <= tol,
            "{block}.{name}: {e:e} from its definition (tolerance {tol:e})"
        );
    }
    worst
}

#[test]
fn the_gains_follow_from_g_and_p_as_the_description_says() {
    let r = reference();
    // In float64 from the file's G, P: measured 2.2e-16 (50-digit block) and 4.4e-16
    // (scipy's); one entry edited by 1e-15 of its block's largest fails.
    let hp = check_gains(&r, "high_precision", 1e-15);
    let sp = check_gains(&r, "scipy", 1e-15);
    println!("gains from their definition: 50-digit block {hp:e}, scipy block {sp:e}");
}

#[test]
fn the_50_digit_p_solves_the_riccati_equation() {
    let r = reference();
    let hp = &r["high_precision"];
    let (g, p, c, q, rr) = (m(&hp["G"]), m(&hp["P"]), m(&r["C"]), m(&r["Q"]), m(&r["R"]));
    let residual = |p: &DMatrix<f64>| {
        let s = &c * p * c.transpose() + &rr;
        let x = &g * p * g.transpose()
            - &g * p * c.transpose() * s.try_inverse().unwrap() * &c * p * g.transpose()
            + &q;
        rel_dev(&x, p)
    };
    let (mine, scipys) = (residual(&p), residual(&m(&r["scipy"]["P"])));
    println!("DARE residual in float64: 50-digit P {mine:e}, scipy's P {scipys:e}");
    // Measured 1.5e-16 for the 50-digit P, 3.8e-12 for scipy's (the file's own figure, in
    // 50 digits: 3.8e-12): the check tells the two apart.
    assert!(mine < 1e-15, "DARE residual of the 50-digit P {mine:e}");
    assert!(
        scipys > 1e-13,
        "scipy's P solves the DARE too well: {scipys:e}"
    );
    let stated = num(&r["scipy_vs_high_precision"]["dare_residual_mpP_over_maxP"]);
    assert!(stated < 1e-40, "{stated:e}");
}

#[test]
fn the_observer_step_is_the_formula_with_each_set_of_matrices() {
    let r = reference();
    let s = &r["observer_step"];
    let (x0, vv, z, c) = (v(&s["x0"]), v(&s["v"]), v(&s["z"]), m(&r["C"]));
    // Measured 6.8e-15 at worst (x1 rounded from 50 digits against float64 products of the
    // rounded matrices, z - C x0 cancelling in its second row).
    const TOL_STEP: f64 = 1.5e-14;
    let mut worst: f64 = 0.0;
    for (block, key) in [
        ("scipy", "x1_scipy_matrices"),
        ("high_precision", "x1_high_precision"),
    ] {
        let b = &r[block];
        let x1 = m(&b["G"]) * &x0 + m(&b["H"]) * &vv + m(&b["K"]) * (&z - &c * &x0);
        let want = v(&s[key]);
        for i in 0..4 {
            let e = (x1[i] - want[i]).abs() / want[i].abs();
            worst = worst.max(e);
            assert!(
                e <= TOL_STEP,
                "{key}[{i}] = {}, formula {}: {e:e}",
                want[i],
                x1[i]
            );
        }
    }
    println!("observer step from the formula: {worst:e}");
}

#[test]
fn the_error_statistics_are_those_of_the_two_blocks() {
    // The script's statistics: scipy against the 50-digit figures rounded to float64, in
    // float64 — recomputed from the two blocks of the file they describe, so one edited
    // without the other fails.
    let r = reference();
    let vs = &r["scipy_vs_high_precision"];
    for name in ["G", "H", "P", "S", "K", "Kf", "P_post"] {
        let (got, want) = (m(&r["scipy"][name]), m(&r["high_precision"][name]));
        let err = (&got - &want).abs();
        let mut rel: f64 = 0.0;
        let mut zero: f64 = 0.0;
        for (e, w) in err.iter().zip(want.iter()) {
            if *w == 0.0 {
                zero = zero.max(*e);
            } else {
                rel = rel.max(e / w.abs());
            }
        }
        let stated = &vs[name];
        for (key, value) in [
            ("max_rel_err_nonzero_entries", rel),
            ("max_abs_err_where_exact_zero", zero),
            ("max_abs_err_over_max_abs", err.max() / want.amax()),
        ] {
            let s = num(&stated[key]);
            // The same float64 operations as numpy's: equal to the last bits.
            assert!(
                (value - s).abs() <= 1e-12 * s.abs(),
                "{name}.{key}: stated {s:e}, from the blocks {value:e}"
            );
        }
    }
}

#[test]
#[ignore = "needs Python with numpy, scipy and mpmath (tests/data/requirements.txt); set FLEXID_REFERENCE_PYTHON"]
fn the_script_reproduces_the_committed_file() {
    let python = std::env::var("FLEXID_REFERENCE_PYTHON").unwrap_or_else(|_| "python3".into());
    let script = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/regenerate_observer_reference.py"
    );
    let out = std::process::Command::new(&python)
        .args([script, "--check"])
        .env("OPENBLAS_NUM_THREADS", "1")
        .output()
        .unwrap_or_else(|e| panic!("cannot run {python}: {e}"));
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    println!("{text}");
    assert!(out.status.success(), "{python} {script} --check:\n{text}");
    assert!(text.contains("0 mismatches"), "{text}");
}
