//! `GET /v1/axes/{id}/ws`: WebSocket ingestion. Each binary frame carries packed
//! little-endian f64 records (fields from the `fields` query parameter, default
//! `t,u,f,ddy`); the server answers each frame with a text frame holding what it applied
//! and the latest estimates. A bad frame is answered with the usual error body and the
//! socket is closed; the records before the bad one stay applied (a stream).

use super::axis::{self, Delivery};
use super::error::{ApiError, ErrorCode};
use super::ingest::{Format, Parser};
use super::metrics::Reason;
use super::wire::{EstimateWire, FrameAnswer, Tcp};
use super::{AppState, Axis};
use crate::sample::Sample;
use axum::extract::ws::{Message, WebSocket, WebSocketUpgrade};
use axum::extract::{Path, Query, State};
use axum::response::Response;
use serde::Deserialize;
use std::sync::Arc;

/// Query parameters of the upgrade.
#[derive(Debug, Deserialize)]
pub struct WsQuery {
    /// Comma-separated field list of a record (default `t,u,f,ddy`).
    pub fields: Option<String>,
}

/// Largest frame [bytes].
const MAX_FRAME: usize = 16 << 20;

/// The upgrade handler.
pub async fn upgrade(
    State(st): State<Arc<AppState>>,
    Path(id): Path<String>,
    Query(q): Query<WsQuery>,
    ws: Result<WebSocketUpgrade, axum::extract::ws::rejection::WebSocketUpgradeRejection>,
) -> Result<Response, ApiError> {
    let axis = st.axis(&id).ok_or_else(|| ApiError::no_axis(&id))?;
    if st.cluster.get().is_some() {
        return Err(ApiError::use_the_stream(&id));
    }
    let ws = ws.map_err(|e| {
        ApiError::new(
            ErrorCode::UpgradeRequired,
            format!("this route takes a WebSocket upgrade: {e}"),
        )
    })?;
    // Check the field list before upgrading, so that a bad one is a plain 400.
    Parser::new(Format::Binary, q.fields.as_deref())?;
    Ok(ws
        .max_message_size(MAX_FRAME)
        .on_upgrade(move |socket| session(socket, st, axis, q.fields)))
}

