//! What durability and retention cost, measured on this machine's disk:
//!
//! 1. the commit of one acknowledged snapshot with `synchronous = FULL` (what the store
//!    runs) against `NORMAL` (what it ran before; a commit can then be lost on power
//!    failure), as the median and p99 of `--commits` single-row transactions in WAL mode;
//! 2. the store's growth per axis per day: one axis fed `--axis-s` seconds of the built-in
//!    traverse (10 kHz) through the service's own ingestion path and snapshots (every
//!    10 000 samples, as `flexid serve` does), with the default retention and with none;
//!    rows and bytes, projected to a day of the axis's time;
//! 3. with `--concurrent 1,8,32` (instead of 1 and 2): snapshot commits through the
//!    store's own `Store::commit_snapshot` (`synchronous = FULL`, default retention) from
//!    K threads at once, one axis each, about `--commits` in all (at least 20 per thread):
//!    commits per second over the run, and the median and p99 of one call's latency.
//!    Written against the store's public API of before group commit too, so that the same
//!    file measures both.
//!
//! ```text
//! cargo run --release --features examples --example store_figures -- --dir /var/tmp --commits 500 --axis-s 600
//! cargo run --release --features examples --example store_figures -- --dir /var/tmp --commits 2000 --concurrent 1,8,32
//! ```

use flexid::service::axis::{self, Delivery, SnapshotPolicy};
use flexid::service::store::{ModalRecord, Retention, SnapshotRecord, Store};
use flexid::service::wire::CreateAxis;
use flexid::service::{AppState, Limits};
use std::path::{Path, PathBuf};
use std::time::Instant;

fn arg<T: std::str::FromStr>(name: &str, default: T) -> T {
    let args: Vec<String> = std::env::args().collect();
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1)?.parse().ok())
        .unwrap_or(default)
}

