//! The embedded SQLite store (WAL): axes, parameter snapshots, swaps and alarms.
//!
//! Every write is a short transaction; a snapshot acknowledged to a client has been
//! committed. Snapshot commits of several axes at once share one transaction and its
//! fsync (`group.rs`: group commit). After a restart, clean or not, each axis resumes from
//! its last snapshot.
//!
//! A snapshot row holds a [`SnapshotRecord`] (versioned JSON, independent of any HTTP
//! body). Rows written before it existed hold the `/parameters` document; they are
//! migrated when read.
//!
//! About 470 lines of store and 60 of its tests; group commit and its tests in `group/`.

mod group;

pub use group::CommitStats;

use super::error::StoreError;
use super::wire::Params;
use crate::ident::Estimate;
use crate::model::ModalParams;
use crate::pipeline::AxisPipeline;
use rusqlite::{Connection, OptionalExtension, params};
use serde::{Deserialize, Serialize};
use std::path::Path;
use std::sync::Mutex;

/// The store. `std::sync::Mutex`: held only for one short statement or transaction,
/// never across an await.
pub struct Store {
    conn: Mutex<Connection>,
    /// The database file (`None`: in memory): where a failed write is asked whether the
    /// store's file system has turned read-only.
    path: Option<std::path::PathBuf>,
    retention: Mutex<Retention>,
    /// Snapshot commits waiting for, or in, a group transaction (taken before `conn`).
    group: group::GroupCommit,
}

/// What the store keeps of each axis; older rows are pruned as each snapshot is committed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Retention {
    /// The newest snapshots kept.
    pub snapshots: u64,
    /// Besides, the first snapshot of each hour (of the axis's time) for this many days.
    pub hourly_days: f64,
    /// The newest swaps kept.
    pub swaps: u64,
    /// The newest drift alarms kept.
    pub alarms: u64,
}

impl Default for Retention {
    fn default() -> Self {
        Self {
            snapshots: 100,
            hourly_days: 30.0,
            swaps: 1000,
            alarms: 1000,
        }
    }
}

/// An axis as stored: its id and its creation request (JSON).
#[derive(Debug, Clone, PartialEq)]
pub struct StoredAxis {
    /// Axis id.
    pub id: String,
    /// The creation request, as JSON.
    pub config: String,
    /// Its generation: a number given once per creation (0 for axes of before).
    pub generation: u64,
}

/// Modal parameters as a snapshot keeps them (SI, the names of the wire).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ModalRecord {
    /// Natural frequency [rad/s].
    pub wn_rad_s: f64,
    /// Damping ratio.
    pub xi: f64,
    /// Slide mass [kg].
    pub m1_kg: f64,
    /// Mass ratio `M2/M1`.
    pub mu: f64,
}

impl From<&ModalParams> for ModalRecord {
    fn from(p: &ModalParams) -> Self {
        Self {
            wn_rad_s: p.wn(),
            xi: p.xi(),
            m1_kg: p.m1(),
            mu: p.mu(),
        }
    }
}

impl ModalRecord {
    /// The parameters, if still physical.
    pub fn params(&self) -> Option<ModalParams> {
        ModalParams::new(self.wn_rad_s, self.xi, self.m1_kg, self.mu).ok()
    }
}

/// What a snapshot keeps of an axis: the observer's parameters (what a restart warm-starts
/// from) and the identifiers' last estimates.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SnapshotRecord {
    /// The record's format ([`SnapshotRecord::VERSION`]).
    pub version: u32,
    /// The observer's parameters.
    pub observer: ModalRecord,
    /// The observer's matrix version.
    pub observer_version: u64,
    /// The EKF's parameters, when it runs.
    pub ekf: Option<ModalRecord>,
    /// The RLS's parameters, when it runs.
    pub rls: Option<ModalRecord>,
    /// The EKF's relative standard deviations (`wn`, `xi`, `M1`, `mu`), when its status was
    /// trusted: a resumed EKF starts from [`Self::ekf`] with them as its prior
    /// (`docs/model.md` §13.4). Absent in records of before.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ekf_rel_std: Option<[f64; 4]>,
    /// The stream sequence of the last message its samples include (a worker of a
    /// cluster): where a replay of the stream resumes. Absent in single-process mode.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stream_seq: Option<u64>,
}

