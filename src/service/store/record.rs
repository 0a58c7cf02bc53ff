//! What a snapshot row keeps: the versioned record (independent of any HTTP body), and
//! the migration of rows written before it (the `/parameters` document).

use super::StoreError;
use crate::ident::Estimate;
use crate::model::ModalParams;
use crate::pipeline::AxisPipeline;
use serde::{Deserialize, Serialize};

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
