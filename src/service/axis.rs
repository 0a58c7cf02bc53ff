//! One axis of the service and the one ingestion path every source of samples takes
//! (`POST …/samples`, the WebSocket, a simulation): apply on a blocking thread, count,
//! keep the truth of a simulated axis, and snapshot when due.

use super::error::{ApiError, ErrorCode, ServiceError};
use super::metrics::{self, Reason};
use super::store::{Snapshot, SnapshotRecord, StoredAxis};
use super::wire::{AxisSummary, CreateAxis, Ingested, ParametersDoc};
use super::{AppState, Limits};
use crate::model::ModalParams;
use crate::pipeline::{Applied, AxisConfig, AxisPipeline, Rejection};
use crate::sample::Sample;
use crate::sim::Truth;
use std::sync::{Arc, Mutex};

/// Samples between two snapshots.
const SNAPSHOT_EVERY: u64 = 10_000;

/// One axis of the service.
pub struct Axis {
    /// Its id.
    pub id: String,
    /// The creation request, as JSON (what the store keeps).
    pub config_json: String,
    /// The pipeline.
    pub pipeline: Mutex<AxisPipeline>,
    /// The truth of a simulated axis, at its last sample.
    pub truth: Mutex<Option<Truth>>,
    /// Samples at the last snapshot.
    pub snapshot_samples: Mutex<u64>,
    /// A running simulation streaming into this axis.
    pub simulation: Mutex<Option<tokio::task::JoinHandle<()>>>,
    /// Swaps and alarms already in the store (counts since the pipeline started).
    pub stored: Mutex<(u64, u64)>,
    /// Ingestion requests allowed on this axis at once (one applies, the others wait):
    /// the bounded queue. A request that finds no permit is answered 429.
    pub queue: tokio::sync::Semaphore,
    /// Its counters.
    pub metrics: metrics::AxisMetrics,
}

/// How a batch meets a bad record.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Delivery {
    /// All or nothing: a bad record turns the whole batch away.
    Batch,
    /// The records before the bad one are applied.
    Stream,
}

/// When [`snapshot`] writes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SnapshotPolicy {
    /// Once [`SNAPSHOT_EVERY`] samples came since the last one.
    WhenDue,
    /// Whenever a sample came since the last one (shutdown).
    Always,
}

