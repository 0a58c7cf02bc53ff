//! The live page: served open, its data behind the token; and, in a real headless Chromium
//! driven over the DevTools protocol, a token typed in, a simulated axis started from the
//! page's button, the fn_hz chart filling and the observer version rising, a screenshot.
//!
//! The browser part needs Debian's `chromium` (`.ci/run` installs it and sets
//! `FLEXID_BROWSER_TEST=1`, which makes a missing browser a failure; without the variable a
//! machine without Chromium skips that part and says so).

use crate::common;
use base64::Engine;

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

/// The browser: the first of Debian's and Ubuntu's names on the `PATH` (what `.ci/run`
/// checks with `command -v chromium`), else at their usual paths.
fn chromium() -> Option<std::path::PathBuf> {
    const NAMES: [&str; 3] = ["chromium", "chromium-browser", "google-chrome"];
    let path = std::env::var_os("PATH").unwrap_or_default();
    let on_path = std::env::split_paths(&path)
        .flat_map(|dir| NAMES.iter().map(move |n| dir.join(n)))
        .find(|p| p.is_file());
    on_path.or_else(|| {
        NAMES
            .iter()
            .map(|n| std::path::Path::new("/usr/bin").join(n))
            .find(|p| p.is_file())
    })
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
        // One profile per browser: two tests of this file run at once.
        static BROWSERS: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
        let n = BROWSERS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let profile =
            std::env::temp_dir().join(format!("flexid-chromium-{}-{n}", std::process::id()));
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

/// Runs a simulated `scenario` for `duration_s` of simulated time at `speed` into a new axis
/// `id` and waits until it has streamed it all.
async fn simulate(
    client: &reqwest::Client,
    base: &str,
    id: &str,
    scenario: &str,
    duration_s: f64,
    speed: f64,
) {
    let r = client
        .post(format!("{base}/v1/axes"))
        .bearer_auth(TOKEN)
        .json(&json!({"id": id, "sample_period_s": 1e-4}))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 201, "{}", r.text().await.unwrap());
    let r = client
        .post(format!("{base}/v1/axes/{id}/simulate"))
        .bearer_auth(TOKEN)
        .json(&json!({"scenario": scenario, "speed": speed, "duration_s": duration_s}))
        .send()
        .await
        .unwrap();
    assert!(r.status().is_success(), "{}", r.text().await.unwrap());
    let want = (duration_s / 1e-4).round() as u64;
    let start = Instant::now();
    loop {
        let a: Value = get(client, &format!("{base}/v1/axes/{id}")).await;
        if a["samples"].as_u64().unwrap() >= want {
            break;
        }
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "simulation stalled: {a}"
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

async fn get(client: &reqwest::Client, url: &str) -> Value {
    let r = client.get(url).bearer_auth(TOKEN).send().await.unwrap();
    assert_eq!(r.status().as_u16(), 200, "{url}");
    r.json().await.unwrap()
}

/// Creates axis `id` (with `identifiers`) and posts `samples` to it as packed f64.
async fn post_measured(
    client: &reqwest::Client,
    base: &str,
    id: &str,
    identifiers: Value,
    samples: &[flexid::sample::Sample],
) {
    let r = client
        .post(format!("{base}/v1/axes"))
        .bearer_auth(TOKEN)
        .json(&json!({"id": id, "sample_period_s": 1e-4, "identifiers": identifiers}))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 201);
    let r = client
        .post(format!("{base}/v1/axes/{id}/samples"))
        .bearer_auth(TOKEN)
        .header("content-type", "application/octet-stream")
        .body(common::binary(samples))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 200, "{}", r.text().await.unwrap());
}

