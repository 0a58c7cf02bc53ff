//! One test per defect fixed from issue 15 (what a control engineer meets first), each
//! named after the defect, over real HTTP where the defect was seen there.

use crate::common;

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

/// Issue 15, item 2, in every ingestion format and both ways: a 1 kHz recording posted to
/// a 10 kHz axis (steps of 10 periods) and a 10 kHz one posted to a 1 kHz axis (steps of a
/// tenth of a period) are both 422 `period_mismatch` naming the two periods; nothing is
/// applied; the axis then takes a batch at its own period.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_recording_at_another_period_is_refused_in_every_format_both_ways() {
    let server = Server::start(None, Default::default(), None).await;
    let client = reqwest::Client::new();
    let fast = traverse(0.05); // 10 kHz
    let slow: Vec<_> = traverse(0.5).into_iter().step_by(10).collect(); // 1 kHz
    let json = |s: &[flexid::Sample]| {
        serde_json::to_string(
            &s.iter()
                .map(|s| json!({"t": s.t, "u": s.u, "f": s.f, "ddy": s.ddy}))
                .collect::<Vec<_>>(),
        )
        .unwrap()
        .into_bytes()
    };
    // (axis period, its own samples, the foreign recording, the two periods as written)
    let cases = [
        (1e-4, &fast, &slow, ("1e-3 s", "1e-4 s")),
        (1e-3, &slow, &fast, ("1e-4 s", "1e-3 s")),
    ];
    for (k, (period, own, foreign, (step, axis_period))) in cases.into_iter().enumerate() {
        for (format, ct) in [
            ("csv", "text/csv"),
            ("ndjson", "application/x-ndjson"),
            ("json", "application/json"),
            ("binary", "application/octet-stream"),
        ] {
            let body = |s: &[flexid::Sample]| match format {
                "csv" => csv(s).into_bytes(),
                "ndjson" => ndjson(s).into_bytes(),
                "json" => json(s),
                _ => binary(s),
            };
            let id = format!("p{k}{format}");
            let create = json!({"id": id, "sample_period_s": period});
            assert_eq!(create_axis(&client, &server.base, &create, None).await, 201);
            let url = format!("{}/v1/axes/{id}/samples", server.base);
            let (status, doc) = post(&client, &url, ct, body(foreign)).await;
            assert_eq!(
                (status, doc["error"].as_str()),
                (422, Some("period_mismatch")),
                "{format} at {period} s: {doc}"
            );
            let detail = doc["detail"].as_str().unwrap();
            assert!(
                detail.contains(&format!("time steps of {step}"))
                    && detail.contains(&format!("not the axis's {axis_period}")),
                "{format}: {detail}"
            );
            let parameters = format!("{}/v1/axes/{id}/parameters", server.base);
            assert_eq!(
                get_json(&client, &parameters).await["samples"],
                0,
                "{format}"
            );
            let (status, doc) = post(&client, &url, ct, body(own)).await;
            assert_eq!(
                (status, doc["accepted"].as_u64()),
                (200, Some(own.len() as u64))
            );
            assert_eq!(doc["gaps_bridged"], 0, "{format}: {doc}");
        }
    }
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

// Issue 14, "small things": one test each.

/// Issue 14: an NDJSON record that does not parse was echoed in the error (a 62.9 MB
/// error body for one long string). Now the detail is cut at 512 bytes.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_ndjson_error_echoed_the_offending_string_whole() {
    let server = Server::start(None, Default::default(), None).await;
    let client = reqwest::Client::new();
    axis(&client, &server.base, "e").await;
    let long = "x".repeat(2_000_000);
    let body = format!("{{\"t\":0,\"u\":0,\"f\":0,\"{long}\":1}}\n");
    let url = format!("{}/v1/axes/e/samples", server.base);
    let r = client
        .post(&url)
        .header("content-type", "application/x-ndjson")
        .body(body)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 400);
    let text = r.text().await.unwrap();
    assert!(text.len() < 1024, "an error body of {} bytes", text.len());
    let doc: Value = serde_json::from_str(&text).unwrap();
    assert_eq!(doc["error"], "malformed_record", "{doc}");
    server.stop().await;
}

