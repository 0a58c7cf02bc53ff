//! Issue 16: `flexid serve --nats` on a real three-node NATS JetStream cluster (three
//! `nats-server` processes on loopback, routes between them, a temporary directory each),
//! the real binary as worker: exactly once, a restart with the same name, two workers
//! racing for the same axes, and leases with failover between two workers.
//!
//! Without `nats-server` on PATH the test says so and passes, unless `FLEXID_NATS_TEST`
//! is set (CI sets it): then a missing server fails it.

mod common;

use async_nats::jetstream;
use common::{Child, Served, binary, csv, get_json, serve_command, spawn_served, temp_db};
use flexid::Sample;
use futures_util::StreamExt;
use serde_json::{Value, json};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// Whether the test can run: `nats-server` on PATH. Missing, it is a skip (said on stderr)
/// unless `FLEXID_NATS_TEST` is set, when it is a failure.
/// One three-node cluster at a time: four started together on two loaded cores took more
/// than 30 s to elect their JetStream leaders (a CI run failed so).
static ONE_CLUSTER: tokio::sync::Mutex<()> = tokio::sync::Mutex::const_new(());

fn nats_server_available() -> bool {
    let found = std::process::Command::new("nats-server")
        .arg("--version")
        .output()
        .is_ok_and(|o| o.status.success());
    if !found {
        assert!(
            std::env::var_os("FLEXID_NATS_TEST").is_none(),
            "FLEXID_NATS_TEST is set but nats-server is not on PATH (apt-get install nats-server)"
        );
        // Written to stderr itself, past the harness's capture: seen in every run.
        use std::io::Write;
        let _ = writeln!(
            std::io::stderr(),
            "SKIPPED tests/nats.rs: nats-server is not on PATH (apt-get install nats-server; \
             set FLEXID_NATS_TEST=1 to make its absence a failure)"
        );
    }
    found
}

/// A free loopback port (bound, then let go).
fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// Three `nats-server`s with JetStream, routed to each other, node 0 with an MQTT
/// listener too (`mqtt_port`), stopped when dropped.
struct NatsCluster {
    urls: Vec<String>,
    mqtt_port: u16,
    nodes: Vec<Child>,
    dir: PathBuf,
}

impl NatsCluster {
    fn start(dir: &Path) -> Self {
        let client: Vec<u16> = (0..3).map(|_| free_port()).collect();
        let routes: Vec<u16> = (0..3).map(|_| free_port()).collect();
        let mqtt_port = free_port();
        let all_routes = routes
            .iter()
            .map(|p| format!("\"nats://127.0.0.1:{p}\""))
            .collect::<Vec<_>>()
            .join(", ");
        let nodes = (0..3)
            .map(|i| {
                let store = dir.join(format!("n{i}"));
                std::fs::create_dir_all(&store).unwrap();
                let mqtt = if i == 0 {
                    format!("mqtt {{ listen: \"127.0.0.1:{mqtt_port}\" }}\n")
                } else {
                    String::new()
                };
                let conf = dir.join(format!("n{i}.conf"));
                std::fs::write(
                    &conf,
                    format!(
                        "listen: \"127.0.0.1:{}\"\nserver_name: n{i}\n\
                         jetstream {{ store_dir: \"{}\" }}\n\
                         cluster {{ name: flexid-test, listen: \"127.0.0.1:{}\", routes: [{all_routes}] }}\n{mqtt}",
                        client[i],
                        store.display(),
                        routes[i]
                    ),
                )
                .unwrap();
                let log = std::fs::File::create(dir.join(format!("n{i}.log"))).unwrap();
                Child(
                    std::process::Command::new("nats-server")
                        .arg("-c")
                        .arg(&conf)
                        .stdout(std::process::Stdio::null())
                        .stderr(log)
                        .spawn()
                        .expect("nats-server starts"),
                )
            })
            .collect();
        Self {
            urls: client
                .iter()
                .map(|p| format!("nats://127.0.0.1:{p}"))
                .collect(),
            mqtt_port,
            nodes,
            dir: dir.to_path_buf(),
        }
    }

    /// SIGKILLs node `i`.
    fn kill(&mut self, i: usize) {
        self.nodes[i].kill().unwrap();
        self.nodes[i].wait().unwrap();
    }

    fn logs(&self) -> String {
        (0..3)
            .map(|i| {
                std::fs::read_to_string(self.dir.join(format!("n{i}.log"))).unwrap_or_default()
            })
            .collect::<Vec<_>>()
            .join("\n")
    }

    /// Connected once JetStream takes a three-replica stream (a meta leader elected and
    /// every peer known): then ready for the worker.
    async fn ready(&self) -> async_nats::Client {
        let start = Instant::now();
        loop {
            assert!(
                start.elapsed() < Duration::from_secs(90),
                "JetStream not ready within 90 s; logs:\n{}",
                self.logs()
            );
            let Ok(client) = async_nats::connect(self.urls.as_slice()).await else {
                tokio::time::sleep(Duration::from_millis(200)).await;
                continue;
            };
            let js = jetstream::new(client.clone());
            let probe = js
                .create_stream(jetstream::stream::Config {
                    name: "READY_PROBE".into(),
                    subjects: vec!["ready.probe".into()],
                    num_replicas: 3,
                    ..Default::default()
                })
                .await;
            if probe.is_ok() {
                js.delete_stream("READY_PROBE").await.unwrap();
                return client;
            }
            tokio::time::sleep(Duration::from_millis(250)).await;
        }
    }
}

/// What a test of the three-node cluster starts with: the one cluster at a time held, a
/// temporary directory, the cluster started and answering, a client and JetStream on it.
struct Started {
    _one: tokio::sync::MutexGuard<'static, ()>,
    dir: PathBuf,
    nats: NatsCluster,
    client: async_nats::Client,
    js: jetstream::Context,
}

/// [`Started`] in a directory named after `name`; `None` (the test skips) without
/// `nats-server`.
async fn started(name: &str) -> Option<Started> {
    let one = ONE_CLUSTER.lock().await;
    if !nats_server_available() {
        return None;
    }
    let dir = temp_db(name).parent().unwrap().to_path_buf();
    let nats = NatsCluster::start(&dir);
    let client = nats.ready().await;
    let js = jetstream::new(client.clone());
    Some(Started {
        _one: one,
        dir,
        nats,
        client,
        js,
    })
}

/// `seconds` of the built-in `parked_prbs` (10 kHz).
fn recording(seconds: f64) -> (Vec<Sample>, flexid::sim::Truth) {
    let s = flexid::sim::Scenario {
        duration_s: seconds,
        ..flexid::sim::builtin::by_name("parked_prbs").unwrap()
    };
    let records: Vec<_> = flexid::sim::Simulator::new(&s).unwrap().collect();
    let truth = records.last().unwrap().truth;
    (records.iter().map(|r| r.sample).collect(), truth)
}

/// A device's MQTT 3.1.1 connection, publishing at QoS 1 and waiting for each PUBACK:
/// the three packets a device needs, written out so that the test needs no MQTT crate.
/// NATS's MQTT listener maps the topic `flexid/samples/<axis>` to the subject
/// `flexid.samples.<axis>`.
struct Device {
    tcp: tokio::net::TcpStream,
    packet: u16,
}

/// An MQTT remaining length (7 bits a byte, the high bit: more follows).
fn mqtt_length(mut n: usize) -> Vec<u8> {
    let mut out = vec![];
    loop {
        let b = (n % 128) as u8;
        n /= 128;
        out.push(if n > 0 { b | 0x80 } else { b });
        if n == 0 {
            return out;
        }
    }
}

/// An MQTT string: its length in two bytes, then its UTF-8.
fn mqtt_string(s: &str) -> Vec<u8> {
    let mut out = (s.len() as u16).to_be_bytes().to_vec();
    out.extend(s.as_bytes());
    out
}

