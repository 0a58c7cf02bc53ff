//! The worker's consumer: messages of `flexid.samples.<axis>` decoded as the body of
//! `POST /v1/axes/{id}/samples` ([`crate::service::ingest::Parser`]), applied whole
//! through [`axis::apply_sequenced`], acknowledged after. Messages of one axis are applied
//! in stream order by one task per axis; the axes run side by side.
//!
//! Nothing is acknowledged before its samples are applied (and the snapshot they make due
//! committed). A message that can never be applied (a bad body, time not increasing, an
//! unknown type) is terminated, logged and counted, never redelivered; one for an axis
//! this worker does not have is logged, counted and acknowledged. A redelivered message
//! the axis already holds (its sequence at or before the axis's) is acknowledged and not
//! applied again. An axis that went back to its last snapshot (at start, or after a store
//! write failed) is given again what its subject holds after the snapshot's sequence
//! ([`replay`]), before it takes anything new.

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
use std::collections::HashMap;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Duration;

/// Messages delivered and not yet acknowledged, at most (the consumer's `max_ack_pending`).
const MAX_ACK_PENDING: i64 = 4096;
/// Messages waiting for one axis's task at most; past it the consumer waits.
const AXIS_QUEUE: usize = 256;
/// How long a message may stay unacknowledged before it is delivered again.
const ACK_WAIT: Duration = Duration::from_secs(60);

/// Creates (or takes up again) the worker's durable consumer and starts the task that
/// pulls from it.
pub async fn start(
    st: Arc<AppState>,
    cluster: Arc<Cluster>,
) -> Result<tokio::task::JoinHandle<()>, String> {
    let name = cluster.config.consumer();
    let stream = cluster
        .js
        .get_stream(STREAM)
        .await
        .map_err(|e| format!("stream {STREAM}: {e}"))?;
    let consumer: jetstream::consumer::Consumer<pull::Config> = stream
        .get_or_create_consumer(
            &name,
            pull::Config {
                durable_name: Some(name.clone()),
                description: Some(format!("flexid worker {}", cluster.config.worker)),
                filter_subject: format!("{SAMPLES_PREFIX}>"),
                ack_policy: jetstream::consumer::AckPolicy::Explicit,
                ack_wait: ACK_WAIT,
                max_ack_pending: MAX_ACK_PENDING,
                deliver_policy: jetstream::consumer::DeliverPolicy::All,
                ..Default::default()
            },
        )
        .await
        .map_err(|e| format!("consumer {name} on {STREAM}: {e}"))?;
    let mut closing = st.closing.subscribe();
    Ok(tokio::spawn(async move {
        let mut axes: HashMap<String, AxisTask> = HashMap::new();
        loop {
            let mut messages = match consumer.messages().await {
                Ok(m) => m,
                Err(e) => {
                    tracing::warn!(error = %e, "cannot pull from the consumer; retrying in 1 s");
                    tokio::select! {
                        _ = super::closed(&mut closing) => break,
                        _ = tokio::time::sleep(Duration::from_secs(1)) => continue,
                    }
                }
            };
            loop {
                tokio::select! {
                    _ = super::closed(&mut closing) => break,
                    next = messages.next() => match next {
                        Some(Ok(msg)) => dispatch(&st, &cluster, &mut axes, msg).await,
                        Some(Err(e)) => {
                            // Missed heartbeats, a leader change: the pull goes on.
                            tracing::warn!(error = %e, "pulling from the consumer");
                        }
                        None => break,
                    },
                }
            }
            if *closing.borrow() {
                break;
            }
        }
        // What was handed to an axis is applied and acknowledged (its queue's sender
        // dropped here, each task ends after its queue); the rest stays in the stream.
        let tasks: Vec<_> = axes.into_values().map(|t| t.task).collect();
        for t in tasks {
            let _ = t.await;
        }
    }))
}

/// One axis's queue and the task that empties it.
struct AxisTask {
    queue: tokio::sync::mpsc::Sender<jetstream::Message>,
    task: tokio::task::JoinHandle<()>,
}

