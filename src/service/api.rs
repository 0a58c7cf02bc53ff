//! Routes, handlers and wire types of `/v1` (documented in `api/openapi.yaml`).

use super::error::ApiError;
use super::ingest::{Format, Parser};
use super::store::{Snapshot, StoredAxis};
use super::{AppState, Axis, Limits};
use crate::ident::Estimate;
use crate::model::ModalParams;
use crate::pipeline::{Applied, AxisConfig, AxisPipeline, Event, Rejection};
use axum::Json;
use axum::Router;
use axum::body::Body;
use axum::extract::{Path, State};
use axum::http::{HeaderMap, StatusCode};
use axum::response::{IntoResponse, Response};
use futures_util::StreamExt;
use serde::{Deserialize, Serialize};
use serde_json::{Value, json};
use std::sync::{Arc, Mutex};

/// Records applied per blocking step of a stream.
const STREAM_CHUNK: usize = 4096;
/// Samples between two snapshots.
const SNAPSHOT_EVERY: u64 = 10_000;

/// Declares every route once: the router is built from this list, and `ROUTES` (which
/// the OpenAPI test holds to `api/openapi.yaml`) is the same list.
macro_rules! routes {
    ($($method:ident $path:literal => $handler:expr,)*) => {
        /// Every `(method, path)` the router answers.
        pub const ROUTES: &[(&str, &str)] = &[$((stringify!($method), $path)),*];

        /// The router of the whole service.
        pub fn router(state: Arc<AppState>) -> Router {
            Router::new()
                $(.route($path, axum::routing::$method($handler)))*
                .merge(super::page::router())
                .layer(axum::middleware::from_fn_with_state(state.clone(), super::auth::require_token))
                .layer(axum::middleware::from_fn(trace_request))
                .with_state(state)
        }
    };
}

routes! {
    get "/healthz" => healthz,
    get "/metrics" => get_metrics,
    post "/v1/axes" => create_axis,
    get "/v1/axes" => list_axes,
    get "/v1/axes/{id}" => get_axis,
    delete "/v1/axes/{id}" => delete_axis,
    post "/v1/axes/{id}/samples" => post_samples,
    get "/v1/axes/{id}/parameters" => get_parameters,
    get "/v1/axes/{id}/estimates" => get_estimates,
    get "/v1/axes/{id}/observer" => get_observer,
    get "/v1/axes/{id}/drift" => get_drift,
    post "/v1/axes/{id}/simulate" => super::simulate::start,
    get "/v1/axes/{id}/sensitivity" => get_sensitivity,
    get "/v1/axes/{id}/events" => get_events,
    get "/v1/axes/{id}/ws" => super::ws::upgrade,
}

/// A span per request (method, path), and one line with the status and the time taken.
async fn trace_request(
    req: axum::extract::Request,
    next: axum::middleware::Next,
) -> axum::response::Response {
    use tracing::Instrument;
    let span = tracing::info_span!("request", method = %req.method(), path = %req.uri().path());
    async move {
        let start = std::time::Instant::now();
        let response = next.run(req).await;
        let status = response.status().as_u16();
        let ms = start.elapsed().as_secs_f64() * 1e3;
        if status >= 500 {
            tracing::error!(status, ms, "answered");
        } else if status >= 400 {
            tracing::warn!(status, ms, "answered");
        } else {
            tracing::debug!(status, ms, "answered");
        }
        response
    }
    .instrument(span)
    .await
}

async fn healthz() -> Json<Value> {
    Json(json!({"status": "ok"}))
}

/// Every axis, in id order (the map's lock is held only to clone the handles).
fn all_axes(st: &AppState) -> Result<Vec<Arc<Axis>>, ApiError> {
    Ok(st
        .axes
        .read()
        .map_err(ApiError::internal)?
        .values()
        .cloned()
        .collect())
}

async fn get_metrics(State(st): State<Arc<AppState>>) -> Result<Response, ApiError> {
    let axes = all_axes(&st)?;
    let gauges: Vec<(
        String,
        &super::metrics::AxisMetrics,
        super::metrics::AxisGauges,
    )> = axes
        .iter()
        .map(|a| {
            let mut g = super::metrics::AxisGauges {
                queue_depth: st.limits.queue_depth - a.queue.available_permits(),
                ..Default::default()
            };
            if let Ok(p) = a.pipeline.lock() {
                g.swaps = p.observer().swaps();
                g.alarms = p.tracker().alarms().len() as u64;
                g.ekf_resets = p.ekf().map_or(0, |e| e.figures.resets);
                g.samples = p.samples();
            }
            (a.id.clone(), &a.metrics, g)
        })
        .collect();
    let text = super::metrics::render(&st.metrics, &gauges);
    Ok((
        [(
            axum::http::header::CONTENT_TYPE,
            "text/plain; version=0.0.4; charset=utf-8",
        )],
        text,
    )
        .into_response())
}

