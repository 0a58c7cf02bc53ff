//! The live page: served open, its data behind the token; and, in a real headless Chromium
//! driven over the DevTools protocol, a token typed in, a simulated axis started from the
//! page's button, the fn_hz chart filling and the observer version rising, a screenshot.
//!
//! The browser part needs Debian's `chromium` (`.ci/run` installs it and sets
//! `FLEXID_BROWSER_TEST=1`, which makes a missing browser a failure; without the variable a
//! machine without Chromium skips that part and says so).

use base64::Engine;
mod common;

use common::Server;
use flexid::service::Limits;
use futures_util::{SinkExt, StreamExt};
use serde_json::{Value, json};
use std::io::{BufRead, BufReader};
use std::time::{Duration, Instant};
use tokio_tungstenite::tungstenite::Message;

const TOKEN: &str = "page-test-token";

async fn start_server() -> Server {
    Server::start(None, Limits::default(), Some(TOKEN)).await
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_page_is_served_open_and_its_data_needs_the_token() {
    let server = start_server().await;
    let base = server.base.clone();
    let client = reqwest::Client::new();
    let page = client.get(format!("{base}/")).send().await.unwrap();
    assert_eq!(page.status().as_u16(), 200);
    assert!(
        page.headers()["content-type"]
            .to_str()
            .unwrap()
            .starts_with("text/html")
    );
    let html = page.text().await.unwrap();
    for asset in [
        "/assets/uPlot.iife.min.js",
        "/assets/app.js",
        "/assets/app.css",
        "/assets/uPlot.min.css",
    ] {
        assert!(html.contains(asset), "{asset}");
        let r = client.get(format!("{base}{asset}")).send().await.unwrap();
        assert_eq!(r.status().as_u16(), 200, "{asset}");
        assert!(r.bytes().await.unwrap().len() > 500, "{asset}");
    }
    let missing = client
        .get(format!("{base}/assets/nope.js"))
        .send()
        .await
        .unwrap();
    assert_eq!(missing.status().as_u16(), 404);
    // Nothing of the data without the token.
    for path in ["/v1/axes", "/metrics"] {
        let r = client.get(format!("{base}{path}")).send().await.unwrap();
        assert_eq!(r.status().as_u16(), 401, "{path}");
    }
}

fn chromium() -> Option<std::path::PathBuf> {
    [
        "/usr/bin/chromium",
        "/usr/bin/chromium-browser",
        "/usr/bin/google-chrome",
    ]
    .iter()
    .map(std::path::PathBuf::from)
    .find(|p| p.exists())
}

/// A page of a headless Chromium, driven over the DevTools protocol.
struct Browser {
    child: std::process::Child,
    ws: tokio_tungstenite::WebSocketStream<
        tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>,
    >,
    id: u64,
    _profile: tempdir::Dir,
}

mod tempdir {
    /// A directory removed when dropped.
    pub struct Dir(pub std::path::PathBuf);
    impl Drop for Dir {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
}

impl Drop for Browser {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl Browser {
    async fn launch(exe: &std::path::Path) -> Self {
        let profile = std::env::temp_dir().join(format!("flexid-chromium-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&profile);
        let mut child = std::process::Command::new(exe)
            .args([
                "--headless=new",
                "--no-sandbox",
                "--disable-gpu",
                "--disable-dev-shm-usage",
                "--no-first-run",
                "--remote-debugging-port=0",
                "--window-size=1400,1800",
            ])
            .arg(format!("--user-data-dir={}", profile.display()))
            .arg("about:blank")
            .stderr(std::process::Stdio::piped())
            .stdout(std::process::Stdio::null())
            .spawn()
            .expect("start chromium");
        let mut lines = BufReader::new(child.stderr.take().unwrap()).lines();
        let browser_ws = loop {
            let line = lines.next().expect("chromium exited").unwrap();
            if let Some(url) = line.split("DevTools listening on ").nth(1) {
                break url.trim().to_string();
            }
        };
        std::thread::spawn(move || for _ in lines {});
        let port = browser_ws
            .split(':')
            .nth(2)
            .unwrap()
            .split('/')
            .next()
            .unwrap()
            .to_string();
        let list: Value = reqwest::get(format!("http://127.0.0.1:{port}/json/list"))
            .await
            .unwrap()
            .json()
            .await
            .unwrap();
        let page = list
            .as_array()
            .unwrap()
            .iter()
            .find(|t| t["type"] == "page")
            .expect("a page target")["webSocketDebuggerUrl"]
            .as_str()
            .unwrap()
            .to_string();
        let (ws, _) = tokio_tungstenite::connect_async(&page).await.unwrap();
        Self {
            child,
            ws,
            id: 0,
            _profile: tempdir::Dir(profile),
        }
    }

    async fn call(&mut self, method: &str, params: Value) -> Value {
        self.id += 1;
        let id = self.id;
        let msg = json!({"id": id, "method": method, "params": params}).to_string();
        self.ws.send(Message::Text(msg.into())).await.unwrap();
        loop {
            let m = self.ws.next().await.expect("devtools closed").unwrap();
            let Ok(text) = m.to_text() else { continue };
            let v: Value = serde_json::from_str(text).unwrap();
            if v["id"] == id {
                assert!(v["error"].is_null(), "{method}: {v}");
                return v["result"].clone();
            }
        }
    }

    async fn eval(&mut self, expression: &str) -> Value {
        let r = self
            .call(
                "Runtime.evaluate",
                json!({"expression": expression, "returnByValue": true, "awaitPromise": true}),
            )
            .await;
        assert!(r["exceptionDetails"].is_null(), "{expression}: {r}");
        r["result"]["value"].clone()
    }

    /// A PNG of the whole page.
    async fn screenshot(&mut self) -> Vec<u8> {
        let shot = self
            .call(
                "Page.captureScreenshot",
                json!({"format": "png", "captureBeyondViewport": true}),
            )
            .await;
        base64::engine::general_purpose::STANDARD
            .decode(shot["data"].as_str().unwrap())
            .unwrap()
    }

    /// Waits until `expression` is true (or panics after `limit`).
    async fn wait_for(&mut self, expression: &str, limit: Duration) {
        let start = Instant::now();
        while self.eval(expression).await != json!(true) {
            assert!(
                start.elapsed() < limit,
                "timed out waiting for {expression}"
            );
            tokio::time::sleep(Duration::from_millis(250)).await;
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn in_a_headless_browser_the_page_asks_for_the_token_starts_a_simulation_and_plots_it() {
    let required = std::env::var("FLEXID_BROWSER_TEST").is_ok_and(|v| v == "1");
    let Some(exe) = chromium() else {
        assert!(
            !required,
            "FLEXID_BROWSER_TEST=1 but no Chromium at /usr/bin/chromium"
        );
        println!("SKIPPED: no Chromium here (install Debian's chromium, or run .ci/run)");
        return;
    };
    let server = start_server().await;
    let base = server.base.clone();
    let mut b = Browser::launch(&exe).await;
    b.call("Page.enable", json!({})).await;
    b.call(
        "Emulation.setDeviceMetricsOverride",
        json!({"width": 1400, "height": 1800, "deviceScaleFactor": 1, "mobile": false}),
    )
    .await;
    b.call("Page.navigate", json!({"url": format!("{base}/")}))
        .await;
    let long = Duration::from_secs(60);
    // The page asks for the token before it shows anything.
    b.wait_for(
        "!!document.getElementById('token-box') && !document.getElementById('token-box').hidden",
        long,
    )
    .await;
    assert_eq!(
        b.eval("document.getElementById('app').hidden").await,
        json!(true)
    );
    b.eval(&format!(
        "document.getElementById('token').value = '{TOKEN}'; document.getElementById('token-use').click(); true"
    ))
    .await;
    b.wait_for("!document.getElementById('app').hidden", long)
        .await;
    // Start a simulated traverse from the page's button.
    b.eval("document.getElementById('scenario').value = 'traverse'; document.getElementById('start-sim').click(); true")
        .await;
    b.wait_for("typeof window.flexid.axis() === 'string' && window.flexid.axis().startsWith('sim-traverse')", long)
        .await;
    b.wait_for("window.flexid.points('fn_hz') >= 3", long).await;
    let first = b.eval("window.flexid.version()").await.as_u64().unwrap();
    b.wait_for(&format!("window.flexid.version() > {first}"), long)
        .await;
    b.wait_for("window.flexid.points('fn_hz') >= 8", long).await;
    let points = b.eval("window.flexid.points('fn_hz')").await;
    let version = b.eval("window.flexid.version()").await;
    let rows = b
        .eval("document.querySelectorAll('#axes tbody tr').length")
        .await;
    let fn_text = b
        .eval("document.getElementById('obs-fn').textContent")
        .await;
    println!(
        "page: {points} fn_hz points, observer version {first} -> {version}, {rows} axis row(s), observer fn {fn_text} Hz"
    );
    assert!(rows.as_u64().unwrap() >= 1);
    let png = b.screenshot().await;
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    assert!(
        png.len() > 20_000,
        "a screenshot with something in it: {} bytes",
        png.len()
    );
    let out = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("page-e2e.png");
    std::fs::write(&out, &png).unwrap();
    println!("screenshot: {}", out.display());
}

/// Not a check: a screenshot of a running service's page, for people to look at.
/// `FLEXID_PAGE_URL=http://127.0.0.1:8080/ FLEXID_SCREENSHOT=page.png cargo test --test page -- --ignored screenshot`
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore]
async fn screenshot_of_a_running_service() {
    let url = std::env::var("FLEXID_PAGE_URL").expect("FLEXID_PAGE_URL");
    let out = std::env::var("FLEXID_SCREENSHOT").expect("FLEXID_SCREENSHOT");
    let mut b = Browser::launch(&chromium().expect("chromium")).await;
    b.call(
        "Emulation.setDeviceMetricsOverride",
        json!({"width": 1400, "height": 1750, "deviceScaleFactor": 1, "mobile": false}),
    )
    .await;
    b.call("Page.navigate", json!({"url": url})).await;
    tokio::time::sleep(Duration::from_secs(8)).await;
    let png = b.screenshot().await;
    std::fs::write(out, png).unwrap();
}