/// Hands a message to its axis's task (started on its first message); a message for no
/// axis is counted and acknowledged here.
async fn dispatch(
    st: &Arc<AppState>,
    cluster: &Arc<Cluster>,
    axes: &mut HashMap<String, AxisTask>,
    msg: jetstream::Message,
) {
    if let Ok(info) = msg.info() {
        cluster
            .metrics
            .pending
            .store(info.pending, Ordering::Relaxed);
    }
    let id = msg
        .subject
        .as_str()
        .strip_prefix(SAMPLES_PREFIX)
        .unwrap_or("")
        .to_string();
    if st.axis(&id).is_none() {
        unknown(cluster, &id, &msg).await;
        return;
    }
    if axes.get(&id).is_none_or(|t| t.queue.is_closed()) {
        let (tx, rx) = tokio::sync::mpsc::channel(AXIS_QUEUE);
        let task = tokio::spawn(run_axis(st.clone(), cluster.clone(), id.clone(), rx));
        axes.insert(id.clone(), AxisTask { queue: tx, task });
    }
    if let Some(t) = axes.get(&id)
        && let Err(back) = t.queue.send(msg).await
    {
        // The task ended (its axis was deleted): the message is for no axis now.
        unknown(cluster, &id, &back.0).await;
    }
}

/// A message for an axis this worker does not have: logged, counted, acknowledged.
async fn unknown(cluster: &Cluster, id: &str, msg: &jetstream::Message) {
    cluster.metrics.unknown_axis.fetch_add(1, Ordering::Relaxed);
    let seq = msg.info().map(|i| i.stream_sequence).unwrap_or(0);
    tracing::warn!(axis = %id, seq, subject = %msg.subject, "samples for an axis this worker does not have: acknowledged, not applied");
    ack(msg, AckKind::Ack).await;
}

async fn ack(msg: &jetstream::Message, kind: AckKind) {
    if let Err(e) = msg.ack_with(kind).await {
        tracing::warn!(error = %e, subject = %msg.subject, "could not acknowledge");
    }
}

/// Applies one axis's messages in order, until its axis is gone and its queue empty.
async fn run_axis(
    st: Arc<AppState>,
    cluster: Arc<Cluster>,
    id: String,
    mut rx: tokio::sync::mpsc::Receiver<jetstream::Message>,
) {
    while let Some(msg) = rx.recv().await {
        match process(&st, &cluster, &id, &msg).await {
            Verdict::Done => {}
            Verdict::Gone => rx.close(),
            Verdict::Retry => {
                // The axis went back to its last snapshot (a store write failed): all that
                // came after it again from the stream, until that works; meanwhile this
                // axis takes nothing new (its messages wait in the stream).
                let mut closing = st.closing.subscribe();
                loop {
                    match replay_axis(&st, &cluster, &id).await {
                        Ok(_) => break,
                        Err(e) => {
                            tracing::error!(axis = %id, error = %e, "replay after a failed snapshot; again in 1 s");
                            tokio::select! {
                                _ = super::closed(&mut closing) => return,
                                _ = tokio::time::sleep(Duration::from_secs(1)) => {}
                            }
                        }
                    }
                }
            }
        }
    }
}

/// What became of a message ([`process`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Verdict {
    /// Applied, refused or a duplicate: acknowledged as such.
    Done,
    /// The axis is gone (acknowledged as for no axis).
    Gone,
    /// Not applied for a reason of this worker (a store write failed and the axis went
    /// back to its last snapshot): to be delivered again, after a replay.
    Retry,
}

/// Applies one message of axis `id` and acknowledges it as it deserves (applied, a
/// duplicate: acknowledged; refused: terminated; not applied for a reason of this worker:
/// delivered again later).
async fn process(
    st: &Arc<AppState>,
    cluster: &Arc<Cluster>,
    id: &str,
    msg: &jetstream::Message,
) -> Verdict {
    let Some(axis) = st.axis(id) else {
        unknown(cluster, id, msg).await;
        return Verdict::Gone;
    };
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
    let (s, a) = (st.clone(), axis.clone());
    let done = tokio::task::spawn_blocking(move || axis::apply_sequenced(&s, &a, &samples, seq))
        .await
        .map_err(ApiError::internal)
        .and_then(|r| r);
    match done {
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
            if let Err(e) = axis::commit(st, &axis).await {
                // The axis went back to its last snapshot: what came after it is
                // replayed from the stream (see `run_axis`), this message delivered again.
                tracing::error!(axis = %id, seq, error = %e.detail, "snapshot failed; message to be redelivered");
                ack(msg, AckKind::Nak(Some(Duration::from_secs(1)))).await;
                return Verdict::Retry;
            }
            cluster.metrics.applied.fetch_add(1, Ordering::Relaxed);
            ack(msg, AckKind::Ack).await;
            if out.applied.swaps > 0 {
                params::publish(cluster, &axis).await;
            }
        }
        Err(e) if e.error == ErrorCode::AxisDeleted => {
            unknown(cluster, id, msg).await;
            return Verdict::Gone;
        }
        Err(e) => {
            // Not the message's fault (a poisoned lock): delivered again later.
            tracing::error!(axis = %id, seq, error = %e.detail, "could not apply; message to be redelivered");
            ack(msg, AckKind::Nak(Some(Duration::from_secs(1)))).await;
            return Verdict::Retry;
        }
    }
    Verdict::Done
}

