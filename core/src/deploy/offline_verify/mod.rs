//! Offline verification of a signed gain table, as a robot does it before running the gains.
//!
//! Pure: takes the compact JWS, the pinned public keys and the current time, and says what holds.
//! The signature is checked against a pinned key looked up by `kid` (never a key named by the
//! token itself); then the certificate inside the payload is re-checked from the table's own
//! matrices: the polytope is rebuilt from `table.specification`, and Lemma 1 + 2 (F_i, X) and
//! Lemma 3 (K_i, P) are evaluated again by [`crate::certificate`], in f64 and, from the table's
//! own numbers read as exact rationals, by the exact proof (`exact_certificate`), which a table
//! nudged below a margin by less than f64 noise fails. The guarantee (what the proof covers) is
//! stated again from the same numbers and the table's published one re-proven (`guarantee`); a
//! robot that needs a proven start also requires its initial error covered (`coverage`, with
//! [`Policy::require_covered`]). The predictor observer is re-checked from the table's gain and
//! delay (`predictor`): `0 < l tau < pi/2`, its published analysis and rightmost root, and that
//! they are the ones its specification prescribes. Finally `not_after` is compared with `now`.
//! The table is accepted only when every check holds.
//!
//! The files: [`pinned_keys`](PinnedKey) (the keys a robot trusts), `signed_input` (what it is
//! handed), `report` (what it is told), `verify` (the checks, in order).

mod pinned_keys;
mod report;
mod signed_input;
mod verify;

pub use pinned_keys::{key_from_pem, keys_from_jwks, thumbprint, PinnedKey};
pub use report::{Check, Policy, VerifyReport};
pub use signed_input::{jws_from_input, SignedInput};
pub use verify::{verify, verify_input};

#[cfg(test)]
mod tests {
    use super::verify::{check_predictor, Checks};
    use super::*;
    use crate::table::gain_table::GainTable;
    use crate::table::gain_table::Provenance;
    use crate::table::pipeline::{make_table, Effort};
    use crate::table::specification::TableSpecification;
    use base64::engine::general_purpose::URL_SAFE_NO_PAD;
    use base64::Engine;
    use ed25519_dalek::{Signer, SigningKey};
    use nalgebra::Complex;
    use std::sync::OnceLock;
    use time::OffsetDateTime;

    const PAPER: &str = include_str!("../../../../fixtures/paper-feasible/request.json");

