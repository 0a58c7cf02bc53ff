//! One axis of the service and the one ingestion path every source of samples takes
//! (`POST …/samples`, the WebSocket, a simulation): apply on a blocking thread, count,
//! keep the truth of a simulated axis, and snapshot when due.
//!
//! Some 570 lines, one purpose: an axis's creation from its request (checked), restore,
//! ingestion and snapshot share its locks and their order (pipeline, then the page's
//! history), which is why they are read together.

use super::error::{ApiError, ErrorCode, ServiceError};
use super::metrics::{self, Reason};
use super::store::{Snapshot, SnapshotRecord, StoredAxis};
use super::wire::{AxisSummary, CreateAxis, Ingested, ParametersDoc};
use super::{AppState, Limits};
use crate::exchange::ColumnMap;
use crate::model::{ModalParams, PerParam};
use crate::pipeline::{Applied, AxisConfig, AxisPipeline, Rejection, Warm};
use crate::sample::Sample;
use crate::sim::Truth;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

/// One axis of the service.
pub struct Axis {
    /// Its id.
    pub id: String,
    /// The creation request, as JSON (what the store keeps).
    pub config_json: String,
    /// Its generation in the store: every store write for this axis names it, and is
    /// refused once the axis was deleted (even if an axis of the same id was created
    /// since).
    pub generation: u64,
    /// Set (before its rows leave the store) when the axis is deleted: a request still
    /// using it ends with 410 `axis_deleted`.
    pub deleted: AtomicBool,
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
    /// Held by one ingestion (and by a snapshot) at a time, on a blocking thread: a batch
    /// applied in chunks is not interleaved with another, nor snapshotted half-way.
    pub ingest: Mutex<()>,
    /// What the ingest side publishes after each chunk, read without locking the pipeline.
    pub published: Published,
    /// Its sample period [s] (fixed at creation).
    pub period_s: f64,
    /// Every identifier's estimate and the truth once a second, for the live page
    /// (locked after the pipeline, never before).
    pub page_history: Mutex<super::page::ParamHistory>,
    /// The column mapping of its CSV bodies (the creation's `columns`), where a request
    /// gives none.
    pub columns: Option<ColumnMap>,
    /// The stream sequence of the last message applied to it (a worker of a cluster,
    /// [`super::cluster`]; 0: none), moved under the `ingest` lock with the samples it
    /// brought, so that a snapshot carries the sequence its samples cover.
    pub stream_seq: AtomicU64,
    /// The stream sequence the axis starts from with no snapshot: where it was created in
    /// the cluster's stream, or where the cluster's snapshot-less restore put it (0
    /// outside a cluster). A roll-back to no snapshot returns here.
    created_seq: AtomicU64,
}

/// Figures of an axis published by the ingest side (after each chunk applied), so that
/// `/metrics` and the like never wait for the pipeline's lock.
#[derive(Debug, Default)]
pub struct Published {
    samples: AtomicU64,
    swaps: AtomicU64,
    swaps_refused: AtomicU64,
    alarms: AtomicU64,
    ekf_resets: AtomicU64,
    events_end: AtomicU64,
}

impl Published {
    fn publish(&self, p: &AxisPipeline) {
        let set = |a: &AtomicU64, v: u64| a.store(v, Ordering::Relaxed);
        set(&self.samples, p.samples());
        set(&self.swaps, p.observer().swaps());
        set(&self.swaps_refused, p.retuner().refused().total());
        set(&self.alarms, p.tracker().alarms().len() as u64);
        set(&self.ekf_resets, p.ekf().map_or(0, |e| e.figures.resets));
        set(&self.events_end, p.events_since(u64::MAX).1);
    }
}

/// Records applied under one hold of the pipeline's lock: readers wait at most this long.
const APPLY_CHUNK: usize = 4096;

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
    /// Once [`Limits::snapshot_every`] samples came since the last one.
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
    // `.` and `..` would never be reached: a path resolves them away.
    (1..=64).contains(&id.len())
        && id != "."
        && id != ".."
        && id
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || "_.-".contains(c))
}

