//! Reads of an axis another worker owns, answered by that worker: a worker asked
//! `GET /v1/axes/{id}` or one of its reads in [`FORWARDED`] for an axis it does not own
//! forwards the request over NATS (request–reply on `flexid.reads.<owner>`) and answers
//! with the owner's response, naming it in `X-Flexid-Answered-By`. The owner is the worker
//! whose parameters document on `flexid.params.<axis>` arrived last ([`super::params`],
//! at most [`OWNER_FRESH`] old). With no owner known, or none answering within
//! [`FORWARD_TIMEOUT`] (dead, partitioned, or no longer the owner), the worker answers from
//! its own copy and says so in `X-Flexid-Stale`. `…/parameters` is answered from the
//! followed document itself; the event stream is relayed ([`super::events`], from pages
//! this module answers); the WebSocket is not forwarded.
//!
//! The asking worker checks the token (the middleware runs behind authentication); the
//! owner answers what arrives on its subject without one: access to the NATS cluster is
//! the trust boundary between workers, as it is for the samples and the buckets.

use super::Cluster;
use crate::service::AppState;
use crate::service::routes::{axes, reads};
use axum::body::Bytes;
use axum::extract::{Path, Query, Request, State};
use axum::http::{HeaderName, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use std::collections::HashMap;
use std::sync::Arc;
use std::time::Duration;

/// The subject prefix a worker takes forwarded reads on (`flexid.reads.<worker>`).
pub const READS_PREFIX: &str = "flexid.reads.";
/// How long a worker waits for the owner's answer before it answers itself.
pub const FORWARD_TIMEOUT: Duration = Duration::from_secs(2);
/// How recent the owner's last parameters document must be for it to count as the owner.
pub const OWNER_FRESH: Duration = Duration::from_secs(5);
/// The reads forwarded: what follows `/v1/axes/{id}` in their path.
pub const FORWARDED: [&str; 6] = [
    "",
    "/estimates",
    "/history",
    "/observer",
    "/drift",
    "/sensitivity",
];
/// The header carrying the owner's HTTP status in a reply.
const STATUS_HEADER: &str = "X-Flexid-Status";
/// The largest answer forwarded [bytes] (a history page is some hundreds of KB).
const MAX_ANSWER_BYTES: usize = 8 << 20;

/// The axis and the read of a path this module forwards.
fn forwarded(path: &str) -> Option<(&str, &'static str)> {
    let rest = path.strip_prefix("/v1/axes/")?;
    let (id, read) = rest.split_once('/').map_or((rest, ""), |(i, r)| (i, r));
    if id.is_empty() {
        return None;
    }
    let read = FORWARDED
        .into_iter()
        .find(|f| f.strip_prefix('/').unwrap_or(f) == read)?;
    Some((id, read))
}

/// Whether this worker answers for axis `id` itself: it holds the lease and has restored
/// the axis and caught up with its subject.
pub fn owns(cluster: &Cluster, id: &str) -> bool {
    cluster
        .owned
        .read()
        .map(|o| o.get(id).is_some_and(|h| h.serves()))
        .unwrap_or(false)
}

/// The worker that owns axis `id` as far as this one has heard, when not itself.
pub(super) fn owner_of(cluster: &Cluster, id: &str) -> Option<String> {
    let followed = cluster.followed.lock().ok()?;
    let f = followed.get(id)?;
    (f.at.elapsed() < OWNER_FRESH && f.worker != cluster.config.worker).then(|| f.worker.clone())
}

/// The middleware (behind authentication): a forwarded read of an axis another worker
/// owns is answered by that worker; everything else passes.
pub async fn forward(
    State(st): State<Arc<AppState>>,
    req: Request,
    next: axum::middleware::Next,
) -> Response {
    let Some(cluster) = st.cluster.get() else {
        return next.run(req).await;
    };
    let target = req.uri().path_and_query().map(|p| p.as_str().to_string());
    let read = (req.method() == axum::http::Method::GET)
        .then(|| forwarded(req.uri().path()))
        .flatten()
        .map(|(id, _)| id.to_string());
    let (Some(id), Some(target)) = (read, target) else {
        return next.run(req).await;
    };
    if owns(cluster, &id) {
        return next.run(req).await;
    }
    let stale = match owner_of(cluster, &id) {
        Some(owner) => match ask(cluster, &owner, &target).await {
            Ok(answer) => return answer,
            Err(why) => format!("owner {owner} did not answer ({why}): this worker's own copy"),
        },
        None => "no owner heard of: this worker's own copy".to_string(),
    };
    let mut response = next.run(req).await;
    if let Ok(v) = HeaderValue::from_str(&stale) {
        response
            .headers_mut()
            .insert(HeaderName::from_static("x-flexid-stale"), v);
    }
    response
}

/// The owner's reply to `target`: its status, content type and body; an error when it
/// does not answer in time or no longer owns the axis.
async fn reply(
    cluster: &Cluster,
    owner: &str,
    target: &str,
) -> Result<(StatusCode, String, Bytes), String> {
    let request = cluster.client.request(
        format!("{READS_PREFIX}{owner}"),
        Bytes::copy_from_slice(target.as_bytes()),
    );
    let reply = tokio::time::timeout(FORWARD_TIMEOUT, request)
        .await
        .map_err(|_| format!("no answer within {} s", FORWARD_TIMEOUT.as_secs()))?
        .map_err(|e| e.to_string())?;
    let headers = reply.headers.as_ref();
    let get = |name: &str| headers.and_then(|h| h.get(name)).map(|v| v.as_str());
    let status = get(STATUS_HEADER)
        .and_then(|s| s.parse::<u16>().ok())
        .and_then(|s| StatusCode::from_u16(s).ok())
        .ok_or("a reply without a status")?;
    if status == StatusCode::MISDIRECTED_REQUEST {
        return Err("it no longer owns the axis".into());
    }
    let content_type = get("Content-Type")
        .unwrap_or("application/json")
        .to_string();
    Ok((status, content_type, reply.payload))
}

/// The body of the owner's successful answer to `target` (the events relay's pages).
pub(super) async fn request(cluster: &Cluster, owner: &str, target: &str) -> Result<Bytes, String> {
    match reply(cluster, owner, target).await? {
        (StatusCode::OK, _, body) => Ok(body),
        (status, _, _) => Err(format!("answered {status}")),
    }
}

/// The owner's answer to `target`, as a response naming it.
async fn ask(cluster: &Cluster, owner: &str, target: &str) -> Result<Response, String> {
    let (status, content_type, payload) = reply(cluster, owner, target).await?;
    Ok((
        status,
        [
            (header::CONTENT_TYPE, content_type),
            (
                HeaderName::from_static("x-flexid-answered-by"),
                owner.to_string(),
            ),
        ],
        payload,
    )
        .into_response())
}

/// Answers the reads forwarded to this worker until the service closes.
pub async fn serve(
    st: Arc<AppState>,
    cluster: Arc<Cluster>,
) -> Result<tokio::task::JoinHandle<()>, String> {
    let subject = format!("{READS_PREFIX}{}", cluster.config.worker);
    let mut sub = cluster
        .client
        .subscribe(subject.clone())
        .await
        .map_err(|e| format!("cannot take reads on {subject}: {e}"))?;
    let mut closing = st.closing.subscribe();
    Ok(tokio::spawn(async move {
        while let Some(msg) = super::next_or_closed(&mut sub, &mut closing).await {
            let Some(reply) = msg.reply.clone() else {
                continue;
            };
            let (st, cluster) = (st.clone(), cluster.clone());
            tokio::spawn(async move {
                let target = String::from_utf8_lossy(&msg.payload).into_owned();
                let (mut status, content_type, mut body) = answer(&st, &cluster, &target).await;
                // An answer NATS cannot carry (its payload limit, 1 MiB by default): the
                // asker answers from its own copy at once instead of waiting out the timeout.
                let room = cluster
                    .client
                    .server_info()
                    .max_payload
                    .saturating_sub(1024);
                if body.len() > room {
                    (status, body) = (StatusCode::MISDIRECTED_REQUEST.as_u16(), Bytes::new());
                }
                let mut headers = async_nats::HeaderMap::new();
                headers.insert(STATUS_HEADER, status.to_string().as_str());
                headers.insert("Content-Type", content_type.as_str());
                if let Err(e) = cluster
                    .client
                    .publish_with_headers(reply, headers, body)
                    .await
                {
                    tracing::warn!(target = %target, error = %e, "a forwarded read not answered");
                }
            });
        }
    }))
}

/// This worker's answer to a forwarded `target` (path and query): the read's own handler,
/// or 421 when the axis is not this worker's (the asker answers itself).
async fn answer(st: &Arc<AppState>, cluster: &Cluster, target: &str) -> (u16, String, Bytes) {
    use crate::service::error::ApiError;
    let response = match target.parse::<axum::http::Uri>() {
        Err(e) => {
            ApiError::bad_request(format!("forwarded target '{target}': {e}")).into_response()
        }
        Ok(uri) if super::events::page_axis(uri.path()).is_some() => events_page(st, cluster, &uri),
        Ok(uri) => match forwarded(uri.path()) {
            None => {
                ApiError::not_found(format!("no forwarded read {}", uri.path())).into_response()
            }
            // Internal: the asker answers from its own copy.
            Some((id, _)) if !owns(cluster, id) => (
                StatusCode::MISDIRECTED_REQUEST,
                format!(
                    "axis '{id}' is not owned by worker {}",
                    cluster.config.worker
                ),
            )
                .into_response(),
            Some((id, read)) => {
                let (s, p) = (State(st.clone()), Path(id.to_string()));
                match Query::<HashMap<String, String>>::try_from_uri(&uri).map(|q| q.0) {
                    Err(e) => ApiError::bad_request(format!("query: {e}")).into_response(),
                    Ok(query) => match read {
                        "" => axes::get_axis(s, p).await.into_response(),
                        "/estimates" => reads::get_estimates(s, p, Query(query))
                            .await
                            .into_response(),
                        "/history" => reads::get_history(s, p, Query(query)).await.into_response(),
                        "/observer" => reads::get_observer(s, p).await.into_response(),
                        "/drift" => reads::get_drift(s, p, Query(query)).await.into_response(),
                        _ => reads::get_sensitivity(s, p).await.into_response(),
                    },
                }
            }
        },
    };
    let status = response.status().as_u16();
    let content_type = response
        .headers()
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .unwrap_or("application/json")
        .to_string();
    match axum::body::to_bytes(response.into_body(), MAX_ANSWER_BYTES).await {
        Ok(body) => (status, content_type, body),
        // Too large to forward: the asker answers itself.
        Err(_) => (
            StatusCode::MISDIRECTED_REQUEST.as_u16(),
            content_type,
            Bytes::new(),
        ),
    }
}

/// The owner's answer to a relay's `/v1/axes/{id}/events?since=N` ([`super::events`]).
fn events_page(st: &Arc<AppState>, cluster: &Cluster, uri: &axum::http::Uri) -> Response {
    use crate::service::error::ApiError;
    let id = super::events::page_axis(uri.path()).unwrap_or_default();
    if !owns(cluster, id) {
        return StatusCode::MISDIRECTED_REQUEST.into_response();
    }
    let Some(axis) = st.axis(id) else {
        return ApiError::no_axis(id).into_response();
    };
    let query = Query::<HashMap<String, String>>::try_from_uri(uri).map(|q| q.0);
    let since = match query.as_ref().map(|q| q.get("since")) {
        Ok(None) => None,
        Ok(Some(n)) => match n.parse::<u64>() {
            Ok(n) => Some(n),
            Err(e) => return ApiError::bad_request(format!("since: {e}")).into_response(),
        },
        Err(e) => return ApiError::bad_request(format!("query: {e}")).into_response(),
    };
    axum::Json(super::events::page(&axis, since)).into_response()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_forwarded_reads_are_told_from_the_others() {
        assert_eq!(forwarded("/v1/axes/x"), Some(("x", "")));
        assert_eq!(forwarded("/v1/axes/x/estimates"), Some(("x", "/estimates")));
        assert_eq!(
            forwarded("/v1/axes/x/sensitivity"),
            Some(("x", "/sensitivity"))
        );
        assert_eq!(forwarded("/v1/axes/x/parameters"), None);
        assert_eq!(forwarded("/v1/axes/x/samples"), None);
        assert_eq!(forwarded("/v1/axes/x/events"), None);
        assert_eq!(forwarded("/v1/axes/x/estimates/more"), None);
        assert_eq!(forwarded("/v1/axes/"), None);
        assert_eq!(forwarded("/v1/axes"), None);
        assert_eq!(forwarded("/healthz"), None);
    }
}
