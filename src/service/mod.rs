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
pub mod cluster;
pub mod conn;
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
use std::sync::{Arc, Mutex, RwLock};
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
    /// Samples between two snapshots of an axis.
    pub snapshot_every: u64,
    /// Longest a whole body (JSON, CSV, an axis, a simulation) may take to arrive [s]
    /// (408 `body_timeout`); streams have `max_stream_s`.
    pub max_body_s: f64,
    /// Most connections at once (`None`: the descriptor limit, raised at start, less a
    /// reserve).
    pub max_connections: Option<usize>,
    /// Longest a connection may wait for a whole request head [s]: a half-sent head or an
    /// idle keep-alive connection.
    pub header_timeout_s: f64,
    /// Longest the connections may take to finish at shutdown [s].
    pub shutdown_grace_s: f64,
    /// What the store keeps of each axis.
    pub retention: store::Retention,
    /// Commits on disk before they are acknowledged (`synchronous = FULL`); `false`:
    /// `NORMAL`, which a power failure (not a crash) can undo.
    pub durable: bool,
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
            snapshot_every: 10_000,
            max_body_s: 120.0,
            max_connections: None,
            header_timeout_s: 10.0,
            shutdown_grace_s: 3.0,
            retention: store::Retention::default(),
            durable: true,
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
        positive("snapshot_every", self.snapshot_every as f64)?;
        positive("max_body_s", self.max_body_s)?;
        positive("header_timeout_s", self.header_timeout_s)?;
        positive("shutdown_grace_s", self.shutdown_grace_s)?;
        if let Some(n) = self.max_connections {
            positive("max_connections", n as f64)?;
        }
        positive("keep_snapshots", self.retention.snapshots as f64)?;
        if !(self.retention.hourly_days.is_finite() && self.retention.hourly_days >= 0.0) {
            return Err(ConfigError::NotPositive {
                name: "keep_hourly_days",
                value: self.retention.hourly_days,
            });
        }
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
    /// Orders the creation and deletion of axes (with their store writes); held only on
    /// blocking threads.
    pub lifecycle: Mutex<()>,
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
    /// The exclusive hold of the store (the binary's; absent in memory or in tests).
    pub lock: Option<StoreLock>,
    /// The cluster this process is a worker of (`flexid serve --nats`); unset: a single
    /// process.
    pub cluster: std::sync::OnceLock<Arc<cluster::Cluster>>,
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

    /// Takes the store for this process (see [`StoreLock`]), opens it and restores the axes
    /// with these limits and token.
    pub fn open_state(&self) -> Result<Arc<AppState>, ServiceError> {
        self.validate()?;
        let lock = self.db.as_deref().map(StoreLock::take).transpose()?;
        AppState::open_inner(self.db.as_deref(), self.limits, self.token.clone(), lock)
    }
}

/// The exclusive hold of a store by one process: an advisory lock (`flock`) on
/// `<db>.lock`, held for the life of the process (the kernel lets it go however the
/// process ends), the file naming the holder's pid. A second `flexid serve` on the same
/// store is refused at start, naming the holder.
#[derive(Debug)]
pub struct StoreLock {
    _file: std::fs::File,
    /// The lock file.
    pub path: PathBuf,
}

impl StoreLock {
    /// Takes the lock of the store at `db`.
    pub fn take(db: &std::path::Path) -> Result<Self, error::StoreError> {
        use std::io::{Read, Seek, Write};
        let mut name = db.as_os_str().to_owned();
        name.push(".lock");
        let path = PathBuf::from(name);
        let locked = |detail: String| error::StoreError::Locked(detail);
        let mut file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .map_err(|e| locked(format!("cannot open the lock file {}: {e}", path.display())))?;
        match file.try_lock() {
            Ok(()) => {}
            Err(std::fs::TryLockError::WouldBlock) => {
                let mut holder = String::new();
                let _ = file.read_to_string(&mut holder);
                let holder = holder.trim();
                let holder = if holder.is_empty() { "unknown" } else { holder };
                return Err(locked(format!(
                    "{} is in use by another flexid process (pid {holder}, holding {}); \
                     stop it first, or give this one another --db",
                    db.display(),
                    path.display()
                )));
            }
            Err(std::fs::TryLockError::Error(e)) => {
                return Err(locked(format!("cannot lock {}: {e}", path.display())));
            }
        }
        let pid = std::process::id();
        let write = file
            .set_len(0)
            .and_then(|_| file.rewind())
            .and_then(|_| writeln!(file, "{pid}"))
            .and_then(|_| file.sync_all());
        write.map_err(|e| locked(format!("cannot write {}: {e}", path.display())))?;
        Ok(Self { _file: file, path })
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
        Self::open_inner(db, limits, token, None)
    }

