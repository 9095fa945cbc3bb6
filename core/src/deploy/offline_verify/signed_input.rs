//! What a robot is handed: the compact JWS, or the service's `GET` document around it, whose
//! unsigned copies must be the signed payload's.

use super::report::Check;
use crate::table::gain_table::GainTable;
use base64::engine::general_purpose::URL_SAFE_NO_PAD;
use base64::Engine;

/// Accepts the compact JWS itself, or the `GET /v1/gain-tables/{id}` document `{"id","table","jws"}`.
/// Only the JWS: whether the document's unsigned copies agree is [`SignedInput::mismatch`].
pub fn jws_from_input(text: &str) -> Result<String, String> {
    SignedInput::parse(text).map(|input| input.jws)
}

/// A signed table as a robot reads it: the compact JWS, or the `GET /v1/gain-tables/{id}` document
/// `{"id", "table", "jws"}`, whose `id` and `table` are unsigned copies of the JWS payload. Only
/// the payload is ever used; a document whose copies differ from it has been edited (its `table`
/// is what a reader would see first, beside a signature that still verifies) and is refused.
#[derive(Clone, Debug)]
pub struct SignedInput {
    pub jws: String,
    /// The document's `id` and `table` members, when the input is a document.
    unsigned: Option<(Option<serde_json::Value>, Option<serde_json::Value>)>,
}

impl SignedInput {
    pub fn parse(text: &str) -> Result<Self, String> {
        let t = text.trim();
        if !t.starts_with('{') {
            return Ok(Self { jws: t.to_string(), unsigned: None });
        }
        let mut doc: serde_json::Value = serde_json::from_str(t).map_err(|e| format!("not JSON: {e}"))?;
        let Some(jws) = doc.get("jws").and_then(serde_json::Value::as_str).map(str::to_string) else {
            return Err("the document has no \"jws\" string: only a signed table is read (the compact \
                        JWS or the GET /v1/gain-tables/{id} document)"
                .into());
        };
        let unsigned = Some((
            doc.get_mut("id").map(serde_json::Value::take),
            doc.get_mut("table").map(serde_json::Value::take),
        ));
        Ok(Self { jws, unsigned })
    }

    /// The JWS payload, decoded but not verified.
    pub fn payload(&self) -> Result<serde_json::Value, String> {
        let payload = self.jws.split('.').nth(1).filter(|_| self.jws.split('.').count() == 3);
        let payload = payload.ok_or("not a compact JWS (3 dot-separated parts)")?;
        let bytes =
            URL_SAFE_NO_PAD.decode(payload).map_err(|e| format!("the JWS payload is not base64url: {e}"))?;
        serde_json::from_slice(&bytes).map_err(|e| format!("the JWS payload is not JSON: {e}"))
    }

    /// The JWS payload as a gain table, decoded but not verified (see [`verify_input`]).
    pub fn payload_table(&self) -> Result<GainTable, String> {
        serde_json::from_value(self.payload()?)
            .map_err(|e| format!("the JWS payload is not a gain table: {e}"))
    }

    /// Where the document's unsigned `id` or `table` differs from the JWS payload; `None` for a
    /// compact JWS, a document that agrees, or a payload that does not decode (the signature
    /// check refuses that one).
    pub fn mismatch(&self) -> Option<String> {
        let (id, table) = self.unsigned.as_ref()?;
        let signed = self.payload().ok()?;
        let mut places = Vec::new();
        if let Some(table) = table {
            differences(table, &signed, "table".to_string(), &mut places);
        }
        if let Some(id) = id.as_ref().filter(|id| Some(*id) != signed.get("id")) {
            places.push(format!(
                "id ({id} unsigned, {} signed)",
                signed.get("id").unwrap_or(&serde_json::Value::Null)
            ));
        }
        let (first, more) = places.split_first()?;
        let more = match more.len() {
            0 => String::new(),
            n => format!(
                " and {n} more ({})",
                more.iter().take(3).map(|p| p.split(' ').next().unwrap_or(p)).collect::<Vec<_>>().join(", ")
            ),
        };
        Some(format!(
            "the document's unsigned copy differs from its signed JWS payload at {first}{more}: edited"
        ))
    }

    /// The `document` check of a document input: its copies are the payload's.
    pub(super) fn document_check(&self) -> Option<Check> {
        self.unsigned.as_ref()?;
        Some(match self.mismatch() {
            Some(detail) => Check { name: "document", holds: false, detail },
            None => Check {
                name: "document",
                holds: true,
                detail: "the document's id and table are the JWS payload's".into(),
            },
        })
    }
}

/// The places (JSON paths, with both values) where `unsigned` differs from `signed`; numbers
/// compare as the doubles a reader takes from them.
fn differences(
    unsigned: &serde_json::Value,
    signed: &serde_json::Value,
    path: String,
    places: &mut Vec<String>,
) {
    use serde_json::Value;
    match (unsigned, signed) {
        (Value::Object(a), Value::Object(b)) => {
            let keys: std::collections::BTreeSet<&String> = a.keys().chain(b.keys()).collect();
            for key in keys {
                let (x, y) = (a.get(key).unwrap_or(&Value::Null), b.get(key).unwrap_or(&Value::Null));
                if a.contains_key(key) != b.contains_key(key) {
                    places.push(format!("{path}.{key} ({x} unsigned, {y} signed)"));
                } else {
                    differences(x, y, format!("{path}.{key}"), places);
                }
            }
        }
        (Value::Array(a), Value::Array(b)) if a.len() == b.len() => {
            for (i, (x, y)) in a.iter().zip(b).enumerate() {
                differences(x, y, format!("{path}[{i}]"), places);
            }
        }
        (Value::Number(a), Value::Number(b)) if a.as_f64() == b.as_f64() => {}
        (a, b) if a == b => {}
        (a, b) => {
            let short = |v: &Value| {
                let s = v.to_string();
                if s.chars().count() > 60 {
                    format!("{}...", s.chars().take(60).collect::<String>())
                } else {
                    s
                }
            };
            places.push(format!("{path} ({} unsigned, {} signed)", short(a), short(b)));
        }
    }
}
