//! Who is asking: the bearer token of a request, identified by name in the token file, checked
//! before the body is read. Writes need a token; reads too when so configured; who-did-what
//! (the audit trail) is for writers only, since it names them.

use super::error::ApiError;
use super::ApiContext;
use axum::extract::{FromRequestParts, Request, State};
use axum::http::request::Parts;
use axum::http::{header, Method};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use std::sync::Arc;

/// The name of the token a request presented (a request extension, set by [`authorize`]).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Writer(pub Arc<str>);

impl Writer {
    pub fn name(&self) -> &str {
        &self.0
    }
}

/// The presented bearer token's name, if it is in the token file.
fn identify(ctx: &ApiContext, request: &Request) -> Option<Writer> {
    let presented = request
        .headers()
        .get(header::AUTHORIZATION)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.split_once(' '))
        // The auth scheme is case-insensitive (RFC 9110, section 11.1).
        .filter(|(scheme, _)| scheme.eq_ignore_ascii_case("bearer"))
        .map(|(_, token)| token.trim())?;
    ctx.tokens.tokens().identify(presented).map(|name| Writer(name.into()))
}

/// A route layer: writes need a known token; reads too when so configured (never the health
/// probes). The name found goes to the handler as a [`Writer`].
pub async fn authorize(State(ctx): State<ApiContext>, mut request: Request, next: Next) -> Response {
    let write = !matches!(*request.method(), Method::GET | Method::HEAD | Method::OPTIONS);
    let public = matches!(request.uri().path(), "/healthz" | "/readyz");
    let writer = identify(&ctx, &request);
    let needed = write || (ctx.require_token_for_reads && !public);
    match writer {
        Some(writer) => {
            request.extensions_mut().insert(writer);
        }
        None if needed => return ApiError::Unauthorized.into_response(),
        None => {}
    }
    next.run(request).await
}

/// A handler that takes a `Writer` answers 401 to a request without a known token.
impl<S: Send + Sync> FromRequestParts<S> for Writer {
    type Rejection = ApiError;

    async fn from_request_parts(parts: &mut Parts, _state: &S) -> Result<Self, Self::Rejection> {
        parts.extensions.get::<Writer>().cloned().ok_or(ApiError::Unauthorized)
    }
}