impl Device {
    /// Connects (clean session) as `client_id`, again until the listener accepts (its
    /// first connection sets up JetStream streams of its own), within 60 s.
    async fn connect(port: u16, client_id: &str) -> Self {
        use tokio::io::{AsyncReadExt, AsyncWriteExt};
        let start = Instant::now();
        loop {
            assert!(
                start.elapsed() < Duration::from_secs(60),
                "no MQTT CONNACK from 127.0.0.1:{port} within 60 s"
            );
            if let Ok(mut tcp) = tokio::net::TcpStream::connect(("127.0.0.1", port)).await {
                let mut body = mqtt_string("MQTT");
                body.extend([4, 0x02]); // level 3.1.1, clean session
                body.extend(60u16.to_be_bytes()); // keep-alive [s]
                body.extend(mqtt_string(client_id));
                let mut packet = vec![0x10];
                packet.extend(mqtt_length(body.len()));
                packet.extend(body);
                let mut ack = [0u8; 4];
                let accepted = tcp.write_all(&packet).await.is_ok()
                    && tokio::time::timeout(Duration::from_secs(10), tcp.read_exact(&mut ack))
                        .await
                        .is_ok_and(|r| r.is_ok())
                    && ack == [0x20, 2, 0, 0];
                if accepted {
                    return Self { tcp, packet: 0 };
                }
            }
            tokio::time::sleep(Duration::from_millis(500)).await;
        }
    }

    /// Publishes `payload` on `topic` at QoS 1 and waits for its PUBACK (NATS sends it
    /// once its own MQTT stream holds the message; it closes the connection when that
    /// stream cannot store it, e.g. while it elects a new leader).
    async fn publish(&mut self, topic: &str, payload: &[u8]) -> Result<(), String> {
        use tokio::io::{AsyncReadExt, AsyncWriteExt};
        self.packet = self.packet % u16::MAX + 1;
        let mut body = mqtt_string(topic);
        body.extend(self.packet.to_be_bytes());
        body.extend(payload);
        let mut packet = vec![0x32]; // PUBLISH, QoS 1
        packet.extend(mqtt_length(body.len()));
        packet.extend(body);
        self.tcp
            .write_all(&packet)
            .await
            .map_err(|e| e.to_string())?;
        let mut ack = [0u8; 4];
        tokio::time::timeout(Duration::from_secs(10), self.tcp.read_exact(&mut ack))
            .await
            .map_err(|_| "no PUBACK within 10 s".to_string())?
            .map_err(|e| e.to_string())?;
        let id = self.packet.to_be_bytes();
        assert_eq!(
            ack,
            [0x40, 2, id[0], id[1]],
            "PUBACK of packet {}",
            self.packet
        );
        Ok(())
    }
}

/// A worker: the real binary with `--nats`.
fn worker(db: &Path, urls: &[String], name: &str) -> Served {
    let nats = urls.join(",");
    spawn_served(serve_command(db, &["--nats", &nats, "--worker", name]))
}