async fn session(
    mut socket: WebSocket,
    st: Arc<AppState>,
    axis: Arc<Axis>,
    fields: Option<String>,
) {
    let mut total = 0usize;
    let mut closing = st.closing.subscribe();
    let limits = st.limits;
    let deadline =
        tokio::time::Instant::now() + std::time::Duration::from_secs_f64(limits.max_stream_s);
    let idle = std::time::Duration::from_secs_f64(
        limits.idle_timeout_s.max(limits.max_stream_s.min(60.0)),
    );
    loop {
        let msg = tokio::select! {
            m = tokio::time::timeout(idle, socket.recv()) => match m {
                Ok(Some(Ok(m))) => m,
                Ok(Some(Err(e))) => {
                    // A frame the socket could not take (over `MAX_FRAME`, or not a
                    // WebSocket frame): said in an error frame before the close, not a reset.
                    let text = e.to_string();
                    let e = if text.contains("too long") {
                        let mut e = ApiError::new(
                            ErrorCode::BodyTooLarge,
                            format!("a frame may hold {MAX_FRAME} bytes: {text}"),
                        );
                        e.accepted = Some(total);
                        e
                    } else {
                        ApiError::new(ErrorCode::MalformedBody, text)
                    };
                    st.metrics.reject_request(Reason::Limit);
                    finish(&mut socket, &e).await;
                    break;
                }
                Ok(None) => break,
                Err(_) => {
                    let e = ApiError::new(ErrorCode::IdleTimeout, "no frame for too long");
                    finish(&mut socket, &e).await;
                    break;
                }
            },
            _ = tokio::time::sleep_until(deadline) => {
                let mut e = ApiError::new(ErrorCode::StreamTooLong, format!("a WebSocket session may last {} s (--max-stream-s); open a new one", limits.max_stream_s));
                e.accepted = Some(total);
                st.metrics.reject_request(Reason::Limit);
                finish(&mut socket, &e).await;
                break;
            }
            _ = async { let _ = closing.wait_for(|c| *c).await; } => {
                let mut e = ApiError::new(ErrorCode::ShuttingDown, "the service is shutting down");
                e.accepted = Some(total);
                finish(&mut socket, &e).await;
                break;
            }
        };
        let reply = match msg {
            Message::Binary(bytes) => match axis.queue.try_acquire() {
                Ok(_permit) => frame(&st, &axis, fields.as_deref(), &bytes, &mut total).await,
                Err(_) => {
                    // The axis is busy with other requests: this frame is refused, the
                    // session goes on (the client may send it again).
                    st.metrics.reject_request(Reason::Busy);
                    let e = ApiError::new(
                        ErrorCode::Busy,
                        "the axis is busy with other requests: this frame was not applied; send it again",
                    );
                    if socket
                        .send(Message::Text(
                            serde_json::to_string(&e).unwrap_or_default().into(),
                        ))
                        .await
                        .is_err()
                    {
                        break;
                    }
                    continue;
                }
            },
            Message::Close(_) => break,
            Message::Ping(_) | Message::Pong(_) => continue,
            Message::Text(_) => Err(ApiError::bad_request(
                "send binary frames of packed little-endian f64 records",
            )),
        };
        match reply {
            Ok(answer) => {
                let text = serde_json::to_string(&answer).unwrap_or_default();
                if socket.send(Message::Text(text.into())).await.is_err() {
                    break;
                }
            }
            Err(e) => {
                finish(&mut socket, &e).await;
                break;
            }
        }
    }
    // A failure is logged (as an internal error); the session is over either way.
    let _ = axis::commit(&st, &axis).await;
}

/// Sends the error and closes the socket.
async fn finish(socket: &mut WebSocket, e: &ApiError) {
    let body = serde_json::to_string(e).unwrap_or_default();
    let _ = socket.send(Message::Text(body.into())).await;
    let _ = socket.send(Message::Close(None)).await;
}

/// The records of one binary frame: packed little-endian f64, `fields` as in the query
/// (default `t,u,f,ddy`). A frame holds whole records only; one that ends inside a record
/// is refused (400 `malformed_record`, naming it). No IO: what the session applies.
pub fn parse_frame(fields: Option<&str>, bytes: &[u8]) -> Result<Vec<Sample>, ApiError> {
    let mut parser = Parser::new(Format::Binary, fields)?;
    let mut samples = Vec::new();
    parser.feed(bytes, &mut samples)?;
    parser.finish(&mut samples)?;
    Ok(samples)
}

async fn frame(
    st: &Arc<AppState>,
    axis: &Arc<Axis>,
    fields: Option<&str>,
    bytes: &[u8],
    total: &mut usize,
) -> Result<FrameAnswer, ApiError> {
    let samples = parse_frame(fields, bytes).map_err(|mut e| {
        // The field list was checked at the upgrade: what fails here is the frame.
        e.accepted = Some(*total);
        e
    })?;
    let out = axis::apply(st, axis, samples, Delivery::Stream).await?;
    *total += out.applied.accepted;
    if let Some(r) = out.rejection {
        return Err(ApiError::rejected(
            &r,
            *total - out.applied.accepted,
            Some(*total),
        ));
    }
    axis::commit(st, axis).await?;
    let (axis, accepted) = (axis.clone(), out.applied.accepted);
    tokio::task::spawn_blocking(move || {
        let p = axis.pipeline.lock().map_err(ApiError::internal)?;
        Ok(FrameAnswer {
            accepted,
            samples: p.samples(),
            latest: p.last_tcp().as_ref().map(Tcp::from),
            ekf: p.ekf().as_ref().map(EstimateWire::from),
        })
    })
    .await
    .map_err(ApiError::internal)?
}