/// Issue 14: the framework's own errors (404 of an unknown route, 405, a path that does
/// not decode, 413 on create, 414, 431) had no JSON body. Now each has the API's error
/// body (a head beyond hyper's own read buffer: `an_oversized_request_head_got_a_bare_431`).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn framework_errors_had_no_json_body() {
    let server = Server::start(None, Default::default(), None).await;
    let client = reqwest::Client::new();
    axis(&client, &server.base, "a").await;
    let base = &server.base;
    let cases = [
        (client.get(format!("{base}/v1/nothing")), 404, "not_found"),
        (
            client.put(format!("{base}/v1/axes/a")),
            405,
            "method_not_allowed",
        ),
        (
            client.get(format!("{base}/v1/axes/%FF%FE")),
            400,
            "bad_request",
        ),
        (
            client.get(format!("{base}/v1/axes?{}", "q".repeat(9000))),
            414,
            "uri_too_long",
        ),
        (
            client
                .get(format!("{base}/v1/axes"))
                .header("x-big", "b".repeat(70_000)),
            431,
            "headers_too_large",
        ),
    ];
    for (request, status, code) in cases {
        let r = request.send().await.unwrap();
        assert_eq!(r.status().as_u16(), status);
        let ct = r.headers()["content-type"].to_str().unwrap().to_string();
        assert!(ct.starts_with("application/json"), "{ct}");
        let doc: Value = r.json().await.unwrap();
        assert_eq!(doc["error"], code, "{doc}");
        assert!(doc["detail"].as_str().is_some_and(|d| !d.is_empty()));
    }
    // 413 on create: the server answers before the body is in and closes the connection.
    // Sent on a connection of its own whose writer may fail: through reqwest the answer
    // was now and then lost to the reset of the body still being written (one run of the
    // suite in five or so).
    let mut request = format!(
        "POST /v1/axes HTTP/1.1\r\nHost: x\r\ncontent-type: application/json\r\ncontent-length: {}\r\n\r\n",
        3 << 20
    )
    .into_bytes();
    request.extend(vec![b' '; 3 << 20]);
    let (status, head, body) = raw_answer(server.addr, request).await;
    assert_eq!(status, 413, "{head}");
    assert!(
        head.to_ascii_lowercase()
            .contains("content-type: application/json"),
        "{head}"
    );
    let json = body
        .find('{')
        .zip(body.rfind('}'))
        .map_or("", |(a, b)| &body[a..=b]);
    let doc: Value = serde_json::from_str(json).unwrap_or_else(|e| panic!("{e}: {body}"));
    assert_eq!(doc["error"], "body_too_large", "{doc}");
    assert!(doc["detail"].as_str().is_some_and(|d| !d.is_empty()));
    server.stop().await;
}

/// Sends `head` (a request head, written whole) on a fresh connection and reads what
/// comes back until the server closes (or 10 s): status, headers and body as text.
async fn raw_answer(addr: std::net::SocketAddr, head: Vec<u8>) -> (u16, String, String) {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let socket = tokio::net::TcpStream::connect(addr).await.unwrap();
    let (mut rd, mut wr) = socket.into_split();
    // Written by a task of its own: the server may answer, and stop reading, before the
    // head is all sent.
    let writer = tokio::spawn(async move {
        let _ = wr.write_all(&head).await;
        wr
    });
    let mut raw = Vec::new();
    let _ =
        tokio::time::timeout(std::time::Duration::from_secs(10), rd.read_to_end(&mut raw)).await;
    writer.abort();
    let text = String::from_utf8_lossy(&raw).into_owned();
    let (head, body) = text.split_once("\r\n\r\n").unwrap_or((&text, ""));
    let status = head
        .split_whitespace()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(0);
    (status, head.to_string(), body.to_string())
}

