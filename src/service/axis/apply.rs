//! Samples applied to an axis: a batch (all or nothing) or a stream (up to a bad record),
//! and a cluster stream's message with its sequence, all under the axis's `ingest` lock.

use super::Axis;
use crate::pipeline::{Applied, Rejection};
use crate::sample::Sample;
use crate::service::AppState;
use crate::service::error::ApiError;
use crate::service::metrics::Reason;
use crate::sim::Truth;
use std::sync::Arc;
use std::sync::atomic::Ordering;

/// Records applied under one hold of the pipeline's lock (and between two publications of
/// what readers are given): a reader that takes the lock waits about this long, the
/// applier handing the lock to its waiters between two chunks ([`super::HandOff`]).
const APPLY_CHUNK: usize = 4096;

/// How a batch meets a bad record.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Delivery {
    /// All or nothing: a bad record turns the whole batch away.
    Batch,
    /// The records before the bad one are applied.
    Stream,
}

/// What applying a batch did.
#[derive(Debug, Clone, PartialEq)]
pub struct Outcome {
    /// What was applied.
    pub applied: Applied,
    /// The record that stopped it (a batch: nothing applied).
    pub rejection: Option<Rejection>,
}

/// Applies `batch` now (call from a blocking context), counts it and, for a simulated axis
/// whose batch went in whole, keeps `truth` (the truth at its last sample).
pub fn apply_now(
    st: &AppState,
    axis: &Axis,
    batch: &[Sample],
    delivery: Delivery,
    truth: Option<Truth>,
) -> Result<Outcome, ApiError> {
    let _span = tracing::info_span!("axis", axis = %axis.id).entered();
    let _ingest = axis.ingest.lock().map_err(ApiError::internal)?;
    apply_locked(st, axis, batch, delivery, truth)
}

/// What a message of the stream did to an axis ([`apply_sequenced`]).
#[derive(Debug, Clone, PartialEq)]
pub enum Sequenced {
    /// Applied (or refused whole: `rejection`); the axis's sequence moved to the
    /// message's.
    Done(Outcome),
    /// The axis already holds this message (its sequence is past it): nothing done.
    Duplicate {
        /// The axis's sequence.
        at: u64,
    },
    /// The caller no longer owns the axis (checked under the `ingest` lock): nothing done.
    NotOwned,
}

/// Applies the samples of the stream's message `seq` whole ([`Delivery::Batch`]) and moves
/// the axis's [`Axis::stream_seq`] to `seq`, both under the `ingest` lock (call from a
/// blocking context): a snapshot holds the samples and the sequence they reach, or neither.
/// A message at or before the axis's sequence is a [`Sequenced::Duplicate`] and changes
/// nothing; a batch refused whole moves the sequence too (it is consumed: refused again on
/// a replay). `owned` is asked under the lock: a caller whose lease was lost while it
/// waited for the lock applies nothing onto what the axis's next owner restored.
pub fn apply_sequenced(
    st: &AppState,
    axis: &Axis,
    batch: &[Sample],
    seq: u64,
    owned: impl Fn() -> bool,
) -> Result<Sequenced, ApiError> {
    let _span = tracing::info_span!("axis", axis = %axis.id).entered();
    let _ingest = axis.ingest.lock().map_err(ApiError::internal)?;
    if !owned() {
        return Ok(Sequenced::NotOwned);
    }
    let at = axis.stream_seq.load(Ordering::Acquire);
    if seq <= at {
        return Ok(Sequenced::Duplicate { at });
    }
    let out = apply_locked(st, axis, batch, Delivery::Batch, None)?;
    axis.stream_seq.store(seq, Ordering::Release);
    Ok(Sequenced::Done(out))
}

/// [`apply_now`] with the `ingest` lock held.
fn apply_locked(
    st: &AppState,
    axis: &Axis,
    batch: &[Sample],
    delivery: Delivery,
    truth: Option<Truth>,
) -> Result<Outcome, ApiError> {
    // A batch is checked whole first (all or nothing); then batch and stream alike are
    // applied in chunks, the pipeline's lock let go between two and handed to the threads
    // waiting for it, so that readers and a delete wait for about one chunk.
    if delivery == Delivery::Batch {
        let p = axis.pipeline.lock_applier().map_err(ApiError::internal)?;
        axis.check_live()?;
        if let Err(r) = p.validate(batch) {
            drop(p);
            st.metrics
                .reject_samples(Reason::from(&r), batch.len() as u64);
            return Ok(Outcome {
                applied: Applied::default(),
                rejection: Some(r),
            });
        }
        drop(p);
        axis.pipeline.hand_off();
    }
    let start = std::time::Instant::now();
    let mut applied = Applied::default();
    let mut rejection = None;
    for (k, chunk) in batch.chunks(APPLY_CHUNK).enumerate() {
        let mut p = axis.pipeline.lock_applier().map_err(ApiError::internal)?;
        // Deleted half-way: the axis is gone, and what was applied with it.
        axis.check_live()?;
        let (a, r) = match delivery {
            Delivery::Stream => p.apply_stream(chunk),
            Delivery::Batch => match p.apply(chunk) {
                Ok(a) => (a, None),
                Err(r) => (Applied::default(), Some(r)),
            },
        };
        // The truth is that of the batch's last sample: on its last chunk, applied whole.
        let last = (k + 1) * APPLY_CHUNK >= batch.len() && r.is_none();
        let new_truth = truth.as_ref().filter(|_| last);
        // What readers are given: the truth kept so far until the batch's own applies.
        let shown = match new_truth {
            Some(t) => Some(*t),
            None => *axis.truth.lock().map_err(ApiError::internal)?,
        };
        axis.published.publish(&axis.id, &p, shown.as_ref());
        axis.page_history
            .lock()
            .map_err(ApiError::internal)?
            .record(&p, new_truth);
        drop(p);
        // `std::sync::Mutex` is not fair: locked again at once, the lock would stay with
        // the applier for the whole batch. The waiters take it first.
        axis.pipeline.hand_off();
        applied.accepted += a.accepted;
        applied.gaps_bridged += a.gaps_bridged;
        applied.restarts += a.restarts;
        applied.swaps += a.swaps;
        if let Some(r) = r {
            rejection = Some(crate::service::error::shifted(&r, k * APPLY_CHUNK));
            break;
        }
    }
    axis.metrics
        .step
        .observe_batch(applied.accepted, start.elapsed().as_secs_f64());
    axis.metrics.accepted.fetch_add(
        applied.accepted as u64,
        std::sync::atomic::Ordering::Relaxed,
    );
    match &rejection {
        Some(r) => {
            // A stream stops at the bad record (a batch was checked whole before).
            st.metrics.reject_samples(Reason::from(r), 1);
        }
        None => {
            if let Some(t) = truth {
                *axis.truth.lock().map_err(ApiError::internal)? = Some(t);
                if batch.is_empty() {
                    // No chunk published it.
                    let p = axis.pipeline.lock_applier().map_err(ApiError::internal)?;
                    axis.published.publish(&axis.id, &p, Some(&t));
                }
            }
        }
    }
    Ok(Outcome { applied, rejection })
}

/// [`apply_now`] on a blocking thread.
pub async fn apply(
    st: &Arc<AppState>,
    axis: &Arc<Axis>,
    batch: Vec<Sample>,
    delivery: Delivery,
) -> Result<Outcome, ApiError> {
    let (st, axis) = (st.clone(), axis.clone());
    tokio::task::spawn_blocking(move || apply_now(&st, &axis, &batch, delivery, None))
        .await
        .map_err(ApiError::internal)?
}
