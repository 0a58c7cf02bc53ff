//! Axes cluster-wide: `POST /v1/axes` and `DELETE /v1/axes/{id}` on a worker write the
//! axes bucket, and every worker's watcher creates or deletes the axis locally (with the
//! service's own [`axis::create_at`] and [`axis::delete`]).

use super::wire::AxisEntry;
use super::{Cluster, SAMPLES_PREFIX, STREAM, subject_safe, unavailable};
use crate::service::AppState;
use crate::service::axis;
use crate::service::error::{ApiError, ErrorCode};
use crate::service::wire::{AxisSummary, CreateAxis};
use async_nats::jetstream::kv::{CreateErrorKind, Operation};
use futures_util::StreamExt;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Duration;

/// `POST /v1/axes` on a worker: checked, written into the bucket (409 `conflict` when the
/// cluster has it), then created here (the other workers create it from the bucket). A
/// local creation that fails takes the entry out again.
pub async fn create(
    st: &Arc<AppState>,
    cluster: &Cluster,
    req: CreateAxis,
) -> Result<AxisSummary, ApiError> {
    axis::check(&req)?;
    if !subject_safe(&req.id) {
        return Err(ApiError::bad_request(format!(
            "id '{}': a worker's axis id is also the tail of the subject {SAMPLES_PREFIX}<id>: \
             no leading, trailing or doubled '.'",
            req.id
        )));
    }
    let stream_seq = last_sequence(cluster).await?;
    let entry = AxisEntry {
        axis: req.clone(),
        stream_seq,
    };
    let value = serde_json::to_vec(&entry).map_err(ApiError::internal)?;
    if let Err(e) = cluster.axes.create(&req.id, value.into()).await {
        return Err(match e.kind() {
            CreateErrorKind::AlreadyExists => ApiError::new(
                ErrorCode::Conflict,
                format!("axis '{}' exists in the cluster", req.id),
            ),
            _ => unavailable("write the axis into its bucket", e),
        });
    }
    let (s, r) = (st.clone(), req.clone());
    let local = tokio::task::spawn_blocking(move || axis::create_at(&s, &r, stream_seq))
        .await
        .map_err(ApiError::internal)?;
    match local {
        Ok(summary) => Ok(summary),
        // This worker's watcher was first.
        Err(e) if e.error == ErrorCode::Conflict => {
            let a = st.axis(&req.id).ok_or(e)?;
            crate::service::routes::blocking(move || a.summary()).await
        }
        Err(e) => {
            if let Err(undo) = cluster.axes.delete(&req.id).await {
                tracing::error!(axis = %req.id, error = %undo, "could not take the axis out of the bucket again");
            }
            Err(e)
        }
    }
}

/// `DELETE /v1/axes/{id}` on a worker: out of the bucket (every worker's watcher deletes
/// it), then deleted here. 404 when neither this worker nor the bucket has it.
pub async fn delete(st: &Arc<AppState>, cluster: &Cluster, id: String) -> Result<(), ApiError> {
    let in_bucket = cluster
        .axes
        .get(&id)
        .await
        .map_err(|e| unavailable("read the axes bucket", e))?
        .is_some();
    if !in_bucket && st.axis(&id).is_none() {
        return Err(ApiError::no_axis(&id));
    }
    // The stream's end before the axis leaves the bucket: what its samples' purge below may
    // take (an axis created again meanwhile on another worker keeps what came after).
    let end = last_sequence(cluster).await.ok();
    if in_bucket {
        cluster
            .axes
            .delete(&id)
            .await
            .map_err(|e| unavailable("take the axis out of its bucket", e))?;
    }
    // Its snapshot and lease go too (an axis created again with this id starts afresh);
    // the owner's task ends with the axis.
    for (bucket, name) in [
        (&cluster.snapshots, "snapshots"),
        (&cluster.leases, "leases"),
    ] {
        if let Err(e) = bucket.delete(&id).await {
            tracing::warn!(axis = %id, bucket = name, error = %e, "could not take the axis out of the bucket");
        }
    }
    // And its samples: an axis created again with this id reads from its creation on.
    if let Some(end) = end {
        super::snapshot::purge(cluster, &id, end + 1).await;
    }
    let s = st.clone();
    match tokio::task::spawn_blocking(move || axis::delete(&s, &id))
        .await
        .map_err(ApiError::internal)?
    {
        Ok(_) => Ok(()),
        // The watcher was first.
        Err(e) if e.error == ErrorCode::NotFound => Ok(()),
        Err(e) => Err(e),
    }
}

/// The stream's last sequence now.
async fn last_sequence(cluster: &Cluster) -> Result<u64, ApiError> {
    let mut stream = cluster
        .js
        .get_stream(STREAM)
        .await
        .map_err(|e| unavailable("read the samples stream", e))?;
    let info = stream
        .info()
        .await
        .map_err(|e| unavailable("read the samples stream", e))?;
    Ok(info.state.last_sequence)
}

