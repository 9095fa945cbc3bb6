//! The problem responses of the OpenAPI document, declared once: each operation names its set
//! here (`responses(..., problems::CreateTable)`), every response of a set is problem+json
//! ([`PROBLEM_JSON`]) with the [`Problem`] schema, and the descriptions that several
//! operations share are one constant each. The limits' texts follow from their constants (the
//! 413 from [`BODY_LIMIT_BYTES`]), so the document cannot drift from what the service enforces.
//!
//! What is served is decided elsewhere ([`super::error::ApiError`]); this is what the document
//! says of it.

use super::error::{Problem, PROBLEM_JSON};
use crate::configuration::BODY_LIMIT_BYTES;
use std::collections::BTreeMap;
use utoipa::openapi::{ContentBuilder, Ref, RefOr, Response, ResponseBuilder};
use utoipa::{IntoResponses, ToSchema};

const MIB: usize = 1024 * 1024;
const _: () = assert!(BODY_LIMIT_BYTES.is_multiple_of(MIB), "the 413 text counts whole MiB");

/// 413: the body limit every route enforces.
fn body_too_large() -> String {
    format!("Body over {} MiB", BODY_LIMIT_BYTES / MIB)
}

const MALFORMED_JSON: &str = "Malformed JSON";
const NOT_JSON: &str = "Not JSON";
const BODY_TIMEOUT: &str = "The body did not arrive within the body read timeout";
/// 401 of a write.
const WRITE_TOKEN: &str = "Missing or wrong token";
/// 401 of a read under `--require-token-for-reads`.
const READ_TOKEN: &str = "Token required for reads";
/// 401 of the audit trail, which only writers read.
const AUDIT_TOKEN: &str = "A write token is required";
const BAD_PAGING: &str = "Bad paging parameters";
const UNKNOWN_TABLE: &str = "Unknown table";
const SOLVERS_BUSY: &str = "Too many solver jobs; see Retry-After";
const STORE_UNAVAILABLE: &str = "The database is unavailable";

/// One problem response as the document shows it.
fn problem(description: String) -> RefOr<Response> {
    let schema = ContentBuilder::new().schema(Some(Ref::from_schema_name(Problem::name()))).build();
    ResponseBuilder::new().description(description).content(PROBLEM_JSON, schema).build().into()
}