/// The pipeline's configuration for `req`, starting from `initial` when given (a restored
/// axis), else from the request's initial parameters or the generic guess.
fn pipeline_config(req: &CreateAxis, initial: Option<ModalParams>) -> Result<AxisConfig, ApiError> {
    if !valid_id(&req.id) {
        return Err(ApiError::bad_request(
            "id: 1 to 64 characters from A-Z a-z 0-9 _ . -, not `.` or `..`",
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
    if let Some(hz) = req.sensors.as_ref().and_then(|s| s.acc_bandwidth_hz) {
        if !(hz.is_finite() && hz > 0.0) {
            return Err(ApiError::bad_request(format!(
                "sensors.acc_bandwidth_hz = {hz}: must be a positive frequency [Hz]"
            )));
        }
        cfg.acc_bandwidth_hz = Some(hz);
    }
    if let Some(tau) = req
        .drive
        .as_ref()
        .and_then(|d| d.current_loop_time_constant_s)
    {
        if !(tau.is_finite() && tau > 0.0) {
            return Err(ApiError::bad_request(format!(
                "drive.current_loop_time_constant_s = {tau}: must be a positive time [s]"
            )));
        }
        cfg.current_loop_time_constant_s = Some(tau);
    }
    // Checked here, before the store is written; kept on the `Axis`.
    if let Some(text) = &req.columns {
        text.parse::<ColumnMap>()
            .map_err(|e| ApiError::bad_request(format!("columns: {e}")))?;
    }
    Ok(cfg)
}

impl Axis {
    fn new(
        req: &CreateAxis,
        cfg: AxisConfig,
        limits: &Limits,
        generation: u64,
    ) -> Result<Self, ApiError> {
        let period_s = cfg.sample_period_s;
        let columns = match &req.columns {
            None => None,
            Some(text) => Some(
                text.parse::<ColumnMap>()
                    .map_err(|e| ApiError::bad_request(format!("columns: {e}")))?,
            ),
        };
        let pipeline = AxisPipeline::new(cfg)
            .map_err(|e| ApiError::bad_request(format!("initial parameters: {e}")))?;
        let published = Published::default();
        published.publish(&pipeline);
        Ok(Self {
            ingest: Mutex::new(()),
            published,
            period_s,
            columns,
            id: req.id.clone(),
            config_json: serde_json::to_string(req).map_err(ApiError::internal)?,
            generation,
            deleted: AtomicBool::new(false),
            pipeline: Mutex::new(pipeline),
            truth: Mutex::new(None),
            snapshot_samples: Mutex::new(0),
            simulation: Mutex::new(None),
            stored: Mutex::new((0, 0)),
            queue: tokio::sync::Semaphore::new(limits.queue_depth),
            metrics: Default::default(),
            page_history: Default::default(),
            stream_seq: AtomicU64::new(0),
            created_seq: AtomicU64::new(0),
        })
    }

    /// Rebuilds an axis from the store, warm-started from its last snapshot.
    pub fn restore(
        stored: &StoredAxis,
        snapshot: Option<&Snapshot>,
        limits: &Limits,
    ) -> Result<Self, ServiceError> {
        let req: CreateAxis = serde_json::from_str(&stored.config)?;
        let axis = Self::new(
            &req,
            pipeline_config(&req, None)?,
            limits,
            stored.generation,
        )?;
        axis.resume_from(snapshot)?;
        Ok(axis)
    }

    /// Puts the axis back where `snapshot` (its last in the store) left it: what a restart
    /// would find. The pipeline is rebuilt, warm-started from the snapshot's observer.
    fn resume_from(&self, snapshot: Option<&Snapshot>) -> Result<(), ServiceError> {
        let req: CreateAxis = serde_json::from_str(&self.config_json)?;
        let warm = snapshot
            .and_then(|s| s.record.as_ref())
            .and_then(|r| r.observer.params());
        let cfg = pipeline_config(&req, warm)?;
        let prior = snapshot
            .and_then(|s| s.record.as_ref())
            .and_then(|r| ekf_prior(r, &cfg.restart_rel_std));
        let mut pipeline = AxisPipeline::new(cfg)
            .map_err(|e| ApiError::bad_request(format!("initial parameters: {e}")))?;
        if let Some(s) = snapshot {
            pipeline.resume(s.samples, s.t, &Warm { ekf: prior });
        }
        self.published.publish(&pipeline);
        *self.pipeline.lock()? = pipeline;
        *self.snapshot_samples.lock()? = snapshot.map_or(0, |s| s.samples);
        *self.stored.lock()? = (0, 0);
        *self.truth.lock()? = None;
        self.page_history.lock()?.rewind(snapshot.map(|s| s.t));
        // A snapshot without a sequence (or none) is at the axis's creation.
        let seq = snapshot
            .and_then(|s| s.record.as_ref())
            .and_then(|r| r.stream_seq)
            .unwrap_or_else(|| self.created_seq.load(Ordering::Acquire));
        self.stream_seq.store(seq, Ordering::Release);
        Ok(())
    }

    /// After a failed store write: back to the last snapshot the store holds, so that what
    /// the axis serves is what a restart would serve and a retry of the refused request
    /// applies. Logged; a store that cannot even be read leaves the axis as it is.
    fn roll_back(&self, st: &AppState) {
        match st.store.last_snapshot(&self.id) {
            Ok(s) => {
                if let Err(e) = self.resume_from(s.as_ref()) {
                    tracing::error!(axis = %self.id, error = %e, "could not roll back");
                } else {
                    tracing::warn!(
                        axis = %self.id,
                        samples = s.as_ref().map_or(0, |s| s.samples),
                        "rolled back to the last snapshot in the store"
                    );
                }
            }
            Err(e) => {
                tracing::error!(axis = %self.id, error = %e, "could not read the last snapshot to roll back")
            }
        }
    }

    /// The gauges of `/metrics` as last published (the queue depth aside).
    pub fn gauges(&self) -> metrics::AxisGauges {
        let get = |a: &AtomicU64| a.load(Ordering::Relaxed);
        let p = &self.published;
        metrics::AxisGauges {
            queue_depth: 0,
            swaps: get(&p.swaps),
            swaps_refused: get(&p.swaps_refused),
            alarms: get(&p.alarms),
            ekf_resets: get(&p.ekf_resets),
            samples: get(&p.samples),
        }
    }

    /// The sequence number the next event will have, as last published.
    pub fn published_events(&self) -> u64 {
        self.published.events_end.load(Ordering::Relaxed)
    }

    /// 410 `axis_deleted` when the axis was deleted.
    pub fn check_live(&self) -> Result<(), ApiError> {
        if self.deleted.load(Ordering::Acquire) {
            Err(ApiError::new(
                ErrorCode::AxisDeleted,
                format!(
                    "axis '{}' was deleted while this request used it: nothing of it was kept",
                    self.id
                ),
            ))
        } else {
            Ok(())
        }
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

/// Creates an axis (the store write is synchronous: call from a blocking context). Creates
/// and deletes are ordered by the service's lifecycle lock; the store row is written before
/// the axis is served.
pub fn create(st: &AppState, req: &CreateAxis) -> Result<AxisSummary, ApiError> {
    create_at(st, req, 0)
}

/// Checks a creation request as [`create`] would, without creating anything.
pub fn check(req: &CreateAxis) -> Result<(), ApiError> {
    pipeline_config(req, None).map(|_| ())
}

/// [`create`], the axis taking the messages of its stream after sequence `stream_seq`
/// only (a worker of a cluster: what was published before the axis existed is not its).
pub fn create_at(
    st: &AppState,
    req: &CreateAxis,
    stream_seq: u64,
) -> Result<AxisSummary, ApiError> {
    let cfg = pipeline_config(req, None)?;
    let _life = st.lifecycle.lock().map_err(ApiError::internal)?;
    let axes = st.axes.read().map_err(ApiError::internal)?;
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
    drop(axes);
    let config_json = serde_json::to_string(req).map_err(ApiError::internal)?;
    let generation = st.store.add_axis(&req.id, &config_json)?;
    let axis = Arc::new(Axis::new(req, cfg, &st.limits, generation)?);
    axis.stream_seq.store(stream_seq, Ordering::Release);
    axis.created_seq.store(stream_seq, Ordering::Release);
    let summary = axis.summary()?;
    st.axes
        .write()
        .map_err(ApiError::internal)?
        .insert(req.id.clone(), axis);
    tracing::info!(axis = %req.id, generation, "axis created");
    Ok(summary)
}

/// Deletes an axis (synchronous: call from a blocking context): marked deleted (requests
/// still using it end with 410), its rows removed from the store in one transaction, then
/// no longer served. A store that refuses the delete leaves the axis as it was.
pub fn delete(st: &AppState, id: &str) -> Result<Arc<Axis>, ApiError> {
    let _life = st.lifecycle.lock().map_err(ApiError::internal)?;
    let axis = st.axis(id).ok_or_else(|| ApiError::no_axis(id))?;
    // Taken with the pipeline's lock: no batch is half-way through while the mark is set.
    {
        let _p = axis.pipeline.lock().map_err(ApiError::internal)?;
        axis.deleted.store(true, Ordering::Release);
    }
    if let Err(e) = st.store.remove_axis(id) {
        axis.deleted.store(false, Ordering::Release);
        return Err(e.into());
    }
    st.axes.write().map_err(ApiError::internal)?.remove(id);
    if let Ok(mut sim) = axis.simulation.lock()
        && let Some(task) = sim.take()
    {
        task.abort();
    }
    tracing::info!(axis = %id, generation = axis.generation, "axis deleted");
    Ok(axis)
}

/// Where a resumed EKF starts (`docs/model.md` §13.4): its last estimate, where it was
/// trusted, with twice its σ as the prior (the correlations with the states are not kept),
/// within a tenth of the restart's `cap` and the cap itself.
fn ekf_prior(r: &SnapshotRecord, cap: &PerParam<f64>) -> Option<(ModalParams, PerParam<f64>)> {
    let params = r.ekf.as_ref()?.params()?;
    let rel = r.ekf_rel_std?;
    let cap = cap.to_array();
    let prior: [f64; 4] = std::array::from_fn(|i| {
        let x = 2.0 * rel[i];
        if x.is_finite() {
            x.clamp(0.1 * cap[i], cap[i])
        } else {
            cap[i]
        }
    });
    Some((params, prior.into()))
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
    let _ingest = axis.ingest.lock().map_err(ApiError::internal)?;
    apply_locked(st, axis, batch, delivery, truth)
}

/// What a message of the stream did to an axis ([`apply_sequenced`]).
#[derive(Debug, Clone, PartialEq)]
pub enum Sequenced {
    /// Applied (or refused whole: `rejection`); the axis's sequence moved to the
    /// message's.
    Done(Outcome),
    /// The axis already holds this message (its sequence is past it): nothing done.
    Duplicate {
        /// The axis's sequence.
        at: u64,
    },
    /// The caller no longer owns the axis (checked under the `ingest` lock): nothing done.
    NotOwned,
}

/// Applies the samples of the stream's message `seq` whole ([`Delivery::Batch`]) and moves
/// the axis's [`Axis::stream_seq`] to `seq`, both under the `ingest` lock (call from a
/// blocking context): a snapshot holds the samples and the sequence they reach, or neither.
/// A message at or before the axis's sequence is a [`Sequenced::Duplicate`] and changes
/// nothing; a batch refused whole moves the sequence too (it is consumed: refused again on
/// a replay). `owned` is asked under the lock: a caller whose lease was lost while it
/// waited for the lock applies nothing onto what the axis's next owner restored.
pub fn apply_sequenced(
    st: &AppState,
    axis: &Axis,
    batch: &[Sample],
    seq: u64,
    owned: impl Fn() -> bool,
) -> Result<Sequenced, ApiError> {
    let _span = tracing::info_span!("axis", axis = %axis.id).entered();
    let _ingest = axis.ingest.lock().map_err(ApiError::internal)?;
    if !owned() {
        return Ok(Sequenced::NotOwned);
    }
    let at = axis.stream_seq.load(Ordering::Acquire);
    if seq <= at {
        return Ok(Sequenced::Duplicate { at });
    }
    let out = apply_locked(st, axis, batch, Delivery::Batch, None)?;
    axis.stream_seq.store(seq, Ordering::Release);
    Ok(Sequenced::Done(out))
}

/// [`apply_now`] with the `ingest` lock held.
fn apply_locked(
    st: &AppState,
    axis: &Axis,
    batch: &[Sample],
    delivery: Delivery,
    truth: Option<Truth>,
) -> Result<Outcome, ApiError> {
    // A batch is checked whole first (all or nothing); then batch and stream alike are
    // applied in chunks, the pipeline's lock let go between two, so that readers and a
    // delete wait for one chunk at most.
    if delivery == Delivery::Batch {
        let p = axis.pipeline.lock().map_err(ApiError::internal)?;
        axis.check_live()?;
        if let Err(r) = p.validate(batch) {
            drop(p);
            st.metrics
                .reject_samples(Reason::from(&r), batch.len() as u64);
            return Ok(Outcome {
                applied: Applied::default(),
                rejection: Some(r),
            });
        }
    }
    let start = std::time::Instant::now();
    let mut applied = Applied::default();
    let mut rejection = None;
    for (k, chunk) in batch.chunks(APPLY_CHUNK).enumerate() {
        let mut p = axis.pipeline.lock().map_err(ApiError::internal)?;
        // Deleted half-way: the axis is gone, and what was applied with it.
        axis.check_live()?;
        let (a, r) = match delivery {
            Delivery::Stream => p.apply_stream(chunk),
            Delivery::Batch => match p.apply(chunk) {
                Ok(a) => (a, None),
                Err(r) => (Applied::default(), Some(r)),
            },
        };
        axis.published.publish(&p);
        // The truth is that of the batch's last sample: on its last chunk, applied whole.
        let last = (k + 1) * APPLY_CHUNK >= batch.len() && r.is_none();
        axis.page_history
            .lock()
            .map_err(ApiError::internal)?
            .record(&p, truth.as_ref().filter(|_| last));
        drop(p);
        applied.accepted += a.accepted;
        applied.gaps_bridged += a.gaps_bridged;
        applied.restarts += a.restarts;
        applied.swaps += a.swaps;
        if let Some(r) = r {
            rejection = Some(super::error::shifted(&r, k * APPLY_CHUNK));
            break;
        }
    }
    axis.metrics
        .step
        .observe_batch(applied.accepted, start.elapsed().as_secs_f64());
    axis.metrics.accepted.fetch_add(
        applied.accepted as u64,
        std::sync::atomic::Ordering::Relaxed,
    );
    match &rejection {
        Some(r) => {
            // A stream stops at the bad record (a batch was checked whole before).
            st.metrics.reject_samples(Reason::from(r), 1);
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
/// says, in one store transaction for this axis's generation. Synchronous: call from a
/// blocking context.
///
/// When the write fails the axis is rolled back to the last snapshot the store holds (what
/// a restart would find): nothing the store could not keep stays applied. An axis deleted
/// meanwhile fails with [`StoreError::Gone`](super::error::StoreError::Gone) and nothing is
/// written.
pub fn snapshot(st: &AppState, axis: &Axis, policy: SnapshotPolicy) -> Result<(), ServiceError> {
    // Never half-way through a batch; one snapshot of an axis at a time.
    let _ingest = axis.ingest.lock()?;
    let mut stored = axis.stored.lock()?;
    let (samples, t, record, swaps, alarms, totals) = {
        let p = axis.pipeline.lock()?;
        let Some(t) = p.last_t() else { return Ok(()) };
        let samples = p.samples();
        let last = *axis.snapshot_samples.lock()?;
        let due = match policy {
            SnapshotPolicy::WhenDue => samples >= last + st.limits.snapshot_every,
            SnapshotPolicy::Always => true,
        };
        if samples == last || !due {
            return Ok(());
        }
        // Only what came since the last snapshot is copied out of the pipeline.
        let (swaps, swaps_total) = p.swaps_since(stored.0);
        let all = p.tracker().alarms();
        let alarms = all[(stored.1 as usize).min(all.len())..].to_vec();
        let swaps: Vec<_> = swaps.iter().map(|s| (s.t, s.version, s.params)).collect();
        let mut record = SnapshotRecord::of(&p);
        let seq = axis.stream_seq.load(Ordering::Acquire);
        record.stream_seq = (seq > 0).then_some(seq);
        (
            samples,
            t,
            record,
            swaps,
            alarms,
            (swaps_total, all.len() as u64),
        )
    };
    let written = st.store.commit_snapshot(
        &axis.id,
        axis.generation,
        (t, samples, &record),
        &swaps,
        &alarms,
    );
    if let Err(e) = written {
        drop(stored);
        if e.failure() != super::error::StoreFailure::Gone {
            tracing::error!(axis = %axis.id, samples, error = %e, "snapshot failed");
            axis.roll_back(st);
        }
        return Err(e.into());
    }
    *stored = totals;
    *axis.snapshot_samples.lock()? = samples;
    Ok(())
}

/// Puts the axis where `snapshot` left it (none: as created), at stream sequence
/// `stream_seq` (call from a blocking context): a worker of a cluster taking the axis over
/// from the cluster's snapshot, before it replays the stream from `stream_seq + 1`. What
/// the axis held before is dropped.
///
/// The snapshot is first written into this worker's store, so that a failed store write
/// later rolls the axis back to it (or to a later one), never to an older snapshot of this
/// store or to none with the sequence kept (which would lose what it covers). A failed
/// write changes nothing. With no snapshot the axis starts at `stream_seq` as if created
/// there (a snapshot without its record counts as none).
pub fn restore_to(
    st: &AppState,
    axis: &Axis,
    snapshot: Option<&Snapshot>,
    stream_seq: u64,
) -> Result<(), ServiceError> {
    let _ingest = axis.ingest.lock()?;
    match snapshot.and_then(|s| s.record.as_ref().map(|r| (s, r))) {
        Some((s, record)) => {
            let mut record = record.clone();
            record.stream_seq = Some(stream_seq);
            st.store.commit_snapshot(
                &axis.id,
                axis.generation,
                (s.t, s.samples, &record),
                &[],
                &[],
            )?;
            let local = Snapshot {
                record: Some(record),
                ..s.clone()
            };
            axis.resume_from(Some(&local))?;
        }
        None => {
            axis.created_seq.store(stream_seq, Ordering::Release);
            axis.resume_from(None)?;
        }
    }
    debug_assert_eq!(axis.stream_seq.load(Ordering::Acquire), stream_seq);
    Ok(())
}

/// [`snapshot`] when due, on a blocking thread: what an acknowledgement waits for.
pub async fn commit(st: &Arc<AppState>, axis: &Arc<Axis>) -> Result<(), ApiError> {
    let (st, axis) = (st.clone(), axis.clone());
    tokio::task::spawn_blocking(move || {
        axis.check_live()?;
        snapshot(&st, &axis, SnapshotPolicy::WhenDue)?;
        axis.check_live()
    })
    .await
    .map_err(ApiError::internal)?
}