/// Starts the watcher of the axes bucket: every entry there now, then every change, made
/// into a local axis (or its deletion). Returns once the entries there now are applied, so
/// that the consumer then finds every axis.
pub async fn watch(
    st: Arc<AppState>,
    cluster: Arc<Cluster>,
) -> Result<tokio::task::JoinHandle<()>, String> {
    // The last entry of every key, then every change.
    let mut watch = cluster
        .axes
        .watch_with_history(">")
        .await
        .map_err(|e| format!("cannot watch the axes bucket: {e}"))?;
    let mut revision = 0;
    // The entries there now, up to the one with nothing after it (an empty bucket sends
    // none: its status says so).
    let status = cluster
        .axes
        .status()
        .await
        .map_err(|e| format!("cannot read the axes bucket: {e}"))?;
    if status.values() > 0 {
        loop {
            match tokio::time::timeout(Duration::from_secs(10), watch.next()).await {
                Ok(Some(Ok(entry))) => {
                    revision = entry.revision;
                    apply(&st, &cluster, &entry).await;
                    if entry.delta == 0 {
                        break;
                    }
                }
                Ok(Some(Err(e))) => return Err(format!("watching the axes bucket: {e}")),
                Ok(None) => return Err("the axes bucket's watch ended at start".into()),
                Err(_) => {
                    tracing::warn!(
                        "the axes bucket's entries did not all arrive within 10 s; going on"
                    );
                    break;
                }
            }
        }
    }
    let mut closing = st.closing.subscribe();
    Ok(tokio::spawn(async move {
        loop {
            tokio::select! {
                _ = super::closed(&mut closing) => return,
                next = watch.next() => match next {
                    Some(Ok(entry)) => {
                        revision = entry.revision;
                        apply(&st, &cluster, &entry).await;
                    }
                    Some(Err(e)) => {
                        tracing::warn!(error = %e, "watching the axes bucket; watching again");
                        watch = rewatch(&cluster, revision).await;
                    }
                    None => {
                        tracing::warn!("the axes bucket's watch ended; watching again");
                        watch = rewatch(&cluster, revision).await;
                    }
                },
            }
        }
    }))
}

/// A new watch from after `revision`, retried once a second until it is had.
async fn rewatch(cluster: &Cluster, revision: u64) -> async_nats::jetstream::kv::Watch {
    loop {
        match cluster.axes.watch_all_from_revision(revision + 1).await {
            Ok(w) => return w,
            Err(e) => {
                tracing::warn!(error = %e, "cannot watch the axes bucket; retrying in 1 s");
                tokio::time::sleep(Duration::from_secs(1)).await;
            }
        }
    }
}

/// One entry of the bucket made local.
async fn apply(st: &Arc<AppState>, cluster: &Cluster, entry: &async_nats::jetstream::kv::Entry) {
    let id = entry.key.clone();
    match entry.operation {
        Operation::Put => {
            let e: AxisEntry = match serde_json::from_slice(&entry.value) {
                Ok(e) => e,
                Err(e) => {
                    tracing::error!(axis = %id, error = %e, "unreadable entry in the axes bucket; ignored");
                    return;
                }
            };
            if e.axis.id != id {
                tracing::error!(axis = %id, entry = %e.axis.id, "an entry of the axes bucket names another axis; ignored");
                return;
            }
            if let Some(a) = st.axis(&id) {
                // Restored from this worker's store without a snapshot: it starts where the
                // cluster created it, not at the stream's beginning.
                a.stream_seq.fetch_max(e.stream_seq, Ordering::AcqRel);
                return;
            }
            let s = st.clone();
            let done =
                tokio::task::spawn_blocking(move || axis::create_at(&s, &e.axis, e.stream_seq))
                    .await;
            match done {
                Ok(Ok(_)) => tracing::info!(axis = %id, "axis created from the cluster"),
                Ok(Err(e)) if e.error == ErrorCode::Conflict => {}
                Ok(Err(e)) => {
                    tracing::error!(axis = %id, error = %e.detail, "the cluster's axis could not be created here")
                }
                Err(e) => tracing::error!(axis = %id, error = %e, "creating the cluster's axis"),
            }
        }
        Operation::Delete | Operation::Purge => {
            // Its owner's last parameters are no answer for an axis of the same name
            // created again.
            if let Ok(mut f) = cluster.followed.lock() {
                f.remove(&id);
            }
            if st.axis(&id).is_none() {
                return;
            }
            let s = st.clone();
            let i = id.clone();
            match tokio::task::spawn_blocking(move || axis::delete(&s, &i)).await {
                Ok(Ok(_)) => tracing::info!(axis = %id, "axis deleted from the cluster"),
                Ok(Err(e)) if e.error == ErrorCode::NotFound => {}
                Ok(Err(e)) => {
                    tracing::error!(axis = %id, error = %e.detail, "the cluster's axis could not be deleted here")
                }
                Err(e) => tracing::error!(axis = %id, error = %e, "deleting the cluster's axis"),
            }
        }
    }
}
