//! A worker of a flexid cluster on NATS JetStream (`flexid serve --nats URL[,URL…]`,
//! issue 16: ingestion, axes cluster-wide, leases and failover).
//!
//! - Samples for axis `<axis>` arrive on `flexid.samples.<axis>` (the stream
//!   [`STREAM`], created if absent: file storage, `min(3, cluster size)` replicas).
//! - Axes are created cluster-wide: `POST /v1/axes` on a worker writes the creation
//!   request into the KV bucket [`AXES_BUCKET`] and every worker watching it creates the
//!   axis locally ([`axes`]); `DELETE` removes the entry and the axis everywhere. Every
//!   worker keeps every axis's configuration, so that it can take the axis over.
//! - Each axis is applied by one worker at a time: the holder of its lease in
//!   [`LEASES_BUCKET`] ([`lease`]: taken and renewed by compare-and-set on the entry's
//!   revision, lapsing after [`lease::TTL`]; free and lapsed leases spread over the
//!   workers, the one with fewer axes first). The others do not read its subject.
//! - The owner restores the axis from its snapshot in [`SNAPSHOTS_BUCKET`] and reads the
//!   subject from the snapshot's sequence + 1 with a consumer of its own ([`ingest`]): each
//!   message goes through the service's one ingestion path
//!   ([`super::axis::apply_sequenced`]: the body decoded by [`super::ingest`], applied
//!   whole, the axis's stream sequence moved with it), only while the lease holds, and is
//!   acknowledged after; a refused one is terminated (the reason logged and counted). Each
//!   snapshot the owner commits in its SQLite store also goes into [`SNAPSHOTS_BUCKET`]
//!   (with the stream sequence it covers), fenced by the entry's revision. A worker dead
//!   (or cut off, or paused) past the TTL loses its axes to the others, which restore and
//!   replay them: every sample applied once.
//! - Parameters of the owned axes go out on `flexid.params.<axis>` (the `/parameters`
//!   body) once a second and after every message that swapped the observer ([`params`]).
//!
//! - Any worker answers for any axis: `…/parameters` from the owner's last published
//!   document ([`params`]), `GET /v1/axes/{id}` and its other reads forwarded to the owner
//!   over NATS request–reply ([`reads`]), from its own copy (and saying so) when no owner
//!   answers.
//!
//! - Devices publish over MQTT through the cluster's own listener (NATS maps the topic
//!   `flexid/samples/<axis>` to the subject): nothing here knows MQTT.
//! - Credentials (a token, a user and password) and TLS files: [`NatsAuth`].
//!
//! - Retention: the stream keeps per axis what came after its last snapshot in the
//!   cluster; what a snapshot covers, and all of a deleted axis, is purged
//!   ([`snapshot::purge`]).
//!
//! - The event stream of an axis another worker owns is relayed from the owner's
//!   ([`events`]).
//!
//! Not yet: forwarding the WebSocket, rebalancing (a worker with more axes keeps them),
//! `.creds` files.
//!
//! Architecture invariant: only this module knows NATS; what crosses the wire is in
//! [`wire`]. The axis's pipeline is locked only inside blocking tasks, as everywhere in
//! the service.

pub mod axes;
pub mod config;
pub mod events;
pub mod ingest;
pub mod lease;
pub mod params;
pub mod reads;
mod setup;
pub mod snapshot;
pub mod wire;

use super::AppState;
use super::error::{ApiError, ErrorCode};
use async_nats::jetstream;
use std::collections::BTreeMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, RwLock};
use std::time::Duration;

use config::redacted;
pub use config::{ClusterConfig, NatsAuth};
use setup::{
    JETSTREAM_WAIT,
    StreamSetup::{Fatal, NotReady},
    ensure_bucket, ensure_stream,
};

/// The JetStream stream of the samples.
pub const STREAM: &str = "FLEXID_SAMPLES";
/// The subjects of the samples: `flexid.samples.<axis>`.
pub const SAMPLES_PREFIX: &str = "flexid.samples.";
/// The subjects of the parameters: `flexid.params.<axis>`.
pub const PARAMS_PREFIX: &str = "flexid.params.";
/// The KV bucket of the axes' creation requests, by axis id.
pub const AXES_BUCKET: &str = "flexid_axes";
/// The KV bucket of the leases ([`wire::LeaseEntry`]), by axis id.
pub const LEASES_BUCKET: &str = "flexid_leases";
/// The KV bucket of the owners' last snapshots ([`wire::ClusterSnapshot`]), by axis id.
pub const SNAPSHOTS_BUCKET: &str = "flexid_snapshots";

