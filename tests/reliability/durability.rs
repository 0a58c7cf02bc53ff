//! Issue 14, "nothing acknowledged is ever lost": one owner of an axis's life (creates,
//! deletes and ingests racing on one axis; a delete during a large ingest), only what the
//! store keeps is applied (a full store, a read-only store, a shutdown whose last snapshot
//! fails), an exclusive store. Each on the real binary where it is the process's behaviour.
//!
//! The file-system tests mount (a tmpfs, a loop-mounted ext4 image) and need root; without
//! it they print `SKIPPED` and pass, unless `FLEXID_MOUNT_TESTS=1` (CI, which runs as
//! root: `.ci/run`) makes a skip a failure. Their mounts are undone by `Drop` guards, at
//! the end and when a test fails; a test binary killed by SIGKILL (or aborted) runs no
//! `Drop` and leaves its mounts (and the loop device) behind: `findmnt | grep flexid`,
//! then `umount` them.

use crate::common;

use common::*;
use flexid::service::store::Store;
use rand::{RngExt, SeedableRng};
use serde_json::{Value, json};
use std::sync::Arc;
use std::time::Duration;

async fn create(client: &reqwest::Client, base: &str, id: &str) -> u16 {
    create_axis(
        client,
        base,
        &json!({"id": id, "sample_period_s": 1e-4}),
        None,
    )
    .await
}

/// The axis's `samples`, `None` when it is not served.
async fn served_samples(client: &reqwest::Client, base: &str, id: &str) -> Option<u64> {
    let r = client
        .get(format!("{base}/v1/axes/{id}"))
        .send()
        .await
        .unwrap();
    match r.status().as_u16() {
        200 => r.json::<Value>().await.unwrap()["samples"].as_u64(),
        404 => None,
        s => panic!("GET axis: {s}"),
    }
}

fn open_store(db: &std::path::Path) -> Store {
    Store::open(Some(db)).unwrap()
}

/// The probe of issue 14: ten clients creating, feeding and deleting the same axis. In
/// 19 of 300 rounds the axis used to be served with no row in the store, and an
/// acknowledged ingest was gone after a restart. Now: whatever the interleaving, the
/// store holds the axis exactly when the service serves it, its last snapshot is what was
/// served at shutdown, and after a restart the axis takes the next samples of its own
/// timeline (no rows of a deleted generation came back).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn creates_deletes_and_ingests_racing_on_one_axis_leave_memory_and_store_agreeing() {
    let rounds: usize = std::env::var("FLEXID_RACE_ROUNDS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(300);
    let db = temp_db("race");
    // A snapshot every 200 samples: most ingests commit one.
    let mut server = spawn_served(serve_command(
        &db,
        &["--snapshot-every", "200", "--queue-depth", "16"],
    ));
    let samples = Arc::new(traverse(0.5));
    let started = std::time::Instant::now();
    let mut tasks = vec![];
    for thread in 0..10u64 {
        let (base, samples) = (server.base.clone(), samples.clone());
        tasks.push(tokio::spawn(async move {
            let client = reqwest::Client::new();
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(thread);
            // created, acknowledged ingests, deleted, refused 404 / 410 / 422 / 429
            let mut counts = [0usize; 7];
            for _ in 0..rounds {
                if create(&client, &base, "r").await == 201 {
                    counts[0] += 1;
                }
                if let Some(n) = served_samples(&client, &base, "r").await {
                    let n = n as usize;
                    let end = (n + 250).min(samples.len());
                    let (code, doc) = post(
                        &client,
                        &format!("{base}/v1/axes/r/samples"),
                        "application/octet-stream",
                        binary(&samples[n..end]),
                    )
                    .await;
                    match code {
                        200 => counts[1] += 1,
                        // Deleted meanwhile (404 before, 410 during), or another client
                        // fed the same samples first (422), or the queue was full.
                        404 => counts[3] += 1,
                        410 => counts[4] += 1,
                        422 => counts[5] += 1,
                        429 => counts[6] += 1,
                        c => panic!("ingest answered {c}: {doc}"),
                    }
                }
                if rng.random_bool(0.15) {
                    let r = client
                        .delete(format!("{base}/v1/axes/r"))
                        .send()
                        .await
                        .unwrap();
                    match r.status().as_u16() {
                        204 => counts[2] += 1,
                        404 => {}
                        c => panic!("delete answered {c}"),
                    }
                }
            }
            counts
        }));
    }
    let mut totals = [0usize; 7];
    for t in tasks {
        for (a, b) in totals.iter_mut().zip(t.await.unwrap()) {
            *a += b;
        }
    }
    let client = reqwest::Client::new();
    let served = served_samples(&client, &server.base, "r").await;
    let raced = started.elapsed();
    let (code, _) = server.terminate(Duration::from_secs(10));
    assert_eq!(code, Some(0), "{}", server.log_text());
    // The store, read after the clean exit.
    let store = open_store(&db);
    let stored = store.generation("r").unwrap();
    let last_snapshot = store.last_snapshot("r").unwrap();
    let last = last_snapshot.as_ref().map(|s| s.samples);
    assert_eq!(
        stored.is_some(),
        served.is_some(),
        "served {served:?}, stored generation {stored:?}"
    );
    if stored.is_none() {
        assert_eq!(
            store.counts("r").unwrap(),
            (0, 0, 0),
            "rows of a deleted axis"
        );
    } else if served != Some(0) {
        assert_eq!(last, served, "the shutdown snapshot is what was served");
    }
    drop(store);
    // After a restart the axis is what was served, and takes its own next samples.
    let mut server = spawn_served(serve_command(&db, &[]));
    let restored = served_samples(&client, &server.base, "r").await;
    assert_eq!(restored, served);
    if let (Some(n), Some(last)) = (restored, &last_snapshot) {
        // The next samples of the timeline the last snapshot ends (each generation began
        // wherever the client that fed it first stood).
        let next = samples.iter().position(|s| s.t > last.t + 1e-9).unwrap();
        let (code, doc) = post(
            &client,
            &format!("{}/v1/axes/r/samples", server.base),
            "application/octet-stream",
            binary(&samples[next..next + 100]),
        )
        .await;
        assert_eq!(code, 200, "{doc}");
        assert_eq!(doc["samples"], n + 100);
    }
    assert_eq!(server.terminate(Duration::from_secs(10)).0, Some(0));
    println!(
        "10 clients x {rounds} rounds in {raced:.1?}: {} creates, {} acknowledged ingests, {} deletes; ingests refused 404: {}, 410: {}, 422: {}, 429: {}; served at the end {served:?}, restored {restored:?}",
        totals[0], totals[1], totals[2], totals[3], totals[4], totals[5], totals[6]
    );
    // The race meant something: the axis was created and deleted many times, and fed.
    assert!(
        totals[0] >= rounds && totals[2] >= rounds && totals[1] >= rounds / 2,
        "{totals:?}"
    );
}

