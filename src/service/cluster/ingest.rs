//! An owned axis's ingestion: the worker holding the axis's lease ([`super::lease`])
//! restores the axis from the cluster's snapshot ([`super::snapshot::restore`]), then reads its subject
//! `flexid.samples.<axis>` from the snapshot's sequence + 1 through a consumer of its own
//! (ephemeral, filtered on the subject, explicit acknowledgements), each message decoded
//! as the body of `POST /v1/axes/{id}/samples` ([`crate::service::ingest::Parser`]) and
//! applied whole through [`axis::apply_sequenced`], in stream order. The replay of what
//! came after the snapshot and the live samples are the same reading.
//!
//! Every message is applied only while the lease holds ([`Held::valid`], checked before
//! each), and acknowledged after its samples are applied and the snapshot they make due
//! committed. A snapshot the axis takes in this worker's store also goes into the cluster
//! ([`super::SNAPSHOTS_BUCKET`]) by a compare-and-set on the entry's revision: a worker
//! that lost the axis cannot overwrite what the new owner restored from (the new owner
//! writes the entry again as it restores, which moves the revision). A message that can
//! never be applied (a bad body, time not increasing, an unknown type) is refused, logged
//! and counted. After a failed store write the axis is back at its last snapshot in this
//! worker's store — the cluster's snapshot it was restored from is written there first
//! ([`axis::restore_to`]) — and the subject is read again from there. A cluster snapshot
//! that cannot be read is logged and counted, and the axis replays its subject from its
//! creation instead, as far as the stream still holds it: once a snapshot is in the
//! cluster the messages it covers are purged ([`super::snapshot`]).

use super::lease::Held;
use super::snapshot;
use super::{Cluster, SAMPLES_PREFIX, STREAM, params};
use crate::exchange::ColumnMap;
use crate::sample::Sample;
use crate::service::AppState;
use crate::service::axis::{self, Sequenced};
use crate::service::error::{ApiError, ErrorCode};
use crate::service::ingest::{Format, Parser};
use crate::service::metrics::Reason;
use async_nats::jetstream::{self, AckKind, consumer::pull};
use futures_util::StreamExt;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

/// Messages delivered and not yet acknowledged, at most (the consumer's `max_ack_pending`).
const MAX_ACK_PENDING: i64 = 1024;
/// How long a message may stay unacknowledged before it is delivered again.
const ACK_WAIT: Duration = Duration::from_secs(60);
/// How long one pull request waits on the server, and how often the server says it is
/// alive meanwhile: two heartbeats missed and the consumer is made again (a NATS node that
/// died takes its consumers with it; the default 15 s heartbeat left an axis stalled
/// half a minute).
const PULL_EXPIRES: Duration = Duration::from_secs(5);
const PULL_HEARTBEAT: Duration = Duration::from_secs(1);
/// How often an idle axis task looks at its lease.
const LEASE_CHECK: Duration = Duration::from_millis(100);

