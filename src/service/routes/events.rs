//! `GET /v1/axes/{id}/events`: Server-Sent Events.

use super::axis_or_404;
use crate::service::AppState;
use crate::service::error::ApiError;
use crate::service::wire::EventWire;
use axum::extract::{Path, State};
use axum::http::HeaderMap;
use axum::response::sse::{Event as Sse, KeepAlive};
use std::sync::Arc;

/// Polling period of the pipeline's events.
const POLL: std::time::Duration = std::time::Duration::from_millis(200);
/// Polls between two `parameters` events.
const PARAMETERS_EVERY: u32 = 5;

/// `swap`, `alarm` and `gap` as they happen, `parameters` once a second. A client that
/// reconnects with `Last-Event-ID` gets what it missed, as far as the axis still keeps it.
pub async fn get_events(
    State(st): State<Arc<AppState>>,
    Path(id): Path<String>,
    headers: HeaderMap,
) -> Result<
    axum::response::sse::Sse<
        impl futures_util::Stream<Item = Result<Sse, std::convert::Infallible>>,
    >,
    ApiError,
> {
    let axis = axis_or_404(&st, &id)?;
    let resume = headers
        .get("last-event-id")
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.parse::<u64>().ok());
    // An axis another worker owns: its events relayed from the owner's.
    if let Some(cluster) = st.cluster.get()
        && !crate::service::cluster::reads::owns(cluster, &id)
    {
        let relay = crate::service::cluster::events::relay(
            cluster.clone(),
            id,
            resume,
            st.closing.subscribe(),
        );
        return Ok(
            axum::response::sse::Sse::new(futures_util::future::Either::Left(relay))
                .keep_alive(KeepAlive::default()),
        );
    }
    // Wire ids are the sequence numbers plus one, so that `Last-Event-ID: n` asks for the
    // events numbered n and later, and `0` for everything kept (the first event is id 1).
    let from = resume.unwrap_or_else(|| axis.published_events());
    // A worker's stream of an axis it owns ends when it no longer does (the client, connecting
    // again, gets the relay).
    let cluster = st.cluster.get().cloned();
    let state = (
        axis,
        from,
        0u32,
        Vec::<Sse>::new(),
        st.closing.subscribe(),
        cluster,
    );
    let stream = futures_util::stream::unfold(
        state,
        |(axis, mut next, mut ticks, mut queue, mut closing, cluster)| async move {
            loop {
                if let Some(e) = queue.pop() {
                    return Some((Ok(e), (axis, next, ticks, queue, closing, cluster)));
                }
                // Ends when the service shuts down, so that graceful shutdown can finish.
                tokio::select! {
                    _ = tokio::time::sleep(POLL) => {}
                    _ = closing.changed() => return None,
                }
                if *closing.borrow()
                    || cluster
                        .as_ref()
                        .is_some_and(|c| !crate::service::cluster::reads::owns(c, &axis.id))
                {
                    return None;
                }
                ticks += 1;
                // The `parameters` event first, from the document the ingest side
                // published after its last chunk: no lock, never behind the applier. Queued
                // first, it goes out after this tick's other events (the queue is popped
                // from its end).
                if ticks % PARAMETERS_EVERY == 0
                    && let Ok(doc) = axis.parameters()
                    && let Ok(data) = serde_json::to_string(doc.as_ref())
                {
                    queue.push(Sse::default().event("parameters").data(data));
                }
                // The other events from the pipeline, without waiting on the runtime's
                // thread: while a batch is applied they come at a later tick.
                let (events, end) = axis.events_from(next);
                next = end;
                for (seq, e) in events.iter().rev() {
                    let e = EventWire::from(e);
                    if let Ok(data) = serde_json::to_string(&e) {
                        queue.push(
                            Sse::default()
                                .event(e.name())
                                .id((seq + 1).to_string())
                                .data(data),
                        );
                    }
                }
            }
        },
    );
    Ok(
        axum::response::sse::Sse::new(futures_util::future::Either::Right(stream))
            .keep_alive(KeepAlive::default()),
    )
}
