//! The HTTP service: many axes at once, each ingesting its sensor stream through an
//! [`AxisPipeline`](crate::pipeline::AxisPipeline), with everything queryable over `/v1` and
//! persisted in SQLite.
//!
//! Architecture invariant: this module is the only one that knows HTTP, tokio and the
//! store. Wire types (request and response bodies) live in [`wire`] and are built from the
//! domain types; every source of samples goes through the one ingestion path of [`axis`].
//! CPU work (parsing aside) runs in `spawn_blocking`; an axis's pipeline sits behind a
//! `std::sync::Mutex` that is only ever locked inside blocking tasks or for a quick read,
//! never across an `.await`.

pub mod api;
pub mod auth;
pub mod axis;
pub mod demo;
pub mod error;
pub mod ingest;
pub mod metrics;
pub mod page;
pub mod routes;
pub mod simulate;
pub mod store;
pub mod wire;
pub mod ws;

pub use axis::Axis;

use axis::SnapshotPolicy;
use error::{ConfigError, ServiceError};
use std::collections::BTreeMap;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::{Arc, RwLock};
use store::Store;
use tokio::net::TcpListener;

/// Limits of the service, each configurable on `flexid serve`. Every limit reached is
/// answered with a JSON error naming it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    /// Largest request body [bytes] (413 `body_too_large`).
    pub max_body_bytes: u64,
    /// Most records in one request (413 `too_many_records`).
    pub max_records: usize,
    /// Most axes (403 `axis_limit`).
    pub max_axes: usize,
    /// Longest a streamed request (NDJSON, binary) or WebSocket may last [s]
    /// (408 `stream_too_long`, the records before applied).
    pub max_stream_s: f64,
    /// Longest a request body may stall without a byte [s] (408 `idle_timeout`).
    pub idle_timeout_s: f64,
    /// Ingestion requests per axis at once, applying or waiting (429 `busy` beyond).
    pub queue_depth: usize,
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            max_body_bytes: 64 << 20,
            max_records: 1_000_000,
            max_axes: 1000,
            max_stream_s: 3600.0,
            idle_timeout_s: 30.0,
            queue_depth: 4,
        }
    }
}

impl Limits {
    /// Checks every limit is usable.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let positive = |name: &'static str, value: f64| {
            if value.is_finite() && value > 0.0 {
                Ok(())
            } else {
                Err(ConfigError::NotPositive { name, value })
            }
        };
        positive("max_body_bytes", self.max_body_bytes as f64)?;
        positive("max_records", self.max_records as f64)?;
        positive("max_axes", self.max_axes as f64)?;
        positive("max_stream_s", self.max_stream_s)?;
        positive("idle_timeout_s", self.idle_timeout_s)?;
        positive("queue_depth", self.queue_depth as f64)?;
        if self.queue_depth > tokio::sync::Semaphore::MAX_PERMITS {
            return Err(ConfigError::QueueTooDeep(self.queue_depth));
        }
        Ok(())
    }
}

/// What every handler shares.
pub struct AppState {
    /// The axes by id.
    pub axes: RwLock<BTreeMap<String, Arc<Axis>>>,
    /// The store.
    pub store: Store,
    /// Becomes `true` when the service shuts down (endless responses end on it).
    pub closing: tokio::sync::watch::Sender<bool>,
    /// The limits.
    pub limits: Limits,
    /// The bearer token every route but `/healthz` needs; `None`: open (loopback only).
    pub token: Option<String>,
    /// Service-wide counters.
    pub metrics: metrics::Metrics,
}

/// Settings of `flexid serve`.
#[derive(Debug, Clone)]
pub struct ServeConfig {
    /// Address to listen on.
    pub bind: SocketAddr,
    /// SQLite file (absent: in memory).
    pub db: Option<PathBuf>,
    /// Bearer token (required to listen on anything but loopback).
    pub token: Option<String>,
    /// Limits.
    pub limits: Limits,
}

impl ServeConfig {
    /// A loopback-only, token-less service with the default limits.
    pub fn local(bind: SocketAddr, db: Option<PathBuf>) -> Self {
        Self {
            bind,
            db,
            token: None,
            limits: Limits::default(),
        }
    }

