//! Bearer-token authentication: with a token configured, every route but `/healthz` needs
//! `Authorization: Bearer <token>`, compared in constant time.

use super::AppState;
use super::error::{ApiError, ErrorCode};
use super::metrics::Reason;
use axum::extract::{Request, State};
use axum::http::header;
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use std::sync::Arc;
use subtle::ConstantTimeEq;

/// Routes open without the token (besides the page's static files).
const OPEN: [&str; 1] = ["/healthz"];

/// Whether `presented` is the token. Constant time in the contents (the lengths may leak,
/// as with any comparison of unequal-length secrets).
pub fn token_matches(expected: &str, presented: &str) -> bool {
    expected.as_bytes().ct_eq(presented.as_bytes()).into()
}

/// The middleware.
pub async fn require_token(State(st): State<Arc<AppState>>, req: Request, next: Next) -> Response {
    let Some(expected) = st.token.as_deref() else {
        return next.run(req).await;
    };
    if OPEN.contains(&req.uri().path()) || super::page::is_open(req.uri().path()) {
        return next.run(req).await;
    }
    let presented = req
        .headers()
        .get(header::AUTHORIZATION)
        .and_then(|v| v.to_str().ok())
        // The scheme is case-insensitive (RFC 7235, 2.1).
        .and_then(|v| {
            let (scheme, token) = v.trim_start().split_once(' ')?;
            scheme.eq_ignore_ascii_case("bearer").then_some(token)
        })
        .map(str::trim);
    match presented {
        Some(p) if token_matches(expected, p) => next.run(req).await,
        _ => {
            st.metrics.reject_request(Reason::Unauthorized);
            let detail = if presented.is_some() {
                "the bearer token is wrong"
            } else {
                "this service needs `Authorization: Bearer <token>`"
            };
            let mut r = ApiError::new(ErrorCode::Unauthorized, detail).into_response();
            r.headers_mut().insert(
                header::WWW_AUTHENTICATE,
                header::HeaderValue::from_static("Bearer realm=\"flexid\""),
            );
            r
        }
    }
}
