//! Issue 14, "no lock on the runtime's threads": readers beside a huge ingest. Alone in
//! its file, so that no other test of the suite runs beside it and the latencies measured
//! are the service's.

mod common;

use common::*;
use serde_json::{Value, json};
use std::time::{Duration, Instant};

fn percentile(v: &mut [f64], q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

/// The probe of issue 14: an 800 000-record batch with four readers of `/parameters` on
/// that axis held `/healthz` up to 2 s (handlers waited on the axis's lock on the
/// runtime's threads). Now the batch is applied in chunks on a blocking thread, readers
/// lock on blocking threads too, and `/metrics` reads published figures: `/healthz` and
/// `/metrics` answer in milliseconds throughout.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn healthz_and_metrics_answer_in_ms_while_an_axis_ingests_a_huge_batch() {
    let db = temp_db("stall");
    let mut server = spawn_served(serve_command(&db, &[]));
    let client = reqwest::Client::new();
    let body = json!({"id": "big", "sample_period_s": 1e-4});
    assert_eq!(create_axis(&client, &server.base, &body, None).await, 201);
    let body = binary(&traverse(80.0));
    let url = format!("{}/v1/axes/big/samples", server.base);
    let ingest = {
        let (client, url) = (client.clone(), url.clone());
        tokio::spawn(async move {
            let start = Instant::now();
            let r = post(&client, &url, "application/octet-stream", body).await;
            (r, start.elapsed())
        })
    };
    let mut readers = vec![];
    for _ in 0..4 {
        let (client, base) = (client.clone(), server.base.clone());
        readers.push(tokio::spawn(async move {
            let mut n = 0;
            let end = Instant::now() + Duration::from_secs(60);
            while Instant::now() < end {
                let r = client
                    .get(format!("{base}/v1/axes/big/parameters"))
                    .send()
                    .await
                    .unwrap();
                assert_eq!(r.status().as_u16(), 200);
                let doc: Value = r.json().await.unwrap();
                n += 1;
                if doc["samples"].as_u64() == Some(800_000) {
                    break;
                }
            }
            n
        }));
    }
    let (mut healthz, mut metrics) = (vec![], vec![]);
    let probe = reqwest::Client::new();
    while !ingest.is_finished() {
        let t = Instant::now();
        let r = probe
            .get(format!("{}/healthz", server.base))
            .send()
            .await
            .unwrap();
        assert_eq!(r.status().as_u16(), 200);
        healthz.push(t.elapsed().as_secs_f64() * 1e3);
        let t = Instant::now();
        let r = probe
            .get(format!("{}/metrics", server.base))
            .send()
            .await
            .unwrap();
        let _ = r.text().await.unwrap();
        metrics.push(t.elapsed().as_secs_f64() * 1e3);
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    let ((code, doc), took) = ingest.await.unwrap();
    assert_eq!(
        (code, doc["samples"].as_u64()),
        (200, Some(800_000)),
        "{doc}"
    );
    let reads: u32 = {
        let mut n = 0;
        for r in readers {
            n += r.await.unwrap();
        }
        n
    };
    let (h50, h100) = (percentile(&mut healthz, 0.5), percentile(&mut healthz, 1.0));
    let (m50, m100) = (percentile(&mut metrics, 0.5), percentile(&mut metrics, 1.0));
    println!(
        "800 000-record batch applied in {took:.1?} beside 4 readers of /parameters ({reads} reads): /healthz p50 {h50:.1} ms p100 {h100:.1} ms, /metrics p50 {m50:.1} ms p100 {m100:.1} ms over {} probes",
        healthz.len()
    );
    assert!(healthz.len() >= 20, "too few probes: {}", healthz.len());
    assert!(h100 < 50.0, "/healthz p100 {h100} ms");
    assert!(m100 < 50.0, "/metrics p100 {m100} ms");
    assert!(reads >= 8, "the readers were served meanwhile: {reads}");
    assert_eq!(server.terminate(Duration::from_secs(10)).0, Some(0));
}
