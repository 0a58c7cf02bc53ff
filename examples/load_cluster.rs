//! Load client for a flexid cluster (`flexid serve --nats`): N axes at 10 kHz each,
//! published in real time into the cluster's stream (packed f64, one message per axis
//! every `--batch-ms`, each waiting for its JetStream acknowledgement), from a separate
//! process; the workers' `/metrics` say what they applied.
//!
//! ```text
//! cargo run --release --features examples --example load_cluster -- --nats nats://127.0.0.1:4220 \
//!     --workers http://127.0.0.1:8081,http://127.0.0.1:8082 --axes 50 --seconds 20
//! ```
//!
//! Prints: the samples per second published and applied while publishing, the most
//! messages any worker had pending, how long the workers took to apply the rest after the
//! last message was published, and the axes each worker owned. Exit status 1 when the
//! workers did not apply every sample within 60 s of the end.

mod common;

use std::time::{Duration, Instant};

struct Args {
    nats: String,
    workers: Vec<String>,
    axes: usize,
    seconds: f64,
    batch_ms: u64,
}

fn args() -> Result<Args, String> {
    let mut a = Args {
        nats: "nats://127.0.0.1:4222".into(),
        workers: vec!["http://127.0.0.1:8080".into()],
        axes: 20,
        seconds: 20.0,
        batch_ms: 100,
    };
    let mut it = std::env::args().skip(1);
    while let Some(flag) = it.next() {
        let mut value = || it.next().ok_or(format!("{flag} needs a value"));
        match flag.as_str() {
            "--nats" => a.nats = value()?,
            "--workers" => a.workers = value()?.split(',').map(String::from).collect(),
            "--axes" => a.axes = value()?.parse().map_err(|e| format!("--axes: {e}"))?,
            "--seconds" => a.seconds = value()?.parse().map_err(|e| format!("--seconds: {e}"))?,
            "--batch-ms" => {
                a.batch_ms = value()?.parse().map_err(|e| format!("--batch-ms: {e}"))?
            }
            other => return Err(format!("unknown flag {other}")),
        }
    }
    Ok(a)
}

/// The sum over the workers of a worker-wide figure of `/metrics` (`name{worker="…"} v`).
async fn summed(http: &reqwest::Client, workers: &[String], name: &str) -> Vec<f64> {
    let mut out = vec![];
    for w in workers {
        let text = match http.get(format!("{w}/metrics")).send().await {
            Ok(r) => r.text().await.unwrap_or_default(),
            Err(_) => String::new(),
        };
        let v = text
            .lines()
            .filter(|l| l.starts_with(&format!("{name}{{")))
            .filter_map(|l| l.rsplit(' ').next()?.parse::<f64>().ok())
            .sum();
        out.push(v);
    }
    out
}

#[tokio::main]
async fn main() -> Result<(), Box<dyn std::error::Error>> {
    let a = args()?;
    let period = common::PERIOD_S;
    let (per_batch, bodies) = common::traverse_bodies(a.batch_ms, a.seconds)?;
    let batches = bodies.len();
    let urls: Vec<&str> = a.nats.split(',').collect();
    let nats = async_nats::connect(urls.as_slice()).await?;
    let js = async_nats::jetstream::new(nats);
    let http = reqwest::Client::new();
    let run = std::process::id();
    let ids: Vec<String> = (0..a.axes).map(|i| format!("lc{run}-{i}")).collect();
    for id in &ids {
        let r = http
            .post(format!("{}/v1/axes", a.workers[0]))
            .json(&serde_json::json!({"id": id, "sample_period_s": period}))
            .send()
            .await?;
        if !r.status().is_success() {
            return Err(format!("creating {id}: {} {}", r.status(), r.text().await?).into());
        }
    }
    // Every axis owned before the clock starts (a worker takes a lease per half second).
    let wait = Instant::now();
    loop {
        let owned: f64 = summed(&http, &a.workers, "flexid_cluster_owned_axes")
            .await
            .iter()
            .sum();
        if owned as usize >= a.axes {
            break;
        }
        if wait.elapsed() > Duration::from_secs_f64(10.0 + a.axes as f64) {
            return Err(format!("{owned} of {} axes owned", a.axes).into());
        }
        tokio::time::sleep(Duration::from_millis(250)).await;
    }
    let owned = summed(&http, &a.workers, "flexid_cluster_owned_axes").await;
    let applied0: f64 = summed(&http, &a.workers, "flexid_cluster_messages_applied_total")
        .await
        .iter()
        .sum();

    let start = Instant::now() + Duration::from_millis(200);
    let batch = Duration::from_millis(a.batch_ms);
    let mut tasks = vec![];
    for (i, id) in ids.iter().enumerate() {
        let (js, bodies) = (js.clone(), bodies.clone());
        let subject = format!("flexid.samples.{id}");
        let offset = Duration::from_micros(a.batch_ms * 1000 * i as u64 / a.axes as u64);
        tasks.push(tokio::spawn(async move {
            let mut late = 0.0f64;
            for (k, body) in bodies.into_iter().enumerate() {
                let due = start + offset + batch * (k as u32 + 1);
                tokio::time::sleep_until(due.into()).await;
                js.publish(subject.clone(), body.into()).await?.await?;
                late = late.max(Instant::now().saturating_duration_since(due).as_secs_f64());
            }
            Ok::<(f64, Instant), async_nats::Error>((late, Instant::now()))
        }));
    }
    // While publishing: the workers' pending messages, four times a second.
    let mut most_pending = 0.0f64;
    let mut published_done = false;
    while !published_done {
        tokio::time::sleep(Duration::from_millis(250)).await;
        let pending: f64 = summed(&http, &a.workers, "flexid_cluster_consumer_pending")
            .await
            .iter()
            .sum();
        most_pending = most_pending.max(pending);
        published_done = tasks.iter().all(|t| t.is_finished());
    }
    let (mut worst_publish_lag, mut published_at) = (0.0f64, start);
    for t in tasks {
        let (late, done) = t.await?.map_err(|e| e.to_string())?;
        worst_publish_lag = worst_publish_lag.max(late);
        published_at = published_at.max(done);
    }
    let wall = (published_at - start).as_secs_f64();
    let applied_then: f64 = summed(&http, &a.workers, "flexid_cluster_messages_applied_total")
        .await
        .iter()
        .sum::<f64>()
        - applied0;
    let total_messages = (batches * a.axes) as f64;
    let drained = loop {
        let applied: f64 = summed(&http, &a.workers, "flexid_cluster_messages_applied_total")
            .await
            .iter()
            .sum::<f64>()
            - applied0;
        if applied >= total_messages {
            break Some(published_at.elapsed().as_secs_f64());
        }
        if published_at.elapsed() > Duration::from_secs(60) {
            break None;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    };
    println!(
        "workers {}, axes {} at 10 kHz, {} s, {} ms messages: {:.0} samples/s published, \
         {:.0} samples/s applied while publishing; most pending {most_pending:.0} messages; \
         the rest applied {} after the last publish; worst publish lag {:.0} ms; axes owned {owned:?}",
        a.workers.len(),
        a.axes,
        a.seconds,
        a.batch_ms,
        total_messages * per_batch as f64 / wall,
        applied_then * per_batch as f64 / wall,
        drained.map_or("NOT within 60 s".to_string(), |s| format!("{s:.2} s")),
        worst_publish_lag * 1e3,
    );
    for id in &ids {
        let _ = http
            .delete(format!("{}/v1/axes/{id}", a.workers[0]))
            .send()
            .await;
    }
    if drained.is_none() {
        std::process::exit(1);
    }
    Ok(())
}
