//! What an axis knows: `parameters`, `estimates`, `observer`, `drift`, `sensitivity`.

use super::axis_or_404;
use crate::service::AppState;
use crate::service::error::{ApiError, ErrorCode};
use crate::service::wire::{DriftDoc, EstimatesDoc, ObserverDoc, ParametersDoc, SensitivityDoc};
use axum::Json;
use axum::extract::{Path, State};
use std::sync::Arc;

/// `GET /v1/axes/{id}/parameters`.
pub async fn get_parameters(
    State(st): State<Arc<AppState>>,
    Path(id): Path<String>,
) -> Result<Json<ParametersDoc>, ApiError> {
    Ok(Json(axis_or_404(&st, &id)?.parameters()?))
}

/// `GET /v1/axes/{id}/estimates`.
pub async fn get_estimates(
    State(st): State<Arc<AppState>>,
    Path(id): Path<String>,
) -> Result<Json<EstimatesDoc>, ApiError> {
    let axis = axis_or_404(&st, &id)?;
    let p = axis.pipeline.lock().map_err(ApiError::internal)?;
    Ok(Json(EstimatesDoc::new(&axis.id, &p)))
}

/// `GET /v1/axes/{id}/observer`.
pub async fn get_observer(
    State(st): State<Arc<AppState>>,
    Path(id): Path<String>,
) -> Result<Json<ObserverDoc>, ApiError> {
    let axis = axis_or_404(&st, &id)?;
    let p = axis.pipeline.lock().map_err(ApiError::internal)?;
    Ok(Json(ObserverDoc::new(&axis.id, &p)))
}

/// `GET /v1/axes/{id}/drift`.
pub async fn get_drift(
    State(st): State<Arc<AppState>>,
    Path(id): Path<String>,
) -> Result<Json<DriftDoc>, ApiError> {
    let axis = axis_or_404(&st, &id)?;
    let p = axis.pipeline.lock().map_err(ApiError::internal)?;
    Ok(Json(DriftDoc::new(&axis.id, &p)))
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