/// At start, before the worker's consumer: every axis given again the messages of its
/// subject after its [`Axis::stream_seq`](crate::service::Axis::stream_seq) (restored from
/// its last snapshot) up to the stream's last message now ([`replay_axis`]). After a crash
/// the axis is back at its last snapshot while the worker's consumer acknowledged what came
/// after; the replay applies that, and what the consumer then delivers again is a
/// duplicate. Every sample once.
pub async fn replay(st: &Arc<AppState>, cluster: &Arc<Cluster>) -> Result<(), String> {
    let ids: Vec<String> = st
        .axes
        .read()
        .map(|a| a.keys().cloned().collect())
        .unwrap_or_default();
    for id in ids {
        replay_axis(st, cluster, &id).await?;
    }
    Ok(())
}

/// How long a replay may wait for its next message.
const REPLAY_STALL: Duration = Duration::from_secs(30);

/// Gives axis `id` the messages of its subject after its sequence up to the stream's last
/// now, through [`process`], from a consumer of its own (deleted after); the messages
/// given. An error when a message could not be applied (the axis is back at its last
/// snapshot: replay again) or the stream stalls.
async fn replay_axis(st: &Arc<AppState>, cluster: &Arc<Cluster>, id: &str) -> Result<u64, String> {
    let Some(axis) = st.axis(id) else {
        return Ok(0);
    };
    let mut stream = cluster
        .js
        .get_stream(STREAM)
        .await
        .map_err(|e| format!("stream {STREAM}: {e}"))?;
    let last = stream
        .info()
        .await
        .map_err(|e| format!("stream {STREAM}: {e}"))?
        .state
        .last_sequence;
    let from = axis.stream_seq.load(Ordering::Acquire) + 1;
    if from > last {
        return Ok(0);
    }
    let consumer: jetstream::consumer::Consumer<pull::Config> = stream
        .create_consumer(pull::Config {
            description: Some(format!("flexid replay of {id}")),
            filter_subject: format!("{SAMPLES_PREFIX}{id}"),
            ack_policy: jetstream::consumer::AckPolicy::Explicit,
            deliver_policy: jetstream::consumer::DeliverPolicy::ByStartSequence {
                start_sequence: from,
            },
            inactive_threshold: Duration::from_secs(60),
            ..Default::default()
        })
        .await
        .map_err(|e| format!("replay of {id}: {e}"))?;
    let name = consumer.cached_info().name.clone();
    let mut left = consumer.cached_info().num_pending;
    let started = std::time::Instant::now();
    let mut replayed = 0u64;
    let mut outcome = Ok(());
    if left > 0 {
        let mut messages = consumer
            .messages()
            .await
            .map_err(|e| format!("replay of {id}: {e}"))?;
        while left > 0 {
            let msg = match tokio::time::timeout(REPLAY_STALL, messages.next()).await {
                Ok(Some(Ok(m))) => m,
                Ok(Some(Err(e))) => {
                    tracing::warn!(axis = %id, error = %e, "replaying");
                    continue;
                }
                Ok(None) => break,
                Err(_) => {
                    outcome = Err(format!(
                        "replay of {id}: no message for {} s with {left} to come",
                        REPLAY_STALL.as_secs()
                    ));
                    break;
                }
            };
            let Ok(info) = msg.info() else { continue };
            let (seq, pending) = (info.stream_sequence, info.pending);
            if seq > last {
                break;
            }
            match process(st, cluster, id, &msg).await {
                Verdict::Done => {}
                Verdict::Gone => break,
                Verdict::Retry => {
                    outcome = Err(format!("replay of {id}: message {seq} not applied"));
                    break;
                }
            }
            replayed += 1;
            left = pending;
        }
    }
    if let Err(e) = stream.delete_consumer(&name).await {
        tracing::debug!(axis = %id, error = %e, "replay consumer not deleted (it expires)");
    }
    outcome?;
    tracing::info!(axis = %id, from, to = last, messages = replayed, seconds = started.elapsed().as_secs_f64(), "replayed");
    Ok(replayed)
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