/// The probe of issue 14: `DELETE` while a 200 000-record NDJSON ingest ran answered 204,
/// then the ingest answered 200 and its snapshot and swaps came back when the axis was
/// created again. Now the ingest ends with 410 `axis_deleted`, nothing of it is in the
/// store, and the axis created again starts from nothing.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_delete_during_a_large_ingest_ends_it_and_leaves_nothing() {
    let db = temp_db("delete-during");
    let server = Server::open(&db).await;
    let client = reqwest::Client::new();
    assert_eq!(create(&client, &server.base, "d").await, 201);
    let samples = traverse(20.0);
    let mut raw = RawStream::open(server.addr, "/v1/axes/d/samples", "application/x-ndjson").await;
    for part in samples[..120_000].chunks(20_000) {
        assert!(raw.send(ndjson(part).as_bytes()).await);
    }
    // Wait until the stream is being applied (and snapshots committed) before deleting.
    let t0 = std::time::Instant::now();
    while served_samples(&client, &server.base, "d")
        .await
        .unwrap_or(0)
        < 30_000
    {
        assert!(
            t0.elapsed() < Duration::from_secs(15),
            "the stream is not applied"
        );
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    let r = client
        .delete(format!("{}/v1/axes/d", server.base))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 204);
    // The rest of the body goes on arriving; the ingest is over all the same.
    for part in samples[120_000..200_000].chunks(20_000) {
        if !raw.send(ndjson(part).as_bytes()).await {
            break;
        }
    }
    let (code, doc) = raw.answer(true).await;
    assert_eq!(
        (code, doc["error"].as_str()),
        (410, Some("axis_deleted")),
        "{doc}"
    );
    assert_eq!(
        server.state.store.counts("d").unwrap(),
        (0, 0, 0),
        "no snapshot, swap or alarm of the deleted axis"
    );
    assert_eq!(server.state.store.generation("d").unwrap(), None);
    // Created again: empty, and its timeline starts anew.
    assert_eq!(create(&client, &server.base, "d").await, 201);
    assert_eq!(served_samples(&client, &server.base, "d").await, Some(0));
    let (code, doc) = post(
        &client,
        &format!("{}/v1/axes/d/samples", server.base),
        "text/csv",
        csv(&samples[..1000]),
    )
    .await;
    assert_eq!((code, doc["samples"].as_u64()), (200, Some(1000)), "{doc}");
    server.stop().await;
    // After a restart too.
    let server = Server::open(&db).await;
    assert_eq!(served_samples(&client, &server.base, "d").await, Some(1000));
    server.stop().await;
}

