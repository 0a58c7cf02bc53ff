//! Load client for `flexid serve`: N axes at 10 kHz each, streamed in real time over HTTP
//! (packed f64 bodies, one batch per axis every `--batch-ms`), from a separate process.
//!
//! ```text
//! flexid serve --db /tmp/load.db &
//! cargo run --release --features examples --example load -- --axes 50 --seconds 20
//! ```
//!
//! Prints, for the whole run: the batch latency percentiles, the samples per second the
//! service took, how many axes kept real time (never behind by more than one batch at the
//! end, no refusal), and the 429s. Exit status 1 when any axis fell behind.

mod common;

use std::sync::Arc;
use std::time::{Duration, Instant};

struct Args {
    base: String,
    axes: usize,
    seconds: f64,
    batch_ms: u64,
    token: Option<String>,
}

fn args() -> Result<Args, String> {
    let mut a = Args {
        base: "http://127.0.0.1:8080".into(),
        axes: 50,
        seconds: 20.0,
        batch_ms: 100,
        token: std::env::var("FLEXID_TOKEN").ok(),
    };
    let mut it = std::env::args().skip(1);
    while let Some(flag) = it.next() {
        let mut value = || it.next().ok_or(format!("{flag} needs a value"));
        match flag.as_str() {
            "--base" => a.base = value()?,
            "--axes" => a.axes = value()?.parse().map_err(|e| format!("--axes: {e}"))?,
            "--seconds" => a.seconds = value()?.parse().map_err(|e| format!("--seconds: {e}"))?,
            "--batch-ms" => {
                a.batch_ms = value()?.parse().map_err(|e| format!("--batch-ms: {e}"))?
            }
            "--token" => a.token = Some(value()?),
            other => return Err(format!("unknown flag {other}")),
        }
    }
    Ok(a)
}

#[derive(Default)]
struct AxisResult {
    latencies_s: Vec<f64>,
    busy: usize,
    errors: usize,
    samples: usize,
    /// How far behind real time the last batch was answered [s].
    final_lag_s: f64,
}

#[tokio::main]
async fn main() -> Result<(), Box<dyn std::error::Error>> {
    let a = args()?;
    let period = common::PERIOD_S;
    let (_, bodies) = common::traverse_bodies(a.batch_ms, a.seconds)?;
    let bodies = Arc::new(bodies);
    let client = reqwest::Client::builder()
        .pool_max_idle_per_host(a.axes + 8)
        .build()?;
    let auth = |r: reqwest::RequestBuilder| match &a.token {
        Some(t) => r.bearer_auth(t),
        None => r,
    };
    let run = std::process::id();
    for i in 0..a.axes {
        let id = format!("load-{run}-{i}");
        let r = auth(client.post(format!("{}/v1/axes", a.base)))
            .json(&serde_json::json!({"id": id, "sample_period_s": period}))
            .send()
            .await?;
        if !r.status().is_success() {
            return Err(format!("creating {id}: {} {}", r.status(), r.text().await?).into());
        }
    }
    let start = Instant::now() + Duration::from_millis(200);
    let mut tasks = vec![];
    for i in 0..a.axes {
        let (client, bodies, base) = (client.clone(), bodies.clone(), a.base.clone());
        let token = a.token.clone();
        let url = format!("{base}/v1/axes/load-{run}-{i}/samples");
        // Spread the axes over the batch period.
        let offset = Duration::from_micros(a.batch_ms * 1000 * i as u64 / a.axes as u64);
        let batch = Duration::from_millis(a.batch_ms);
        tasks.push(tokio::spawn(async move {
            let mut out = AxisResult::default();
            for (k, body) in bodies.iter().enumerate() {
                // Batch k holds the samples of [k, k+1) batch periods: it exists at k+1.
                let due = start + offset + batch * (k as u32 + 1);
                tokio::time::sleep_until(due.into()).await;
                let t0 = Instant::now();
                let mut r = client
                    .post(&url)
                    .header("content-type", "application/octet-stream")
                    .body(body.clone());
                if let Some(t) = &token {
                    r = r.bearer_auth(t);
                }
                match r.send().await {
                    Ok(r) if r.status().is_success() => {
                        let _ = r.bytes().await;
                        out.samples += body.len() / 32;
                    }
                    Ok(r) if r.status().as_u16() == 429 => out.busy += 1,
                    _ => out.errors += 1,
                }
                out.latencies_s.push(t0.elapsed().as_secs_f64());
                out.final_lag_s = Instant::now().saturating_duration_since(due).as_secs_f64();
            }
            out
        }));
    }
    let mut results = vec![];
    for t in tasks {
        results.push(t.await?);
    }
    let wall = start.elapsed().as_secs_f64();
    let mut lat: Vec<f64> = results
        .iter()
        .flat_map(|r| r.latencies_s.iter().copied())
        .collect();
    lat.sort_by(f64::total_cmp);
    let q = |p: f64| lat[((lat.len() - 1) as f64 * p).round() as usize] * 1e3;
    let batch_s = a.batch_ms as f64 * 1e-3;
    let kept = results
        .iter()
        .filter(|r| r.busy == 0 && r.errors == 0 && r.final_lag_s < batch_s)
        .count();
    let samples: usize = results.iter().map(|r| r.samples).sum();
    let busy: usize = results.iter().map(|r| r.busy).sum();
    let errors: usize = results.iter().map(|r| r.errors).sum();
    let worst_lag = results.iter().map(|r| r.final_lag_s).fold(0.0, f64::max);
    println!(
        "axes {} at 10 kHz, {} s, {} ms batches: {kept}/{} kept real time; {:.0} samples/s taken; \
         batch latency p50 {:.1} ms, p90 {:.1} ms, p99 {:.1} ms, max {:.1} ms; worst final lag {:.0} ms; \
         429s {busy}, errors {errors}",
        a.axes,
        a.seconds,
        a.batch_ms,
        a.axes,
        samples as f64 / wall,
        q(0.5),
        q(0.9),
        q(0.99),
        q(1.0),
        worst_lag * 1e3,
    );
    for i in 0..a.axes {
        let _ = auth(client.delete(format!("{}/v1/axes/load-{run}-{i}", a.base)))
            .send()
            .await;
    }
    if kept < a.axes {
        std::process::exit(1);
    }
    Ok(())
}
