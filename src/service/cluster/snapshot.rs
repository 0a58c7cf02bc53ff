//! An owned axis and the cluster's snapshot of it ([`super::SNAPSHOTS_BUCKET`]): restored
//! from it when the lease is taken ([`restore`]), each snapshot committed in this worker's
//! store shared into it by a compare-and-set on the entry's revision ([`share`]), and the
//! messages a shared snapshot covers purged from the stream ([`purge`]). The reading of
//! the subject is [`super::ingest`]'s.

use super::lease::Held;
use super::wire::{AxisEntry, ClusterSnapshot};
use super::{Cluster, SAMPLES_PREFIX, STREAM};
use crate::service::AppState;
use crate::service::axis;
use crate::service::store::Snapshot;
use async_nats::jetstream::kv::{Operation, UpdateErrorKind};
use std::future::IntoFuture;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Duration;

/// How long a purge of what a snapshot covers may take before the axis goes on without it.
const PURGE_TIMEOUT: Duration = Duration::from_secs(1);

/// Puts the axis where the cluster's snapshot left it (none: as the axes bucket created
/// it) and writes that snapshot back under this worker's name, which moves the entry's
/// revision: from here a worker that lost the axis cannot write it. The revision written
/// and the axis restored; `None` when the axis is gone or the lease lost.
pub(super) async fn restore(
    st: &Arc<AppState>,
    cluster: &Cluster,
    id: &str,
    held: &Arc<Held>,
) -> Result<Option<(u64, Arc<crate::service::Axis>)>, String> {
    let Some(axis) = st.axis(id) else {
        return Ok(None);
    };
    let entry = cluster
        .snapshots
        .entry(id.to_string())
        .await
        .map_err(|e| format!("reading the snapshot: {e}"))?;
    let (revision, found) = match entry {
        None => (0, None),
        Some(e) if e.operation == Operation::Put => {
            let read = serde_json::from_slice::<ClusterSnapshot>(&e.value)
                .map_err(|x| x.to_string())
                .and_then(|s| {
                    // A snapshot past the creation carries the state it reached.
                    if s.samples > 0 && (s.record.is_none() || s.t.is_none()) {
                        Err("a snapshot of samples without its record".to_string())
                    } else {
                        Ok(s)
                    }
                });
            match read {
                Ok(s) => (e.revision, Some(s)),
                Err(x) => {
                    // Waiting would hold the axis for ever: its subject from the axis's
                    // creation instead, as far as the stream still holds it (what earlier
                    // snapshots covered is purged: the samples before the oldest message
                    // kept are lost to this axis, and its `samples` count shows it).
                    cluster
                        .metrics
                        .snapshots_unreadable
                        .fetch_add(1, Ordering::Relaxed);
                    tracing::error!(axis = %id, revision = e.revision, error = %x, "the cluster's snapshot is unreadable: the axis is restored as created and its subject replayed from there");
                    (e.revision, None)
                }
            }
        }
        Some(e) => (e.revision, None),
    };
    let snapshot = match found {
        Some(s) => s,
        None => {
            // As created: from the axes bucket's sequence.
            let created = cluster
                .axes
                .get(id)
                .await
                .map_err(|e| format!("reading the axes bucket: {e}"))?;
            let Some(created) = created else {
                return Ok(None);
            };
            let e: AxisEntry = serde_json::from_slice(&created)
                .map_err(|e| format!("an unreadable entry in the axes bucket: {e}"))?;
            ClusterSnapshot {
                worker: String::new(),
                stream_seq: e.stream_seq,
                samples: 0,
                t: None,
                record: None,
            }
        }
    };
    let mine = ClusterSnapshot {
        worker: cluster.config.worker.clone(),
        ..snapshot.clone()
    };
    let value = serde_json::to_vec(&mine).map_err(|e| e.to_string())?;
    let written = cluster
        .snapshots
        .update(id, value.into(), revision)
        .await
        .map_err(|e| format!("writing the snapshot back: {e}"))?;
    let local = match (&snapshot.record, snapshot.t) {
        (Some(record), Some(t)) => Some(Snapshot {
            axis: id.to_string(),
            t,
            samples: snapshot.samples,
            record: Some(record.clone()),
        }),
        _ => None,
    };
    let seq = snapshot.stream_seq;
    let (s, a, h) = (st.clone(), axis.clone(), held.clone());
    let restored = tokio::task::spawn_blocking(move || {
        axis::restore_to(&s, &a, local.as_ref(), seq, || h.valid())
    })
    .await
    .map_err(|e| e.to_string())?
    .map_err(|e| format!("restoring: {e}"))?;
    if !restored {
        return Ok(None);
    }
    tracing::info!(axis = %id, from = %snapshot.worker, samples = snapshot.samples, stream_seq = seq, "restored from the cluster's snapshot");
    Ok(Some((written, axis)))
}

