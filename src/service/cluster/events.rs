//! The event stream of an axis another worker owns: `GET /v1/axes/{id}/events` on a worker
//! that does not own the axis relays the owner's. Every [`POLL`] it asks the owner, over the
//! same request–reply as the forwarded reads ([`super::reads`], the internal target
//! `/v1/axes/{id}/events?since=N`), for the events after the last it relayed, and every
//! [`PARAMETERS_EVERY`] polls it sends the owner's last parameters document as the
//! `parameters` event. The owner is the one whose parameters arrived last; when another
//! worker answers than before (a takeover: its events are numbered by its own pipeline),
//! the relay goes on from the new owner's latest event. A relay that starts before this
//! worker has heard of any owner (it has just started; owners publish once a second)
//! begins with every event the owner keeps, so that nothing of its first second is lost.
//! Event ids are the owner's: a pipeline restored at a takeover numbers its events anew,
//! so across a change of owner neither the relay nor a client's `Last-Event-ID` is exact
//! (what the new owner emitted before the relay heard of it is not relayed). Once this worker owns the axis
//! itself the stream ends, and a client that connects again (as an `EventSource` does)
//! reads this worker's own.

use super::Cluster;
use super::wire::{EventEntry, EventsPage};
use crate::service::Axis;
use crate::service::wire::EventWire;
use axum::response::sse::Event as Sse;
use std::sync::Arc;

/// At most this many events a page (some 300 bytes each: well within a NATS payload);
/// the rest come with the next.
const MAX_PAGE: usize = 256;
/// How often the owner is asked.
pub const POLL: std::time::Duration = std::time::Duration::from_millis(200);
/// Polls between two `parameters` events.
pub const PARAMETERS_EVERY: u32 = 5;

/// The axis of an events page's target path (`/v1/axes/{id}/events`).
pub(super) fn page_axis(path: &str) -> Option<&str> {
    let id = path.strip_prefix("/v1/axes/")?.strip_suffix("/events")?;
    (!id.is_empty() && !id.contains('/')).then_some(id)
}

/// The owner's side: the events of `axis` from sequence `since` on (`None`: none, only
/// where to ask from next). While a batch is being applied the page is empty and `next`
/// stays, as for the owner's own event stream.
pub(super) fn page(axis: &Axis, since: Option<u64>) -> EventsPage {
    let Some(from) = since else {
        return EventsPage {
            events: vec![],
            next: axis.published_events(),
        };
    };
    let (mut events, mut next) = axis.events_from(from);
    if events.len() > MAX_PAGE {
        events.truncate(MAX_PAGE);
        next = events[MAX_PAGE - 1].0 + 1;
    }
    let events = events
        .iter()
        .filter_map(|(seq, e)| {
            let e = EventWire::from(e);
            Some(EventEntry {
                id: seq + 1,
                event: e.name().to_string(),
                data: serde_json::to_string(&e).ok()?,
            })
        })
        .collect();
    EventsPage { events, next }
}

/// What the relay keeps between two polls.
struct Relay {
    cluster: Arc<Cluster>,
    id: String,
    /// The owner last answering, and the sequence to ask it from.
    from: Option<(String, u64)>,
    /// `Last-Event-ID`, for the first page.
    resume: Option<u64>,
    /// Whether an owner was heard of as the client connected.
    owner_known: bool,
    ticks: u32,
    queue: Vec<Sse>,
    closing: tokio::sync::watch::Receiver<bool>,
}

/// The relayed event stream of axis `id`, which another worker owns; `resume`: the
/// client's `Last-Event-ID` (the owner's numbering).
pub fn relay(
    cluster: Arc<Cluster>,
    id: String,
    resume: Option<u64>,
    closing: tokio::sync::watch::Receiver<bool>,
) -> impl futures_util::Stream<Item = Result<Sse, std::convert::Infallible>> {
    let owner_known = super::reads::owner_of(&cluster, &id).is_some();
    let relay = Relay {
        owner_known,
        cluster,
        id,
        from: None,
        resume,
        ticks: 0,
        queue: vec![],
        closing,
    };
    futures_util::stream::unfold(relay, |mut r| async move {
        loop {
            if let Some(e) = r.queue.pop() {
                return Some((Ok(e), r));
            }
            tokio::select! {
                _ = tokio::time::sleep(POLL) => {}
                _ = r.closing.changed() => return None,
            }
            if *r.closing.borrow() || super::reads::owns(&r.cluster, &r.id) {
                return None;
            }
            r.ticks += 1;
            if r.ticks % PARAMETERS_EVERY == 0
                && let Some(f) = super::params::answer_for(&r.cluster, &r.id)
            {
                let data = String::from_utf8_lossy(&f.body).into_owned();
                r.queue.push(Sse::default().event("parameters").data(data));
            }
            let Some(owner) = super::reads::owner_of(&r.cluster, &r.id) else {
                continue;
            };
            let since = match &r.from {
                Some((o, n)) if *o == owner => Some(*n),
                // A new owner (or the first): from the client's last event, once; else
                // from the owner's latest, but where no owner was heard of as the client
                // connected (a worker just started, an axis just taken), from the first
                // event the owner keeps: what happened meanwhile is not lost.
                _ => r
                    .resume
                    .or((r.from.is_none() && !r.owner_known).then_some(0)),
            };
            let target = match since {
                Some(n) => format!("/v1/axes/{}/events?since={n}", r.id),
                None => format!("/v1/axes/{}/events", r.id),
            };
            let Ok(body) = super::reads::request(&r.cluster, &owner, &target).await else {
                continue;
            };
            let Ok(page) = serde_json::from_slice::<EventsPage>(&body) else {
                continue;
            };
            // Popped from the end: queued newest first, they go out oldest first.
            for e in page.events.into_iter().rev() {
                r.queue.push(
                    Sse::default()
                        .event(e.event)
                        .id(e.id.to_string())
                        .data(e.data),
                );
            }
            // The client's `Last-Event-ID` served once a page has come (not at a request
            // that failed).
            r.resume = None;
            r.from = Some((owner, page.next));
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_events_page_is_told_by_its_path() {
        assert_eq!(page_axis("/v1/axes/x1/events"), Some("x1"));
        assert_eq!(page_axis("/v1/axes//events"), None);
        assert_eq!(page_axis("/v1/axes/x1/estimates"), None);
        assert_eq!(page_axis("/v1/axes/a/b/events"), None);
        assert_eq!(page_axis("/v1/axes/x1"), None);
    }
}
