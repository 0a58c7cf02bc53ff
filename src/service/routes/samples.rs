//! `POST /v1/axes/{id}/samples`: bodies parsed as they stream in, applied through the
//! axis's one ingestion path ([`crate::service::axis`]), within the service's limits.

use super::axis_or_404;
use crate::exchange::ColumnMap;
use crate::pipeline::Applied;
use crate::sample::Sample;
use crate::service::axis::{self, Delivery};
use crate::service::error::{ApiError, ErrorCode};
use crate::service::ingest::{Format, Parser};
use crate::service::metrics::Reason;
use crate::service::wire::Ingested;
use crate::service::{AppState, Axis};
use axum::Json;
use axum::body::Body;
use axum::extract::{Path, State};
use axum::http::HeaderMap;
use axum::response::{IntoResponse, Response};
use futures_util::StreamExt;
use std::sync::Arc;

/// Records applied per blocking step of a stream.
const STREAM_CHUNK: usize = 4096;

/// Applies the parsed records of a stream; a rejection names the record by its index in the
/// whole request and says how many were applied.
async fn flush_stream(
    st: &Arc<AppState>,
    axis: &Arc<Axis>,
    pending: &mut Vec<Sample>,
    total: &mut Applied,
) -> Result<(), ApiError> {
    let out = axis::apply(st, axis, std::mem::take(pending), Delivery::Stream).await?;
    add(total, &out.applied);
    // A long stream is made durable as it goes (a snapshot when one is due).
    axis::commit(st, axis).await?;
    match out.rejection {
        Some(r) => Err(ApiError::rejected(
            &r,
            total.accepted - out.applied.accepted,
            Some(total.accepted),
        )),
        None => Ok(()),
    }
}

fn add(total: &mut Applied, a: &Applied) {
    total.accepted += a.accepted;
    total.gaps_bridged += a.gaps_bridged;
    total.restarts += a.restarts;
    total.swaps += a.swaps;
}

/// 429 `busy` with `Retry-After`: the axis's queue is full.
fn busy(st: &AppState, id: &str) -> Response {
    st.metrics.reject_request(Reason::Busy);
    let mut r = ApiError::new(
        ErrorCode::Busy,
        format!(
            "axis '{id}' already has {} ingestion requests applying or waiting (--queue-depth); \
             retry after the time in Retry-After",
            st.limits.queue_depth
        ),
    )
    .into_response();
    r.headers_mut().insert(
        axum::http::header::RETRY_AFTER,
        axum::http::HeaderValue::from_static("1"),
    );
    r
}

/// A limit of [`crate::service::Limits`] reached while reading a request.
fn limit_error(st: &AppState, code: ErrorCode, detail: String) -> ApiError {
    st.metrics.reject_request(Reason::Limit);
    ApiError::new(code, detail)
}

/// Why reading a body stopped before its end.
enum Interrupt {
    Chunk(Option<axum::body::Bytes>),
    Failed(ApiError),
}

/// When a body must have arrived whole, and what to answer past it.
#[derive(Clone, Copy)]
struct Deadline {
    at: tokio::time::Instant,
    code: ErrorCode,
}

impl Deadline {
    fn of(limits: &crate::service::Limits, format: Format) -> Self {
        let (s, code) = if format.is_batch() {
            (limits.max_body_s, ErrorCode::BodyTimeout)
        } else {
            (limits.max_stream_s, ErrorCode::StreamTooLong)
        };
        Self {
            at: tokio::time::Instant::now() + std::time::Duration::from_secs_f64(s),
            code,
        }
    }

    fn error(&self, st: &AppState) -> ApiError {
        let detail = match self.code {
            ErrorCode::BodyTimeout => format!(
                "the body did not arrive whole within {} s (--max-body-s); send it faster, or as a stream",
                st.limits.max_body_s
            ),
            _ => format!(
                "a streamed request may last {} s (--max-stream-s); open a new one",
                st.limits.max_stream_s
            ),
        };
        limit_error(st, self.code, detail)
    }
}

async fn next_chunk(
    st: &AppState,
    stream: &mut axum::body::BodyDataStream,
    closing: &mut tokio::sync::watch::Receiver<bool>,
    deadline: Deadline,
) -> Interrupt {
    let idle = std::time::Duration::from_secs_f64(st.limits.idle_timeout_s);
    tokio::select! {
        next = tokio::time::timeout(idle, stream.next()) => match next {
            Err(_) => Interrupt::Failed(limit_error(
                st,
                ErrorCode::IdleTimeout,
                format!("no data for {} s (--idle-timeout)", st.limits.idle_timeout_s),
            )),
            Ok(Some(Ok(c))) => Interrupt::Chunk(Some(c)),
            Ok(Some(Err(e))) => Interrupt::Failed(ApiError::bad_request(format!("reading the body: {e}"))),
            Ok(None) => Interrupt::Chunk(None),
        },
        _ = tokio::time::sleep_until(deadline.at) => Interrupt::Failed(deadline.error(st)),
        _ = closing.wait_for(|c| *c) => Interrupt::Failed(ApiError::new(
            ErrorCode::ShuttingDown,
            "the service is shutting down; the records before this point were applied if the body is a stream",
        )),
    }
}