/// Issue 15: the page's backfill had the active identifier alone. Its history route
/// (`/v1/axes/{id}/history`, in the API document) holds every identifier and the simulated
/// truth, one point per second of sample time, behind the token, and pages like the other
/// histories.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_page_history_holds_every_identifier_and_the_truth() {
    let server = start_server().await;
    let base = server.base.clone();
    let client = reqwest::Client::new();
    simulate(&client, &base, "sim", "traverse", 6.0, 20.0).await;
    let url = format!("{base}/v1/axes/sim/history");
    assert_eq!(
        client.get(&url).send().await.unwrap().status().as_u16(),
        401
    );
    let h = get(&client, &url).await;
    let points = h["points"].as_array().unwrap();
    // 6 s of samples, a point once a second of them: the first after the first chunk.
    assert!((5..=7).contains(&points.len()), "{} points", points.len());
    let mut last_t = f64::NEG_INFINITY;
    for p in points {
        let t = p["t"].as_f64().unwrap();
        assert!(
            t >= last_t + 1.0 - 1e-9,
            "points {last_t} -> {t}: under 1 s apart"
        );
        last_t = t;
        for id in ["ekf", "rls"] {
            let e = &p[id];
            assert!(flexid_status(e["status"].as_str().unwrap()), "{p}");
            assert!(
                e["fn_hz"].as_f64().unwrap() > 0.0 && e["std"]["wn_rad_s"].as_f64().unwrap() > 0.0,
                "{p}"
            );
        }
        // The traverse's simulated resonance stays within 27-45 Hz; M1 is 50 kg throughout.
        let truth = &p["truth"];
        let fn_hz = truth["fn_hz"].as_f64().unwrap();
        assert!(
            (26.5..=45.5).contains(&fn_hz) && truth["m1_kg"] == json!(50.0),
            "{p}"
        );
        assert!(p["u_m"].as_f64().unwrap().is_finite());
    }
    assert!(
        last_t > 5.0,
        "the newest point is the end of the run: {last_t}"
    );
    // Paged: after a time, the newest N; a limit out of range is refused.
    let second = points[1]["t"].as_f64().unwrap();
    let after = get(&client, &format!("{url}?since={second}")).await;
    assert_eq!(after["points"].as_array().unwrap().len(), points.len() - 2);
    assert!(after["points"][0]["t"].as_f64().unwrap() > second);
    let newest = get(&client, &format!("{url}?limit=2")).await;
    assert_eq!(
        newest["points"].as_array().unwrap().as_slice(),
        &points[points.len() - 2..]
    );
    let r = client
        .get(format!("{url}?limit=0"))
        .bearer_auth(TOKEN)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 400);
    // A measured (posted) axis has no truth; an EKF-only one no RLS.
    post_measured(
        &client,
        &base,
        "posted",
        json!(["ekf"]),
        &common::traverse(3.0),
    )
    .await;
    let h = get(&client, &format!("{base}/v1/axes/posted/history")).await;
    let points = h["points"].as_array().unwrap();
    assert!(points.len() >= 2, "{h}");
    for p in points {
        assert!(
            p["truth"].is_null() && p["rls"].is_null() && p["ekf"].is_object(),
            "{p}"
        );
    }
    let r = client
        .get(format!("{base}/v1/axes/nope/history"))
        .bearer_auth(TOKEN)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 404);
    assert_eq!(r.json::<Value>().await.unwrap()["error"], "not_found");
}

fn flexid_status(s: &str) -> bool {
    [
        "converging",
        "converged",
        "insufficient_excitation",
        "diverged",
        "disturbed",
    ]
    .contains(&s)
}

