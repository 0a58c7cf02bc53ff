//! The handlers of `/v1`, by resource. Each locks an axis's pipeline only for a quick read
//! (or inside a blocking task) and answers a type of [`super::wire`].

pub mod axes;
pub mod events;
pub mod reads;
pub mod samples;

use super::error::ApiError;
use super::{AppState, Axis};
use std::sync::Arc;

/// The axis `id`, or 404.
fn axis_or_404(st: &AppState, id: &str) -> Result<Arc<Axis>, ApiError> {
    st.axis(id).ok_or_else(|| ApiError::no_axis(id))
}

/// Every axis, in id order (the map's lock is held only to clone the handles).
fn all_axes(st: &AppState) -> Result<Vec<Arc<Axis>>, ApiError> {
    Ok(st
        .axes
        .read()
        .map_err(ApiError::internal)?
        .values()
        .cloned()
        .collect())
}

/// Runs `f` (which locks an axis's pipeline) on a blocking thread: a reader waiting for an
/// ingest between two of its chunks never holds up the runtime's threads.
pub async fn blocking<T: Send + 'static>(
    f: impl FnOnce() -> Result<T, ApiError> + Send + 'static,
) -> Result<T, ApiError> {
    tokio::task::spawn_blocking(f)
        .await
        .map_err(ApiError::internal)?
}

/// Largest body of a request that is not samples (an axis, a simulation) [bytes].
const SMALL_BODY: usize = 2 << 20;

/// The whole body of a small request, within `--max-body-s` (408 `body_timeout`) and
/// [`SMALL_BODY`] (413 `body_too_large`).
pub async fn whole_body(
    st: &AppState,
    body: axum::body::Body,
) -> Result<axum::body::Bytes, ApiError> {
    use super::error::ErrorCode;
    let within = std::time::Duration::from_secs_f64(st.limits.max_body_s);
    match tokio::time::timeout(within, axum::body::to_bytes(body, SMALL_BODY)).await {
        Err(_) => Err(ApiError::new(
            ErrorCode::BodyTimeout,
            format!(
                "the body did not arrive whole within {} s (--max-body-s)",
                st.limits.max_body_s
            ),
        )),
        Ok(Err(e)) => Err(ApiError::new(
            ErrorCode::BodyTooLarge,
            format!("the body could not be read whole (at most {SMALL_BODY} bytes): {e}"),
        )),
        Ok(Ok(b)) => Ok(b),
    }
}