/// Reads the rest of a body away, unparsed and unkept, up to the body limit and within
/// `--max-body-s`: a client still sending then reads the answer instead of a broken
/// connection.
async fn drain(
    st: &AppState,
    stream: &mut axum::body::BodyDataStream,
    closing: &mut tokio::sync::watch::Receiver<bool>,
    mut read: u64,
) {
    let deadline = Deadline::of(&st.limits, Format::Json);
    while let Interrupt::Chunk(Some(c)) = next_chunk(st, stream, closing, deadline).await {
        read += c.len() as u64;
        if read > st.limits.max_body_bytes {
            break;
        }
    }
}

/// Whether a request refused before its body was read has its body read away first: only
/// a body of a stated length within `--max-body-bytes` and not waiting for
/// `100 Continue` (which reading it would send). A stream or an oversized body is answered
/// at once (its client sees the answer or a closed connection, not a wait).
fn drains(st: &AppState, headers: &HeaderMap) -> bool {
    let length = headers
        .get(axum::http::header::CONTENT_LENGTH)
        .and_then(|v| v.to_str().ok()?.parse::<u64>().ok());
    length.is_some_and(|n| n <= st.limits.max_body_bytes)
        && !headers.contains_key(axum::http::header::EXPECT)
}

/// The `X-Flexid-Columns` header (a CSV body's column mapping, the syntax of the command
/// line's `--columns`; it takes the place of the axis's own `columns`): 400 `bad_request`
/// when it does not parse or the body is not CSV.
fn columns(headers: &HeaderMap, format: Format) -> Result<Option<ColumnMap>, ApiError> {
    let Some(value) = headers.get("x-flexid-columns") else {
        return Ok(None);
    };
    let text = value.to_str().map_err(|_| {
        ApiError::bad_request("X-Flexid-Columns: not ASCII; e.g. t=t_s,u=qm_m,f=vir_V*35.15")
    })?;
    if format != Format::Csv {
        return Err(ApiError::bad_request(
            "X-Flexid-Columns maps the columns of a text/csv body; this body is not CSV",
        ));
    }
    text.parse()
        .map(Some)
        .map_err(|e| ApiError::bad_request(format!("X-Flexid-Columns: {e}")))
}