/// Initial parameters on the wire.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InitialWire {
    /// Natural frequency [Hz] (or `wn_rad_s`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fn_hz: Option<f64>,
    /// Natural frequency [rad/s] (or `fn_hz`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub wn_rad_s: Option<f64>,
    /// Damping ratio.
    pub xi: f64,
    /// Slide mass [kg].
    pub m1_kg: f64,
    /// Mass ratio.
    pub mu: f64,
}

impl InitialWire {
    fn params(&self) -> Result<ModalParams, ApiError> {
        let wn = match (self.fn_hz, self.wn_rad_s) {
            (Some(f), None) => 2.0 * std::f64::consts::PI * f,
            (None, Some(w)) => w,
            _ => {
                return Err(ApiError::bad_request(
                    "initial: give exactly one of fn_hz, wn_rad_s",
                ));
            }
        };
        ModalParams::new(wn, self.xi, self.m1_kg, self.mu)
            .map_err(|e| ApiError::bad_request(format!("initial.{e}")))
    }
}

/// `POST /v1/axes`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CreateAxis {
    /// Axis id: 1 to 64 characters from `[A-Za-z0-9_.-]`.
    pub id: String,
    /// Sample period [s].
    pub sample_period_s: f64,
    /// Initial parameters (default: 50 Hz, 0.05, 100 kg, 0.5, a generic guess).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub initial: Option<InitialWire>,
    /// Identifiers to run (default both).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub identifiers: Option<Vec<String>>,
}

/// The generic initial guess of an axis created without one.
pub fn default_initial() -> ModalParams {
    ModalParams::from_fn_hz(50.0, 0.05, 100.0, 0.5).expect("valid defaults")
}

fn valid_id(id: &str) -> bool {
    (1..=64).contains(&id.len())
        && id
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || "_.-".contains(c))
}

fn pipeline_config(req: &CreateAxis, initial: Option<ModalParams>) -> Result<AxisConfig, ApiError> {
    if !valid_id(&req.id) {
        return Err(ApiError::bad_request(
            "id: 1 to 64 characters from A-Z a-z 0-9 _ . -",
        ));
    }
    if !(req.sample_period_s.is_finite() && req.sample_period_s > 0.0 && req.sample_period_s <= 1.0)
    {
        return Err(ApiError::bad_request(format!(
            "sample_period_s = {}: must be in (0, 1] s",
            req.sample_period_s
        )));
    }
    let params = match (initial, &req.initial) {
        (Some(p), _) => p,
        (None, Some(w)) => w.params()?,
        (None, None) => default_initial(),
    };
    let mut cfg = AxisConfig::new(req.sample_period_s, params);
    if let Some(ids) = &req.identifiers {
        if ids.is_empty() {
            return Err(ApiError::bad_request(
                "identifiers: give at least one of \"ekf\", \"rls\"",
            ));
        }
        for i in ids {
            if i != "ekf" && i != "rls" {
                return Err(ApiError::bad_request(format!(
                    "identifiers: unknown '{i}' (known: ekf, rls)"
                )));
            }
        }
        cfg.ekf = ids.iter().any(|i| i == "ekf");
        cfg.rls = ids.iter().any(|i| i == "rls");
    }
    Ok(cfg)
}

fn new_axis(req: &CreateAxis, cfg: AxisConfig, limits: &Limits) -> Result<Axis, ApiError> {
    let pipeline = AxisPipeline::new(cfg)
        .map_err(|e| ApiError::bad_request(format!("initial parameters: {e}")))?;
    Ok(Axis {
        id: req.id.clone(),
        config_json: serde_json::to_string(req).map_err(ApiError::internal)?,
        pipeline: Mutex::new(pipeline),
        truth: Mutex::new(None),
        snapshot_samples: Mutex::new(0),
        simulation: Mutex::new(None),
        stored: Mutex::new((0, 0)),
        queue: tokio::sync::Semaphore::new(limits.queue_depth),
        metrics: Default::default(),
    })
}

