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
//! Not yet: forwarding the event stream and the WebSocket, rebalancing (a worker with more
//! axes keeps them), `.creds` files, the stream's retention (it keeps every message).
//!
//! Architecture invariant: only this module knows NATS; what crosses the wire is in
//! [`wire`]. The axis's pipeline is locked only inside blocking tasks, as everywhere in
//! the service.

pub mod axes;
pub mod ingest;
pub mod lease;
pub mod params;
pub mod reads;
pub mod wire;

use super::AppState;
use super::error::{ApiError, ErrorCode};
use async_nats::jetstream;
use std::collections::BTreeMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, RwLock};
use std::time::Duration;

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

/// How a worker joins the cluster.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ClusterConfig {
    /// The NATS servers (`nats://host:port`, `tls://…`), any of the cluster's.
    pub urls: Vec<String>,
    /// The worker's name, in the leases it holds. A worker restarted with the same name
    /// takes its leases back at once; two workers running with one name would share them.
    pub worker: String,
    /// How it proves who it is to the servers, and how it checks theirs.
    pub auth: NatsAuth,
}

/// A worker's NATS credentials and TLS files (`flexid serve --nats-token`, …). Its
/// `Debug` names which are set, never a secret.
#[derive(Clone, Default, PartialEq, Eq)]
pub struct NatsAuth {
    /// A token (`authorization { token: … }` on the servers).
    pub token: Option<String>,
    /// A user and password.
    pub user_password: Option<(String, String)>,
    /// A PEM file of the certificate authorities the servers' certificates are checked
    /// against (TLS then required; a `tls://` URL without it checks against the system's
    /// roots).
    pub ca_file: Option<std::path::PathBuf>,
    /// A PEM certificate and key of this worker, for servers that verify their clients.
    pub client_cert: Option<(std::path::PathBuf, std::path::PathBuf)>,
}

impl std::fmt::Debug for NatsAuth {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("NatsAuth")
            .field("token", &self.token.as_ref().map(|_| "…"))
            .field("user", &self.user_password.as_ref().map(|(u, _)| u))
            .field("ca_file", &self.ca_file)
            .field("client_cert", &self.client_cert.as_ref().map(|(c, _)| c))
            .finish()
    }
}

impl NatsAuth {
    /// The options of a connection with these credentials.
    fn options(&self) -> async_nats::ConnectOptions {
        let mut o = async_nats::ConnectOptions::new();
        if let Some(t) = &self.token {
            o = o.token(t.clone());
        }
        if let Some((u, p)) = &self.user_password {
            o = o.user_and_password(u.clone(), p.clone());
        }
        if let Some(ca) = &self.ca_file {
            o = o.add_root_certificates(ca.clone()).require_tls(true);
        }
        if let Some((cert, key)) = &self.client_cert {
            o = o
                .add_client_certificate(cert.clone(), key.clone())
                .require_tls(true);
        }
        o
    }
}

impl ClusterConfig {
    /// `--nats a,b,c` and `--worker NAME`, checked.
    pub fn new(urls: &str, worker: &str) -> Result<Self, String> {
        let urls: Vec<String> = urls
            .split(',')
            .map(str::trim)
            .filter(|u| !u.is_empty())
            .map(String::from)
            .collect();
        if urls.is_empty() {
            return Err("--nats: give at least one URL, e.g. nats://127.0.0.1:4222".into());
        }
        if !(1..=32).contains(&worker.len())
            || !worker
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
        {
            return Err(format!(
                "--worker '{worker}': 1 to 32 characters from A-Z a-z 0-9 - _"
            ));
        }
        Ok(Self {
            urls,
            worker: worker.to_string(),
            auth: NatsAuth::default(),
        })
    }
}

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
    /// Cluster snapshots this worker could not read as it took an axis over: the axis
    /// was restored as created and its whole subject replayed instead.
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
    /// Cluster snapshots that could not be read (the axis replayed from its creation).
    pub snapshots_unreadable: u64,
    /// The axes this worker has, with the stream sequence each reached.
    pub axes: Vec<(String, u64)>,
    /// The axes whose lease it holds.
    pub owned: Vec<String>,
    /// By owned axis, its consumer's lag (messages not yet delivered).
    pub lag: Vec<(String, u64)>,
}

/// Whether a JetStream error is "not found" (stream 10059, consumer 10014).
fn not_found(e: &jetstream::Error) -> bool {
    matches!(e.code(), 10059 | 10014) || e.code() == 404
}

/// The servers of the cluster the client is connected to, as its INFO says (the client
/// URLs of every server of the cluster; a lone server has no cluster).
fn cluster_size(info: &async_nats::ServerInfo) -> usize {
    if info.cluster.is_none() {
        return 1;
    }
    let mut urls: Vec<&str> = info.connect_urls.iter().map(String::as_str).collect();
    urls.sort_unstable();
    urls.dedup();
    urls.len().max(1)
}

/// JetStream's "insufficient resources" (10023) and "replicas > 1 not supported in
/// non-clustered mode" (10074): fewer servers than replicas asked for.
fn too_few_servers(e: &jetstream::Error) -> bool {
    matches!(e.code(), 10023 | 10074)
}

/// The URLs without the user and password some carry (`nats://user:pass@host`).
fn redacted(urls: &[String]) -> Vec<String> {
    urls.iter()
        .map(|u| match (u.find("://"), u.rfind('@')) {
            (Some(i), Some(j)) if j > i => format!("{}://…@{}", &u[..i], &u[j + 1..]),
            _ => u.clone(),
        })
        .collect()
}

/// How long a worker waits at start for a NATS server and for JetStream to answer.
const JETSTREAM_WAIT: Duration = Duration::from_secs(60);

