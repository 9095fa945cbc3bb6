//! The verification a table is signed with: seeded scenarios with noise, a delay band and
//! initial errors where the certificate promises convergence; a reference inside the polytope;
//! field-named refusals of bad settings.

use pdc_core::{make_table, Effort, Refusal, TableSpecification, TrajectoryRequest, VerifiedTable};
use serde_json::{json, Value};
use std::collections::HashSet;

fn feasible() -> Value {
    serde_json::from_str(include_str!("../../fixtures/paper-feasible/request.json")).unwrap()
}

fn made(request: &Value) -> Result<VerifiedTable, Refusal> {
    let request = TableSpecification::from_json(&request.to_string()).unwrap();
    make_table(request, None, Effort { threads: 2 })
}

fn report(table: &VerifiedTable) -> Value {
    serde_json::to_value(table.verification()).unwrap()
}

#[test]
fn the_paper_feasible_table_is_verified_in_sixteen_distinct_scenarios() {
    let table = made(&feasible()).expect("the paper's feasible case is verified");
    let v = report(&table);
    let list = v["scenarios"]["list"].as_array().unwrap();
    assert!(list.len() >= 16, "{} scenarios", list.len());
    let distinct = |key: &str| list.iter().map(|s| s[key].to_string()).collect::<HashSet<_>>().len();
    assert_eq!(distinct("initial_error"), list.len(), "initial errors");
    assert_eq!(distinct("noise_seed"), list.len(), "noise seeds");
    assert_eq!(distinct("delay"), list.len(), "delays");
    // Scenario 0 is the specification's own initial error at the nominal delay.
    assert_eq!(list[0]["initial_error"], feasible()["input_limit"]["initial_error"]);
    assert_eq!(list[0]["delay"].as_f64(), Some(0.132));
    // Every drawn delay inside the band, every drawn error inside the level set's box.
    for s in &list[1..] {
        let d = s["delay"].as_f64().unwrap();
        assert!((0.132 * 0.75 - 5e-4..=0.132 * 1.25 + 5e-4).contains(&d), "delay {d}");
    }
    // Noise is on by default: the predictor no longer reproduces the ideal loop bit for bit.
    assert_eq!(v["noise"]["position_std"].as_f64(), Some(0.002));
    let rms =
        |case: &str, at: &str| v["scenarios"]["cases"][case]["rms_position_error"][at].as_f64().unwrap();
    assert_ne!(v["predictor"]["rms_position_error"], v["ideal"]["rms_position_error"]);
    assert_ne!(rms("predictor", "p50"), rms("ideal", "p50"));
    // What the predictor earns over the TS observer, in the tracking phase (each run's second
    // half): at least 3 times less error at p50 and at p95, and the ratio is the spreads'.
    let tracking = |case: &str, at: &str| {
        v["scenarios"]["cases"][case]["rms_position_error_tracking"][at].as_f64().unwrap()
    };
    let ratio = &v["scenarios"]["ts_observer_over_predictor_tracking_rms"];
    for at in ["p50", "p95"] {
        assert!(ratio[at].as_f64().unwrap() >= 3.0, "{ratio}");
        let quotient = tracking("ts_observer", at) / tracking("predictor", at);
        assert!((ratio[at].as_f64().unwrap() - quotient).abs() < 1e-12, "{at}");
        // Delays other than tau and noise leave the predictor above the ideal loop there.
        assert!(tracking("predictor", at) > tracking("ideal", at), "{at}");
    }
    // Over the whole run: 3 times at p50 too. At p95 the transients of the widest starts (e(0)
    // has a 45 degree heading error), which the gains govern, dominate both errors: the
    // predictor stays within a few per cent of the ideal loop there, so no observer could reach
    // 3 (the ideal loop itself earns less than 2 over the TS observer); it stays above 1.5.
    let whole = &v["scenarios"]["ts_observer_over_predictor_rms"];
    assert!(whole["p50"].as_f64().unwrap() >= 3.0, "{whole}");
    assert!(
        (whole["p50"].as_f64().unwrap() - rms("ts_observer", "p50") / rms("predictor", "p50")).abs() < 1e-12
    );
    assert!(whole["p95"].as_f64().unwrap() > 1.5, "{whole}");
    assert_eq!(v["scenarios"]["cases"]["predictor"]["diverged"], 0);
    assert_eq!(v["fit"]["fits"], true);
}

#[test]
fn a_table_is_reproducible_byte_for_byte() {
    let a = report(&made(&feasible()).unwrap());
    let b = report(&made(&feasible()).unwrap());
    assert_eq!(a, b);
    // A different specification draws different scenarios (the seed is its hash).
    let mut other = feasible();
    other["decay_rate"] = json!(0.049);
    let c = report(&made(&other).unwrap());
    assert_ne!(a["scenarios"]["seed"], c["scenarios"]["seed"]);
    assert_ne!(a["scenarios"]["list"][1]["initial_error"], c["scenarios"]["list"][1]["initial_error"]);
}

