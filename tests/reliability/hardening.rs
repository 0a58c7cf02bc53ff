//! The service under faults and strangers: the token on every route, a non-loopback bind
//! refused, every limit answered with a JSON error, the bounded queue answering 429, the
//! metrics, a graceful SIGTERM, SIGKILL at random moments, and an overloading client.

use crate::common;

use common::*;
use flexid::Sample;
use flexid::service::Limits;
use flexid::sim::{Simulator, builtin};
use rand::{RngExt, SeedableRng};
use serde_json::{Value, json};
use std::io::{BufRead, BufReader};
use std::sync::Arc;
use std::time::{Duration, Instant};

async fn create(client: &reqwest::Client, base: &str, id: &str, token: Option<&str>) -> u16 {
    create_axis(
        client,
        base,
        &json!({"id": id, "sample_period_s": 1e-4}),
        token,
    )
    .await
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_token_is_enforced_on_every_route() {
    let token = "s3cret-token";
    let server = Server::start(None, Limits::default(), Some(token)).await;
    let client = reqwest::Client::new();
    assert_eq!(create(&client, &server.base, "a", Some(token)).await, 201);
    assert_eq!(create(&client, &server.base, "b", None).await, 401);
    let mut checked = 0;
    for (method, path) in flexid::service::api::ROUTES {
        let url = format!("{}{}", server.base, path.replace("{id}", "a"));
        for (presented, expect_401) in [
            (None, true),
            (Some("wrong"), true),
            (Some("s3cret-tokeX"), true),
            (Some(token), false),
        ] {
            if !expect_401
                && (path.ends_with("/events") || path.ends_with("/ws") || *method == "delete")
            {
                continue; // endless or destructive: the refusals are what matters here
            }
            let mut r = match *method {
                "get" => client.get(&url),
                "post" => client
                    .post(&url)
                    .header("content-type", "application/json")
                    .body("{}"),
                "delete" => client.delete(&url),
                m => panic!("method {m}"),
            };
            if let Some(t) = presented {
                r = r.bearer_auth(t);
            }
            let r = r.send().await.unwrap();
            let code = r.status().as_u16();
            if *path == "/healthz" {
                assert_eq!(code, 200, "{method} {path} is open");
                continue;
            }
            if expect_401 {
                assert_eq!(code, 401, "{method} {path} with {presented:?}");
                assert!(r.headers().contains_key("www-authenticate"));
                let body: Value = r.json().await.unwrap();
                assert_eq!(body["error"], "unauthorized", "{body}");
                checked += 1;
            } else {
                assert_ne!(code, 401, "{method} {path} with the token");
            }
        }
    }
    // The axis is untouched by the refused requests, deletable with the token.
    let r = client
        .delete(format!("{}/v1/axes/a", server.base))
        .bearer_auth(token)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 204);
    assert!(checked >= 3 * (flexid::service::api::ROUTES.len() - 1));
    server.stop().await;
}

