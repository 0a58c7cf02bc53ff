//! The service's errors: [`ApiError`] (a status and the JSON body `{error, detail, index?,
//! accepted?}` answered to a client, its code an [`ErrorCode`]), [`StoreError`] (the
//! store), [`ConfigError`] (settings refused at start) and [`ServiceError`] (what opening
//! the service or writing a snapshot can meet).
//!
//! About 450 lines of errors and 80 of their tests.

use crate::pipeline::Rejection;
use axum::Json;
use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
use serde::Serialize;

/// The stable, machine-readable code of an error, with its HTTP status. Its wire string
/// ([`ErrorCode::as_str`]) is a contract: it never changes for a variant.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum ErrorCode {
    /// 400: a request that makes no sense (bad field, bad header).
    BadRequest,
    /// 400: a body that is not what its content type says.
    MalformedBody,
    /// 400: one record of a body cannot be read (`index` names it).
    MalformedRecord,
    /// 401: the bearer token is missing or wrong.
    Unauthorized,
    /// 403: `--max-axes` reached.
    AxisLimit,
    /// 404: no such axis (or no such route).
    NotFound,
    /// 405: a route that does not take this method.
    MethodNotAllowed,
    /// 408: a streamed request or WebSocket lasted past `--max-stream-s`.
    StreamTooLong,
    /// 408: no byte for `--idle-timeout`.
    IdleTimeout,
    /// 408: a whole body (not a stream) took longer than `--max-body-s` to arrive.
    BodyTimeout,
    /// 409: the axis exists.
    Conflict,
    /// 409: samples posted over HTTP or a WebSocket to a worker of a cluster: they go
    /// through the stream (`flexid.samples.<axis>`), where the axis's one owner applies each
    /// once and a takeover replays them.
    UseTheStream,
    /// 410: the axis was deleted while this request used it; nothing of the request is
    /// kept.
    AxisDeleted,
    /// 409: the sensitivity needs more contiguous samples.
    NotEnoughData,
    /// 409: the sensitivity could not be computed.
    NotComputable,
    /// 413: a body over `--max-body-bytes`.
    BodyTooLarge,
    /// 413: more than `--max-records` in one request.
    TooManyRecords,
    /// 415: a content type the ingestion does not read.
    UnsupportedMediaType,
    /// 422: a value is NaN or infinite.
    NonFinite,
    /// 422: time does not increase.
    TimeNotIncreasing,
    /// 422: the time step is not a whole number of sample periods.
    PeriodMismatch,
    /// 422: a time too large for a double to resolve the period.
    TimeOutOfRange,
    /// 426: the WebSocket route without an upgrade.
    UpgradeRequired,
    /// 429: the axis's ingestion queue is full.
    Busy,
    /// 500: a fault of the service (logged, not detailed).
    Internal,
    /// 414: a request target longer than [`MAX_URI_BYTES`](super::api::MAX_URI_BYTES).
    UriTooLong,
    /// 431: request headers larger than [`MAX_HEADER_BYTES`](super::api::MAX_HEADER_BYTES).
    HeadersTooLarge,
    /// 503: the service is shutting down.
    ShuttingDown,
    /// 503: the store cannot be written now (read-only, locked); nothing of the request
    /// is kept.
    StoreUnavailable,
    /// 503: `--max-connections` connections are open, each with a request in flight.
    TooManyConnections,
    /// 507: the store is full (disk full, file-size limit); nothing of the request is
    /// kept.
    StoreFull,
}

