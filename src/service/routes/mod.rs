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