/// Issue 14: a request head beyond hyper's own read buffer (some 400 KB: a 1 MB header),
/// or with more header fields than it parses (100), was refused by hyper itself with a
/// bare 431 and no body, where every other refusal has the API's JSON body (the same for
/// its 414 and 400). Now the connection's writer gives hyper's automatic answer the JSON
/// body too (`conn.rs`), and reads the rest of the head away so that the client gets it.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_oversized_request_head_got_a_bare_431() {
    let server = Server::start(None, Default::default(), None).await;
    let get =
        |fields: &str| format!("GET /v1/axes HTTP/1.1\r\nHost: x\r\n{fields}\r\n").into_bytes();
    let big = |n: usize| format!("X-Big: {}\r\n", "b".repeat(n));
    let many: String = (0..150).map(|k| format!("X-F{k}: v\r\n")).collect();
    let cases = [
        (
            "a 1 MB header",
            get(&big(1 << 20)),
            431,
            "headers_too_large",
        ),
        (
            "a 4 MB header",
            get(&big(4 << 20)),
            431,
            "headers_too_large",
        ),
        ("150 header fields", get(&many), 431, "headers_too_large"),
        (
            "a 1 MB header, sent without its end",
            {
                let mut h = get(&big(1 << 20));
                h.truncate(h.len() - 4);
                h
            },
            431,
            "headers_too_large",
        ),
        // hyper's other automatic answers: a target beyond its 64 KB, a head that does
        // not parse.
        (
            "a 70 000-byte target",
            format!("GET /{} HTTP/1.1\r\nHost: x\r\n\r\n", "q".repeat(70_000)).into_bytes(),
            414,
            "uri_too_long",
        ),
        (
            "a header line without a colon",
            get("no colon here\r\n"),
            400,
            "bad_request",
        ),
    ];
    for (what, head, want, code) in cases {
        let (status, head, body) = raw_answer(server.addr, head).await;
        println!("{what}: {head:?} {body}");
        assert_eq!(status, want, "{what}: {head}");
        assert!(
            head.to_ascii_lowercase()
                .contains("content-type: application/json"),
            "{what}: {head}"
        );
        let doc: Value =
            serde_json::from_str(&body).unwrap_or_else(|e| panic!("{what}: {e}: {body:?}"));
        assert_eq!(doc["error"], code, "{what}: {doc}");
        assert!(doc["detail"].as_str().is_some_and(|d| !d.is_empty()));
    }
    // Through an HTTP client too, and the service goes on answering.
    let client = reqwest::Client::new();
    let r = client
        .get(format!("{}/v1/axes", server.base))
        .header("x-big", "b".repeat(1 << 20))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 431);
    let doc: Value = r.json().await.unwrap();
    assert_eq!(doc["error"], "headers_too_large", "{doc}");
    let r = client
        .get(format!("{}/v1/axes", server.base))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 200);
    server.stop().await;
}

/// The answers in `raw`, one after another: each status and body (by its
/// `content-length`).
fn answers(raw: &[u8]) -> Vec<(u16, String)> {
    let mut out = vec![];
    let mut rest = raw;
    while let Some(end) = rest.windows(4).position(|w| w == b"\r\n\r\n") {
        let head = String::from_utf8_lossy(&rest[..end]).to_ascii_lowercase();
        let status = head
            .split_whitespace()
            .nth(1)
            .and_then(|s| s.parse().ok())
            .unwrap_or(0);
        let length: usize = head
            .lines()
            .find_map(|l| l.strip_prefix("content-length:"))
            .and_then(|v| v.trim().parse().ok())
            .unwrap_or(0);
        let body = &rest[end + 4..(end + 4 + length).min(rest.len())];
        out.push((status, String::from_utf8_lossy(body).into_owned()));
        rest = &rest[(end + 4 + length).min(rest.len())..];
    }
    out
}

/// The other side of the JSON body for hyper's own refusals (`conn::Refusals`): the
/// service's own answers are never taken for one. Pipelined on one kept-alive connection,
/// an application 400 (a body that is not JSON), a good read, a 404 and, last, a head that
/// does not parse each get their own answer, in order, with their own bodies.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_service_s_own_answers_pass_the_refusal_writer_untouched() {
    let server = Server::start(None, Default::default(), None).await;
    let bad_json = "{not json";
    let pipelined = format!(
        "POST /v1/axes HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\nContent-Length: {}\r\n\r\n{bad_json}\
         GET /v1/axes HTTP/1.1\r\nHost: x\r\n\r\n\
         GET /v1/axes/nobody HTTP/1.1\r\nHost: x\r\n\r\n\
         GET /v1/axes HTTP/1.1\r\nHost: x\r\nno colon here\r\n\r\n",
        bad_json.len()
    );
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let mut socket = tokio::net::TcpStream::connect(server.addr).await.unwrap();
    socket.write_all(pipelined.as_bytes()).await.unwrap();
    let mut raw = Vec::new();
    let _ = tokio::time::timeout(
        std::time::Duration::from_secs(10),
        socket.read_to_end(&mut raw),
    )
    .await;
    let got = answers(&raw);
    let statuses: Vec<u16> = got.iter().map(|a| a.0).collect();
    assert_eq!(statuses, [400, 200, 404, 400], "{got:?}");
    let doc = |k: usize| -> Value {
        serde_json::from_str(&got[k].1).unwrap_or_else(|e| panic!("answer {k}: {e}: {got:?}"))
    };
    assert!(doc(0)["error"].is_string(), "{got:?}");
    assert!(doc(1)["axes"].is_array(), "the read's own body: {got:?}");
    assert_eq!(doc(2)["error"], "not_found", "{got:?}");
    assert_eq!(doc(3)["error"], "bad_request", "{got:?}");
    // The application's 400 kept its own detail (about the body), not the refusal's.
    let detail = doc(0)["detail"].as_str().unwrap_or_default().to_string();
    assert_ne!(
        detail,
        doc(3)["detail"].as_str().unwrap_or_default(),
        "{got:?}"
    );
    server.stop().await;
}