impl ErrorCode {
    /// The code on the wire.
    pub fn as_str(self) -> &'static str {
        match self {
            ErrorCode::BadRequest => "bad_request",
            ErrorCode::MalformedBody => "malformed_body",
            ErrorCode::MalformedRecord => "malformed_record",
            ErrorCode::Unauthorized => "unauthorized",
            ErrorCode::AxisLimit => "axis_limit",
            ErrorCode::NotFound => "not_found",
            ErrorCode::MethodNotAllowed => "method_not_allowed",
            ErrorCode::StreamTooLong => "stream_too_long",
            ErrorCode::IdleTimeout => "idle_timeout",
            ErrorCode::Conflict => "conflict",
            ErrorCode::UseTheStream => "use_the_stream",
            ErrorCode::NotEnoughData => "not_enough_data",
            ErrorCode::NotComputable => "not_computable",
            ErrorCode::BodyTooLarge => "body_too_large",
            ErrorCode::TooManyRecords => "too_many_records",
            ErrorCode::UnsupportedMediaType => "unsupported_media_type",
            ErrorCode::NonFinite => "non_finite",
            ErrorCode::TimeNotIncreasing => "time_not_increasing",
            ErrorCode::PeriodMismatch => "period_mismatch",
            ErrorCode::TimeOutOfRange => "time_out_of_range",
            ErrorCode::UpgradeRequired => "upgrade_required",
            ErrorCode::Busy => "busy",
            ErrorCode::Internal => "internal",
            ErrorCode::UriTooLong => "uri_too_long",
            ErrorCode::HeadersTooLarge => "headers_too_large",
            ErrorCode::ShuttingDown => "shutting_down",
            ErrorCode::AxisDeleted => "axis_deleted",
            ErrorCode::BodyTimeout => "body_timeout",
            ErrorCode::TooManyConnections => "too_many_connections",
            ErrorCode::StoreUnavailable => "store_unavailable",
            ErrorCode::StoreFull => "store_full",
        }
    }

    /// Its HTTP status.
    pub fn status(self) -> StatusCode {
        match self {
            ErrorCode::BadRequest | ErrorCode::MalformedBody | ErrorCode::MalformedRecord => {
                StatusCode::BAD_REQUEST
            }
            ErrorCode::Unauthorized => StatusCode::UNAUTHORIZED,
            ErrorCode::AxisLimit => StatusCode::FORBIDDEN,
            ErrorCode::NotFound => StatusCode::NOT_FOUND,
            ErrorCode::MethodNotAllowed => StatusCode::METHOD_NOT_ALLOWED,
            ErrorCode::StreamTooLong | ErrorCode::IdleTimeout | ErrorCode::BodyTimeout => {
                StatusCode::REQUEST_TIMEOUT
            }
            ErrorCode::Conflict
            | ErrorCode::UseTheStream
            | ErrorCode::NotEnoughData
            | ErrorCode::NotComputable => StatusCode::CONFLICT,
            ErrorCode::BodyTooLarge | ErrorCode::TooManyRecords => StatusCode::PAYLOAD_TOO_LARGE,
            ErrorCode::UnsupportedMediaType => StatusCode::UNSUPPORTED_MEDIA_TYPE,
            ErrorCode::NonFinite
            | ErrorCode::TimeNotIncreasing
            | ErrorCode::PeriodMismatch
            | ErrorCode::TimeOutOfRange => StatusCode::UNPROCESSABLE_ENTITY,
            ErrorCode::UpgradeRequired => StatusCode::UPGRADE_REQUIRED,
            ErrorCode::UriTooLong => StatusCode::URI_TOO_LONG,
            ErrorCode::HeadersTooLarge => StatusCode::REQUEST_HEADER_FIELDS_TOO_LARGE,
            ErrorCode::Busy => StatusCode::TOO_MANY_REQUESTS,
            ErrorCode::Internal => StatusCode::INTERNAL_SERVER_ERROR,
            ErrorCode::ShuttingDown
            | ErrorCode::StoreUnavailable
            | ErrorCode::TooManyConnections => StatusCode::SERVICE_UNAVAILABLE,
            ErrorCode::AxisDeleted => StatusCode::GONE,
            ErrorCode::StoreFull => StatusCode::INSUFFICIENT_STORAGE,
        }
    }
}

impl ApiError {
    /// 409 `use_the_stream`: samples for axis `id` posted to a worker of a cluster
    /// (`flexid serve --nats`), which applies only what the stream delivers.
    pub fn use_the_stream(id: &str) -> Self {
        ApiError::new(
            ErrorCode::UseTheStream,
            format!(
                "this worker is part of a flexid cluster: publish samples for '{id}' to the \
                 NATS subject {}{id} (or the MQTT topic flexid/samples/{id}), the same \
                 bodies this route takes; the axis's owner applies each message once and a \
                 takeover replays them. Nothing of this request was applied",
                super::cluster::SAMPLES_PREFIX
            ),
        )
    }
}

