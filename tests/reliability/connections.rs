//! Issue 14, hostile and unlucky connections: a shutdown with half-open connections, idle
//! sockets past the descriptor limit beside a healthy client, half-sent heads, trickling
//! bodies. (Readers beside a huge ingest: `tests/stall.rs`.)

use crate::common;

use common::*;
use flexid::service::Limits;
use serde_json::json;
use std::time::{Duration, Instant};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;

async fn create(client: &reqwest::Client, base: &str, id: &str, token: Option<&str>) -> u16 {
    create_axis(
        client,
        base,
        &json!({"id": id, "sample_period_s": 1e-4}),
        token,
    )
    .await
}

/// How long until the server closes `socket` (reads to its end), at most `within`.
async fn closed_within(socket: &mut TcpStream, within: Duration) -> Option<Duration> {
    let start = Instant::now();
    let mut buf = [0u8; 4096];
    loop {
        match tokio::time::timeout_at((start + within).into(), socket.read(&mut buf)).await {
            Err(_) => return None,
            Ok(Ok(0)) | Ok(Err(_)) => return Some(start.elapsed()),
            Ok(Ok(_)) => continue,
        }
    }
}

/// The probe of issue 14: SIGTERM while a client had sent half a header hung the process
/// for 60 s and more, and the supervisor's SIGKILL then lost the samples not yet
/// snapshotted. Now the process exits within 5 s, with every axis snapshotted.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigterm_with_half_open_connections_exits_within_5_s_with_the_snapshot_taken() {
    let db = temp_db("half-open");
    let client = reqwest::Client::new();
    let mut server = spawn_served(serve_command(&db, &[]));
    assert_eq!(create(&client, &server.base, "h", None).await, 201);
    let samples = traverse(0.5);
    let (code, doc) = post(
        &client,
        &format!("{}/v1/axes/h/samples", server.base),
        "text/csv",
        csv(&samples[..5000]),
    )
    .await;
    // Acknowledged, below the snapshot cadence: only the shutdown snapshot keeps them.
    assert_eq!(
        (code, doc["snapshot_samples"].as_u64()),
        (200, Some(0)),
        "{doc}"
    );
    let mut half = TcpStream::connect(server.addr).await.unwrap();
    half.write_all(b"POST /v1/axes/h/samples HTTP/1.1\r\nHost: x\r\nContent-Ty")
        .await
        .unwrap();
    let mut idle = TcpStream::connect(server.addr).await.unwrap();
    let mut kept_alive = TcpStream::connect(server.addr).await.unwrap();
    kept_alive
        .write_all(b"GET /healthz HTTP/1.1\r\nHost: x\r\n\r\n")
        .await
        .unwrap();
    let mut buf = [0u8; 512];
    assert!(kept_alive.read(&mut buf).await.unwrap() > 0);
    tokio::time::sleep(Duration::from_millis(100)).await;
    let (code, took) = server.terminate(Duration::from_secs(5));
    assert_eq!(code, Some(0), "{}", server.log_text());
    println!(
        "SIGTERM with a half-sent head, an idle and a kept-alive connection: exited in {took:.2?}"
    );
    for s in [&mut half, &mut idle, &mut kept_alive] {
        assert!(closed_within(s, Duration::from_secs(1)).await.is_some());
    }
    let mut server = spawn_served(serve_command(&db, &[]));
    let doc = get_json(&client, format!("{}/v1/axes/h", server.base)).await;
    assert_eq!(
        doc["samples"], 5000,
        "the shutdown snapshot has them: {doc}"
    );
    assert_eq!(server.terminate(Duration::from_secs(5)).0, Some(0));
}