#[test]
fn a_non_loopback_bind_without_a_token_is_refused() {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_flexid"))
        .args(["serve", "--bind", "0.0.0.0:0", "--db"])
        .arg(temp_db("refused"))
        .env_remove("FLEXID_TOKEN")
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("without a token") && err.contains("--token"),
        "{err}"
    );
    // With the token from the environment it starts (and is stopped at once).
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_flexid"))
        .args(["serve", "--bind", "0.0.0.0:0", "--log-json", "--db"])
        .arg(temp_db("tokened"))
        .env("FLEXID_TOKEN", "t0ken")
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let mut lines = BufReader::new(child.stderr.take().unwrap()).lines();
    let serving = lines.any(|l| l.unwrap().contains("\"address\""));
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(serving, "started with FLEXID_TOKEN");
    // An empty token is refused too.
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_flexid"))
        .args(["serve", "--bind", "127.0.0.1:0", "--token", " ", "--db"])
        .arg(temp_db("empty"))
        .output()
        .unwrap();
    assert!(!out.status.success());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_limit_is_answered_with_a_json_error() {
    let limits = Limits {
        max_body_bytes: 200_000,
        max_records: 1000,
        max_axes: 2,
        max_stream_s: 0.6,
        idle_timeout_s: 0.3,
        queue_depth: 1,
        ..Default::default()
    };
    let server = Server::start(None, limits, None).await;
    let client = reqwest::Client::new();
    let base = &server.base;
    assert_eq!(create(&client, base, "a", None).await, 201);
    assert_eq!(create(&client, base, "b", None).await, 201);
    let r = client
        .post(format!("{base}/v1/axes"))
        .json(&json!({"id": "c", "sample_period_s": 1e-4}))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 403);
    assert_eq!(r.json::<Value>().await.unwrap()["error"], "axis_limit");

    let samples = traverse(1.0);
    let url = format!("{base}/v1/axes/a/samples");
    // Too many records: a batch is refused whole, a stream stops at the limit.
    let (code, doc) = post(&client, &url, "text/csv", csv(&samples[..1500])).await;
    assert_eq!(
        (code, doc["error"].as_str()),
        (413, Some("too_many_records")),
        "{doc}"
    );
    let (code, doc) = post(
        &client,
        &url,
        "application/octet-stream",
        binary(&samples[..1500]),
    )
    .await;
    assert_eq!(
        (code, doc["error"].as_str()),
        (413, Some("too_many_records")),
        "{doc}"
    );
    let applied = doc["accepted"].as_u64().unwrap();
    assert!(applied <= 1000, "{doc}");
    // Too large a body (declared, or streamed without a length).
    let (code, doc) = post(
        &client,
        &url,
        "application/x-ndjson",
        ndjson(&samples[applied as usize..][..3000]),
    )
    .await;
    assert_eq!(
        (code, doc["error"].as_str()),
        (413, Some("body_too_large")),
        "{doc}"
    );
    let mut raw = RawStream::open(server.addr, "/v1/axes/b/samples", "text/csv").await;
    // Under the record limit, over the byte limit: times padded with leading zeros.
    let mut fat = String::from("t,u,f,ddy\n");
    for s in &samples[..999] {
        fat += &format!("{:0>250},{},{},{}\n", s.t, s.u, s.f, s.ddy.unwrap());
    }
    raw.send(fat.as_bytes()).await;
    let (code, doc) = raw.answer(true).await;
    assert!(
        code == 413 && doc["error"] == "body_too_large",
        "{code} {doc}"
    );

    // A stalled body: 408 idle_timeout, the records before it applied.
    let before = server
        .state
        .axis("b")
        .unwrap()
        .pipeline
        .lock()
        .unwrap()
        .samples();
    let mut raw = RawStream::open(server.addr, "/v1/axes/b/samples", "application/x-ndjson").await;
    raw.send(ndjson(&samples[before as usize..][..10]).as_bytes())
        .await;
    let (code, doc) = raw.answer(false).await;
    assert_eq!(
        (code, doc["error"].as_str()),
        (408, Some("idle_timeout")),
        "{doc}"
    );
    assert_eq!(doc["accepted"], 10, "{doc}");

    // A stream that goes on too long: 408 stream_too_long.
    let start = before as usize + 10;
    let mut raw = RawStream::open(server.addr, "/v1/axes/b/samples", "application/x-ndjson").await;
    let mut sent = 0;
    for k in 0..12 {
        if !raw
            .send(ndjson(&samples[start + k * 10..][..10]).as_bytes())
            .await
        {
            break;
        }
        sent += 10;
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    let (code, doc) = raw.answer(true).await;
    assert_eq!(
        (code, doc["error"].as_str()),
        (408, Some("stream_too_long")),
        "{doc}"
    );
    assert!(doc["accepted"].as_u64().unwrap() > 0 && doc["accepted"].as_u64().unwrap() <= sent);

    // The queue: one request at a time on this axis; a second one meanwhile gets 429.
    let next = server
        .state
        .axis("b")
        .unwrap()
        .pipeline
        .lock()
        .unwrap()
        .samples() as usize;
    let mut holder =
        RawStream::open(server.addr, "/v1/axes/b/samples", "application/x-ndjson").await;
    holder.send(ndjson(&samples[next..][..5]).as_bytes()).await;
    tokio::time::sleep(Duration::from_millis(50)).await;
    let r = client
        .post(format!("{base}/v1/axes/b/samples"))
        .header("content-type", "application/x-ndjson")
        .body(ndjson(&samples[next + 5..][..5]))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 429);
    assert_eq!(r.headers()["retry-after"], "1");
    assert_eq!(r.json::<Value>().await.unwrap()["error"], "busy");
    let (code, doc) = holder.answer(true).await;
    assert_eq!(code, 200, "{doc}");
    // Axis a was not held up by b's queue.
    let a_next = server
        .state
        .axis("a")
        .unwrap()
        .pipeline
        .lock()
        .unwrap()
        .samples() as usize;
    let (code, doc) = post(&client, &url, "text/csv", csv(&samples[a_next..][..500])).await;
    assert_eq!(code, 200, "{doc}");

    // The metrics saw all of it.
    let text = client
        .get(format!("{base}/metrics"))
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
    assert_eq!(
        value("flexid_requests_rejected_total{reason=\"busy\"}"),
        1.0
    );
    assert!(value("flexid_requests_rejected_total{reason=\"limit\"}") >= 6.0);
    let accepted_a = value("flexid_samples_accepted_total{axis=\"a\"}");
    assert_eq!(accepted_a, (a_next + 500) as f64);
    assert_eq!(value("flexid_step_seconds_count{axis=\"a\"}"), accepted_a);
    assert_eq!(value("flexid_queue_depth{axis=\"a\"}"), 0.0);
    assert_eq!(value("flexid_axes"), 2.0);
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn rejections_are_counted_by_reason() {
    let server = Server::start(None, Limits::default(), None).await;
    let client = reqwest::Client::new();
    assert_eq!(create(&client, &server.base, "m", None).await, 201);
    let url = format!("{}/v1/axes/m/samples", server.base);
    let samples = traverse(0.1);
    let mut bad = samples[..100].to_vec();
    bad[50].t = bad[49].t; // time not increasing
    let (code, _) = post(&client, &url, "text/csv", csv(&bad)).await;
    assert_eq!(code, 422);
    let (code, _) = post(&client, &url, "text/csv", "t,u,f\n0,1\n").await;
    assert_eq!(code, 400);
    // A field list that is not ASCII is refused, not replaced by the default.
    let r = client
        .post(&url)
        .header("content-type", "application/octet-stream")
        .header(
            "x-flexid-fields",
            reqwest::header::HeaderValue::from_bytes(b"t,u,f,dd\xe9").unwrap(),
        )
        .body(binary(&samples[..10]))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 400);
    assert!(
        r.json::<Value>().await.unwrap()["detail"]
            .as_str()
            .unwrap()
            .contains("X-Flexid-Fields")
    );
    let (code, _) = post(&client, &url, "text/csv", csv(&samples[..100])).await;
    assert_eq!(code, 200);
    let text = client
        .get(format!("{}/metrics", server.base))
        .send()
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    assert!(
        text.contains("flexid_samples_rejected_total{reason=\"time_not_increasing\"} 100"),
        "{text}"
    );
    assert!(
        text.contains("flexid_samples_rejected_total{reason=\"malformed\"} 1"),
        "{text}"
    );
    assert!(
        text.contains("flexid_samples_accepted_total{axis=\"m\"} 100"),
        "{text}"
    );
    server.stop().await;
}