/// Whether `id` (a valid axis id) is also the tail of a NATS subject and a KV key: no
/// empty token (a leading, trailing or doubled `.`).
pub fn subject_safe(id: &str) -> bool {
    !id.is_empty() && id.split('.').all(|t| !t.is_empty())
}

/// Completes once the service closes (a `()`, so that no guard of the channel is held
/// across the `select!` it ends).
pub async fn closed(closing: &mut tokio::sync::watch::Receiver<bool>) {
    let _ = closing.wait_for(|c| *c).await;
}

/// The next message of `sub`; `None` once the service closes or the subscription ends.
pub async fn next_or_closed(
    sub: &mut async_nats::Subscriber,
    closing: &mut tokio::sync::watch::Receiver<bool>,
) -> Option<async_nats::Message> {
    use futures_util::StreamExt;
    tokio::select! {
        _ = closed(closing) => None,
        m = sub.next() => m,
    }
}

/// The counters of a worker, for `/metrics`.
#[derive(Debug, Default)]
pub struct ClusterMetrics {
    /// Messages whose samples were applied.
    pub applied: AtomicU64,
    /// Messages refused, by the wire code of the reason (`malformed_record`,
    /// `time_not_increasing`, `unsupported_media_type`…).
    pub refused: Mutex<BTreeMap<&'static str, u64>>,
    /// Messages of an axis deleted while its owner read them.
    pub unknown_axis: AtomicU64,
    /// Messages the axis already held (a redelivery): acknowledged, not applied again.
    pub duplicates: AtomicU64,
    /// Deliveries with a message missing before them (lost on the way): not applied, the
    /// subject read again from the last message applied.
    pub gaps: AtomicU64,
    /// By owned axis: messages of its subject not yet delivered to its consumer, as the
    /// last message delivered said (`num_pending`).
    pub lag: Mutex<BTreeMap<String, u64>>,
    /// Parameter documents published.
    pub params_published: AtomicU64,
    /// Leases taken (free, lapsed or this worker's own from before a restart).
    pub leases_acquired: AtomicU64,
    /// Leases taken from another worker whose lease had lapsed.
    pub takeovers: AtomicU64,
    /// Leases lost to another worker while held (a renewal refused).
    pub leases_lost: AtomicU64,
    /// Snapshots written into the cluster.
    pub snapshots_shared: AtomicU64,
    /// Messages taken out of the stream: covered by a snapshot in the cluster, or of an
    /// axis deleted.
    pub messages_purged: AtomicU64,
    /// Cluster snapshots this worker could not read as it took an axis over: the axis
    /// was restored as created and its subject replayed instead, from the oldest message
    /// the stream still holds.
    pub snapshots_unreadable: AtomicU64,
}

impl ClusterMetrics {
    /// Counts a message refused for `code`.
    pub fn refuse(&self, code: ErrorCode) {
        if let Ok(mut m) = self.refused.lock() {
            *m.entry(code.as_str()).or_default() += 1;
        }
    }
}

/// A worker's hold on the cluster.
pub struct Cluster {
    /// How it joined.
    pub config: ClusterConfig,
    /// The connection.
    pub client: async_nats::Client,
    /// JetStream on it.
    pub js: jetstream::Context,
    /// The axes bucket.
    pub axes: jetstream::kv::Store,
    /// The leases bucket.
    pub leases: jetstream::kv::Store,
    /// The snapshots bucket.
    pub snapshots: jetstream::kv::Store,
    /// The leases this worker holds, by axis (kept by [`lease::run`]).
    pub owned: RwLock<BTreeMap<String, Arc<lease::Held>>>,
    /// The replicas of the stream and the bucket.
    pub replicas: usize,
    /// Its counters.
    pub metrics: ClusterMetrics,
    /// The last parameters document each other worker published for its axes (kept by
    /// [`params::follow`]): what this worker answers for an axis it does not own.
    pub followed: Mutex<BTreeMap<String, params::Followed>>,
    tasks: Mutex<Vec<tokio::task::JoinHandle<()>>>,
}