/// The probe of issue 14: 1100 idle sockets on a server at 1024 descriptors, token on:
/// `/healthz` and authorised requests timed out (`accept error: Too many open files`).
/// Now the connections are capped below the descriptor limit and, at the cap, the one idle
/// the longest is closed for the newcomer: the healthy client is served. (The child runs
/// at 256 descriptors, so that 1100 sockets are well past it.)
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn idle_sockets_past_the_descriptor_limit_leave_a_healthy_client_served() {
    let _ = rlimit::increase_nofile_limit(4096);
    let db = temp_db("idle-flood");
    let token = "t0ken";
    let mut limited = std::process::Command::new("prlimit");
    limited.arg("--nofile=256:256").arg("--");
    let serve = serve_command(&db, &["--token", token]);
    limited.arg(serve.get_program()).args(serve.get_args());
    let mut server = spawn_served(limited);
    let client = reqwest::Client::new();
    assert_eq!(create(&client, &server.base, "a", Some(token)).await, 201);
    let mut idle = Vec::new();
    for _ in 0..1100 {
        match tokio::time::timeout(Duration::from_secs(2), TcpStream::connect(server.addr)).await {
            Ok(Ok(s)) => idle.push(s),
            _ => break,
        }
    }
    let opened = idle.len();
    let mut worst = Duration::ZERO;
    for _ in 0..10 {
        let fresh = reqwest::Client::new(); // a new connection each time
        let start = Instant::now();
        let r = tokio::time::timeout(
            Duration::from_secs(5),
            fresh.get(format!("{}/healthz", server.base)).send(),
        )
        .await
        .expect("healthz timed out")
        .unwrap();
        assert_eq!(r.status().as_u16(), 200);
        let r = tokio::time::timeout(
            Duration::from_secs(5),
            fresh
                .get(format!("{}/v1/axes/a", server.base))
                .bearer_auth(token)
                .send(),
        )
        .await
        .expect("an authorised request timed out")
        .unwrap();
        assert_eq!(r.status().as_u16(), 200);
        worst = worst.max(start.elapsed());
    }
    println!(
        "{opened} idle sockets at 256 descriptors: 10 x (healthz + authorised GET) on fresh connections, slowest pair {worst:.1?}"
    );
    assert!(opened >= 1000, "only {opened} sockets opened");
    assert!(worst < Duration::from_secs(2), "slowest {worst:?}");
    assert!(
        !server.log_text().contains("Too many open files"),
        "{}",
        server.log_text()
    );
    drop(idle);
    assert_eq!(server.terminate(Duration::from_secs(5)).0, Some(0));
}

/// A half-sent head, and a kept-alive connection idle after its answer, are closed at the
/// header timeout.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_half_sent_head_and_an_idle_connection_are_closed_at_the_header_timeout() {
    let limits = Limits {
        header_timeout_s: 1.0,
        ..Default::default()
    };
    let server = Server::start(None, limits, None).await;
    let mut half = TcpStream::connect(server.addr).await.unwrap();
    half.write_all(b"GET /healthz HTTP/1.1\r\nHo")
        .await
        .unwrap();
    let mut kept = TcpStream::connect(server.addr).await.unwrap();
    kept.write_all(b"GET /healthz HTTP/1.1\r\nHost: x\r\n\r\n")
        .await
        .unwrap();
    let mut buf = [0u8; 512];
    assert!(kept.read(&mut buf).await.unwrap() > 0);
    let start = Instant::now();
    for (what, s) in [
        ("half-sent head", &mut half),
        ("idle keep-alive", &mut kept),
    ] {
        assert!(
            closed_within(s, Duration::from_secs(3)).await.is_some(),
            "{what}: still open after 3 s"
        );
        // Both waited for a head from (about) `start`: both closed about 1 s after it.
        let t = start.elapsed();
        assert!(
            t > Duration::from_millis(700) && t < Duration::from_millis(2000),
            "{what}: closed after {t:?}, the timeout is 1 s"
        );
    }
    server.stop().await;
}

/// The probe of issue 14: JSON and CSV bodies had no total time limit, and four clients
/// trickling one byte a second held an axis's queue while everyone else got 429. Now a
/// whole body must arrive within `--max-body-s` (408 `body_timeout`), and the queue is
/// free again after it.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn trickling_bodies_are_cut_at_the_body_time_limit_and_free_the_queue() {
    let limits = Limits {
        max_body_s: 1.0,
        queue_depth: 4,
        ..Default::default()
    };
    let server = Server::start(None, limits, None).await;
    let client = reqwest::Client::new();
    assert_eq!(create(&client, &server.base, "q", None).await, 201);
    let start = Instant::now();
    let mut tricklers = vec![];
    for ct in [
        "text/csv",
        "application/json",
        "text/csv",
        "application/json",
    ] {
        let addr = server.addr;
        tricklers.push(tokio::spawn(async move {
            let mut raw = RawStream::open(addr, "/v1/axes/q/samples", ct).await;
            let opening: &[u8] = if ct == "text/csv" {
                b"t,u,f,ddy\n"
            } else {
                b"["
            };
            raw.send(opening).await;
            for _ in 0..30 {
                if !raw.send(b" ").await {
                    break;
                }
                tokio::time::sleep(Duration::from_millis(100)).await;
            }
            raw.answer(false).await
        }));
    }
    tokio::time::sleep(Duration::from_millis(300)).await;
    let samples = traverse(0.05);
    let url = format!("{}/v1/axes/q/samples", server.base);
    let (code, _) = post(&client, &url, "text/csv", csv(&samples)).await;
    assert_eq!(code, 429, "the four tricklers hold the queue");
    for t in tricklers {
        let (code, doc) = t.await.unwrap();
        assert_eq!(
            (code, doc["error"].as_str()),
            (408, Some("body_timeout")),
            "{doc}"
        );
    }
    let cut = start.elapsed();
    assert!(cut < Duration::from_secs(3), "cut after {cut:?}");
    let (code, doc) = post(&client, &url, "text/csv", csv(&samples)).await;
    assert_eq!(code, 200, "{doc}");
    server.stop().await;
}