/// Rebuilds an axis from the store, warm-started from its last snapshot.
pub fn restore_axis(
    stored: &StoredAxis,
    snapshot: Option<&Snapshot>,
    limits: &Limits,
) -> Result<Axis, String> {
    let req: CreateAxis = serde_json::from_str(&stored.config).map_err(|e| e.to_string())?;
    let warm = snapshot.and_then(|s| {
        let v: Value = serde_json::from_str(&s.params).ok()?;
        let p = &v["observer"];
        ModalParams::new(
            p["wn_rad_s"].as_f64()?,
            p["xi"].as_f64()?,
            p["m1_kg"].as_f64()?,
            p["mu"].as_f64()?,
        )
        .ok()
    });
    let cfg = pipeline_config(&req, warm).map_err(|e| e.detail)?;
    let axis = new_axis(&req, cfg, limits).map_err(|e| e.detail)?;
    if let Some(s) = snapshot {
        if let Ok(mut p) = axis.pipeline.lock() {
            p.resume(s.samples, s.t);
        }
        if let Ok(mut n) = axis.snapshot_samples.lock() {
            *n = s.samples;
        }
    }
    Ok(axis)
}

/// Creates an axis (the store write is synchronous: call from a blocking context).
pub fn create_internal(st: &AppState, req: &CreateAxis) -> Result<Value, ApiError> {
    let cfg = pipeline_config(req, None)?;
    let axis = Arc::new(new_axis(req, cfg, &st.limits)?);
    let mut axes = st.axes.write().map_err(ApiError::internal)?;
    if axes.contains_key(&req.id) {
        return Err(ApiError::new(
            StatusCode::CONFLICT,
            "conflict",
            format!("axis '{}' exists", req.id),
        ));
    }
    if axes.len() >= st.limits.max_axes {
        return Err(ApiError::new(
            StatusCode::FORBIDDEN,
            "axis_limit",
            format!(
                "this service serves at most {} axes (--max-axes); delete one first",
                st.limits.max_axes
            ),
        ));
    }
    st.store
        .add_axis(&axis.id, &axis.config_json)
        .map_err(ApiError::internal)?;
    let summary = axis_summary(&axis);
    axes.insert(req.id.clone(), axis);
    tracing::info!(axis = %req.id, "axis created");
    Ok(summary)
}

async fn create_axis(
    State(st): State<Arc<AppState>>,
    body: axum::body::Bytes,
) -> Result<(StatusCode, Json<Value>), ApiError> {
    let req: CreateAxis = serde_json::from_slice(&body).map_err(|e| {
        ApiError::new(
            StatusCode::BAD_REQUEST,
            "malformed_body",
            format!("axis: {e}"),
        )
    })?;
    let state = st.clone();
    let summary = tokio::task::spawn_blocking(move || create_internal(&state, &req))
        .await
        .map_err(ApiError::internal)??;
    Ok((StatusCode::CREATED, Json(summary)))
}

fn axis_or_404(st: &AppState, id: &str) -> Result<Arc<Axis>, ApiError> {
    st.axis(id)
        .ok_or_else(|| ApiError::not_found(format!("no axis '{id}'")))
}

fn axis_summary(axis: &Axis) -> Value {
    let Ok(p) = axis.pipeline.lock() else {
        return json!({"id": axis.id});
    };
    let status = match p.active() {
        Some(crate::pipeline::Active::Ekf) => p.ekf().map(|e| e.status.as_str()),
        Some(crate::pipeline::Active::Rls) => p.rls().map(|e| e.status.as_str()),
        None => None,
    };
    let identifiers: Vec<&str> = [
        p.config().ekf.then_some("ekf"),
        p.config().rls.then_some("rls"),
    ]
    .into_iter()
    .flatten()
    .collect();
    json!({
        "id": axis.id,
        "sample_period_s": p.config().sample_period_s,
        "samples": p.samples(),
        "active": p.active().map(|a| a.as_str()),
        "status": status,
        "identifiers": identifiers,
        "simulated": axis.truth.lock().map(|t| t.is_some()).unwrap_or(false),
        "health": health_json(&p),
    })
}

async fn list_axes(State(st): State<Arc<AppState>>) -> Result<Json<Value>, ApiError> {
    let axes = all_axes(&st)?;
    Ok(Json(
        json!({"axes": axes.iter().map(|a| axis_summary(a)).collect::<Vec<_>>()}),
    ))
}

async fn get_axis(
    State(st): State<Arc<AppState>>,
    Path(id): Path<String>,
) -> Result<Json<Value>, ApiError> {
    Ok(Json(axis_summary(&*axis_or_404(&st, &id)?)))
}

