//! `pdc-gains synth` and `POST /v1/gain-tables` make a table in one place (`pdc_core::make_table`):
//! for the same request they give the same gains, certificate and verification.

use crate::common::server::{problem, Server};
use crate::common::{fixture, read_fixture, run_cli, temp_json};
use serde_json::{json, Value};

/// The value without its solver timings (`solve_time_s`), the one part that differs between two
/// runs of the same solve: everything else is deterministic (single-threaded BLAS, one case per
/// thread) and compared exactly.
fn without_timings(mut value: Value) -> Value {
    fn strip(v: &mut Value) {
        match v {
            Value::Object(map) => {
                map.remove("solve_time_s");
                map.values_mut().for_each(strip);
            }
            Value::Array(items) => items.iter_mut().for_each(strip),
            _ => {}
        }
    }
    strip(&mut value);
    value
}

#[test]
fn the_cli_and_the_service_make_the_same_table() {
    // The paper's feasible case, its bounds taken from a planned trajectory: the part where the
    // two fronts used to differ (planning, threads, the verdict).
    let mut request = read_fixture("paper-feasible/request.json");
    request.as_object_mut().unwrap().remove("velocity_bounds");
    request["trajectory"] = read_fixture("trajectory/paper-1.73m.json");
    let (_file, path) = temp_json(&request);
    let (code, cli, err) = run_cli(&["synth", path.to_str().unwrap()]);
    assert_eq!((code, cli["status"].as_str()), (0, Some("certified")), "{err}");

    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(dir.path(), &[]);
    let response = server.post("/v1/gain-tables", &request.to_string());
    assert_eq!(response.status().as_u16(), 201);
    let doc: Value = response.json().unwrap();
    let table = &doc["table"];
    for part in ["controller", "observer", "certificate", "verification"] {
        assert!(!cli[part].is_null(), "the CLI prints {part}");
        assert_eq!(without_timings(cli[part].clone()), without_timings(table[part].clone()), "{part}");
    }
    assert_eq!(cli["polytope"]["premises"], table["membership"]["premises"]);
    assert_eq!(cli["polytope"]["membership"], table["membership"]["definition"]);
    server.stop();
}

#[test]
fn the_cli_and_the_service_refuse_alike() {
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(dir.path(), &[]);
    // The paper's own numbers: infeasible, with the same nearest feasible settings.
    let paper = read_fixture("paper/request.json");
    let (code, cli, _) = run_cli(&["synth", fixture("paper/request.json").to_str().unwrap()]);
    assert_eq!((code, cli["status"].as_str()), (1, Some("infeasible")));
    let p = problem(server.post("/v1/gain-tables", &paper.to_string()), 422);
    assert_eq!(p["nearest_feasible"], cli["nearest_feasible"]);
    assert_eq!(p["failed"], cli["failed"]);
    // Certified gains whose prescribed case diverges (Eq. 22's printed sign, noisy measurements):
    // both refuse them, on the same evidence.
    let mut diverging = read_fixture("paper-feasible/request.json");
    diverging["simulation"] = json!({
        "predictor_sign": "printed",
        "noise": {"position_std": 0.002, "heading_std": 0.01, "seed": 1}
    });
    let (_file, path) = temp_json(&diverging);
    let (code, cli, err) = run_cli(&["synth", path.to_str().unwrap()]);
    assert_eq!((code, cli["verification_failed"]["case"].as_str()), (1, Some("predictor")), "{err}");
    let p = problem(server.post("/v1/gain-tables", &diverging.to_string()), 422);
    assert_eq!(p["type"], "urn:pdc-gains:problem:verification-failed", "{p}");
    assert!(p["detail"].as_str().unwrap().contains("predictor"), "{p}");
    assert_eq!(p["verification"], cli["verification"]);
    server.stop();
}
