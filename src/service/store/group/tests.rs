//! Group commit on real SQLite files: concurrent commits grouped, a job failing alone, a
//! transaction failing for all. Where a test needs a group of known jobs it holds the
//! store's connection (as a running transaction would) until they are queued.

use super::super::{ModalRecord, Snapshot, SnapshotRecord, Store, SwapRow};
use super::*;
use crate::model::ModalParams;
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// A fresh directory for one test's store.
fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("flexid-group-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A number in `[0, 1)` drawn from `(seed, k)` (splitmix64): the same on every run.
fn draw(seed: u64, k: u64) -> f64 {
    let mut z = seed
        .wrapping_mul(0x9E37_79B9_7F4A_7C15)
        .wrapping_add(k)
        .wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    (z ^ (z >> 31)) as f64 / 2f64.powi(64)
}

fn params(seed: u64, k: u64) -> ModalParams {
    ModalParams::from_fn_hz(
        25.0 + 35.0 * draw(seed, 4 * k),
        0.02 + 0.06 * draw(seed, 4 * k + 1),
        30.0 + 50.0 * draw(seed, 4 * k + 2),
        0.3 + 0.7 * draw(seed, 4 * k + 3),
    )
    .unwrap()
}

/// The `k`-th commit of the axis of `seed`: its snapshot, `k % 3` swaps, `k % 2` alarms.
fn commit(seed: u64, k: u64) -> (f64, u64, SnapshotRecord, Vec<SwapRow>, Vec<AlarmRow>) {
    let p = params(seed, k);
    let record = SnapshotRecord {
        version: SnapshotRecord::VERSION,
        observer: ModalRecord::from(&p),
        observer_version: k,
        ekf: Some(ModalRecord::from(&params(seed ^ 0xE, k))),
        rls: k
            .is_multiple_of(2)
            .then(|| ModalRecord::from(&params(seed ^ 0x7, k))),
        ekf_rel_std: None,
        stream_seq: None,
    };
    let t = (k + 1) as f64;
    let swaps = (0..k % 3)
        .map(|j| {
            (
                t - 0.5 + j as f64 * 0.1,
                10 * k + j,
                params(seed ^ 0x5, k + j),
            )
        })
        .collect();
    let alarms = (0..k % 2)
        .map(|_| AlarmRow {
            t,
            parameter: "wn",
            position_m: draw(seed, k),
            expected: 250.0,
            observed: 250.0 + 10.0 * draw(seed, k + 1),
            z: 4.0 + draw(seed, k + 2),
        })
        .collect();
    (t, (k + 1) * 10_000, record, swaps, alarms)
}

fn submit(store: &Store, id: &str, generation: u64, seed: u64, k: u64) -> Result<(), StoreError> {
    let (t, samples, record, swaps, alarms) = commit(seed, k);
    store.commit_snapshot(id, generation, (t, samples, &record), &swaps, &alarms)
}

/// Waits (10 s at most) until `ready` holds of the store's group commit.
fn wait_until(store: &Store, what: &str, ready: impl Fn(bool, usize, CommitStats) -> bool) {
    let start = Instant::now();
    loop {
        let (in_flight, queued) = store.group.pending();
        if ready(in_flight, queued, store.commit_stats()) {
            return;
        }
        assert!(start.elapsed() < Duration::from_secs(10), "never {what}");
        std::thread::sleep(Duration::from_millis(1));
    }
}

fn swap_versions(store: &Store, id: &str) -> Vec<u64> {
    store
        .with(|c| {
            let mut st = c.prepare("SELECT version FROM swaps WHERE axis = ?1 ORDER BY rowid")?;
            let rows = st.query_map(params![id], |r| r.get::<_, i64>(0).map(|v| v as u64))?;
            rows.collect()
        })
        .unwrap()
}

#[test]
fn the_store_stays_send_and_sync() {
    fn shared<T: Send + Sync>() {}
    shared::<Store>();
}

#[test]
fn sixteen_threads_commit_in_groups_and_each_axis_keeps_its_last_snapshot() {
    const AXES: u64 = 16;
    const COMMITS: u64 = 40;
    let d = dir("threads");
    let db = d.join("s.db");
    let store = Store::open(Some(&db)).unwrap();
    let generations: Vec<u64> = (0..AXES)
        .map(|i| store.add_axis(&format!("axis-{i}"), "{}").unwrap())
        .collect();
    let results: Vec<Vec<Result<(), StoreError>>> = std::thread::scope(|s| {
        // Held until every thread has queued its first commit: at least one group of
        // several, whatever the scheduling.
        let held = store.conn.lock().unwrap();
        let threads: Vec<_> = (0..AXES)
            .map(|i| {
                let (store, generation) = (&store, generations[i as usize]);
                s.spawn(move || {
                    (0..COMMITS)
                        .map(|k| submit(store, &format!("axis-{i}"), generation, i, k))
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        wait_until(&store, "all queued", |in_flight, queued, stats| {
            in_flight && stats.snapshots + queued as u64 == AXES
        });
        drop(held);
        threads.into_iter().map(|t| t.join().unwrap()).collect()
    });
    for (i, r) in results.iter().enumerate() {
        for (k, r) in r.iter().enumerate() {
            assert!(r.is_ok(), "axis-{i}, commit {k}: {r:?}");
        }
    }
    let stats = store.commit_stats();
    assert_eq!(stats.snapshots, AXES * COMMITS);
    assert!(
        stats.transactions < stats.snapshots && stats.largest_group >= 2,
        "{stats:?}"
    );
    eprintln!("{stats:?}");
    let check = |store: &Store| {
        for i in 0..AXES {
            let id = format!("axis-{i}");
            let (t, samples, record, _, _) = commit(i, COMMITS - 1);
            assert_eq!(
                store.last_snapshot(&id).unwrap(),
                Some(Snapshot {
                    axis: id.clone(),
                    t,
                    samples,
                    record: Some(record),
                })
            );
            let swaps: Vec<u64> = (0..COMMITS)
                .flat_map(|k| (0..k % 3).map(move |j| 10 * k + j))
                .collect();
            assert_eq!(swap_versions(store, &id), swaps, "{id}");
            assert_eq!(
                store.counts(&id).unwrap(),
                (COMMITS, swaps.len() as u64, COMMITS / 2),
                "{id}"
            );
        }
    };
    check(&store);
    // Committed means on disk: the same after the store is opened again.
    drop(store);
    check(&Store::open(Some(&db)).unwrap());
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn a_job_for_a_deleted_axis_fails_alone_and_the_rest_of_its_group_commits() {
    let d = dir("gone");
    let store = Store::open(Some(&d.join("s.db"))).unwrap();
    let g: HashMap<&str, u64> = ["w", "a", "b", "c", "d"]
        .into_iter()
        .map(|id| (id, store.add_axis(id, "{}").unwrap()))
        .collect();
    // `b` deleted and created again (a new generation), `d` deleted.
    assert!(store.add_axis("b", "{}").unwrap() > g["b"]);
    store.remove_axis("d").unwrap();
    let results: HashMap<&str, Result<(), StoreError>> = std::thread::scope(|s| {
        let held = store.conn.lock().unwrap();
        let store = &store;
        let spawn = |id: &'static str, seed: u64| {
            let generation = g[id];
            s.spawn(move || (id, submit(store, id, generation, seed, 0)))
        };
        // `w` leads a first group (of itself) and waits for the connection...
        let mut threads = vec![spawn("w", 0)];
        wait_until(store, "w taken", |in_flight, queued, stats| {
            in_flight && queued == 0 && stats.snapshots == 1
        });
        // ...while the others queue: the next group.
        threads.extend([spawn("a", 1), spawn("b", 2), spawn("c", 3), spawn("d", 4)]);
        wait_until(store, "a, b, c, d queued", |_, queued, _| queued == 4);
        drop(held);
        threads.into_iter().map(|t| t.join().unwrap()).collect()
    });
    assert_eq!(
        store.commit_stats(),
        CommitStats {
            transactions: 2,
            snapshots: 5,
            largest_group: 4
        }
    );
    for id in ["w", "a", "c"] {
        assert!(results[id].is_ok(), "{id}: {:?}", results[id]);
        assert_eq!(store.counts(id).unwrap().0, 1, "{id}");
    }
    for id in ["b", "d"] {
        assert!(
            matches!(&results[id], Err(StoreError::Gone(g)) if g == id),
            "{id}: {:?}",
            results[id]
        );
        assert_eq!(store.counts(id).unwrap(), (0, 0, 0), "{id}");
    }
    drop(store);
    std::fs::remove_dir_all(&d).unwrap();
}

/// Runs the commits of `ids` as one group, behind a group of the axis `lead` alone (the
/// connection held until all are queued): their results, as text.
fn second_group(store: &Store, ids: &[&'static str]) -> HashMap<&'static str, String> {
    let before = store.commit_stats().snapshots;
    let generations: HashMap<&str, u64> = ids
        .iter()
        .chain(&["lead"])
        .map(|id| (*id, store.generation(id).unwrap().unwrap()))
        .collect();
    std::thread::scope(|s| {
        let held = store.conn.lock().unwrap();
        let spawn = |id: &'static str| {
            let generation = generations[id];
            s.spawn(move || (id, submit(store, id, generation, 9, 1)))
        };
        let lead = spawn("lead");
        wait_until(store, "lead taken", |in_flight, queued, stats| {
            in_flight && queued == 0 && stats.snapshots == before + 1
        });
        let threads: Vec<_> = ids.iter().map(|id| spawn(id)).collect();
        wait_until(store, "group queued", |_, queued, _| queued == ids.len());
        drop(held);
        assert!(lead.join().unwrap().1.is_ok());
        threads
            .into_iter()
            .map(|t| {
                let (id, r) = t.join().unwrap();
                (id, r.map_or_else(|e| e.to_string(), |()| "ok".into()))
            })
            .collect()
    })
}

#[test]
fn a_transaction_that_fails_fails_every_job_of_its_group_and_the_next_group_commits() {
    let d = dir("fails");
    let store = Store::open(Some(&d.join("s.db"))).unwrap();
    for id in ["lead", "a", "c", "rollback", "dangling", "refused"] {
        store.add_axis(id, "{}").unwrap();
    }
    // A snapshot of `rollback` rolls the whole transaction back (as SQLite may on a full
    // disk); one of `dangling` makes the commit fail (a deferred foreign key); one of
    // `refused` fails its own statement only.
    store
        .with(|c| {
            c.execute_batch(
                "PRAGMA foreign_keys = ON;
                 CREATE TABLE parent (id INTEGER PRIMARY KEY);
                 CREATE TABLE child (p INTEGER REFERENCES parent (id) DEFERRABLE INITIALLY DEFERRED);
                 CREATE TRIGGER rollback AFTER INSERT ON snapshots WHEN NEW.axis = 'rollback'
                   BEGIN SELECT RAISE(ROLLBACK, 'rolled back'); END;
                 CREATE TRIGGER dangling AFTER INSERT ON snapshots WHEN NEW.axis = 'dangling'
                   BEGIN INSERT INTO child VALUES (1); END;
                 CREATE TRIGGER refused AFTER INSERT ON snapshots WHEN NEW.axis = 'refused'
                   BEGIN SELECT RAISE(ABORT, 'refused'); END;",
            )
        })
        .unwrap();
    let nothing = |store: &Store| {
        for id in ["a", "c", "rollback", "dangling"] {
            assert_eq!(store.counts(id).unwrap(), (0, 0, 0), "{id}");
        }
    };

    // Rolled back whole by SQLite in the middle of the group: `a` (before) is undone and
    // `c` (after) is not run in a transaction of its own.
    let r = second_group(&store, &["a", "rollback", "c"]);
    for id in ["a", "rollback", "c"] {
        assert!(r[id].contains("rolled back"), "{id}: {}", r[id]);
    }
    nothing(&store);

    // The commit refused: every job told, nothing kept.
    let r = second_group(&store, &["a", "dangling", "c"]);
    for id in ["a", "dangling", "c"] {
        assert!(r[id].contains("FOREIGN KEY"), "{id}: {}", r[id]);
    }
    nothing(&store);

    // One statement refused: that job alone.
    let r = second_group(&store, &["a", "refused", "c"]);
    assert_eq!((r["a"].as_str(), r["c"].as_str()), ("ok", "ok"));
    assert!(r["refused"].contains("refused"), "{}", r["refused"]);
    assert_eq!(store.counts("refused").unwrap(), (0, 0, 0));
    for id in ["a", "c"] {
        assert_eq!(store.counts(id).unwrap().0, 1, "{id}");
    }
    assert_eq!(store.commit_stats().transactions, 6);
    drop(store);
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn a_failure_given_to_every_job_keeps_its_kind() {
    use crate::service::error::StoreFailure;
    let sqlite = |code| {
        StoreError::Sqlite(rusqlite::Error::SqliteFailure(
            rusqlite::ffi::Error::new(code),
            Some("m".into()),
        ))
    };
    for (e, kind) in [
        (sqlite(rusqlite::ffi::SQLITE_FULL), StoreFailure::Full),
        (
            sqlite(rusqlite::ffi::SQLITE_IOERR_FSYNC),
            StoreFailure::Full,
        ),
        (
            sqlite(rusqlite::ffi::SQLITE_BUSY),
            StoreFailure::Unavailable,
        ),
        (
            sqlite(rusqlite::ffi::SQLITE_READONLY),
            StoreFailure::Unavailable,
        ),
        (StoreError::Gone("x".into()), StoreFailure::Gone),
        (StoreError::Poisoned, StoreFailure::Other),
        (StoreError::UnknownVersion(3), StoreFailure::Other),
    ] {
        let copy = replicate(&e);
        assert_eq!((e.failure(), copy.failure()), (kind, kind), "{e}");
        assert!(copy.to_string().contains(&e.to_string()), "{e}");
    }
}
