//! The router of the service: every route of `/v1` (documented in `api/openapi.yaml`)
//! declared once, with its handler in [`super::routes`], [`super::ws`] or
//! [`super::simulate`].

use super::AppState;
use super::error::{ApiError, ErrorCode};
use super::routes::{axes, events, reads, samples};
use axum::Router;
use std::sync::Arc;

pub use super::axis::default_initial;

/// Declares every route once: the router is built from this list, and `ROUTES` (which
/// the OpenAPI test holds to `api/openapi.yaml`) is the same list.
macro_rules! routes {
    ($($method:ident $path:literal => $handler:expr,)*) => {
        /// Every `(method, path)` the router answers.
        pub const ROUTES: &[(&str, &str)] = &[$((stringify!($method), $path)),*];

        /// The router of the whole service.
        pub fn router(state: Arc<AppState>) -> Router {
            Router::new()
                $(.route($path, axum::routing::$method($handler)))*
                .merge(super::page::router())
                .fallback(not_found)
                .method_not_allowed_fallback(method_not_allowed)
                .layer(axum::middleware::from_fn_with_state(state.clone(), super::cluster::reads::forward))
                .layer(axum::middleware::from_fn(json_errors))
                .layer(axum::middleware::from_fn_with_state(state.clone(), super::auth::require_token))
                .layer(axum::middleware::from_fn(request_limits))
                .layer(axum::middleware::from_fn(trace_request))
                .with_state(state)
        }
    };
}

routes! {
    get "/healthz" => axes::healthz,
    get "/metrics" => axes::get_metrics,
    post "/v1/axes" => axes::create_axis,
    get "/v1/axes" => axes::list_axes,
    get "/v1/axes/{id}" => axes::get_axis,
    delete "/v1/axes/{id}" => axes::delete_axis,
    post "/v1/axes/{id}/samples" => samples::post_samples,
    get "/v1/axes/{id}/parameters" => reads::get_parameters,
    get "/v1/axes/{id}/estimates" => reads::get_estimates,
    get "/v1/axes/{id}/history" => reads::get_history,
    get "/v1/axes/{id}/observer" => reads::get_observer,
    get "/v1/axes/{id}/drift" => reads::get_drift,
    post "/v1/axes/{id}/simulate" => super::simulate::start,
    get "/v1/axes/{id}/sensitivity" => reads::get_sensitivity,
    get "/v1/axes/{id}/events" => events::get_events,
    get "/v1/axes/{id}/ws" => super::ws::upgrade,
}

/// A span per request (method, path), and one line with the status and the time taken.
async fn trace_request(
    req: axum::extract::Request,
    next: axum::middleware::Next,
) -> axum::response::Response {
    use tracing::Instrument;
    let span = tracing::info_span!("request", method = %req.method(), path = %req.uri().path());
    async move {
        let start = std::time::Instant::now();
        let response = next.run(req).await;
        let status = response.status().as_u16();
        let ms = start.elapsed().as_secs_f64() * 1e3;
        if status >= 500 {
            tracing::error!(status, ms, "answered");
        } else if status >= 400 {
            tracing::warn!(status, ms, "answered");
        } else {
            tracing::debug!(status, ms, "answered");
        }
        response
    }
    .instrument(span)
    .await
}

/// The longest request target answered [bytes]; a longer one is 414 `uri_too_long`.
pub const MAX_URI_BYTES: usize = 8 * 1024;
/// The largest request head's header fields answered [bytes, names and values]; larger is
/// 431 `headers_too_large`. (A head beyond hyper's read buffer, some 400 KB, or of more
/// than 100 fields is refused by hyper itself; `conn::Refusals` gives that 431 the same
/// JSON body.)
pub const MAX_HEADER_BYTES: usize = 64 * 1024;

/// 414 and 431 as JSON errors, before authentication: a head this large is refused
/// whoever sends it.
async fn request_limits(
    req: axum::extract::Request,
    next: axum::middleware::Next,
) -> axum::response::Response {
    use axum::response::IntoResponse;
    let uri = req.uri().to_string().len();
    if uri > MAX_URI_BYTES {
        let detail = format!("request target of {uri} bytes, at most {MAX_URI_BYTES}");
        return ApiError::new(ErrorCode::UriTooLong, detail).into_response();
    }
    let headers: usize = req
        .headers()
        .iter()
        .map(|(k, v)| k.as_str().len() + v.len())
        .sum();
    if headers > MAX_HEADER_BYTES {
        let detail = format!("header fields of {headers} bytes, at most {MAX_HEADER_BYTES}");
        return ApiError::new(ErrorCode::HeadersTooLarge, detail).into_response();
    }
    next.run(req).await
}

/// 404 `not_found` for a path no route takes.
async fn not_found(uri: axum::http::Uri) -> ApiError {
    ApiError::not_found(format!("no route {}", uri.path()))
}

/// 405 `method_not_allowed`.
async fn method_not_allowed(method: axum::http::Method, uri: axum::http::Uri) -> ApiError {
    ApiError::new(
        ErrorCode::MethodNotAllowed,
        format!("{} does not take {method}", uri.path()),
    )
}

/// The framework's own refusals (a path that does not decode, a body over axum's limit…)
/// answered with the API's JSON error body, like every other error.
async fn json_errors(
    req: axum::extract::Request,
    next: axum::middleware::Next,
) -> axum::response::Response {
    use axum::response::IntoResponse;
    let response = next.run(req).await;
    let status = response.status();
    let is_json = response
        .headers()
        .get(axum::http::header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|v| v.starts_with("application/json"));
    let code = match status.as_u16() {
        400 => ErrorCode::BadRequest,
        404 => ErrorCode::NotFound,
        405 => ErrorCode::MethodNotAllowed,
        413 => ErrorCode::BodyTooLarge,
        415 => ErrorCode::UnsupportedMediaType,
        _ => return response,
    };
    if is_json {
        return response;
    }
    let text = axum::body::to_bytes(response.into_body(), 4096)
        .await
        .map(|b| String::from_utf8_lossy(&b).into_owned())
        .unwrap_or_default();
    let detail = if text.trim().is_empty() {
        status.canonical_reason().unwrap_or("refused").to_string()
    } else {
        text
    };
    ApiError::new(code, detail).into_response()
}