async fn delete_axis(
    State(st): State<Arc<AppState>>,
    Path(id): Path<String>,
) -> Result<StatusCode, ApiError> {
    let axis = st
        .axes
        .write()
        .map_err(ApiError::internal)?
        .remove(&id)
        .ok_or_else(|| ApiError::not_found(format!("no axis '{id}'")))?;
    if let Ok(mut sim) = axis.simulation.lock()
        && let Some(task) = sim.take()
    {
        task.abort();
    }
    let state = st.clone();
    tokio::task::spawn_blocking(move || state.store.remove_axis(&id))
        .await
        .map_err(ApiError::internal)?
        .map_err(ApiError::internal)?;
    Ok(StatusCode::NO_CONTENT)
}

pub(crate) fn rejection_error(r: &Rejection, offset: usize, accepted: Option<usize>) -> ApiError {
    let (index, code) = (r.index(), r.code());
    let mut e =
        ApiError::new(StatusCode::UNPROCESSABLE_ENTITY, code, r.to_string()).at(offset + index);
    e.detail = format!(
        "record {}: {}",
        offset + index,
        r.to_string()
            .split_once(": ")
            .map_or(r.to_string(), |(_, d)| d.to_string())
    );
    e.accepted = accepted;
    e
}

/// Applies samples on a blocking thread, counting them and timing the pipeline.
pub(crate) async fn apply_blocking(
    st: &Arc<AppState>,
    axis: Arc<Axis>,
    batch: Vec<crate::sample::Sample>,
    stream: bool,
) -> Result<(Applied, Option<Rejection>), ApiError> {
    let n = batch.len();
    let (applied, rejection) = tokio::task::spawn_blocking({
        let axis = axis.clone();
        move || {
            let _span = tracing::info_span!("axis", axis = %axis.id).entered();
            let mut p = axis.pipeline.lock().map_err(ApiError::internal)?;
            let start = std::time::Instant::now();
            let out = if stream {
                p.apply_stream(&batch)
            } else {
                match p.apply(&batch) {
                    Ok(a) => (a, None),
                    Err(r) => (Applied::default(), Some(r)),
                }
            };
            axis.metrics
                .step
                .observe_batch(out.0.accepted, start.elapsed().as_secs_f64());
            Ok::<_, ApiError>(out)
        }
    })
    .await
    .map_err(ApiError::internal)??;
    axis.metrics.accepted.fetch_add(
        applied.accepted as u64,
        std::sync::atomic::Ordering::Relaxed,
    );
    if let Some(r) = &rejection {
        // A stream stops at the bad record; a batch is turned away whole.
        let turned_away = if stream { 1 } else { n as u64 };
        st.metrics.reject(r.code(), turned_away);
    }
    Ok((applied, rejection))
}

