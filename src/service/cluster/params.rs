//! The parameters on `flexid.params.<axis>`: the body of `GET /v1/axes/{id}/parameters`,
//! once a second for every axis this worker owns and after every message that swapped the
//! observer.

use super::{Cluster, PARAMS_PREFIX};
use crate::service::{AppState, Axis};
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Duration;

/// Publishes the parameters of `axis` (its pipeline read on a blocking thread).
pub async fn publish(cluster: &Cluster, axis: &Arc<Axis>) {
    let a = axis.clone();
    let doc = crate::service::routes::blocking(move || a.parameters()).await;
    let body = match doc
        .and_then(|d| serde_json::to_vec(&d).map_err(crate::service::error::ApiError::internal))
    {
        Ok(b) => b,
        Err(e) => {
            tracing::warn!(axis = %axis.id, error = %e.detail, "parameters not published");
            return;
        }
    };
    let subject = format!("{PARAMS_PREFIX}{}", axis.id);
    match cluster.client.publish(subject, body.into()).await {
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
            .map(|o| o.keys().cloned().collect())
            .unwrap_or_default();
        let axes: Vec<Arc<Axis>> = owned.iter().filter_map(|id| st.axis(id)).collect();
        for axis in axes {
            publish(&cluster, &axis).await;
        }
    }
}
