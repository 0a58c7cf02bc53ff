//! The stream and the KV buckets a worker needs, made where absent, waiting for a cluster
//! that is still electing its leaders.

use super::{SAMPLES_PREFIX, STREAM};
use async_nats::jetstream;
use std::time::Duration;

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

/// How long a worker waits at start for a NATS server and for JetStream to answer.
pub(super) const JETSTREAM_WAIT: Duration = Duration::from_secs(60);

/// Why the samples stream could not be had: JetStream did not answer (yet), or it said no.
pub(super) enum StreamSetup {
    NotReady(String),
    Fatal(String),
}
use StreamSetup::{Fatal, NotReady};

/// The samples stream, created where absent with `min(3, cluster size)` replicas; fewer
/// where the cluster cannot hold them, unless `patient` (its servers may still be
/// joining: not ready yet).
pub(super) async fn ensure_stream(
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
pub(super) async fn ensure_bucket(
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