/// Declares each set: a unit type whose [`IntoResponses`] are its problems, by status.
macro_rules! problems {
    ($($(#[$doc:meta])* $name:ident { $($status:literal => $description:expr),+ $(,)? })+) => {$(
        $(#[$doc])*
        pub(super) struct $name;

        impl IntoResponses for $name {
            fn responses() -> BTreeMap<String, RefOr<Response>> {
                [$(($status, String::from($description))),+]
                    .into_iter()
                    .map(|(status, description): (u16, String)| (status.to_string(), problem(description)))
                    .collect()
            }
        }
    )+};
}

problems! {
    /// `POST /v1/gain-tables`.
    CreateTable {
        400 => MALFORMED_JSON,
        401 => WRITE_TOKEN,
        408 => BODY_TIMEOUT,
        413 => body_too_large(),
        415 => NOT_JSON,
        422 => "Invalid specification (`invalid-input`, `field`); proven infeasible (`infeasible`: \
                `refutation`, the exact proof at `margin` that a client re-checks, with `failed` and \
                `nearest_feasible`); `undecided` (neither certified gains nor a refutation: `reason`, \
                `tried`, `solver_runs`; never remembered, so a retry solves again); or certified gains \
                whose prescribed case diverged in the verification (`verification-failed`: \
                `verification`)",
        503 => "Too many syntheses (see Retry-After), or the database cannot acknowledge writes \
                (`store-unavailable`)",
        507 => "The disk holding the database is full; nothing was stored",
    }

    /// `GET /v1/gain-tables/{id}`.
    GetTable {
        400 => "Unknown format or bad node name",
        401 => READ_TOKEN,
        404 => UNKNOWN_TABLE,
        503 => STORE_UNAVAILABLE,
    }

    /// `GET /v1/gain-tables`.
    ListTables {
        400 => BAD_PAGING,
        401 => READ_TOKEN,
        503 => STORE_UNAVAILABLE,
    }

    /// `GET /v1/gain-tables/{id}/report.svg`.
    GetReport {
        401 => READ_TOKEN,
        404 => "Unknown table, or no report yet",
        503 => "Too many reports not cached yet are being prepared (see Retry-After), or the database \
                is unavailable",
    }

    /// `POST /v1/certifications`.
    CreateCertification {
        400 => MALFORMED_JSON,
        401 => WRITE_TOKEN,
        408 => BODY_TIMEOUT,
        413 => body_too_large(),
        415 => NOT_JSON,
        422 => "Invalid request",
        503 => "Too many syntheses; see Retry-After",
    }

    /// `POST /v1/simulations`.
    CreateSimulation {
        400 => MALFORMED_JSON,
        401 => WRITE_TOKEN,
        408 => BODY_TIMEOUT,
        413 => body_too_large(),
        415 => NOT_JSON,
        422 => "Invalid request; or no gains given and the specification is proven infeasible \
                (`infeasible`: `refutation`, `margin`, `failed`, `nearest_feasible`) or `undecided` \
                (`reason`, `tried`, `solver_runs`)",
        503 => SOLVERS_BUSY,
    }

    /// `POST /v1/trajectories`.
    CreateTrajectory {
        400 => MALFORMED_JSON,
        401 => WRITE_TOKEN,
        408 => BODY_TIMEOUT,
        413 => body_too_large(),
        415 => NOT_JSON,
        422 => "Invalid request (the field is named)",
        503 => SOLVERS_BUSY,
    }

    /// `POST /v1/frontiers`.
    CreateFrontier {
        400 => MALFORMED_JSON,
        401 => WRITE_TOKEN,
        408 => BODY_TIMEOUT,
        413 => body_too_large(),
        415 => NOT_JSON,
        422 => "Invalid request (`field` names it: `points`, `specification.decay_rate`, ...)",
        503 => SOLVERS_BUSY,
    }

    /// `GET /v1/profiles`.
    ListProfiles {
        400 => BAD_PAGING,
        401 => READ_TOKEN,
        503 => STORE_UNAVAILABLE,
    }

    /// `PUT /v1/profiles/{name}`.
    PutProfile {
        400 => "Malformed JSON or bad name",
        401 => WRITE_TOKEN,
        404 => UNKNOWN_TABLE,
        408 => BODY_TIMEOUT,
        413 => body_too_large(),
        415 => NOT_JSON,
        422 => "Invalid body",
        503 => "The database cannot take writes (see /readyz); nothing changed",
        507 => "The disk is full; nothing changed",
    }

    /// `GET /v1/profiles/{name}/gain-table`.
    GetProfileTable {
        400 => "Bad name, unknown format or bad node name",
        401 => READ_TOKEN,
        404 => "Unknown profile",
        503 => STORE_UNAVAILABLE,
    }

    /// `GET /v1/audit`.
    Audit {
        400 => BAD_PAGING,
        401 => AUDIT_TOKEN,
        503 => STORE_UNAVAILABLE,
    }

    /// `GET /v1/profiles/{name}/history`.
    ProfileHistory {
        400 => "Bad name or paging parameters",
        401 => AUDIT_TOKEN,
        503 => STORE_UNAVAILABLE,
    }

    /// `GET /v1/keys/{kid}.pem`.
    PublicPem {
        401 => READ_TOKEN,
        404 => "Unknown key",
    }

    /// `GET /readyz`.
    Readiness {
        500 => "The database failed otherwise",
        503 => "The database cannot acknowledge writes: the SQLite file is gone, replaced, read-only \
                or corrupt, or PostgreSQL does not answer in time or is a read-only standby",
    }

    /// A read with nothing else to refuse (`GET /metrics`, `GET /.well-known/jwks.json`).
    Read {
        401 => READ_TOKEN,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_413_text_is_the_body_limit() {
        assert_eq!(BODY_LIMIT_BYTES, MIB, "update the expected text with the limit");
        assert_eq!(body_too_large(), "Body over 1 MiB");
        let responses = CreateTable::responses();
        let RefOr::T(too_large) = &responses["413"] else { panic!("inline") };
        assert_eq!(too_large.description, body_too_large());
        assert!(too_large.content.contains_key(PROBLEM_JSON));
    }
}
