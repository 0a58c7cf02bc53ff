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
//! The store and its tests here; the snapshot's record and its migration in `record.rs`,
//! the read-only probe in `probe.rs`, group commit and its tests in `group/`.

mod group;
mod probe;
mod record;

pub use group::CommitStats;
pub use record::{ModalRecord, Snapshot, SnapshotRecord};

use super::error::StoreError;
use super::wire::Params;
use crate::model::ModalParams;
use probe::read_only_at;
use rusqlite::{Connection, OptionalExtension, params};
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

/// One alarm as the store keeps it (what [`Store::commit_snapshot`] writes).
pub type AlarmRow = crate::ident::drift::Alarm;

/// One swap as the store keeps it: `(t, version, params)`.
pub type SwapRow = (f64, u64, ModalParams);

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
}
