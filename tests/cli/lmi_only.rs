//! `synth --lmi-only`: the synthesis and its certificate, without the verification.

use crate::common::{fixture, read_fixture, run_cli, temp_json};
use pdc_core::{from_json, synthesize, Outcome, Specification};
use serde_json::Value;

fn lmi_only(rel: &str) -> (i32, Value) {
    let (code, out, err) = run_cli(&["synth", "--lmi-only", fixture(rel).to_str().unwrap()]);
    assert!(out.is_object(), "{err}");
    (code, out)
}

fn no_verification(out: &Value) {
    assert!(out.get("verification").is_none() && out.get("verification_failed").is_none(), "{out}");
}

/// The certified gains are those `synth` prints, their certificate holds, and the given-gains
/// certification (which solves for its own Lyapunov matrix) accepts them too.
#[test]
fn a_feasible_request_prints_certified_gains_and_no_verification() {
    let (code, out) = lmi_only("paper-feasible/request.json");
    assert_eq!((code, out["status"].as_str()), (0, Some("certified")));
    no_verification(&out);
    assert_eq!(out["certificate"]["holds"], true);
    assert_eq!(out["certificate"]["exact"]["holds"], true);

    let (code, full, _) = run_cli(&["synth", fixture("paper-feasible/request.json").to_str().unwrap()]);
    assert_eq!(code, 0);
    assert!(full.get("verification").is_some());
    for key in ["status", "polytope", "controller", "observer"] {
        assert_eq!(out[key], full[key], "{key}");
    }

    let mut given = read_fixture("paper-feasible/request.json");
    given["controller_gains"] = out["controller"]["gains"].clone();
    given["observer_gains"] = out["observer"]["gains"].clone();
    let (_dir, path) = temp_json(&given);
    let (code, report, err) = run_cli(&["certify", path.to_str().unwrap()]);
    assert_eq!((code, &report["holds"]), (0, &Value::Bool(true)), "{err}");
}

/// The nearest settings are those `synth` prints, and a synthesis at each is certified.
#[test]
fn an_infeasible_request_prints_certified_nearest_settings() {
    let (code, out) = lmi_only("paper/request.json");
    assert_eq!((code, out["status"].as_str()), (1, Some("infeasible")));
    no_verification(&out);
    let (_, full, _) = run_cli(&["synth", fixture("paper/request.json").to_str().unwrap()]);
    assert_eq!(out["failed"], full["failed"]);
    assert_eq!(out["nearest_feasible"], full["nearest_feasible"]);

    let spec: Specification =
        from_json(&std::fs::read_to_string(fixture("paper/request.json")).unwrap()).unwrap();
    let certified = |s: Specification| matches!(synthesize(&s.validate().unwrap()), Outcome::Certified(r) if r.certificate.holds);
    let mut at = spec.clone();
    at.input_limit.sigma_squared = out["nearest_feasible"]["sigma_squared"].as_f64().unwrap();
    assert!(certified(at));
    let mut at = spec;
    at.decay_rate = out["nearest_feasible"]["decay_rate"].as_f64().unwrap();
    assert!(certified(at));
}

#[test]
fn bad_input_is_exit_2() {
    let mut bad = read_fixture("paper/request.json");
    bad["error_box"]["theta"] = Value::from(3.2);
    let (_dir, path) = temp_json(&bad);
    let (code, out, err) = run_cli(&["synth", "--lmi-only", path.to_str().unwrap()]);
    assert_eq!((code, out), (2, Value::Null));
    assert!(err.contains("error_box.theta"), "{err}");
}
