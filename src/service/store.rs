//! The embedded SQLite store (WAL): axes, parameter snapshots, swaps and alarms.
//!
//! Every write is a short transaction; a snapshot acknowledged to a client has been
//! committed. After a restart, clean or not, each axis resumes from its last snapshot.

use rusqlite::{Connection, OptionalExtension, params};
use std::path::Path;
use std::sync::Mutex;

/// The store. `std::sync::Mutex`: held only for one short statement, never across an
/// await.
pub struct Store {
    conn: Mutex<Connection>,
}

/// An axis as stored: its id and its creation request (JSON).
#[derive(Debug, Clone, PartialEq)]
pub struct StoredAxis {
    /// Axis id.
    pub id: String,
    /// The creation request, as JSON.
    pub config: String,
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
    /// The estimates, as JSON (`{ekf: {...}, rls: {...}, observer: {...}}`).
    pub params: String,
}

fn db_err(e: rusqlite::Error) -> String {
    format!("store: {e}")
}

impl Store {
    /// Opens (creating if needed) the database at `path`, or an in-memory one.
    pub fn open(path: Option<&Path>) -> Result<Self, String> {
        let conn = match path {
            Some(p) => Connection::open(p).map_err(db_err)?,
            None => Connection::open_in_memory().map_err(db_err)?,
        };
        conn.execute_batch(
            "PRAGMA journal_mode = WAL;
             PRAGMA synchronous = NORMAL;
             CREATE TABLE IF NOT EXISTS axes (id TEXT PRIMARY KEY, config TEXT NOT NULL);
             CREATE TABLE IF NOT EXISTS snapshots (
                 axis TEXT NOT NULL, t REAL NOT NULL, samples INTEGER NOT NULL, params TEXT NOT NULL,
                 PRIMARY KEY (axis, samples));
             CREATE TABLE IF NOT EXISTS swaps (
                 axis TEXT NOT NULL, t REAL NOT NULL, version INTEGER NOT NULL, params TEXT NOT NULL);
             CREATE TABLE IF NOT EXISTS alarms (
                 axis TEXT NOT NULL, t REAL NOT NULL, parameter TEXT NOT NULL, z REAL NOT NULL,
                 expected REAL NOT NULL, observed REAL NOT NULL, position_m REAL NOT NULL);",
        )
        .map_err(db_err)?;
        Ok(Self {
            conn: Mutex::new(conn),
        })
    }

    fn with<T>(&self, f: impl FnOnce(&Connection) -> rusqlite::Result<T>) -> Result<T, String> {
        let conn = self
            .conn
            .lock()
            .map_err(|_| "store: poisoned lock".to_string())?;
        f(&conn).map_err(db_err)
    }

    /// Records a new axis.
    pub fn add_axis(&self, id: &str, config: &str) -> Result<(), String> {
        self.with(|c| {
            c.execute(
                "INSERT OR REPLACE INTO axes (id, config) VALUES (?1, ?2)",
                params![id, config],
            )
            .map(|_| ())
        })
    }

    /// Forgets an axis and everything about it.
    pub fn remove_axis(&self, id: &str) -> Result<(), String> {
        self.with(|c| {
            for table in [
                "axes WHERE id",
                "snapshots WHERE axis",
                "swaps WHERE axis",
                "alarms WHERE axis",
            ] {
                c.execute(&format!("DELETE FROM {table} = ?1"), params![id])?;
            }
            Ok(())
        })
    }

    /// Every axis.
    pub fn axes(&self) -> Result<Vec<StoredAxis>, String> {
        self.with(|c| {
            let mut st = c.prepare("SELECT id, config FROM axes ORDER BY id")?;
            let rows = st.query_map([], |r| {
                Ok(StoredAxis {
                    id: r.get(0)?,
                    config: r.get(1)?,
                })
            })?;
            rows.collect()
        })
    }

    /// Stores a snapshot (committed when this returns).
    pub fn add_snapshot(&self, s: &Snapshot) -> Result<(), String> {
        self.with(|c| {
            c.execute(
                "INSERT OR REPLACE INTO snapshots (axis, t, samples, params) VALUES (?1, ?2, ?3, ?4)",
                params![s.axis, s.t, s.samples as i64, s.params],
            )
            .map(|_| ())
        })
    }

    /// The last snapshot of an axis.
    pub fn last_snapshot(&self, axis: &str) -> Result<Option<Snapshot>, String> {
        self.with(|c| {
            c.query_row(
                "SELECT axis, t, samples, params FROM snapshots WHERE axis = ?1 ORDER BY samples DESC LIMIT 1",
                params![axis],
                |r| Ok(Snapshot { axis: r.get(0)?, t: r.get(1)?, samples: r.get::<_, i64>(2)? as u64, params: r.get(3)? }),
            )
            .optional()
        })
    }

    /// Stores a swap.
    pub fn add_swap(&self, axis: &str, t: f64, version: u64, params: &str) -> Result<(), String> {
        self.with(|c| {
            c.execute(
                "INSERT INTO swaps (axis, t, version, params) VALUES (?1, ?2, ?3, ?4)",
                params![axis, t, version as i64, params],
            )
            .map(|_| ())
        })
    }

    /// Stores an alarm.
    pub fn add_alarm(&self, axis: &str, a: &crate::ident::drift::Alarm) -> Result<(), String> {
        self.with(|c| {
            c.execute(
                "INSERT INTO alarms (axis, t, parameter, z, expected, observed, position_m) VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7)",
                params![axis, a.t, a.parameter, a.z, a.expected, a.observed, a.position_m],
            )
            .map(|_| ())
        })
    }

    /// Moves the write-ahead log into the database file (on shutdown).
    pub fn checkpoint(&self) -> Result<(), String> {
        self.with(|c| c.execute_batch("PRAGMA wal_checkpoint(TRUNCATE);"))
    }

    /// Every snapshot of an axis as `(samples, t)`, oldest first.
    pub fn snapshots(&self, axis: &str) -> Result<Vec<(u64, f64)>, String> {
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
    pub fn counts(&self, axis: &str) -> Result<(u64, u64, u64), String> {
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
