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
