//! What a verification reports, and what the robot asks of it ([`Policy`]).

use crate::certificate::guarantee::Coverage;
use serde::Serialize;

/// One check: whether it holds, and why (or why not).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Check {
    pub name: &'static str,
    pub holds: bool,
    pub detail: String,
}

/// What a robot requires of a table beyond its signature and certificate.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Policy {
    /// Accept a table past its `not_after` (the expiry check is still reported).
    pub allow_expired: bool,
    /// Refuse a table whose proof does not cover its requested initial error (the `coverage`
    /// check, recomputed from the table's numbers, not read from its verdict).
    pub require_covered: bool,
}

/// What the verifier found. `accepted` only when every check holds.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct VerifyReport {
    pub accepted: bool,
    pub table_id: Option<String>,
    pub kid: Option<String>,
    pub not_after: Option<String>,
    /// The guarantee recomputed from the table's numbers: `covered` or `start_not_covered`
    /// (`null` when the table could not be read that far).
    pub verdict: Option<Coverage>,
    /// The recomputed guarantee's claim, in one sentence.
    pub claim: Option<String>,
    pub checks: Vec<Check>,
    /// The failed checks' details, the first being the reason the table is refused.
    pub reasons: Vec<String>,
}