impl From<&Rejection> for ErrorCode {
    fn from(r: &Rejection) -> Self {
        match r {
            Rejection::NonFinite { .. } => ErrorCode::NonFinite,
            Rejection::TimeNotIncreasing { .. } => ErrorCode::TimeNotIncreasing,
            Rejection::PeriodMismatch { .. } | Rejection::ForeignPeriod { .. } => {
                ErrorCode::PeriodMismatch
            }
            Rejection::TimeOutOfRange { .. } => ErrorCode::TimeOutOfRange,
        }
    }
}

impl std::fmt::Display for ErrorCode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

impl Serialize for ErrorCode {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.as_str())
    }
}

/// An error answered to a client. `error` is a stable machine-readable code, `detail` a
/// sentence for people, `index` the offending record of a batch.
#[derive(Debug, Clone, PartialEq, Serialize, thiserror::Error)]
#[error("{error}: {detail}")]
pub struct ApiError {
    /// HTTP status (always `error.status()`).
    #[serde(skip)]
    pub status: StatusCode,
    /// Stable code.
    pub error: ErrorCode,
    /// What went wrong, in words.
    pub detail: String,
    /// The offending record of a batch (0-based), when there is one.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub index: Option<usize>,
    /// Records applied before a stream stopped.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub accepted: Option<usize>,
}

impl ApiError {
    /// The longest `detail` [bytes].
    pub const MAX_DETAIL: usize = 512;

    /// A new error, with the status of its code. A detail longer than
    /// [`ApiError::MAX_DETAIL`] bytes (one that quotes the offending input, say) is cut
    /// there.
    pub fn new(code: ErrorCode, detail: impl Into<String>) -> Self {
        let mut detail = detail.into();
        if detail.len() > Self::MAX_DETAIL {
            let mut end = Self::MAX_DETAIL;
            while !detail.is_char_boundary(end) {
                end -= 1;
            }
            detail.truncate(end);
            detail.push_str("… (cut)");
        }
        Self {
            status: code.status(),
            error: code,
            detail,
            index: None,
            accepted: None,
        }
    }

    /// 400 `bad_request`.
    pub fn bad_request(detail: impl Into<String>) -> Self {
        Self::new(ErrorCode::BadRequest, detail)
    }

    /// 404 `not_found`.
    pub fn not_found(detail: impl Into<String>) -> Self {
        Self::new(ErrorCode::NotFound, detail)
    }

    /// 404 `not_found` for the axis `id`.
    pub fn no_axis(id: &str) -> Self {
        Self::not_found(format!("no axis '{id}'"))
    }

    /// 500 `internal`: the cause is logged, not returned.
    pub fn internal(cause: impl std::fmt::Display) -> Self {
        tracing::error!(%cause, "internal error");
        Self::new(ErrorCode::Internal, "internal error (logged)")
    }

    /// 422 for a record the pipeline refused. `offset` is the index, in the whole request,
    /// of the first record of the batch the pipeline saw; the error names the record by
    /// its index in the request, `accepted` says how many records were applied.
    pub fn rejected(r: &Rejection, offset: usize, accepted: Option<usize>) -> Self {
        let r = shifted(r, offset);
        let mut e = Self::new(ErrorCode::from(&r), r.to_string()).at(r.index());
        e.accepted = accepted;
        e
    }

    /// With the offending record.
    pub fn at(mut self, index: usize) -> Self {
        self.index = Some(index);
        self
    }
}

/// `r` with its record counted `offset` further (its index in a larger whole).
pub fn shifted(r: &Rejection, offset: usize) -> Rejection {
    let mut r = r.clone();
    match &mut r {
        Rejection::NonFinite { index, .. }
        | Rejection::TimeNotIncreasing { index, .. }
        | Rejection::PeriodMismatch { index, .. }
        | Rejection::ForeignPeriod { index, .. }
        | Rejection::TimeOutOfRange { index, .. } => *index += offset,
    }
    r
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        (self.status, Json(&self)).into_response()
    }
}

