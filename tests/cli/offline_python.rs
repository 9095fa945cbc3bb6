//! The Python reference client (`examples/client.py`) on a signed table nudged below a margin:
//! it refuses the table by the exact proof, naming the same LMI as the Rust verifier
//! (`pdc_core::offline_verify`, whose own test in the core checks the Rust side), and accepts it
//! one ulp back. Moved out of the core, which starts no process.
//!
//! python3 with the client's packages (`pip install -r tests/python/requirements.txt`) is needed:
//! without it this test says so and passes locally, and fails under CI (`CI` set).

use crate::common::{python, python_client_at_point};
use base64::engine::general_purpose::URL_SAFE_NO_PAD;
use base64::Engine;
use ed25519_dalek::{Signer, SigningKey};
use pdc_core::offline_verify::thumbprint;
use pdc_core::stages::{nudge_below_margin, Polytope, PolytopeReport};
use pdc_core::GainTable;

/// A certified table of the paper's feasible case expiring at 2030-01-01.
fn paper_table() -> GainTable {
    crate::common::tables::paper_feasible_table(&[("not_after", serde_json::json!("2030-01-01T00:00:00Z"))])
}

/// `payload` signed as a JWS (EdDSA) with the key of `seed`, and that key's JWKS.
fn signed(payload: &str, seed: u8) -> (String, serde_json::Value) {
    let key = SigningKey::from_bytes(&[seed; 32]);
    let kid = thumbprint(&key.verifying_key());
    let header = serde_json::json!({"alg": "EdDSA", "kid": kid}).to_string();
    let input = format!("{}.{}", URL_SAFE_NO_PAD.encode(header), URL_SAFE_NO_PAD.encode(payload));
    let sig = URL_SAFE_NO_PAD.encode(key.sign(input.as_bytes()).to_bytes());
    let x = URL_SAFE_NO_PAD.encode(key.verifying_key().to_bytes());
    let jwks = serde_json::json!({"keys": [{"kty": "OKP", "crv": "Ed25519", "x": x, "kid": kid}]});
    (format!("{input}.{sig}"), jwks)
}

/// The client on `jws` with `jwks`: (exit code, its JSON answer).
fn client_on(jws: &str, jwks: &serde_json::Value) -> (i32, serde_json::Value) {
    let dir = tempfile::tempdir().expect("temp dir");
    let (table, keys) = (dir.path().join("table.jws"), dir.path().join("jwks.json"));
    std::fs::write(&keys, jwks.to_string()).unwrap();
    std::fs::write(&table, jws).unwrap();
    let (code, answer, _) = python_client_at_point(&table, &keys, &[]);
    (code, answer)
}

/// One entry moved to the first f64 at which an LMI fails, below the margin by less than f64
/// noise, and signed: the Python client refuses it by the exact proof, naming the LMI the Rust
/// verifier names; one ulp back it accepts it.
#[test]
fn the_python_client_draws_the_exact_line_where_the_verifier_does() {
    if !python() {
        return;
    }
    let table = paper_table();
    let spec = table.specification.specification.clone().validate().unwrap();
    let report = PolytopeReport::new(&Polytope::from_spec(&spec));
    let nudged = nudge_below_margin(&spec, &report, &table.controller, &table.observer);
    let signed_with = |v: f64| {
        let (controller, observer) = nudged.with(v);
        let t = GainTable { controller, observer, ..table.clone() };
        signed(&serde_json::to_string(&t).unwrap(), 1)
    };
    // "lemma3 diagonal Y_5,5" is the client's "Lemma 3 fails at Y_5,5".
    let words: Vec<&str> = nudged.target.split(' ').collect();
    let expected = match words[1] {
        "diagonal" => format!("{} fails at {}", words[0].replace("lemma", "Lemma "), words[2]),
        "pair" => format!("{} fails at pair {}", words[0].replace("lemma", "Lemma "), words[2]),
        _ => format!("Lemma 2 input fails at rule {}", words[3]),
    };
    let (jws, jwks) = signed_with(nudged.fails_at);
    let (code, answer) = client_on(&jws, &jwks);
    assert_eq!(code, 1, "{answer}");
    let reason = answer["reason"].as_str().unwrap_or_default();
    assert!(reason.contains(&expected) && reason.contains("exact"), "{expected:?} in {reason:?}");
    let (good, good_jwks) = signed_with(nudged.holds_at);
    let (code, answer) = client_on(&good, &good_jwks);
    assert_eq!(code, 0, "one ulp back the Python client accepts it: {answer}");
}