/// A row of before [`SnapshotRecord`]: the `/parameters` document (only what restoring
/// needs is read).
#[derive(Deserialize)]
struct LegacyRecord {
    observer: LegacyObserver,
    #[serde(default)]
    ekf: Option<ModalRecord>,
    #[serde(default)]
    rls: Option<ModalRecord>,
}

#[derive(Deserialize)]
struct LegacyObserver {
    #[serde(flatten)]
    params: ModalRecord,
    #[serde(default)]
    version: u64,
}

#[derive(Deserialize)]
struct Versioned {
    version: Option<u32>,
}

impl SnapshotRecord {
    /// The format written now.
    pub const VERSION: u32 = 1;

    /// The record of an axis's pipeline now.
    pub fn of(p: &AxisPipeline) -> Self {
        let set = p.observer().set();
        let modal = |e: Option<Estimate>| e.map(|e| ModalRecord::from(&e.params));
        Self {
            version: Self::VERSION,
            observer: ModalRecord::from(&set.params),
            observer_version: set.version,
            ekf: modal(p.ekf()),
            rls: modal(p.rls()),
            ekf_rel_std: p.ekf_resumable().map(|e| {
                let (q, s) = (&e.params, &e.std);
                [
                    s.wn_rad_s / q.wn(),
                    s.xi / q.xi(),
                    s.m1_kg / q.m1(),
                    s.mu / q.mu(),
                ]
            }),
            stream_seq: None,
        }
    }

    /// Reads a stored row: a record of this version, or a row of before records (the
    /// `/parameters` document), migrated.
    pub fn read(text: &str) -> Result<Self, StoreError> {
        match serde_json::from_str::<Versioned>(text)?.version {
            Some(Self::VERSION) => Ok(serde_json::from_str(text)?),
            Some(v) => Err(StoreError::UnknownVersion(v)),
            None => {
                let old: LegacyRecord = serde_json::from_str(text)?;
                Ok(Self {
                    version: Self::VERSION,
                    observer: old.observer.params,
                    observer_version: old.observer.version,
                    ekf: old.ekf,
                    rls: old.rls,
                    ekf_rel_std: None,
                    stream_seq: None,
                })
            }
        }
    }
}

/// A parameter snapshot.
#[derive(Debug, Clone, PartialEq)]
pub struct Snapshot {
    /// Axis id.
    pub axis: String,
    /// Time of the last sample [s].
    pub t: f64,
    /// Samples applied so far.
    pub samples: u64,
    /// What it keeps; `None` when the stored row could not be read (logged).
    pub record: Option<SnapshotRecord>,
}

/// One alarm as the store keeps it (what [`Store::commit_snapshot`] writes).
pub type AlarmRow = crate::ident::drift::Alarm;

/// One swap as the store keeps it: `(t, version, params)`.
pub type SwapRow = (f64, u64, ModalParams);

/// Whether the file system of the store at `path` refuses writes as read-only (`EROFS`):
/// asked by creating, and removing, a file of this process's own beside it, under a name
/// new to each call ([`probe_name`]).
fn read_only_at(path: &Path) -> bool {
    read_only_probe(|| probe_name(path))
}

/// A name beside `path` no probe had before: `<db>.probe-<pid>-<count>-<ns>`. The pid
/// alone is not enough: a probe left by a crash (a container's process has the same pid
/// at every start) would make `create_new` fail with `EEXIST`, which a read-only file
/// system answers before `EROFS`, and the store read as full for good.
fn probe_name(path: &Path) -> std::path::PathBuf {
    static COUNT: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let n = COUNT.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let ns = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos());
    let mut probe = path.as_os_str().to_owned();
    probe.push(format!(".probe-{}-{n}-{ns}", std::process::id()));
    probe.into()
}

