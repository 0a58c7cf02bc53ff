//! The `flexid` binary, driven as a user would.

use flexid::exchange::SampleReader;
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
    for name in flexid::sim::builtin::NAMES {
        assert!(
            text.lines().any(|l| l.starts_with(name)),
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
