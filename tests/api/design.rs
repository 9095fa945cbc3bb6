//! `POST /v1/frontiers`: the design frontier over HTTP, and its field-named refusals.

use crate::common::read_fixture;
use crate::common::server::{problem, Server};
use serde_json::{json, Value};

#[test]
fn a_frontier_is_answered_with_its_plot_and_bad_grids_are_refused_by_field() {
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(dir.path(), &[]);
    let spec = read_fixture("paper-feasible/request.json");
    let response = server.post("/v1/frontiers", &json!({"specification": spec, "points": 4}).to_string());
    assert_eq!(response.status(), 200);
    let f: Value = response.json().unwrap();
    let points = f["points"].as_array().unwrap();
    assert_eq!(points.len(), 4, "{f}");
    let top = f["largest_decay_rate"].as_f64().unwrap();
    assert_eq!(points[3]["decay_rate"].as_f64(), Some(top));
    assert_eq!(f["requested"]["decay_rate"], spec["decay_rate"]);
    assert!(f["svg"].as_str().unwrap().starts_with("<svg"), "an SVG plot");
    assert_eq!(f["specification_hash"].as_str().map(str::len), Some(64));
    // Nothing is stored.
    let tables: Value = server.get("/v1/gain-tables").json().unwrap();
    assert_eq!(tables["items"], json!([]));

    let refused = |body: Value, field: &str| {
        let p = problem(server.post("/v1/frontiers", &body.to_string()), 422);
        assert_eq!(p["field"], field, "{body}: {p}");
    };
    for bad in [json!(0), json!(33), json!("NaN"), json!(null), json!(1.5)] {
        refused(json!({"specification": spec, "points": bad}), "points");
    }
    let mut nan = spec.clone();
    nan["decay_rate"] = json!("NaN");
    refused(json!({"specification": nan}), "specification.decay_rate");
    refused(json!({"points": 4}), "specification");
    // Malformed JSON (a bare NaN is not JSON) is 400; no token is 401.
    problem(server.post("/v1/frontiers", r#"{"specification": {}, "points": NaN}"#), 400);
    let anonymous = server
        .client
        .post(server.url("/v1/frontiers"))
        .header("content-type", "application/json")
        .body(json!({"specification": spec}).to_string())
        .send()
        .unwrap();
    problem(anonymous, 401);
}
