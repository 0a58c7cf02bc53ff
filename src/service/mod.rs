//! The HTTP service: many axes at once, each ingesting its sensor stream through an
//! [`AxisPipeline`], with everything queryable over `/v1` and persisted in SQLite.
//!
//! Architecture invariant: this module is the only one that knows HTTP, tokio and the
//! store. Wire types (request and response structs) live in [`api`] and convert to and from
//! the domain types. CPU work (parsing aside) runs in `spawn_blocking`; an axis's pipeline
//! sits behind a `std::sync::Mutex` that is only ever locked inside blocking tasks or for a
//! quick read, never across an `.await`.

pub mod api;
pub mod demo;
pub mod error;
pub mod ingest;
pub mod simulate;
pub mod store;
pub mod ws;

use crate::pipeline::AxisPipeline;
use crate::sim::Truth;
use std::collections::BTreeMap;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::{Arc, Mutex, RwLock};
use store::Store;
use tokio::net::TcpListener;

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
    /// Swaps and alarms already in the store.
    pub stored: Mutex<(usize, usize)>,
}

/// What every handler shares.
pub struct AppState {
    /// The axes by id.
    pub axes: RwLock<BTreeMap<String, Arc<Axis>>>,
    /// The store.
    pub store: Store,
    /// Becomes `true` when the service shuts down (endless responses end on it).
    pub closing: tokio::sync::watch::Sender<bool>,
}

/// Settings of `flexid serve`.
#[derive(Debug, Clone)]
pub struct ServeConfig {
    /// Address to listen on.
    pub bind: SocketAddr,
    /// SQLite file (absent: in memory).
    pub db: Option<PathBuf>,
}

impl AppState {
    /// Opens the store and restores every axis from its last snapshot.
    pub fn open(db: Option<&std::path::Path>) -> Result<Arc<Self>, String> {
        let store = Store::open(db)?;
        let state = Arc::new(Self {
            axes: RwLock::new(BTreeMap::new()),
            store,
            closing: tokio::sync::watch::Sender::new(false),
        });
        for stored in state.store.axes()? {
            let snapshot = state.store.last_snapshot(&stored.id)?;
            match api::restore_axis(&stored, snapshot.as_ref()) {
                Ok(axis) => {
                    tracing::info!(axis = %stored.id, samples = axis.pipeline.lock().map(|p| p.samples()).unwrap_or(0), "axis restored");
                    state
                        .axes
                        .write()
                        .map_err(|_| "poisoned")?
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
            if let Err(e) = api::snapshot(self, &axis, true) {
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
    axum::serve(listener, app)
        .with_graceful_shutdown(shutdown)
        .await?;
    let s = state.clone();
    let _ = tokio::task::spawn_blocking(move || s.snapshot_all()).await;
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