    fn open_inner(
        db: Option<&std::path::Path>,
        limits: Limits,
        token: Option<String>,
        lock: Option<StoreLock>,
    ) -> Result<Arc<Self>, ServiceError> {
        limits.validate()?;
        let store = Store::open(db)?;
        store.set_retention(limits.retention);
        store.set_durable(limits.durable)?;
        let state = Arc::new(Self {
            axes: RwLock::new(BTreeMap::new()),
            lifecycle: Mutex::new(()),
            store,
            closing: tokio::sync::watch::Sender::new(false),
            limits,
            token,
            metrics: metrics::Metrics::default(),
            lock,
            cluster: std::sync::OnceLock::new(),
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

    /// Writes a snapshot of every axis (on shutdown); the ids of the axes whose snapshot
    /// failed (logged).
    pub fn snapshot_all(&self) -> Vec<String> {
        let axes: Vec<Arc<Axis>> = self
            .axes
            .read()
            .map(|a| a.values().cloned().collect())
            .unwrap_or_default();
        let mut failed = vec![];
        for axis in axes {
            match axis::snapshot(self, &axis, SnapshotPolicy::Always) {
                Ok(()) => {}
                Err(ServiceError::Store(e)) if e.failure() == error::StoreFailure::Gone => {}
                Err(e) => {
                    tracing::error!(axis = %axis.id, error = %e, "final snapshot failed");
                    failed.push(axis.id.clone());
                }
            }
        }
        failed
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
        // the accept loop stops and the connections finish (see `conn`).
        signalled.closing.send_replace(true);
    };
    let limits = conn::ConnLimits {
        max_connections: state.limits.max_connections,
        header_timeout_s: state.limits.header_timeout_s,
        shutdown_grace_s: state.limits.shutdown_grace_s,
    };
    // Idle and half-open connections are closed at once, the others within the grace.
    conn::serve(listener, app, limits, shutdown).await;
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
    // A worker stops taking messages: the one being applied is acknowledged, the others
    // stay in the stream for the next start.
    if let Some(c) = state.cluster.get() {
        c.stop(std::time::Duration::from_secs_f64(
            state.limits.shutdown_grace_s,
        ))
        .await;
    }
    let s = state.clone();
    let failed = tokio::task::spawn_blocking(move || {
        let failed = s.snapshot_all();
        if let Err(e) = s.store.checkpoint() {
            tracing::warn!(error = %e, "final checkpoint failed (the WAL keeps every commit)");
        }
        failed
    })
    .await
    .map_err(std::io::Error::other)?;
    if !failed.is_empty() {
        return Err(std::io::Error::other(format!(
            "the final snapshot of {} axes failed ({}): their samples since their last snapshot are lost",
            failed.len(),
            failed.join(", ")
        )));
    }
    tracing::info!("stopped: queues drained, every axis snapshotted, store flushed");
    Ok(())
}

/// Makes `SIGXFSZ` harmless: past a file-size limit (`ulimit -f`) a write then fails with
/// `EFBIG`, which the store answers as 507 `store_full`, instead of the signal ending the
/// process without a word. Each signal is logged. Call inside the runtime, at start.
pub fn ignore_file_size_signal() {
    #[cfg(target_os = "linux")]
    {
        const SIGXFSZ: i32 = 25;
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::from_raw(SIGXFSZ)) {
            Ok(mut s) => {
                tokio::spawn(async move {
                    while s.recv().await.is_some() {
                        tracing::error!(
                            "SIGXFSZ: a write went past the file-size limit (ulimit -f); the store refuses it"
                        );
                    }
                });
            }
            Err(e) => tracing::warn!(error = %e, "cannot catch SIGXFSZ"),
        }
    }
}

/// Completes on Ctrl-C or SIGTERM. The handlers are installed when this is called (not when
/// the future is first polled): call it before announcing the service, so that a SIGTERM
/// right after start is a clean shutdown rather than the default death.
pub fn shutdown_signal() -> impl std::future::Future<Output = ()> + Send + 'static {
    #[cfg(unix)]
    let (term, int) = {
        use tokio::signal::unix::{SignalKind, signal};
        (
            signal(SignalKind::terminate()).ok(),
            signal(SignalKind::interrupt()).ok(),
        )
    };
    async move {
        #[cfg(unix)]
        {
            let wait = |s: Option<tokio::signal::unix::Signal>| async move {
                match s {
                    Some(mut s) => {
                        s.recv().await;
                    }
                    None => std::future::pending::<()>().await,
                }
            };
            tokio::select! {
                _ = wait(term) => {},
                _ = wait(int) => {},
            }
        }
        #[cfg(not(unix))]
        {
            let _ = tokio::signal::ctrl_c().await;
        }
        tracing::info!("shutting down");
    }
}