/// Applies the parsed records of a stream; a rejection names the record by its index in the
/// whole request and says how many were applied.
async fn flush_stream(
    st: &Arc<AppState>,
    axis: &Arc<Axis>,
    pending: &mut Vec<crate::sample::Sample>,
    total: &mut Applied,
) -> Result<(), ApiError> {
    let (a, r) = apply_blocking(st, axis.clone(), std::mem::take(pending), true).await?;
    add(total, &a);
    match r {
        Some(r) => Err(rejection_error(
            &r,
            total.accepted - a.accepted,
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
    st.metrics.reject("busy", 1);
    let mut r = ApiError::new(
        StatusCode::TOO_MANY_REQUESTS,
        "busy",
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

/// A limit of [`Limits`] reached while reading a request.
fn limit_error(st: &AppState, status: StatusCode, code: &'static str, detail: String) -> ApiError {
    st.metrics.reject("limit", 1);
    ApiError::new(status, code, detail)
}

/// Why reading a body stopped before its end.
enum Interrupt {
    Chunk(Option<axum::body::Bytes>),
    Failed(ApiError),
}

async fn next_chunk(
    st: &AppState,
    stream: &mut axum::body::BodyDataStream,
    closing: &mut tokio::sync::watch::Receiver<bool>,
) -> Interrupt {
    let idle = std::time::Duration::from_secs_f64(st.limits.idle_timeout_s);
    tokio::select! {
        next = tokio::time::timeout(idle, stream.next()) => match next {
            Err(_) => Interrupt::Failed(limit_error(
                st,
                StatusCode::REQUEST_TIMEOUT,
                "idle_timeout",
                format!("no data for {} s (--idle-timeout)", st.limits.idle_timeout_s),
            )),
            Ok(Some(Ok(c))) => Interrupt::Chunk(Some(c)),
            Ok(Some(Err(e))) => Interrupt::Failed(ApiError::bad_request(format!("reading the body: {e}"))),
            Ok(None) => Interrupt::Chunk(None),
        },
        _ = closing.wait_for(|c| *c) => Interrupt::Failed(ApiError::new(
            StatusCode::SERVICE_UNAVAILABLE,
            "shutting_down",
            "the service is shutting down; the records before this point were applied if the body is a stream",
        )),
    }
}

/// Reads the rest of a body away, unparsed and unkept, up to the body limit: a client still
/// sending then reads the answer instead of a broken connection.
async fn drain(
    st: &AppState,
    stream: &mut axum::body::BodyDataStream,
    closing: &mut tokio::sync::watch::Receiver<bool>,
    mut read: u64,
) {
    while let Interrupt::Chunk(Some(c)) = next_chunk(st, stream, closing).await {
        read += c.len() as u64;
        if read > st.limits.max_body_bytes {
            break;
        }
    }
}

async fn post_samples(
    State(st): State<Arc<AppState>>,
    Path(id): Path<String>,
    headers: HeaderMap,
    body: Body,
) -> Result<Response, ApiError> {
    let axis = axis_or_404(&st, &id)?;
    let ct = headers
        .get(axum::http::header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .unwrap_or("");
    let format = Format::from_content_type(ct).ok_or_else(|| {
        ApiError::new(
            StatusCode::UNSUPPORTED_MEDIA_TYPE,
            "unsupported_media_type",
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
    let mut parser = Parser::new(format, fields)?;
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
            StatusCode::PAYLOAD_TOO_LARGE,
            "body_too_large",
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
    loop {
        let mut stop = match next_chunk(&st, &mut stream, &mut closing).await {
            Interrupt::Failed(e) => Err(e),
            Interrupt::Chunk(chunk) => {
                bytes += chunk.as_ref().map_or(0, |c| c.len() as u64);
                let parsed = match &chunk {
                    Some(c) => parser.feed(c, &mut pending),
                    None => parser.finish(&mut pending),
                };
                if let Err(e) = parsed {
                    st.metrics.reject("malformed", 1);
                    Err(e)
                } else if bytes > limits.max_body_bytes {
                    Err(limit_error(
                        &st,
                        StatusCode::PAYLOAD_TOO_LARGE,
                        "body_too_large",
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
                        StatusCode::PAYLOAD_TOO_LARGE,
                        "too_many_records",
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
                        StatusCode::REQUEST_TIMEOUT,
                        "stream_too_long",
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
                if !format.is_batch() && e.accepted.is_none() {
                    e.accepted = Some(total.accepted);
                }
                if !matches!(e.error, "body_too_large" | "idle_timeout" | "shutting_down") {
                    drain(&st, &mut stream, &mut closing, bytes).await;
                }
                return Err(e);
            }
        }
    }
    if format.is_batch() {
        let (a, r) = apply_blocking(&st, axis.clone(), pending, false).await?;
        if let Some(r) = r {
            return Err(rejection_error(&r, 0, Some(0)));
        }
        total = a;
    }
    let state = st.clone();
    let snap_axis = axis.clone();
    tokio::task::spawn_blocking(move || snapshot(&state, &snap_axis, false))
        .await
        .map_err(ApiError::internal)?
        .map_err(ApiError::internal)?;
    let samples = axis.pipeline.lock().map(|p| p.samples()).unwrap_or(0);
    let snapshot_samples = axis.snapshot_samples.lock().map(|n| *n).unwrap_or(0);
    Ok(Json(json!({
        "accepted": total.accepted,
        "samples": samples,
        "snapshot_samples": snapshot_samples,
        "gaps_bridged": total.gaps_bridged,
        "restarts": total.restarts,
        "swaps": total.swaps,
    }))
    .into_response())
}

/// What looks wrong with an axis's data now, as `[{issue, detail, ...}]` (empty: nothing).
fn health_json(p: &AxisPipeline) -> Value {
    use crate::ident::consistency::Verdict;
    use crate::pipeline::HealthIssue;
    p.health()
        .iter()
        .map(|h| {
            let mut v = match h {
                HealthIssue::Stuck {
                    channel,
                    since_t,
                    samples,
                } => json!({"issue": "stuck", "channel": channel, "since_t": since_t, "samples": samples}),
                HealthIssue::ObserverRestarted { t } => json!({"issue": "observer_restarted", "t": t}),
                HealthIssue::Accelerometer { verdict } => match verdict {
                    Verdict::SignFlipped { correlation } => {
                        json!({"issue": "accelerometer_sign_flipped", "correlation": correlation})
                    }
                    Verdict::GainOff { gain } => json!({"issue": "accelerometer_gain", "gain": gain}),
                    Verdict::Unrelated { correlation } => {
                        json!({"issue": "accelerometer_unrelated", "correlation": correlation})
                    }
                    Verdict::Undecided | Verdict::Consistent { .. } => {
                        json!({"issue": "accelerometer"})
                    }
                },
            };
            v["detail"] = json!(h.to_string());
            v
        })
        .collect()
}

fn estimate_json(e: &Estimate) -> Value {
    let p = e.params;
    json!({
        "status": e.status.as_str(),
        "wn_rad_s": p.wn(), "fn_hz": p.fn_hz(), "xi": p.xi(), "m1_kg": p.m1(), "mu": p.mu(), "m2_kg": p.m2(),
        "std": {"wn_rad_s": e.std.wn_rad_s, "xi": e.std.xi, "m1_kg": e.std.m1_kg, "mu": e.std.mu},
        "figures": {"nis": e.figures.nis, "excitation": e.figures.excitation, "excitation_threshold": e.figures.excitation_threshold, "resets": e.figures.resets},
    })
}

fn params_json(p: &ModalParams) -> Value {
    json!({"wn_rad_s": p.wn(), "fn_hz": p.fn_hz(), "xi": p.xi(), "m1_kg": p.m1(), "mu": p.mu()})
}

/// The parameters document of an axis (also what a snapshot stores).
pub fn parameters(axis: &Axis) -> Result<Value, ApiError> {
    let p = axis.pipeline.lock().map_err(ApiError::internal)?;
    let obs = p.observer();
    let set = obs.set();
    let mut observer = params_json(&set.params);
    observer["version"] = json!(set.version);
    observer["swaps"] = json!(obs.swaps());
    let truth = axis.truth.lock().map_err(ApiError::internal)?.map(|t| {
        json!({"wn_rad_s": t.wn_rad_s, "fn_hz": t.wn_rad_s / (2.0 * std::f64::consts::PI), "xi": t.xi, "m1_kg": t.m1_kg, "mu": t.mu, "t": t.t})
    });
    Ok(json!({
        "axis": axis.id,
        "samples": p.samples(),
        "t": p.last_t(),
        "active": p.active().map(|a| a.as_str()),
        "ekf": p.ekf().map(|e| estimate_json(&e)),
        "rls": p.rls().map(|e| estimate_json(&e)),
        "observer": observer,
        "truth": truth,
        "u_m": p.last_sample().map(|s| s.u),
        "health": health_json(&p),
    }))
}

async fn get_parameters(
    State(st): State<Arc<AppState>>,
    Path(id): Path<String>,
) -> Result<Json<Value>, ApiError> {
    Ok(Json(parameters(&*axis_or_404(&st, &id)?)?))
}

async fn get_estimates(
    State(st): State<Arc<AppState>>,
    Path(id): Path<String>,
) -> Result<Json<Value>, ApiError> {
    let axis = axis_or_404(&st, &id)?;
    let p = axis.pipeline.lock().map_err(ApiError::internal)?;
    let tcp = |e: &crate::observer::TcpEstimate| json!({"t": e.t, "y_m": e.y, "dy_m_s": e.dy, "ddy_m_s2": e.ddy_total, "ddy_spring_m_s2": e.ddy, "u_m": e.u, "du_m_s": e.du, "version": e.version});
    Ok(Json(json!({
        "axis": axis.id,
        "latest": p.last_tcp().map(|e| tcp(&e)),
        "history": p.history().map(|h| {
            let mut v = tcp(&h.tcp);
            v["u_measured_m"] = json!(h.sample.u);
            v["y_reference_m"] = json!(h.sample.y);
            v
        }).collect::<Vec<_>>(),
    })))
}

fn rows<const R: usize, const C: usize>(m: &nalgebra::SMatrix<f64, R, C>) -> Vec<Vec<f64>> {
    (0..R)
        .map(|i| (0..C).map(|j| m[(i, j)]).collect())
        .collect()
}

async fn get_observer(
    State(st): State<Arc<AppState>>,
    Path(id): Path<String>,
) -> Result<Json<Value>, ApiError> {
    let axis = axis_or_404(&st, &id)?;
    let p = axis.pipeline.lock().map_err(ApiError::internal)?;
    let set = p.observer().set();
    Ok(Json(json!({
        "axis": axis.id,
        "version": set.version,
        "swaps": p.observer().swaps(),
        "sample_period_s": set.period_s,
        "parameters": params_json(&set.params),
        "G": rows(&set.G), "H": rows(&set.H), "C": rows(&set.C), "K_I": rows(&set.K), "Q": rows(&set.Q), "R": rows(&set.R),
        "poles": set.poles.iter().map(|z| json!({"re": z.re, "im": z.im, "abs": z.norm()})).collect::<Vec<_>>(),
        "swap_log": p.swap_log().iter().rev().take(200).map(|s| json!({"t": s.t, "version": s.version, "parameters": params_json(&s.params)})).collect::<Vec<_>>(),
    })))
}

async fn get_drift(
    State(st): State<Arc<AppState>>,
    Path(id): Path<String>,
) -> Result<Json<Value>, ApiError> {
    let axis = axis_or_404(&st, &id)?;
    let p = axis.pipeline.lock().map_err(ApiError::internal)?;
    let tr = p.tracker();
    let rates = tr.rates();
    let history: Vec<Value> = tr
        .history()
        .rev()
        .step_by(10)
        .take(600)
        .map(|h| {
            let (p, sd) = (h.estimate.params, h.estimate.std);
            json!({"t": h.t, "position_m": h.position_m, "status": h.estimate.status.as_str(),
                "wn_rad_s": p.wn(), "fn_hz": p.fn_hz(), "xi": p.xi(), "m1_kg": p.m1(), "mu": p.mu(),
                "std": {"wn_rad_s": sd.wn_rad_s, "xi": sd.xi, "m1_kg": sd.m1_kg, "mu": sd.mu}})
        })
        .collect();
    Ok(Json(json!({
        "axis": axis.id,
        "rates": {"wn_per_s": rates.wn_per_s, "xi_per_s": rates.xi_per_s, "mu_per_s": rates.mu_per_s},
        "alarms": tr.alarms().iter().map(|a| json!({"t": a.t, "kind": "axis_change", "parameter": a.parameter, "position_m": a.position_m, "expected": a.expected, "observed": a.observed, "z": a.z})).collect::<Vec<_>>(),
        "map": tr.map().map(|b| json!({
            "position_m": b.position_m, "count": b.wn.count,
            "wn_rad_s": b.wn.mean, "fn_hz": b.wn.mean / (2.0 * std::f64::consts::PI),
            "wn_std_rad_s": (b.wn.own_var + b.wn.spread * b.wn.spread).sqrt(),
            "xi": b.xi.mean, "xi_std": (b.xi.own_var + b.xi.spread * b.xi.spread).sqrt(),
        })).collect::<Vec<_>>(),
        "history": history,
        "events": p.events().rev().take(100).map(event_json).collect::<Vec<_>>(),
    })))
}

/// The figure-5 sensitivity over the recent window: the ratio table when the stream
/// carries the TCP reference `y`, else how far the TCP estimate moves [m].
async fn get_sensitivity(
    State(st): State<Arc<AppState>>,
    Path(id): Path<String>,
) -> Result<Json<Value>, ApiError> {
    use crate::observer::sensitivity::{DEFAULT_ERRORS, sensitivity};
    let axis = axis_or_404(&st, &id)?;
    let doc = tokio::task::spawn_blocking(move || -> Result<Value, ApiError> {
        let (samples, set) = {
            let p = axis.pipeline.lock().map_err(ApiError::internal)?;
            (p.recent_samples(), p.observer().set().clone())
        };
        let warm_up = samples.len() / 10;
        if samples.len() < 1000 {
            return Err(ApiError::new(
                StatusCode::CONFLICT,
                "not_enough_data",
                format!("the sensitivity needs at least 1000 contiguous samples; the axis has {}", samples.len()),
            ));
        }
        let gain = crate::observer::GainDesign::KalmanQR { Q: set.Q, R: set.R };
        let table = sensitivity(&samples, set.params, set.period_s, &gain, &DEFAULT_ERRORS, warm_up)
            .map_err(|e| ApiError::new(StatusCode::CONFLICT, "not_computable", e.to_string()))?;
        let with_reference = table.baseline_error_m.is_some();
        Ok(json!({
            "axis": axis.id,
            "kind": if with_reference { "ratio" } else { "shift_m" },
            "description": if with_reference {
                "std(TCP error, identified parameters) / std(TCP error, parameter scaled by 1 + error): 1 = no loss, smaller is worse"
            } else {
                "no TCP reference in the stream: std of how far the TCP estimate moves [m] when the parameter is scaled by 1 + error"
            },
            "samples": table.samples,
            "errors": table.errors,
            "baseline_error_m": table.baseline_error_m,
            "parameters": params_json(&set.params),
            "rows": table.rows.iter().map(|r| json!({
                "parameter": r.parameter.name(),
                "values": if with_reference { &r.ratio } else { &r.shift_m },
            })).collect::<Vec<_>>(),
        }))
    })
    .await
    .map_err(ApiError::internal)??;
    Ok(Json(doc))
}

/// Server-Sent Events: `swap`, `alarm` and `gap` as they happen, `parameters` once a
/// second. A client that reconnects with `Last-Event-ID` gets what it missed, as far as
/// the axis still keeps it.
async fn get_events(
    State(st): State<Arc<AppState>>,
    Path(id): Path<String>,
    headers: HeaderMap,
) -> Result<
    axum::response::sse::Sse<
        impl futures_util::Stream<Item = Result<axum::response::sse::Event, std::convert::Infallible>>,
    >,
    ApiError,
> {
    use axum::response::sse::{Event as Sse, KeepAlive};
    let axis = axis_or_404(&st, &id)?;
    let from = headers
        .get("last-event-id")
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.parse::<u64>().ok())
        .map_or_else(
            || {
                axis.pipeline
                    .lock()
                    .map(|p| p.events_since(u64::MAX).1)
                    .unwrap_or(0)
            },
            |n| n + 1,
        );
    let state = (axis, from, 0u32, Vec::<Sse>::new(), st.closing.subscribe());
    let stream = futures_util::stream::unfold(
        state,
        |(axis, mut next, mut ticks, mut queue, mut closing)| async move {
            loop {
                if let Some(e) = queue.pop() {
                    return Some((Ok(e), (axis, next, ticks, queue, closing)));
                }
                // Ends when the service shuts down, so that graceful shutdown can finish.
                tokio::select! {
                    _ = tokio::time::sleep(std::time::Duration::from_millis(200)) => {}
                    _ = closing.changed() => return None,
                }
                if *closing.borrow() {
                    return None;
                }
                ticks += 1;
                let (events, end) = axis
                    .pipeline
                    .lock()
                    .map(|p| p.events_since(next))
                    .unwrap_or((vec![], next));
                next = end;
                for (seq, e) in events.iter().rev() {
                    let kind = match e {
                        Event::Swap(_) => "swap",
                        Event::Alarm(_) => "alarm",
                        Event::Gap { .. } => "gap",
                    };
                    queue.push(
                        Sse::default()
                            .event(kind)
                            .id(seq.to_string())
                            .data(event_json(e).to_string()),
                    );
                }
                if ticks % 5 == 0
                    && let Ok(doc) = parameters(&axis)
                {
                    queue.insert(0, Sse::default().event("parameters").data(doc.to_string()));
                }
            }
        },
    );
    Ok(axum::response::sse::Sse::new(stream).keep_alive(KeepAlive::default()))
}

/// An event on the wire.
pub fn event_json(e: &Event) -> Value {
    match e {
        Event::Swap(s) => {
            json!({"kind": "swap", "t": s.t, "version": s.version, "parameters": params_json(&s.params)})
        }
        Event::Alarm(a) => json!({"kind": "alarm", "t": a.t, "parameter": a.parameter, "z": a.z}),
        Event::Gap {
            t,
            missing,
            restarted,
        } => json!({"kind": "gap", "t": t, "missing": missing, "restarted": restarted}),
    }
}

/// Writes a snapshot (and new swaps and alarms) when due, or always with `force`.
pub fn snapshot(st: &AppState, axis: &Axis, force: bool) -> Result<(), String> {
    let (samples, t) = {
        let p = axis.pipeline.lock().map_err(|_| "poisoned")?;
        (p.samples(), p.last_t())
    };
    let Some(t) = t else { return Ok(()) };
    {
        let last = *axis.snapshot_samples.lock().map_err(|_| "poisoned")?;
        if samples == last || (!force && samples < last + SNAPSHOT_EVERY) {
            return Ok(());
        }
    }
    let doc = parameters(axis).map_err(|e| e.detail)?;
    st.store.add_snapshot(&Snapshot {
        axis: axis.id.clone(),
        t,
        samples,
        params: doc.to_string(),
    })?;
    let mut stored = axis.stored.lock().map_err(|_| "poisoned")?;
    // Only what came since the last snapshot is copied out of the pipeline.
    let ((swaps, swaps_total), alarms, alarms_total) = {
        let p = axis.pipeline.lock().map_err(|_| "poisoned")?;
        let all = p.tracker().alarms();
        (
            p.swaps_since(stored.0),
            all[(stored.1 as usize).min(all.len())..].to_vec(),
            all.len() as u64,
        )
    };
    for s in &swaps {
        st.store.add_swap(
            &axis.id,
            s.t,
            s.version,
            &params_json(&s.params).to_string(),
        )?;
    }
    for a in &alarms {
        st.store.add_alarm(&axis.id, a)?;
    }
    *stored = (swaps_total, alarms_total);
    *axis.snapshot_samples.lock().map_err(|_| "poisoned")? = samples;
    Ok(())
}
