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

/// The probe of issue 14: an 800 000-record CSV batch with four readers of `/parameters`
/// on that axis held `/healthz` up to 2 s (handlers waited on the axis's lock on the
/// runtime's threads). Now the batch is applied in chunks on a blocking thread, `/metrics`
/// reads published figures and `/parameters` the document published after each chunk:
/// `/healthz`, `/metrics` and the readers' `/parameters` answer in milliseconds
/// throughout.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn healthz_metrics_and_parameters_answer_in_ms_while_an_axis_ingests_a_huge_batch() {
    let db = temp_db("stall");
    let mut server = spawn_served(serve_command(&db, &[]));
    let client = reqwest::Client::new();
    let body = json!({"id": "big", "sample_period_s": 1e-4});
    assert_eq!(create_axis(&client, &server.base, &body, None).await, 201);
    let samples = traverse(80.0);
    assert_eq!(samples.len(), 800_000);
    let body = csv(&samples);
    drop(samples);
    let bytes = body.len();
    let url = format!("{}/v1/axes/big/samples", server.base);
    let ingest = {
        let (client, url) = (client.clone(), url.clone());
        tokio::spawn(async move {
            let start = Instant::now();
            let r = post(&client, &url, "text/csv", body).await;
            (r, start.elapsed())
        })
    };
    let mut readers = vec![];
    for _ in 0..4 {
        let (client, base) = (client.clone(), server.base.clone());
        readers.push(tokio::spawn(async move {
            // The latency of each read [ms], and the samples it saw.
            let mut reads: Vec<(f64, u64)> = vec![];
            let end = Instant::now() + Duration::from_secs(120);
            while Instant::now() < end {
                let t = Instant::now();
                let r = client
                    .get(format!("{base}/v1/axes/big/parameters"))
                    .send()
                    .await
                    .unwrap();
                assert_eq!(r.status().as_u16(), 200);
                let doc: Value = r.json().await.unwrap();
                let samples = doc["samples"].as_u64().unwrap();
                reads.push((t.elapsed().as_secs_f64() * 1e3, samples));
                if samples == 800_000 {
                    break;
                }
            }
            reads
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
    let mut reads = vec![];
    for r in readers {
        reads.extend(r.await.unwrap());
    }
    // The reads that met the batch being applied (the axis between empty and whole).
    let mut applying: Vec<f64> = reads
        .iter()
        .filter(|(_, n)| (1..800_000).contains(n))
        .map(|(ms, _)| *ms)
        .collect();
    let mut all: Vec<f64> = reads.iter().map(|(ms, _)| *ms).collect();
    let (h50, h100) = (percentile(&mut healthz, 0.5), percentile(&mut healthz, 1.0));
    let (m50, m100) = (percentile(&mut metrics, 0.5), percentile(&mut metrics, 1.0));
    let (p50, p100) = (percentile(&mut all, 0.5), percentile(&mut all, 1.0));
    let (a50, a100) = if applying.is_empty() {
        (f64::NAN, f64::NAN)
    } else {
        (
            percentile(&mut applying, 0.5),
            percentile(&mut applying, 1.0),
        )
    };
    let slowest = |keep: &dyn Fn(u64) -> bool| {
        reads
            .iter()
            .filter(|(_, n)| keep(*n))
            .map(|(ms, _)| *ms)
            .fold(0.0, f64::max)
    };
    println!(
        "slowest /parameters read that saw 0 samples: {:.1} ms, part of the batch: {:.1} ms, all of it: {:.1} ms",
        slowest(&|n| n == 0),
        slowest(&|n| (1..800_000).contains(&n)),
        slowest(&|n| n == 800_000)
    );
    println!(
        "800 000-record CSV batch ({bytes} bytes) answered in {took:.1?} beside 4 readers of /parameters: /healthz p50 {h50:.1} ms p100 {h100:.1} ms, /metrics p50 {m50:.1} ms p100 {m100:.1} ms over {} probes; /parameters p50 {p50:.1} ms p100 {p100:.1} ms over {} reads, of which {} while the batch was applied: p50 {a50:.1} ms p100 {a100:.1} ms",
        healthz.len(),
        all.len(),
        applying.len()
    );
    assert!(healthz.len() >= 20, "too few probes: {}", healthz.len());
    assert!(h100 < 50.0, "/healthz p100 {h100} ms");
    assert!(m100 < 50.0, "/metrics p100 {m100} ms");
    assert!(
        all.len() >= 8,
        "the readers were served meanwhile: {}",
        all.len()
    );
    // Before the published document the readers waited for the whole batch (the applier
    // takes the pipeline's lock again at once after each chunk): p100 1.1 and 1.2 s in two
    // runs, no read seeing a part of the batch. With it, four runs on the project's
    // 2-core machine gave p100 12 to 22 ms (the readers' own requests loading both cores);
    // 50 ms is about twice the worst.
    assert!(
        !applying.is_empty(),
        "no read saw the batch half applied: the readers waited for all of it"
    );
    assert!(
        p100 < 50.0,
        "/parameters p100 {p100:.1} ms (measured worst 22 ms; bound 50 ms)"
    );
    assert_eq!(server.terminate(Duration::from_secs(10)).0, Some(0));
}