    /// A certified table of the paper's feasible case expiring at 2030-01-01, as JSON.
    fn table_json() -> &'static str {
        static TABLE: OnceLock<String> = OnceLock::new();
        TABLE.get_or_init(|| {
            let mut v: serde_json::Value = serde_json::from_str(PAPER).unwrap();
            v["not_after"] = serde_json::json!("2030-01-01T00:00:00Z");
            let request = TableSpecification::from_json(&v.to_string()).unwrap();
            let provenance = Provenance {
                service_version: "test".into(),
                solver: crate::table::gain_table::SolverInfo::clarabel(),
                specification_hash: request.hash(),
                created_at: "2026-01-01T00:00:00Z".into(),
                key_id: "k".into(),
            };
            let verified = make_table(request.clone(), None, Effort { threads: 2 });
            let table = verified.expect("the paper's feasible case is verified").into_table(provenance);
            serde_json::to_string(&table).unwrap()
        })
    }

    fn at(text: &str) -> OffsetDateTime {
        crate::table::specification::parse_rfc3339("now", text).unwrap()
    }

    fn signed(payload: &str, alg: &str, seed: u8) -> (String, PinnedKey) {
        let key = SigningKey::from_bytes(&[seed; 32]);
        let kid = thumbprint(&key.verifying_key());
        let header = serde_json::json!({"alg": alg, "kid": kid}).to_string();
        let input = format!("{}.{}", URL_SAFE_NO_PAD.encode(header), URL_SAFE_NO_PAD.encode(payload));
        let sig = URL_SAFE_NO_PAD.encode(key.sign(input.as_bytes()).to_bytes());
        (format!("{input}.{sig}"), PinnedKey { kid, key: key.verifying_key() })
    }

    fn failed(report: &VerifyReport) -> Vec<&'static str> {
        report.checks.iter().filter(|c| !c.holds).map(|c| c.name).collect()
    }

    const NOW: &str = "2027-06-01T00:00:00Z";

    #[test]
    fn a_fresh_table_is_accepted_with_either_algorithm_name() {
        for alg in ["EdDSA", "Ed25519"] {
            let (jws, key) = signed(table_json(), alg, 1);
            let r = verify(&jws, &[key], at(NOW), Policy::default());
            assert!(r.accepted, "{r:?}");
            assert_eq!(r.not_after.as_deref(), Some("2030-01-01T00:00:00Z"));
        }
    }

    #[test]
    fn unknown_keys_bad_algorithms_and_altered_bytes_are_rejected() {
        let (jws, key) = signed(table_json(), "EdDSA", 1);
        let (_, other) = signed(table_json(), "EdDSA", 2);
        let r = verify(&jws, std::slice::from_ref(&other), at(NOW), Policy::default());
        assert_eq!(failed(&r), ["key"]);
        assert!(r.reasons[0].contains("unknown key"));
        // A pinned kid with a different key behind it: the signature fails.
        let impostor = PinnedKey { kid: key.kid.clone(), key: other.key };
        assert_eq!(failed(&verify(&jws, &[impostor], at(NOW), Policy::default())), ["signature"]);
        let (none, _) = signed(table_json(), "none", 1);
        assert_eq!(
            failed(&verify(&none, std::slice::from_ref(&key), at(NOW), Policy::default())),
            ["algorithm"]
        );
        for part in [1, 2] {
            let mut parts: Vec<String> = jws.split('.').map(str::to_string).collect();
            let mut bytes = URL_SAFE_NO_PAD.decode(&parts[part]).unwrap();
            bytes[7] ^= 0x20;
            parts[part] = URL_SAFE_NO_PAD.encode(bytes);
            let r = verify(&parts.join("."), std::slice::from_ref(&key), at(NOW), Policy::default());
            assert_eq!(failed(&r), ["signature"], "part {part}");
        }
        assert_eq!(failed(&verify("a.b", &[key], at(NOW), Policy::default())), ["format"]);
    }

    #[test]
    fn edited_gains_fail_the_certificate_even_when_signed() {
        let mut t: serde_json::Value = serde_json::from_str(table_json()).unwrap();
        t["controller"]["gains"][4][1][1] = serde_json::json!(40.0);
        t["observer"]["gains"][0][0][0] = serde_json::json!(-5.0);
        let (jws, key) = signed(&t.to_string(), "EdDSA", 1);
        let r = verify(&jws, &[key], at(NOW), Policy::default());
        assert_eq!(
            failed(&r),
            ["controller_certificate", "observer_certificate", "exact_certificate"],
            "{r:?}"
        );
    }

    #[test]
    fn an_edited_specification_breaks_the_identity() {
        let mut t: serde_json::Value = serde_json::from_str(table_json()).unwrap();
        t["not_after"] = serde_json::json!("2100-01-01T00:00:00Z");
        let (jws, key) = signed(&t.to_string(), "EdDSA", 1);
        assert_eq!(failed(&verify(&jws, &[key], at(NOW), Policy::default())), ["identity"]);
    }

    #[test]
    fn expiry_is_checked_against_now() {
        let (jws, key) = signed(table_json(), "EdDSA", 1);
        let keys = [key];
        assert!(
            verify(&jws, &keys, at("2030-01-01T00:00:00Z"), Policy::default()).accepted,
            "valid up to not_after"
        );
        let r = verify(&jws, &keys, at("2030-01-01T00:00:01Z"), Policy::default());
        assert_eq!(failed(&r), ["expiry"]);
        assert!(r.reasons[0].contains("expired at 2030-01-01T00:00:00Z"));
        assert!(
            verify(
                &jws,
                &keys,
                at("2030-01-01T00:00:01Z"),
                Policy { allow_expired: true, ..Policy::default() }
            )
            .accepted
        );
    }

    /// A GET document is verified only when its unsigned `id` and `table` are the JWS payload's
    /// (numbers as doubles, so a re-serialized document still agrees); one edited gain beside an
    /// intact signature fails the `document` check, which names the place and both values.
    #[test]
    fn a_document_whose_unsigned_table_differs_from_its_jws_fails() {
        let (jws, key) = signed(table_json(), "EdDSA", 1);
        let table: serde_json::Value = serde_json::from_str(table_json()).unwrap();
        let doc = |table: &serde_json::Value| {
            serde_json::json!({"id": table["id"], "table": table, "jws": jws}).to_string()
        };
        let keys = [key];
        let compact = SignedInput::parse(&jws).unwrap();
        assert_eq!(compact.mismatch(), None);
        let r = verify_input(&compact, &keys, at(NOW), Policy::default());
        assert!(r.accepted && r.checks.iter().all(|c| c.name != "document"), "{r:?}");
        let intact = SignedInput::parse(&doc(&table)).unwrap();
        assert_eq!(intact.mismatch(), None);
        let r = verify_input(&intact, &keys, at(NOW), Policy::default());
        assert!(r.accepted && r.checks[0].name == "document" && r.checks[0].holds, "{r:?}");
        let mut edited = table.clone();
        let signed_gain = edited["controller"]["gains"][0][0][0].clone();
        edited["controller"]["gains"][0][0][0] = serde_json::json!(123.456);
        edited["predictor"]["gain"] = serde_json::json!(99.0);
        let input = SignedInput::parse(&doc(&edited)).unwrap();
        let detail = input.mismatch().expect("a mismatch");
        assert!(
            detail.contains(&format!(
                "table.controller.gains[0][0][0] (123.456 unsigned, {signed_gain} signed)"
            )) && detail.contains("and 1 more (table.predictor.gain)"),
            "{detail}"
        );
        let r = verify_input(&input, &keys, at(NOW), Policy::default());
        assert_eq!(failed(&r), ["document"], "{r:?}");
        assert_eq!(input.payload_table().unwrap().controller.gains[0][0][0], signed_gain.as_f64().unwrap());
        let other_id = serde_json::json!({"id": "0", "table": table, "jws": jws}).to_string();
        assert!(SignedInput::parse(&other_id).unwrap().mismatch().unwrap().contains("at id (\"0\" unsigned"));
        assert!(SignedInput::parse(&table.to_string()).unwrap_err().contains("no \"jws\""));
    }

    fn predictor_detail(r: &VerifyReport) -> &str {
        &r.checks.iter().find(|c| c.name == "predictor").expect("a predictor check").detail
    }

    fn signed_and_verified(t: &serde_json::Value) -> VerifyReport {
        let (jws, key) = signed(&t.to_string(), "EdDSA", 1);
        verify(&jws, &[key], at(NOW), Policy::default())
    }

    #[test]
    fn a_fresh_tables_predictor_holds() {
        let r = signed_and_verified(&serde_json::from_str(table_json()).unwrap());
        assert!(r.accepted, "{r:?}");
        let detail = predictor_detail(&r);
        assert!(detail.starts_with("l tau = 0.36787944117144") && detail.contains("< pi/2"), "{detail}");
    }

    /// The predictor edited and signed again: the signature, identity and certificates hold (the
    /// predictor is not in them), the predictor check alone refuses it and says what it found.
    #[test]
    fn an_unstable_or_inconsistent_predictor_is_refused_even_when_signed() {
        use serde_json::{json, Value};
        let table: Value = serde_json::from_str(table_json()).unwrap();
        let tau = table["predictor"]["tau"].as_f64().unwrap();
        let l = 1.62 / tau;
        let lt = l * tau;
        let unstable = crate::model::predictor::analyze(tau, Some(l));
        assert!(!unstable.stable && unstable.rightmost_root.unwrap().re > 0.0);
        // A root of s + l e^(-s tau) = 0 on a branch left of the rightmost (Im s tau near 7.46).
        let l0 = table["predictor"]["gain"].as_f64().unwrap();
        let mut other = Complex::new(-20.0 / tau, 8.0 / tau);
        for _ in 0..100 {
            let e = (-other * tau).exp();
            other -= (other + e * l0) / (Complex::new(1.0, 0.0) - e * (l0 * tau));
        }
        assert!((other * tau).im > std::f64::consts::PI && other.re < 0.0, "{other}");
        type Edit = Box<dyn Fn(&mut Value)>;
        let cases: Vec<(&str, Edit, Vec<String>)> = vec![
            (
                "gain raised, analysis as published",
                Box::new(move |t| {
                    t["predictor"]["gain"] = json!(l);
                    t["predictor"]["analysis"]["gain"] = json!(l);
                }),
                vec![
                    format!("l tau = {lt} >= pi/2 (l = {l} 1/s, tau = {tau} s): the delayed loop phi' = -l phi(t - tau) is unstable"),
                    "gain_delay_product 0.36787944117144".into(),
                    "does not solve s + l e^(-s tau) = 0".into(),
                    "the table says stable = true, the published l and tau give false".into(),
                ],
            ),
            (
                "gain raised, analysis that of the raised gain",
                Box::new(move |t| {
                    t["predictor"]["gain"] = json!(l);
                    t["predictor"]["analysis"] = serde_json::to_value(&unstable).unwrap();
                }),
                vec![
                    format!("l tau = {lt} >= pi/2"),
                    "the rightmost root has Re(s) = ".into(),
                    "the specification prescribes tau = 0.132 s and gain 2.78696546342".into(),
                ],
            ),
            (
                "stable flipped",
                Box::new(|t| t["predictor"]["analysis"]["stable"] = json!(false)),
                vec!["the table says stable = false, the published l and tau give true".into()],
            ),
            (
                "gain removed",
                Box::new(|t| t["predictor"]["gain"] = Value::Null),
                vec!["no gain for the delay tau = 0.132 s > 0: no predictor would compensate".into()],
            ),
            (
                "gain and its analysis removed",
                Box::new(|t| {
                    t["predictor"]["gain"] = Value::Null;
                    let a = &mut t["predictor"]["analysis"];
                    for k in ["gain", "gain_delay_product", "rightmost_root", "decay_rate", "largest_tolerated_delay"] {
                        a[k] = Value::Null;
                    }
                    a["gain_source"] = json!("no_delay");
                }),
                vec!["no gain for the delay tau = 0.132 s > 0".into()],
            ),
            (
                "negative delay",
                Box::new(|t| {
                    t["predictor"]["tau"] = json!(-0.132);
                    t["predictor"]["analysis"]["tau"] = json!(-0.132);
                }),
                vec!["tau = -0.132 s is not a finite delay >= 0".into()],
            ),
            (
                "root moved",
                Box::new(|t| {
                    let re = t["predictor"]["analysis"]["rightmost_root"]["re"].as_f64().unwrap();
                    t["predictor"]["analysis"]["rightmost_root"]["re"] = json!(re * 1.001);
                    t["predictor"]["analysis"]["decay_rate"] = json!(-re * 1.001);
                }),
                vec!["the rightmost root -7.58".into(), "does not solve s + l e^(-s tau) = 0".into()],
            ),
            (
                "a root that is not the rightmost",
                Box::new(move |t| {
                    t["predictor"]["analysis"]["rightmost_root"] = json!({"re": other.re, "im": other.im});
                    t["predictor"]["analysis"]["decay_rate"] = json!(-other.re);
                }),
                vec!["the published root is not the rightmost: s tau = -3.088".into()],
            ),
        ];
        for (name, edit, expected) in cases {
            let mut t = table.clone();
            edit(&mut t);
            let r = signed_and_verified(&t);
            assert_eq!(failed(&r), ["predictor"], "{name}: {r:?}");
            let detail = predictor_detail(&r);
            assert!(detail.starts_with(&expected[0]), "{name}: {detail}");
            for e in &expected {
                assert!(detail.contains(e.as_str()), "{name}: {e:?} in {detail}");
            }
            assert!(r.reasons[0].starts_with("predictor: "), "{name}: {:?}", r.reasons);
        }
    }

    /// With no delay the specification may still give a gain: the loop phi' = -l phi then
    /// decays for l > 0 (root -l), and the table the service makes of it holds.
    #[test]
    fn without_delay_a_given_gain_or_none_holds() {
        use crate::table::gain_table::Predictor;
        let table: GainTable = serde_json::from_str(table_json()).unwrap();
        let with = |gain: Option<f64>| {
            let mut t = table.clone();
            t.specification.specification.delay.tau = 0.0;
            t.specification.specification.delay.predictor_gain = gain;
            t.predictor = Predictor::from_spec(&t.specification.specification);
            t
        };
        let check = |t: &GainTable| {
            let mut checks = Checks(Vec::new());
            check_predictor(t, &mut checks);
            checks.0.pop().unwrap()
        };
        for gain in [None, Some(2.0)] {
            let c = check(&with(gain));
            assert!(c.holds, "{gain:?}: {c:?}");
        }
        let mut t = with(Some(2.0));
        t.specification.specification.delay.predictor_gain = None;
        let c = check(&t);
        assert!(
            !c.holds && c.detail.contains("the specification prescribes tau = 0 s and gain null"),
            "{c:?}"
        );
    }

    /// One entry moved to the first f64 at which an LMI fails, below the margin by less than
    /// f64 noise, and signed: the verifier refuses it by the exact proof, naming the LMI, whatever
    /// the f64 certificate says; one ulp back it is accepted. That the Python client draws the same
    /// line is the root crate's `tests/cli/offline_python.rs` (this crate starts no process).
    #[test]
    fn a_table_nudged_below_a_margin_fails_the_exact_certificate() {
        use crate::certificate::exact::nudge::nudge_below_margin;
        use crate::model::gains::PolytopeReport;
        use crate::model::polytope::Polytope;
        let table: GainTable = serde_json::from_str(table_json()).unwrap();
        let spec = table.specification.specification.clone().validate().unwrap();
        let report = PolytopeReport::new(&Polytope::from_spec(&spec));
        assert_eq!(report.premises, table.membership.premises);
        let nudged = nudge_below_margin(&spec, &report, &table.controller, &table.observer);
        let signed_with = |v: f64| {
            let (controller, observer) = nudged.with(v);
            let t = GainTable { controller, observer, ..table.clone() };
            signed(&serde_json::to_string(&t).unwrap(), "EdDSA", 1)
        };
        let (jws, key) = signed_with(nudged.fails_at);
        let r = verify(&jws, std::slice::from_ref(&key), at(NOW), Policy::default());
        let f = failed(&r);
        assert!(f.contains(&"exact_certificate"), "{r:?}");
        assert!(
            f.iter()
                .all(|n| ["exact_certificate", "controller_certificate", "observer_certificate"].contains(n)),
            "{f:?}"
        );
        let exact = r.checks.iter().find(|c| c.name == "exact_certificate").unwrap();
        assert!(exact.detail.contains(&nudged.target), "{}", exact.detail);
        let (good, good_key) = signed_with(nudged.holds_at);
        let g = verify(&good, std::slice::from_ref(&good_key), at(NOW), Policy::default());
        assert!(g.checks.iter().any(|c| c.name == "exact_certificate" && c.holds), "{g:?}");
    }
}