/// Writes the snapshot just committed in this worker's store into the cluster, after
/// `fence` (the entry's revision this worker wrote last). `false`: the entry moved (another
/// worker owns the axis now) or the lease lapsed; the axis stops here.
pub(super) async fn share(
    st: &Arc<AppState>,
    cluster: &Cluster,
    id: &str,
    held: &Held,
    fence: &mut u64,
) -> bool {
    let (s, i) = (st.clone(), id.to_string());
    let snapshot = match tokio::task::spawn_blocking(move || s.store.last_snapshot(&i)).await {
        Ok(Ok(Some(s))) => s,
        Ok(Ok(None)) => return true,
        Ok(Err(e)) => {
            tracing::warn!(axis = %id, error = %e, "cannot read the snapshot back; not in the cluster");
            return true;
        }
        Err(e) => {
            tracing::warn!(axis = %id, error = %e, "cannot read the snapshot back; not in the cluster");
            return true;
        }
    };
    let Some(record) = snapshot.record else {
        return true;
    };
    let Some(stream_seq) = record.stream_seq else {
        return true;
    };
    let value = ClusterSnapshot {
        worker: cluster.config.worker.clone(),
        stream_seq,
        samples: snapshot.samples,
        t: Some(snapshot.t),
        record: Some(record),
    };
    let Ok(bytes) = serde_json::to_vec(&value) else {
        return true;
    };
    if !held.valid() {
        return false;
    }
    match cluster.snapshots.update(id, bytes.into(), *fence).await {
        Ok(revision) => {
            *fence = revision;
            cluster
                .metrics
                .snapshots_shared
                .fetch_add(1, Ordering::Relaxed);
            // What the snapshot covers no replay needs.
            purge(cluster, id, stream_seq + 1).await;
            true
        }
        Err(e) if e.kind() == UpdateErrorKind::WrongLastRevision => {
            tracing::error!(axis = %id, "the cluster's snapshot was written by another worker: the axis is no longer applied here");
            held.lose();
            false
        }
        Err(e) => {
            // The next snapshot tries again; a takeover meanwhile replays more.
            tracing::warn!(axis = %id, error = %e, "snapshot not written into the cluster");
            true
        }
    }
}

/// Takes the axis's messages before the stream sequence `below` out of the stream. A
/// takeover replays from the cluster's snapshot, so once a snapshot covers them (or the axis is deleted) no replay needs them, and the stream holds
/// per axis what came after its last snapshot instead of every sample ever published (at
/// 10 kHz the packed `t,u,f,ddy` of one axis are 27.6 GB a day, on each replica). A
/// failure only leaves them to the next snapshot's purge.
pub(super) async fn purge(cluster: &Cluster, id: &str, below: u64) {
    let stream = match cluster.js.get_stream_no_info(STREAM).await {
        Ok(s) => s,
        Err(e) => {
            tracing::warn!(axis = %id, error = %e, "cannot purge the axis's subject");
            return;
        }
    };
    let request = stream.purge().filter(format!("{SAMPLES_PREFIX}{id}"));
    // Bounded: a NATS node lost must not hold the axis's ingestion for JetStream's own
    // request timeout at every snapshot.
    let purged = tokio::time::timeout(PURGE_TIMEOUT, request.sequence(below).into_future()).await;
    match purged {
        Err(_) => {
            tracing::warn!(axis = %id, "the purge of the axis's subject did not answer in time")
        }
        Ok(Ok(r)) => {
            cluster
                .metrics
                .messages_purged
                .fetch_add(r.purged, Ordering::Relaxed);
        }
        Ok(Err(e)) => tracing::warn!(axis = %id, error = %e, "could not purge the axis's subject"),
    }
}
