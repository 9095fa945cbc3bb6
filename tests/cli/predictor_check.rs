//! The robot-side re-check of the predictor observer (issue 25): `pdc-gains verify` and
//! `examples/client.py` refuse a table whose gain l and delay tau violate 0 < l tau < pi/2, whose
//! published analysis (l tau, the `stable` flag, the rightmost root of s + l e^(-s tau) = 0) is
//! not that of its gain and delay, or that has no gain for a delay. Each tampered table is signed
//! again with the pinned key, so its signature (and, in Rust, its identity and certificates) still
//! hold: what refuses it is the `predictor` check itself, whose message names what it found.

use crate::common::{python, python_client_at_point, run_cli};
use nalgebra::Complex;
use serde_json::{json, Value};
use std::f64::consts::FRAC_PI_2;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// The paper's feasible case made into a table (not served: the pipeline alone), as JSON.
fn table() -> &'static Value {
    static TABLE: OnceLock<Value> = OnceLock::new();
    TABLE.get_or_init(|| {
        let table =
            crate::common::tables::paper_feasible_table(&[("not_after", json!("2100-01-01T00:00:00Z"))]);
        serde_json::to_value(table).unwrap()
    })
}

/// A key of our own, pinned by the JWKS written to `dir`.
struct Signer {
    keyring: pdc_gains::signing::Keyring,
    jwks: PathBuf,
}

fn signer(dir: &Path) -> Signer {
    let keyring = pdc_gains::signing::Keyring::open(&dir.join("data")).unwrap();
    let jwks = dir.join("jwks.json");
    std::fs::write(&jwks, serde_json::to_string(&keyring.jwks()).unwrap()).unwrap();
    Signer { keyring, jwks }
}

impl Signer {
    fn write(&self, dir: &Path, name: &str, table: &Value) -> PathBuf {
        let path = dir.join(format!("{name}.jws"));
        std::fs::write(&path, self.keyring.sign(table.to_string().as_bytes())).unwrap();
        path
    }
}

/// `pdc-gains verify FILE --jwks JWKS`: (exit code, report).
fn verify(file: &Path, jwks: &Path) -> (i32, Value) {
    let (code, report, stderr) =
        run_cli(&["verify", file.to_str().unwrap(), "--jwks", jwks.to_str().unwrap()]);
    assert!(code == 0 || stderr.contains("rejected: "), "{stderr}");
    (code, report)
}

fn check<'a>(report: &'a Value, name: &str) -> &'a Value {
    report["checks"].as_array().unwrap().iter().find(|c| c["name"] == name).unwrap_or(&Value::Null)
}

/// `examples/client.py --table FILE --jwks JWKS` at one point: (exit code, its JSON answer).
fn client(file: &Path, jwks: &Path) -> (i32, Value) {
    let (code, answer, stderr) = python_client_at_point(file, jwks, &[]);
    assert!(code == 0 || stderr.contains("rejected: "), "{answer} {stderr}");
    (code, answer)
}

/// The rightmost root of s + l e^(-s tau) = 0 for l tau just above pi/2, by Newton from i l (the
/// root crosses the imaginary axis at i pi/(2 tau) when l tau = pi/2).
fn unstable_root(l: f64, tau: f64) -> Complex<f64> {
    let mut s = Complex::new(0.0, l);
    for _ in 0..50 {
        let e = (-s * tau).exp();
        s -= (s + e * l) / (Complex::new(1.0, 0.0) - e * (l * tau));
    }
    assert!((s + (-s * tau).exp() * l).norm() < 1e-12 * l && s.re > 0.0 && (s * tau).im < 2.0, "{s}");
    s
}

#[test]
fn an_intact_tables_predictor_is_rechecked_by_verify_and_the_client() {
    let work = tempfile::tempdir().unwrap();
    let key = signer(work.path());
    let file = key.write(work.path(), "intact", table());
    let (code, report) = verify(&file, &key.jwks);
    assert_eq!(code, 0, "{report}");
    let predictor = check(&report, "predictor");
    assert_eq!(predictor["holds"], true, "{report}");
    let detail = predictor["detail"].as_str().unwrap();
    assert!(detail.starts_with("l tau = 0.367879441171442") && detail.contains("< pi/2"), "{detail}");
    if python() {
        let (code, answer) = client(&file, &key.jwks);
        assert_eq!((code, &answer["accepted"]), (0, &json!(true)), "{answer}");
    }
}

