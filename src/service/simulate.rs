//! `POST /v1/axes/{id}/simulate`: a built-in simulated axis streaming into an axis of the
//! service, in real time or faster; its truth is kept next to the estimates.

use super::axis::{self, Delivery, SnapshotPolicy};
use super::error::{ApiError, ErrorCode};
use super::wire::{SimulateRequest, SimulationStarted};
use super::{AppState, Axis};
use crate::sim::{Scenario, Simulator, builtin};
use axum::Json;
use axum::extract::{Path, State};
use axum::http::StatusCode;
use std::sync::Arc;
use std::time::Duration;

/// Real time between two chunks.
const TICK: Duration = Duration::from_millis(20);

/// Starts streaming `scenario` into `axis`, replacing a running simulation.
pub fn spawn_simulation(
    state: Arc<AppState>,
    axis: Arc<Axis>,
    req: &SimulateRequest,
) -> Result<SimulationStarted, ApiError> {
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
    let period = axis.period_s;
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
        let reader = task_axis.clone();
        let offset = tokio::task::spawn_blocking(move || {
            reader.pipeline.lock().ok().and_then(|p| p.last_t())
        })
        .await
        .ok()
        .flatten()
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
                let out = axis::apply_now(&state, &axis, &batch, Delivery::Batch, truth)?;
                if let Some(r) = out.rejection {
                    return Err(ApiError::rejected(&r, 0, Some(0)));
                }
                axis::snapshot(&state, &axis, SnapshotPolicy::WhenDue)?;
                Ok(sim)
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
    Ok(SimulationStarted {
        axis: axis.id.clone(),
        scenario: scenario.name,
        speed: req.speed,
        samples: (total != u64::MAX).then_some(total),
        looped: req.looped,
    })
}

/// The handler.
pub async fn start(
    State(st): State<Arc<AppState>>,
    Path(id): Path<String>,
    body: axum::body::Body,
) -> Result<(StatusCode, Json<SimulationStarted>), ApiError> {
    let axis = st.axis(&id).ok_or_else(|| ApiError::no_axis(&id))?;
    if st.cluster.get().is_some() {
        // A simulation's samples would skip the stream and the lease like posted ones.
        return Err(ApiError::use_the_stream(&id));
    }
    let body = super::routes::whole_body(&st, body).await?;
    let req: SimulateRequest = serde_json::from_slice(&body)
        .map_err(|e| ApiError::new(ErrorCode::MalformedBody, format!("simulate: {e}")))?;
    Ok((
        StatusCode::ACCEPTED,
        Json(spawn_simulation(st, axis, &req)?),
    ))
}