/// Issue 14, "disk full / `ulimit -f`": 500 was answered after the batch was applied in
/// memory, so an identical retry was refused; SIGXFSZ killed the process without a log
/// line; SIGTERM exited 0 after "snapshot failed". Now, under a file-size limit: the
/// process lives on (SIGXFSZ ignored, `EFBIG` handled), the refused batch is answered 507
/// `store_full` with the cause logged and the axis at its last snapshot; a shutdown whose
/// last snapshot fails exits non-zero; restarted with room, the same batch is applied.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_store_that_cannot_grow_refuses_the_batch_and_keeps_the_last_snapshot() {
    let db = temp_db("fsize");
    let client = reqwest::Client::new();
    let samples = traverse(30.0);
    // 192 KiB per file: the store opens, and fills after some dozens of snapshots.
    let mut limited = std::process::Command::new("prlimit");
    limited.arg("--fsize=196608").arg("--");
    let serve = serve_command(&db, &["--snapshot-every", "1000"]);
    limited.arg(serve.get_program()).args(serve.get_args());
    let mut server = spawn_served(limited);
    assert_eq!(create(&client, &server.base, "f").await, 201);
    let url = format!("{}/v1/axes/f/samples", server.base);
    let mut acked = 0u64;
    let mut refused = None;
    for batch in samples.chunks(1000).take(300) {
        let (code, doc) = post(&client, &url, "application/octet-stream", binary(batch)).await;
        match code {
            200 => {
                assert_eq!(doc["snapshot_samples"], doc["samples"], "{doc}");
                acked = doc["snapshot_samples"].as_u64().unwrap();
            }
            507 => {
                refused = Some(doc);
                break;
            }
            c => panic!("answered {c}: {doc}"),
        }
    }
    let doc = refused.expect("the store never filled");
    assert_eq!(doc["error"], "store_full", "{doc}");
    assert!(
        acked >= 5_000,
        "the limit left room for only {acked} samples"
    );
    // Still alive, at its last snapshot: the refused batch is not applied.
    assert_eq!(
        served_samples(&client, &server.base, "f").await,
        Some(acked)
    );
    assert!(
        server.log_has(&["snapshot failed", "rolled back"], Duration::from_secs(5)),
        "the cause is logged:\n{}",
        server.log_text()
    );
    // The same batch again: the same answer, nothing changed.
    let next = &samples[acked as usize..acked as usize + 1000];
    let (code, doc) = post(&client, &url, "application/octet-stream", binary(next)).await;
    assert_eq!((code, doc["error"].as_str()), (507, Some("store_full")));
    assert_eq!(
        served_samples(&client, &server.base, "f").await,
        Some(acked)
    );
    // Samples below the snapshot cadence are applied (acknowledged, not yet durable)...
    let (code, doc) = post(&client, &url, "text/csv", csv(&next[..300])).await;
    assert_eq!(
        (code, doc["snapshot_samples"].as_u64()),
        (200, Some(acked)),
        "{doc}"
    );
    // ...and the shutdown, which cannot write their snapshot, says so by its exit code.
    let (code, _) = server.terminate(Duration::from_secs(10));
    assert_ne!(code, Some(0), "{}", server.log_text());
    assert!(
        server.log_has(&["final snapshot failed"], Duration::from_secs(5)),
        "{}",
        server.log_text()
    );
    // With room again: back at the last acknowledged snapshot, and the batch goes in.
    let mut server = spawn_served(serve_command(&db, &["--snapshot-every", "1000"]));
    assert_eq!(
        served_samples(&client, &server.base, "f").await,
        Some(acked)
    );
    let url = format!("{}/v1/axes/f/samples", server.base);
    let (code, doc) = post(&client, &url, "application/octet-stream", binary(next)).await;
    assert_eq!(code, 200, "{doc}");
    assert_eq!(doc["snapshot_samples"], acked + 1000);
    assert_eq!(server.terminate(Duration::from_secs(10)).0, Some(0));
}

/// A mount test that cannot run here: `SKIPPED` and a pass, or a failure with
/// `FLEXID_MOUNT_TESTS=1` (set where the tests must run, as in CI).
fn skip(why: &str) {
    assert!(
        std::env::var("FLEXID_MOUNT_TESTS").as_deref() != Ok("1"),
        "FLEXID_MOUNT_TESTS=1 and this mount test cannot run: {why}"
    );
    println!("SKIPPED: {why}");
}

/// A file system this test mounted, unmounted when dropped: at the end of the test and
/// when it fails. Declare it before the server on it, which is then dropped (killed)
/// first. A test binary killed by SIGKILL drops nothing: its mounts stay.
struct Mounted {
    dir: std::path::PathBuf,
}

/// A file removed when dropped (a loop mount's image).
struct Removed(std::path::PathBuf);

impl Drop for Removed {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}

impl Mounted {
    /// `mount ARGS… DIR`; `Err(why)` where mounting is not permitted (not root, no
    /// `CAP_SYS_ADMIN`, no `mount` command).
    fn mount(dir: &std::path::Path, args: &[&str]) -> Result<Self, String> {
        std::fs::create_dir_all(dir).unwrap();
        let out = std::process::Command::new("mount")
            .args(args)
            .arg(dir)
            .output()
            .map_err(|e| format!("mount: {e}"))?;
        if !out.status.success() {
            return Err(format!(
                "mount {}: {}",
                args.join(" "),
                String::from_utf8_lossy(&out.stderr).trim()
            ));
        }
        Ok(Self {
            dir: dir.to_path_buf(),
        })
    }

    /// `mount -o remount,OPTIONS DIR`.
    fn remount(&self, options: &str) {
        let status = std::process::Command::new("mount")
            .args(["-o", &format!("remount,{options}")])
            .arg(&self.dir)
            .status()
            .unwrap();
        assert!(status.success(), "remount,{options}");
    }

    /// The mount's options, as `findmnt` gives them.
    fn options(&self) -> String {
        findmnt(&self.dir, "OPTIONS")
    }
}

impl Drop for Mounted {
    fn drop(&mut self) {
        let umount = |lazy: bool| {
            let mut c = std::process::Command::new("umount");
            if lazy {
                c.arg("--lazy");
            }
            c.arg(&self.dir).status().is_ok_and(|s| s.success())
        };
        if !umount(false) && !umount(true) {
            eprintln!("could not unmount {}", self.dir.display());
        }
    }
}

/// `findmnt -n -o COLUMN DIR`.
fn findmnt(dir: &std::path::Path, column: &str) -> String {
    let out = std::process::Command::new("findmnt")
        .args(["-n", "-o", column])
        .arg(dir)
        .output()
        .unwrap();
    String::from_utf8_lossy(&out.stdout).trim().to_string()
}