/// Each tampering, signed with the pinned key: `verify` fails the `predictor` check and no
/// other (the signature, identity and both certificates hold), and the client refuses it with a
/// `predictor:` reason; both messages say what was found.
#[test]
fn a_tampered_predictor_is_refused_by_verify_and_the_client() {
    let work = tempfile::tempdir().unwrap();
    let w = work.path();
    let key = signer(w);
    let intact = table();
    let tau = intact["predictor"]["tau"].as_f64().unwrap();
    let l = 1.1 * FRAC_PI_2 / tau;
    let lt = l * tau;
    assert!(lt >= FRAC_PI_2);
    let s = unstable_root(l, tau);
    let condition = format!("l tau = {lt} >= pi/2");
    let cases: Vec<(&str, Value, Vec<&str>)> = {
        let mut raised = intact.clone();
        raised["predictor"]["gain"] = json!(l);
        raised["predictor"]["analysis"]["gain"] = json!(l);
        let mut consistent = raised.clone();
        let a = &mut consistent["predictor"]["analysis"];
        a["gain_source"] = json!("given");
        a["gain_delay_product"] = json!(lt);
        a["stable"] = json!(false);
        a["rightmost_root"] = json!({"re": s.re, "im": s.im});
        a["decay_rate"] = json!(-s.re);
        a["largest_tolerated_delay"] = json!(FRAC_PI_2 / l);
        let mut flipped = intact.clone();
        flipped["predictor"]["analysis"]["stable"] = json!(false);
        let mut removed = intact.clone();
        removed["predictor"]["gain"] = Value::Null;
        vec![
            (
                "gain raised, analysis as published",
                raised,
                vec![&condition, "is unstable", "gain_delay_product 0.367879441171442", "stable = true"],
            ),
            (
                "gain raised, analysis that of the raised gain",
                consistent,
                vec![
                    &condition,
                    "is unstable",
                    "the rightmost root has Re(s) = ",
                    "the specification prescribes",
                ],
            ),
            (
                "stable flipped",
                flipped,
                vec!["the table says stable = false, the published l and tau give true"],
            ),
            ("gain removed", removed, vec!["no gain for the delay tau = 0.132 s > 0"]),
        ]
    };
    let python = python();
    for (i, (name, tampered, expected)) in cases.iter().enumerate() {
        let file = key.write(w, &format!("tampered-{i}"), tampered);
        let (code, report) = verify(&file, &key.jwks);
        assert_eq!(code, 1, "{name}: {report}");
        let failed: Vec<&Value> = report["checks"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|c| c["holds"] == false)
            .map(|c| &c["name"])
            .collect();
        assert_eq!(failed, [&json!("predictor")], "{name}: {report}");
        for holds in ["signature", "identity", "exact_certificate"] {
            assert_eq!(check(&report, holds)["holds"], true, "{name}: {holds} {report}");
        }
        let detail = check(&report, "predictor")["detail"].as_str().unwrap();
        assert!(detail.starts_with(expected[0]), "{name}: {detail}");
        for e in expected {
            assert!(detail.contains(e), "{name}: {e:?} in {detail}");
        }
        assert!(report["reasons"][0].as_str().unwrap().starts_with("predictor: "), "{name}: {report}");
        if python {
            let (code, answer) = client(&file, &key.jwks);
            assert_eq!((code, &answer["accepted"]), (1, &json!(false)), "{name}: {answer}");
            let reason = answer["reason"].as_str().unwrap();
            assert!(reason.starts_with(&format!("predictor: {}", expected[0])), "{name}: {reason}");
            for e in expected {
                assert!(reason.contains(e), "{name}: {e:?} in {reason}");
            }
        }
    }
}