/// What the store can fail with.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum StoreError {
    /// SQLite refused.
    #[error("store: {0}")]
    Sqlite(#[from] rusqlite::Error),
    /// A thread panicked holding the connection.
    #[error("store: poisoned lock")]
    Poisoned,
    /// A record could not be written or read as JSON.
    #[error("store: record: {0}")]
    Record(#[from] serde_json::Error),
    /// A snapshot record of a version this build does not read.
    #[error("store: snapshot record version {0} is unknown")]
    UnknownVersion(u32),
    /// The axis has no row of the generation written for: it was deleted (and perhaps
    /// created again) meanwhile.
    #[error("store: axis '{0}' was deleted")]
    Gone(String),
    /// A zero-byte file where a store was expected.
    #[error(
        "store: {} is an empty file, not a database (truncated?); remove it to start a new store",
        .0.display()
    )]
    Empty(std::path::PathBuf),
    /// Another process serves this store.
    #[error("store: {0}")]
    Locked(String),
    /// A write failed because the store's file system has turned read-only since it
    /// opened (`EROFS`: remounted read-only after a disk error, or by an operator).
    #[error(
        "store: {} is on a file system that has turned read-only ({cause})",
        path.display()
    )]
    ReadOnly {
        /// The store.
        path: std::path::PathBuf,
        /// What SQLite said.
        cause: rusqlite::Error,
    },
    /// The store opened but refused the first write.
    #[error(
        "store: {} cannot be written ({cause}); flexid needs a writable store (and directory, for its -wal and -shm files)",
        path.display()
    )]
    NotWritable {
        /// The store.
        path: std::path::PathBuf,
        /// What SQLite said.
        cause: rusqlite::Error,
    },
}

/// What kind of failure a store error is, for the answer to a client.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StoreFailure {
    /// No room: disk full, a file-size limit (`EFBIG`), a write that failed.
    Full,
    /// Cannot be written now: read-only, locked, busy.
    Unavailable,
    /// The axis was deleted meanwhile.
    Gone,
    /// Anything else (a fault of the service).
    Other,
}

impl StoreError {
    /// The kind of this failure.
    pub fn failure(&self) -> StoreFailure {
        use rusqlite::ErrorCode as C;
        match self {
            StoreError::Gone(_) => StoreFailure::Gone,
            StoreError::Locked(_)
            | StoreError::NotWritable { .. }
            | StoreError::ReadOnly { .. } => StoreFailure::Unavailable,
            StoreError::Sqlite(rusqlite::Error::SqliteFailure(e, _)) => match e.code {
                C::DiskFull | C::SystemIoFailure => StoreFailure::Full,
                C::ReadOnly
                | C::DatabaseBusy
                | C::DatabaseLocked
                | C::CannotOpen
                | C::PermissionDenied => StoreFailure::Unavailable,
                _ => StoreFailure::Other,
            },
            _ => StoreFailure::Other,
        }
    }
}

/// A setting `flexid serve` refuses to start with.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ConfigError {
    /// A limit that is zero, negative or not a number.
    #[error("{name} = {value}: must be a positive number")]
    NotPositive {
        /// The limit.
        name: &'static str,
        /// Its value.
        value: f64,
    },
    /// More queue permits than the semaphore has.
    #[error("queue_depth = {0}: too large")]
    QueueTooDeep(usize),
    /// A token of blanks.
    #[error("the token is empty")]
    EmptyToken,
    /// A non-loopback address without a token.
    #[error(
        "refusing to listen on {0} without a token: anyone on the network could \
         read and write the axes. Pass --token or set FLEXID_TOKEN, or bind to \
         127.0.0.1."
    )]
    OpenWithoutToken(std::net::SocketAddr),
}