/// Polls `url` until `done` holds for its JSON, within `within`.
async fn until(
    http: &reqwest::Client,
    url: &str,
    within: Duration,
    done: impl Fn(&Value) -> bool,
) -> Value {
    let start = Instant::now();
    loop {
        let r = http.get(url).send().await.unwrap();
        let v: Value = r.json().await.unwrap_or(Value::Null);
        if done(&v) || start.elapsed() > within {
            return v;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

/// `GET …/parameters` of `axis` on `base`, polled until it says `samples` (within 60 s):
/// the last answer.
async fn until_samples(http: &reqwest::Client, base: &str, axis: &str, samples: u64) -> Value {
    let url = format!("{base}/v1/axes/{axis}/parameters");
    until(http, &url, Duration::from_secs(60), |v| {
        v["samples"].as_u64() == Some(samples)
    })
    .await
}

/// Polls `base`'s `/metrics` until `done` holds for `name_and_labels`, within 20 s; its
/// last value.
async fn until_metric(
    http: &reqwest::Client,
    base: &str,
    name_and_labels: &str,
    done: impl Fn(f64) -> bool,
) -> f64 {
    let start = Instant::now();
    loop {
        let v = metric(&metrics_text(http, base).await, name_and_labels);
        if done(v) || start.elapsed() > Duration::from_secs(20) {
            return v;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

/// The samples a worker's own copy of `axis` went through (`/metrics`), whichever worker
/// owns it: `GET …/parameters` on a worker that does not own the axis answers with the
/// owner's document.
async fn local_samples(http: &reqwest::Client, base: &str, axis: &str) -> u64 {
    let text = metrics_text(http, base).await;
    let name = format!("flexid_axis_samples{{axis=\"{axis}\"}}");
    assert!(text.contains(&name), "{text}");
    metric(&text, &name) as u64
}

/// A worker's `/metrics`.
async fn metrics_text(http: &reqwest::Client, base: &str) -> String {
    let r = http.get(format!("{base}/metrics")).send().await.unwrap();
    r.text().await.unwrap()
}

/// One `name{labels} value` of a Prometheus text, 0 when absent.
fn metric(text: &str, name_and_labels: &str) -> f64 {
    text.lines()
        .find_map(|l| l.strip_prefix(name_and_labels)?.trim().parse().ok())
        .unwrap_or(0.0)
}

/// How many messages the stream holds on `subject`.
async fn subject_messages(stream: &jetstream::stream::Stream, subject: &str) -> usize {
    let mut subjects = stream.info_with_subjects(subject).await.unwrap();
    let mut n = 0;
    while let Some(s) = subjects.next().await {
        n += s.unwrap().1;
    }
    n
}

/// The keys of a JSON object, recursively (`a.b.c`), values aside: a document's shape.
fn shape(v: &Value, prefix: &str, out: &mut Vec<String>) {
    if let Value::Object(m) = v {
        for (k, x) in m {
            let p = format!("{prefix}{k}");
            out.push(p.clone());
            shape(x, &format!("{p}."), out);
        }
    }
}

fn shape_of(v: &Value) -> Vec<String> {
    let mut out = vec![];
    shape(v, "", &mut out);
    out.sort();
    out
}

/// Samples published as messages of `flexid.samples.<axis>` (packed f64 without headers,
/// one batch as CSV, with a malformed message, a batch whose time does not increase and
/// samples for an axis that does not exist in between) reach the axis exactly once, and
/// its parameters are those of the same batches posted over HTTP to a single process;
/// the parameters go out on `flexid.params.<axis>`; a second worker has the axis from the
/// bucket but not its lease, so applies none of it; a delete there removes it everywhere.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_worker_applies_the_cluster_s_samples_exactly_once() {
    let Some(Started {
        _one,
        dir,
        nats,
        client,
        js,
    }) = started("nats").await
    else {
        return;
    };

    // Worker one on node 0, worker two on node 2; a single process beside them.
    let w1 = worker(&dir.join("w1.db"), &nats.urls[..1], "w1");
    let single = spawn_served(serve_command(&dir.join("single.db"), &[]));
    let http = reqwest::Client::new();

    // The stream, as flexid created it.
    let mut stream = js.get_stream("FLEXID_SAMPLES").await.unwrap();
    let info = stream.info().await.unwrap().clone();
    assert_eq!(info.config.subjects, ["flexid.samples.>"]);
    assert_eq!(info.config.storage, jetstream::stream::StorageType::File);
    assert_eq!(info.config.num_replicas, 3, "min(3, cluster size)");

    let axis = json!({"id": "x1", "sample_period_s": 1e-4});
    for base in [&w1.base, &single.base] {
        let r = http
            .post(format!("{base}/v1/axes"))
            .json(&axis)
            .send()
            .await
            .unwrap();
        assert_eq!(r.status().as_u16(), 201, "{base}");
    }
    // The cluster has it once: a second create anywhere is a conflict.
    let again = http
        .post(format!("{}/v1/axes", w1.base))
        .json(&axis)
        .send()
        .await
        .unwrap();
    assert_eq!(again.status().as_u16(), 409);
    // An id that is no subject is refused on a worker.
    let bad = http
        .post(format!("{}/v1/axes", w1.base))
        .json(&json!({"id": "a..b", "sample_period_s": 1e-4}))
        .send()
        .await
        .unwrap();
    assert_eq!(bad.status().as_u16(), 400);

    // Worker one holds the axis's lease before worker two starts.
    let owned = until_metric(
        &http,
        &w1.base,
        "flexid_cluster_owned_axes{worker=\"w1\"}",
        |n| n == 1.0,
    )
    .await;
    assert_eq!(owned, 1.0, "{}", w1.log_text());
    let w2 = worker(&dir.join("w2.db"), &nats.urls[2..], "w2");
    let mut params = client.subscribe("flexid.params.x1").await.unwrap();
    // The event stream asked of the worker that does not own the axis: relayed from the
    // owner's.
    let mut relayed = http
        .get(format!("{}/v1/axes/x1/events", w2.base))
        .send()
        .await
        .unwrap();
    assert_eq!(relayed.status().as_u16(), 200);

    let (samples, truth) = recording(6.0);
    // Samples posted over HTTP to a worker would skip the stream (and the lease): refused,
    // and nothing of them applied (the totals below count the stream's alone).
    let (status, refused) = common::post(
        &http,
        &format!("{}/v1/axes/x1/samples", w1.base),
        "application/octet-stream",
        binary(&samples[..100]),
    )
    .await;
    assert_eq!(
        (status, refused["error"].as_str()),
        (409, Some("use_the_stream")),
        "{refused}"
    );
    // So would a simulation's.
    let sim = http
        .post(format!("{}/v1/axes/x1/simulate", w1.base))
        .json(&json!({"scenario": "parked_prbs", "speed": 1.0}))
        .send()
        .await
        .unwrap();
    assert_eq!(sim.status().as_u16(), 409);
    let batches: Vec<&[Sample]> = samples.chunks(2000).collect();
    let n_batches = batches.len();
    let publish = |subject: &'static str, headers: Option<async_nats::HeaderMap>, body: Vec<u8>| {
        let js = js.clone();
        async move {
            let ack = match headers {
                Some(h) => js.publish_with_headers(subject, h, body.into()).await,
                None => js.publish(subject, body.into()).await,
            };
            ack.unwrap().await.unwrap();
        }
    };
    for (k, batch) in batches.iter().enumerate() {
        // Over HTTP to the single process: the same batches, the same formats.
        if k == 1 {
            let mut h = async_nats::HeaderMap::new();
            h.insert("Content-Type", "text/csv");
            publish("flexid.samples.x1", Some(h), csv(batch).into_bytes()).await;
            let (status, _) = common::post(
                &http,
                &format!("{}/v1/axes/x1/samples", single.base),
                "text/csv",
                csv(batch),
            )
            .await;
            assert_eq!(status, 200);
        } else {
            publish("flexid.samples.x1", None, binary(batch)).await;
            let (status, _) = common::post(
                &http,
                &format!("{}/v1/axes/x1/samples", single.base),
                "application/octet-stream",
                binary(batch),
            )
            .await;
            assert_eq!(status, 200);
        }
        if k == 3 {
            // Twelve bytes: not a whole record of four f64.
            publish("flexid.samples.x1", None, vec![0u8; 12]).await;
            // The batch before again: time does not increase.
            publish("flexid.samples.x1", None, binary(batches[2])).await;
            // An axis nobody created.
            publish("flexid.samples.nobody", None, binary(batch)).await;
        }
    }
    let total = samples.len() as u64;

    // Every sample once, on the worker that holds the axis's lease.
    let doc = until_samples(&http, &w1.base, "x1", total).await;
    assert_eq!(
        doc["samples"].as_u64(),
        Some(total),
        "{doc}\n{}",
        w1.log_text()
    );
    // The other has the axis (it could take it over) and applied none of it (its own
    // copy, in `/metrics`); asked for the axis's parameters it answers with the owner's.
    assert_eq!(local_samples(&http, &w2.base, "x1").await, 0);
    let other = until(
        &http,
        &format!("{}/v1/axes/x1/parameters", w2.base),
        Duration::from_secs(10),
        |v| v["samples"].as_u64() == Some(total),
    )
    .await;
    assert_eq!(other["samples"].as_u64(), Some(total), "{other}");
    // The list, asked of either worker, says the same of the axis as its owner.
    for base in [&w1.base, &w2.base] {
        let list = get_json(&http, format!("{base}/v1/axes")).await;
        let entry = &list["axes"][0];
        assert_eq!(entry["id"], "x1", "{list}");
        assert_eq!(entry["samples"].as_u64(), Some(total), "{base}: {list}");
        assert_eq!(entry["active"], doc["active"], "{base}: {list}");
        assert!(entry["status"].is_string(), "{base}: {list}");
    }
    // And not once more: nothing is delivered again.
    tokio::time::sleep(Duration::from_secs(2)).await;
    let over_nats = get_json(&http, format!("{}/v1/axes/x1/parameters", w1.base)).await;
    assert_eq!(over_nats["samples"].as_u64(), Some(total));
    let over_http = get_json(&http, format!("{}/v1/axes/x1/parameters", single.base)).await;
    assert_eq!(over_http["samples"].as_u64(), Some(total));
    // The relayed events: the owner's swaps, with the owner's ids and data, and its
    // parameters at every sample.
    let mut text = String::new();
    let deadline = tokio::time::Instant::now() + Duration::from_secs(15);
    while !(text.contains("event: swap") && text.contains(&format!("\"samples\":{total}"))) {
        match tokio::time::timeout_at(deadline, relayed.chunk()).await {
            Ok(Ok(Some(chunk))) => text += &String::from_utf8_lossy(&chunk),
            _ => panic!("relayed events in time: {text}\n{}", w2.log_text()),
        }
    }
    drop(relayed);
    let mut own = http
        .get(format!("{}/v1/axes/x1/events", w1.base))
        .header("last-event-id", "0")
        .send()
        .await
        .unwrap();
    // The complete events of a stream's text (a last one not yet ended left out).
    let swaps = |t: &str| -> Vec<String> {
        let whole = t.rfind("\n\n").map_or("", |end| &t[..end]);
        whole
            .split("\n\n")
            .filter(|e| e.contains("event: swap"))
            .map(|e| {
                e.lines()
                    .filter(|l| !l.starts_with(':'))
                    .collect::<Vec<_>>()
                    .join("\n")
            })
            .collect()
    };
    let relayed_swaps = swaps(&text);
    let mut owner_text = String::new();
    while swaps(&owner_text).len() < relayed_swaps.len() {
        match tokio::time::timeout_at(deadline, own.chunk()).await {
            Ok(Ok(Some(chunk))) => owner_text += &String::from_utf8_lossy(&chunk),
            _ => panic!("the owner's events in time: {owner_text}"),
        }
    }
    drop(own);
    // The relayed swaps are a run of the owner's, in order, none left out.
    let owner_swaps = swaps(&owner_text);
    assert!(relayed_swaps.iter().all(|s| s.contains("\nid: ")), "{text}");
    let at = owner_swaps
        .iter()
        .position(|s| *s == relayed_swaps[0])
        .unwrap_or_else(|| {
            panic!(
                "relayed {}\nnot the owner's: {owner_text}",
                relayed_swaps[0]
            )
        });
    assert_eq!(
        owner_swaps.get(at..at + relayed_swaps.len()),
        Some(&relayed_swaps[..]),
        "relayed:\n{text}\nthe owner's:\n{owner_text}"
    );
    // What the cluster's snapshots cover is purged from the stream: of x1's subject it
    // holds less than a snapshot's worth (10 000 samples, five messages), and every other
    // message published there is counted as purged.
    let published = n_batches + 2;
    let left = subject_messages(&stream, "flexid.samples.x1").await;
    let text = metrics_text(&http, &w1.base).await;
    let purged = metric(&text, "flexid_cluster_messages_purged_total{worker=\"w1\"}");
    assert!(
        left <= 5,
        "{left} of x1's {published} messages still in the stream"
    );
    assert_eq!(purged as usize + left, published, "{text}");
    // The one ingestion path: the same samples in the same order give the same estimate,
    // bit for bit.
    assert_eq!(over_nats, over_http, "NATS and HTTP differ");
    // And it converged to the plant.
    let fn_true = truth.wn_rad_s / std::f64::consts::TAU;
    let fn_ekf = over_nats["ekf"]["fn_hz"].as_f64().unwrap();
    assert!(
        (fn_ekf / fn_true - 1.0).abs() < 0.02,
        "EKF {fn_ekf} Hz, plant {fn_true} Hz: {over_nats}"
    );

    // What /metrics says of the worker.
    let text = metrics_text(&http, &w1.base).await;
    let w = "{worker=\"w1\"}";
    assert_eq!(
        metric(&text, &format!("flexid_cluster_messages_applied_total{w}")),
        n_batches as f64,
        "{text}"
    );
    assert_eq!(
        metric(
            &text,
            "flexid_cluster_messages_refused_total{worker=\"w1\",reason=\"malformed_record\"}"
        ),
        1.0,
        "{text}"
    );
    assert_eq!(
        metric(
            &text,
            "flexid_cluster_messages_refused_total{worker=\"w1\",reason=\"time_not_increasing\"}"
        ),
        1.0,
        "{text}"
    );
    // The samples for no axis are read by no worker.
    assert_eq!(
        metric(
            &text,
            &format!("flexid_cluster_messages_unknown_axis_total{w}")
        ),
        0.0,
        "{text}"
    );
    assert_eq!(metric(&text, &format!("flexid_cluster_owned_axes{w}")), 1.0);
    assert_eq!(
        metric(&text, &format!("flexid_cluster_leases_acquired_total{w}")),
        1.0
    );
    assert_eq!(
        metric(&text, &format!("flexid_cluster_takeovers_total{w}")),
        0.0
    );
    assert!(
        text.contains("flexid_cluster_axis_pending{axis=\"x1\"} 0"),
        "{text}"
    );
    assert_eq!(
        metric(&text, &format!("flexid_cluster_consumer_pending{w}")),
        0.0
    );
    let text2 = metrics_text(&http, &w2.base).await;
    assert_eq!(
        metric(&text2, "flexid_cluster_owned_axes{worker=\"w2\"}"),
        0.0,
        "{text2}"
    );
    assert_eq!(
        metric(
            &text2,
            "flexid_cluster_messages_applied_total{worker=\"w2\"}"
        ),
        0.0,
        "{text2}"
    );
    assert_eq!(
        metric(&text, "flexid_cluster_axis_stream_seq{axis=\"x1\"}"),
        stream.info().await.unwrap().state.last_sequence as f64,
        "the last message published is the axis's last batch: {text}"
    );
    // The refusals were terminated, not left to be delivered again: the owner's consumer
    // of the axis's subject has nothing pending, acknowledged or not.
    let mut consumers = stream.consumers();
    let mut of_x1 = vec![];
    while let Some(c) = consumers.next().await {
        let c = c.unwrap();
        if c.config.filter_subject == "flexid.samples.x1" {
            of_x1.push(c);
        }
    }
    assert_eq!(of_x1.len(), 1, "one reader of the axis: {of_x1:?}");
    assert_eq!(
        (of_x1[0].num_pending, of_x1[0].num_ack_pending),
        (0, 0),
        "{of_x1:?}"
    );

    // The parameters as published: the /parameters body, the last at all samples.
    let start = Instant::now();
    let mut last = Value::Null;
    while start.elapsed() < Duration::from_secs(5) {
        match tokio::time::timeout(Duration::from_secs(3), params.next()).await {
            Ok(Some(m)) => {
                last = serde_json::from_slice(&m.payload).unwrap();
                if last["samples"].as_u64() == Some(total) {
                    break;
                }
            }
            _ => break,
        }
    }
    assert_eq!(last["samples"].as_u64(), Some(total), "{last}");
    assert_eq!(shape_of(&last), shape_of(&over_http));

    // A delete on worker two removes the axis from the cluster: worker one too.
    let r = http
        .delete(format!("{}/v1/axes/x1", w2.base))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 204);
    let gone = until(
        &http,
        &format!("{}/v1/axes/x1", w1.base),
        Duration::from_secs(10),
        |v| v["error"] == "not_found",
    )
    .await;
    assert_eq!(gone["error"], "not_found", "{gone}");
    // With it its samples.
    assert_eq!(subject_messages(&stream, "flexid.samples.x1").await, 0);
    // SIGTERM: the worker stops taking messages and exits cleanly.
    let mut w1 = w1;
    let (code, _) = w1.terminate(Duration::from_secs(15));
    assert_eq!(code, Some(0), "{}", w1.log_text());
    drop((w1, w2, single, nats));
    std::fs::remove_dir_all(&dir).ok();
}

/// Two workers started together race for every axis (issue 16): created on both at once,
/// an axis exists once (one 201, one 409); both see it and reach for its free lease at
/// once, and one wins. At no poll (every 50 ms) do the two hold more leases than there are
/// axes, no lease is acquired twice or taken over, and every message is applied exactly
/// once, by its axis's owner alone.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn two_workers_started_together_race_for_each_axis_and_one_wins() {
    let Some(Started {
        _one,
        dir,
        nats,
        js,
        ..
    }) = started("nats").await
    else {
        return;
    };
    let (w1, w2) = std::thread::scope(|s| {
        let one = s.spawn(|| worker(&dir.join("w1.db"), &nats.urls[..1], "w1"));
        let two = s.spawn(|| worker(&dir.join("w2.db"), &nats.urls[2..], "w2"));
        (one.join().unwrap(), two.join().unwrap())
    });
    let http = reqwest::Client::new();
    const AXES: [&str; 4] = ["r0", "r1", "r2", "r3"];

    // Every poll of both workers' leases, from before the first axis to the end.
    let polling = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(true));
    let poller = {
        let (http, polling) = (http.clone(), polling.clone());
        let bases = [w1.base.clone(), w2.base.clone()];
        tokio::spawn(async move {
            let mut most = 0.0f64;
            let mut polls = 0u32;
            while polling.load(std::sync::atomic::Ordering::Relaxed) {
                let mut owned = 0.0;
                for (base, name) in bases.iter().zip(["w1", "w2"]) {
                    let text = metrics_text(&http, base).await;
                    let key = format!("flexid_cluster_owned_axes{{worker=\"{name}\"}}");
                    owned += metric(&text, &key);
                }
                most = most.max(owned);
                polls += 1;
                tokio::time::sleep(Duration::from_millis(50)).await;
            }
            (most, polls)
        })
    };

    for id in AXES {
        let axis = json!({"id": id, "sample_period_s": 1e-4});
        let create = |base: String| {
            let req = http.post(format!("{base}/v1/axes")).json(&axis);
            async move { req.send().await.unwrap().status().as_u16() }
        };
        let (a, b) = tokio::join!(create(w1.base.clone()), create(w2.base.clone()));
        let mut codes = [a, b];
        codes.sort_unstable();
        assert_eq!(codes, [201, 409], "{id}: created once, on one of the two");
    }

    let (samples, _) = recording(3.0);
    let batches: Vec<&[Sample]> = samples.chunks(1000).collect();
    for batch in &batches {
        for id in AXES {
            let subject = format!("flexid.samples.{id}");
            js.publish(subject, binary(batch).into())
                .await
                .unwrap()
                .await
                .unwrap();
        }
    }
    let total = samples.len() as u64;
    for id in AXES {
        let doc = until_samples(&http, &w1.base, id, total).await;
        assert_eq!(
            doc["samples"].as_u64(),
            Some(total),
            "{id}: {doc}\n{}\n{}",
            w1.log_text(),
            w2.log_text()
        );
    }
    // And not once more: nothing is delivered again.
    tokio::time::sleep(Duration::from_secs(2)).await;
    polling.store(false, std::sync::atomic::Ordering::Relaxed);
    let (most, polls) = poller.await.unwrap();
    assert!(polls >= 20, "{polls} polls");
    assert!(
        most <= AXES.len() as f64,
        "the two held {most} leases at once for {} axes",
        AXES.len()
    );

    // Each axis applied by exactly one worker, whole.
    for id in AXES {
        let own = [
            local_samples(&http, &w1.base, id).await,
            local_samples(&http, &w2.base, id).await,
        ];
        assert!(
            own == [total, 0] || own == [0, total],
            "{id}: samples applied by w1, w2: {own:?}"
        );
        println!("{id}: won by {}", if own[0] > 0 { "w1" } else { "w2" });
    }
    let [t1, t2] = [
        metrics_text(&http, &w1.base).await,
        metrics_text(&http, &w2.base).await,
    ];
    let both = |name: &str| {
        metric(&t1, &format!("{name}{{worker=\"w1\"}}"))
            + metric(&t2, &format!("{name}{{worker=\"w2\"}}"))
    };
    let messages = (AXES.len() * batches.len()) as f64;
    assert_eq!(
        both("flexid_cluster_owned_axes"),
        AXES.len() as f64,
        "{t1}\n{t2}"
    );
    assert_eq!(
        both("flexid_cluster_leases_acquired_total"),
        AXES.len() as f64,
        "each lease acquired once: {t1}\n{t2}"
    );
    assert_eq!(both("flexid_cluster_takeovers_total"), 0.0, "{t1}\n{t2}");
    assert_eq!(both("flexid_cluster_leases_lost_total"), 0.0, "{t1}\n{t2}");
    assert_eq!(
        both("flexid_cluster_messages_applied_total"),
        messages,
        "{t1}\n{t2}"
    );
    assert_eq!(
        both("flexid_cluster_messages_duplicate_total"),
        0.0,
        "{t1}\n{t2}"
    );
    drop((w1, w2, nats));
    std::fs::remove_dir_all(&dir).ok();
}

/// A worker SIGKILLed mid-stream and started again with the same name: it takes its lease
/// back at once, restores the axis from the cluster's snapshot and replays the axis's
/// messages from the snapshot's sequence: every sample once.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_worker_killed_mid_stream_comes_back_with_every_sample_once() {
    let Some(Started {
        _one,
        dir,
        nats,
        js,
        ..
    }) = started("nats-kill").await
    else {
        return;
    };
    let db = dir.join("w.db");
    let mut w = worker(&db, &nats.urls, "w");
    let http = reqwest::Client::new();
    let r = http
        .post(format!("{}/v1/axes", w.base))
        .json(&json!({"id": "k", "sample_period_s": 1e-4}))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 201);

    let (samples, truth) = recording(6.0);
    // 3000 a message, a snapshot every 10 000 samples (the default): after seven messages
    // the last snapshot holds 12 000 samples and 9000 more were acknowledged.
    let batches: Vec<&[Sample]> = samples.chunks(3000).collect();
    let (before, after) = batches.split_at(7);
    for b in before {
        js.publish("flexid.samples.k", binary(b).into())
            .await
            .unwrap()
            .await
            .unwrap();
    }
    let url = format!("{}/v1/axes/k/parameters", w.base);
    let doc = until(&http, &url, Duration::from_secs(60), |v| {
        v["samples"].as_u64() == Some(21_000)
    })
    .await;
    assert_eq!(doc["samples"].as_u64(), Some(21_000), "{doc}");
    // The last acknowledgement on its way (it follows the samples).
    tokio::time::sleep(Duration::from_millis(500)).await;
    w.child.kill().unwrap();
    w.child.wait().unwrap();
    // Published while no worker runs: the stream holds them.
    for b in after {
        js.publish("flexid.samples.k", binary(b).into())
            .await
            .unwrap()
            .await
            .unwrap();
    }

    let w = worker(&db, &nats.urls[1..], "w");
    let url = format!("{}/v1/axes/k/parameters", w.base);
    let total = samples.len() as u64;
    let doc = until(&http, &url, Duration::from_secs(60), |v| {
        v["samples"].as_u64() == Some(total)
    })
    .await;
    assert_eq!(
        doc["samples"].as_u64(),
        Some(total),
        "{doc}\n{}",
        w.log_text()
    );
    // The replay began after the snapshot (12 000 samples: four messages) and reached the
    // last message published.
    assert!(
        w.log_has(&["replayed", "\"messages\":16"], Duration::from_secs(1)),
        "{}",
        w.log_text()
    );
    tokio::time::sleep(Duration::from_secs(2)).await;
    let doc = get_json(&http, &url).await;
    assert_eq!(doc["samples"].as_u64(), Some(total), "{doc}");
    let text = metrics_text(&http, &w.base).await;
    // What it applied is what came after the snapshot, each once.
    assert_eq!(
        metric(&text, "flexid_cluster_messages_applied_total{worker=\"w\"}"),
        16.0,
        "{text}"
    );
    assert_eq!(
        metric(
            &text,
            "flexid_cluster_messages_duplicate_total{worker=\"w\"}"
        ),
        0.0,
        "{text}"
    );
    // Its own lease, from before the kill: taken back, not taken over.
    assert_eq!(
        metric(&text, "flexid_cluster_takeovers_total{worker=\"w\"}"),
        0.0,
        "{text}"
    );
    let fn_true = truth.wn_rad_s / std::f64::consts::TAU;
    let fn_ekf = doc["ekf"]["fn_hz"].as_f64().unwrap();
    assert!(
        (fn_ekf / fn_true - 1.0).abs() < 0.02,
        "EKF {fn_ekf} Hz, plant {fn_true} Hz: {doc}"
    );
    drop((w, nats));
    std::fs::remove_dir_all(&dir).ok();
}

