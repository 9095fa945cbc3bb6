//! Synthesis requests with a trajectory and simulation settings; verification by simulation.

use crate::common::{fixture, read_fixture, run_cli, temp_json};
use pdc_core::TableSpecification;
use serde_json::{json, Value};

fn with_trajectory() -> Value {
    let mut req = read_fixture("paper-feasible/request.json");
    req.as_object_mut().unwrap().remove("velocity_bounds");
    req["trajectory"] = read_fixture("trajectory/paper-1.73m.json");
    req
}

#[test]
fn velocity_bounds_may_come_from_the_trajectory() {
    let req = TableSpecification::from_json(&with_trajectory().to_string()).unwrap();
    let traj: pdc_core::TrajectoryRequest =
        serde_json::from_value(read_fixture("trajectory/paper-1.73m.json")).unwrap();
    assert_eq!(req.specification.velocity_bounds, traj.plan().unwrap().bounds());
    let valid = req.validate().unwrap();
    let reference = serde_json::to_value(&valid.reference).unwrap();
    assert_eq!((reference["source"].as_str(), reference["slow_down"].as_f64()), (Some("given"), Some(1.0)));
    // Bounds that are given win over the trajectory's.
    let mut given = with_trajectory();
    given["velocity_bounds"] = json!({"v_min": 0.01, "v_max": 1.0, "w_max": 4.0});
    let req = TableSpecification::from_json(&given.to_string()).unwrap();
    assert_eq!(req.specification.velocity_bounds.w_max, 4.0);
}

#[test]
fn nested_errors_name_the_nested_field() {
    let mut req = with_trajectory();
    req["trajectory"]["segments"][0]["start"]["z"] = json!(1.0);
    let err = TableSpecification::from_json(&req.to_string()).unwrap_err();
    assert!(err.field.starts_with("trajectory.segments[0]"), "{err}");
    let mut req = read_fixture("paper-feasible/request.json");
    req["simulation"] = json!({"step": -1.0});
    let err = TableSpecification::from_json(&req.to_string()).unwrap().validate().unwrap_err();
    assert_eq!(err.field, "simulation.step");
    let mut req = read_fixture("paper-feasible/request.json");
    req["simulation"] = json!({"stepp": 1.0});
    let err = TableSpecification::from_json(&req.to_string()).unwrap_err();
    assert!(err.field.starts_with("simulation") && err.reason.contains("stepp"), "{err}");
}

#[test]
fn synth_verifies_certified_gains_by_simulation() {
    let (_dir, path) = temp_json(&with_trajectory());
    let (code, out, err) = run_cli(&["synth", path.to_str().unwrap()]);
    assert_eq!(code, 0, "{err}");
    let v = &out["verification"];
    for case in ["ideal", "raw_delayed", "ts_observer", "predictor"] {
        assert!(v[case]["rms_position_error"].as_f64().is_some(), "{case}");
    }
    // Bounds taken from the trajectory fit it exactly: no slow-down.
    assert_eq!(v["fit"]["fits"], true);
    assert_eq!(v["slow_down"], 1.0);
    let (code, out, _) = run_cli(&["synth", fixture("paper/request.json").to_str().unwrap()]);
    assert_eq!((code, out.get("verification")), (1, None));
}

/// The specification part is parsed after the optional parts are split off: its errors must
/// still name the field, list every accepted top-level field for an unknown one, and carry no
/// line or column (those would point into text the client never sent).
#[test]
fn errors_of_the_specification_part_name_the_field_and_every_accepted_field() {
    let mut req = read_fixture("paper-feasible/request.json");
    req["bogus"] = json!(1);
    req["simulation"] = json!({"step": 0.001});
    let err = TableSpecification::from_json(&req.to_string()).unwrap_err();
    assert_eq!(err.field, "bogus");
    for accepted in ["velocity_bounds", "delay", "trajectory", "simulation", "not_after"] {
        assert!(err.reason.contains(&format!("`{accepted}`")), "{accepted} missing: {err}");
    }
    let mut req = read_fixture("paper-feasible/request.json");
    req["decay_rate"] = json!("fast");
    req["trajectory"] = read_fixture("trajectory/paper-1.73m.json");
    let err = TableSpecification::from_json(&req.to_string()).unwrap_err();
    assert_eq!(err.field, "decay_rate");
    assert!(err.reason.contains("invalid type") && !err.reason.contains("line"), "{err}");
}