/// The highest `samples` of the axis's snapshots in the store at `db`, read through a
/// read-only connection of its own beside the server's (which holds the store).
fn stored_samples(db: &std::path::Path, axis: &str) -> Option<u64> {
    let c = rusqlite::Connection::open_with_flags(db, rusqlite::OpenFlags::SQLITE_OPEN_READ_ONLY)
        .unwrap();
    c.query_row(
        "SELECT MAX(samples) FROM snapshots WHERE axis = ?1",
        [axis],
        |r| r.get::<_, Option<i64>>(0),
    )
    .unwrap()
    .map(|n| n as u64)
}

/// GET `/healthz`: the status.
async fn healthz(client: &reqwest::Client, base: &str) -> u16 {
    client
        .get(format!("{base}/healthz"))
        .send()
        .await
        .unwrap()
        .status()
        .as_u16()
}

/// Posts `batch` as packed f64 to `url`: the status, the content type and the body.
async fn post_packed(
    client: &reqwest::Client,
    url: &str,
    batch: &[flexid::Sample],
) -> (u16, String, Value) {
    let r = client
        .post(url)
        .header("content-type", "application/octet-stream")
        .body(binary(batch))
        .send()
        .await
        .unwrap();
    let (code, ct) = (
        r.status().as_u16(),
        r.headers()["content-type"].to_str().unwrap().to_string(),
    );
    (code, ct, r.json().await.unwrap())
}

/// Issue 14, "disk full (1 MiB tmpfs)": 500 was answered after the batch was applied in
/// memory (600 000 samples applied, 540 000 acknowledged), so an identical retry was
/// refused. Now, on a real 1 MiB file system (a tmpfs this test mounts; as root): the
/// batch that finds the store full is answered 507 `store_full` with a JSON body and
/// rolled back (the axis's `samples` unchanged, the identical retry 507 again and nothing
/// changed), the store keeps the last acknowledged snapshot, the process lives and
/// answers; with room again (the tmpfs grown) the same batch goes in. Where mounting is
/// not permitted the test says why and returns (`prlimit --fsize` above covers the
/// refusal without it), or fails with `FLEXID_MOUNT_TESTS=1`.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_full_small_file_system_refuses_the_batch_and_keeps_the_last_snapshot() {
    let dir = temp_db("tmpfs").parent().unwrap().join("mnt");
    let mnt = match Mounted::mount(&dir, &["-t", "tmpfs", "-o", "size=1m", "tmpfs"]) {
        Ok(m) => m,
        Err(why) => {
            skip(&format!("cannot mount a 1 MiB tmpfs here ({why})"));
            return;
        }
    };
    let db = dir.join("flexid.db");
    let mut server = spawn_served(serve_command(&db, &["--snapshot-every", "1000"]));
    let client = reqwest::Client::new();
    assert_eq!(create(&client, &server.base, "t").await, 201);
    let url = format!("{}/v1/axes/t/samples", server.base);
    let samples = traverse(30.0);
    let mut acked = 0u64;
    let mut refused = None;
    for batch in samples.chunks(1000) {
        let (code, ct, doc) = post_packed(&client, &url, batch).await;
        match code {
            200 => {
                assert_eq!(doc["snapshot_samples"], doc["samples"], "{doc}");
                acked = doc["snapshot_samples"].as_u64().unwrap();
            }
            507 => {
                assert!(ct.starts_with("application/json"), "{ct}");
                refused = Some(doc);
                break;
            }
            c => panic!("answered {c}: {doc}"),
        }
    }
    let doc = refused.unwrap_or_else(|| panic!("1 MiB never filled; {}", findmnt(&dir, "USED")));
    println!(
        "1 MiB tmpfs full after {acked} acknowledged samples ({} snapshots of 1000); the refusal: {doc}",
        acked / 1000
    );
    assert_eq!(doc["error"], "store_full", "{doc}");
    assert!(
        doc["detail"]
            .as_str()
            .is_some_and(|d| d.contains("nothing of this request was kept")),
        "{doc}"
    );
    assert!(acked >= 5_000, "the store held only {acked} samples");
    // Rolled back: at its last snapshot, which the store holds.
    assert_eq!(
        served_samples(&client, &server.base, "t").await,
        Some(acked)
    );
    let params = get_json(&client, format!("{}/v1/axes/t/parameters", server.base)).await;
    assert_eq!(params["samples"], acked, "{params}");
    assert_eq!(stored_samples(&db, "t"), Some(acked));
    assert!(
        server.log_has(
            &["store write failed: no room", "rolled back"],
            Duration::from_secs(5)
        ),
        "the cause is logged:\n{}",
        server.log_text()
    );
    // The identical retry: the same answer, nothing changed.
    let next = &samples[acked as usize..acked as usize + 1000];
    let (code, doc) = post(&client, &url, "application/octet-stream", binary(next)).await;
    assert_eq!(
        (code, doc["error"].as_str()),
        (507, Some("store_full")),
        "{doc}"
    );
    assert_eq!(
        served_samples(&client, &server.base, "t").await,
        Some(acked)
    );
    assert_eq!(stored_samples(&db, "t"), Some(acked));
    // Alive and answering.
    assert!(
        server.child.try_wait().unwrap().is_none(),
        "the process died"
    );
    assert_eq!(healthz(&client, &server.base).await, 200);
    // With room again (the tmpfs grown in place), the same batch goes in.
    mnt.remount("size=16m");
    let (code, doc) = post(&client, &url, "application/octet-stream", binary(next)).await;
    assert_eq!(code, 200, "{doc}");
    assert_eq!(doc["snapshot_samples"], acked + 1000, "{doc}");
    assert_eq!(server.terminate(Duration::from_secs(10)).0, Some(0));
    let last = open_store(&db).last_snapshot("t").unwrap().unwrap();
    assert_eq!(last.samples, acked + 1000);
    drop(mnt);
    assert!(!findmnt(&dir, "TARGET").contains("mnt"), "still mounted");
}