async fn samples_of(client: &reqwest::Client, base: &str, id: &str) -> u64 {
    let doc: Value = get_json(client, format!("{base}/v1/axes/{id}")).await;
    doc["samples"].as_u64().unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigterm_drains_the_stream_in_flight_snapshots_and_exits_zero() {
    let db = temp_db("sigterm");
    let client = reqwest::Client::new();
    let samples = traverse(1.0);
    let (mut child, base) = spawn_binary(&db, &[]);
    assert_eq!(create(&client, &base, "g", None).await, 201);
    let (code, _) = post(
        &client,
        &format!("{base}/v1/axes/g/samples"),
        "text/csv",
        csv(&samples[..3000]),
    )
    .await;
    assert_eq!(code, 200);
    let addr: std::net::SocketAddr = base.trim_start_matches("http://").parse().unwrap();
    let mut raw = RawStream::open(addr, "/v1/axes/g/samples", "application/x-ndjson").await;
    raw.send(ndjson(&samples[3000..3500]).as_bytes()).await;
    tokio::time::sleep(Duration::from_millis(200)).await;
    let pid = child.id().to_string();
    assert!(
        std::process::Command::new("kill")
            .args(["-TERM", &pid])
            .status()
            .unwrap()
            .success()
    );
    let (code, doc) = raw.answer(false).await;
    assert_eq!(
        (code, doc["error"].as_str()),
        (503, Some("shutting_down")),
        "{doc}"
    );
    assert_eq!(doc["accepted"], 500, "{doc}");
    let start = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        assert!(start.elapsed() < Duration::from_secs(10), "did not exit");
        std::thread::sleep(Duration::from_millis(20));
    };
    assert_eq!(status.code(), Some(0));
    let (mut child, base) = spawn_binary(&db, &[]);
    assert_eq!(
        samples_of(&client, &base, "g").await,
        3500,
        "the shutdown snapshot has every applied sample"
    );
    child.kill().unwrap();
    child.wait().unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigkill_at_random_moments_loses_no_acknowledged_snapshot() {
    let kills: usize = std::env::var("FLEXID_KILLS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(20);
    let db = temp_db("kills");
    let client = reqwest::Client::new();
    let samples = Arc::new(traverse(150.0));
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let mut acked_all: Vec<u64> = vec![];
    // Restarts that resumed from the store's newest snapshot (with samples in it), and
    // rounds whose ingest was acknowledged beyond every snapshot before it.
    let (mut resumed, mut progressed, mut last_stored) = (0, 0, 0u64);
    for round in 0..kills {
        let (mut child, base) = spawn_binary(&db, &[]);
        if round == 0 {
            assert_eq!(create(&client, &base, "k", None).await, 201);
        }
        let start = samples_of(&client, &base, "k").await;
        // After a restart the axis is at its last snapshot: at or past every acknowledged one.
        assert!(
            start >= acked_all.last().copied().unwrap_or(0),
            "round {round}: {start} < {acked_all:?}"
        );
        // Resumed from the newest snapshot in the store before the kill, exactly (not from
        // scratch, not from an older one).
        if round > 0 {
            assert_eq!(
                start, last_stored,
                "round {round}: came back at {start}, the store's newest snapshot is {last_stored}"
            );
            if start > 0 {
                resumed += 1;
            }
        }
        let (feeder_base, feeder_samples) = (base.clone(), samples.clone());
        // Told when the round's first new snapshot is acknowledged: the kill is timed from
        // there, so that every round has an acknowledged snapshot to lose.
        let (first_tx, first_rx) = tokio::sync::oneshot::channel::<()>();
        let feeder = tokio::spawn(async move {
            let mut first = Some(first_tx);
            let client = reqwest::Client::new();
            let mut acked = vec![];
            let mut next = start as usize;
            loop {
                let end = (next + 2500).min(feeder_samples.len());
                if end <= next {
                    break acked;
                }
                let r = client
                    .post(format!("{feeder_base}/v1/axes/k/samples"))
                    .header("content-type", "application/octet-stream")
                    .body(binary(&feeder_samples[next..end]))
                    .send()
                    .await;
                let Ok(r) = r else { break acked };
                let Ok(doc) = r.json::<Value>().await else {
                    break acked;
                };
                if let Some(s) = doc["snapshot_samples"].as_u64() {
                    acked.push(s);
                    if s > start
                        && let Some(tx) = first.take()
                    {
                        let _ = tx.send(());
                    }
                }
                match doc["samples"].as_u64() {
                    Some(n) => next = n as usize,
                    None => break acked,
                }
                // About 25x real time: enough samples for the whole series.
                tokio::time::sleep(Duration::from_millis(10)).await;
            }
        });
        assert!(
            matches!(
                tokio::time::timeout(Duration::from_secs(20), first_rx).await,
                Ok(Ok(()))
            ),
            "round {round}: no new snapshot acknowledged within 20 s of ingest"
        );
        tokio::time::sleep(Duration::from_millis(rng.random_range(30..300))).await;
        child.kill().unwrap(); // SIGKILL
        child.wait().unwrap();
        let acked = feeder.await.unwrap();
        // Every acknowledged snapshot is in the store.
        let stored: Vec<u64> = tokio::task::spawn_blocking({
            let db = db.clone();
            move || {
                flexid::service::store::Store::open(Some(&db))
                    .unwrap()
                    .snapshots("k")
                    .unwrap()
                    .into_iter()
                    .map(|(s, _)| s)
                    .collect()
            }
        })
        .await
        .unwrap();
        for s in acked.iter().filter(|&&s| s > 0) {
            assert!(
                stored.contains(s),
                "round {round}: acknowledged snapshot {s} missing from {stored:?}"
            );
        }
        last_stored = stored.iter().copied().max().unwrap_or(0);
        let before = acked_all.last().copied().unwrap_or(0);
        if acked.iter().any(|&s| s > before) {
            progressed += 1;
        }
        acked_all.extend(acked.iter().filter(|&&s| s > 0));
        acked_all.sort();
        acked_all.dedup();
    }
    // One last start: the estimates resume and take more samples.
    let (mut child, base) = spawn_binary(&db, &[]);
    let n = samples_of(&client, &base, "k").await;
    let (code, doc) = post(
        &client,
        &format!("{base}/v1/axes/k/samples"),
        "application/octet-stream",
        binary(&samples[n as usize..][..2000]),
    )
    .await;
    assert_eq!(code, 200, "{doc}");
    assert_eq!(doc["samples"], n + 2000);
    let params: Value = get_json(&client, format!("{base}/v1/axes/k/parameters")).await;
    assert!(
        params["ekf"]["fn_hz"].as_f64().unwrap().is_finite(),
        "{params}"
    );
    child.kill().unwrap();
    child.wait().unwrap();
    println!(
        "SIGKILL during ingestion {kills} times: {} distinct acknowledged snapshots all found after each restart; {progressed} rounds acknowledged a new snapshot, {resumed} restarts resumed from the store's newest snapshot, ended at {n} samples",
        acked_all.len()
    );
    // Every round acknowledged a new snapshot before its kill (asserted above: the kill
    // falls 30-300 ms after it, into the later batches and snapshots), so every restart
    // but the first must resume from a snapshot holding samples. (Timed from the round's
    // start instead, the kill fell before the round's first snapshot in 6 of 20 rounds of
    // a clean clone's first run, 2026-12-24, and the bound of 15 such rounds failed.)
    assert_eq!(progressed, kills, "rounds that acknowledged a new snapshot");
    assert_eq!(resumed, kills - 1, "restarts that resumed from a snapshot");
    assert!(n >= *acked_all.last().unwrap(), "ended at {n} samples");
}

fn peak_rss_kb(pid: u32) -> u64 {
    std::fs::read_to_string(format!("/proc/{pid}/status"))
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmHWM:"))?
                .split_whitespace()
                .nth(1)?
                .parse()
                .ok()
        })
        .unwrap_or(0)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_overloading_client_gets_429_while_other_axes_keep_real_time() {
    let db = temp_db("overload");
    let (mut child, base) = spawn_binary(&db, &["--queue-depth", "2"]);
    let client = reqwest::Client::new();
    assert_eq!(create(&client, &base, "flood", None).await, 201);
    assert_eq!(create(&client, &base, "paced", None).await, 201);
    let samples = Arc::new(traverse(30.0));
    let run_s = 3.0;
    // The flood: 8 connections sending 1 s batches back to back, each from its own slice of
    // time (the rejections for time order do not matter here, the queue does).
    let mut flood = vec![];
    for c in 0..8 {
        let (base, samples) = (base.clone(), samples.clone());
        flood.push(tokio::spawn(async move {
            let client = reqwest::Client::new();
            let (mut busy, mut other, mut retry_after) = (0, 0, true);
            let start = Instant::now();
            let mut k = c;
            while start.elapsed().as_secs_f64() < run_s {
                let chunk = &samples[(k * 10_000) % 290_000..][..10_000];
                k += 8;
                let r = client
                    .post(format!("{base}/v1/axes/flood/samples"))
                    .header("content-type", "application/octet-stream")
                    .body(binary(chunk))
                    .send()
                    .await
                    .expect("the server answers every request, 429 included");
                if r.status().as_u16() == 429 {
                    busy += 1;
                    retry_after &= r.headers().get("retry-after").is_some();
                } else {
                    other += 1;
                }
                let _ = r.bytes().await;
            }
            (busy, other, retry_after)
        }));
    }
    // The paced axis: 0.1 s of samples every 0.1 s, real time.
    let mut latencies = vec![];
    let start = Instant::now();
    let mut k = 0;
    while start.elapsed().as_secs_f64() < run_s {
        let due = Duration::from_millis(100 * k as u64);
        if let Some(wait) = due.checked_sub(start.elapsed()) {
            tokio::time::sleep(wait).await;
        }
        let t0 = Instant::now();
        let (code, doc) = post(
            &client,
            &format!("{base}/v1/axes/paced/samples"),
            "application/octet-stream",
            binary(&samples[k * 1000..][..1000]),
        )
        .await;
        assert_eq!(code, 200, "{doc}");
        latencies.push(t0.elapsed().as_secs_f64());
        k += 1;
    }
    let lag = start.elapsed().as_secs_f64() - k as f64 * 0.1;
    let (mut busy, mut other, mut retry_after) = (0, 0, true);
    for f in flood {
        let (b, o, r) = f.await.unwrap();
        busy += b;
        other += o;
        retry_after &= r;
    }
    let rss_mb = peak_rss_kb(child.id()) as f64 / 1024.0;
    child.kill().unwrap();
    child.wait().unwrap();
    latencies.sort_by(f64::total_cmp);
    let p = |q: f64| latencies[((latencies.len() - 1) as f64 * q).round() as usize] * 1e3;
    println!(
        "overload: flood got {busy} x 429 and {other} other answers; paced axis {k} batches of 0.1 s, latency p50 {:.1} ms, p99 {:.1} ms, max {:.1} ms, behind real time by {lag:.3} s; server peak RSS {rss_mb:.0} MB",
        p(0.5),
        p(0.99),
        p(1.0)
    );
    assert!(busy > 0, "the flood was never pushed back");
    assert!(retry_after, "every 429 has Retry-After");
    assert!(lag < 0.2, "the paced axis fell behind real time by {lag} s");
    assert!(p(0.5) < 50.0, "paced median latency {} ms", p(0.5));
    assert!(rss_mb < 300.0, "peak RSS {rss_mb} MB");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn pathological_axes_report_it_and_the_others_keep_serving() {
    let server = Server::start(None, Limits::default(), None).await;
    let client = reqwest::Client::new();
    let base = &server.base;
    let samples = traverse(6.0);
    for id in ["good", "flipped", "stuck", "huge"] {
        assert_eq!(create(&client, base, id, None).await, 201);
    }
    let feed = |id: &'static str, f: fn(usize, &Sample) -> Sample| {
        let body = binary(
            &samples
                .iter()
                .enumerate()
                .map(|(k, s)| f(k, s))
                .collect::<Vec<_>>(),
        );
        let (client, url) = (client.clone(), format!("{base}/v1/axes/{id}/samples"));
        async move { post(&client, &url, "application/octet-stream", body).await }
    };
    let (good, flipped, stuck, huge) = tokio::join!(
        feed("good", |_, s| *s),
        feed("flipped", |_, s| Sample {
            ddy: s.ddy.map(|a| -a),
            ..*s
        }),
        feed("stuck", |k, s| Sample {
            ddy: if k > 30_000 { Some(0.125) } else { s.ddy },
            ..*s
        }),
        feed("huge", |k, s| if (20_000..20_100).contains(&k) {
            Sample {
                u: 1e300,
                f: -1e300,
                ddy: Some(1e300),
                ..*s
            }
        } else {
            *s
        }),
    );
    for (id, (code, doc)) in [
        ("good", &good),
        ("flipped", &flipped),
        ("stuck", &stuck),
        ("huge", &huge),
    ] {
        assert_eq!(*code, 200, "{id}: {doc}");
    }
    let summary = |id: &str| {
        let (client, url) = (client.clone(), format!("{base}/v1/axes/{id}/parameters"));
        async move { get_json(&client, url).await }
    };
    let issues = |doc: &Value| -> Vec<String> {
        doc["health"]
            .as_array()
            .unwrap()
            .iter()
            .map(|h| h["issue"].as_str().unwrap().to_string())
            .collect()
    };
    let g = summary("good").await;
    assert!(issues(&g).is_empty(), "{g}");
    assert!(issues(&summary("flipped").await).contains(&"accelerometer_sign_flipped".to_string()));
    let st = summary("stuck").await;
    assert!(
        st["health"]
            .as_array()
            .unwrap()
            .iter()
            .any(|h| h["issue"] == "stuck" && h["channel"] == "ddy"),
        "{st}"
    );
    let h = summary("huge").await;
    for doc in [&g, &h] {
        for id in ["ekf", "rls"] {
            for k in ["fn_hz", "xi", "m1_kg", "mu"] {
                assert!(
                    doc[id][k].as_f64().is_some_and(f64::is_finite),
                    "{id}.{k}: {doc}"
                );
            }
        }
    }
    // The healthy axis identified as if nothing happened next to it (the simulated truth
    // at the last sample).
    let s = flexid::sim::Scenario {
        duration_s: 6.0,
        ..builtin::by_name("traverse").unwrap()
    };
    let truth = Simulator::new(&s).unwrap().last().unwrap().truth;
    let truth_fn = truth.wn_rad_s / std::f64::consts::TAU;
    let ekf_fn = g["ekf"]["fn_hz"].as_f64().unwrap();
    assert!(
        (ekf_fn / truth_fn - 1.0).abs() < 0.03,
        "EKF {ekf_fn} Hz vs truth {truth_fn} Hz"
    );
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_websocket_session_ends_at_the_stream_limit_with_its_records_applied() {
    use futures_util::{SinkExt, StreamExt};
    use tokio_tungstenite::tungstenite::Message;
    let limits = Limits {
        max_stream_s: 0.5,
        ..Limits::default()
    };
    let server = Server::start(None, limits, None).await;
    let client = reqwest::Client::new();
    assert_eq!(create(&client, &server.base, "w", None).await, 201);
    let url = format!("{}/v1/axes/w/ws", server.base.replace("http://", "ws://"));
    let (mut socket, _) = tokio_tungstenite::connect_async(&url).await.unwrap();
    let samples = traverse(1.0);
    let mut applied = 0;
    let mut last = Value::Null;
    for chunk in samples.chunks(500) {
        if socket
            .send(Message::Binary(binary(chunk).into()))
            .await
            .is_err()
        {
            break;
        }
        let Some(Ok(reply)) = socket.next().await else {
            break;
        };
        let Ok(text) = reply.to_text() else { break };
        last = serde_json::from_str(text).unwrap();
        if last["error"].is_string() {
            break;
        }
        applied += last["accepted"].as_u64().unwrap();
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    assert_eq!(last["error"], "stream_too_long", "{last}");
    assert_eq!(last["accepted"], applied, "{last}");
    let p = server
        .state
        .axis("w")
        .unwrap()
        .pipeline
        .lock()
        .unwrap()
        .samples();
    assert_eq!(p, applied);
    assert!(applied > 0 && applied < samples.len() as u64);
    server.stop().await;
}
