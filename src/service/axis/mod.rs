//! One axis of the service and the one ingestion path every source of samples takes
//! (`POST …/samples`, the WebSocket, a simulation): apply on a blocking thread, count,
//! keep the truth of a simulated axis, and snapshot when due.
//!
//! - here: the axis (its locks and their order: pipeline, then the page's history), its
//!   creation from its request (checked), restore from the store and delete;
//! - [`fair`]: the pipeline's lock, handed to its waiters between two chunks of a batch;
//! - [`apply`]: a batch or a stream's message applied under the `ingest` lock;
//! - [`snapshot`]: the store write when due, the roll-back after a failed one, and the
//!   restore from a cluster's snapshot.

use super::error::{ApiError, ErrorCode, ServiceError};
use super::metrics;
use super::store::{Snapshot, StoredAxis};
use super::wire::{AxisSummary, CreateAxis, Ingested, ParametersDoc};
use super::{AppState, Limits};
use crate::exchange::ColumnMap;
use crate::model::ModalParams;
use crate::pipeline::{Applied, AxisConfig, AxisPipeline, StatedSensors, Warm};
use crate::sim::Truth;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

mod apply;
mod fair;
mod snapshot;

pub use apply::{Delivery, Outcome, Sequenced, apply, apply_now, apply_sequenced};
pub use fair::HandOff;
use snapshot::ekf_prior;
pub use snapshot::{SnapshotPolicy, commit, restore_to, snapshot};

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
    /// The pipeline. Every site but the applier's loop locks it with [`HandOff::lock`],
    /// which the applier hands the lock to between two chunks: a reader or a delete waits
    /// for about one chunk, not for a whole batch.
    pub pipeline: HandOff<AxisPipeline>,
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
/// `/metrics`, `/parameters` and the like never wait for the pipeline's lock.
#[derive(Debug, Default)]
pub struct Published {
    samples: AtomicU64,
    swaps: AtomicU64,
    swaps_refused: AtomicU64,
    alarms: AtomicU64,
    ekf_resets: AtomicU64,
    events_end: AtomicU64,
    /// The `/parameters` document as of the last chunk (lock-free to read: a reader
    /// never waits for a chunk to be applied).
    doc: arc_swap::ArcSwapOption<ParametersDoc>,
}

impl Published {
    /// Publishes what the pipeline `p` of axis `id` says now, with `truth` (a simulated
    /// axis's, at its last sample). Called with the pipeline's lock held (`p` is its
    /// guard), after the change: the pipeline's lock orders the publications, so that
    /// what is published follows the pipeline's order of changes and the last one is what
    /// the pipeline holds.
    fn publish(&self, id: &str, p: &AxisPipeline, truth: Option<&Truth>) {
        let set = |a: &AtomicU64, v: u64| a.store(v, Ordering::Relaxed);
        set(&self.samples, p.samples());
        set(&self.swaps, p.observer().swaps());
        set(&self.swaps_refused, p.retuner().refused().total());
        set(&self.alarms, p.tracker().alarms().len() as u64);
        set(&self.ekf_resets, p.ekf().map_or(0, |e| e.figures.resets));
        set(&self.events_end, p.events_since(u64::MAX).1);
        self.doc
            .store(Some(Arc::new(ParametersDoc::new(id, p, truth))));
    }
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
    if let Some(s) = &req.sensors {
        let positive = |name: &str, v: Option<f64>, zero_ok: bool| match v {
            Some(x) if !(x.is_finite() && (x > 0.0 || zero_ok && x == 0.0)) => {
                Err(ApiError::bad_request(format!(
                    "sensors.{name} = {x}: must be a finite number {}",
                    if zero_ok { ">= 0" } else { "> 0" }
                )))
            }
            _ => Ok(v),
        };
        cfg.sensors = StatedSensors {
            acc_noise_m_s2: positive("acc_noise_m_s2", s.acc_noise_m_s2, false)?,
            scale_resolution_m: positive("scale_resolution_m", s.scale_resolution_m, false)?,
            force_noise_n: positive("force_noise_n", s.force_noise_n, true)?,
        };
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
        published.publish(&req.id, &pipeline, None);
        Ok(Self {
            ingest: Mutex::new(()),
            published,
            period_s,
            columns,
            id: req.id.clone(),
            config_json: serde_json::to_string(req).map_err(ApiError::internal)?,
            generation,
            deleted: AtomicBool::new(false),
            pipeline: HandOff::new(pipeline),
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
        {
            let mut p = self.pipeline.lock()?;
            *p = pipeline;
            // Published after the swap, under the pipeline's lock (which orders every
            // publication): an applier's chunk cannot publish over it with the pipeline
            // it replaced. The truth goes with what came before the snapshot.
            self.published.publish(&self.id, &p, None);
        }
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
                // In a cluster a snapshot without its stream sequence (no record, or one
                // written outside a cluster): its samples with the creation's sequence
                // would count the stream twice. As none.
                let s = s.filter(|s| {
                    s.record.as_ref().is_some_and(|r| r.stream_seq.is_some())
                        || st.cluster.get().is_none()
                });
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

    /// The pipeline's events from sequence `from` on, and the sequence to read from next,
    /// without waiting: only when the ingest side has published new ones and the
    /// pipeline's lock is free now (while a batch is applied: none, and `from` stays).
    pub fn events_from(&self, from: u64) -> (Vec<(u64, crate::pipeline::Event)>, u64) {
        let fresh = self.published_events() != from;
        match fresh.then(|| self.pipeline.try_lock()) {
            Some(Ok(p)) => p.events_since(from),
            _ => (vec![], from),
        }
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

    /// Its parameters document, as published after the last chunk applied: the
    /// pipeline's lock is not taken (a reader never waits for a chunk of a large batch).
    pub fn parameters(&self) -> Result<Arc<ParametersDoc>, ApiError> {
        self.published
            .doc
            .load_full()
            .ok_or_else(|| ApiError::internal("no parameters document published"))
    }

    /// The answer to an ingestion request that applied `total`: the samples as published
    /// after the last chunk (the pipeline's lock is not taken: called on the runtime's
    /// threads, never waiting for another request's batch).
    pub fn ingested(&self, total: &Applied) -> Ingested {
        let samples = self.published.samples.load(Ordering::Relaxed);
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