/// The worker named in the lease of `axis` (none: free or absent).
async fn lease_holder(leases: &jetstream::kv::Store, axis: &str) -> Option<String> {
    let v = leases.get(axis).await.ok()??;
    let e: Value = serde_json::from_slice(&v).ok()?;
    e["worker"]
        .as_str()
        .filter(|w| !w.is_empty())
        .map(String::from)
}

/// Two workers, six axes, samples published at 10 kHz per axis (one message of 1000 a
/// tenth of a second; five axes through JetStream, one from a device over MQTT): each axis
/// is applied by one worker only, the axes spread over the two. The owner of some is
/// SIGKILLed half-way, a NATS node just before: the other worker takes them over within
/// 10 s (measured, printed), restores them from the cluster's snapshots and replays from
/// there, and in the end every axis holds exactly the samples published, none lost, none
/// twice, with the EKF as accurate as on the axes not moved (issue 16's test).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_dead_worker_s_axes_are_taken_over_with_every_sample_once() {
    let Some(Started {
        _one,
        dir,
        mut nats,
        js,
        ..
    }) = started("nats-failover").await
    else {
        return;
    };
    let http = reqwest::Client::new();
    let mut workers = vec![
        worker(&dir.join("a.db"), &nats.urls[..1], "a"),
        worker(&dir.join("b.db"), &nats.urls[1..], "b"),
    ];
    let names = ["a", "b"];
    let ids: Vec<String> = (0..6).map(|k| format!("f{k}")).collect();
    for id in &ids {
        let r = http
            .post(format!("{}/v1/axes", workers[0].base))
            .json(&json!({"id": id, "sample_period_s": 1e-4}))
            .send()
            .await
            .unwrap();
        assert_eq!(r.status().as_u16(), 201);
    }
    let leases = js.get_key_value("flexid_leases").await.unwrap();
    // Every axis owned, by one or the other, both with some.
    let start = Instant::now();
    let holders = loop {
        let mut h = vec![];
        for id in &ids {
            h.push(lease_holder(&leases, id).await);
        }
        if h.iter().all(Option::is_some) || start.elapsed() > Duration::from_secs(20) {
            break h
                .into_iter()
                .map(Option::unwrap_or_default)
                .collect::<Vec<_>>();
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    };
    for n in names {
        assert!(
            holders.iter().any(|h| h == n),
            "the axes spread over both workers: {holders:?}"
        );
    }
    for (k, n) in names.iter().enumerate() {
        let owned = until_metric(
            &http,
            &workers[k].base,
            &format!("flexid_cluster_owned_axes{{worker=\"{n}\"}}"),
            |v| v == holders.iter().filter(|h| h == n).count() as f64,
        )
        .await;
        assert_eq!(
            owned,
            holders.iter().filter(|h| h == n).count() as f64,
            "{holders:?}"
        );
    }
    println!("leases before the kill: {holders:?}");
    let holders_before = holders.clone();

    // 60 messages of 1000 samples per axis, one per axis every 100 ms: the last axis from
    // a device over MQTT (QoS 1, to node 0), the others through JetStream, each message
    // with a `Nats-Msg-Id` and published again until the stream acknowledges it (a NATS
    // node dies on the way: the stream keeps one copy of a message sent twice).
    let (samples, truth) = recording(6.0);
    let total = samples.len() as u64;
    let batches: Vec<Vec<u8>> = samples.chunks(1000).map(binary).collect();
    let (by_mqtt, by_nats) = ids.split_last().unwrap();
    let mqtt_port = nats.mqtt_port;
    let mut device = Device::connect(mqtt_port, "device-f5").await;
    let publisher = {
        let (js, by_nats, by_mqtt) = (js.clone(), by_nats.to_vec(), by_mqtt.clone());
        tokio::spawn(async move {
            let t0 = Instant::now();
            let (mut republished, mut mqtt_republished) = (0, 0);
            for (k, b) in batches.iter().enumerate() {
                for id in &by_nats {
                    let mut h = async_nats::HeaderMap::new();
                    h.insert("Nats-Msg-Id", format!("{id}-{k}").as_str());
                    let subject = format!("flexid.samples.{id}");
                    loop {
                        let stored = match js
                            .publish_with_headers(subject.clone(), h.clone(), b.clone().into())
                            .await
                        {
                            Ok(ack) => ack.await.is_ok(),
                            Err(_) => false,
                        };
                        if stored {
                            break;
                        }
                        republished += 1;
                        assert!(republished < 100, "JetStream refuses the messages");
                        tokio::time::sleep(Duration::from_millis(200)).await;
                    }
                }
                // A device not acknowledged connects again and sends the message again
                // (at least once: a copy the samples stream got is refused by flexid as
                // not later than the axis's last sample).
                while let Err(e) = device
                    .publish(&format!("flexid/samples/{by_mqtt}"), b)
                    .await
                {
                    println!("MQTT publish of message {k} failed ({e}): connecting again");
                    mqtt_republished += 1;
                    assert!(
                        mqtt_republished < 20,
                        "the MQTT listener refuses the messages"
                    );
                    device = Device::connect(mqtt_port, "device-f5").await;
                }
                let next = t0 + Duration::from_millis(100 * (k as u64 + 1));
                tokio::time::sleep_until(next.into()).await;
            }
            (republished, mqtt_republished)
        })
    };

    // Half-way: each axis applied by its lease holder only; the other worker answers for
    // it with the document the owner published last (at most about a second old), once
    // every owner has published one (within 20 s).
    tokio::time::sleep(Duration::from_secs(3)).await;
    let back = Instant::now();
    'settle: loop {
        let mut steady = true;
        for (id, h) in ids.iter().zip(&holders) {
            for base in workers.iter().map(|w| &w.base) {
                let r = http
                    .get(format!("{base}/v1/axes/{id}/parameters"))
                    .send()
                    .await
                    .unwrap();
                let by = r.headers().get("x-flexid-answered-by").cloned();
                let doc: Value = r.json().await.unwrap_or(Value::Null);
                let own = base == &workers[names.iter().position(|n| n == h).unwrap()].base;
                steady &= doc["samples"].as_u64().is_some_and(|n| n > 0)
                    && (own || by.is_some_and(|b| b == h.as_str()));
            }
        }
        if steady || back.elapsed() > Duration::from_secs(20) {
            break 'settle;
        }
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    for (id, h) in ids.iter().zip(&holders) {
        let mut seen = vec![];
        for (k, n) in names.iter().enumerate() {
            let r = http
                .get(format!("{}/v1/axes/{id}/parameters", workers[k].base))
                .send()
                .await
                .unwrap();
            assert_eq!(r.status().as_u16(), 200);
            let by = r
                .headers()
                .get("x-flexid-answered-by")
                .map(|v| v.to_str().unwrap().to_string());
            let doc: Value = r.json().await.unwrap();
            let applied = doc["samples"].as_u64().unwrap();
            assert!(applied > 0, "{id} on {n}: {doc}");
            if h == n {
                assert_eq!(by, None, "{id} on its owner {n}");
            } else {
                assert_eq!(by.as_deref(), Some(h.as_str()), "{id} on {n}: {doc}");
                assert_eq!(doc["axis"], id.as_str());
            }
            seen.push(applied);
        }
        // Two reads a moment apart, one of a document up to a second old: 10 kHz.
        let spread = seen.iter().max().unwrap() - seen.iter().min().unwrap();
        assert!(spread <= 20_000, "{id}: samples {seen:?}");
        // The other reads on the worker that does not own the axis (and has applied none
        // of it): forwarded to the owner, its answer.
        let other = names.iter().position(|n| n != h).unwrap();
        let base = &workers[other].base;
        assert_eq!(
            local_samples(&http, base, id).await,
            0,
            "{id} on {}",
            names[other]
        );
        for read in ["", "/estimates", "/observer", "/drift", "/history"] {
            let r = http
                .get(format!("{base}/v1/axes/{id}{read}"))
                .send()
                .await
                .unwrap();
            assert_eq!(r.status().as_u16(), 200, "{id}{read}");
            let by = r.headers().get("x-flexid-answered-by").cloned();
            assert_eq!(
                by.as_ref().map(|v| v.to_str().unwrap()),
                Some(h.as_str()),
                "{id}{read} on {}",
                names[other]
            );
            let doc: Value = r.json().await.unwrap();
            match read {
                "" => assert!(doc["samples"].as_u64().unwrap() > 0, "{doc}"),
                "/estimates" => assert!(doc["latest"]["t"].as_f64().unwrap() > 0.0, "{doc}"),
                _ => {}
            }
        }
        if id == &ids[0] {
            // What forwarding costs: the same read asked of the owner and of the other.
            let mut ms = [vec![], vec![]];
            for (j, b) in [
                &workers[names.iter().position(|n| n == h).unwrap()].base,
                base,
            ]
            .into_iter()
            .enumerate()
            {
                for _ in 0..20 {
                    let t = Instant::now();
                    let r = http.get(format!("{b}/v1/axes/{id}/estimates")).send().await;
                    assert_eq!(r.unwrap().status().as_u16(), 200);
                    ms[j].push(t.elapsed().as_secs_f64() * 1e3);
                }
                ms[j].sort_by(f64::total_cmp);
            }
            println!(
                "GET …/estimates of {id}, 20 each, median (max): on its owner {:.2} ms ({:.2}), forwarded from the other worker {:.2} ms ({:.2})",
                ms[0][10], ms[0][19], ms[1][10], ms[1][19]
            );
        }
        // A read the owner's handler refuses comes back as it is.
        let r = http
            .get(format!("{base}/v1/axes/{id}/estimates?limit=oops"))
            .send()
            .await
            .unwrap();
        assert_eq!(r.status().as_u16(), 400, "{id}: a bad query");
    }
    // Then a NATS node dies: not node 0 (the device's MQTT listener and worker a's
    // server), not the samples stream's leader (NATS hands an MQTT message to the samples
    // stream as a plain publish, with no acknowledgement: one that arrives while the
    // stream elects a new leader can be lost; README).
    let mut stream = js.get_stream("FLEXID_SAMPLES").await.unwrap();
    let leader = stream
        .info()
        .await
        .unwrap()
        .cluster
        .clone()
        .and_then(|c| c.leader);
    let node = if leader.as_deref() == Some("n2") {
        1
    } else {
        2
    };
    nats.kill(node);
    // The takeover is measured on a cluster that has got over the loss: the lease bucket
    // and the samples stream answer again with a leader on a live node (an election takes
    // seconds; during one, renewals and takes wait, and the takeover measured both).
    let dead = format!("n{node}");
    let settled = Instant::now();
    for name in ["KV_flexid_leases", "FLEXID_SAMPLES"] {
        loop {
            let info = match js.get_stream(name).await {
                Ok(mut s) => s.info().await.ok().map(|i| i.cluster.clone()),
                Err(_) => None,
            };
            let leader = info.flatten().and_then(|c| c.leader);
            if leader.as_ref().is_some_and(|l| *l != dead) {
                break;
            }
            assert!(
                settled.elapsed() < Duration::from_secs(30),
                "{name} has no live leader 30 s after n{node} died"
            );
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    }
    println!(
        "NATS node n{node} SIGKILLed (the samples stream's leader: {leader:?}); the cluster answered again after {:.2} s",
        settled.elapsed().as_secs_f64()
    );
    // The leases as they stand now: an election longer than the lease's TTL lets a worker
    // take an axis whose owner could not renew (measured: one axis moved during a 10 s
    // election, and was counted as a takeover). Read once every axis is held and each
    // worker's owned-axes gauge agrees with the bucket.
    let steady_since = Instant::now();
    let holders = loop {
        let mut h = vec![];
        for id in &ids {
            h.push(lease_holder(&leases, id).await.unwrap_or_default());
        }
        let mut agree = h.iter().all(|w| !w.is_empty());
        for (k, n) in names.iter().enumerate() {
            let text = metrics_text(&http, &workers[k].base).await;
            let owned = metric(
                &text,
                &format!("flexid_cluster_owned_axes{{worker=\"{n}\"}}"),
            );
            agree &= owned == h.iter().filter(|w| w == n).count() as f64;
        }
        if agree {
            break h;
        }
        assert!(
            steady_since.elapsed() < Duration::from_secs(30),
            "the leases did not settle after the NATS node's loss: {h:?}"
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    };
    if holders != holders_before {
        println!("leases after the NATS node's loss: {holders:?}");
    }
    // The owner of f0 dies.
    let victim = names.iter().position(|n| *n == holders[0]).unwrap();
    let survivor = 1 - victim;
    let takeovers_before = metric(
        &metrics_text(&http, &workers[survivor].base).await,
        &format!(
            "flexid_cluster_takeovers_total{{worker=\"{}\"}}",
            names[survivor]
        ),
    );
    let theirs: Vec<&String> = ids
        .iter()
        .zip(&holders)
        .filter(|(_, h)| *h == names[victim])
        .map(|(id, _)| id)
        .collect();
    workers[victim].child.kill().unwrap();
    let killed = Instant::now();
    workers[victim].child.wait().unwrap();
    // Until it is taken over, a read of its axis on the survivor finds no owner answering:
    // the survivor's own copy, said to be stale.
    let r = http
        .get(format!(
            "{}/v1/axes/{}/estimates",
            workers[survivor].base, theirs[0]
        ))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 200);
    let stale = r.headers().get("x-flexid-stale").cloned();
    let by = r.headers().get("x-flexid-answered-by").cloned();
    assert!(
        by.is_none() && stale.is_some() || killed.elapsed() > Duration::from_secs(3),
        "a dead owner's axis: answered by {by:?}, stale {stale:?}"
    );
    // Every one of its axes held by the survivor within 10 s.
    let took = loop {
        let mut all = true;
        for id in &theirs {
            all &= lease_holder(&leases, id).await.as_deref() == Some(names[survivor]);
        }
        if all || killed.elapsed() > Duration::from_secs(15) {
            break killed.elapsed();
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    };
    println!(
        "takeover: {} axes of worker {} held by worker {} {:.2} s after its SIGKILL",
        theirs.len(),
        names[victim],
        names[survivor],
        took.as_secs_f64()
    );
    assert!(
        took < Duration::from_secs(10),
        "takeover in {took:?}\n{}",
        workers[survivor].log_text()
    );
    let (republished, mqtt_republished) = publisher.await.unwrap();
    println!(
        "published again after no acknowledgement: {republished} JetStream messages, {mqtt_republished} MQTT messages"
    );

    // Every axis on the survivor: exactly what was published, none lost, none twice.
    let w = &workers[survivor];
    for id in &ids {
        let url = format!("{}/v1/axes/{id}/parameters", w.base);
        let doc = until(&http, &url, Duration::from_secs(60), |v| {
            v["samples"].as_u64() == Some(total)
        })
        .await;
        assert_eq!(
            doc["samples"].as_u64(),
            Some(total),
            "{id}: {doc}\n{}",
            w.log_text()
        );
    }
    tokio::time::sleep(Duration::from_secs(2)).await;
    let fn_true = truth.wn_rad_s / std::f64::consts::TAU;
    for id in &ids {
        let doc = get_json(&http, format!("{}/v1/axes/{id}/parameters", w.base)).await;
        assert_eq!(doc["samples"].as_u64(), Some(total), "{id}: {doc}");
        // The count and where it ends: a loss made up by a sample twice would not pass.
        assert_eq!(
            doc["t"].as_f64(),
            samples.last().map(|s| s.t),
            "{id}: {doc}"
        );
        let fn_ekf = doc["ekf"]["fn_hz"].as_f64().unwrap();
        // The estimate continues across the takeover (the EKF resumed from its snapshot's
        // estimate): measured -0.11 % on every axis, taken over or not (-1.79 % on those
        // taken over when the EKF started afresh from the observer's parameters).
        assert!(
            (fn_ekf / fn_true - 1.0).abs() < 0.005,
            "{id}: EKF fn {fn_ekf} Hz, plant {fn_true} Hz"
        );
        println!(
            "{id}: samples {total}, EKF fn {fn_ekf:.3} Hz (plant {fn_true:.3}, {:+.2} %){}",
            (fn_ekf / fn_true - 1.0) * 100.0,
            if theirs.contains(&id) {
                ", taken over"
            } else {
                ""
            }
        );
    }
    let text = metrics_text(&http, &w.base).await;
    let n = names[survivor];
    assert_eq!(
        metric(
            &text,
            &format!("flexid_cluster_owned_axes{{worker=\"{n}\"}}")
        ),
        ids.len() as f64,
        "{text}"
    );
    assert_eq!(
        metric(
            &text,
            &format!("flexid_cluster_takeovers_total{{worker=\"{n}\"}}")
        ),
        takeovers_before + theirs.len() as f64,
        "{text}"
    );
    assert_eq!(
        metric(
            &text,
            &format!("flexid_cluster_consumer_pending{{worker=\"{n}\"}}")
        ),
        0.0,
        "{text}"
    );
    // Every message applied in order: none refused (a replay from a sequence that does
    // not match the restored state would refuse its messages as `time_not_increasing`),
    // every cluster snapshot readable.
    // Only an MQTT message sent again can be refused, as no later than what came before.
    let refused: Vec<&str> = text
        .lines()
        .filter(|l| l.starts_with("flexid_cluster_messages_refused_total{"))
        .collect();
    let again = format!(
        "flexid_cluster_messages_refused_total{{worker=\"{n}\",reason=\"time_not_increasing\"}}"
    );
    assert!(
        refused.is_empty()
            || refused.len() == 1 && metric(&text, &again) <= f64::from(mqtt_republished),
        "{refused:?} with {mqtt_republished} MQTT messages sent again"
    );
    assert_eq!(
        metric(
            &text,
            &format!("flexid_cluster_snapshots_unreadable_total{{worker=\"{n}\"}}")
        ),
        0.0,
        "{text}"
    );
    println!(
        "survivor: {}",
        w.log_text()
            .lines()
            .filter(|l| l.contains("\"replayed\"")
                || l.contains("restored from")
                || l.contains("a new consumer")
                || l.contains("did not arrive"))
            .collect::<Vec<_>>()
            .join("\n")
    );
    drop((workers, nats));
    std::fs::remove_dir_all(&dir).ok();
}

/// The owner of an axis paused (SIGSTOP) past the lease's TTL: the other worker takes the
/// axis over; the paused one, let go on (SIGCONT), applies nothing more of it (at most the
/// message it was in the middle of) and ends up owning nothing, while the new owner ends
/// with every sample once.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_paused_owner_stops_applying_once_another_worker_holds_the_axis() {
    let Some(Started {
        _one,
        dir,
        nats,
        js,
        ..
    }) = started("nats-pause").await
    else {
        return;
    };
    let http = reqwest::Client::new();
    let a = worker(&dir.join("a.db"), &nats.urls[..1], "a");
    let r = http
        .post(format!("{}/v1/axes", a.base))
        .json(&json!({"id": "p", "sample_period_s": 1e-4}))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 201);
    let owned = until_metric(
        &http,
        &a.base,
        "flexid_cluster_owned_axes{worker=\"a\"}",
        |n| n == 1.0,
    )
    .await;
    assert_eq!(owned, 1.0, "{}", a.log_text());
    let b = worker(&dir.join("b.db"), &nats.urls[1..], "b");
    let leases = js.get_key_value("flexid_leases").await.unwrap();

    let (samples, _) = recording(6.0);
    let total = samples.len() as u64;
    let batches: Vec<Vec<u8>> = samples.chunks(1000).map(binary).collect();
    let publisher = {
        let js = js.clone();
        tokio::spawn(async move {
            let t0 = Instant::now();
            for (k, b) in batches.iter().enumerate() {
                js.publish("flexid.samples.p", b.clone().into())
                    .await
                    .unwrap()
                    .await
                    .unwrap();
                let next = t0 + Duration::from_millis(200 * (k as u64 + 1));
                tokio::time::sleep_until(next.into()).await;
            }
        })
    };
    tokio::time::sleep(Duration::from_secs(2)).await;
    let pid = a.child.id().to_string();
    let before = local_samples(&http, &a.base, "p").await;
    assert!(before > 0);
    let signal = |sig: &str| {
        assert!(
            std::process::Command::new("kill")
                .args([sig, &pid])
                .status()
                .unwrap()
                .success()
        )
    };
    signal("-STOP");
    let paused = Instant::now();
    let start = Instant::now();
    while lease_holder(&leases, "p").await.as_deref() != Some("b")
        && start.elapsed() < Duration::from_secs(15)
    {
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let took = paused.elapsed();
    println!(
        "paused owner: axis held by worker b {:.2} s after SIGSTOP",
        took.as_secs_f64()
    );
    assert!(took < Duration::from_secs(10), "{}", b.log_text());
    signal("-CONT");
    // Let go on, the paused worker finds its lease gone: it owns nothing and applies
    // nothing more of the axis while the samples keep coming.
    let owned = until_metric(
        &http,
        &a.base,
        "flexid_cluster_owned_axes{worker=\"a\"}",
        |n| n == 0.0,
    )
    .await;
    assert_eq!(owned, 0.0, "{}", a.log_text());
    // The message whose apply the SIGSTOP froze (its lease checked before the pause)
    // finishes after SIGCONT: a second for it before the count is taken (CI, under load,
    // read the count before it had, and saw it land after).
    tokio::time::sleep(Duration::from_secs(1)).await;
    let resumed = local_samples(&http, &a.base, "p").await;
    assert!(
        resumed <= before + 1000,
        "at most the message in flight: {before} before the pause, {resumed} after\n{}",
        a.log_text()
    );
    tokio::time::sleep(Duration::from_secs(2)).await;
    let later = local_samples(&http, &a.base, "p").await;
    assert_eq!(
        later, resumed,
        "the paused worker applied after losing the lease"
    );
    publisher.await.unwrap();
    let url = format!("{}/v1/axes/p/parameters", b.base);
    let doc = until(&http, &url, Duration::from_secs(60), |v| {
        v["samples"].as_u64() == Some(total)
    })
    .await;
    assert_eq!(
        doc["samples"].as_u64(),
        Some(total),
        "{doc}\n{}",
        b.log_text()
    );
    tokio::time::sleep(Duration::from_secs(2)).await;
    let doc = get_json(&http, &url).await;
    assert_eq!(doc["samples"].as_u64(), Some(total), "{doc}");
    assert_eq!(lease_holder(&leases, "p").await.as_deref(), Some("b"));
    drop((a, b, nats));
    std::fs::remove_dir_all(&dir).ok();
}

/// A NATS server that asks its clients for a token (`--auth`): a worker started without
/// it, or with another, stops at once with a clear error and serves nothing; with
/// `--nats-token` (or `FLEXID_NATS_TOKEN`) it joins, creates the stream (one replica: a
/// single server) and applies what is published.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_worker_joins_a_cluster_that_asks_for_a_token_only_with_it() {
    let _one = ONE_CLUSTER.lock().await;
    if !nats_server_available() {
        return;
    }
    let dir = temp_db("nats-token").parent().unwrap().to_path_buf();
    let port = free_port();
    let url = format!("nats://127.0.0.1:{port}");
    let store = dir.join("js");
    let server = Child(
        std::process::Command::new("nats-server")
            .args(["-a", "127.0.0.1", "-p", &port.to_string(), "-js", "-sd"])
            .arg(&store)
            .args(["--auth", "s3cret-token"])
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .expect("nats-server starts"),
    );
    let client = {
        let start = Instant::now();
        loop {
            let c = async_nats::ConnectOptions::with_token("s3cret-token".into())
                .connect(url.as_str())
                .await;
            match c {
                Ok(c) => break c,
                Err(e) => {
                    assert!(start.elapsed() < Duration::from_secs(30), "{e}");
                    tokio::time::sleep(Duration::from_millis(200)).await;
                }
            }
        }
    };
    // Without the token, and with a wrong one: the worker says why and exits.
    for extra in [vec![], vec!["--nats-token", "wrong"]] {
        let mut args = vec!["--nats", url.as_str(), "--worker", "t"];
        args.extend(extra.iter().copied());
        let out = serve_command(&dir.join("refused.db"), &args)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{extra:?}: {err}");
        assert!(
            err.contains("cannot reach NATS") && err.to_lowercase().contains("authoriz"),
            "{extra:?}: {err}"
        );
    }
    // With it, from the environment.
    let mut command = serve_command(&dir.join("w.db"), &["--nats", &url, "--worker", "t"]);
    command.env("FLEXID_NATS_TOKEN", "s3cret-token");
    let w = spawn_served(command);
    let http = reqwest::Client::new();
    let r = http
        .post(format!("{}/v1/axes", w.base))
        .json(&json!({"id": "tk", "sample_period_s": 1e-4}))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 201);
    let js = jetstream::new(client);
    let info = js
        .get_stream("FLEXID_SAMPLES")
        .await
        .unwrap()
        .info()
        .await
        .unwrap()
        .clone();
    assert_eq!(info.config.num_replicas, 1, "min(3, cluster size)");
    let (samples, _) = recording(1.0);
    for b in samples.chunks(2500) {
        js.publish("flexid.samples.tk", binary(b).into())
            .await
            .unwrap()
            .await
            .unwrap();
    }
    let doc = until(
        &http,
        &format!("{}/v1/axes/tk/parameters", w.base),
        Duration::from_secs(30),
        |v| v["samples"].as_u64() == Some(samples.len() as u64),
    )
    .await;
    assert_eq!(
        doc["samples"].as_u64(),
        Some(samples.len() as u64),
        "{doc}\n{}",
        w.log_text()
    );
    // The token is in no log line.
    assert!(!w.log_text().contains("s3cret-token"), "{}", w.log_text());
    // The server gone, SIGTERM still stops the worker cleanly and soon (its flush waited
    // for a server for ever).
    drop(server);
    let mut w = w;
    let asked = Instant::now();
    let (code, _) = w.terminate(Duration::from_secs(30));
    assert_eq!(code, Some(0), "{}", w.log_text());
    println!(
        "SIGTERM with the NATS server gone: exit 0 after {:.1} s",
        asked.elapsed().as_secs_f64()
    );
    drop(w);
    std::fs::remove_dir_all(&dir).ok();
}

