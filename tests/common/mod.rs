//! What the service's test files share: a server in this process or the real binary,
//! simulated samples in each body format, and requests.
#![allow(dead_code)] // each test file uses a part

pub mod ident;
pub mod openapi;

use flexid::Sample;
use flexid::service::{AppState, Limits, serve};
use flexid::sim::{Simulator, builtin};
use serde_json::Value;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::Mutex;
use std::time::Duration;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::sync::oneshot;

/// A service in this process on 127.0.0.1:0.
pub struct Server {
    pub base: String,
    pub addr: std::net::SocketAddr,
    pub state: Arc<AppState>,
    stop: Option<oneshot::Sender<()>>,
    task: tokio::task::JoinHandle<()>,
}

impl Server {
    /// With a store at `db` (in memory without), `limits` and `token`.
    pub async fn start(db: Option<&Path>, limits: Limits, token: Option<&str>) -> Self {
        let (db, token) = (db.map(Path::to_path_buf), token.map(str::to_string));
        let state =
            tokio::task::spawn_blocking(move || AppState::open_with(db.as_deref(), limits, token))
                .await
                .unwrap()
                .unwrap();
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = listener.local_addr().unwrap();
        let (tx, rx) = oneshot::channel();
        let served = state.clone();
        let task = tokio::spawn(async move {
            serve(listener, served, async {
                let _ = rx.await;
            })
            .await
            .unwrap();
        });
        Self {
            base: format!("http://{addr}"),
            addr,
            state,
            stop: Some(tx),
            task,
        }
    }

    /// With a store at `db`, the default limits, no token.
    pub async fn open(db: &Path) -> Self {
        Self::start(Some(db), Limits::default(), None).await
    }

    /// Shuts down as on SIGTERM and waits for it.
    pub async fn stop(mut self) {
        let _ = self.stop.take().unwrap().send(());
        self.task.await.unwrap();
    }
}

