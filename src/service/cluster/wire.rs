//! What a worker writes into the cluster and reads back: the axes bucket's entries. (The
//! samples are the bodies of `POST …/samples`, the parameters the `/parameters` body.)

use crate::service::wire::CreateAxis;
use serde::{Deserialize, Serialize};

/// An entry of the axes bucket (key: the axis id): the creation request, and the stream
/// sequence the axis starts after (what was published before the axis existed is not its).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AxisEntry {
    /// The request of `POST /v1/axes`.
    pub axis: CreateAxis,
    /// The stream's last sequence when the axis was created.
    pub stream_seq: u64,
}

/// An entry of the leases bucket (key: the axis id): which worker applies the axis's
/// samples. The owner renews it (a compare-and-set on its revision) well within `ttl_ms`;
/// another worker takes it once it saw the same revision unchanged for `ttl_ms` on its
/// own clock (`expires_at_ms`, the owner's wall clock, is for people reading the bucket).
/// An empty `worker` is a lease let go.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct LeaseEntry {
    /// The owner's `--worker` name; empty: released.
    pub worker: String,
    /// How long the lease holds unrenewed [ms].
    pub ttl_ms: u64,
    /// The owner's wall clock at the renewal plus `ttl_ms` [ms since 1970].
    pub expires_at_ms: u64,
}

/// An entry of the snapshots bucket (key: the axis id): the owner's last snapshot, what
/// a worker taking the axis over restores before it replays the axis's subject from
/// `stream_seq + 1`. Written with a compare-and-set on the entry's revision, so that a
/// worker that lost the axis cannot overwrite what the new owner restored from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ClusterSnapshot {
    /// The worker that wrote it.
    pub worker: String,
    /// The stream sequence of the last message its samples include (the axis's creation
    /// sequence when `record` is absent).
    pub stream_seq: u64,
    /// Samples applied.
    pub samples: u64,
    /// Time of the last sample [s]; absent with `record`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub t: Option<f64>,
    /// What the store's snapshot keeps (`SnapshotRecord`); absent: the axis as created.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub record: Option<crate::service::store::SnapshotRecord>,
}

/// A page of an axis's events, as its owner answers a worker relaying them
/// ([`super::events`]): each with its SSE name, its id (the event's sequence + 1, as the
/// owner's own event stream numbers it) and its JSON.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EventsPage {
    /// The events, oldest first.
    pub events: Vec<EventEntry>,
    /// The sequence to ask from next.
    pub next: u64,
}

/// One event of an [`EventsPage`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EventEntry {
    /// Its SSE id.
    pub id: u64,
    /// Its SSE name (`swap`, `alarm`, `gap`).
    pub event: String,
    /// Its data (the `Event` schema, JSON).
    pub data: String,
}