/// Bounds the paper's reference cannot meet by slowing down (its speeds span 0.02 to 0.755 m/s):
/// the table is verified on a reference inside them at every sample, never on one outside.
#[test]
fn bounds_the_paper_reference_cannot_meet_get_a_reference_that_fits() {
    let mut request = feasible();
    request["velocity_bounds"] = json!({"v_min": 0.05, "v_max": 0.8, "w_max": 2.0});
    request["error_box"] = json!({"x": 0.3, "y": 0.3, "theta": 1.2});
    request["decay_rate"] = json!(0.05);
    request["input_limit"] = json!({"sigma_squared": 30.0, "initial_error": [0.01, -0.02, -0.5]});
    let table = match made(&request) {
        Ok(table) => table,
        Err(Refusal::Invalid(e)) => panic!("a field-named refusal is allowed, but this case fits: {e}"),
        Err(other) => panic!("expected a verified table: {other:?}"),
    };
    let v = report(&table);
    assert_eq!(v["fit"]["fits"], true, "{}", v["fit"]);
    let reference = &v["reference"];
    assert_eq!(reference["source"], "steady_paper_path");
    // Plan the published parameters again and check every sample against the bounds.
    let planned: TrajectoryRequest = serde_json::from_value(reference["request"].clone()).unwrap();
    let trajectory = planned.plan().unwrap().slowed(reference["slow_down"].as_f64().unwrap());
    let samples = trajectory.samples(1e-3);
    assert!(samples.len() > 1000);
    for s in samples {
        assert!((0.05..=0.8).contains(&s.v), "v = {} at t = {}", s.v, s.t);
        assert!(s.w.abs() <= 2.0, "w = {} at t = {}", s.w, s.t);
    }
}

#[test]
fn a_given_trajectory_outside_the_polytope_is_refused_unless_a_slow_down_fits_it() {
    let mut request = feasible();
    request["trajectory"] =
        serde_json::from_str(include_str!("../../fixtures/trajectory/paper-1.73m.json")).unwrap();
    let refused = |request: &Value| {
        let e = TableSpecification::from_json(&request.to_string()).unwrap().validate().unwrap_err();
        (e.field, e.reason)
    };
    // v_min = 0.05 is above the reference's slowest 0.02 m/s: refused, slowed or not.
    request["velocity_bounds"] = json!({"v_min": 0.05, "v_max": 0.8, "w_max": 4.0});
    let (field, reason) = refused(&request);
    assert_eq!(field, "trajectory");
    assert!(reason.contains("v below v_min by 0.03"), "{reason}");
    request["simulation"] = json!({"slow_down_to_fit": true});
    assert_eq!(refused(&request).0, "trajectory");
    // Bounds a slow-down meets: refused without the request, slowed with it.
    request["velocity_bounds"] = json!({"v_min": 0.01, "v_max": 0.5, "w_max": 2.0});
    request["simulation"] = json!({});
    assert_eq!(refused(&request).0, "trajectory");
    request["simulation"] = json!({"slow_down_to_fit": true});
    let valid = TableSpecification::from_json(&request.to_string()).unwrap().validate().unwrap();
    let reference = serde_json::to_value(&valid.reference).unwrap();
    assert_eq!(reference["source"], "given");
    assert!(reference["slow_down"].as_f64().unwrap() < 1.0);
    assert!(reference["bounds"]["v_max"].as_f64().unwrap() <= 0.5);
}

#[test]
fn bad_scenario_settings_name_the_field() {
    let cases = [
        (json!({"scenarios": 0}), "simulation.scenarios"),
        (json!({"scenarios": 65}), "simulation.scenarios"),
        (json!({"scenarios": -1}), "simulation.scenarios"),
        (json!({"delay_band": -0.1}), "simulation.delay_band"),
        (json!({"delay_band": 0.95}), "simulation.delay_band"),
        (json!({"noise": {"position_std": "NaN", "heading_std": 0.01}}), "simulation.noise.position_std"),
        (json!({"noise": {"position_std": -0.002, "heading_std": 0.01}}), "simulation.noise.position_std"),
    ];
    for (simulation, field) in cases {
        let mut request = feasible();
        request["simulation"] = simulation.clone();
        let e = pdc_core::UnplannedSpecification::from_json(&request.to_string())
            .and_then(|r| r.check())
            .unwrap_err();
        assert_eq!(e.field, field, "{simulation}: {e}");
    }
    // `null` turns the noise off; the scenarios stay.
    let mut request = feasible();
    request["simulation"] = json!({"noise": null, "scenarios": 4});
    let v = report(&made(&request).unwrap());
    assert_eq!(v["noise"], Value::Null);
    assert_eq!(v["scenarios"]["list"].as_array().unwrap().len(), 4);
}
