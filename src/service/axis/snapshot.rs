//! An axis's state in the store: the snapshot when due (rolled back after a failed write),
//! the restore from a cluster's snapshot, and where a resumed EKF starts.

use super::Axis;
use crate::model::{ModalParams, PerParam};
use crate::service::AppState;
use crate::service::error::{ApiError, ServiceError};
use crate::service::store::{Snapshot, SnapshotRecord};
use std::sync::Arc;
use std::sync::atomic::Ordering;

/// When [`snapshot`] writes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SnapshotPolicy {
    /// Once [`Limits::snapshot_every`] samples came since the last one.
    WhenDue,
    /// Whenever a sample came since the last one (shutdown).
    Always,
}

/// Writes a snapshot (and the swaps and alarms that came since the last one) as `policy`
/// says, in one store transaction for this axis's generation. Synchronous: call from a
/// blocking context.
///
/// When the write fails the axis is rolled back to the last snapshot the store holds (what
/// a restart would find): nothing the store could not keep stays applied. An axis deleted
/// meanwhile fails with [`StoreError::Gone`](crate::service::error::StoreError::Gone) and nothing is
/// written.
pub fn snapshot(st: &AppState, axis: &Axis, policy: SnapshotPolicy) -> Result<(), ServiceError> {
    // Never half-way through a batch; one snapshot of an axis at a time.
    let _ingest = axis.ingest.lock()?;
    let mut stored = axis.stored.lock()?;
    let (samples, t, record, swaps, alarms, totals) = {
        let p = axis.pipeline.lock()?;
        let Some(t) = p.last_t() else { return Ok(()) };
        let samples = p.samples();
        let last = *axis.snapshot_samples.lock()?;
        let due = match policy {
            SnapshotPolicy::WhenDue => samples >= last + st.limits.snapshot_every,
            SnapshotPolicy::Always => true,
        };
        if samples == last || !due {
            return Ok(());
        }
        // Only what came since the last snapshot is copied out of the pipeline.
        let (swaps, swaps_total) = p.swaps_since(stored.0);
        let all = p.tracker().alarms();
        let alarms = all[(stored.1 as usize).min(all.len())..].to_vec();
        let swaps: Vec<_> = swaps.iter().map(|s| (s.t, s.version, s.params)).collect();
        let mut record = SnapshotRecord::of(&p);
        let seq = axis.stream_seq.load(Ordering::Acquire);
        record.stream_seq = (seq > 0).then_some(seq);
        (
            samples,
            t,
            record,
            swaps,
            alarms,
            (swaps_total, all.len() as u64),
        )
    };
    let written = st.store.commit_snapshot(
        &axis.id,
        axis.generation,
        (t, samples, &record),
        &swaps,
        &alarms,
    );
    if let Err(e) = written {
        drop(stored);
        if e.failure() != crate::service::error::StoreFailure::Gone {
            tracing::error!(axis = %axis.id, samples, error = %e, "snapshot failed");
            axis.roll_back(st);
        }
        return Err(e.into());
    }
    *stored = totals;
    *axis.snapshot_samples.lock()? = samples;
    Ok(())
}

/// Puts the axis where `snapshot` left it (none: as created), at stream sequence
/// `stream_seq` (call from a blocking context): a worker of a cluster taking the axis over
/// from the cluster's snapshot, before it replays the stream from `stream_seq + 1`. What
/// the axis held before is dropped.
///
/// The snapshot is first written into this worker's store, so that a failed store write
/// later rolls the axis back to it (or to a later one), never to an older snapshot of this
/// store or to none with the sequence kept (which would lose what it covers). A failed
/// write changes nothing. With no snapshot the axis starts at `stream_seq` as if created
/// there (a snapshot without its record counts as none). `owned` is asked under the
/// `ingest` lock, as by [`super::apply_sequenced`]: a task whose lease was lost meanwhile
/// changes nothing (`Ok(false)`).
pub fn restore_to(
    st: &AppState,
    axis: &Axis,
    snapshot: Option<&Snapshot>,
    stream_seq: u64,
    owned: impl Fn() -> bool,
) -> Result<bool, ServiceError> {
    let _ingest = axis.ingest.lock()?;
    if !owned() {
        return Ok(false);
    }
    match snapshot.and_then(|s| s.record.as_ref().map(|r| (s, r))) {
        Some((s, record)) => {
            let mut record = record.clone();
            record.stream_seq = Some(stream_seq);
            st.store.commit_snapshot(
                &axis.id,
                axis.generation,
                (s.t, s.samples, &record),
                &[],
                &[],
            )?;
            let local = Snapshot {
                record: Some(record),
                ..s.clone()
            };
            axis.resume_from(Some(&local))?;
        }
        None => {
            axis.created_seq.store(stream_seq, Ordering::Release);
            axis.resume_from(None)?;
        }
    }
    debug_assert_eq!(axis.stream_seq.load(Ordering::Acquire), stream_seq);
    Ok(true)
}

/// [`snapshot`] when due, on a blocking thread: what an acknowledgement waits for.
pub async fn commit(st: &Arc<AppState>, axis: &Arc<Axis>) -> Result<(), ApiError> {
    let (st, axis) = (st.clone(), axis.clone());
    tokio::task::spawn_blocking(move || {
        axis.check_live()?;
        snapshot(&st, &axis, SnapshotPolicy::WhenDue)?;
        axis.check_live()
    })
    .await
    .map_err(ApiError::internal)?
}

/// Where a resumed EKF starts (`docs/model.md` §13.4): its last estimate, where it was
/// trusted, with twice its σ as the prior (the correlations with the states are not kept),
/// within a tenth of the restart's `cap` and the cap itself.
pub(super) fn ekf_prior(
    r: &SnapshotRecord,
    cap: &PerParam<f64>,
) -> Option<(ModalParams, PerParam<f64>)> {
    let params = r.ekf.as_ref()?.params()?;
    let rel = r.ekf_rel_std?;
    let cap = cap.to_array();
    let prior: [f64; 4] = std::array::from_fn(|i| {
        let x = 2.0 * rel[i];
        if x.is_finite() {
            x.clamp(0.1 * cap[i], cap[i])
        } else {
            cap[i]
        }
    });
    Some((params, prior.into()))
}