/// A NATS failure as the API answers it: 503 `store_unavailable` (the cluster is where a
/// worker keeps its axes).
pub fn unavailable(what: &str, e: impl std::fmt::Display) -> ApiError {
    ApiError::new(
        ErrorCode::StoreUnavailable,
        format!("the cluster could not {what}: {e}"),
    )
}

/// Joins the cluster: connects, creates the stream and the buckets where absent, then
/// starts the axes watcher, the leases (each owned axis its own reader) and the parameter
/// publisher. A cluster that cannot be reached fails here, at start.
pub async fn start(st: Arc<AppState>, config: ClusterConfig) -> Result<Arc<Cluster>, String> {
    // A server still starting (a node recovering a large store opens its port late) is
    // waited for within `JETSTREAM_WAIT`; a refusal of who we are, or of its certificate,
    // is an error at once.
    let asked = std::time::Instant::now();
    let client = loop {
        let connected = config
            .auth
            .options()
            .name(format!("flexid worker {}", config.worker))
            .connection_timeout(Duration::from_secs(5))
            .connect(config.urls.as_slice())
            .await;
        use async_nats::ConnectErrorKind as K;
        match connected {
            Ok(c) => break c,
            Err(e)
                if matches!(e.kind(), K::Io | K::TimedOut | K::Dns)
                    && asked.elapsed() < JETSTREAM_WAIT =>
            {
                tracing::warn!(error = %e, "no NATS server answers yet; again in 1 s");
                tokio::time::sleep(Duration::from_secs(1)).await;
            }
            Err(e) => {
                return Err(format!(
                    "cannot reach NATS at {}: {e}",
                    redacted(&config.urls).join(",")
                ));
            }
        }
    };
    let js = jetstream::new(client.clone());
    // A cluster starting beside the worker answers JetStream requests once it has elected
    // its leaders: until then (within `JETSTREAM_WAIT` of the first try) the worker waits.
    let replicas = loop {
        let patient = asked.elapsed() < JETSTREAM_WAIT;
        match ensure_stream(&client, &js, patient).await {
            Ok(r) => break r,
            Err(NotReady(e)) if patient => {
                tracing::warn!(error = %e, "JetStream does not answer yet; again in 1 s");
                tokio::time::sleep(Duration::from_secs(1)).await;
            }
            Err(NotReady(e)) => {
                return Err(format!(
                    "{e} (is JetStream enabled? waited {} s)",
                    JETSTREAM_WAIT.as_secs()
                ));
            }
            Err(Fatal(e)) => return Err(e),
        }
    };
    let axes = ensure_bucket(
        &js,
        AXES_BUCKET,
        "flexid: the creation request of every axis, by id",
        replicas,
    )
    .await?;
    let leases = ensure_bucket(
        &js,
        LEASES_BUCKET,
        "flexid: which worker applies each axis, by id",
        replicas,
    )
    .await?;
    let snapshots = ensure_bucket(
        &js,
        SNAPSHOTS_BUCKET,
        "flexid: the owner's last snapshot of each axis, by id",
        replicas,
    )
    .await?;
    let cluster = Arc::new(Cluster {
        config,
        client,
        js,
        axes,
        leases,
        snapshots,
        owned: RwLock::new(BTreeMap::new()),
        replicas,
        metrics: ClusterMetrics::default(),
        followed: Mutex::new(BTreeMap::new()),
        tasks: Mutex::new(vec![]),
    });
    st.cluster
        .set(cluster.clone())
        .map_err(|_| "this service already has a cluster".to_string())?;
    // The axes first: the leases are those of the axes the bucket holds.
    let watcher = axes::watch(st.clone(), cluster.clone()).await?;
    let leases = tokio::spawn(lease::run(st.clone(), cluster.clone()));
    let publisher = tokio::spawn(params::publish_every_second(st.clone(), cluster.clone()));
    let follower = params::follow(st.clone(), cluster.clone()).await?;
    let reader = reads::serve(st.clone(), cluster.clone()).await?;
    if let Ok(mut t) = cluster.tasks.lock() {
        t.extend([watcher, leases, publisher, follower, reader]);
    }
    tracing::info!(
        worker = %cluster.config.worker,
        replicas,
        "joined the cluster"
    );
    Ok(cluster)
}