/// The task of an owned axis, from the lease taken until it is lost, the axis deleted or
/// the service closes: restore from the cluster's snapshot, then the subject from there.
pub async fn own(st: Arc<AppState>, cluster: Arc<Cluster>, id: String, held: Arc<Held>) {
    let taken = Instant::now();
    let mut closing = st.closing.subscribe();
    // The cluster snapshot's revision this worker wrote last: its fence.
    // The axis restored, pinned: a delete (or a new axis of the same id) ends this task.
    let (mut fence, axis) = loop {
        if !held.valid() || *closing.borrow() {
            return;
        }
        match snapshot::restore(&st, &cluster, &id, &held).await {
            Ok(Some(restored)) => break restored,
            Ok(None) => return,
            Err(e) => {
                tracing::warn!(axis = %id, error = %e, "cannot restore the axis from the cluster; again in 1 s");
                tokio::select! {
                    _ = super::closed(&mut closing) => return,
                    _ = tokio::time::sleep(Duration::from_secs(1)) => {}
                }
            }
        }
    };
    let from = axis.stream_seq.load(Ordering::Acquire) + 1;
    let mut caught_up = false;
    let mut given = 0u64;
    let subject = format!("{SAMPLES_PREFIX}{id}");
    'consumer: loop {
        if !held.valid() || *closing.borrow() {
            break;
        }
        let start = axis.stream_seq.load(Ordering::Acquire) + 1;
        let (stream, consumer) = match open(&cluster, &id, &subject, start).await {
            Ok(c) => c,
            Err(e) => {
                tracing::warn!(axis = %id, error = %e, "cannot read the axis's subject; again in 1 s");
                tokio::select! {
                    _ = super::closed(&mut closing) => break,
                    _ = tokio::time::sleep(Duration::from_secs(1)) => continue,
                }
            }
        };
        let name = consumer.cached_info().name.clone();
        if !caught_up && consumer.cached_info().num_pending == 0 {
            caught_up = true;
            held.set_ready();
            tracing::info!(axis = %id, from, messages = 0, seconds = taken.elapsed().as_secs_f64(), "replayed");
        }
        // The last new consumer sequence delivered (the consumer's own count, from 1).
        let mut delivered = 0u64;
        let pulled = consumer
            .stream()
            .expires(PULL_EXPIRES)
            .heartbeat(PULL_HEARTBEAT)
            .messages()
            .await;
        let mut messages = match pulled {
            Ok(m) => m,
            Err(e) => {
                tracing::warn!(axis = %id, error = %e, "cannot pull the axis's subject; again in 1 s");
                drop_consumer(&stream, &name).await;
                tokio::time::sleep(Duration::from_secs(1)).await;
                continue;
            }
        };
        loop {
            let next = tokio::select! {
                _ = super::closed(&mut closing) => None,
                n = tokio::time::timeout(LEASE_CHECK, messages.next()) => Some(n),
            };
            let Some(next) = next else { break };
            if !held.valid() {
                break;
            }
            let msg = match next {
                Err(_) => continue,
                Ok(Some(Ok(m))) => m,
                Ok(Some(Err(e))) => {
                    // Missed heartbeats, a leader change, the consumer gone with the node
                    // it lived on (an ephemeral consumer has one replica): a new consumer
                    // from the sequence after the last one applied, which loses and
                    // repeats nothing (what was delivered and not applied comes again).
                    tracing::warn!(axis = %id, error = %e, "pulling the axis's subject; a new consumer");
                    drop_consumer(&stream, &name).await;
                    tokio::time::sleep(Duration::from_millis(250)).await;
                    continue 'consumer;
                }
                Ok(None) => {
                    drop_consumer(&stream, &name).await;
                    continue 'consumer;
                }
            };
            // The consumer delivers its messages in order, each a consumer sequence one
            // past the last new one; a message lost on the way (a connection to a NATS
            // node that died) would come again only after `ACK_WAIT`, behind those after
            // it. A gap is read again from the last sample applied, in order.
            let cseq = msg.info().map(|i| i.consumer_sequence).unwrap_or(0);
            if cseq > delivered + 1 {
                tracing::warn!(axis = %id, consumer_seq = cseq, after = delivered, "a message of the axis's subject did not arrive; a new consumer from the last one applied");
                cluster.metrics.gaps.fetch_add(1, Ordering::Relaxed);
                drop_consumer(&stream, &name).await;
                continue 'consumer;
            }
            delivered = delivered.max(cseq);
            let pending = msg.info().map(|i| i.pending).unwrap_or(0);
            if let Ok(mut lag) = cluster.metrics.lag.lock() {
                lag.insert(id.clone(), pending);
            }
            let verdict = process(&st, &cluster, &axis, &msg, &held, &mut fence).await;
            given += 1;
            if !caught_up && pending == 0 {
                caught_up = true;
                held.set_ready();
                tracing::info!(axis = %id, from, messages = given, seconds = taken.elapsed().as_secs_f64(), "replayed");
            }
            match verdict {
                Verdict::Done => {}
                Verdict::Stop => break 'consumer,
                Verdict::Retry => {
                    // Back at the last snapshot of this worker's store: read again from
                    // there.
                    drop_consumer(&stream, &name).await;
                    tokio::time::sleep(Duration::from_secs(1)).await;
                    continue 'consumer;
                }
            }
        }
        drop_consumer(&stream, &name).await;
        break;
    }
    if let Ok(mut lag) = cluster.metrics.lag.lock() {
        lag.remove(&id);
    }
    tracing::info!(axis = %id, worker = %cluster.config.worker, "axis no longer applied here");
}

