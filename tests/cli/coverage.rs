//! `synth` on a request whose proof must cover e(0) (`require_ellipsoid_in_box`) where no
//! certificate does: the infeasible answer names the way forward, the largest coverable fraction,
//! and what a synthesis at it gives; checked here against a synthesis of our own at that fraction.

use crate::common::{read_fixture, run_cli, temp_json};
use pdc_core::{from_json, synthesize, Coverage, Outcome, Specification};
use serde_json::Value;

fn numbers(v: &Value) -> Vec<f64> {
    v.as_array().expect("an array").iter().map(|x| x.as_f64().expect("a number")).collect()
}

#[test]
fn a_request_that_must_cover_its_start_answers_with_the_coverable_fraction() {
    let mut request = read_fixture("paper-feasible/request.json");
    request["require_ellipsoid_in_box"] = Value::Bool(true);
    let (_dir, path) = temp_json(&request);
    let (code, out, err) = run_cli(&["synth", path.to_str().unwrap()]);
    // Proven infeasible (the sigma^2 bound of the largest-margin point's dual, above the request:
    // an answer is never undecided here), naming the box, with the fraction a synthesis certifies.
    assert_eq!((code, out["status"].as_str()), (1, Some("infeasible")), "{err}");
    assert_eq!(out["failed"][0]["condition"], "ellipsoid_in_box", "{out}");
    assert!(out["failed"][0]["reason"].as_str().unwrap().contains("cover"), "{out}");

    let nearest = &out["nearest_feasible"];
    let fraction = &nearest["initial_error_fraction"];
    let t = fraction["fraction"].as_f64().expect("a fraction");
    assert!(t > 0.0 && t < 1.0 && t <= fraction["solver_optimum"].as_f64().unwrap(), "{fraction}");
    let e0 = numbers(&request["input_limit"]["initial_error"]);
    let scaled = numbers(&fraction["initial_error"]);
    for (s, e) in scaled.iter().zip(&e0) {
        assert!((s - t * e).abs() <= 1e-15 * e.abs(), "{fraction}");
    }

    // The summary is that of a synthesis at t e(0) with the box required: ours agrees.
    let summary = &nearest["at_initial_error_fraction"];
    assert_eq!((&summary["certified"], summary["verdict"].as_str()), (&Value::Bool(true), Some("covered")));
    let mut at: Specification = from_json(&request.to_string()).unwrap();
    at.input_limit.initial_error = [scaled[0], scaled[1], scaled[2]];
    let Outcome::Certified(s) = synthesize(&at.validate().unwrap()) else { panic!("t e(0) must certify") };
    assert_eq!(s.verdict, Coverage::Covered);
    assert_eq!(summary["covered_level"].as_f64(), Some(s.guarantee.covered_level));
    assert_eq!(summary["initial_error_level"].as_f64(), Some(s.guarantee.initial_error_level));
    assert!(s.guarantee.initial_error_level <= s.guarantee.covered_level);
}
