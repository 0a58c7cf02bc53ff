//! `/healthz`, `/metrics` and the axes themselves: create, list, read, delete.

use super::{all_axes, axis_or_404, blocking};
use crate::service::AppState;
use crate::service::axis;
use crate::service::error::{ApiError, ErrorCode};
use crate::service::metrics::{AxisGauges, AxisMetrics};
use crate::service::wire::{AxisList, AxisSummary, CreateAxis, Liveness};
use axum::Json;
use axum::extract::{Path, State};
use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
use std::sync::Arc;

/// `GET /healthz`.
pub async fn healthz() -> Json<Liveness> {
    Json(Liveness { status: "ok" })
}

/// `GET /metrics`.
pub async fn get_metrics(State(st): State<Arc<AppState>>) -> Result<Response, ApiError> {
    let axes = all_axes(&st)?;
    let gauges: Vec<(String, &AxisMetrics, AxisGauges)> = axes
        .iter()
        .map(|a| {
            // The gauges the ingest side published: no pipeline is locked here.
            let g = AxisGauges {
                queue_depth: st.limits.queue_depth - a.queue.available_permits(),
                ..a.gauges()
            };
            (a.id.clone(), &a.metrics, g)
        })
        .collect();
    let mut text = crate::service::metrics::render(&st.metrics, &gauges);
    if let Some(c) = st.cluster.get() {
        text.push_str(&crate::service::metrics::render_cluster(&c.figures(&st)));
    }
    Ok((
        [(
            axum::http::header::CONTENT_TYPE,
            "text/plain; version=0.0.4; charset=utf-8",
        )],
        text,
    )
        .into_response())
}

/// `POST /v1/axes`.
pub async fn create_axis(
    State(st): State<Arc<AppState>>,
    body: axum::body::Body,
) -> Result<(StatusCode, Json<AxisSummary>), ApiError> {
    let body = super::whole_body(&st, body).await?;
    let req: CreateAxis = serde_json::from_slice(&body)
        .map_err(|e| ApiError::new(ErrorCode::MalformedBody, format!("axis: {e}")))?;
    if let Some(c) = st.cluster.get() {
        let summary = crate::service::cluster::axes::create(&st, c, req).await?;
        return Ok((StatusCode::CREATED, Json(summary)));
    }
    let summary = tokio::task::spawn_blocking(move || axis::create(&st, &req))
        .await
        .map_err(ApiError::internal)??;
    Ok((StatusCode::CREATED, Json(summary)))
}

/// `GET /v1/axes`.
pub async fn list_axes(State(st): State<Arc<AppState>>) -> Result<Response, ApiError> {
    let axes = all_axes(&st)?;
    let axes: Vec<AxisSummary> =
        blocking(move || axes.iter().map(|a| a.summary()).collect()).await?;
    let Some(cluster) = st.cluster.get() else {
        return Ok(Json(AxisList { axes }).into_response());
    };
    // A worker's own copy of an axis another worker owns applies none of its samples: the
    // entry takes what the owner last published.
    let entries = axes
        .iter()
        .map(|a| {
            let mut v = serde_json::to_value(a).map_err(ApiError::internal)?;
            crate::service::cluster::params::summary_from_owner(cluster, &a.id, &mut v);
            Ok(v)
        })
        .collect::<Result<Vec<_>, ApiError>>()?;
    Ok(Json(serde_json::json!({ "axes": entries })).into_response())
}

/// `GET /v1/axes/{id}`.
pub async fn get_axis(
    State(st): State<Arc<AppState>>,
    Path(id): Path<String>,
) -> Result<Json<AxisSummary>, ApiError> {
    let axis = axis_or_404(&st, &id)?;
    Ok(Json(blocking(move || axis.summary()).await?))
}

/// `DELETE /v1/axes/{id}`: memory and store together (see [`axis::delete`]).
pub async fn delete_axis(
    State(st): State<Arc<AppState>>,
    Path(id): Path<String>,
) -> Result<StatusCode, ApiError> {
    if let Some(c) = st.cluster.get() {
        crate::service::cluster::axes::delete(&st, c, id).await?;
        return Ok(StatusCode::NO_CONTENT);
    }
    tokio::task::spawn_blocking(move || axis::delete(&st, &id))
        .await
        .map_err(ApiError::internal)??;
    Ok(StatusCode::NO_CONTENT)
}