impl Cluster {
    /// Stops taking messages (at shutdown, once `closing` is set): the message being
    /// applied finishes and is acknowledged, the others stay in the stream, the leases are
    /// let go. Waits at most `grace`.
    pub async fn stop(&self, grace: Duration) {
        let tasks: Vec<_> = self
            .tasks
            .lock()
            .map(|mut t| t.drain(..).collect())
            .unwrap_or_default();
        let all = futures_util::future::join_all(tasks);
        let deadline = tokio::time::Instant::now() + grace;
        if tokio::time::timeout_at(deadline, all).await.is_err() {
            tracing::warn!("the cluster's tasks did not stop within the grace");
        }
        // A flush waits for a connection: with NATS gone it would wait for ever.
        match tokio::time::timeout_at(deadline, self.client.flush()).await {
            Ok(Ok(())) => {}
            Ok(Err(e)) => tracing::warn!(error = %e, "could not flush the NATS connection"),
            Err(_) => {
                tracing::warn!("the NATS connection not flushed within the grace (no server)")
            }
        }
    }

    /// The figures of `/metrics`.
    pub fn figures(&self, st: &AppState) -> Figures {
        let get = |a: &AtomicU64| a.load(Ordering::Relaxed);
        let m = &self.metrics;
        let owned: Vec<String> = self
            .owned
            .read()
            .map(|o| o.keys().cloned().collect())
            .unwrap_or_default();
        let lag: Vec<(String, u64)> = m
            .lag
            .lock()
            .map(|l| l.iter().map(|(k, v)| (k.clone(), *v)).collect())
            .unwrap_or_default();
        let axes: Vec<(String, u64)> = st
            .axes
            .read()
            .map(|a| {
                a.values()
                    .map(|x| (x.id.clone(), x.stream_seq.load(Ordering::Relaxed)))
                    .collect()
            })
            .unwrap_or_default();
        Figures {
            worker: self.config.worker.clone(),
            applied: get(&m.applied),
            refused: m
                .refused
                .lock()
                .map(|r| r.iter().map(|(k, v)| (*k, *v)).collect())
                .unwrap_or_default(),
            unknown_axis: get(&m.unknown_axis),
            duplicates: get(&m.duplicates),
            gaps: get(&m.gaps),
            pending: lag.iter().map(|(_, n)| n).sum(),
            params_published: get(&m.params_published),
            leases_acquired: get(&m.leases_acquired),
            takeovers: get(&m.takeovers),
            leases_lost: get(&m.leases_lost),
            snapshots_shared: get(&m.snapshots_shared),
            messages_purged: get(&m.messages_purged),
            snapshots_unreadable: get(&m.snapshots_unreadable),
            axes,
            owned,
            lag,
        }
    }
}

/// What `/metrics` shows of a worker.
#[derive(Debug, Clone, Default)]
pub struct Figures {
    /// The worker's name.
    pub worker: String,
    /// Messages applied.
    pub applied: u64,
    /// Messages refused, by reason.
    pub refused: Vec<(&'static str, u64)>,
    /// Messages of an axis deleted while read.
    pub unknown_axis: u64,
    /// Redelivered messages already applied.
    pub duplicates: u64,
    /// Deliveries after a missing one, read again in order.
    pub gaps: u64,
    /// The consumers' lag: messages of the owned axes not yet delivered.
    pub pending: u64,
    /// Parameter documents published.
    pub params_published: u64,
    /// Leases taken.
    pub leases_acquired: u64,
    /// Leases taken from another worker.
    pub takeovers: u64,
    /// Leases lost while held.
    pub leases_lost: u64,
    /// Snapshots written into the cluster.
    pub snapshots_shared: u64,
    /// Messages purged from the stream.
    pub messages_purged: u64,
    /// Cluster snapshots that could not be read (the axis replayed from the oldest message
    /// the stream still holds).
    pub snapshots_unreadable: u64,
    /// The axes this worker has, with the stream sequence each reached.
    pub axes: Vec<(String, u64)>,
    /// The axes whose lease it holds.
    pub owned: Vec<String>,
    /// By owned axis, its consumer's lag (messages not yet delivered).
    pub lag: Vec<(String, u64)>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_id_is_a_subject_when_no_token_is_empty() {
        assert!(subject_safe("x1"));
        assert!(subject_safe("machine-3.x"));
        for bad in [".x", "x.", "a..b", ""] {
            assert!(!subject_safe(bad), "{bad}");
        }
    }
}