/// What applying a batch did.
#[derive(Debug, Clone, PartialEq)]
pub struct Outcome {
    /// What was applied.
    pub applied: Applied,
    /// The record that stopped it (a batch: nothing applied).
    pub rejection: Option<Rejection>,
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

/// The pipeline's configuration for `req`, starting from `initial` when given (a restored
/// axis), else from the request's initial parameters or the generic guess.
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

impl Axis {
    fn new(req: &CreateAxis, cfg: AxisConfig, limits: &Limits) -> Result<Self, ApiError> {
        let pipeline = AxisPipeline::new(cfg)
            .map_err(|e| ApiError::bad_request(format!("initial parameters: {e}")))?;
        Ok(Self {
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
    pub fn restore(
        stored: &StoredAxis,
        snapshot: Option<&Snapshot>,
        limits: &Limits,
    ) -> Result<Self, ServiceError> {
        let req: CreateAxis = serde_json::from_str(&stored.config)?;
        let warm = snapshot
            .and_then(|s| s.record.as_ref())
            .and_then(|r| r.observer.params());
        let axis = Self::new(&req, pipeline_config(&req, warm)?, limits)?;
        if let Some(s) = snapshot {
            axis.pipeline.lock()?.resume(s.samples, s.t);
            *axis.snapshot_samples.lock()? = s.samples;
        }
        Ok(axis)
    }

    /// Its summary.
    pub fn summary(&self) -> Result<AxisSummary, ApiError> {
        let simulated = self.truth.lock().map_err(ApiError::internal)?.is_some();
        let p = self.pipeline.lock().map_err(ApiError::internal)?;
        Ok(AxisSummary::new(&self.id, &p, simulated))
    }

    /// Its parameters document.
    pub fn parameters(&self) -> Result<ParametersDoc, ApiError> {
        let p = self.pipeline.lock().map_err(ApiError::internal)?;
        let truth = *self.truth.lock().map_err(ApiError::internal)?;
        Ok(ParametersDoc::new(&self.id, &p, truth.as_ref()))
    }

    /// The answer to an ingestion request that applied `total`.
    pub fn ingested(&self, total: &Applied) -> Ingested {
        let samples = self.pipeline.lock().map(|p| p.samples()).unwrap_or(0);
        let snapshot_samples = self.snapshot_samples.lock().map(|n| *n).unwrap_or(0);
        Ingested::new(total, samples, snapshot_samples)
    }
}

/// Creates an axis (the store write is synchronous: call from a blocking context).
pub fn create(st: &AppState, req: &CreateAxis) -> Result<AxisSummary, ApiError> {
    let cfg = pipeline_config(req, None)?;
    let axis = Arc::new(Axis::new(req, cfg, &st.limits)?);
    let mut axes = st.axes.write().map_err(ApiError::internal)?;
    if axes.contains_key(&req.id) {
        return Err(ApiError::new(
            ErrorCode::Conflict,
            format!("axis '{}' exists", req.id),
        ));
    }
    if axes.len() >= st.limits.max_axes {
        return Err(ApiError::new(
            ErrorCode::AxisLimit,
            format!(
                "this service serves at most {} axes (--max-axes); delete one first",
                st.limits.max_axes
            ),
        ));
    }
    st.store.add_axis(&axis.id, &axis.config_json)?;
    let summary = axis.summary()?;
    axes.insert(req.id.clone(), axis);
    tracing::info!(axis = %req.id, "axis created");
    Ok(summary)
}

/// Applies `batch` now (call from a blocking context), counts it and, for a simulated axis
/// whose batch went in whole, keeps `truth` (the truth at its last sample).
pub fn apply_now(
    st: &AppState,
    axis: &Axis,
    batch: &[Sample],
    delivery: Delivery,
    truth: Option<Truth>,
) -> Result<Outcome, ApiError> {
    let _span = tracing::info_span!("axis", axis = %axis.id).entered();
    let (applied, rejection) = {
        let mut p = axis.pipeline.lock().map_err(ApiError::internal)?;
        let start = std::time::Instant::now();
        let out = match delivery {
            Delivery::Stream => p.apply_stream(batch),
            Delivery::Batch => match p.apply(batch) {
                Ok(a) => (a, None),
                Err(r) => (Applied::default(), Some(r)),
            },
        };
        axis.metrics
            .step
            .observe_batch(out.0.accepted, start.elapsed().as_secs_f64());
        out
    };
    axis.metrics.accepted.fetch_add(
        applied.accepted as u64,
        std::sync::atomic::Ordering::Relaxed,
    );
    match &rejection {
        Some(r) => {
            // A stream stops at the bad record; a batch is turned away whole.
            let turned_away = match delivery {
                Delivery::Stream => 1,
                Delivery::Batch => batch.len() as u64,
            };
            st.metrics.reject_samples(Reason::from(r), turned_away);
        }
        None => {
            if let Some(t) = truth {
                *axis.truth.lock().map_err(ApiError::internal)? = Some(t);
            }
        }
    }
    Ok(Outcome { applied, rejection })
}

/// [`apply_now`] on a blocking thread.
pub async fn apply(
    st: &Arc<AppState>,
    axis: &Arc<Axis>,
    batch: Vec<Sample>,
    delivery: Delivery,
) -> Result<Outcome, ApiError> {
    let (st, axis) = (st.clone(), axis.clone());
    tokio::task::spawn_blocking(move || apply_now(&st, &axis, &batch, delivery, None))
        .await
        .map_err(ApiError::internal)?
}

/// Writes a snapshot (and the swaps and alarms that came since the last one) as `policy`
/// says. Synchronous: call from a blocking context.
pub fn snapshot(st: &AppState, axis: &Axis, policy: SnapshotPolicy) -> Result<(), ServiceError> {
    let (samples, t, record) = {
        let p = axis.pipeline.lock()?;
        (p.samples(), p.last_t(), SnapshotRecord::of(&p))
    };
    let Some(t) = t else { return Ok(()) };
    {
        let last = *axis.snapshot_samples.lock()?;
        let due = match policy {
            SnapshotPolicy::WhenDue => samples >= last + SNAPSHOT_EVERY,
            SnapshotPolicy::Always => true,
        };
        if samples == last || !due {
            return Ok(());
        }
    }
    st.store.add_snapshot(&axis.id, t, samples, &record)?;
    let mut stored = axis.stored.lock()?;
    // Only what came since the last snapshot is copied out of the pipeline.
    let ((swaps, swaps_total), alarms, alarms_total) = {
        let p = axis.pipeline.lock()?;
        let all = p.tracker().alarms();
        (
            p.swaps_since(stored.0),
            all[(stored.1 as usize).min(all.len())..].to_vec(),
            all.len() as u64,
        )
    };
    for s in &swaps {
        st.store.add_swap(&axis.id, s.t, s.version, &s.params)?;
    }
    for a in &alarms {
        st.store.add_alarm(&axis.id, a)?;
    }
    *stored = (swaps_total, alarms_total);
    *axis.snapshot_samples.lock()? = samples;
    Ok(())
}

/// [`snapshot`] when due, on a blocking thread: what an acknowledgement waits for.
pub async fn commit(st: &Arc<AppState>, axis: &Arc<Axis>) -> Result<(), ApiError> {
    let (st, axis) = (st.clone(), axis.clone());
    tokio::task::spawn_blocking(move || snapshot(&st, &axis, SnapshotPolicy::WhenDue))
        .await
        .map_err(ApiError::internal)??;
    Ok(())
}