/// Why the samples stream could not be had: JetStream did not answer (yet), or it said no.
enum StreamSetup {
    NotReady(String),
    Fatal(String),
}
use StreamSetup::{Fatal, NotReady};

/// The samples stream, created where absent with `min(3, cluster size)` replicas; fewer
/// where the cluster cannot hold them, unless `patient` (its servers may still be
/// joining: not ready yet).
async fn ensure_stream(
    client: &async_nats::Client,
    js: &jetstream::Context,
    patient: bool,
) -> Result<usize, StreamSetup> {
    use jetstream::context::{CreateStreamErrorKind, GetStreamErrorKind};
    let subject = format!("{SAMPLES_PREFIX}>");
    match js.get_stream(STREAM).await {
        Ok(mut s) => {
            let info = s
                .info()
                .await
                .map_err(|e| NotReady(format!("stream {STREAM}: {e}")))?;
            if !info.config.subjects.contains(&subject) {
                return Err(Fatal(format!(
                    "the stream {STREAM} exists without the subjects {subject} (it has {:?}); \
                     fix or delete it",
                    info.config.subjects
                )));
            }
            return Ok(info.config.num_replicas);
        }
        Err(e) => match e.kind() {
            GetStreamErrorKind::JetStream(j) if not_found(&j) => {}
            _ => return Err(NotReady(format!("stream {STREAM}: {e}"))),
        },
    }
    let size = cluster_size(&client.server_info());
    let mut replicas = size.min(3);
    loop {
        let config = jetstream::stream::Config {
            name: STREAM.to_string(),
            subjects: vec![subject.clone()],
            storage: jetstream::stream::StorageType::File,
            num_replicas: replicas,
            description: Some("flexid: the samples of every axis".into()),
            ..Default::default()
        };
        match js.create_stream(config).await {
            Ok(_) => {
                tracing::info!(
                    stream = STREAM,
                    replicas,
                    cluster_size = size,
                    "stream created"
                );
                return Ok(replicas);
            }
            Err(e) => match e.kind() {
                // Created meanwhile by another worker.
                CreateStreamErrorKind::JetStream(j) if j.code() == 10058 => {
                    let mut s = js
                        .get_stream(STREAM)
                        .await
                        .map_err(|e| NotReady(format!("stream {STREAM}: {e}")))?;
                    let info = s
                        .info()
                        .await
                        .map_err(|e| NotReady(format!("stream {STREAM}: {e}")))?;
                    return Ok(info.config.num_replicas);
                }
                CreateStreamErrorKind::JetStream(j) if too_few_servers(&j) && patient => {
                    return Err(NotReady(format!(
                        "the cluster cannot hold {replicas} replicas of {STREAM} yet: {e}"
                    )));
                }
                CreateStreamErrorKind::JetStream(j) if too_few_servers(&j) && replicas > 1 => {
                    tracing::warn!(replicas, error = %e, "the cluster cannot hold this many replicas; one fewer");
                    replicas -= 1;
                }
                _ => return Err(Fatal(format!("cannot create the stream {STREAM}: {e}"))),
            },
        }
    }
}

/// A KV bucket, created if absent. Its stream is made here as the client's
/// `create_key_value` would (`KV_<bucket>` on `$KV.<bucket>.>`, rollups, direct gets, one
/// value per key): that call first asks for the account's limits, whose answer from a
/// 2.9 server (Debian's) the client cannot read.
async fn ensure_bucket(
    js: &jetstream::Context,
    bucket: &str,
    description: &str,
    replicas: usize,
) -> Result<jetstream::kv::Store, String> {
    if let Ok(kv) = js.get_key_value(bucket).await {
        return Ok(kv);
    }
    let created = js
        .create_stream(jetstream::stream::Config {
            name: format!("KV_{bucket}"),
            description: Some(description.into()),
            subjects: vec![format!("$KV.{bucket}.>")],
            max_messages_per_subject: 1,
            storage: jetstream::stream::StorageType::File,
            allow_rollup: true,
            deny_delete: true,
            allow_direct: true,
            discard: jetstream::stream::DiscardPolicy::New,
            num_replicas: replicas,
            ..Default::default()
        })
        .await;
    if let Err(e) = created {
        // Created meanwhile by another worker?
        tracing::debug!(error = %e, "bucket stream not created; reading it");
    }
    js.get_key_value(bucket)
        .await
        .map_err(|e| format!("cannot create the KV bucket {bucket}: {e}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_config_needs_a_url_and_a_plain_worker_name() {
        let c = ClusterConfig::new("nats://a:1, nats://b:2,", "w-1").unwrap();
        assert_eq!(c.urls, ["nats://a:1", "nats://b:2"]);
        assert_eq!(c.worker, "w-1");
        assert!(ClusterConfig::new(" , ", "w").is_err());
        assert!(ClusterConfig::new("nats://a:1", "a.b").is_err());
        assert!(ClusterConfig::new("nats://a:1", "").is_err());
    }

    #[test]
    fn a_url_s_user_and_password_are_not_repeated() {
        let urls = [
            "nats://alice:s3cret@10.0.0.1:4222".to_string(),
            "tls://10.0.0.2:4222".to_string(),
        ];
        assert_eq!(
            redacted(&urls),
            ["nats://…@10.0.0.1:4222", "tls://10.0.0.2:4222"]
        );
    }

    #[test]
    fn an_id_is_a_subject_when_no_token_is_empty() {
        assert!(subject_safe("x1"));
        assert!(subject_safe("machine-3.x"));
        for bad in [".x", "x.", "a..b", ""] {
            assert!(!subject_safe(bad), "{bad}");
        }
    }
}