/// What opening the service, restoring an axis or writing a snapshot can fail with.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ServiceError {
    /// Refused settings.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The store.
    #[error(transparent)]
    Store(#[from] StoreError),
    /// A thread panicked holding one of an axis's locks.
    #[error("poisoned")]
    Poisoned,
    /// A stored axis's creation request no longer reads.
    #[error("stored axis: {0}")]
    StoredAxis(#[from] serde_json::Error),
    /// A stored axis's creation request is refused.
    #[error("{}", .0.detail)]
    Refused(#[from] ApiError),
}

impl<T> From<std::sync::PoisonError<T>> for ServiceError {
    fn from(_: std::sync::PoisonError<T>) -> Self {
        ServiceError::Poisoned
    }
}

impl From<ServiceError> for ApiError {
    fn from(e: ServiceError) -> Self {
        match e {
            ServiceError::Refused(e) => e,
            ServiceError::Store(e) => e.into(),
            e => ApiError::internal(e),
        }
    }
}

impl From<StoreError> for ApiError {
    fn from(e: StoreError) -> Self {
        match e.failure() {
            StoreFailure::Gone => ApiError::new(
                ErrorCode::AxisDeleted,
                "the axis was deleted while this request used it: nothing of it was kept",
            ),
            StoreFailure::Full => {
                tracing::error!(cause = %e, "store write failed: no room");
                ApiError::new(
                    ErrorCode::StoreFull,
                    format!(
                        "the store has no room ({e}): nothing of this request was kept, the axis is \
                         back at its last snapshot; send again from its `samples` when there is room"
                    ),
                )
            }
            StoreFailure::Unavailable => {
                tracing::error!(cause = %e, "store write failed: unavailable");
                ApiError::new(
                    ErrorCode::StoreUnavailable,
                    format!(
                        "the store cannot be written ({e}): nothing of this request was kept, the \
                         axis is back at its last snapshot; send again from its `samples` later"
                    ),
                )
            }
            StoreFailure::Other => ApiError::internal(e),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_rejection_keeps_the_pipeline_s_code_and_names_the_record_in_the_request() {
        let rejections = [
            Rejection::NonFinite {
                index: 2,
                field: "u",
            },
            Rejection::TimeNotIncreasing {
                index: 2,
                t: 1.0,
                previous: 1.0,
            },
            Rejection::PeriodMismatch {
                index: 2,
                dt: 1.5e-4,
                period: 1e-4,
            },
            Rejection::ForeignPeriod {
                index: 2,
                step: 1e-3,
                period: 1e-4,
            },
            Rejection::TimeOutOfRange {
                index: 2,
                t: 1e13,
                period: 1e-4,
            },
        ];
        for r in &rejections {
            let e = ApiError::rejected(r, 10, Some(12));
            assert_eq!(e.error.as_str(), r.code());
            assert_eq!(e.status, StatusCode::UNPROCESSABLE_ENTITY);
            assert_eq!((e.index, e.accepted), (Some(12), Some(12)));
            // The pipeline's sentence, with the record counted in the whole request.
            let tail = r.to_string();
            let tail = tail
                .strip_prefix("record 2: ")
                .expect("the pipeline's form");
            assert_eq!(e.detail, format!("record 12: {tail}"));
        }
        let v = serde_json::to_value(ApiError::rejected(&rejections[0], 0, None)).unwrap();
        assert_eq!(
            v,
            serde_json::json!({"error": "non_finite", "detail": "record 2: u is not a finite number", "index": 2})
        );
    }

    #[test]
    fn each_code_has_its_status() {
        for (code, status, text) in [
            (ErrorCode::MalformedRecord, 400, "malformed_record"),
            (ErrorCode::Unauthorized, 401, "unauthorized"),
            (ErrorCode::AxisLimit, 403, "axis_limit"),
            (ErrorCode::IdleTimeout, 408, "idle_timeout"),
            (ErrorCode::NotEnoughData, 409, "not_enough_data"),
            (ErrorCode::UseTheStream, 409, "use_the_stream"),
            (ErrorCode::TooManyRecords, 413, "too_many_records"),
            (
                ErrorCode::UnsupportedMediaType,
                415,
                "unsupported_media_type",
            ),
            (ErrorCode::UpgradeRequired, 426, "upgrade_required"),
            (ErrorCode::Busy, 429, "busy"),
            (ErrorCode::Internal, 500, "internal"),
            (ErrorCode::ShuttingDown, 503, "shutting_down"),
            (ErrorCode::AxisDeleted, 410, "axis_deleted"),
            (ErrorCode::StoreUnavailable, 503, "store_unavailable"),
            (ErrorCode::StoreFull, 507, "store_full"),
            (ErrorCode::BodyTimeout, 408, "body_timeout"),
            (ErrorCode::TooManyConnections, 503, "too_many_connections"),
            (ErrorCode::MethodNotAllowed, 405, "method_not_allowed"),
            (ErrorCode::UriTooLong, 414, "uri_too_long"),
            (ErrorCode::HeadersTooLarge, 431, "headers_too_large"),
        ] {
            let e = ApiError::new(code, "x");
            assert_eq!((e.status.as_u16(), e.error.as_str()), (status, text));
        }
    }
}
