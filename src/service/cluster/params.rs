//! The parameters on `flexid.params.<axis>`: the body of `GET /v1/axes/{id}/parameters`,
//! once a second for every axis this worker owns and after every message that swapped the
//! observer, with the publishing worker's name in the header [`WORKER_HEADER`]. Every
//! worker follows the subject ([`follow`]) and answers `GET …/parameters` for an axis
//! another worker owns with that worker's last document ([`answer_for`]): `samples` is
//! what the owner had applied when it published, at most about a second ago.

use super::{Cluster, PARAMS_PREFIX};
use crate::service::{AppState, Axis};
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

/// The header naming the worker that published a parameters document.
pub const WORKER_HEADER: &str = "X-Flexid-Worker";

/// A parameters document another worker published.
#[derive(Debug, Clone)]
pub struct Followed {
    /// The publishing worker.
    pub worker: String,
    /// The document (JSON, the `/parameters` body).
    pub body: axum::body::Bytes,
    /// When it arrived.
    pub at: Instant,
}

/// Publishes the parameters of `axis` (the document its ingest side published last).
pub async fn publish(cluster: &Cluster, axis: &Arc<Axis>) {
    let body = match axis.parameters().and_then(|d| {
        serde_json::to_vec(d.as_ref()).map_err(crate::service::error::ApiError::internal)
    }) {
        Ok(b) => b,
        Err(e) => {
            tracing::warn!(axis = %axis.id, error = %e.detail, "parameters not published");
            return;
        }
    };
    let subject = format!("{PARAMS_PREFIX}{}", axis.id);
    let mut headers = async_nats::HeaderMap::new();
    headers.insert(WORKER_HEADER, cluster.config.worker.as_str());
    match cluster
        .client
        .publish_with_headers(subject, headers, body.into())
        .await
    {
        Ok(()) => {
            cluster
                .metrics
                .params_published
                .fetch_add(1, Ordering::Relaxed);
        }
        Err(e) => tracing::warn!(axis = %axis.id, error = %e, "parameters not published"),
    }
}

/// Publishes every owned axis's parameters once a second until the service closes.
pub async fn publish_every_second(st: Arc<AppState>, cluster: Arc<Cluster>) {
    let mut closing = st.closing.subscribe();
    let mut tick = tokio::time::interval(Duration::from_secs(1));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    loop {
        tokio::select! {
            _ = super::closed(&mut closing) => return,
            _ = tick.tick() => {}
        }
        let owned: Vec<String> = cluster
            .owned
            .read()
            .map(|o| {
                o.iter()
                    .filter(|(_, h)| h.serves())
                    .map(|(id, _)| id.clone())
                    .collect()
            })
            .unwrap_or_default();
        let axes: Vec<Arc<Axis>> = owned.iter().filter_map(|id| st.axis(id)).collect();
        for axis in axes {
            publish(&cluster, &axis).await;
        }
    }
}

/// Keeps the last parameters document of every axis from the workers that publish them
/// (this worker's own left out) until the service closes.
pub async fn follow(
    st: Arc<AppState>,
    cluster: Arc<Cluster>,
) -> Result<tokio::task::JoinHandle<()>, String> {
    let mut sub = cluster
        .client
        .subscribe(format!("{PARAMS_PREFIX}>"))
        .await
        .map_err(|e| format!("cannot follow {PARAMS_PREFIX}>: {e}"))?;
    let me = cluster.config.worker.clone();
    let mut closing = st.closing.subscribe();
    Ok(tokio::spawn(async move {
        while let Some(msg) = super::next_or_closed(&mut sub, &mut closing).await {
            let Some(id) = msg.subject.as_str().strip_prefix(PARAMS_PREFIX) else {
                continue;
            };
            let worker = msg
                .headers
                .as_ref()
                .and_then(|h| h.get(WORKER_HEADER))
                .map(|v| v.as_str().to_string())
                .unwrap_or_default();
            if worker == me {
                continue;
            }
            if let Ok(mut f) = cluster.followed.lock() {
                f.insert(
                    id.to_string(),
                    Followed {
                        worker,
                        body: msg.payload.clone(),
                        at: Instant::now(),
                    },
                );
            }
        }
    }))
}

/// The entry of `GET /v1/axes` for axis `id`, `entry` this worker's own summary (as
/// JSON): where another worker owns the axis and has published lately ([`answer_for`]),
/// the samples applied, the identifier followed, its status and the health are that
/// worker's, from its last document; else the entry is left as it is.
pub fn summary_from_owner(cluster: &Cluster, id: &str, entry: &mut serde_json::Value) {
    let Some(f) = answer_for(cluster, id) else {
        return;
    };
    let Ok(doc) = serde_json::from_slice::<serde_json::Value>(&f.body) else {
        return;
    };
    for key in ["samples", "active", "health"] {
        if let Some(v) = doc.get(key) {
            entry[key] = v.clone();
        }
    }
    entry["status"] = doc["active"]
        .as_str()
        .and_then(|a| doc.get(a)?.get("status"))
        .cloned()
        .unwrap_or(serde_json::Value::Null);
}

/// The document to answer `GET …/parameters` of axis `id` with, when another worker owns
/// it and has published one; `None`: this worker answers from its own copy (it owns the
/// axis, or nothing was heard of it yet).
pub fn answer_for(cluster: &Cluster, id: &str) -> Option<Followed> {
    if super::reads::owns(cluster, id) {
        return None;
    }
    let followed = cluster.followed.lock().ok()?;
    // A document of a worker that has not published for a while (dead, cut off, no longer
    // the owner) is no answer: this worker's own copy, said to be stale.
    followed
        .get(id)
        .filter(|f| f.at.elapsed() < super::reads::OWNER_FRESH && f.worker != cluster.config.worker)
        .cloned()
}
