//! Issue 14, "no lock on the runtime's threads": readers beside a huge ingest. Alone in
//! its file, so that no other test of the suite runs beside it and the latencies measured
//! are the service's.

mod common;

use common::*;
use serde_json::{Value, json};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

fn percentile(v: &mut [f64], q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

/// Reads `path` from `base` until `done` (the batch answered), each read's latency [ms].
async fn read_until(client: reqwest::Client, url: String, done: Arc<AtomicBool>) -> Vec<f64> {
    let mut reads = vec![];
    let end = Instant::now() + Duration::from_secs(120);
    while !done.load(Ordering::SeqCst) && Instant::now() < end {
        let t = Instant::now();
        let r = client.get(&url).send().await.unwrap();
        assert_eq!(r.status().as_u16(), 200, "{url}");
        let _: Value = r.json().await.unwrap();
        reads.push(t.elapsed().as_secs_f64() * 1e3);
    }
    reads
}

/// The `parameters` events of the SSE stream `r`, opened at `opened`, as (seconds since
/// then, the document's `samples`), until one shows `last` samples.
async fn parameters_events(
    mut r: reqwest::Response,
    opened: Instant,
    last: u64,
) -> Vec<(f64, u64)> {
    let (mut text, mut events) = (String::new(), vec![]);
    let end = opened + Duration::from_secs(120);
    while Instant::now() < end {
        let Ok(Some(chunk)) = tokio::time::timeout(Duration::from_secs(5), r.chunk())
            .await
            .unwrap_or(Ok(None))
        else {
            break;
        };
        let at = opened.elapsed().as_secs_f64();
        text.push_str(&String::from_utf8_lossy(&chunk));
        while let Some(k) = text.find("\n\n") {
            let block: String = text.drain(..k + 2).collect();
            if block.lines().any(|l| l == "event: parameters")
                && let Some(data) = block.lines().find_map(|l| l.strip_prefix("data: "))
            {
                let doc: Value = serde_json::from_str(data).unwrap();
                events.push((at, doc["samples"].as_u64().unwrap()));
            }
        }
        if events.last().is_some_and(|e| e.1 == last) {
            break;
        }
    }
    events
}

/// p99 and p100 of `v` [ms], checked against the bounds of a loaded 2-core machine:
/// p99 ≤ 50 ms, p100 ≤ 200 ms (a reader waiting for the whole batch waited 1.1-1.2 s).
fn bounded(what: &str, v: &mut [f64]) -> (f64, f64) {
    assert!(!v.is_empty(), "{what}: no reads");
    let (p99, p100) = (percentile(v, 0.99), percentile(v, 1.0));
    assert!(
        p99 <= 50.0 && p100 <= 200.0,
        "{what}: p99 {p99:.1} ms, p100 {p100:.1} ms over {} reads (bounds: p99 50 ms, p100 200 ms)",
        v.len()
    );
    (p99, p100)
}

/// The probe of issue 14: an 800 000-record CSV batch with four readers of `/parameters`
/// on that axis held `/healthz` up to 2 s (handlers waited on the axis's lock on the
/// runtime's threads). Now the batch is applied in chunks on a blocking thread, `/metrics`
/// reads published figures and `/parameters` (and the SSE `parameters` event) the
/// document published after each chunk, and the applier hands the pipeline's lock to the
/// threads waiting for it between two chunks: `/healthz`, `/metrics`, the readers'
/// `/parameters`, `/estimates?limit=10` and the axis's summary answer in milliseconds
/// throughout, and the `parameters` event keeps its pace of one a second.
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
    // The SSE stream, open before the batch is posted.
    let stream = client
        .get(format!("{}/v1/axes/big/events", server.base))
        .send()
        .await
        .unwrap();
    assert_eq!(stream.status().as_u16(), 200);
    let opened = Instant::now();
    let events = tokio::spawn(parameters_events(stream, opened, 800_000));
    let url = format!("{}/v1/axes/big/samples", server.base);
    let ingest = {
        let (client, url) = (client.clone(), url.clone());
        tokio::spawn(async move {
            let start = Instant::now();
            let r = post(&client, &url, "text/csv", body).await;
            (r, start.elapsed(), start)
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
    // Readers that take the pipeline's lock (on a blocking thread): they waited for the
    // whole batch while the applier took the lock again at once after each chunk.
    let done = Arc::new(AtomicBool::new(false));
    let locking: Vec<_> = ["/v1/axes/big/estimates?limit=10", "/v1/axes/big"]
        .into_iter()
        .map(|path| {
            tokio::spawn(read_until(
                client.clone(),
                format!("{}{path}", server.base),
                done.clone(),
            ))
        })
        .collect();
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
    done.store(true, Ordering::SeqCst);
    let ((code, doc), took, posted) = ingest.await.unwrap();
    assert_eq!(
        (code, doc["samples"].as_u64()),
        (200, Some(800_000)),
        "{doc}"
    );
    let mut reads = vec![];
    for r in readers {
        reads.extend(r.await.unwrap());
    }
    let mut estimates = vec![];
    let mut summary = vec![];
    for (k, r) in locking.into_iter().enumerate() {
        let v = r.await.unwrap();
        if k == 0 {
            estimates = v;
        } else {
            summary = v;
        }
    }
    let parameters = events.await.unwrap();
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
    let e50 = percentile(&mut estimates, 0.5);
    let s50 = percentile(&mut summary, 0.5);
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
    // The `parameters` events while the batch was applied (from the post to its answer,
    // on the stream's clock), and the longest wait for the next one.
    let (from, to) = (
        posted.duration_since(opened).as_secs_f64(),
        (posted + took).duration_since(opened).as_secs_f64(),
    );
    let mut at: Vec<f64> = vec![from];
    at.extend(
        parameters
            .iter()
            .map(|e| e.0)
            .filter(|t| (from..to).contains(t)),
    );
    at.push(to);
    let gap = at.windows(2).map(|w| w[1] - w[0]).fold(0.0, f64::max);
    let partial = parameters
        .iter()
        .filter(|e| (1..800_000).contains(&e.1))
        .count();
    println!(
        "800 000-record CSV batch ({bytes} bytes) answered in {took:.1?} beside 4 readers of /parameters, one of /estimates?limit=10, one of the summary and an SSE stream: /healthz p50 {h50:.1} ms p100 {h100:.1} ms, /metrics p50 {m50:.1} ms p100 {m100:.1} ms over {} probes; /parameters p50 {p50:.1} ms p100 {p100:.1} ms over {} reads, of which {} while the batch was applied: p50 {a50:.1} ms p100 {a100:.1} ms; /estimates p50 {e50:.1} ms over {} reads, summary p50 {s50:.1} ms over {} reads; {} parameters events, {partial} of a part of the batch, longest wait for one while it was applied {gap:.2} s",
        healthz.len(),
        all.len(),
        applying.len(),
        estimates.len(),
        summary.len(),
        parameters.len(),
    );
    assert!(healthz.len() >= 20, "too few probes: {}", healthz.len());
    // Bounds for the project's loaded 2-core machine (another session's builds beside
    // it): p99 50 ms, p100 200 ms. A reader waiting for the whole batch waited 1.1-1.2 s.
    let (h99, h100) = bounded("/healthz", &mut healthz);
    let (m99, m100) = bounded("/metrics", &mut metrics);
    // Issue 14's own bound for the two that take no lock at all: p100 under 50 ms
    // (measured 8-9 ms for /healthz beside this batch).
    for (what, p100) in [("/healthz", h100), ("/metrics", m100)] {
        assert!(p100 < 50.0, "{what}: p100 {p100:.1} ms, bound 50 ms");
    }
    assert!(
        all.len() >= 8,
        "the readers were served meanwhile: {}",
        all.len()
    );
    // Before the published document the readers waited for the whole batch (the applier
    // takes the pipeline's lock again at once after each chunk): p100 1.1 and 1.2 s in two
    // runs, no read seeing a part of the batch. With it, four runs on the project's
    // 2-core machine gave p100 12 to 22 ms (the readers' own requests loading both cores).
    assert!(
        !applying.is_empty(),
        "no read saw the batch half applied: the readers waited for all of it"
    );
    let (p99, p100) = bounded("/parameters", &mut all);
    // The readers that lock the pipeline: before the hand-off between chunks they waited
    // for the whole batch (`std::sync::Mutex` is not fair).
    for (what, v) in [
        ("/estimates?limit=10", &estimates),
        ("the summary", &summary),
    ] {
        assert!(v.len() >= 8, "{what} served meanwhile: {} reads", v.len());
    }
    let (e99, e100) = bounded("/estimates?limit=10", &mut estimates);
    let (s99, s100) = bounded("GET /v1/axes/big", &mut summary);
    // The SSE `parameters` event, once a second, from the published document: before, the
    // stream's tick waited for the pipeline's lock (for the whole batch, unless let in
    // between two chunks by chance) before queueing it. (How many show a part of the
    // batch depends on how long it is applied: printed, not bounded.)
    // One a second: 1.0 s measured; before, 1.9 s in one run (the stream's tick let in
    // between two chunks by chance) and up to the whole batch.
    assert!(
        gap <= 1.5,
        "the longest wait for a parameters event while the batch was applied: {gap:.2} s (one a second; bound 1.5 s): {parameters:?}"
    );
    println!(
        "p99 / p100 [ms]: /healthz {h99:.1} / {h100:.1}, /metrics {m99:.1} / {m100:.1}, /parameters {p99:.1} / {p100:.1}, /estimates {e99:.1} / {e100:.1}, summary {s99:.1} / {s100:.1}"
    );
    assert_eq!(server.terminate(Duration::from_secs(10)).0, Some(0));
}
