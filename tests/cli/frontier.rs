//! `pdc-gains frontier`: the JSON on stdout, the plot in a file, bad grids refused, and the same
//! numbers as the service's `POST /v1/frontiers`.

use crate::common::server::Server;
use crate::common::{fixture, read_fixture, run_cli};
use serde_json::{json, Value};

#[test]
fn the_frontier_command_prints_the_points_and_writes_the_plot() {
    let dir = tempfile::tempdir().unwrap();
    let svg = dir.path().join("frontier.svg");
    let spec = fixture("paper-feasible/request.json");
    let (spec, svg_arg) = (spec.to_str().unwrap(), svg.to_str().unwrap());
    let (code, out, stderr) = run_cli(&["frontier", spec, "--points", "3", "--svg", svg_arg]);
    assert_eq!(code, 0, "{stderr}");
    assert_eq!(out["points"].as_array().map(Vec::len), Some(3), "{out}");
    assert!(out["largest_decay_rate"].as_f64().unwrap() > out["requested"]["decay_rate"].as_f64().unwrap());
    assert_eq!(out["margin"], "1/1000000", "the margin every number is about");
    let plot = std::fs::read_to_string(&svg).unwrap();
    assert!(plot.starts_with("<svg") && plot.contains("request"), "the request is marked");

    for bad in ["0", "1", "33"] {
        let (code, _, stderr) = run_cli(&["frontier", spec, "--points", bad]);
        assert_eq!(code, 2, "{bad}: {stderr}");
        assert!(stderr.contains("points"), "{stderr}");
    }
}

/// The same frontier from the command line and from `POST /v1/frontiers`, to the bit: the CLI
/// runs on up to 4 threads (2 on the 2-core machine), the service on 1, and the searches used to
/// probe one decay rate per thread each round, so the two answered 0.0877915 and 0.0877930 for
/// the same largest decay rate. Every member the CLI prints is compared (the HTTP document adds
/// its plot and the specification's hash).
#[test]
fn the_command_line_and_the_service_give_the_same_frontier() {
    let spec_path = fixture("paper-feasible/request.json");
    let (code, cli, stderr) = run_cli(&["frontier", spec_path.to_str().unwrap(), "--points", "4"]);
    assert_eq!(code, 0, "{stderr}");
    let members = cli.as_object().expect("a JSON object");
    for key in ["margin", "largest_decay_rate", "points", "observer_largest_decay_rate"] {
        assert!(members.contains_key(key), "{key} in {cli}");
    }

    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(dir.path(), &[]);
    let spec = read_fixture("paper-feasible/request.json");
    let response = server.post("/v1/frontiers", &json!({"specification": spec, "points": 4}).to_string());
    assert_eq!(response.status(), 200);
    let http: Value = response.json().unwrap();
    for (key, value) in members {
        assert_eq!(&http[key], value, "{key}: HTTP {} against CLI {value}", http[key]);
    }
}