/// Issue 14: `bearer` and `BEARER` were refused; the scheme is case-insensitive
/// (RFC 7235). The token itself is not.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_lower_case_bearer_scheme_was_refused() {
    let server = Server::start(None, Default::default(), Some("Tok3n")).await;
    let client = reqwest::Client::new();
    for (header, status) in [
        ("Bearer Tok3n", 200),
        ("bearer Tok3n", 200),
        ("BEARER Tok3n", 200),
        ("bearer tok3n", 401),
        ("Basic Tok3n", 401),
    ] {
        let r = client
            .get(format!("{}/v1/axes", server.base))
            .header("authorization", header)
            .send()
            .await
            .unwrap();
        assert_eq!(r.status().as_u16(), status, "{header}");
    }
    server.stop().await;
}

/// Issue 14: ids `.` and `..` were accepted, and then unreachable (a path resolves them
/// away). Now they are refused; `.a` and `a..b` are fine.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn dot_ids_were_accepted_and_unreachable() {
    let server = Server::start(None, Default::default(), None).await;
    let client = reqwest::Client::new();
    for (id, status) in [(".", 400), ("..", 400), (".a", 201), ("a..b", 201)] {
        let body = json!({"id": id, "sample_period_s": 1e-4});
        assert_eq!(
            create_axis(&client, &server.base, &body, None).await,
            status,
            "{id}"
        );
    }
    server.stop().await;
}

/// Issue 14: a zero-byte store was silently treated as a new one (a truncated store lost
/// every axis without a word). Now it is refused at start, saying what to do.
#[test]
fn a_zero_byte_store_was_taken_for_a_new_one() {
    let db = temp_db("zero-byte");
    std::fs::write(&db, b"").unwrap();
    let out = serve_command(&db, &[]).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_ne!(out.status.code(), Some(0), "{err}");
    assert!(
        err.contains("empty file") && err.contains("remove it"),
        "{err}"
    );
    assert_eq!(std::fs::metadata(&db).unwrap().len(), 0, "left as it was");
}