/// A fresh directory for a test's database.
pub fn temp_db(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("flexid-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir.join("flexid.db")
}

/// `duration` s of the built-in traverse: the samples and the truth at the last one.
pub fn traverse_with_truth(duration: f64) -> (Vec<Sample>, flexid::sim::Truth) {
    let s = flexid::sim::Scenario {
        duration_s: duration,
        ..builtin::by_name("traverse").unwrap()
    };
    let records: Vec<_> = Simulator::new(&s).unwrap().collect();
    let truth = records.last().unwrap().truth;
    (records.iter().map(|r| r.sample).collect(), truth)
}

/// `duration` s of the built-in traverse.
pub fn traverse(duration: f64) -> Vec<Sample> {
    traverse_with_truth(duration).0
}

/// A CSV body, columns in another order than the exchange format's (any order is valid).
pub fn csv(samples: &[Sample]) -> String {
    let mut out = String::from("f,t,u,ddy\n");
    for s in samples {
        out += &format!("{},{},{},{}\n", s.f, s.t, s.u, s.ddy.unwrap());
    }
    out
}

/// An NDJSON body.
pub fn ndjson(samples: &[Sample]) -> String {
    samples
        .iter()
        .map(|s| serde_json::json!({"t": s.t, "u": s.u, "f": s.f, "ddy": s.ddy}).to_string() + "\n")
        .collect()
}

/// A packed little-endian f64 body, fields `t,u,f,ddy`.
pub fn binary(samples: &[Sample]) -> Vec<u8> {
    samples
        .iter()
        .flat_map(|s| [s.t, s.u, s.f, s.ddy.unwrap()])
        .flat_map(f64::to_le_bytes)
        .collect()
}

/// Posts `body`; the status and the JSON answer (null when it is not JSON).
pub async fn post(
    client: &reqwest::Client,
    url: &str,
    ct: &str,
    body: impl Into<reqwest::Body>,
) -> (u16, Value) {
    let r = client
        .post(url)
        .header("content-type", ct)
        .body(body)
        .send()
        .await
        .unwrap();
    let status = r.status().as_u16();
    (status, r.json().await.unwrap_or(Value::Null))
}

/// Creates an axis from `body`; the status.
pub async fn create_axis(
    client: &reqwest::Client,
    base: &str,
    body: &Value,
    token: Option<&str>,
) -> u16 {
    let mut r = client.post(format!("{base}/v1/axes")).json(body);
    if let Some(t) = token {
        r = r.bearer_auth(t);
    }
    r.send().await.unwrap().status().as_u16()
}

/// A server process, killed when dropped (a failing test leaves no orphan behind).
pub struct Child(pub std::process::Child);

impl Child {
    pub fn id(&self) -> u32 {
        self.0.id()
    }

    /// SIGKILL.
    pub fn kill(&mut self) -> std::io::Result<()> {
        self.0.kill()
    }

    pub fn wait(&mut self) -> std::io::Result<std::process::ExitStatus> {
        self.0.wait()
    }

    pub fn try_wait(&mut self) -> std::io::Result<Option<std::process::ExitStatus>> {
        self.0.try_wait()
    }
}

impl Drop for Child {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Starts the real binary (`flexid serve` on an ephemeral port, store at `db`, `extra`
/// flags); the child and its base URL.
pub fn spawn_binary(db: &Path, extra: &[&str]) -> (Child, String) {
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_flexid"))
        .args(["serve", "--bind", "127.0.0.1:0", "--log-json", "--db"])
        .arg(db)
        .args(extra)
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let mut lines = BufReader::new(child.stderr.take().unwrap()).lines();
    let address = loop {
        let line = lines.next().expect("server exited").unwrap();
        let v: Value = serde_json::from_str(&line).unwrap_or(Value::Null);
        if let Some(a) = v["fields"]["address"].as_str() {
            break a.to_string();
        }
    };
    // Keep draining stderr so that the server never blocks on it.
    std::thread::spawn(move || for _ in lines {});
    (Child(child), format!("http://{address}"))
}

/// GETs `url` and parses the JSON answer.
pub async fn get_json(client: &reqwest::Client, url: impl reqwest::IntoUrl) -> Value {
    client.get(url).send().await.unwrap().json().await.unwrap()
}

/// A request whose chunked body the test writes piece by piece over a raw socket.
pub struct RawStream {
    pub socket: tokio::net::TcpStream,
}

impl RawStream {
    pub async fn open(addr: std::net::SocketAddr, path: &str, ct: &str) -> Self {
        let mut socket = tokio::net::TcpStream::connect(addr).await.unwrap();
        let head = format!(
            "POST {path} HTTP/1.1\r\nHost: {addr}\r\nContent-Type: {ct}\r\nTransfer-Encoding: chunked\r\nConnection: close\r\n\r\n"
        );
        socket.write_all(head.as_bytes()).await.unwrap();
        Self { socket }
    }

    pub async fn send(&mut self, data: &[u8]) -> bool {
        let mut chunk = format!("{:x}\r\n", data.len()).into_bytes();
        chunk.extend_from_slice(data);
        chunk.extend_from_slice(b"\r\n");
        self.socket.write_all(&chunk).await.is_ok()
    }

    /// Ends the body (unless `end` is false) and reads the answer: status and JSON body.
    pub async fn answer(mut self, end: bool) -> (u16, Value) {
        if end {
            let _ = self.socket.write_all(b"0\r\n\r\n").await;
        }
        let mut raw = Vec::new();
        let _ =
            tokio::time::timeout(Duration::from_secs(20), self.socket.read_to_end(&mut raw)).await;
        let text = String::from_utf8_lossy(&raw);
        let status = text
            .split_whitespace()
            .nth(1)
            .and_then(|s| s.parse().ok())
            .unwrap_or(0);
        let body = text.split("\r\n\r\n").nth(1).unwrap_or("");
        // The body may itself be chunked: take the JSON object in it.
        let json = body
            .find('{')
            .and_then(|a| body.rfind('}').map(|b| &body[a..=b]))
            .and_then(|j| serde_json::from_str(j).ok())
            .unwrap_or(Value::Null);
        (status, json)
    }
}

/// A server process started from `command` (which ends in `flexid serve … --log-json`),
/// its log lines kept.
pub struct Served {
    pub child: Child,
    pub base: String,
    pub addr: std::net::SocketAddr,
    pub log: Arc<Mutex<Vec<String>>>,
}

impl Served {
    /// The log so far, one string.
    pub fn log_text(&self) -> String {
        self.log.lock().unwrap().join("\n")
    }

    /// Whether the log has a line containing each of `needles` within `within` (the log
    /// is read by a thread of its own: a line may come a little after the answer).
    pub fn log_has(&self, needles: &[&str], within: Duration) -> bool {
        let start = std::time::Instant::now();
        loop {
            let text = self.log_text();
            if needles.iter().all(|n| text.contains(n)) {
                return true;
            }
            if start.elapsed() > within {
                return false;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    /// Sends SIGTERM and waits at most `within` for the exit; the exit code and how long
    /// it took.
    pub fn terminate(&mut self, within: Duration) -> (Option<i32>, Duration) {
        let pid = self.child.id().to_string();
        assert!(
            std::process::Command::new("kill")
                .args(["-TERM", &pid])
                .status()
                .unwrap()
                .success()
        );
        let start = std::time::Instant::now();
        loop {
            if let Some(s) = self.child.try_wait().unwrap() {
                return (s.code(), start.elapsed());
            }
            assert!(
                start.elapsed() < within,
                "did not exit within {within:?} of SIGTERM; log:\n{}",
                self.log_text()
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

/// `flexid serve --bind 127.0.0.1:0 --log-json --db DB EXTRA…` as a command.
pub fn serve_command(db: &Path, extra: &[&str]) -> std::process::Command {
    let mut c = std::process::Command::new(env!("CARGO_BIN_EXE_flexid"));
    c.args(["serve", "--bind", "127.0.0.1:0", "--log-json", "--db"])
        .arg(db)
        .args(extra);
    c
}

/// Starts `command` (a `flexid serve … --log-json`, perhaps behind `prlimit` or a shell)
/// and waits for its address; every log line is kept.
pub fn spawn_served(mut command: std::process::Command) -> Served {
    let mut child = command
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let mut lines = BufReader::new(child.stderr.take().unwrap()).lines();
    let log = Arc::new(Mutex::new(Vec::new()));
    let address = loop {
        let Some(line) = lines.next() else {
            panic!("server exited: {}", log.lock().unwrap().join("\n"));
        };
        let line = line.unwrap();
        let v: Value = serde_json::from_str(&line).unwrap_or(Value::Null);
        log.lock().unwrap().push(line);
        if let Some(a) = v["fields"]["address"].as_str() {
            break a.to_string();
        }
    };
    let kept = log.clone();
    std::thread::spawn(move || {
        for line in lines.map_while(Result::ok) {
            kept.lock().unwrap().push(line);
        }
    });
    Served {
        child: Child(child),
        base: format!("http://{address}"),
        addr: address.parse().unwrap(),
        log,
    }
}
