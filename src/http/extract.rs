//! Request extractors whose every rejection is a problem+json naming the field.

use super::error::ApiError;
use axum::extract::path::ErrorKind;
use axum::extract::rejection::{BytesRejection, PathRejection};
use axum::extract::{FromRequest, FromRequestParts, Request};
use axum::http::request::Parts;
use axum::http::{header, StatusCode};
use bytes::Bytes;
use pdc_core::InputError;
use serde::de::{DeserializeOwned, IgnoredAny};

/// A request body type with its own strict parser (e.g. [`pdc_core::from_json`]).
pub trait ParseBody: Sized {
    fn parse(text: &str) -> Result<Self, InputError>;
}

/// A JSON body parsed by [`ParseBody`]: 415 without a JSON content type, 413 over the limit, 400
/// for malformed JSON, 422 naming the field for anything the parser rejects.
pub struct Body<T>(pub T);

fn is_json(parts: &Request) -> bool {
    parts
        .headers()
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.split(';').next())
        .map(|m| m.trim().to_ascii_lowercase())
        .is_some_and(|m| m == "application/json" || (m.starts_with("application/") && m.ends_with("+json")))
}

fn body_error(e: BytesRejection) -> ApiError {
    if let Some(timeout) = crate::http::connections::BodyTimeout::find(&e) {
        ApiError::BodyTimeout { secs: timeout.0.as_secs_f64() }
    } else if e.status() == StatusCode::PAYLOAD_TOO_LARGE {
        ApiError::PayloadTooLarge(crate::configuration::BODY_LIMIT_BYTES)
    } else {
        ApiError::MalformedJson(format!("the body could not be read: {e}"))
    }
}

/// Syntax errors (400) are told apart from well-formed JSON the contract rejects (422).
pub fn parse_text<T: ParseBody>(bytes: &[u8]) -> Result<T, ApiError> {
    let text = std::str::from_utf8(bytes).map_err(|e| ApiError::MalformedJson(format!("not UTF-8: {e}")))?;
    if let Err(e) = serde_json::from_str::<IgnoredAny>(text) {
        return Err(ApiError::MalformedJson(e.to_string()));
    }
    T::parse(text).map_err(ApiError::InvalidInput)
}

impl<S: Send + Sync, T: ParseBody + Send + 'static> FromRequest<S> for Body<T> {
    type Rejection = ApiError;

    /// Parses on the blocking pool: a body may be up to 1 MiB, and a specification without
    /// `velocity_bounds` plans its trajectory to find them (up to ~0.2 s for 64 segments),
    /// which must not hold up the async workers that serve downloads.
    async fn from_request(req: Request, state: &S) -> Result<Self, Self::Rejection> {
        if !is_json(&req) {
            return Err(ApiError::UnsupportedMediaType);
        }
        let bytes = Bytes::from_request(req, state).await.map_err(body_error)?;
        tokio::task::spawn_blocking(move || parse_text(&bytes).map(Body))
            .await
            .map_err(|e| ApiError::Internal(format!("parsing a body panicked: {e}")))?
    }
}

/// Query parameters whose errors are problem+json naming the parameter (`limit`, not `query`:
/// serde's own message for `?limit=many` does not say which parameter it was).
pub struct Query<T>(pub T);

impl<S: Send + Sync, T: DeserializeOwned> FromRequestParts<S> for Query<T> {
    type Rejection = ApiError;

    async fn from_request_parts(parts: &mut Parts, _state: &S) -> Result<Self, Self::Rejection> {
        let query = parts.uri.query().unwrap_or("");
        let de = serde_urlencoded::Deserializer::new(form_urlencoded::parse(query.as_bytes()));
        pdc_core::deserialize(de).map(Query).map_err(|mut e| {
            if e.field.is_empty() {
                e.field = "query".into();
            }
            ApiError::InvalidParameter(e)
        })
    }
}

/// Path parameters whose errors (e.g. `%FF`, not UTF-8) are problem+json naming the parameter,
/// not axum's plain-text rejection.
pub struct Path<T>(pub T);

impl<S: Send + Sync, T: DeserializeOwned + Send> FromRequestParts<S> for Path<T> {
    type Rejection = ApiError;

    async fn from_request_parts(parts: &mut Parts, state: &S) -> Result<Self, Self::Rejection> {
        axum::extract::Path::<T>::from_request_parts(parts, state).await.map(|p| Path(p.0)).map_err(|e| {
            let field = match &e {
                PathRejection::FailedToDeserializePathParams(d) => path_key(d.kind()),
                _ => None,
            };
            ApiError::InvalidParameter(InputError::new(field.unwrap_or("path"), e.body_text()))
        })
    }
}

fn path_key(kind: &ErrorKind) -> Option<&str> {
    match kind {
        ErrorKind::InvalidUtf8InPathParam { key }
        | ErrorKind::ParseErrorAtKey { key, .. }
        | ErrorKind::DeserializeError { key, .. } => Some(key),
        _ => None,
    }
}

/// Whether the client asked for the bare compact JWS.
pub fn wants_jose(headers: &axum::http::HeaderMap) -> bool {
    headers
        .get_all(header::ACCEPT)
        .iter()
        .filter_map(|v| v.to_str().ok())
        .any(|v| v.split(',').any(|m| m.split(';').next().unwrap_or("").trim() == "application/jose"))
}
