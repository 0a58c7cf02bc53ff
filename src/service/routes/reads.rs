//! What an axis knows: `parameters`, `estimates`, `observer`, `drift`, `sensitivity`.

use super::{axis_or_404, blocking};
use crate::service::AppState;
use crate::service::error::{ApiError, ErrorCode};
use crate::service::page::{HistoryDoc, ParamHistory};
use crate::service::wire::{DriftDoc, EstimatesDoc, ObserverDoc, Page, SensitivityDoc};
use axum::Json;
use axum::extract::{Path, Query, State};
use axum::http::{HeaderName, header};
use axum::response::{IntoResponse, Response};
use std::collections::HashMap;
use std::sync::Arc;

/// `?since=T&limit=N` of a history read: 400 `bad_request` for a value that is not a
/// finite number (`since`) or a count from 1 to [`Page::MAX_LIMIT`] (`limit`); other
/// parameters are ignored.
fn page(query: &HashMap<String, String>) -> Result<Page, ApiError> {
    let mut page = Page::default();
    if let Some(v) = query.get("since") {
        page.since = Some(
            v.parse::<f64>()
                .ok()
                .filter(|t| t.is_finite())
                .ok_or_else(|| {
                    ApiError::bad_request(format!("since={v}: a time [s], a finite number"))
                })?,
        );
    }
    if let Some(v) = query.get("limit") {
        page.limit = v
            .parse::<usize>()
            .ok()
            .filter(|n| (1..=Page::MAX_LIMIT).contains(n))
            .ok_or_else(|| {
                ApiError::bad_request(format!(
                    "limit={v}: a count of entries from 1 to {}",
                    Page::MAX_LIMIT
                ))
            })?;
    }
    Ok(page)
}

/// `GET /v1/axes/{id}/parameters`.
///
/// A worker of a cluster answers for an axis another worker owns with that worker's last
/// published document (`cluster::params`), naming it in `X-Flexid-Answered-By` and the
/// document's age in `X-Flexid-Age-Ms`; for its own axes, and before it has heard of an
/// axis, from its own copy.
pub async fn get_parameters(
    State(st): State<Arc<AppState>>,
    Path(id): Path<String>,
) -> Result<Response, ApiError> {
    let axis = axis_or_404(&st, &id)?;
    if let Some(f) = st
        .cluster
        .get()
        .and_then(|c| crate::service::cluster::params::answer_for(c, &id))
    {
        let age_ms = f.at.elapsed().as_millis().to_string();
        return Ok((
            [
                (header::CONTENT_TYPE, "application/json".to_string()),
                (HeaderName::from_static("x-flexid-answered-by"), f.worker),
                (HeaderName::from_static("x-flexid-age-ms"), age_ms),
            ],
            f.body,
        )
            .into_response());
    }
    let stale = st
        .cluster
        .get()
        .is_some_and(|c| !crate::service::cluster::reads::owns(c, &id));
    // The document published after the last chunk applied: no lock, no blocking thread.
    let doc = axis.parameters()?;
    let mut response = Json(doc.as_ref()).into_response();
    if stale {
        response.headers_mut().insert(
            HeaderName::from_static("x-flexid-stale"),
            axum::http::HeaderValue::from_static(
                "no recent document of an owner: this worker's own copy",
            ),
        );
    }
    Ok(response)
}

/// `GET /v1/axes/{id}/estimates[?since=T&limit=N]`.
pub async fn get_estimates(
    State(st): State<Arc<AppState>>,
    Path(id): Path<String>,
    Query(query): Query<HashMap<String, String>>,
) -> Result<Json<EstimatesDoc>, ApiError> {
    let page = page(&query)?;
    let axis = axis_or_404(&st, &id)?;
    Ok(Json(
        blocking(move || {
            let p = axis.pipeline.lock().map_err(ApiError::internal)?;
            Ok(EstimatesDoc::new(&axis.id, &p, &page))
        })
        .await?,
    ))
}

/// `GET /v1/axes/{id}/history[?since=T&limit=N]`: the page's backfill, every point kept
/// unless `limit` says fewer.
pub async fn get_history(
    State(st): State<Arc<AppState>>,
    Path(id): Path<String>,
    Query(query): Query<HashMap<String, String>>,
) -> Result<Json<HistoryDoc>, ApiError> {
    let mut page = page(&query)?;
    if !query.contains_key("limit") {
        page.limit = ParamHistory::LEN;
    }
    let axis = axis_or_404(&st, &id)?;
    let points = {
        let history = axis.page_history.lock().map_err(ApiError::internal)?;
        page.newest(history.points(), |p| p.t, |p| *p)
    };
    Ok(Json(HistoryDoc {
        axis: id,
        every_s: ParamHistory::EVERY_S,
        points,
    }))
}

/// `GET /v1/axes/{id}/observer`.
pub async fn get_observer(
    State(st): State<Arc<AppState>>,
    Path(id): Path<String>,
) -> Result<Json<ObserverDoc>, ApiError> {
    let axis = axis_or_404(&st, &id)?;
    Ok(Json(
        blocking(move || {
            let p = axis.pipeline.lock().map_err(ApiError::internal)?;
            Ok(ObserverDoc::new(&axis.id, &p))
        })
        .await?,
    ))
}

/// `GET /v1/axes/{id}/drift[?since=T&limit=N]`.
pub async fn get_drift(
    State(st): State<Arc<AppState>>,
    Path(id): Path<String>,
    Query(query): Query<HashMap<String, String>>,
) -> Result<Json<DriftDoc>, ApiError> {
    let page = page(&query)?;
    let axis = axis_or_404(&st, &id)?;
    Ok(Json(
        blocking(move || {
            let p = axis.pipeline.lock().map_err(ApiError::internal)?;
            Ok(DriftDoc::new(&axis.id, &p, &page))
        })
        .await?,
    ))
}

/// `GET /v1/axes/{id}/sensitivity`: the figure-5 sensitivity over the recent window, the
/// ratio table when the stream carries the TCP reference `y`, else how far the TCP
/// estimate moves [m].
pub async fn get_sensitivity(
    State(st): State<Arc<AppState>>,
    Path(id): Path<String>,
) -> Result<Json<SensitivityDoc>, ApiError> {
    use crate::observer::sensitivity::{DEFAULT_ERRORS, sensitivity};
    let axis = axis_or_404(&st, &id)?;
    let doc = tokio::task::spawn_blocking(move || -> Result<SensitivityDoc, ApiError> {
        let (samples, set) = {
            let p = axis.pipeline.lock().map_err(ApiError::internal)?;
            (p.recent_samples(), p.observer().set().clone())
        };
        let warm_up = samples.len() / 10;
        if samples.len() < 1000 {
            return Err(ApiError::new(
                ErrorCode::NotEnoughData,
                format!(
                    "the sensitivity needs at least 1000 contiguous samples; the axis has {}",
                    samples.len()
                ),
            ));
        }
        let gain = crate::observer::GainDesign::KalmanQR { Q: set.Q, R: set.R };
        let table = sensitivity(
            &samples,
            set.params,
            set.period_s,
            &gain,
            &DEFAULT_ERRORS,
            warm_up,
        )
        .map_err(|e| ApiError::new(ErrorCode::NotComputable, e.to_string()))?;
        Ok(SensitivityDoc::new(&axis.id, &set.params, &table))
    })
    .await
    .map_err(ApiError::internal)??;
    Ok(Json(doc))
}