/// Issue 14, "read-only store": a store that turns read-only while the service runs (here
/// an ext4 image, loop-mounted by the test with `errors=remount-ro`, forced read-only by
/// the kernel's own error path through `/sys/fs/ext4/<dev>/trigger_fs_error`, as after a
/// disk error; a plain `mount -o remount,ro` is refused as busy while SQLite holds its
/// files open for writing, and `chattr +i` does not stop a descriptor already open) was
/// answered 500, after the batch was applied. SQLite reports the `EROFS` of its write as
/// an I/O error; the store asks its directory and answers 503 `store_unavailable`: the
/// batch is rolled back (the axis's `samples` unchanged, the identical retry 503 again),
/// a new axis is refused the same way, the process lives and answers, and the store,
/// mounted again, holds every acknowledged snapshot. A probe file a crash left under the
/// name the store once used (`<db>.probe-<pid>`: a container's pid is the same at every
/// start) made the probe fail with `EEXIST` and the store read as full (507) for good; the
/// answer names the store's file, not its path (in the log). Where mounting is not
/// permitted the test says why and returns, or fails with `FLEXID_MOUNT_TESTS=1`.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_store_that_turns_read_only_refuses_the_batch_with_503_and_applies_nothing() {
    let base = temp_db("erofs").parent().unwrap().to_path_buf();
    let image = base.join("store.img");
    let _image = Removed(image.clone());
    std::fs::File::create(&image)
        .unwrap()
        .set_len(16 << 20)
        .unwrap();
    match std::process::Command::new("mkfs.ext4")
        .args(["-q", "-F"])
        .arg(&image)
        .output()
    {
        Ok(o) if o.status.success() => {}
        Ok(o) => {
            skip(&format!(
                "mkfs.ext4 failed: {}",
                String::from_utf8_lossy(&o.stderr).trim()
            ));
            return;
        }
        Err(e) => {
            skip(&format!("no mkfs.ext4 ({e})"));
            return;
        }
    }
    let dir = base.join("mnt");
    let options = ["-o", "loop,errors=remount-ro"];
    let image_arg = image.to_str().unwrap();
    let mount = || Mounted::mount(&dir, &[options[0], options[1], image_arg]);
    let mnt = match mount() {
        Ok(m) => m,
        Err(why) => {
            skip(&format!("cannot loop-mount an ext4 image here ({why})"));
            return;
        }
    };
    let device = findmnt(&dir, "SOURCE");
    let trigger = std::path::Path::new("/sys/fs/ext4")
        .join(device.trim_start_matches("/dev/"))
        .join("trigger_fs_error");
    if !trigger.exists() {
        skip(&format!("{} is not there", trigger.display()));
        return;
    }
    let db = dir.join("flexid.db");
    let mut server = spawn_served(serve_command(&db, &["--snapshot-every", "1000"]));
    let client = reqwest::Client::new();
    assert_eq!(create(&client, &server.base, "r").await, 201);
    let url = format!("{}/v1/axes/r/samples", server.base);
    let samples = traverse(0.5);
    for batch in samples[..3000].chunks(1000) {
        let (code, doc) = post(&client, &url, "application/octet-stream", binary(batch)).await;
        assert_eq!(code, 200, "{doc}");
    }
    assert_eq!(stored_samples(&db, "r"), Some(3000));
    // What a crash of a process with the server's pid left beside the store.
    let mut leftover = db.as_os_str().to_owned();
    leftover.push(format!(".probe-{}", server.child.id()));
    std::fs::write(&leftover, b"").unwrap();
    // The kernel turns the file system read-only under the running server.
    std::fs::write(&trigger, "flexid durability test\n").unwrap();
    assert!(
        mnt.options()
            .split(',')
            .any(|o| o == "ro" || o == "emergency_ro"),
        "not read-only: {}",
        mnt.options()
    );
    let next = &samples[3000..4000];
    for attempt in ["first", "identical retry"] {
        let (code, ct, doc) = post_packed(&client, &url, next).await;
        println!("{attempt} on the read-only store: {code} {doc}");
        assert_eq!(
            (code, doc["error"].as_str()),
            (503, Some("store_unavailable")),
            "{attempt}: {doc}"
        );
        assert!(ct.starts_with("application/json"), "{ct}");
        assert!(
            doc["detail"]
                .as_str()
                .is_some_and(|d| d.contains("read-only") && d.contains("flexid.db")),
            "{doc}"
        );
        // The store's path is in the log, not in the answer.
        let path = dir.to_str().unwrap();
        assert!(
            !doc["detail"].as_str().unwrap().contains(path),
            "the answer names the store's path: {doc}"
        );
        // Not applied: the axis is at its last snapshot.
        assert_eq!(served_samples(&client, &server.base, "r").await, Some(3000));
        let params = get_json(&client, format!("{}/v1/axes/r/parameters", server.base)).await;
        assert_eq!(params["samples"], 3000, "{params}");
    }
    assert!(
        server.log_has(
            &[
                "store write failed: unavailable",
                "rolled back",
                "the store's file system has turned read-only",
                db.to_str().unwrap(),
            ],
            Duration::from_secs(5)
        ),
        "the cause is logged:\n{}",
        server.log_text()
    );
    // A new axis cannot be stored either: refused the same way, not served.
    let r = client
        .post(format!("{}/v1/axes", server.base))
        .json(&json!({"id": "s", "sample_period_s": 1e-4}))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 503);
    let doc: Value = r.json().await.unwrap();
    assert_eq!(doc["error"], "store_unavailable", "{doc}");
    assert_eq!(served_samples(&client, &server.base, "s").await, None);
    // Nor can an axis be deleted: refused, and the axis served as it was.
    let r = client
        .delete(format!("{}/v1/axes/r", server.base))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 503);
    assert_eq!(served_samples(&client, &server.base, "r").await, Some(3000));
    // Alive and answering.
    assert!(
        server.child.try_wait().unwrap().is_none(),
        "the process died"
    );
    assert_eq!(healthz(&client, &server.base).await, 200);
    let (code, took) = server.terminate(Duration::from_secs(10));
    println!("SIGTERM on the read-only store: exit {code:?} in {took:?}");
    // Nothing unsnapshotted (the refused batches rolled back): the shutdown has nothing to
    // write and exits 0.
    assert_eq!(code, Some(0), "SIGTERM on the read-only store");
    drop(server);
    drop(mnt);
    // Mounted again: every acknowledged snapshot is there, nothing of the refused batch.
    // (The loop device of the first mount may take a moment to be let go.)
    let mut again = mount();
    for _ in 0..50 {
        if again.is_ok() {
            break;
        }
        std::thread::sleep(Duration::from_millis(100));
        again = mount();
    }
    let _mnt = again.expect("mounted again");
    let store = open_store(&db);
    assert_eq!(store.last_snapshot("r").unwrap().unwrap().samples, 3000);
    assert_eq!(store.generation("s").unwrap(), None);
}

