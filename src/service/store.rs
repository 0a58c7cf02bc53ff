//! The embedded SQLite store (WAL): axes, parameter snapshots, swaps and alarms.
//!
//! Every write is a short transaction; a snapshot acknowledged to a client has been
//! committed. After a restart, clean or not, each axis resumes from its last snapshot.
//!
//! A snapshot row holds a [`SnapshotRecord`] (versioned JSON, independent of any HTTP
//! body). Rows written before it existed hold the `/parameters` document; they are
//! migrated when read.

use super::error::StoreError;
use super::wire::Params;
use crate::ident::Estimate;
use crate::model::ModalParams;
use crate::pipeline::AxisPipeline;
use rusqlite::{Connection, OptionalExtension, params};
use serde::{Deserialize, Serialize};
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

impl Store {
    /// Opens (creating if needed) the database at `path`, or an in-memory one.
    pub fn open(path: Option<&Path>) -> Result<Self, StoreError> {
        let conn = match path {
            Some(p) => Connection::open(p)?,
            None => Connection::open_in_memory()?,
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
        )?;
        Ok(Self {
            conn: Mutex::new(conn),
        })
    }

    fn with<T>(&self, f: impl FnOnce(&Connection) -> rusqlite::Result<T>) -> Result<T, StoreError> {
        let conn = self.conn.lock().map_err(|_| StoreError::Poisoned)?;
        Ok(f(&conn)?)
    }

    /// Records a new axis.
    pub fn add_axis(&self, id: &str, config: &str) -> Result<(), StoreError> {
        self.with(|c| {
            c.execute(
                "INSERT OR REPLACE INTO axes (id, config) VALUES (?1, ?2)",
                params![id, config],
            )
            .map(|_| ())
        })
    }

    /// Forgets an axis and everything about it.
    pub fn remove_axis(&self, id: &str) -> Result<(), StoreError> {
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
    pub fn axes(&self) -> Result<Vec<StoredAxis>, StoreError> {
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
    pub fn add_snapshot(
        &self,
        axis: &str,
        t: f64,
        samples: u64,
        record: &SnapshotRecord,
    ) -> Result<(), StoreError> {
        let text = serde_json::to_string(record)?;
        self.with(|c| {
            c.execute(
                "INSERT OR REPLACE INTO snapshots (axis, t, samples, params) VALUES (?1, ?2, ?3, ?4)",
                params![axis, t, samples as i64, text],
            )
            .map(|_| ())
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

    /// Stores a swap (its parameters as on the wire).
    pub fn add_swap(
        &self,
        axis: &str,
        t: f64,
        version: u64,
        params: &ModalParams,
    ) -> Result<(), StoreError> {
        let text = serde_json::to_string(&Params::from(params))?;
        self.with(|c| {
            c.execute(
                "INSERT INTO swaps (axis, t, version, params) VALUES (?1, ?2, ?3, ?4)",
                params![axis, t, version as i64, text],
            )
            .map(|_| ())
        })
    }

    /// Stores an alarm.
    pub fn add_alarm(&self, axis: &str, a: &crate::ident::drift::Alarm) -> Result<(), StoreError> {
        self.with(|c| {
            c.execute(
                "INSERT INTO alarms (axis, t, parameter, z, expected, observed, position_m) VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7)",
                params![axis, a.t, a.parameter, a.z, a.expected, a.observed, a.position_m],
            )
            .map(|_| ())
        })
    }

    /// Moves the write-ahead log into the database file (on shutdown).
    pub fn checkpoint(&self) -> Result<(), StoreError> {
        self.with(|c| c.execute_batch("PRAGMA wal_checkpoint(TRUNCATE);"))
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
    fn a_record_reads_back_and_a_parameters_document_is_migrated() {
        let p = ModalParams::from_fn_hz(40.0, 0.06, 40.0, 0.8).unwrap();
        let r = SnapshotRecord {
            version: 1,
            observer: ModalRecord::from(&p),
            observer_version: 7,
            ekf: Some(ModalRecord::from(&p)),
            rls: None,
        };
        let text = serde_json::to_string(&r).unwrap();
        assert_eq!(SnapshotRecord::read(&text).unwrap(), r);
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
