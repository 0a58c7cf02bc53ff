//! The `flexid` binary, driven as a user would.

use flexid::exchange::SampleReader;
use std::collections::{BTreeMap, BTreeSet};
use std::process::Command;

fn flexid() -> Command {
    Command::new(env!("CARGO_BIN_EXE_flexid"))
}

#[test]
fn simulate_writes_samples_and_truth_in_the_exchange_format() {
    let dir = std::env::temp_dir().join(format!("flexid-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (out, truth) = (dir.join("samples.csv"), dir.join("truth.csv"));
    let status = flexid()
        .args([
            "simulate",
            "--scenario",
            "step_impact",
            "--duration",
            "0.5",
            "--seed",
            "7",
        ])
        .arg("--out")
        .arg(&out)
        .arg("--truth")
        .arg(&truth)
        .status()
        .unwrap();
    assert!(status.success());
    let text = std::fs::read_to_string(&out).unwrap();
    assert!(text.starts_with("t,u,f,ddy,y\n"));
    let reader = SampleReader::new(text.as_bytes()).unwrap();
    assert!(reader.has_ddy() && reader.has_y());
    let samples = reader.read_all().unwrap();
    assert_eq!(samples.len(), 5000);
    let truth_text = std::fs::read_to_string(&truth).unwrap();
    assert!(truth_text.starts_with("t,wn_rad_s,xi,m1_kg,mu,y,dy,ddy\n"));
    assert_eq!(truth_text.lines().count(), 5001);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn bad_input_is_a_clear_error_and_a_failing_exit_code() {
    let out = flexid()
        .args(["simulate", "--scenario", "nope", "--out", "/dev/null"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("unknown scenario 'nope'"), "{err}");
    let out = flexid()
        .args([
            "simulate",
            "--scenario",
            "sweep",
            "--duration",
            "-1",
            "--out",
            "/dev/null",
        ])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("duration_s = -1: must be > 0"), "{err}");
}

#[test]
fn scenarios_lists_every_builtin_and_shows_a_loadable_file() {
    let out = flexid().arg("scenarios").output().unwrap();
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    for name in flexid::sim::builtin::all_names() {
        assert!(
            text.lines()
                .any(|l| l.split_whitespace().next() == Some(name)),
            "{name} missing from\n{text}"
        );
    }
    let out = flexid()
        .args(["scenarios", "--show", "traverse"])
        .output()
        .unwrap();
    let shown: flexid::sim::Scenario =
        toml::from_str(&String::from_utf8(out.stdout).unwrap()).unwrap();
    assert_eq!(shown, flexid::sim::builtin::by_name("traverse").unwrap());
}

#[test]
fn discretise_prints_the_matrices_as_json() {
    let out = flexid()
        .args([
            "discretise",
            "--wn-hz",
            "40",
            "--xi",
            "0.05",
            "--m1",
            "50",
            "--mu",
            "0.6",
        ])
        .args(["--period", "1e-4", "--json"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let doc: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let shape = |k: &str| {
        let m = doc[k].as_array().unwrap_or_else(|| panic!("{k} missing"));
        (m.len(), m[0].as_array().unwrap().len())
    };
    assert_eq!(shape("G"), (4, 4));
    assert_eq!(shape("H"), (4, 2));
    assert_eq!(shape("C"), (2, 4));
    assert_eq!(shape("K_I"), (4, 2));
    assert_eq!(shape("Q"), (4, 4));
    assert_eq!(shape("R"), (2, 2));
    // G[1][3] = T for the TCP position row (y' integrates exactly).
    assert_eq!(doc["G"][1][3].as_f64().unwrap(), 1e-4);
    let poles = doc["poles"].as_array().unwrap();
    assert_eq!(poles.len(), 4);
    assert!(poles.iter().all(|p| p["abs"].as_f64().unwrap() < 1.0));
    let bad = flexid()
        .args([
            "discretise",
            "--wn-hz",
            "40",
            "--xi",
            "1.5",
            "--m1",
            "50",
            "--mu",
            "0.6",
        ])
        .output()
        .unwrap();
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("xi = 1.5: must be < 1"));
}

#[test]
fn observe_runs_the_observer_over_a_recording() {
    let dir = std::env::temp_dir().join(format!("flexid-observe-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (samples, estimates) = (dir.join("s.csv"), dir.join("e.csv"));
    assert!(
        flexid()
            .args(["simulate", "--scenario", "step_impact", "--duration", "0.3"])
            .arg("--out")
            .arg(&samples)
            .status()
            .unwrap()
            .success()
    );
    let out = flexid()
        .arg("observe")
        .arg("--input")
        .arg(&samples)
        .args([
            "--wn-hz", "40", "--xi", "0.05", "--m1", "50", "--mu", "0.6", "--out",
        ])
        .arg(&estimates)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = std::fs::read_to_string(&estimates).unwrap();
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("t,y_hat,dy_hat,ddy_hat,u_hat"));
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect();
    assert_eq!(rows.len(), 3000);
    // The slide is parked at 0.1 m before the step at 0.2 s: so is the estimate.
    assert!((rows[1000][1] - 0.1).abs() < 1e-6 && (rows[1000][4] - 0.1).abs() < 1e-6);
    std::fs::remove_dir_all(&dir).unwrap();
}

/// `flexid identify --method METHOD --json --input INPUT EXTRA…`, which must succeed: its
/// JSON.
fn identify_json(method: &str, input: &std::path::Path, extra: &[&str]) -> serde_json::Value {
    let out = flexid()
        .args(["identify", "--method", method, "--json", "--input"])
        .arg(input)
        .args(extra)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

/// The rigid fit of `input` (a recording without `ddy`).
fn identify_rigid(input: &std::path::Path) -> serde_json::Value {
    identify_json("rls", input, &[])
}

/// The rigid fit of `scenario` simulated for `duration_s`, its `ddy` column dropped.
fn rigid_fit(dir: &std::path::Path, scenario: &str, duration_s: f64) -> serde_json::Value {
    let full = dir.join(format!("{scenario}.csv"));
    assert!(
        flexid()
            .args(["simulate", "--scenario", scenario, "--duration"])
            .arg(duration_s.to_string())
            .arg("--out")
            .arg(&full)
            .status()
            .unwrap()
            .success()
    );
    let csv = std::fs::read_to_string(&full).unwrap();
    let no_ddy: String = csv
        .lines()
        .map(|l| l.split(',').take(3).collect::<Vec<_>>().join(",") + "\n")
        .collect();
    let rigid = dir.join(format!("{scenario}-rigid.csv"));
    std::fs::write(&rigid, no_ddy).unwrap();
    identify_rigid(&rigid)
}

#[test]
fn identify_prints_the_contract_json_for_each_method_and_the_rigid_fit_without_ddy() {
    let dir = std::env::temp_dir().join(format!("flexid-identify-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let samples = dir.join("s.csv");
    assert!(
        flexid()
            .args(["simulate", "--scenario", "parked_prbs", "--duration", "3"])
            .arg("--out")
            .arg(&samples)
            .status()
            .unwrap()
            .success()
    );
    for method in ["ekf", "rls", "modal"] {
        let out = flexid()
            .args(["identify", "--method", method, "--json", "--input"])
            .arg(&samples)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{method}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let doc: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        assert_eq!(doc["method"], method);
        assert_eq!(doc["model"], "two_mass");
        for key in [
            "samples", "status", "wn_rad_s", "fn_hz", "xi", "m1_kg", "mu", "m2_kg",
        ] {
            assert!(!doc[key].is_null(), "{method}: {key} missing");
        }
        for key in ["wn_rad_s", "xi", "m1_kg", "mu"] {
            assert!(
                doc["std"][key].as_f64().unwrap() >= 0.0,
                "{method}: std.{key}"
            );
        }
        // Simulated truth at mid-travel: fn = 45 Hz (1.2)^-1.5 = 34.23 Hz, M1 = 50 kg.
        let fn_hz = doc["fn_hz"].as_f64().unwrap();
        assert!((fn_hz / 34.23 - 1.0).abs() < 0.01, "{method}: fn {fn_hz}");
        assert!(
            doc["initial"]["source"]
                .as_str()
                .unwrap()
                .starts_with("automatic")
        );
    }
    // With an initial guess and a trace.
    let trace = dir.join("trace.csv");
    let out = flexid()
        .args([
            "identify",
            "--method",
            "ekf",
            "--init-wn-hz",
            "30",
            "--init-xi",
            "0.08",
            "--init-m1",
            "40",
            "--init-mu",
            "0.8",
            "--input",
        ])
        .arg(&samples)
        .arg("--trace")
        .arg(&trace)
        .output()
        .unwrap();
    assert!(out.status.success());
    let text = std::fs::read_to_string(&trace).unwrap();
    assert!(text.starts_with("t,wn_rad_s,xi,m1_kg,mu,std_wn_rad_s,std_xi,std_m1_kg,std_mu\n"));
    assert_eq!(text.lines().count(), 30_001);
    // No accelerometer column: the rigid-axis fit.
    let csv = std::fs::read_to_string(&samples).unwrap();
    let no_ddy: String = csv
        .lines()
        .map(|l| l.split(',').take(3).collect::<Vec<_>>().join(",") + "\n")
        .collect();
    let rigid = dir.join("rigid.csv");
    std::fs::write(&rigid, no_ddy).unwrap();
    let out = flexid()
        .args(["identify", "--method", "rls", "--json", "--input"])
        .arg(&rigid)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let doc: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(doc["model"], "rigid");
    assert_eq!(doc["method"], "rls");
    // The flexible-mode methods are refused there, not run as the rigid fit under their
    // name (issue 15, item 7).
    for method in ["ekf", "modal"] {
        let out = flexid()
            .args(["identify", "--method", method, "--json", "--input"])
            .arg(&rigid)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{method}: {err}");
        assert!(out.stdout.is_empty(), "{method}: printed a result");
        assert!(
            err.contains(&format!("--method {method} identifies the flexible mode"))
                && err.contains("has no ddy column")
                && err.contains("--method rls"),
            "{method}: {err}"
        );
    }
    // Parked under a PRBS the flexible mode is excited and the rigid fit is 6.6 % heavy
    // (85.3 kg against 80 in 3 s); the mass below 5 Hz is 79.1 ± 3.2 kg. The σ stated is
    // at least the two bands' difference (6.2 kg), so the truth is within ±2σ, and the
    // status is not converged.
    let (mt, std_mt) = (
        doc["mt_kg"].as_f64().unwrap(),
        doc["std"]["mt_kg"].as_f64().unwrap(),
    );
    let low = doc["rigid_check"]["low_band_mt_kg"].as_f64().unwrap();
    assert!(std_mt >= (mt - low).abs(), "{doc}");
    assert!((mt - 80.0).abs() <= 2.0 * std_mt, "{doc}");
    assert_ne!(doc["status"], "converged", "{doc}");
    // Over the whole 10 s the check says the axis is not rigid, and why.
    let doc = rigid_fit(&dir, "parked_prbs", 10.0);
    assert_eq!(doc["status"], "disturbed", "{doc}");
    assert_eq!(doc["rigid_check"]["consistent"], false, "{doc}");
    assert!(
        doc["rigid_check"]["reason"]
            .as_str()
            .unwrap()
            .contains("flexible mode"),
        "{doc}"
    );
    // On a traverse (friction 50 N s/m and 20 N, 80 kg in all) the fit holds and is right.
    let doc = rigid_fit(&dir, "traverse", 10.0);
    assert_eq!(doc["rigid_check"]["consistent"], true, "{doc}");
    assert_ne!(doc["status"], "disturbed", "{doc}");
    let value = |key: &str| doc[key].as_f64().unwrap();
    let std = |key: &str| doc["std"][key].as_f64().unwrap();
    // Measured: 80.56 ± 0.49 kg, Fv 50.5, Fc 19.93 N.
    assert!((value("mt_kg") - 80.0).abs() <= 2.0 * std("mt_kg"), "{doc}");
    assert!((value("mt_kg") / 80.0 - 1.0).abs() < 0.02, "{doc}");
    assert!((value("fv_n_s_per_m") / 50.0 - 1.0).abs() < 0.1, "{doc}");
    assert!((value("fc_n") / 20.0 - 1.0).abs() < 0.05, "{doc}");
    assert!(value("offset_n").abs() < 0.5, "{doc}");
    // Nothing varies (5 s of a still slide and no force): nothing can be checked, and the
    // fit is not said to have converged on its initial guess.
    let still: String = std::iter::once("t,u,f\n".to_string())
        .chain((0..5000).map(|k| format!("{},0.4,0\n", k as f64 * 1e-3)))
        .collect();
    std::fs::write(&rigid, still).unwrap();
    let doc = identify_rigid(&rigid);
    assert_eq!(doc["status"], "insufficient_excitation", "{doc}");
    assert!(doc["rigid_check"]["relative_residual"].is_null(), "{doc}");
    assert_eq!(doc["rigid_check"]["consistent"], false, "{doc}");
    // Half an initial guess is refused.
    let out = flexid()
        .args(["identify", "--method", "ekf", "--init-xi", "0.1", "--input"])
        .arg(&samples)
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("give all four"));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn demo_serves_and_prints_the_parameters_as_they_converge() {
    let dir = std::env::temp_dir().join(format!("flexid-demo-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let out = flexid()
        .args([
            "demo",
            "--duration",
            "3.5",
            "--speed",
            "2",
            "--bind",
            "127.0.0.1:0",
            "--db",
        ])
        .arg(dir.join("demo.db"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(text.contains("live page on http://127.0.0.1:"), "{text}");
    // One line a second: time, EKF, RLS, truth, observer version.
    let lines: Vec<&str> = text
        .lines()
        .filter(|l| l.trim_start().starts_with(|c: char| c.is_ascii_digit()))
        .collect();
    assert!(lines.len() >= 2, "{text}");
    let last: Vec<&str> = lines.last().unwrap().split_whitespace().collect();
    let ekf_fn: f64 = last[1].parse().unwrap();
    let truth_fn: f64 = last[11].parse().unwrap();
    assert!(
        (ekf_fn / truth_fn - 1.0).abs() < 0.05,
        "EKF {ekf_fn} Hz vs truth {truth_fn} Hz:\n{text}"
    );
    // Issue 15: the statuses in full, the API's words (they were cut to `conv`).
    let words = [
        "converging",
        "converged",
        "insufficient_excitation",
        "diverged",
        "disturbed",
    ];
    for status in [last[5], last[10]] {
        assert!(words.contains(&status), "status '{status}':\n{text}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn identify_reads_the_measured_emps_recording_through_a_column_mapping() {
    let out = flexid()
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .args([
            "identify",
            "--input",
            "tests/data/emps/emps_estimation.csv",
            "--columns",
            "t=t_s,u=qm_m,f=vir_V*35.15",
            "--method",
            "rls",
        ])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(err.contains("ignored columns: qg_m"), "{err}");
    let doc: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(doc["model"], "rigid", "{doc}");
    assert_eq!(doc["samples"], 24840, "{doc}");
    // The published IDIM-LS value (tests/data/emps/README.md): M = 95.1089 kg.
    let m = doc["mt_kg"].as_f64().unwrap();
    assert!((m / 95.1089 - 1.0).abs() < 0.01, "M = {m} kg: {doc}");
    // A bad mapping is refused before anything is read, naming the entry.
    let out = flexid()
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .args([
            "identify",
            "--input",
            "tests/data/emps/emps_estimation.csv",
            "--columns",
            "t=t_s,u=qm_m[V]",
            "--method",
            "rls",
        ])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("'u=qm_m[V]': 'V' is not a unit of length"),
        "{err}"
    );
}

/// `samples.csv` (the exchange format) rewritten as a TwinCAT-style export: `;`,
/// decimal commas, time in ms, positions in mm, CRLF, a column nobody needs.
fn twincat(text: &str) -> String {
    let comma = |v: f64| format!("{v}").replace('.', ",");
    let mut out = String::from("Zeit [ms];Lage [mm];Kraft [N];Beschl [m/s^2];Ref [mm]\r\n");
    for line in text.lines().skip(1) {
        let v: Vec<f64> = line.split(',').map(|x| x.parse().unwrap()).collect();
        out += &format!(
            "{};{};{};{};{}\r\n",
            comma(v[0] * 1e3),
            comma(v[1] * 1e3),
            comma(v[2]),
            comma(v[3]),
            comma(v[4] * 1e3)
        );
    }
    out
}

#[test]
fn observe_reads_a_twincat_style_export_as_its_si_original() {
    let dir = std::env::temp_dir().join(format!("flexid-twincat-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (si, tc) = (dir.join("s.csv"), dir.join("twincat.csv"));
    assert!(
        flexid()
            .args(["simulate", "--scenario", "step_impact", "--duration", "0.3"])
            .arg("--out")
            .arg(&si)
            .status()
            .unwrap()
            .success()
    );
    std::fs::write(&tc, twincat(&std::fs::read_to_string(&si).unwrap())).unwrap();
    let observe = |input: &std::path::Path, columns: Option<&str>, out: &std::path::Path| {
        let mut cmd = flexid();
        cmd.arg("observe").arg("--input").arg(input);
        if let Some(c) = columns {
            cmd.args(["--columns", c]);
        }
        let o = cmd
            .args([
                "--wn-hz", "40", "--xi", "0.05", "--m1", "50", "--mu", "0.6", "--out",
            ])
            .arg(out)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr).into_owned();
        assert!(o.status.success(), "{err}");
        let rows: Vec<Vec<f64>> = std::fs::read_to_string(out)
            .unwrap()
            .lines()
            .skip(1)
            .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
            .collect();
        (rows, err)
    };
    let (want, _) = observe(&si, None, &dir.join("e_si.csv"));
    let (got, notes) = observe(
        &tc,
        Some("t=Zeit,u=Lage,f=Kraft,ddy=Beschl"),
        &dir.join("e_tc.csv"),
    );
    for note in [
        "ignored columns: Ref [mm]",
        "delimiter ';'",
        "decimal comma",
        "u from 'Lage [mm]' in mm, converted to SI",
    ] {
        assert!(notes.contains(note), "{note} missing from {notes}");
    }
    assert_eq!(got.len(), 3000);
    // The same estimates, to the rounding of ms and mm back to SI.
    for (c, name) in ["t", "y_hat", "dy_hat", "ddy_hat", "u_hat"]
        .iter()
        .enumerate()
    {
        let (mut worst, mut scale) = (0.0f64, 0.0f64);
        for (a, b) in want.iter().zip(&got) {
            worst = worst.max((a[c] - b[c]).abs());
            scale = scale.max(a[c].abs());
        }
        assert!(
            worst <= 1e-9 * scale,
            "{name}: worst difference {worst:e} of {scale:e}"
        );
    }
    // A NaN in the export is refused, naming the record and the line.
    let text = std::fs::read_to_string(&tc).unwrap();
    let mut lines: Vec<&str> = text.lines().collect();
    let bad = lines[3].replacen(';', ";NaN;", 1);
    let bad = bad
        .split(';')
        .take(2)
        .chain(bad.split(';').skip(3))
        .collect::<Vec<_>>();
    let bad = bad.join(";");
    lines[3] = &bad;
    let nan = dir.join("nan.csv");
    std::fs::write(&nan, lines.join("\n")).unwrap();
    let o = flexid()
        .args([
            "identify",
            "--method",
            "rls",
            "--columns",
            "t=Zeit,u=Lage,f=Kraft",
        ])
        .arg("--input")
        .arg(&nan)
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("record 2 (line 4), column 'Lage [mm]': 'NaN' is not finite"),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_period_the_time_stamps_contradict_exits_2_naming_both_unless_forced() {
    let dir = std::env::temp_dir().join(format!("flexid-period-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let samples = dir.join("s.csv");
    assert!(
        flexid()
            .args(["simulate", "--scenario", "step_impact", "--duration", "0.3"])
            .arg("--out")
            .arg(&samples)
            .status()
            .unwrap()
            .success()
    );
    let identify = |extra: &[&str]| {
        flexid()
            .args(["identify", "--method", "rls", "--json", "--input"])
            .arg(&samples)
            .args(extra)
            .output()
            .unwrap()
    };
    let observe = |extra: &[&str]| {
        flexid()
            .args(["observe", "--wn-hz", "40", "--xi", "0.05", "--m1", "50"])
            .args(["--mu", "0.6", "--input"])
            .arg(&samples)
            .arg("--out")
            .arg(dir.join("e.csv"))
            .args(extra)
            .output()
            .unwrap()
    };
    for out in [
        identify(&["--period", "1e-3"]),
        observe(&["--period", "1e-3"]),
    ] {
        assert_eq!(out.status.code(), Some(2));
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            err.contains(
                "--period 1e-3 s contradicts the recording: its median time step is 1e-4 s"
            ),
            "{err}"
        );
        assert!(out.stdout.is_empty());
    }
    // Within 1 % of the median step, and forced: it goes on.
    for out in [
        identify(&["--period", "1.005e-4"]),
        identify(&["--period", "1e-3", "--force-period"]),
        observe(&["--period", "1e-3", "--force-period"]),
    ] {
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    // --force-period alone means nothing.
    assert_eq!(identify(&["--force-period"]).status.code(), Some(2));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn report_reads_its_recordings_through_a_column_mapping() {
    let dir = std::env::temp_dir().join(format!("flexid-report-cols-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (si, renamed) = (dir.join("s.csv"), dir.join("axis.csv"));
    assert!(
        flexid()
            .args(["simulate", "--scenario", "step_impact", "--duration", "1"])
            .arg("--out")
            .arg(&si)
            .status()
            .unwrap()
            .success()
    );
    let text = std::fs::read_to_string(&si).unwrap();
    let text = text.replacen("t,u,f,ddy,y", "time_s,pos_mm,force_N,acc,y", 1);
    // u in mm: the mapping's unit must bring it back to metres.
    let text: String = text
        .lines()
        .enumerate()
        .map(|(i, l)| {
            if i == 0 {
                return format!("{l}\n");
            }
            let mut v: Vec<f64> = l.split(',').map(|x| x.parse().unwrap()).collect();
            v[1] *= 1e3;
            let v: Vec<String> = v.iter().map(f64::to_string).collect();
            v.join(",") + "\n"
        })
        .collect();
    std::fs::write(&renamed, text).unwrap();
    let report = |columns: Option<&str>| {
        let mut cmd = flexid();
        cmd.args(["report", "--input"]).arg(&renamed);
        if let Some(c) = columns {
            cmd.args(["--columns", c]);
        }
        cmd.args(["--init-wn-hz", "40", "--init-xi", "0.05", "--init-m1", "50"])
            .args(["--init-mu", "0.6", "--out"])
            .arg(dir.join("out"))
            .output()
            .unwrap()
    };
    let out = report(None);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("missing column 't'"), "{err}");
    let out = report(Some("t=time_s,u=pos_mm[mm],f=force_N,ddy=acc"));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(
        err.contains("u from 'pos_mm' in mm, converted to SI"),
        "{err}"
    );
    let md = std::fs::read_to_string(dir.join("out").join("REPORT.md")).unwrap();
    assert!(md.contains("axis.csv"), "{md}");
    // The deflection claim holds as on the SI original: u was read in metres.
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout
            .lines()
            .any(|l| l.contains("deflection error") && l.ends_with(": meets")),
        "{stdout}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Issue 13's contract: `identify --acc-bandwidth-hz HZ`. On a simulated `slow_drive`
/// recording (a 300 Hz accelerometer at 1 kHz) the EKF given the bandwidth finds the damping
/// far closer than blind (measured, default seed, 6 s: within 5 % given, ~+60 % blind);
/// modal analysis refuses the flag, and a bad value is a clear error.
#[test]
fn identify_takes_the_accelerometer_bandwidth() {
    let dir = std::env::temp_dir().join(format!("flexid-accbw-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let samples = dir.join("s.csv");
    let truth = dir.join("t.csv");
    assert!(
        flexid()
            .args(["simulate", "--scenario", "slow_drive", "--duration", "6"])
            .arg("--out")
            .arg(&samples)
            .arg("--truth")
            .arg(&truth)
            .status()
            .unwrap()
            .success()
    );
    let xi_of = |extra: &[&str]| -> f64 {
        identify_json("ekf", &samples, extra)["xi"]
            .as_f64()
            .unwrap()
    };
    let text = std::fs::read_to_string(&truth).unwrap();
    let header: Vec<&str> = text.lines().next().unwrap().split(',').collect();
    let col = header
        .iter()
        .position(|h| *h == "xi")
        .expect("an xi column in the truth");
    let xi_true: f64 = text
        .lines()
        .nth(1)
        .unwrap()
        .split(',')
        .nth(col)
        .unwrap()
        .parse()
        .unwrap();
    let given = xi_of(&["--acc-bandwidth-hz", "300"]);
    let blind = xi_of(&[]);
    assert!(
        (given / xi_true - 1.0).abs() < 0.10,
        "xi {given} given, truth {xi_true}"
    );
    assert!(
        (given / xi_true - 1.0).abs() < (blind / xi_true - 1.0).abs(),
        "given {given}, blind {blind}, truth {xi_true}"
    );
    for (method, value) in [("modal", "300"), ("ekf", "-5")] {
        let out = flexid()
            .args(["identify", "--method", method])
            .arg(format!("--acc-bandwidth-hz={value}"))
            .arg("--input")
            .arg(&samples)
            .output()
            .unwrap();
        assert!(!out.status.success(), "{method} {value} accepted");
        assert!(
            String::from_utf8_lossy(&out.stderr).contains("acc-bandwidth-hz"),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    // The drive's current loop (0.2 ms in the simulated drive): the force's shape between
    // two samples, which at 1 kHz decides the damping (docs/model.md §7.2).
    let with_loop = xi_of(&["--acc-bandwidth-hz", "300", "--current-loop-s", "2e-4"]);
    println!(
        "slow_drive EKF xi: blind {blind}, bandwidth {given}, and current loop {with_loop}; truth {xi_true}"
    );
    assert!(
        (with_loop / xi_true - 1.0).abs() < 0.05,
        "xi {with_loop} with the current loop, truth {xi_true}"
    );
    for (method, value) in [("rls", "-1"), ("modal", "2e-4"), ("ekf", "0")] {
        let out = flexid()
            .args(["identify", "--method", method])
            .arg(format!("--current-loop-s={value}"))
            .arg("--input")
            .arg(&samples)
            .output()
            .unwrap();
        assert!(!out.status.success(), "{method} {value} accepted");
        assert!(
            String::from_utf8_lossy(&out.stderr).contains("current-loop-s"),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    std::fs::remove_dir_all(&dir).ok();
}

/// Issue 15, item 7: `identify --method modal` on a traverse (the resonance moving
/// 45 -> 27 Hz and back) answered `converged`. Now its split windows disagree: `disturbed`,
/// and `consistency` says why, window by window; a parked axis of the same length is
/// `converged` with consistent windows.
#[test]
fn identify_modal_says_when_the_resonance_moved() {
    let dir = std::env::temp_dir().join(format!("flexid-moved-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for (scenario, status, consistent) in [
        ("traverse", "disturbed", false),
        ("parked_prbs", "converged", true),
    ] {
        let samples = dir.join(format!("{scenario}.csv"));
        assert!(
            flexid()
                .args(["simulate", "--scenario", scenario, "--duration", "30"])
                .arg("--out")
                .arg(&samples)
                .status()
                .unwrap()
                .success()
        );
        let out = flexid()
            .args(["identify", "--method", "modal", "--json", "--input"])
            .arg(&samples)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success(), "{scenario}: {err}");
        let doc: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        let c = &doc["consistency"];
        println!("{scenario}: {} {c}", doc["status"]);
        assert_eq!(doc["status"], status, "{scenario}: {doc}");
        assert_eq!(c["consistent"], consistent, "{scenario}: {c}");
        let windows = c["windows"].as_array().unwrap();
        assert_eq!(windows.len(), 4, "{scenario}: {c}");
        for w in windows {
            assert!(w["fn_hz"].as_f64().unwrap() > 20.0, "{scenario}: {w}");
            assert!(w["std_fn_hz"].as_f64().unwrap() > 0.0, "{scenario}: {w}");
        }
        if consistent {
            assert!(c["reason"].is_null(), "{c}");
        } else {
            let reason = c["reason"].as_str().unwrap();
            assert!(reason.contains("the resonance moved"), "{reason}");
        }
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// An accelerometer 1.5 times noisier and a scale 40 times coarser than the defaults, not
/// stated: `identify` reads both off the recording, says so, and its EKF and RLS are
/// within ±2σ of the truth where they say they are to be trusted (both do here). Stated,
/// the figures are taken as given. (At 0.3 m/s² both say `insufficient_excitation`: the
/// 50 N PRBS no longer lifts the accelerometer enough over its floor.)
#[test]
fn identify_reads_unstated_sensor_figures_off_the_recording() {
    let dir = std::env::temp_dir().join(format!("flexid-sensors-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let shown = flexid()
        .args(["scenarios", "--show", "parked_prbs"])
        .output()
        .unwrap();
    let toml = String::from_utf8(shown.stdout).unwrap();
    let toml = toml
        .replace("acc_noise_m_s2 = 0.1\n", "acc_noise_m_s2 = 0.15\n")
        .replace(
            "scale_resolution_m = 0.000000005\n",
            "scale_resolution_m = 0.0000002\n",
        );
    assert!(toml.contains("acc_noise_m_s2 = 0.15") && toml.contains("= 0.0000002\n"));
    let scenario = dir.join("sensors.toml");
    std::fs::write(&scenario, toml).unwrap();
    let samples = dir.join("sensors.csv");
    assert!(
        flexid()
            .args(["simulate", "--duration", "6", "--scenario"])
            .arg(&scenario)
            .arg("--out")
            .arg(&samples)
            .status()
            .unwrap()
            .success()
    );
    let init = [
        "--init-wn-hz",
        "40",
        "--init-xi",
        "0.06",
        "--init-m1",
        "40",
        "--init-mu",
        "0.7",
    ];
    // Simulated truth at mid-travel: fn 34.23 Hz, xi 0.05, M1 50 kg, mu 0.6.
    let truth = [("fn_hz", 34.23), ("xi", 0.05), ("m1_kg", 50.0), ("mu", 0.6)];
    for method in ["ekf", "rls"] {
        let doc = identify_json(method, &samples, &init);
        let s = &doc["sensors"];
        let acc = s["acc_noise_m_s2"].as_f64().unwrap();
        let q = s["scale_resolution_m"].as_f64().unwrap();
        assert!((acc / 0.15 - 1.0).abs() < 0.05, "{method}: {s}");
        assert!((q / 2e-7 - 1.0).abs() < 1e-3, "{method}: {s}");
        assert_eq!(s["acc_noise_source"], "read");
        // The simulator's 1 N, read high by the current loop's response to the PRBS's
        // edges (an upper bound, `docs/model.md` §1.5).
        let force = s["force_noise_n"].as_f64().unwrap();
        assert_eq!(s["force_noise_source"], "read");
        assert!((1.0..1.3).contains(&force), "{method}: {s}");
        let status = doc["status"].as_str().unwrap();
        let trusted = status == "converged" || status == "converging";
        for (key, t) in truth {
            let sd = if key == "fn_hz" {
                doc["std"]["wn_rad_s"].as_f64().unwrap() / (2.0 * std::f64::consts::PI)
            } else {
                doc["std"][key].as_f64().unwrap()
            };
            let z = (doc[key].as_f64().unwrap() - t) / sd;
            assert!(
                !trusted || z.abs() <= 2.0,
                "{method} says {status} with {key} {z:+.1} σ off: {doc}"
            );
        }
        assert!(trusted, "{method}: {doc}");
        println!("{method}: {status}, sensors {s}");
    }
    let doc = identify_json(
        "ekf",
        &samples,
        &[
            &init[..],
            &["--acc-noise", "0.4", "--scale-resolution", "2e-6"],
        ]
        .concat(),
    );
    assert_eq!(doc["sensors"]["acc_noise_m_s2"], 0.4);
    assert_eq!(doc["sensors"]["scale_resolution_m"], 2e-6);
    assert_eq!(doc["sensors"]["scale_resolution_source"], "stated");
    let out = flexid()
        .args(["identify", "--method", "ekf", "--acc-noise", "0", "--input"])
        .arg(&samples)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("acc_noise_m_s2"), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}

/// Every crate's features as `cargo tree` resolves them (for the target and for build
/// scripts together), `dev`: with the dev-dependencies.
fn features(dev: bool) -> BTreeMap<String, BTreeSet<String>> {
    let edges = if dev {
        "normal,build,dev"
    } else {
        "normal,build"
    };
    let out = Command::new(std::env::var("CARGO").unwrap_or_else(|_| "cargo".into()))
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .args([
            "tree",
            "--frozen",
            "--prefix",
            "none",
            "--no-dedupe",
            "-e",
            edges,
        ])
        .args(["-f", "{p}|{f}"])
        .output()
        .expect("cargo tree runs");
    assert!(
        out.status.success(),
        "cargo tree: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let mut all: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for (p, f) in String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter_map(|l| l.split_once('|'))
    {
        let set = all
            .entry(p.trim_end_matches(" (*)").to_string())
            .or_default();
        set.extend(f.split(',').filter(|x| !x.is_empty()).map(str::to_string));
    }
    all
}

/// The README's two commands build the shared crates once: the demo's `cargo run
/// --release` and the tests' `cargo test --release` resolve every crate they share with the
/// same features (`Cargo.toml` turns on what the dev-dependencies would add). Before, the
/// tests rebuilt some 370 crates and flexid after the demo (`BENCHMARKS.md`, "Set-up").
#[test]
fn the_demo_and_the_tests_build_the_shared_crates_with_the_same_features() {
    let (plain, with_dev) = (features(false), features(true));
    assert!(
        plain.len() > 100,
        "cargo tree listed {} crates",
        plain.len()
    );
    let differ: Vec<String> = plain
        .iter()
        .filter_map(|(p, f)| {
            let g = with_dev.get(p)?;
            (g != f).then(|| format!("{p}: {f:?} without the dev-dependencies, {g:?} with"))
        })
        .collect();
    assert!(
        differ.is_empty(),
        "add these features to [dependencies]:\n{}",
        differ.join("\n")
    );
}