/// Issue 14: a read-only store was not noticed at start. Now `flexid serve` refuses it,
/// saying so, with a non-zero exit. (As root, whom permissions do not stop, the service is
/// started as `nobody` on a store that is not theirs.)
#[test]
fn a_read_only_store_is_refused_at_start() {
    let db = temp_db("read-only");
    drop(open_store(&db));
    let dir = db.parent().unwrap();
    let mut lock = db.as_os_str().to_owned();
    lock.push(".lock");
    std::fs::write(&lock, "").unwrap();
    let root = std::process::Command::new("id")
        .arg("-u")
        .output()
        .map(|o| String::from_utf8_lossy(&o.stdout).trim() == "0")
        .unwrap_or(false);
    let serve = serve_command(&db, &[]);
    let mut command = if root {
        // The lock file may be taken by anyone; the store and its directory are root's.
        std::process::Command::new("chmod")
            .arg("666")
            .arg(&lock)
            .status()
            .unwrap();
        let mut c = std::process::Command::new("setpriv");
        c.args(["--reuid=65534", "--regid=65534", "--clear-groups", "--"])
            .arg(serve.get_program())
            .args(serve.get_args());
        c
    } else {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&db, std::fs::Permissions::from_mode(0o444)).unwrap();
        std::fs::set_permissions(dir, std::fs::Permissions::from_mode(0o555)).unwrap();
        serve
    };
    let out = command.output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_ne!(out.status.code(), Some(0), "{err}");
    assert!(
        err.contains("cannot be written") && err.contains(&db.display().to_string()),
        "{err}"
    );
    if !root {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(dir, std::fs::Permissions::from_mode(0o755)).unwrap();
    }
}

/// Issue 14: two `flexid serve` on the same `--db` both ran, overwriting each other. Now
/// the second is refused at start, naming the first's pid.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_second_process_on_the_same_store_is_refused_naming_the_holder() {
    let db = temp_db("second");
    let mut first = spawn_served(serve_command(&db, &[]));
    let client = reqwest::Client::new();
    assert_eq!(create(&client, &first.base, "a").await, 201);
    let start = std::time::Instant::now();
    let out = serve_command(&db, &[]).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_ne!(out.status.code(), Some(0), "{err}");
    assert!(
        err.contains(&format!("pid {}", first.child.id())) && err.contains("in use"),
        "{err}"
    );
    assert!(start.elapsed() < Duration::from_secs(5));
    // The first is untouched and still serves; once it is gone the store may be taken.
    assert_eq!(served_samples(&client, &first.base, "a").await, Some(0));
    assert_eq!(first.terminate(Duration::from_secs(10)).0, Some(0));
    let mut second = spawn_served(serve_command(&db, &[]));
    assert_eq!(served_samples(&client, &second.base, "a").await, Some(0));
    assert_eq!(second.terminate(Duration::from_secs(10)).0, Some(0));
}

/// The lock outlives no process: after a SIGKILL the next start takes the store.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_store_lock_dies_with_its_process() {
    let db = temp_db("lock-kill");
    let mut first = spawn_served(serve_command(&db, &[]));
    first.child.kill().unwrap();
    first.child.wait().unwrap();
    let mut second = spawn_served(serve_command(&db, &[]));
    assert_eq!(second.terminate(Duration::from_secs(10)).0, Some(0));
}