/// Issue 15, in the browser: a page opened on a running simulated axis draws the EKF, the
/// RLS and the truth from before it opened; a legend lists only what a chart draws; the
/// table and the badge say the same full status word; the figure-5 table is said in words.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn in_a_headless_browser_the_page_backfills_every_series_and_explains_itself() {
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
    let client = reqwest::Client::new();
    // Ids in this order: the page selects the first axis, "a-sim".
    simulate(&client, &base, "a-sim", "traverse", 8.0, 20.0).await;
    post_measured(
        &client,
        &base,
        "b-measured",
        json!(["ekf"]),
        &common::traverse(3.0),
    )
    .await;
    let mut b = Browser::launch(&exe).await;
    b.call("Page.enable", json!({})).await;
    b.call("Page.navigate", json!({"url": format!("{base}/")}))
        .await;
    let long = Duration::from_secs(60);
    b.wait_for(
        "!!document.getElementById('token') && !document.getElementById('token-box').hidden",
        long,
    )
    .await;
    b.eval(&format!(
        "document.getElementById('token').value = '{TOKEN}'; document.getElementById('token-use').click(); true"
    ))
    .await;
    b.wait_for(
        "window.flexid.axis() === 'a-sim' && window.flexid.backfilled() > 0",
        long,
    )
    .await;
    // The simulation is over: everything drawn came from the backfill, from t < 1 s on.
    for which in ["ekf", "rls", "truth"] {
        let n = b
            .eval(&format!("window.flexid.points('fn_hz', '{which}')"))
            .await;
        let first = b
            .eval(&format!("window.flexid.firstT('fn_hz', '{which}')"))
            .await;
        println!("a-sim {which}: {n} points from t = {first} s");
        assert!(n.as_u64().unwrap() >= 7, "{which}: {n} points");
        assert!(first.as_f64().unwrap() < 1.0, "{which} from t = {first}");
    }
    let legend = b.eval("window.flexid.legend('fn_hz')").await;
    assert_eq!(
        legend,
        json!(["EKF (band: ±2σ)", "RLS (band: ±2σ)", "truth (simulated)"]),
        "{legend}"
    );
    // The resonance map's truth comes from the backfill too (the slide positions it holds).
    b.wait_for(
        "window.flexid.legend('map').includes('truth (simulated)')",
        long,
    )
    .await;
    // The same status word in the table and the badge.
    let same = "(() => { const row = document.querySelector('#axes tbody tr[data-axis=\"a-sim\"]'); \
        const badge = document.getElementById('axis-status').textContent; \
        return row.children[1].textContent + ' | ' + badge; })()";
    b.wait_for(
        "document.getElementById('axis-status').textContent.includes(': ')",
        long,
    )
    .await;
    let both = b.eval(same).await;
    let both = both.as_str().unwrap();
    let (table, badge) = both.split_once(" | ").unwrap();
    println!("a-sim status: table '{table}', badge '{badge}'");
    assert!(flexid_status(table), "{both}");
    assert!(badge.ends_with(&format!(": {table}")), "{both}");
    // The figure-5 table in words (8 s of the traverse carry the simulated TCP position).
    b.wait_for(
        "document.querySelectorAll('#sens-explain li').length > 0",
        long,
    )
    .await;
    let note = b
        .eval("document.getElementById('sens-note').textContent")
        .await;
    let words = b
        .eval("document.getElementById('sens-explain').textContent")
        .await;
    println!("sensitivity: {note}\n  {words}");
    let note = note.as_str().unwrap();
    assert!(
        note.contains("simulator's TCP position (simulated, not measured)"),
        "{note}"
    );
    assert!(!note.contains("smaller is worse"), "{note}");
    let words = words.as_str().unwrap();
    assert!(
        words.contains("looks off") || words.contains("No parameter looks off"),
        "{words}"
    );
    // The words for a known table: wn +5 % halves... 1.58 means the identified wn is low.
    let said = b
        .eval(
            "window.flexid.explainSensitivity({kind: 'ratio', samples: 5000, errors: [-0.1, -0.05, 0.05, 0.1], rows: [\
               {parameter: 'wn', values: [0.40, 0.70, 1.58, 1.20]},\
               {parameter: 'xi', values: [0.99, 1.00, 1.01, 0.99]},\
               {parameter: 'm1', values: [0.50, 0.80, 0.85, null]},\
               {parameter: 'm2', values: [0.60, 0.90, 0.90, 0.60]}]}, false).join('\\n')",
        )
        .await;
    let said = said.as_str().unwrap();
    println!("{said}");
    assert!(
        said.contains("wn looks off: with wn +5 % the TCP error falls to 63 %"),
        "{said}"
    );
    assert!(
        said.contains("identified wn is probably too low, by about 5 %"),
        "{said}"
    );
    assert!(
        !said.contains("ξ looks off") && !said.contains("M1 looks off"),
        "{said}"
    );
    assert!(
        said.contains("most sensitive to wn: wn −10 % makes its error 2.5 times larger"),
        "{said}"
    );
    let said = b
        .eval(
            "window.flexid.explainSensitivity({kind: 'ratio', samples: 5000, errors: [-0.1, 0.1], rows: [\
               {parameter: 'wn', values: [0.5, 1.2]}]}, false).join('\\n')",
        )
        .await;
    assert!(
        said.as_str()
            .unwrap()
            .contains("too low, by 10 % or more (the largest change tried)"),
        "{said}"
    );
    let said = b
        .eval(
            "window.flexid.explainSensitivity({kind: 'ratio', samples: 5000, errors: [-0.1, 0.1], rows: [\
               {parameter: 'm1', values: [0.5, 1.03]}]}, false).join('\\n')",
        )
        .await;
    assert!(
        said.as_str().unwrap().contains("No parameter looks off"),
        "{said}"
    );
    // The measured EKF-only axis: no RLS and no truth in any legend.
    b.eval("document.querySelector('#axes tbody tr[data-axis=\"b-measured\"]').click(); true")
        .await;
    b.wait_for(
        "window.flexid.axis() === 'b-measured' && window.flexid.backfilled() > 0",
        long,
    )
    .await;
    let legend = b.eval("window.flexid.legend('fn_hz')").await;
    assert_eq!(legend, json!(["EKF (band: ±2σ)"]), "{legend}");
    // The map is redrawn every 2 s.
    tokio::time::sleep(Duration::from_secs(3)).await;
    let map = b.eval("window.flexid.legend('map')").await;
    assert!(!map.to_string().contains("truth"), "{map}");
    assert_eq!(
        b.eval("window.flexid.points('fn_hz', 'rls') + window.flexid.points('fn_hz', 'truth')")
            .await,
        json!(0)
    );
}

/// Not a check: a screenshot of a running service's page, for people to look at.
/// `FLEXID_PAGE_URL=http://127.0.0.1:8080/ FLEXID_SCREENSHOT=page.png cargo test --test service page:: -- --ignored screenshot`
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