/// Deletes a consumer this task no longer reads, waiting at most a second (on a NATS node
/// that died the request would wait out its timeout; the server drops an ephemeral
/// consumer unread for its `inactive_threshold` anyway).
async fn drop_consumer(stream: &jetstream::stream::Stream, name: &str) {
    match tokio::time::timeout(Duration::from_secs(1), stream.delete_consumer(name)).await {
        Ok(Ok(_)) => {}
        Ok(Err(e)) => {
            tracing::debug!(consumer = name, error = %e, "consumer not deleted (it expires)")
        }
        Err(_) => tracing::debug!(
            consumer = name,
            "consumer not deleted within 1 s (it expires)"
        ),
    }
}

/// A consumer of the axis's subject from stream sequence `start`.
async fn open(
    cluster: &Cluster,
    id: &str,
    subject: &str,
    start: u64,
) -> Result<
    (
        jetstream::stream::Stream,
        jetstream::consumer::Consumer<pull::Config>,
    ),
    String,
> {
    let stream = cluster
        .js
        .get_stream(STREAM)
        .await
        .map_err(|e| format!("stream {STREAM}: {e}"))?;
    let consumer: jetstream::consumer::Consumer<pull::Config> = stream
        .create_consumer(pull::Config {
            description: Some(format!(
                "flexid worker {}: axis {id}",
                cluster.config.worker
            )),
            filter_subject: subject.to_string(),
            ack_policy: jetstream::consumer::AckPolicy::Explicit,
            ack_wait: ACK_WAIT,
            max_ack_pending: MAX_ACK_PENDING,
            deliver_policy: jetstream::consumer::DeliverPolicy::ByStartSequence {
                start_sequence: start,
            },
            inactive_threshold: Duration::from_secs(30),
            ..Default::default()
        })
        .await
        .map_err(|e| format!("consumer of {subject}: {e}"))?;
    Ok((stream, consumer))
}

async fn ack(msg: &jetstream::Message, kind: AckKind) {
    if let Err(e) = msg.ack_with(kind).await {
        tracing::warn!(error = %e, subject = %msg.subject, "could not acknowledge");
    }
}

/// What became of a message ([`process`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Verdict {
    /// Applied, refused or a duplicate: acknowledged as such.
    Done,
    /// The axis is gone, or no longer this worker's: nothing more for it here.
    Stop,
    /// Not applied for a reason of this worker (a store write failed and the axis went
    /// back to its last snapshot): the subject to be read again from there.
    Retry,
}

/// Applies one message of axis `id` (while the lease holds) and acknowledges it as it
/// deserves (applied, a duplicate: acknowledged; refused: terminated).
async fn process(
    st: &Arc<AppState>,
    cluster: &Arc<Cluster>,
    axis: &Arc<crate::service::Axis>,
    msg: &jetstream::Message,
    held: &Arc<Held>,
    fence: &mut u64,
) -> Verdict {
    let id = axis.id.as_str();
    if axis.check_live().is_err() {
        cluster.metrics.unknown_axis.fetch_add(1, Ordering::Relaxed);
        return Verdict::Stop;
    }
    let Ok(info) = msg.info() else {
        tracing::error!(subject = %msg.subject, "a message without JetStream metadata; terminated");
        ack(msg, AckKind::Term).await;
        return Verdict::Done;
    };
    let seq = info.stream_sequence;
    let samples = match decode(st, msg, axis.columns.clone()) {
        Ok(s) => s,
        Err(e) => {
            st.metrics.reject_samples(Reason::Malformed, 1);
            refuse(cluster, id, seq, &e, msg).await;
            return Verdict::Done;
        }
    };
    if !held.valid() {
        return Verdict::Stop;
    }
    let (s, a, h) = (st.clone(), axis.clone(), held.clone());
    let done = tokio::task::spawn_blocking(move || {
        axis::apply_sequenced(&s, &a, &samples, seq, || h.valid())
    })
    .await
    .map_err(ApiError::internal)
    .and_then(|r| r);
    match done {
        Ok(Sequenced::NotOwned) => return Verdict::Stop,
        Ok(Sequenced::Duplicate { at }) => {
            cluster.metrics.duplicates.fetch_add(1, Ordering::Relaxed);
            tracing::debug!(axis = %id, seq, at, "a message the axis already holds; acknowledged");
            ack(msg, AckKind::Ack).await;
        }
        Ok(Sequenced::Done(out)) => {
            if let Some(r) = &out.rejection {
                let e = ApiError::rejected(r, 0, Some(0));
                refuse(cluster, id, seq, &e, msg).await;
                return Verdict::Done;
            }
            // The snapshot these samples make due, committed before the ack.
            let before = axis.snapshot_samples.lock().map(|n| *n).unwrap_or(0);
            if let Err(e) = axis::commit(st, axis).await {
                if e.error == ErrorCode::AxisDeleted {
                    return Verdict::Stop;
                }
                // The axis went back to its last snapshot: what came after it is read
                // again (see `own`).
                tracing::error!(axis = %id, seq, error = %e.detail, "snapshot failed; the subject to be read again");
                return Verdict::Retry;
            }
            let after = axis.snapshot_samples.lock().map(|n| *n).unwrap_or(0);
            cluster.metrics.applied.fetch_add(1, Ordering::Relaxed);
            ack(msg, AckKind::Ack).await;
            if after != before && !snapshot::share(st, cluster, id, held, fence).await {
                return Verdict::Stop;
            }
            if out.applied.swaps > 0 {
                params::publish(cluster, axis).await;
            }
        }
        Err(e) if e.error == ErrorCode::AxisDeleted => {
            cluster.metrics.unknown_axis.fetch_add(1, Ordering::Relaxed);
            return Verdict::Stop;
        }
        Err(e) => {
            // Not the message's fault (a poisoned lock): read again later.
            tracing::error!(axis = %id, seq, error = %e.detail, "could not apply; the subject to be read again");
            return Verdict::Retry;
        }
    }
    Verdict::Done
}

