//! The service over real HTTP on 127.0.0.1:0: axes, ingestion in every format, bad input,
//! persistence across restarts (clean, and after SIGKILL of the real binary).

use crate::common;

use common::openapi;
use common::*;
use serde_json::{Value, json};

async fn create(client: &reqwest::Client, base: &str, id: &str) {
    let body = json!({"id": id, "sample_period_s": 1e-4, "initial": {"fn_hz": 40.0, "xi": 0.06, "m1_kg": 40.0, "mu": 0.8}});
    assert_eq!(create_axis(client, base, &body, None).await, 201);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_format_streams_a_traverse_and_the_parameters_follow_it() {
    let db = temp_db("formats");
    let server = Server::open(&db).await;
    let client = reqwest::Client::new();
    let (samples, truth) = traverse_with_truth(6.0);
    let formats: Vec<(&str, &str, reqwest::Body)> = vec![
        (
            "json",
            "application/json",
            serde_json::to_string(
                &samples
                    .iter()
                    .map(|s| json!({"t": s.t, "u": s.u, "f": s.f, "ddy": s.ddy}))
                    .collect::<Vec<_>>(),
            )
            .unwrap()
            .into(),
        ),
        ("ndjson", "application/x-ndjson", ndjson(&samples).into()),
        ("csv", "text/csv", csv(&samples).into()),
        (
            "binary",
            "application/octet-stream",
            binary(&samples).into(),
        ),
    ];
    for (name, ct, body) in formats {
        create(&client, &server.base, name).await;
        let (status, doc) = post(
            &client,
            &format!("{}/v1/axes/{name}/samples", server.base),
            ct,
            body,
        )
        .await;
        assert_eq!(status, 200, "{name}: {doc}");
        assert_eq!(doc["accepted"], samples.len(), "{name}");
        let p: Value = get_json(
            &client,
            format!("{}/v1/axes/{name}/parameters", server.base),
        )
        .await;
        assert_eq!(p["samples"], samples.len(), "{name}");
        let wn = p["ekf"]["wn_rad_s"].as_f64().unwrap();
        let wn_rls = p["rls"]["wn_rad_s"].as_f64().unwrap();
        println!(
            "{name}: EKF wn {:+.2} %, RLS wn {:+.2} % of the truth; observer version {}",
            100.0 * (wn / truth.wn_rad_s - 1.0),
            100.0 * (wn_rls / truth.wn_rad_s - 1.0),
            p["observer"]["version"]
        );
        assert!(
            (wn / truth.wn_rad_s - 1.0).abs() < 0.02,
            "{name}: EKF wn {wn} vs {}",
            truth.wn_rad_s
        );
        assert!(
            (wn_rls / truth.wn_rad_s - 1.0).abs() < 0.03,
            "{name}: RLS wn {wn_rls}"
        );
        assert!(p["observer"]["version"].as_u64().unwrap() > 1);
    }
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_input_is_a_4xx_json_error_and_changes_nothing() {
    let db = temp_db("bad");
    let server = Server::open(&db).await;
    let client = reqwest::Client::new();
    let base = &server.base;
    create(&client, base, "a").await;
    let samples = traverse(0.2);
    let url = format!("{base}/v1/axes/a/samples");
    let (status, _) = post(&client, &url, "text/csv", csv(&samples[..1000])).await;
    assert_eq!(status, 200);
    let before: Value = get_json(&client, format!("{base}/v1/axes/a/parameters")).await;
    let mut nan = samples[1000..1100].to_vec();
    nan[17].u = f64::NAN;
    let mut backwards = samples[1000..1100].to_vec();
    backwards[5].t = backwards[4].t;
    let mut off_period = samples[1000..1100].to_vec();
    off_period[9].t += 3e-5;
    // A 1 kHz recording posted to the 10 kHz axis (issue 15: it was accepted with 9999
    // gaps bridged).
    let slow: Vec<_> = samples[1000..].iter().step_by(10).copied().collect();
    // (case, body, content type, status, error code, offending record)
    type Case<'a> = (&'a str, String, &'a str, u16, &'a str, Option<usize>);
    let cases: Vec<Case> = vec![
        (
            "NaN",
            csv(&nan).replace("NaN", "nan"),
            "text/csv",
            422,
            "non_finite",
            Some(17),
        ),
        (
            "time",
            csv(&backwards),
            "text/csv",
            422,
            "time_not_increasing",
            Some(5),
        ),
        (
            "period",
            csv(&off_period),
            "text/csv",
            422,
            "period_mismatch",
            Some(9),
        ),
        (
            "recording period",
            csv(&slow),
            "text/csv",
            422,
            "period_mismatch",
            Some(0),
        ),
        (
            "old data",
            csv(&samples[..10]),
            "text/csv",
            422,
            "time_not_increasing",
            Some(0),
        ),
        (
            "column twice",
            "t,u,f,T\n1,2,3,4\n".into(),
            "text/csv",
            400,
            "bad_request",
            None,
        ),
        (
            "missing column",
            "t,u\n1,2\n".into(),
            "text/csv",
            400,
            "bad_request",
            None,
        ),
        (
            "not a number",
            "t,u,f\n1,x,3\n".into(),
            "text/csv",
            400,
            "malformed_record",
            Some(0),
        ),
        (
            "malformed JSON",
            "[{\"t\": 1,".into(),
            "application/json",
            400,
            "malformed_body",
            None,
        ),
        (
            "JSON unknown field",
            "[{\"t\":1,\"u\":2,\"f\":3,\"q\":4}]".into(),
            "application/json",
            400,
            "malformed_record",
            Some(0),
        ),
        (
            "JSON not an array",
            "{\"t\":1}".into(),
            "application/json",
            400,
            "malformed_body",
            None,
        ),
        (
            "JSON text after the array",
            "[] x".into(),
            "application/json",
            400,
            "malformed_body",
            None,
        ),
        (
            "media type",
            "hello".into(),
            "text/plain",
            415,
            "unsupported_media_type",
            None,
        ),
    ];
    for (name, body, ct, code, error, index) in cases {
        let (status, doc) = post(&client, &url, ct, body).await;
        assert_eq!(status, code, "{name}: {doc}");
        assert_eq!(doc["error"], error, "{name}: {doc}");
        assert!(
            doc["detail"].as_str().is_some_and(|d| !d.is_empty()),
            "{name}"
        );
        if let Some(i) = index {
            assert_eq!(doc["index"], i, "{name}: {doc}");
        }
    }
    let after: Value = get_json(&client, format!("{base}/v1/axes/a/parameters")).await;
    assert_eq!(before, after, "rejected batches changed the axis");
    // A stream applies up to the bad record and says how many.
    let mut lines: Vec<String> = ndjson(&samples[1000..1100])
        .lines()
        .map(String::from)
        .collect();
    lines[30] = r#"{"t": 1.0, "u": "not a number", "f": 0.0}"#.into();
    let body = lines.join("\n") + "\n";
    let (status, doc) = post(&client, &url, "application/x-ndjson", body).await;
    assert_eq!(status, 400, "{doc}");
    assert_eq!(doc["accepted"], 30, "{doc}");
    // Unknown axis, bad axis definitions.
    let (status, doc) = post(
        &client,
        &format!("{base}/v1/axes/nope/samples"),
        "text/csv",
        "t,u,f\n",
    )
    .await;
    assert_eq!((status, doc["error"].as_str()), (404, Some("not_found")));
    for bad in [
        json!({"id": "b", "sample_period_s": 0}),
        json!({"id": "b c", "sample_period_s": 1e-4}),
        json!({"id": "b", "sample_period_s": 1e-4, "initial": {"fn_hz": 40, "xi": 1.5, "m1_kg": 1, "mu": 1}}),
        json!({"id": "a", "sample_period_s": 1e-4}),
        json!({"id": "b", "sample_period_s": 1e-4, "sensors": {"acc_bandwidth_hz": -300}}),
        json!({"id": "b", "sample_period_s": 1e-4, "sensors": {"bandwidth": 300}}),
        json!({"id": "b", "sample_period_s": 1e-4, "drive": {"current_loop_time_constant_s": 0}}),
        json!({"id": "b", "sample_period_s": 1e-4, "drive": {"current_loop_ms": 0.2}}),
        json!({"id": "b", "sample_period_s": 1e-4, "sensors": {"acc_noise_m_s2": 0}}),
        json!({"id": "b", "sample_period_s": 1e-4, "sensors": {"scale_resolution_m": -5e-9}}),
        json!({"id": "b", "sample_period_s": 1e-4, "sensors": {"force_noise_n": -1}}),
    ] {
        let r = client
            .post(format!("{base}/v1/axes"))
            .json(&bad)
            .send()
            .await
            .unwrap();
        let code = r.status().as_u16();
        let doc: Value = r.json().await.unwrap();
        assert!(
            (400..500).contains(&code) && doc["error"].is_string(),
            "{bad}: {code} {doc}"
        );
    }
    // Issue 13's contract: the accelerometer's bandwidth on creation.
    let r = client
        .post(format!("{base}/v1/axes"))
        .json(
            &json!({"id": "lagged", "sample_period_s": 1e-3, "sensors": {"acc_bandwidth_hz": 300}, "drive": {"current_loop_time_constant_s": 2e-4}}),
        )
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 201, "{:?}", r.text().await);
    // The sensor figures: stated ones taken and said so, the others the default until read.
    let r = client
        .post(format!("{base}/v1/axes"))
        .json(&json!({"id": "stated", "sample_period_s": 1e-4, "sensors": {"acc_noise_m_s2": 0.3, "force_noise_n": 5}}))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 201, "{:?}", r.text().await);
    let doc = get_json(&client, format!("{base}/v1/axes/stated")).await;
    let s = &doc["sensors"];
    assert_eq!(
        (&s["acc_noise_m_s2"], &s["acc_noise_source"]),
        (&json!(0.3), &json!("stated"))
    );
    assert_eq!(
        (&s["force_noise_n"], &s["force_noise_source"]),
        (&json!(5.0), &json!("stated"))
    );
    assert_eq!(s["scale_resolution_source"], "default", "{doc}");
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn axes_survive_a_clean_restart() {
    let db = temp_db("restart");
    let client = reqwest::Client::new();
    let samples = traverse(3.0);
    let first = Server::open(&db).await;
    create(&client, &first.base, "keep").await;
    let (status, _) = post(
        &client,
        &format!("{}/v1/axes/keep/samples", first.base),
        "text/csv",
        csv(&samples[..20_000]),
    )
    .await;
    assert_eq!(status, 200);
    let before: Value = get_json(&client, format!("{}/v1/axes/keep/parameters", first.base)).await;
    first.stop().await;
    let second = Server::open(&db).await;
    let after: Value = get_json(&client, format!("{}/v1/axes/keep/parameters", second.base)).await;
    assert_eq!(after["samples"], 20_000);
    let (wb, wa) = (
        before["observer"]["wn_rad_s"].as_f64().unwrap(),
        after["observer"]["wn_rad_s"].as_f64().unwrap(),
    );
    assert!(
        (wa / wb - 1.0).abs() < 1e-9,
        "observer resumes from the snapshot: {wb} -> {wa}"
    );
    // The stream goes on where it stopped.
    let (status, doc) = post(
        &client,
        &format!("{}/v1/axes/keep/samples", second.base),
        "text/csv",
        csv(&samples[20_000..]),
    )
    .await;
    assert_eq!(status, 200, "{doc}");
    assert_eq!(doc["samples"], samples.len());
    second.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn axes_survive_sigkill() {
    let db = temp_db("sigkill");
    let client = reqwest::Client::new();
    let samples = traverse(3.0);
    let (mut child, base) = spawn_binary(&db, &[]);
    create(&client, &base, "k").await;
    for chunk in samples[..25_000].chunks(12_500) {
        let (status, doc) = post(
            &client,
            &format!("{base}/v1/axes/k/samples"),
            "text/csv",
            csv(chunk),
        )
        .await;
        assert_eq!(status, 200, "{doc}");
    }
    let acked: Value = get_json(&client, format!("{base}/v1/axes/k/parameters")).await;
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    let (mut child, base) = spawn_binary(&db, &[]);
    let after: Value = get_json(&client, format!("{base}/v1/axes/k/parameters")).await;
    assert_eq!(
        after["samples"], acked["samples"],
        "the last acknowledged snapshot is there: {after}"
    );
    let (status, doc) = post(
        &client,
        &format!("{base}/v1/axes/k/samples"),
        "text/csv",
        csv(&samples[25_000..]),
    )
    .await;
    assert_eq!(status, 200, "{doc}");
    child.kill().unwrap();
    child.wait().unwrap();
}

/// `(method, path)` pairs of `api/openapi.yaml`.
fn documented_routes() -> Vec<(String, String)> {
    let doc = openapi::document();
    let mut routes = vec![];
    for (path, item) in doc["paths"].as_object().expect("paths") {
        for method in item.as_object().unwrap().keys() {
            if ["get", "post", "put", "delete", "patch"].contains(&method.as_str()) {
                routes.push((method.clone(), path.clone()));
            }
        }
    }
    routes.sort();
    routes
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_route_is_documented_and_every_documented_route_answers() {
    let mut ours: Vec<(String, String)> = flexid::service::api::ROUTES
        .iter()
        .map(|(m, p)| (m.to_string(), p.to_string()))
        .collect();
    ours.sort();
    assert_eq!(
        ours,
        documented_routes(),
        "router and api/openapi.yaml differ"
    );
    let db = temp_db("openapi");
    let server = Server::open(&db).await;
    let client = reqwest::Client::new();
    create(&client, &server.base, "doc").await;
    for (method, path) in documented_routes() {
        if method == "delete" {
            continue; // answered last, below
        }
        let url = format!("{}{}", server.base, path.replace("{id}", "doc"));
        if path.ends_with("/events") {
            // An endless stream: its own connection, headers only.
            let fresh = reqwest::Client::new();
            let r =
                tokio::time::timeout(std::time::Duration::from_secs(10), fresh.get(&url).send())
                    .await
                    .expect("events answer")
                    .unwrap();
            assert_eq!(r.status().as_u16(), 200);
            let ct = r.headers()["content-type"].to_str().unwrap().to_string();
            assert!(ct.starts_with("text/event-stream"), "{ct}");
            continue;
        }
        let r = match method.as_str() {
            "get" => client.get(&url).send().await.unwrap(),
            _ => client
                .post(&url)
                .header("content-type", "application/json")
                .body("{}")
                .send()
                .await
                .unwrap(),
        };
        let code = r.status().as_u16();
        assert!(code != 404 && code != 405, "{method} {path}: {code}");
        if path == "/metrics" {
            let text = r.text().await.unwrap();
            assert!(
                text.contains("# TYPE flexid_step_seconds histogram"),
                "{text}"
            );
            continue;
        }
        assert!(
            r.json::<Value>().await.is_ok(),
            "{method} {path}: the answer is JSON"
        );
    }
    let r = client
        .delete(format!("{}/v1/axes/doc", server.base))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 204);
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sensitivity_and_events_follow_a_simulated_axis() {
    let db = temp_db("sse");
    let server = Server::open(&db).await;
    let client = reqwest::Client::new();
    create(&client, &server.base, "sim").await;
    let mut events = client
        .get(format!("{}/v1/axes/sim/events", server.base))
        .send()
        .await
        .unwrap();
    let r = client
        .post(format!("{}/v1/axes/sim/simulate", server.base))
        .json(&json!({"scenario": "parked_prbs", "speed": 30.0, "duration_s": 3.0}))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 202);
    // Swaps arrive as events while the simulation streams in.
    let mut text = String::new();
    let deadline = tokio::time::Instant::now() + std::time::Duration::from_secs(10);
    while !(text.contains("event: swap") && text.contains("event: parameters")) {
        let chunk = tokio::time::timeout_at(deadline, events.chunk())
            .await
            .unwrap_or_else(|_| {
                panic!(
                    "events in time; got {} swaps, gap {}, parameters {}",
                    text.matches("event: swap").count(),
                    text.contains("event: gap"),
                    text.contains("event: parameters")
                )
            })
            .unwrap()
            .unwrap();
        text += &String::from_utf8_lossy(&chunk);
    }
    drop(events);
    // Wait for the 3 s of simulation (0.1 s at 30x) to finish, then read the table.
    let mut p = Value::Null;
    for _ in 0..100 {
        p = get_json(&client, format!("{}/v1/axes/sim/parameters", server.base)).await;
        if p["samples"] == 30_000 {
            break;
        }
        tokio::time::sleep(std::time::Duration::from_millis(100)).await;
    }
    assert_eq!(p["samples"], 30_000, "{p}");
    assert!(p["truth"]["fn_hz"].as_f64().is_some());
    let s: Value = get_json(&client, format!("{}/v1/axes/sim/sensitivity", server.base)).await;
    assert_eq!(s["kind"], "ratio", "{s}");
    let rows = s["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 4);
    let at = |name: &str, i: usize| {
        rows.iter().find(|r| r["parameter"] == name).unwrap()["values"][i]
            .as_f64()
            .unwrap()
    };
    // -20 %: the estimate suffers more from a wn error than from an M2 error.
    assert!(at("wn", 2) < at("m2", 2), "{s}");
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn websocket_frames_are_ingested_and_answered_with_estimates() {
    use futures_util::{SinkExt, StreamExt};
    use tokio_tungstenite::tungstenite::Message;
    let db = temp_db("ws");
    let server = Server::open(&db).await;
    let client = reqwest::Client::new();
    create(&client, &server.base, "w").await;
    let url = format!(
        "{}/v1/axes/w/ws?fields=t,u,f,ddy",
        server.base.replace("http://", "ws://")
    );
    let (mut socket, _) = tokio_tungstenite::connect_async(&url).await.unwrap();
    let samples = traverse(1.0);
    for chunk in samples.chunks(2000) {
        socket
            .send(Message::Binary(binary(chunk).into()))
            .await
            .unwrap();
        let reply = socket.next().await.unwrap().unwrap();
        let doc: Value = serde_json::from_str(reply.to_text().unwrap()).unwrap();
        assert_eq!(doc["accepted"], chunk.len(), "{doc}");
        assert!(doc["latest"]["y_m"].as_f64().is_some());
    }
    // A frame that ends inside a record: an error, the socket closes.
    socket
        .send(Message::Binary(vec![0u8; 12].into()))
        .await
        .unwrap();
    let reply = socket.next().await.unwrap().unwrap();
    let doc: Value = serde_json::from_str(reply.to_text().unwrap()).unwrap();
    assert_eq!(doc["error"], "malformed_record", "{doc}");
    assert_eq!(doc["accepted"], samples.len());
    let p: Value = get_json(&client, format!("{}/v1/axes/w/parameters", server.base)).await;
    assert_eq!(p["samples"], samples.len());
    // Without an upgrade: a JSON error.
    let r = client
        .get(format!("{}/v1/axes/w/ws", server.base))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 426);
    drop(socket);
    server.stop().await;
}

/// The SSE blocks of `text` as `(event, data)`.
fn sse_events(text: &str) -> Vec<(String, String)> {
    text.split("\n\n")
        .filter_map(|block| {
            let mut event = None;
            let mut data = None;
            for line in block.lines() {
                if let Some(e) = line.strip_prefix("event: ") {
                    event = Some(e.to_string());
                } else if let Some(d) = line.strip_prefix("data: ") {
                    data = Some(d.to_string());
                }
            }
            Some((event?, data?))
        })
        .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_answer_has_the_shape_api_openapi_yaml_writes_out() {
    let doc = openapi::document(); // its own shape: tests/service/openapi.rs
    let ok = |method: &str, path: &str, status: &str, v: &Value| {
        let schema = openapi::response(&doc, method, path, status);
        if let Err(e) = openapi::check(&doc, schema, v, "$") {
            panic!("{method} {path} {status}: {e}");
        }
    };
    let db = temp_db("shapes");
    let server = Server::open(&db).await;
    let client = reqwest::Client::new();
    let base = &server.base;
    // A simulated axis (truth, the TCP reference), one posted to (a stuck accelerometer, a
    // gap), one fed over the WebSocket.
    for id in ["sim", "posted", "ws"] {
        let r = client
            .post(format!("{base}/v1/axes"))
            .json(&json!({"id": id, "sample_period_s": 1e-4, "initial": {"fn_hz": 40.0, "xi": 0.06, "m1_kg": 40.0, "mu": 0.8}}))
            .send()
            .await
            .unwrap();
        assert_eq!(r.status().as_u16(), 201);
        ok("post", "/v1/axes", "201", &r.json().await.unwrap());
    }
    let r = client
        .post(format!("{base}/v1/axes/sim/simulate"))
        .json(&json!({"scenario": "parked_prbs", "speed": 30.0, "duration_s": 3.0}))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 202);
    ok(
        "post",
        "/v1/axes/{id}/simulate",
        "202",
        &r.json().await.unwrap(),
    );
    let mut samples = traverse(3.0);
    samples.drain(10_000..10_003); // a short gap, bridged
    let n = samples.len();
    for s in &mut samples[n - 3000..] {
        s.ddy = Some(0.25); // stuck
    }
    let (status, answer) = post(
        &client,
        &format!("{base}/v1/axes/posted/samples"),
        "text/csv",
        csv(&samples),
    )
    .await;
    assert_eq!(status, 200, "{answer}");
    assert_eq!(answer["gaps_bridged"], 1, "{answer}");
    ok("post", "/v1/axes/{id}/samples", "200", &answer);
    // The WebSocket's answer.
    {
        use futures_util::{SinkExt, StreamExt};
        use tokio_tungstenite::tungstenite::Message;
        let url = format!("{}/v1/axes/ws/ws", base.replace("http://", "ws://"));
        let (mut socket, _) = tokio_tungstenite::connect_async(&url).await.unwrap();
        let frame = traverse(0.3);
        socket
            .send(Message::Binary(binary(&frame).into()))
            .await
            .unwrap();
        let reply = socket.next().await.unwrap().unwrap();
        let answer: Value = serde_json::from_str(reply.to_text().unwrap()).unwrap();
        let schema = openapi::schema(&doc, "FrameAnswer");
        assert_eq!(openapi::check(&doc, schema, &answer, "$"), Ok(()));
        assert!(answer["latest"]["du_m_s"].is_number(), "{answer}");
        assert_eq!(answer["samples"], frame.len());
    }
    for _ in 0..100 {
        let p = get_json(&client, format!("{base}/v1/axes/sim/parameters")).await;
        if p["samples"] == 30_000 {
            break;
        }
        tokio::time::sleep(std::time::Duration::from_millis(100)).await;
    }
    // Every GET route that answers JSON, on every axis.
    let mut answers = std::collections::BTreeMap::new();
    for (method, path) in flexid::service::api::ROUTES {
        if *method != "get"
            || ["/metrics", "/v1/axes/{id}/events", "/v1/axes/{id}/ws"].contains(path)
        {
            continue;
        }
        for id in ["sim", "posted", "ws"] {
            let r = client
                .get(format!("{base}{}", path.replace("{id}", id)))
                .send()
                .await
                .unwrap();
            let status = r.status().as_u16();
            let v: Value = r.json().await.unwrap();
            if path.ends_with("/sensitivity") && id == "ws" {
                // 3000 samples over the WebSocket: enough; all answers are checked.
                assert!(status == 200 || status == 409, "{v}");
            } else {
                assert_eq!(status, 200, "{path} {id}: {v}");
            }
            ok("get", path, &status.to_string(), &v);
            answers.insert((path.to_string(), id), v);
            if !path.contains("{id}") {
                break;
            }
        }
    }
    let get = |path: &str, id| &answers[&(path.to_string(), id)];
    // The checks above saw real entries, not only empty lists and nulls.
    let posted = get("/v1/axes/{id}/parameters", "posted");
    assert!(
        posted["health"]
            .as_array()
            .unwrap()
            .iter()
            .any(|h| h["issue"] == "stuck"),
        "{posted}"
    );
    assert!(get("/v1/axes/{id}/parameters", "sim")["truth"].is_object());
    assert!(
        !get("/v1/axes/{id}/observer", "sim")["swap_log"]
            .as_array()
            .unwrap()
            .is_empty()
    );
    assert!(
        !get("/v1/axes/{id}/estimates", "posted")["history"]
            .as_array()
            .unwrap()
            .is_empty()
    );
    let drift = get("/v1/axes/{id}/drift", "posted");
    for list in ["history", "map", "events"] {
        assert!(
            !drift[list].as_array().unwrap().is_empty(),
            "drift {list}: {drift}"
        );
    }
    assert!(
        drift["events"]
            .as_array()
            .unwrap()
            .iter()
            .any(|e| e["kind"] == "gap")
    );
    assert_eq!(get("/v1/axes/{id}/sensitivity", "sim")["kind"], "ratio");
    assert_eq!(
        get("/v1/axes/{id}/sensitivity", "posted")["kind"],
        "shift_m"
    );
    // An error body.
    let r = client
        .get(format!("{base}/v1/axes/nope"))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 404);
    ok("get", "/v1/axes/{id}", "404", &r.json().await.unwrap());
    // The events: everything the axis keeps (Last-Event-ID 0), then the parameters.
    let mut events = client
        .get(format!("{base}/v1/axes/posted/events"))
        .header("last-event-id", "0")
        .send()
        .await
        .unwrap();
    let mut text = String::new();
    let deadline = tokio::time::Instant::now() + std::time::Duration::from_secs(10);
    while !text.contains("event: parameters") || !text.contains("event: gap") {
        let chunk = tokio::time::timeout_at(deadline, events.chunk())
            .await
            .unwrap_or_else(|_| {
                panic!(
                    "events in time; got {} swaps, gap {}, parameters {}",
                    text.matches("event: swap").count(),
                    text.contains("event: gap"),
                    text.contains("event: parameters")
                )
            })
            .unwrap()
            .unwrap();
        text += &String::from_utf8_lossy(&chunk);
    }
    drop(events);
    let mut seen = 0;
    for (event, data) in sse_events(&text) {
        let v: Value = serde_json::from_str(&data).unwrap();
        let schema = if event == "parameters" {
            "Parameters"
        } else {
            "Event"
        };
        assert_eq!(
            openapi::check(&doc, openapi::schema(&doc, schema), &v, &event),
            Ok(())
        );
        if event != "parameters" {
            assert_eq!(v["kind"], event.as_str());
        }
        seen += 1;
    }
    assert!(seen >= 2, "{text}");
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_snapshot_row_of_the_parameters_body_is_migrated_when_read() {
    let db = temp_db("migrate");
    let client = reqwest::Client::new();
    let samples = traverse(3.0);
    let first = Server::open(&db).await;
    create(&client, &first.base, "old").await;
    let (status, doc) = post(
        &client,
        &format!("{}/v1/axes/old/samples", first.base),
        "text/csv",
        csv(&samples[..20_000]),
    )
    .await;
    assert_eq!(
        (status, &doc["snapshot_samples"]),
        (200, &json!(20_000)),
        "{doc}"
    );
    first.stop().await;
    // Today's rows hold a versioned record; turn the last one into what the service wrote
    // before records: the `/parameters` body, the observer at other (physical) values.
    let conn = rusqlite::Connection::open(&db).unwrap();
    let row: String = conn
        .query_row(
            "SELECT params FROM snapshots WHERE axis = 'old' ORDER BY samples DESC LIMIT 1",
            [],
            |r| r.get(0),
        )
        .unwrap();
    let record: Value = serde_json::from_str(&row).unwrap();
    assert_eq!(record["version"], 1, "{record}");
    assert!(record["observer"]["wn_rad_s"].is_number(), "{record}");
    let old = json!({
        "axis": "old", "samples": 20_000, "t": 1.9999, "active": "ekf",
        "ekf": {"status": "converged", "wn_rad_s": 240.0, "fn_hz": 38.2, "xi": 0.06, "m1_kg": 40.0,
                "mu": 0.8, "m2_kg": 32.0, "std": {"wn_rad_s": 0.1, "xi": 0.001, "m1_kg": 0.1, "mu": 0.01},
                "figures": {"nis": 1.0, "excitation": 1.0, "excitation_threshold": 0.1, "resets": 0}},
        "rls": null,
        "observer": {"wn_rad_s": 230.0, "fn_hz": 36.6, "xi": 0.055, "m1_kg": 42.0, "mu": 0.75, "version": 9, "swaps": 8},
        "truth": null, "u_m": 0.1, "health": []
    });
    let changed = conn
        .execute(
            "UPDATE snapshots SET params = ?1 WHERE axis = 'old' AND samples = 20000",
            [old.to_string()],
        )
        .unwrap();
    assert_eq!(changed, 1);
    drop(conn);
    let second = Server::open(&db).await;
    let p: Value = get_json(&client, format!("{}/v1/axes/old/parameters", second.base)).await;
    assert_eq!(p["samples"], 20_000, "{p}");
    let o = &p["observer"];
    for (k, want) in [
        ("wn_rad_s", 230.0),
        ("xi", 0.055),
        ("m1_kg", 42.0),
        ("mu", 0.75),
    ] {
        let got = o[k].as_f64().unwrap();
        assert!(
            (got / want - 1.0).abs() < 1e-12,
            "observer {k}: {got} (want {want})"
        );
    }
    // The stream goes on, and the next snapshot is a record again.
    let (status, doc) = post(
        &client,
        &format!("{}/v1/axes/old/samples", second.base),
        "text/csv",
        csv(&samples[20_000..]),
    )
    .await;
    assert_eq!(status, 200, "{doc}");
    second.stop().await;
    let conn = rusqlite::Connection::open(&db).unwrap();
    let row: String = conn
        .query_row(
            "SELECT params FROM snapshots WHERE axis = 'old' ORDER BY samples DESC LIMIT 1",
            [],
            |r| r.get(0),
        )
        .unwrap();
    assert_eq!(serde_json::from_str::<Value>(&row).unwrap()["version"], 1);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_csv_body_s_columns_are_mapped_by_the_x_flexid_columns_header() {
    let server = Server::start(None, Default::default(), None).await;
    let client = reqwest::Client::new();
    let base = &server.base;
    let samples = traverse(0.3);
    // The same samples under the machine's own names, positions in mm, force in volts.
    let mut own = String::from("time_s;pos [mm];drive_V;acc\n");
    for s in &samples {
        own += &format!("{};{};{};{}\n", s.t, s.u * 1e3, s.f / 35.15, s.ddy.unwrap());
    }
    let send = |id: &str, ct: &str, columns: Option<&str>, body: String| {
        let mut r = client
            .post(format!("{base}/v1/axes/{id}/samples"))
            .header("content-type", ct.to_string());
        if let Some(c) = columns {
            r = r.header("x-flexid-columns", c.to_string());
        }
        async move {
            let r = r.body(body).send().await.unwrap();
            (r.status().as_u16(), r.json::<Value>().await.unwrap())
        }
    };
    create(&client, base, "si").await;
    create(&client, base, "own").await;
    let (status, doc) = send("si", "text/csv", None, csv(&samples)).await;
    assert_eq!(status, 200, "{doc}");
    let mapping = "t=time_s,u=pos[mm],f=drive_V*35.15,ddy=acc";
    let (status, doc) = send("own", "text/csv", Some(mapping), own.clone()).await;
    assert_eq!(status, 200, "{doc}");
    assert_eq!(doc["accepted"], samples.len());
    let read = |id: &str| get_json(&client, format!("{base}/v1/axes/{id}/parameters"));
    let (si, mapped) = (read("si").await, read("own").await);
    for k in ["wn_rad_s", "xi", "m1_kg", "mu"] {
        let (a, b) = (
            si["ekf"][k].as_f64().unwrap(),
            mapped["ekf"][k].as_f64().unwrap(),
        );
        assert!((a / b - 1.0).abs() < 1e-6, "{k}: {a} vs {b}");
    }
    // Bad mappings are 400 bad_request, and change nothing.
    create(&client, base, "bad").await;
    for (columns, ct, body) in [
        ("t=time_s,u", "text/csv", own.clone()),
        ("q=time_s", "text/csv", own.clone()),
        ("t=nope", "text/csv", own.clone()),
        ("t=t", "application/x-ndjson", ndjson(&samples[..10])),
        // Refused on its head while the client still sends megabytes: answered all the same.
        ("q=time_s", "text/csv", own.repeat(40)),
    ] {
        let (status, doc) = send("bad", ct, Some(columns), body).await;
        assert_eq!(
            (status, doc["error"].as_str()),
            (400, Some("bad_request")),
            "{columns}: {doc}"
        );
    }
    assert_eq!(read("bad").await["samples"], 0);
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn estimates_and_drift_page_their_history_by_since_and_limit() {
    let server = Server::start(None, Default::default(), None).await;
    let client = reqwest::Client::new();
    let base = &server.base;
    create(&client, base, "p").await;
    let samples = traverse(6.0);
    let url = format!("{base}/v1/axes/p/samples");
    assert_eq!(post(&client, &url, "text/csv", csv(&samples)).await.0, 200);
    let get = |read: &str, query: &str| {
        let url = format!("{base}/v1/axes/p/{read}{query}");
        let client = client.clone();
        async move {
            let r = client.get(url).send().await.unwrap();
            (r.status().as_u16(), r.json::<Value>().await.unwrap())
        }
    };
    for read in ["estimates", "drift"] {
        let (status, all) = get(read, "?limit=10000").await;
        assert_eq!(status, 200, "{read}: {all}");
        let all = all["history"].as_array().unwrap().clone();
        let t: Vec<f64> = all.iter().map(|h| h["t"].as_f64().unwrap()).collect();
        assert!(t.len() >= 20, "{read}: {} entries", t.len());
        assert!(t.windows(2).all(|w| w[0] < w[1]), "{read}: newest last");
        // The default (1000) holds all of them here.
        assert_eq!(get(read, "").await.1["history"].as_array().unwrap(), &all);
        let (_, newest) = get(read, "?limit=7").await;
        assert_eq!(newest["history"].as_array().unwrap(), &all[all.len() - 7..]);
        let k = t.len() / 2;
        let (_, after) = get(read, &format!("?since={}", t[k])).await;
        assert_eq!(
            after["history"].as_array().unwrap(),
            &all[k + 1..],
            "{read}"
        );
        let (_, both) = get(read, &format!("?since={}&limit=3", t[k])).await;
        assert_eq!(both["history"].as_array().unwrap(), &all[all.len() - 3..]);
        let (_, none) = get(read, &format!("?since={}", t[t.len() - 1])).await;
        assert_eq!(none["history"], json!([]));
        for bad in [
            "since=abc",
            "since=NaN",
            "limit=0",
            "limit=10001",
            "limit=-1",
            "limit=x",
        ] {
            let (status, doc) = get(read, &format!("?{bad}")).await;
            assert_eq!(
                (status, doc["error"].as_str()),
                (400, Some("bad_request")),
                "{read}?{bad}"
            );
            assert!(
                doc["detail"]
                    .as_str()
                    .unwrap()
                    .contains(bad.split('=').next().unwrap())
            );
        }
    }
    server.stop().await;
}