/// The probe of issue 14: five minutes at full rate into three axes left 10 491 snapshots
/// and 186 567 swap rows, nothing pruned (~386 MB per axis per day projected). Now each
/// commit prunes what the retention policy does not keep: the newest N snapshots, one per
/// hour of the axis's time for the days configured, the newest swaps and alarms. Ten hours
/// of an axis's time (batches 10 min apart, a snapshot every 500 samples) stay bounded.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn retention_keeps_the_store_bounded_over_a_long_run() {
    use flexid::service::Limits;
    use flexid::service::store::Retention;
    let db = temp_db("retention");
    let limits = Limits {
        snapshot_every: 500,
        retention: Retention {
            snapshots: 20,
            hourly_days: 30.0,
            swaps: 10,
            alarms: 10,
        },
        ..Default::default()
    };
    let server = Server::start(Some(&db), limits, None).await;
    let client = reqwest::Client::new();
    assert_eq!(create(&client, &server.base, "long").await, 201);
    let base = traverse(0.1);
    let url = format!("{}/v1/axes/long/samples", server.base);
    let mut most = 0;
    for k in 0..60 {
        let shifted: Vec<_> = base
            .iter()
            .map(|s| flexid::Sample {
                t: s.t + k as f64 * 600.0,
                ..*s
            })
            .collect();
        let (code, doc) = post(&client, &url, "application/octet-stream", binary(&shifted)).await;
        assert_eq!(code, 200, "batch {k}: {doc}");
        let (snapshots, swaps, alarms) = server.state.store.counts("long").unwrap();
        assert!(
            swaps <= 10 && alarms <= 10,
            "{swaps} swaps, {alarms} alarms kept"
        );
        most = most.max(snapshots);
    }
    let kept = server.state.store.snapshots("long").unwrap();
    let hours: std::collections::BTreeSet<i64> =
        kept.iter().map(|(_, t)| (t / 3600.0) as i64).collect();
    println!(
        "60 snapshots over 10 h of axis time: {} kept (at most {most} at once), covering {} hours",
        kept.len(),
        hours.len()
    );
    // The newest 20, and the first of each of the 10 earlier hours.
    assert!(most <= 20 + 11, "{most} snapshots at once");
    assert!(kept.len() >= 20);
    assert_eq!(hours.len(), 10, "one per hour kept: {kept:?}");
    assert_eq!(kept.last().unwrap().0, 60_000, "the newest is kept");
    server.stop().await;
}

/// Issue 16, a review finding: a worker that took an axis over from the cluster's snapshot
/// and then failed a store write rolled the axis back to its own store's last snapshot —
/// none — and kept the stream sequence, so what the cluster's snapshot covered and the
/// samples since were gone (and the next snapshot shared would have put that into the
/// cluster). Now the restored snapshot is written into the worker's store first: a failed
/// write rolls back to it, at its sequence, and reading the stream again from there
/// applies every message once. The same with no snapshot (an axis taken over before its
/// first): back to its creation's sequence.
#[test]
fn a_taken_over_axis_rolls_back_to_the_snapshot_it_was_restored_from() {
    use flexid::service::axis::{self, Sequenced, SnapshotPolicy};
    use flexid::service::wire::CreateAxis;
    use flexid::service::{AppState, Limits};
    let limits = Limits {
        snapshot_every: 1000,
        ..Limits::default()
    };
    let req: CreateAxis =
        serde_json::from_value(json!({"id": "x", "sample_period_s": 1e-4})).unwrap();
    let samples = traverse(1.0);
    let messages: Vec<&[flexid::Sample]> = samples.chunks(1000).collect();
    assert!(messages.len() >= 9);
    // Stream sequences: the axis created at 10, message k at 11 + k.
    let seq = |k: usize| 11 + k as u64;
    let apply = |st: &AppState, a: &axis::Axis, k: usize| match axis::apply_sequenced(
        st,
        a,
        messages[k],
        seq(k),
        || true,
    )
    .unwrap()
    {
        Sequenced::Done(out) => assert!(out.rejection.is_none(), "{out:?}"),
        other => panic!("message {k}: {other:?}"),
    };
    let served = |a: &axis::Axis| {
        (
            a.summary().unwrap().samples,
            a.stream_seq.load(std::sync::atomic::Ordering::Acquire),
        )
    };

    // The previous owner: five messages, its snapshot (what the cluster keeps).
    let theirs = AppState::open_with(Some(&temp_db("taken-theirs")), limits, None).unwrap();
    axis::create_at(&theirs, &req, 10).unwrap();
    let a = theirs.axis("x").unwrap();
    for k in 0..5 {
        apply(&theirs, &a, k);
    }
    axis::snapshot(&theirs, &a, SnapshotPolicy::Always).unwrap();
    let shared = theirs.store.last_snapshot("x").unwrap().unwrap();
    assert_eq!(shared.samples, 5000);

    for restored in [Some(&shared), None] {
        let db = temp_db(&format!("taken-{}", restored.is_some()));
        let st = AppState::open_with(Some(&db), limits, None).unwrap();
        // Created here at an older sequence than the cluster's creation: a roll-back to
        // no snapshot must go to where the restore put the axis, not to here.
        axis::create_at(&st, &req, 3).unwrap();
        let a = st.axis("x").unwrap();
        let (from, samples) = match restored {
            Some(s) => (5, s.samples),
            None => (0, 0),
        };
        // A task whose lease was lost meanwhile restores nothing.
        assert!(!axis::restore_to(&st, &a, restored, seq(from) - 1, || false).unwrap());
        assert_eq!(served(&a), (0, 3), "a lost lease changes nothing");
        assert!(axis::restore_to(&st, &a, restored, seq(from) - 1, || true).unwrap());
        assert_eq!(served(&a), (samples, seq(from) - 1));
        // The store refuses the next snapshot: the message after the restore is applied,
        // its snapshot fails, the axis goes back.
        let sql = rusqlite::Connection::open(&db).unwrap();
        sql.execute_batch(
            "CREATE TRIGGER refuse AFTER INSERT ON snapshots
               BEGIN SELECT RAISE(ABORT, 'refused by the test'); END;",
        )
        .unwrap();
        apply(&st, &a, from);
        assert!(axis::snapshot(&st, &a, SnapshotPolicy::WhenDue).is_err());
        assert_eq!(
            served(&a),
            (samples, seq(from) - 1),
            "restored from {:?} samples: back where the restore put it",
            restored.map(|s| s.samples)
        );
        // With room again: the stream read again from there, each message once.
        sql.execute_batch("DROP TRIGGER refuse").unwrap();
        for k in from..messages.len() {
            apply(&st, &a, k);
            axis::snapshot(&st, &a, SnapshotPolicy::WhenDue).unwrap();
        }
        assert_eq!(
            served(&a),
            (
                samples + 1000 * (messages.len() - from) as u64,
                seq(messages.len() - 1)
            )
        );
        assert_eq!(
            st.store.last_snapshot("x").unwrap().unwrap().samples,
            samples + 1000 * (messages.len() - from) as u64
        );
        // A message the axis holds is a duplicate, nothing applied twice.
        assert!(matches!(
            axis::apply_sequenced(&st, &a, messages[from], seq(from), || true).unwrap(),
            Sequenced::Duplicate { .. }
        ));
    }
}