fn percentile(v: &mut [f64], q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

fn commit_cost(dir: &Path, synchronous: &str, commits: usize) -> (f64, f64) {
    let path = dir.join(format!("commit-{synchronous}.db"));
    let _ = std::fs::remove_file(&path);
    let c = rusqlite::Connection::open(&path).unwrap();
    c.execute_batch(&format!(
        "PRAGMA journal_mode = WAL; PRAGMA synchronous = {synchronous};
         CREATE TABLE snapshots (axis TEXT NOT NULL, t REAL NOT NULL, samples INTEGER NOT NULL,
             params TEXT NOT NULL, PRIMARY KEY (axis, samples));"
    ))
    .unwrap();
    let record = "x".repeat(300);
    let mut ms = Vec::with_capacity(commits);
    for k in 0..commits {
        let start = Instant::now();
        c.execute(
            "INSERT INTO snapshots (axis, t, samples, params) VALUES ('a', ?1, ?2, ?3)",
            rusqlite::params![k as f64, k as i64, record],
        )
        .unwrap();
        ms.push(start.elapsed().as_secs_f64() * 1e3);
    }
    drop(c);
    for suffix in ["", "-wal", "-shm"] {
        let mut p = path.as_os_str().to_owned();
        p.push(suffix);
        let _ = std::fs::remove_file(PathBuf::from(p));
    }
    (percentile(&mut ms, 0.5), percentile(&mut ms, 0.99))
}

/// Bytes of the store's files.
fn size(db: &Path) -> u64 {
    ["", "-wal"]
        .iter()
        .map(|s| {
            let mut p = db.as_os_str().to_owned();
            p.push(s);
            std::fs::metadata(PathBuf::from(p)).map_or(0, |m| m.len())
        })
        .sum()
}

fn growth(dir: &Path, name: &str, retention: Retention, axis_s: f64) -> (u64, u64, u64, u64) {
    let db = dir.join(format!("growth-{name}.db"));
    for suffix in ["", "-wal", "-shm"] {
        let mut p = db.as_os_str().to_owned();
        p.push(suffix);
        let _ = std::fs::remove_file(PathBuf::from(p));
    }
    let limits = Limits {
        retention,
        ..Default::default()
    };
    let st = AppState::open_with(Some(&db), limits, None).unwrap();
    let req: CreateAxis =
        serde_json::from_value(serde_json::json!({"id": "a", "sample_period_s": 1e-4})).unwrap();
    axis::create(&st, &req).unwrap();
    let a = st.axis("a").unwrap();
    let scenario = flexid::sim::Scenario {
        duration_s: 60.0,
        ..flexid::sim::builtin::by_name("traverse").unwrap()
    };
    let minute: Vec<_> = flexid::sim::Simulator::new(&scenario)
        .unwrap()
        .map(|r| r.sample)
        .collect();
    let mut fed = 0.0;
    let mut round = 0;
    while fed < axis_s {
        for batch in minute.chunks(2500) {
            let shifted: Vec<_> = batch
                .iter()
                .map(|s| flexid::Sample {
                    t: s.t + round as f64 * 60.0,
                    ..*s
                })
                .collect();
            axis::apply_now(&st, &a, &shifted, Delivery::Batch, None).unwrap();
            axis::snapshot(&st, &a, SnapshotPolicy::WhenDue).unwrap();
        }
        fed += 60.0;
        round += 1;
    }
    st.store.checkpoint().unwrap();
    let (snapshots, swaps, alarms) = st.store.counts("a").unwrap();
    (snapshots, swaps, alarms, size(&db))
}

/// `threads` threads committing `per_thread` snapshots each (one axis each) into a new
/// store: `(commits/s, p50 ms, p99 ms)`.
fn concurrent(dir: &Path, threads: usize, per_thread: usize) -> (f64, f64, f64) {
    let db = dir.join(format!("concurrent-{threads}.db"));
    let remove = || {
        for suffix in ["", "-wal", "-shm"] {
            let mut p = db.as_os_str().to_owned();
            p.push(suffix);
            let _ = std::fs::remove_file(PathBuf::from(p));
        }
    };
    remove();
    let store = Store::open(Some(&db)).unwrap();
    let generations: Vec<u64> = (0..threads)
        .map(|i| store.add_axis(&format!("axis-{i}"), "{}").unwrap())
        .collect();
    let p = flexid::model::ModalParams::from_fn_hz(40.0, 0.05, 40.0, 0.8).unwrap();
    let barrier = std::sync::Barrier::new(threads + 1);
    let (mut ms, wall) = std::thread::scope(|s| {
        let workers: Vec<_> = (0..threads)
            .map(|i| {
                let (store, barrier, generation) = (&store, &barrier, generations[i]);
                s.spawn(move || {
                    let id = format!("axis-{i}");
                    barrier.wait();
                    (0..per_thread)
                        .map(|k| {
                            let record = SnapshotRecord {
                                version: SnapshotRecord::VERSION,
                                observer: ModalRecord::from(&p),
                                observer_version: k as u64,
                                ekf: Some(ModalRecord::from(&p)),
                                rls: Some(ModalRecord::from(&p)),
                                ekf_rel_std: None,
                                stream_seq: None,
                            };
                            let (t, samples) = (k as f64, (k as u64 + 1) * 10_000);
                            let start = Instant::now();
                            store
                                .commit_snapshot(
                                    &id,
                                    generation,
                                    (t, samples, &record),
                                    &[(t, k as u64, p)],
                                    &[],
                                )
                                .unwrap();
                            start.elapsed().as_secs_f64() * 1e3
                        })
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        barrier.wait();
        let start = Instant::now();
        let ms: Vec<f64> = workers
            .into_iter()
            .flat_map(|w| w.join().unwrap())
            .collect();
        (ms, start.elapsed().as_secs_f64())
    });
    drop(store);
    remove();
    let n = ms.len() as f64;
    (
        n / wall,
        percentile(&mut ms, 0.5),
        percentile(&mut ms, 0.99),
    )
}

fn main() {
    let dir = PathBuf::from(arg("--dir", "/var/tmp".to_string()));
    let commits = arg("--commits", 500usize);
    let list = arg("--concurrent", String::new());
    if !list.is_empty() {
        for threads in list.split(',').map(|k| k.trim().parse::<usize>().unwrap()) {
            let per_thread = (commits / threads).max(20);
            let (rate, p50, p99) = concurrent(&dir, threads, per_thread);
            println!(
                "{threads} threads x {per_thread} snapshot commits, FULL: {rate:.0} commits/s, p50 {p50:.2} ms, p99 {p99:.2} ms"
            );
        }
        return;
    }
    let axis_s = arg("--axis-s", 600.0f64);
    for sync in ["NORMAL", "FULL"] {
        let (p50, p99) = commit_cost(&dir, sync, commits);
        println!(
            "commit of one snapshot row, WAL, synchronous = {sync}: p50 {p50:.3} ms, p99 {p99:.3} ms ({commits} commits)"
        );
    }
    let none = Retention {
        snapshots: u64::MAX / 2,
        hourly_days: 0.0,
        swaps: u64::MAX / 2,
        alarms: u64::MAX / 2,
    };
    let day = 86_400.0 / axis_s;
    let start = Instant::now();
    let (snapshots, swaps, alarms, bytes) = growth(&dir, "none", none, axis_s);
    println!(
        "no retention: {axis_s} s of one axis at 10 kHz in {:.1?}: {snapshots} snapshots, {swaps} swaps, {alarms} alarms, {bytes} bytes; projected per axis per day (x{day:.0}): {:.1} MB",
        start.elapsed(),
        bytes as f64 * day / 1e6
    );
    // Bounded: the store of an axis stops growing once the newest rows are all kept.
    for s in [axis_s, 2.0 * axis_s] {
        let start = Instant::now();
        let (snapshots, swaps, alarms, bytes) = growth(&dir, "default", Retention::default(), s);
        println!(
            "default retention: {s} s of one axis in {:.1?}: {snapshots} snapshots, {swaps} swaps, {alarms} alarms kept, {bytes} bytes",
            start.elapsed()
        );
    }
}