/// What a request's head says: its axis, body format and parser; an error here is answered
/// before the body is read.
fn prepare(
    st: &AppState,
    id: &str,
    headers: &HeaderMap,
) -> Result<(Arc<Axis>, Format, Parser), ApiError> {
    let axis = axis_or_404(st, id)?;
    let ct = headers
        .get(axum::http::header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .unwrap_or("");
    let format = Format::from_content_type(ct).ok_or_else(|| {
        ApiError::new(
            ErrorCode::UnsupportedMediaType,
            format!("Content-Type '{ct}': use application/json, application/x-ndjson, text/csv or application/octet-stream"),
        )
    })?;
    let fields = match headers.get("x-flexid-fields").map(|v| v.to_str()) {
        None => None,
        Some(Ok(f)) => Some(f),
        Some(Err(_)) => {
            return Err(ApiError::bad_request(
                "X-Flexid-Fields: not ASCII; name the fields, e.g. t,u,f,ddy",
            ));
        }
    };
    // The request's own mapping, else the axis's (for CSV bodies only).
    let columns = match columns(headers, format)? {
        Some(c) => Some(c),
        None if format == Format::Csv => axis.columns.clone(),
        None => None,
    };
    let parser = Parser::with_columns(format, fields, columns)?;
    Ok((axis, format, parser))
}

/// `POST /v1/axes/{id}/samples`.
pub async fn post_samples(
    State(st): State<Arc<AppState>>,
    Path(id): Path<String>,
    headers: HeaderMap,
    body: Body,
) -> Result<Response, ApiError> {
    let prepared = if st.cluster.get().is_some() && st.axis(&id).is_some() {
        // A worker applies only what the stream delivers (`docs`: README, "A cluster").
        Err(ApiError::use_the_stream(&id))
    } else {
        prepare(&st, &id, &headers)
    };
    let (axis, format, mut parser) = match prepared {
        Ok(head) => head,
        Err(e) => {
            // A client still sending the body reads the answer, not a broken connection.
            if drains(&st, &headers) {
                let mut closing = st.closing.subscribe();
                drain(&st, &mut body.into_data_stream(), &mut closing, 0).await;
            }
            return Err(e);
        }
    };
    let Ok(_permit) = axis.queue.try_acquire() else {
        // Read the body away (without parsing or keeping it) so that the client, still
        // sending, gets the 429 instead of a broken connection.
        let mut closing = st.closing.subscribe();
        drain(&st, &mut body.into_data_stream(), &mut closing, 0).await;
        return Ok(busy(&st, &id));
    };
    let limits = st.limits;
    if let Some(n) = headers
        .get(axum::http::header::CONTENT_LENGTH)
        .and_then(|v| v.to_str().ok()?.parse::<u64>().ok())
        && n > limits.max_body_bytes
    {
        return Err(limit_error(
            &st,
            ErrorCode::BodyTooLarge,
            format!(
                "the body has {n} bytes; at most {} (--max-body-bytes)",
                limits.max_body_bytes
            ),
        ));
    }
    let started = std::time::Instant::now();
    let mut closing = st.closing.subscribe();
    let mut stream = body.into_data_stream();
    let mut total = Applied::default();
    let mut pending = Vec::new();
    let mut bytes = 0u64;
    let deadline = Deadline::of(&limits, format);
    loop {
        let mut stop = match next_chunk(&st, &mut stream, &mut closing, deadline).await {
            Interrupt::Failed(e) => Err(e),
            Interrupt::Chunk(chunk) => {
                bytes += chunk.as_ref().map_or(0, |c| c.len() as u64);
                let parsed = match &chunk {
                    Some(c) => parser.feed(c, &mut pending),
                    None => parser.finish(&mut pending),
                };
                if let Err(e) = parsed {
                    st.metrics.reject_samples(Reason::Malformed, 1);
                    Err(e)
                } else if bytes > limits.max_body_bytes {
                    Err(limit_error(
                        &st,
                        ErrorCode::BodyTooLarge,
                        format!(
                            "the body is over {} bytes (--max-body-bytes)",
                            limits.max_body_bytes
                        ),
                    ))
                } else if parser.records() > limits.max_records {
                    // A stream applies the records up to the limit, not one more.
                    let over = parser.records() - limits.max_records;
                    pending.truncate(pending.len().saturating_sub(over));
                    Err(limit_error(
                        &st,
                        ErrorCode::TooManyRecords,
                        format!(
                            "more than {} records in one request (--max-records)",
                            limits.max_records
                        ),
                    ))
                } else if !format.is_batch()
                    && started.elapsed().as_secs_f64() > limits.max_stream_s
                {
                    Err(limit_error(
                        &st,
                        ErrorCode::StreamTooLong,
                        format!(
                            "a streamed request may last {} s (--max-stream-s); open a new one",
                            limits.max_stream_s
                        ),
                    ))
                } else {
                    Ok(chunk.is_none())
                }
            }
        };
        if !format.is_batch() {
            let due = pending.len() >= STREAM_CHUNK || !matches!(stop, Ok(false));
            if due && let Err(e) = flush_stream(&st, &axis, &mut pending, &mut total).await {
                stop = Err(e);
            }
        }
        match stop {
            Ok(false) => continue,
            Ok(true) => break,
            Err(mut e) => {
                // After a store failure or a delete nothing unsnapshotted is applied: the
                // axis's `samples` says where to resume, not `accepted`.
                let kept = !matches!(
                    e.error,
                    ErrorCode::StoreFull | ErrorCode::StoreUnavailable | ErrorCode::AxisDeleted
                );
                if kept && !format.is_batch() && e.accepted.is_none() {
                    e.accepted = Some(total.accepted);
                }
                // What already stopped reading (or must not wait) is not drained.
                if !matches!(
                    e.error,
                    ErrorCode::BodyTooLarge
                        | ErrorCode::IdleTimeout
                        | ErrorCode::ShuttingDown
                        | ErrorCode::BodyTimeout
                        | ErrorCode::StreamTooLong
                ) {
                    drain(&st, &mut stream, &mut closing, bytes).await;
                }
                return Err(e);
            }
        }
    }
    if format.is_batch() {
        let out = axis::apply(&st, &axis, pending, Delivery::Batch).await?;
        if let Some(r) = out.rejection {
            return Err(ApiError::rejected(&r, 0, Some(0)));
        }
        total = out.applied;
    }
    axis::commit(&st, &axis).await?;
    let answer: Ingested = axis.ingested(&total);
    Ok(Json(answer).into_response())
}