/// Issue 16, a review finding: an axis task whose lease was lost while it waited for the
/// axis's ingest lock applied its message onto what the axis's next owner had restored.
/// The lease is asked again under the lock: nothing is applied.
#[test]
fn a_message_of_a_lost_lease_is_not_applied() {
    use flexid::service::axis::{self, Sequenced};
    use flexid::service::wire::CreateAxis;
    let st = flexid::service::AppState::open(None).unwrap();
    let req: CreateAxis =
        serde_json::from_value(json!({"id": "x", "sample_period_s": 1e-4})).unwrap();
    axis::create_at(&st, &req, 0).unwrap();
    let a = st.axis("x").unwrap();
    let samples = traverse(0.1);
    let out = axis::apply_sequenced(&st, &a, &samples, 1, || false).unwrap();
    assert_eq!(out, Sequenced::NotOwned);
    assert_eq!(a.summary().unwrap().samples, 0);
    assert_eq!(a.stream_seq.load(std::sync::atomic::Ordering::Acquire), 0);
}

/// Issue 16, "the estimate continues": a restored axis (a restart of the process, a
/// takeover in a cluster) used to start its EKF afresh from the observer's parameters with
/// the wide prior of a new axis; a taken-over axis ended 1.79 % off the plant's frequency
/// against 0.11 % on the axes that stayed. Now the snapshot keeps the EKF's σ where its
/// status was trusted and the resumed EKF starts from its own estimate with twice that σ
/// as its prior (`docs/model.md` §13.4): at the restore it reports what the snapshot held,
/// and after the rest of the recording it is as close to the truth as the EKF that never
/// stopped.
#[test]
fn a_restored_axis_continues_its_ekf_estimate() {
    use flexid::service::axis::{self, Delivery, SnapshotPolicy};
    use flexid::service::{AppState, Limits};
    let (samples, truth) = traverse_with_truth(6.0);
    let half = samples.len() / 2;
    let req: flexid::service::wire::CreateAxis =
        serde_json::from_value(json!({"id": "x", "sample_period_s": 1e-4})).unwrap();
    let db = temp_db("continues");
    let ekf_of = |a: &axis::Axis| a.pipeline.lock().unwrap().ekf().unwrap();

    let st = AppState::open_with(Some(&db), Limits::default(), None).unwrap();
    axis::create(&st, &req).unwrap();
    let a = st.axis("x").unwrap();
    axis::apply_now(&st, &a, &samples[..half], Delivery::Batch, None).unwrap();
    axis::snapshot(&st, &a, SnapshotPolicy::Always).unwrap();
    let before = ekf_of(&a);
    assert!(before.status.is_trusted(), "{before:?}");
    // The EKF that never stops.
    axis::apply_now(&st, &a, &samples[half..], Delivery::Batch, None).unwrap();
    let straight = ekf_of(&a);
    drop((a, st));

    let st = AppState::open_with(Some(&db), Limits::default(), None).unwrap();
    let a = st.axis("x").unwrap();
    let resumed = ekf_of(&a);
    let rel = |e: &flexid::ident::Estimate| e.std.wn_rad_s / e.params.wn();
    assert!(
        (resumed.params.wn() / before.params.wn() - 1.0).abs() < 1e-9,
        "resumed at {} rad/s, the snapshot held {}",
        resumed.params.wn(),
        before.params.wn()
    );
    // Twice the σ held, within [0.5 %, 5 %] of wn (the restart's cap and a tenth of it).
    let prior = (2.0 * rel(&before)).clamp(0.005, 0.05);
    assert!(
        (rel(&resumed) / prior - 1.0).abs() < 0.02,
        "prior σ {} against {prior}",
        rel(&resumed)
    );
    axis::apply_now(&st, &a, &samples[half..], Delivery::Batch, None).unwrap();
    let after = ekf_of(&a);
    let err = |e: &flexid::ident::Estimate| (e.params.wn() / truth.wn_rad_s - 1.0).abs();
    println!(
        "wn error at the end: resumed {:.3} %, never stopped {:.3} %",
        100.0 * err(&after),
        100.0 * err(&straight)
    );
    assert!(
        err(&after) <= 2.0 * err(&straight) + 0.002,
        "resumed {:.3} %, never stopped {:.3} %",
        100.0 * err(&after),
        100.0 * err(&straight)
    );
}