/// A NATS server with TLS, its certificate signed by a CA of the test's own (`openssl`):
/// a worker given the CA (`--nats-ca`) joins over `tls://`; one without it stops at once
/// on the unknown issuer.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_worker_checks_the_server_s_certificate_against_its_ca() {
    let _one = ONE_CLUSTER.lock().await;
    if !nats_server_available() {
        return;
    }
    let dir = temp_db("nats-tls").parent().unwrap().to_path_buf();
    let openssl = |args: &[&str]| {
        let out = std::process::Command::new("openssl")
            .args(args)
            .current_dir(&dir)
            .output()
            .expect("openssl on PATH (apt-get install openssl)");
        assert!(
            out.status.success(),
            "openssl {args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    };
    openssl(&[
        "req",
        "-x509",
        "-newkey",
        "rsa:2048",
        "-nodes",
        "-keyout",
        "ca.key",
        "-out",
        "ca.pem",
        "-days",
        "2",
        "-subj",
        "/CN=flexid test CA",
    ]);
    openssl(&[
        "req",
        "-newkey",
        "rsa:2048",
        "-nodes",
        "-keyout",
        "server.key",
        "-out",
        "server.csr",
        "-subj",
        "/CN=127.0.0.1",
    ]);
    std::fs::write(dir.join("ext"), "subjectAltName=IP:127.0.0.1\n").unwrap();
    openssl(&[
        "x509",
        "-req",
        "-in",
        "server.csr",
        "-CA",
        "ca.pem",
        "-CAkey",
        "ca.key",
        "-CAcreateserial",
        "-out",
        "server.pem",
        "-days",
        "2",
        "-extfile",
        "ext",
    ]);
    let port = free_port();
    let url = format!("tls://127.0.0.1:{port}");
    let _server = Child(
        std::process::Command::new("nats-server")
            .args(["-a", "127.0.0.1", "-p", &port.to_string(), "-js", "-sd"])
            .arg(dir.join("js"))
            .args(["--tls", "--tlscert"])
            .arg(dir.join("server.pem"))
            .arg("--tlskey")
            .arg(dir.join("server.key"))
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .expect("nats-server starts"),
    );
    // The server up: a plain TCP connection is taken.
    let start = Instant::now();
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(
            start.elapsed() < Duration::from_secs(30),
            "nats-server not up"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    let out = serve_command(&dir.join("refused.db"), &["--nats", &url])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{err}");
    assert!(
        err.contains("cannot reach NATS") && err.contains("UnknownIssuer"),
        "{err}"
    );
    let ca = dir.join("ca.pem");
    let w = spawn_served(serve_command(
        &dir.join("w.db"),
        &["--nats", &url, "--nats-ca", ca.to_str().unwrap()],
    ));
    let http = reqwest::Client::new();
    let r = http
        .post(format!("{}/v1/axes", w.base))
        .json(&json!({"id": "tls1", "sample_period_s": 1e-4}))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 201, "{}", w.log_text());
    drop(w);
    std::fs::remove_dir_all(&dir).ok();
}