/// `synth` exits 1 when certified gains fail the verification (the prescribed predictor case
/// diverges with Eq. 22's printed sign and noisy measurements), and 2 for an unstable
/// predictor gain, which is refused before any synthesis.
#[test]
fn the_cli_refuses_gains_that_fail_verification_and_unstable_predictors() {
    let mut req = read_fixture("paper-feasible/request.json");
    req["simulation"] = json!({
        "predictor_sign": "printed",
        "noise": {"position_std": 0.002, "heading_std": 0.01, "seed": 1}
    });
    let (_dir, path) = temp_json(&req);
    let (code, out, err) = run_cli(&["synth", path.to_str().unwrap()]);
    assert_eq!(code, 1, "{err}");
    assert_eq!(out["verification_failed"]["case"], "predictor");
    assert_eq!(out["verification"]["predictor"]["diverged"], true);
    let mut req = read_fixture("paper-feasible/request.json");
    req["delay"]["predictor_gain"] = json!(20.0);
    let (_dir, path) = temp_json(&req);
    let (code, _, err) = run_cli(&["synth", path.to_str().unwrap()]);
    assert_eq!(code, 2);
    assert!(err.contains("delay.predictor_gain"), "{err}");
}

/// A table's verification must simulate the case the table prescribes (the predictor when
/// tau > 0, else the TS observer); leaving it out is a field error, not an unverified table.
#[test]
fn the_verification_must_cover_the_prescribed_case() {
    let mut req = read_fixture("paper-feasible/request.json");
    req["simulation"] = json!({"cases": ["ideal", "ts_observer"]});
    let err = TableSpecification::from_json(&req.to_string()).unwrap().check_fields().unwrap_err();
    assert_eq!(err.field, "simulation.cases");
    assert!(err.reason.contains("`predictor`"), "{err}");
    req["delay"]["tau"] = json!(0.0);
    assert!(TableSpecification::from_json(&req.to_string()).unwrap().check_fields().is_ok(), "no delay");
    req["simulation"] = json!({"cases": ["ideal"]});
    let err = TableSpecification::from_json(&req.to_string()).unwrap().check_fields().unwrap_err();
    assert!(err.reason.contains("`ts_observer`"), "{err}");
}

/// Issue 22, item 11: a refusal names a field the request has. Velocity bounds too small for
/// any default reference were blamed on `velocity_bounds.max_tangential_acceleration` (a field
/// of the service's own steady reference); an observer decay rate whose certified gains exceed
/// what a table may hold, on `observer_gains[0][0][0]` (gains the request never gave).
#[test]
fn refusals_name_a_field_the_request_has() {
    let mut req = read_fixture("paper-feasible/request.json");
    req["velocity_bounds"]["v_min"] = json!(1e-300);
    req["velocity_bounds"]["v_max"] = json!(1e-300);
    let err = TableSpecification::from_json(&req.to_string()).unwrap().validate().unwrap_err();
    assert_eq!(err.field, "velocity_bounds", "{err}");
    let mut req = read_fixture("paper-feasible/request.json");
    req["observer"]["decay_rate"] = json!(1000.0);
    let (_dir, path) = temp_json(&req);
    let (code, _, err) = run_cli(&["synth", path.to_str().unwrap()]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("observer.decay_rate") && !err.contains("observer_gains"), "{err}");
    // The simulation route, synthesizing for its specification, names the nested field.
    let simulation = json!({"specification": req, "trajectory": read_fixture("trajectory/paper-1.73m.json")});
    let request: pdc_core::SimulationRequest = serde_json::from_value(simulation).unwrap();
    match pdc_core::simulate(&request, pdc_core::Effort { threads: 1 }) {
        Err(pdc_core::SimulationError::Invalid(e)) => {
            assert_eq!(e.field, "specification.observer.decay_rate", "{e}")
        }
        other => panic!("not refused: {:?}", other.map(|s| s.report)),
    }
}