/// [`read_only_at`] over the names `next` gives: a name already taken (`AlreadyExists`)
/// is tried again with the next, a few times.
fn read_only_probe(mut next: impl FnMut() -> std::path::PathBuf) -> bool {
    for _ in 0..8 {
        let probe = next();
        match std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&probe)
        {
            Ok(_) => {
                let _ = std::fs::remove_file(&probe);
                return false;
            }
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => continue,
            Err(e) => return e.kind() == std::io::ErrorKind::ReadOnlyFilesystem,
        }
    }
    false
}

impl Store {
    /// Opens (creating if needed) the database at `path`, or an in-memory one, and proves
    /// it writable: a store that cannot take a write is refused here, at start, rather than
    /// at the first acknowledgement.
    ///
    /// Commits are `synchronous = FULL`: in WAL mode each commit (a created or deleted axis,
    /// an acknowledged snapshot) is on disk when it returns, across a power loss too.
    pub fn open(path: Option<&Path>) -> Result<Self, StoreError> {
        if let Some(p) = path
            && let Ok(meta) = std::fs::metadata(p)
            && meta.is_file()
            && meta.len() == 0
        {
            // SQLite takes a zero-byte file for a new database: it is more likely a store
            // lost (truncated) than one never used.
            return Err(StoreError::Empty(p.to_path_buf()));
        }
        let conn = match path {
            Some(p) => Connection::open(p)?,
            None => Connection::open_in_memory()?,
        };
        let not_writable = |e: rusqlite::Error| match path {
            Some(p) => StoreError::NotWritable {
                path: p.to_path_buf(),
                cause: e,
            },
            None => StoreError::Sqlite(e),
        };
        conn.busy_timeout(std::time::Duration::from_secs(2))?;
        Self::prepare(&conn).map_err(not_writable)?;
        Ok(Self {
            conn: Mutex::new(conn),
            path: path.map(Path::to_path_buf),
            retention: Mutex::new(Retention::default()),
            group: group::GroupCommit::default(),
        })
    }

    /// `synchronous = FULL` (`true`, the default: each commit on disk when it returns) or
    /// `NORMAL` (`false`: a commit can be lost on power failure, not on a crash of the
    /// process; about 400 times cheaper on this project's machine, see BENCHMARKS.md).
    pub fn set_durable(&self, durable: bool) -> Result<(), StoreError> {
        let mode = if durable { "FULL" } else { "NORMAL" };
        self.with(|c| c.execute_batch(&format!("PRAGMA synchronous = {mode};")))
    }

    /// Keeps what `retention` says from the next snapshot on.
    pub fn set_retention(&self, retention: Retention) {
        if let Ok(mut r) = self.retention.lock() {
            *r = retention;
        }
    }