    /// Refuses what must not start: a non-loopback address without a token, an empty
    /// token, unusable limits.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if let Some(t) = &self.token
            && t.trim().is_empty()
        {
            return Err(ConfigError::EmptyToken);
        }
        if self.token.is_none() && !self.bind.ip().is_loopback() {
            return Err(ConfigError::OpenWithoutToken(self.bind));
        }
        self.limits.validate()
    }

    /// Opens the store and restores the axes with these limits and token.
    pub fn open_state(&self) -> Result<Arc<AppState>, ServiceError> {
        self.validate()?;
        AppState::open_with(self.db.as_deref(), self.limits, self.token.clone())
    }
}

impl AppState {
    /// Opens the store and restores every axis from its last snapshot (default limits, no
    /// token).
    pub fn open(db: Option<&std::path::Path>) -> Result<Arc<Self>, ServiceError> {
        Self::open_with(db, Limits::default(), None)
    }

    /// Opens the store and restores every axis, with `limits` and `token`.
    pub fn open_with(
        db: Option<&std::path::Path>,
        limits: Limits,
        token: Option<String>,
    ) -> Result<Arc<Self>, ServiceError> {
        limits.validate()?;
        let store = Store::open(db)?;
        let state = Arc::new(Self {
            axes: RwLock::new(BTreeMap::new()),
            store,
            closing: tokio::sync::watch::Sender::new(false),
            limits,
            token,
            metrics: metrics::Metrics::default(),
        });
        for stored in state.store.axes()? {
            let snapshot = state.store.last_snapshot(&stored.id)?;
            match Axis::restore(&stored, snapshot.as_ref(), &limits) {
                Ok(axis) => {
                    tracing::info!(axis = %stored.id, samples = axis.pipeline.lock().map(|p| p.samples()).unwrap_or(0), "axis restored");
                    state
                        .axes
                        .write()
                        .map_err(|_| ServiceError::Poisoned)?
                        .insert(stored.id.clone(), Arc::new(axis));
                }
                Err(e) => {
                    tracing::warn!(axis = %stored.id, error = %e, "axis could not be restored")
                }
            }
        }
        Ok(state)
    }

    /// The axis `id`.
    pub fn axis(&self, id: &str) -> Option<Arc<Axis>> {
        self.axes.read().ok()?.get(id).cloned()
    }

    /// Writes a snapshot of every axis (on shutdown).
    pub fn snapshot_all(&self) {
        let axes: Vec<Arc<Axis>> = self
            .axes
            .read()
            .map(|a| a.values().cloned().collect())
            .unwrap_or_default();
        for axis in axes {
            if let Err(e) = axis::snapshot(self, &axis, SnapshotPolicy::Always) {
                tracing::warn!(axis = %axis.id, error = %e, "snapshot failed");
            }
        }
    }
}

/// Serves until `shutdown` completes, then snapshots every axis.
pub async fn serve(
    listener: TcpListener,
    state: Arc<AppState>,
    shutdown: impl std::future::Future<Output = ()> + Send + 'static,
) -> std::io::Result<()> {
    let app = api::router(state.clone());
    let signalled = state.clone();
    let shutdown = async move {
        shutdown.await;
        // Endless responses (SSE, WebSocket, streamed bodies) and simulations end on this;
        // axum stops accepting and waits for the requests in flight.
        signalled.closing.send_replace(true);
    };
    axum::serve(listener, app)
        .with_graceful_shutdown(shutdown)
        .await?;
    let simulations: Vec<_> = state
        .axes
        .read()
        .map(|a| {
            a.values()
                .filter_map(|x| x.simulation.lock().ok()?.take())
                .collect()
        })
        .unwrap_or_default();
    for task in simulations {
        let _ = task.await;
    }
    let s = state.clone();
    let _ = tokio::task::spawn_blocking(move || {
        s.snapshot_all();
        s.store.checkpoint()
    })
    .await;
    tracing::info!("stopped: queues drained, every axis snapshotted, store flushed");
    Ok(())
}

/// Completes on Ctrl-C or SIGTERM.
pub async fn shutdown_signal() {
    let ctrl_c = async {
        let _ = tokio::signal::ctrl_c().await;
    };
    #[cfg(unix)]
    let term = async {
        if let Ok(mut s) = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())
        {
            s.recv().await;
        }
    };
    #[cfg(not(unix))]
    let term = std::future::pending::<()>();
    tokio::select! {
        _ = ctrl_c => {},
        _ = term => {},
    }
    tracing::info!("shutting down");
}