/// Issue 15, item 6: a real machine's CSV needed a conversion script; the
/// `X-Flexid-Columns` header mapped one request. An axis created with `columns` reads
/// every CSV body under the machine's own names and units (the same estimates as the same
/// samples in SI), also after a restart (the mapping is kept with the axis in the store);
/// the header still takes its place for one request; a mapping that does not parse is 400
/// at creation and nothing is created.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_axis_reads_its_csv_bodies_through_the_columns_of_its_config() {
    let db = temp_db("axis-columns");
    let server = Server::open(&db).await;
    let client = reqwest::Client::new();
    let samples = traverse(0.6);
    // The machine's own names, `;`, decimal commas, positions in mm, force in volts.
    let own = |part: &[flexid::Sample]| {
        let mut out = String::from("Zeit_s;Lage [mm];Strom_V;Beschl\n");
        for s in part {
            let row = format!("{};{};{};{}", s.t, s.u * 1e3, s.f / 35.15, s.ddy.unwrap());
            out += &(row.replace('.', ",") + "\n");
        }
        out
    };
    let mapping = "t=zeit_s,u=lage,f=strom_v*35.15,ddy=beschl";
    let created = json!({"id": "own", "sample_period_s": 1e-4, "columns": mapping});
    assert_eq!(
        create_axis(&client, &server.base, &created, None).await,
        201
    );
    axis(&client, &server.base, "si").await;
    let url = |id: &str| format!("{}/v1/axes/{id}/samples", server.base);
    let (half, rest) = samples.split_at(3000);
    let (status, doc) = post(&client, &url("own"), "text/csv", own(half)).await;
    assert_eq!(
        (status, doc["accepted"].as_u64()),
        (200, Some(3000)),
        "{doc}"
    );
    assert_eq!(
        post(&client, &url("si"), "text/csv", csv(half)).await.0,
        200
    );
    let read = |id: &str| get_json(&client, format!("{}/v1/axes/{id}/parameters", server.base));
    let (si, mapped) = (read("si").await, read("own").await);
    for identifier in ["ekf", "rls"] {
        for k in ["wn_rad_s", "xi", "m1_kg", "mu"] {
            let (a, b) = (
                si[identifier][k].as_f64().unwrap(),
                mapped[identifier][k].as_f64().unwrap(),
            );
            assert!((a / b - 1.0).abs() < 1e-6, "{identifier}.{k}: {a} vs {b}");
        }
    }
    // A CSV body in SI under the field names is refused by the axis's mapping, naming the
    // header it found; with the request's own header it is read.
    let (status, doc) = post(&client, &url("own"), "text/csv", csv(&rest[..10])).await;
    assert_eq!((status, doc["error"].as_str()), (400, Some("bad_request")));
    assert!(
        doc["detail"].as_str().unwrap().contains("f, t, u, ddy"),
        "{doc}"
    );
    let r = client
        .post(url("own"))
        .header("content-type", "text/csv")
        .header("x-flexid-columns", "t=t,u=u,f=f,ddy=ddy")
        .body(csv(&rest[..10]))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 200);
    server.stop().await;
    // After a restart the axis still reads its own format.
    let server = Server::open(&db).await;
    let url = |id: &str| format!("{}/v1/axes/{id}/samples", server.base);
    let (status, doc) = post(&client, &url("own"), "text/csv", own(&rest[10..])).await;
    let n = rest.len() as u64 - 10;
    assert_eq!((status, doc["accepted"].as_u64()), (200, Some(n)), "{doc}");
    let r = client
        .post(format!("{}/v1/axes", server.base))
        .json(&json!({"id": "bad", "sample_period_s": 1e-4, "columns": "t=t_s,u=qm_m[V]"}))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 400);
    let doc: Value = r.json().await.unwrap();
    assert!(
        doc["detail"].as_str().unwrap().starts_with("columns: "),
        "{doc}"
    );
    let r = client
        .get(format!("{}/v1/axes/bad", server.base))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 404);
    server.stop().await;
}

/// Issue 14: a WebSocket frame over the size limit got a connection reset. Now the
/// session answers it with an error frame (`body_too_large`, what was applied before)
/// and closes.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_over_limit_websocket_frame_got_a_reset() {
    use futures_util::{SinkExt, StreamExt};
    use tokio_tungstenite::tungstenite::Message;
    let server = Server::start(None, Default::default(), None).await;
    let client = reqwest::Client::new();
    axis(&client, &server.base, "w").await;
    let url = format!("{}/v1/axes/w/ws", server.base.replace("http://", "ws://"));
    let (mut socket, _) = tokio_tungstenite::connect_async(&url).await.unwrap();
    // One good frame (two records), then one of 17 MiB (the limit is 16 MiB).
    let good: Vec<u8> = [0.0f64, 0.0, 0.0, 0.0, 1e-4, 0.0, 0.0, 0.0]
        .iter()
        .flat_map(|v| v.to_le_bytes())
        .collect();
    socket.send(Message::Binary(good.into())).await.unwrap();
    let reply = socket.next().await.unwrap().unwrap();
    let doc: Value = serde_json::from_str(reply.to_text().unwrap()).unwrap();
    assert_eq!(doc["accepted"], 2, "{doc}");
    let _ = socket
        .send(Message::Binary(vec![0u8; 17 << 20].into()))
        .await;
    let reply = socket.next().await.unwrap().unwrap();
    let doc: Value = serde_json::from_str(reply.to_text().unwrap()).unwrap();
    assert_eq!(doc["error"], "body_too_large", "{doc}");
    assert_eq!(doc["accepted"], 2, "{doc}");
    assert!(matches!(socket.next().await, Some(Ok(Message::Close(_)))));
    server.stop().await;
}