/// A message that can never be applied: terminated, logged and counted.
async fn refuse(cluster: &Cluster, id: &str, seq: u64, e: &ApiError, msg: &jetstream::Message) {
    cluster.metrics.refuse(e.error);
    tracing::warn!(axis = %id, seq, error = e.error.as_str(), detail = %e.detail, "message refused (terminated)");
    ack(msg, AckKind::Term).await;
}

/// A header's text, its name in any case.
fn header<'a>(msg: &'a jetstream::Message, name: &str) -> Option<&'a str> {
    let h = msg.headers.as_ref()?;
    h.iter()
        .find(|(k, _)| AsRef::<str>::as_ref(*k).eq_ignore_ascii_case(name))
        .and_then(|(_, v)| v.first())
        .map(|v| v.as_str())
}

/// The samples of a message, read as `POST …/samples` reads its body: the type in
/// `Content-Type` (none: packed little-endian f64), the fields of packed f64 in
/// `X-Flexid-Fields` (default `t,u,f,ddy`), a CSV body's columns in `X-Flexid-Columns`
/// or the axis's own.
fn decode(
    st: &AppState,
    msg: &jetstream::Message,
    axis_columns: Option<ColumnMap>,
) -> Result<Vec<Sample>, ApiError> {
    let format = match header(msg, "Content-Type") {
        None => Format::Binary,
        Some(ct) => Format::from_content_type(ct).ok_or_else(|| {
            ApiError::new(
                ErrorCode::UnsupportedMediaType,
                format!("Content-Type '{ct}': use application/json, application/x-ndjson, text/csv or application/octet-stream (or none: packed f64 t,u,f,ddy)"),
            )
        })?,
    };
    let columns = match header(msg, "X-Flexid-Columns") {
        Some(_) if format != Format::Csv => {
            return Err(ApiError::bad_request(
                "X-Flexid-Columns maps the columns of a text/csv body; this body is not CSV",
            ));
        }
        Some(text) => Some(
            text.parse::<ColumnMap>()
                .map_err(|e| ApiError::bad_request(format!("X-Flexid-Columns: {e}")))?,
        ),
        None if format == Format::Csv => axis_columns,
        None => None,
    };
    let mut parser = Parser::with_columns(format, header(msg, "X-Flexid-Fields"), columns)?;
    let mut out = Vec::new();
    parser.feed(&msg.payload, &mut out)?;
    parser.finish(&mut out)?;
    if out.len() > st.limits.max_records {
        return Err(ApiError::new(
            ErrorCode::TooManyRecords,
            format!(
                "more than {} records in one message (--max-records)",
                st.limits.max_records
            ),
        ));
    }
    Ok(out)
}