    /// The schema (created or migrated) and the proof of writability: a committed write.
    fn prepare(conn: &Connection) -> rusqlite::Result<()> {
        conn.execute_batch(
            "PRAGMA auto_vacuum = INCREMENTAL;
             PRAGMA journal_mode = WAL;
             PRAGMA synchronous = FULL;
             PRAGMA foreign_keys = OFF;
             CREATE TABLE IF NOT EXISTS axes (id TEXT PRIMARY KEY, config TEXT NOT NULL);
             CREATE TABLE IF NOT EXISTS snapshots (
                 axis TEXT NOT NULL, t REAL NOT NULL, samples INTEGER NOT NULL, params TEXT NOT NULL,
                 PRIMARY KEY (axis, samples));
             CREATE TABLE IF NOT EXISTS swaps (
                 axis TEXT NOT NULL, t REAL NOT NULL, version INTEGER NOT NULL, params TEXT NOT NULL);
             CREATE TABLE IF NOT EXISTS alarms (
                 axis TEXT NOT NULL, t REAL NOT NULL, parameter TEXT NOT NULL, z REAL NOT NULL,
                 expected REAL NOT NULL, observed REAL NOT NULL, position_m REAL NOT NULL);
             CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value INTEGER NOT NULL);
             CREATE INDEX IF NOT EXISTS swaps_axis ON swaps (axis);
             CREATE INDEX IF NOT EXISTS alarms_axis ON alarms (axis);",
        )?;
        // Stores of before generations: every axis is of generation 0.
        let has_generation = conn
            .prepare("SELECT 1 FROM pragma_table_info('axes') WHERE name = 'generation'")?
            .exists([])?;
        if !has_generation {
            conn.execute_batch(
                "ALTER TABLE axes ADD COLUMN generation INTEGER NOT NULL DEFAULT 0;",
            )?;
        }
        conn.execute(
            "INSERT INTO meta (key, value) VALUES ('opened', 1)
             ON CONFLICT (key) DO UPDATE SET value = value + 1",
            [],
        )?;
        Ok(())
    }

    fn with<T>(&self, f: impl FnOnce(&Connection) -> rusqlite::Result<T>) -> Result<T, StoreError> {
        let conn = self.conn.lock().map_err(|_| StoreError::Poisoned)?;
        f(&conn).map_err(|e| self.classify(e.into()))
    }

    fn with_mut<T>(
        &self,
        f: impl FnOnce(&mut Connection) -> Result<T, StoreError>,
    ) -> Result<T, StoreError> {
        let mut conn = self.conn.lock().map_err(|_| StoreError::Poisoned)?;
        f(&mut conn).map_err(|e| self.classify(e))
    }

    /// `e`, or [`StoreError::ReadOnly`] when it is an I/O failure of SQLite on a file
    /// system that has turned read-only meanwhile (remounted read-only by the kernel after
    /// a disk error, or by an operator). SQLite reports a write refused with `EROFS` as an
    /// I/O error like any other (`SQLITE_IOERR_WRITE`, `_FSYNC`…), which alone would read
    /// as no room: the store's directory is asked, by creating (and removing) a file of
    /// its own beside the database. The database and its `-wal` and `-shm` files are not
    /// opened: closing a second descriptor of them would drop SQLite's POSIX locks.
    fn classify(&self, e: StoreError) -> StoreError {
        use rusqlite::ErrorCode as C;
        let io = |c: &rusqlite::Error| {
            matches!(c, rusqlite::Error::SqliteFailure(f, _)
                if matches!(f.code, C::SystemIoFailure | C::DiskFull | C::CannotOpen))
        };
        match (e, &self.path) {
            (StoreError::Sqlite(cause), Some(path)) if io(&cause) && read_only_at(path) => {
                // The whole path in the log; the error, which reaches the answer's
                // `detail`, names only the file: a client is not told where the store is.
                tracing::error!(
                    path = %path.display(),
                    cause = %cause,
                    "the store's file system has turned read-only"
                );
                StoreError::ReadOnly {
                    path: path
                        .file_name()
                        .map_or_else(|| "the store".into(), Into::into),
                    cause,
                }
            }
            (e, _) => e,
        }
    }

    /// Records a new axis and returns its generation, a number never given before in this
    /// store. Whatever rows an earlier axis of the same id left are removed with it: a new
    /// axis starts empty.
    pub fn add_axis(&self, id: &str, config: &str) -> Result<u64, StoreError> {
        self.with_mut(|c| {
            let tx = c.transaction_with_behavior(rusqlite::TransactionBehavior::Immediate)?;
            let generation: i64 = tx.query_row(
                "INSERT INTO meta (key, value) VALUES ('generation', 1)
                 ON CONFLICT (key) DO UPDATE SET value = value + 1 RETURNING value",
                [],
                |r| r.get(0),
            )?;
            for table in ["snapshots", "swaps", "alarms"] {
                tx.execute(&format!("DELETE FROM {table} WHERE axis = ?1"), params![id])?;
            }
            tx.execute(
                "INSERT OR REPLACE INTO axes (id, config, generation) VALUES (?1, ?2, ?3)",
                params![id, config, generation],
            )?;
            tx.commit()?;
            Ok(generation as u64)
        })
    }

    /// Forgets an axis and everything about it, in one transaction.
    pub fn remove_axis(&self, id: &str) -> Result<(), StoreError> {
        self.with_mut(|c| {
            let tx = c.transaction_with_behavior(rusqlite::TransactionBehavior::Immediate)?;
            for table in [
                "axes WHERE id",
                "snapshots WHERE axis",
                "swaps WHERE axis",
                "alarms WHERE axis",
            ] {
                tx.execute(&format!("DELETE FROM {table} = ?1"), params![id])?;
            }
            tx.commit()?;
            Ok(())
        })
    }

    /// The generation of the axis `id` in the store, `None` when it has no row.
    pub fn generation(&self, id: &str) -> Result<Option<u64>, StoreError> {
        self.with(|c| {
            c.query_row(
                "SELECT generation FROM axes WHERE id = ?1",
                params![id],
                |r| r.get::<_, i64>(0),
            )
            .optional()
            .map(|g| g.map(|g| g as u64))
        })
    }

    /// Commits a snapshot of the axis `id` of `generation`, with the swaps and alarms that
    /// came since the last one, all or nothing (durable when this returns).
    /// [`StoreError::Gone`] when the store holds no axis `id` of that generation (deleted,
    /// or deleted and created again): nothing is written for it.
    ///
    /// Concurrent calls (other axes, other threads) share one transaction and its fsync,
    /// each in its own savepoint (`group.rs`): one caller leads the group, the others
    /// wait for its commit. The record is serialised here, before any lock.
    pub fn commit_snapshot(
        &self,
        id: &str,
        generation: u64,
        snapshot: (f64, u64, &SnapshotRecord),
        swaps: &[SwapRow],
        alarms: &[AlarmRow],
    ) -> Result<(), StoreError> {
        let (t, samples, record) = snapshot;
        let job = group::Job {
            id: id.to_string(),
            generation,
            t,
            samples,
            record: serde_json::to_string(record)?,
            swaps: swaps
                .iter()
                .map(|(t, v, p)| Ok((*t, *v, serde_json::to_string(&Params::from(p))?)))
                .collect::<Result<_, serde_json::Error>>()?,
            alarms: alarms.to_vec(),
            keep: self.retention.lock().map(|r| *r).unwrap_or_default(),
        };
        self.group
            .submit(job, &self.conn)
            .map_err(|e| self.classify(e))
    }

    /// What group commit has done since the store opened: transactions against snapshot
    /// commits.
    pub fn commit_stats(&self) -> CommitStats {
        self.group.stats()
    }

    /// Removes what `keep` does not keep of the axis `id`, whose last sample is at `t`.
    fn prune(c: &Connection, id: &str, t: f64, keep: &Retention) -> rusqlite::Result<()> {
        c.execute(
            "DELETE FROM snapshots WHERE axis = ?1
               AND samples NOT IN (SELECT samples FROM snapshots WHERE axis = ?1 ORDER BY samples DESC LIMIT ?2)
               AND NOT (t >= ?3 AND samples IN
                   (SELECT MIN(samples) FROM snapshots WHERE axis = ?1 GROUP BY CAST(t / 3600 AS INTEGER)))",
            params![id, keep.snapshots as i64, t - keep.hourly_days * 86_400.0],
        )?;
        for (table, n) in [("swaps", keep.swaps), ("alarms", keep.alarms)] {
            c.execute(
                &format!(
                    "DELETE FROM {table} WHERE axis = ?1 AND rowid NOT IN
                       (SELECT rowid FROM {table} WHERE axis = ?1 ORDER BY rowid DESC LIMIT ?2)"
                ),
                params![id, n as i64],
            )?;
        }
        Ok(())
    }

    /// Every axis.
    pub fn axes(&self) -> Result<Vec<StoredAxis>, StoreError> {
        self.with(|c| {
            let mut st = c.prepare("SELECT id, config, generation FROM axes ORDER BY id")?;
            let rows = st.query_map([], |r| {
                Ok(StoredAxis {
                    id: r.get(0)?,
                    config: r.get(1)?,
                    generation: r.get::<_, i64>(2)? as u64,
                })
            })?;
            rows.collect()
        })
    }

    /// The last snapshot of an axis (a row of before [`SnapshotRecord`] migrated).
    pub fn last_snapshot(&self, axis: &str) -> Result<Option<Snapshot>, StoreError> {
        let row = self.with(|c| {
            c.query_row(
                "SELECT axis, t, samples, params FROM snapshots WHERE axis = ?1 ORDER BY samples DESC LIMIT 1",
                params![axis],
                |r| Ok((r.get::<_, String>(0)?, r.get::<_, f64>(1)?, r.get::<_, i64>(2)? as u64, r.get::<_, String>(3)?)),
            )
            .optional()
        })?;
        Ok(row.map(|(axis, t, samples, text)| {
            let record = SnapshotRecord::read(&text)
                .inspect_err(
                    |e| tracing::warn!(%axis, samples, error = %e, "unreadable snapshot record"),
                )
                .ok();
            Snapshot {
                axis,
                t,
                samples,
                record,
            }
        }))
    }

    /// Moves the write-ahead log into the database file (on shutdown).
    pub fn checkpoint(&self) -> Result<(), StoreError> {
        self.with(|c| {
            c.execute_batch("PRAGMA incremental_vacuum; PRAGMA wal_checkpoint(TRUNCATE);")
        })
    }

    /// Every snapshot of an axis as `(samples, t)`, oldest first.
    pub fn snapshots(&self, axis: &str) -> Result<Vec<(u64, f64)>, StoreError> {
        self.with(|c| {
            let mut st =
                c.prepare("SELECT samples, t FROM snapshots WHERE axis = ?1 ORDER BY samples")?;
            let rows = st.query_map(params![axis], |r| {
                Ok((r.get::<_, i64>(0)? as u64, r.get(1)?))
            })?;
            rows.collect()
        })
    }

    /// Counts of stored rows `(snapshots, swaps, alarms)` for an axis.
    pub fn counts(&self, axis: &str) -> Result<(u64, u64, u64), StoreError> {
        self.with(|c| {
            let count = |table: &str| -> rusqlite::Result<u64> {
                c.query_row(
                    &format!("SELECT COUNT(*) FROM {table} WHERE axis = ?1"),
                    params![axis],
                    |r| r.get::<_, i64>(0),
                )
                .map(|n| n as u64)
            };
            Ok((count("snapshots")?, count("swaps")?, count("alarms")?))
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_probe_name_taken_is_tried_again_with_a_new_one() {
        let dir = std::env::temp_dir().join(format!("flexid-store-probe-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let db = dir.join("s.db");
        // Every call its own name, none the bare pid's.
        let (a, b) = (probe_name(&db), probe_name(&db));
        assert_ne!(a, b);
        let pid = format!("s.db.probe-{}", std::process::id());
        assert_ne!(a.file_name().unwrap().to_str().unwrap(), pid);
        // A leftover under the first name: the second is tried, and removed.
        let leftover = dir.join("leftover");
        std::fs::write(&leftover, b"").unwrap();
        let fresh = dir.join("fresh");
        let mut names = vec![fresh.clone(), leftover.clone()];
        let mut tried = 0;
        assert!(!read_only_probe(|| {
            tried += 1;
            names.pop().unwrap()
        }));
        assert_eq!(tried, 2);
        assert!(leftover.exists() && !fresh.exists());
        // A writable directory is not read-only, a leftover of the old name beside it.
        std::fs::write(dir.join(pid), b"").unwrap();
        assert!(!read_only_at(&db));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn commits_are_full_unless_told_normal() {
        let dir = std::env::temp_dir().join(format!("flexid-store-sync-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let store = Store::open(Some(&dir.join("s.db"))).unwrap();
        let mode = |s: &Store| {
            s.with(|c| c.query_row("PRAGMA synchronous", [], |r| r.get::<_, i64>(0)))
                .unwrap()
        };
        assert_eq!(mode(&store), 2, "FULL");
        store.set_durable(false).unwrap();
        assert_eq!(mode(&store), 1, "NORMAL");
        drop(store);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_record_reads_back_and_a_parameters_document_is_migrated() {
        let p = ModalParams::from_fn_hz(40.0, 0.06, 40.0, 0.8).unwrap();
        let r = SnapshotRecord {
            version: 1,
            observer: ModalRecord::from(&p),
            observer_version: 7,
            ekf: Some(ModalRecord::from(&p)),
            rls: None,
            ekf_rel_std: Some([0.001, 0.02, 0.0005, 0.003]),
            stream_seq: None,
        };
        let text = serde_json::to_string(&r).unwrap();
        assert_eq!(SnapshotRecord::read(&text).unwrap(), r);
        // A worker's record carries the stream sequence its samples reach.
        let seq = SnapshotRecord {
            stream_seq: Some(4711),
            ..r.clone()
        };
        let text = serde_json::to_string(&seq).unwrap();
        assert!(text.contains("\"stream_seq\":4711"), "{text}");
        assert_eq!(SnapshotRecord::read(&text).unwrap(), seq);
        // A record of before the EKF's σ was kept (or of an EKF not trusted) has none.
        let untrusted = SnapshotRecord {
            ekf_rel_std: None,
            ..r.clone()
        };
        let text = serde_json::to_string(&untrusted).unwrap();
        assert!(!text.contains("ekf_rel_std"), "{text}");
        assert_eq!(SnapshotRecord::read(&text).unwrap(), untrusted);
        // What a row held before records: the `/parameters` document.
        let old = r#"{"axis":"a","samples":20000,"t":1.9999,"active":"ekf",
            "ekf":{"status":"converged","wn_rad_s":251.3,"fn_hz":40.0,"xi":0.06,"m1_kg":40.0,"mu":0.8,"m2_kg":32.0,
                   "std":{"wn_rad_s":0.1,"xi":0.001,"m1_kg":0.1,"mu":0.01},
                   "figures":{"nis":1.0,"excitation":1.0,"excitation_threshold":0.1,"resets":0}},
            "rls":null,
            "observer":{"wn_rad_s":250.0,"fn_hz":39.79,"xi":0.05,"m1_kg":41.0,"mu":0.7,"version":3,"swaps":2},
            "truth":null,"u_m":0.1,"health":[]}"#;
        let m = SnapshotRecord::read(old).unwrap();
        assert_eq!(m.version, SnapshotRecord::VERSION);
        assert_eq!(
            m.observer,
            ModalRecord {
                wn_rad_s: 250.0,
                xi: 0.05,
                m1_kg: 41.0,
                mu: 0.7
            }
        );
        assert_eq!(m.observer_version, 3);
        assert_eq!(m.ekf.map(|e| e.wn_rad_s), Some(251.3));
        assert_eq!(m.rls, None);
        assert!(matches!(
            SnapshotRecord::read(r#"{"version": 2}"#),
            Err(StoreError::UnknownVersion(2))
        ));
        assert!(SnapshotRecord::read("{}").is_err());
    }
}
