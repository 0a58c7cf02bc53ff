//! One test per defect fixed from issue 15 (what a control engineer meets first), each
//! named after the defect, over real HTTP where the defect was seen there.

mod common;

use common::*;
use serde_json::{Value, json};

async fn axis(client: &reqwest::Client, base: &str, id: &str) {
    let body = json!({"id": id, "sample_period_s": 1e-4});
    assert_eq!(create_axis(client, base, &body, None).await, 201);
}

/// Issue 15, item 2: a 1 kHz recording posted to a 10 kHz axis answered 200
/// `{"accepted":10000,"gaps_bridged":9999}`.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_recording_at_another_period_was_accepted_as_gaps() {
    let server = Server::start(None, Default::default(), None).await;
    let client = reqwest::Client::new();
    axis(&client, &server.base, "a").await;
    let slow: Vec<_> = traverse(1.0).into_iter().step_by(10).collect();
    let url = format!("{}/v1/axes/a/samples", server.base);
    let (status, doc) = post(&client, &url, "text/csv", csv(&slow)).await;
    assert_eq!(
        (status, doc["error"].as_str()),
        (422, Some("period_mismatch"))
    );
    let detail = doc["detail"].as_str().unwrap();
    assert!(
        detail.contains("1e-3 s") && detail.contains("1e-4 s"),
        "{detail}"
    );
    let p: Value = get_json(&client, format!("{}/v1/axes/a/parameters", server.base)).await;
    assert_eq!(p["samples"], 0, "nothing applied");
    server.stop().await;
}

/// Issue 15, item 2: `flexid identify --period` that the time stamps contradict warned and
/// went on, printing `"status": "diverged"`; now it exits 2 naming both periods.
#[test]
fn a_period_the_time_stamps_contradict_was_a_warning() {
    let dir = std::env::temp_dir().join(format!("flexid-regression-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let samples = dir.join("s.csv");
    let exe = env!("CARGO_BIN_EXE_flexid");
    let sim = std::process::Command::new(exe)
        .args(["simulate", "--scenario", "parked_prbs", "--duration", "0.5"])
        .arg("--out")
        .arg(&samples)
        .status()
        .unwrap();
    assert!(sim.success());
    let out = std::process::Command::new(exe)
        .args(["identify", "--method", "ekf", "--period", "1e-3", "--input"])
        .arg(&samples)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("1e-3 s") && err.contains("1e-4 s"), "{err}");
    assert!(!String::from_utf8_lossy(&out.stdout).contains("diverged"));
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Issue 15, item 9: `flexid_samples_rejected_total` mixed samples (a refused batch
/// counted all its samples) with requests (busy, limit, unauthorized counted one each).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn rejected_requests_were_counted_as_samples() {
    let limits = flexid::service::Limits {
        max_records: 50,
        ..Default::default()
    };
    let server = Server::start(None, limits, None).await;
    let client = reqwest::Client::new();
    axis(&client, &server.base, "m").await;
    let url = format!("{}/v1/axes/m/samples", server.base);
    let samples = traverse(0.01);
    let mut bad = samples[..40].to_vec();
    bad[20].t = bad[19].t;
    assert_eq!(post(&client, &url, "text/csv", csv(&bad)).await.0, 422);
    assert_eq!(post(&client, &url, "text/csv", csv(&bad)).await.0, 422);
    assert_eq!(
        post(&client, &url, "text/csv", csv(&samples[..60])).await.0,
        413
    );
    let text = client
        .get(format!("{}/metrics", server.base))
        .send()
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    let value = |line: &str| -> f64 {
        text.lines()
            .find(|l| l.starts_with(line))
            .and_then(|l| l.rsplit(' ').next()?.parse().ok())
            .unwrap_or_else(|| panic!("{line} missing in\n{text}"))
    };
    let samples_tni = "flexid_samples_rejected_total{reason=\"time_not_increasing\"}";
    let requests_tni = "flexid_requests_rejected_total{reason=\"time_not_increasing\"}";
    assert_eq!(value(samples_tni), 80.0);
    assert_eq!(value(requests_tni), 2.0);
    assert_eq!(
        value("flexid_requests_rejected_total{reason=\"limit\"}"),
        1.0
    );
    assert!(
        !text.contains("flexid_samples_rejected_total{reason=\"limit\"}"),
        "limits turn requests away, not samples:\n{text}"
    );
    let help = |name: &str| {
        text.lines()
            .find(|l| l.starts_with(&format!("# HELP {name} ")))
            .unwrap_or_else(|| panic!("no HELP for {name}"))
            .to_string()
    };
    assert!(help("flexid_samples_rejected_total").contains("Samples"));
    assert!(help("flexid_requests_rejected_total").contains("Requests"));
    server.stop().await;
}
