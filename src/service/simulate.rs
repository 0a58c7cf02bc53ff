//! `POST /v1/axes/{id}/simulate`: a built-in simulated axis streaming into an axis of the
//! service, in real time or faster; its truth is kept next to the estimates.

use super::error::ApiError;
use super::{AppState, Axis};
use crate::sim::{Scenario, Simulator, builtin};
use axum::Json;
use axum::extract::{Path, State};
use axum::http::StatusCode;
use serde::Deserialize;
use serde_json::{Value, json};
use std::sync::Arc;
use std::time::Duration;

/// The request body.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimulateRequest {
    /// A built-in scenario name.
    pub scenario: String,
    /// Simulated seconds per real second (default 1: real time).
    #[serde(default = "one")]
    pub speed: f64,
    /// How long to run [simulated s] (default: the scenario's duration; with `loop`, forever).
    #[serde(default)]
    pub duration_s: Option<f64>,
    /// Keep going past the scenario's end (a repeating scenario keeps moving).
    #[serde(default, rename = "loop")]
    pub looped: bool,
    /// Noise seed (default: the scenario's).
    #[serde(default)]
    pub seed: Option<u64>,
}

fn one() -> f64 {
    1.0
}

/// Real time between two chunks.
const TICK: Duration = Duration::from_millis(20);

/// Starts streaming `scenario` into `axis`, replacing a running simulation.
pub fn spawn_simulation(
    state: Arc<AppState>,
    axis: Arc<Axis>,
    req: &SimulateRequest,
) -> Result<Value, ApiError> {
    let mut scenario: Scenario = builtin::by_name(&req.scenario).ok_or_else(|| {
        ApiError::bad_request(format!(
            "unknown scenario '{}' (built-in: {})",
            req.scenario,
            builtin::NAMES.join(", ")
        ))
    })?;
    if let Some(seed) = req.seed {
        scenario.seed = seed;
    }
    if !(req.speed.is_finite() && req.speed > 0.0 && req.speed <= 10_000.0) {
        return Err(ApiError::bad_request(format!(
            "speed = {}: must be in (0, 10000]",
            req.speed
        )));
    }
    if let Some(d) = req.duration_s
        && !(d.is_finite() && d > 0.0)
    {
        return Err(ApiError::bad_request(format!(
            "duration_s = {d}: must be finite and > 0"
        )));
    }
    let period = axis
        .pipeline
        .lock()
        .map_err(ApiError::internal)?
        .config()
        .sample_period_s;
    if (period / scenario.sample_period_s - 1.0).abs() > 1e-9 {
        return Err(ApiError::bad_request(format!(
            "scenario '{}' samples at {} s, the axis at {period} s",
            scenario.name, scenario.sample_period_s
        )));
    }
    let total = match (req.duration_s, req.looped) {
        (Some(d), _) => (d / period).round() as u64,
        (None, true) => u64::MAX,
        (None, false) => (scenario.duration_s / period).round() as u64,
    };
    let mut sim = Simulator::new(&scenario).map_err(|e| ApiError::bad_request(e.to_string()))?;
    let per_tick = ((TICK.as_secs_f64() * req.speed / period).round() as u64).max(1);
    let task_axis = axis.clone();
    let task = tokio::spawn(async move {
        let offset = task_axis
            .pipeline
            .lock()
            .ok()
            .and_then(|p| p.last_t())
            .map_or(0.0, |t| t + period);
        let mut done = 0u64;
        let mut interval = tokio::time::interval(TICK);
        interval.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        let mut closing = state.closing.subscribe();
        while done < total {
            tokio::select! {
                _ = interval.tick() => {}
                _ = closing.wait_for(|c| *c) => break,
            }
            let n = per_tick.min(total - done);
            let (axis, state) = (task_axis.clone(), state.clone());
            let result = tokio::task::spawn_blocking(move || {
                let mut batch = Vec::with_capacity(n as usize);
                let mut truth = None;
                for _ in 0..n {
                    let r = sim.step();
                    let mut s = r.sample;
                    s.t += offset;
                    batch.push(s);
                    truth = Some(crate::sim::Truth {
                        t: r.truth.t + offset,
                        ..r.truth
                    });
                }
                let start = std::time::Instant::now();
                let applied = axis
                    .pipeline
                    .lock()
                    .map_err(|_| "poisoned".to_string())?
                    .apply(&batch)
                    .map_err(|e| e.to_string());
                if let Ok(a) = &applied {
                    axis.metrics
                        .step
                        .observe_batch(a.accepted, start.elapsed().as_secs_f64());
                    axis.metrics
                        .accepted
                        .fetch_add(a.accepted as u64, std::sync::atomic::Ordering::Relaxed);
                }
                if let (Ok(mut t), Some(truth)) = (axis.truth.lock(), truth) {
                    *t = Some(truth);
                }
                super::api::snapshot(&state, &axis, false)?;
                applied.map(|_| sim)
            })
            .await;
            match result {
                Ok(Ok(s)) => sim = s,
                Ok(Err(e)) => {
                    tracing::warn!(axis = %task_axis.id, error = %e, "simulation stopped");
                    return;
                }
                Err(e) => {
                    tracing::warn!(axis = %task_axis.id, error = %e, "simulation task failed");
                    return;
                }
            }
            done += n;
        }
        tracing::info!(axis = %task_axis.id, samples = done, "simulation finished");
    });
    if let Ok(mut slot) = axis.simulation.lock()
        && let Some(old) = slot.replace(task)
    {
        old.abort();
    }
    Ok(json!({
        "axis": axis.id,
        "scenario": scenario.name,
        "speed": req.speed,
        "samples": if total == u64::MAX { Value::Null } else { json!(total) },
        "loop": req.looped,
    }))
}

/// The handler.
pub async fn start(
    State(st): State<Arc<AppState>>,
    Path(id): Path<String>,
    body: axum::body::Bytes,
) -> Result<(StatusCode, Json<Value>), ApiError> {
    let axis = st
        .axis(&id)
        .ok_or_else(|| ApiError::not_found(format!("no axis '{id}'")))?;
    let req: SimulateRequest = serde_json::from_slice(&body).map_err(|e| {
        ApiError::new(
            StatusCode::BAD_REQUEST,
            "malformed_body",
            format!("simulate: {e}"),
        )
    })?;
    Ok((
        StatusCode::ACCEPTED,
        Json(spawn_simulation(st, axis, &req)?),
    ))
}
