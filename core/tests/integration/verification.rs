//! The verification a table is signed with: seeded scenarios with noise, a delay band and
//! initial errors where the certificate promises convergence; a reference inside the polytope;
//! field-named refusals of bad settings.

use nalgebra::{Matrix3, Vector3};
use pdc_core::VerifiedTable;
use pdc_core::{make_table, Effort, Provenance, Refusal, SolverInfo, TableSpecification, TrajectoryRequest};
use serde_json::{json, Value};
use std::collections::HashSet;

fn feasible() -> Value {
    serde_json::from_str(include_str!("../../../fixtures/paper-feasible/request.json")).unwrap()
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
    // Every drawn delay inside the band, every drawn error inside the level set the method
    // promises, e' X^-1 e <= level, recomputed here with nalgebra's inverse of the published X
    // (the draw maps by X's Cholesky factor): 1e-12 relative is rounding, not a wider set.
    let x = &table.synthesis().controller.lyapunov_x;
    let x = Matrix3::from_fn(|i, j| x[i][j]);
    let x_inv = x.try_inverse().expect("X is positive definite");
    let level = v["scenarios"]["level"].as_f64().unwrap();
    assert_eq!(level, table.synthesis().guarantee.covered_level);
    for s in &list[1..] {
        let d = s["delay"].as_f64().unwrap();
        assert!((0.132 * 0.75 - 5e-4..=0.132 * 1.25 + 5e-4).contains(&d), "delay {d}");
        let e: Vec<f64> =
            s["initial_error"].as_array().unwrap().iter().map(|c| c.as_f64().unwrap()).collect();
        let e = Vector3::new(e[0], e[1], e[2]);
        let v_e = e.dot(&(x_inv * e));
        assert!(v_e <= level * (1.0 + 1e-12), "scenario {}: e' X^-1 e = {v_e} > {level}", s["index"]);
        assert!((s["level"].as_f64().unwrap() - v_e).abs() <= 1e-12 * level, "{}", s["level"]);
        assert_eq!(s["covered"], true);
    }
    // The paper's e(0) is outside the covered region: scenario 0 is simulated, not covered.
    assert_eq!(list[0]["covered"], false);
    assert_eq!(v["scenarios"]["verdict"]["covered_scenarios"], list.len() - 1);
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
        serde_json::from_str(include_str!("../../../fixtures/trajectory/paper-1.73m.json")).unwrap();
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

fn scaled(factor: f64) -> Value {
    let mut request = feasible();
    for k in 0..3 {
        let e = request["input_limit"]["initial_error"][k].as_f64().unwrap();
        request["input_limit"]["initial_error"][k] = json!(factor * e);
    }
    request
}

/// Issue 23's acceptance: the paper's request with e(0) scaled by 0.2 is covered, and in every
/// scenario (all covered) the ideal case, sampled at each integration step, stays in the covered
/// region and decays at the proven rate; the verdict says so.
#[test]
fn the_paper_request_with_a_fifth_of_its_start_is_covered_and_its_ideal_runs_stay_covered() {
    let table = made(&scaled(0.2)).expect("verified");
    let g = &table.synthesis().guarantee;
    assert!(g.initial_error_covered, "{}", g.claim);
    let v = report(&table);
    let list = v["scenarios"]["list"].as_array().unwrap();
    let verdict = &v["scenarios"]["verdict"];
    assert_eq!(verdict["passed"], true, "{verdict}");
    assert_eq!(verdict["covered_scenarios"], list.len());
    assert_eq!(verdict["cases"]["ideal"]["passed"], true);
    assert_eq!(verdict["cases"]["predictor"]["role"], "prescribed");
    for s in list {
        assert_eq!(s["covered"], true, "scenario {}", s["index"]);
        let start = s["level"].as_f64().unwrap();
        let ideal = &s["ideal"];
        let top = ideal["max_level"].as_f64().unwrap();
        // Never above the covered level, nor above its own start (V decreases).
        assert!(top <= g.covered_level, "scenario {}: max V {top} > {}", s["index"], g.covered_level);
        assert!(top <= start * (1.0 + 1e-9), "scenario {}: max V {top} > V(e(0)) {start}", s["index"]);
        assert!(ideal["max_decay_ratio"].as_f64().unwrap() <= 1.0 + 1e-9, "{ideal}");
        assert!(ideal["max_feedback_input"].as_f64().unwrap() <= g.input_bound, "{ideal}");
        assert_eq!(s["time_outside_error_box"], 0.0);
        assert_eq!(s["time_over_input_limit"], 0.0);
    }
    // The nominal run's ideal trace, read independently: inside the box at every point kept.
    let b = feasible()["error_box"].clone();
    let bounds = [b["x"].as_f64().unwrap(), b["y"].as_f64().unwrap(), b["theta"].as_f64().unwrap()];
    assert_eq!(v["ideal"]["time_outside_error_box"], 0.0);
    assert!(v["ideal"]["max_position_error"].as_f64().unwrap() <= bounds[0].hypot(bounds[1]));
}

/// The seeds are strings of digits (RFC 7493): no integer above 2^53 anywhere in a whole table
/// (the integers a table has are counts, indices and rule numbers, far below it).
#[test]
fn no_integer_in_a_table_exceeds_two_to_the_53() {
    let table = made(&feasible()).unwrap();
    let v = report(&table);
    let seed = v["scenarios"]["seed"].as_str().expect("the seed is a string");
    assert!(seed.bytes().all(|b| b.is_ascii_digit()), "{seed}");
    assert!(seed.parse::<u64>().unwrap() > 1 << 53, "the hash-derived seed needs the string: {seed}");
    let provenance = Provenance {
        service_version: "test".into(),
        solver: SolverInfo::clarabel(),
        specification_hash: "0".repeat(64),
        created_at: "2026-01-01T00:00:00Z".into(),
        key_id: "test".into(),
    };
    let whole = serde_json::to_value(table.into_table(provenance)).unwrap();
    let mut integers = 0;
    walk(&whole, "", &mut |path, n| {
        integers += 1;
        if let Some(u) = n.as_u64() {
            assert!(u <= 1 << 53, "{path} = {u}");
        } else if let Some(i) = n.as_i64() {
            assert!(i.unsigned_abs() <= 1 << 53, "{path} = {i}");
        }
    });
    assert!(integers > 10, "the walk saw the table's integers ({integers})");
    // A request's seed is read as digits or as an integer, exactly, and published as digits.
    let mut request = feasible();
    request["simulation"] =
        json!({"noise": {"position_std": 0.002, "heading_std": 0.01, "seed": "18446744073709551615"}});
    let v = report(&made(&request).unwrap());
    assert_eq!(v["scenarios"]["seed"], "18446744073709551615");
    assert_eq!(v["scenarios"]["list"][1]["noise_seed"], "0");
    request["simulation"]["noise"]["seed"] = json!(9007199254740993u64);
    let spec = TableSpecification::from_json(&request.to_string()).unwrap();
    let published = serde_json::to_value(&spec).unwrap();
    assert_eq!(published["simulation"]["noise"]["seed"], "9007199254740993", "2^53 + 1 kept exactly");
    // The id does not depend on how the seed was written: the hash reads it as the integer it is.
    request["simulation"]["noise"]["seed"] = json!("9007199254740993");
    assert_eq!(TableSpecification::from_json(&request.to_string()).unwrap().hash(), spec.hash());
}

/// Every integer number in `v`, with its JSON path.
fn walk(v: &Value, path: &str, f: &mut impl FnMut(&str, &serde_json::Number)) {
    match v {
        Value::Number(n) if n.is_u64() || n.is_i64() => f(path, n),
        Value::Array(a) => a.iter().enumerate().for_each(|(i, x)| walk(x, &format!("{path}[{i}]"), f)),
        Value::Object(o) => o.iter().for_each(|(k, x)| walk(x, &format!("{path}.{k}"), f)),
        _ => {}
    }
}

/// A table for a robot: its verification runs the robot's control period and wheel servos (the
/// ideal case stays the certificate's kinematic loop), records the robot, and the table's C
/// header and runtime carry its control period. The lag is what the ideal plant missed: the
/// predictor's tracking-phase RMS grows from a fraction of a millimetre to several (a MuJoCo
/// robot with 30 ms servos at 100 Hz measured 7-8 mm), and a servo twice as slow costs more.
#[test]
fn a_table_for_a_robot_is_verified_on_its_dynamics_and_says_so() {
    let tracking = |request: &Value| {
        let table = made(request).expect("verified");
        let v = report(&table);
        (v["predictor"]["rms_position_error_tracking"].as_f64().unwrap(), v, table)
    };
    let (ideal, plain, _) = tracking(&feasible());
    let mut request = feasible();
    request["simulation"] = json!({"robot": {}});
    let (robot, v, table) = tracking(&request);
    let mut slower = feasible();
    slower["simulation"] = json!({"robot": {"actuator_time_constant": 0.06}});
    let (slow, _, _) = tracking(&slower);
    assert!(plain.get("robot").is_none(), "no robot part, none recorded");
    assert_eq!(v["robot"]["control_period"].as_f64(), Some(0.01));
    assert_eq!(v["robot"]["actuator_time_constant"].as_f64(), Some(0.03));
    assert!(
        robot > 10.0 * ideal && slow > 1.5 * robot,
        "tracking RMS: ideal {ideal}, robot {robot}, slower {slow}"
    );
    // The ideal case is the proof's loop either way: the same numbers with and without a robot.
    assert_eq!(v["ideal"], plain["ideal"]);
    assert_eq!(table.verification().control_period(), 0.01);
    eprintln!("predictor tracking RMS: ideal plant {ideal:.2e} m, default robot {robot:.2e} m, 60 ms servos {slow:.2e} m");
    // A control period that is not a whole number of integration steps is refused by name.
    let mut uneven = feasible();
    uneven["simulation"] = json!({"robot": {"control_period": 0.0105}});
    let err = TableSpecification::from_json(&uneven.to_string())
        .and_then(|r| r.validate().map(|_| ()))
        .expect_err("refused");
    assert_eq!(err.field, "simulation.robot.control_period", "{err}");
}
