//! `pdc-gains frontier`: the JSON on stdout, the plot in a file, bad grids refused.

use crate::common::{fixture, run_cli};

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
    let plot = std::fs::read_to_string(&svg).unwrap();
    assert!(plot.starts_with("<svg") && plot.contains("request"), "the request is marked");

    for bad in ["0", "1", "33"] {
        let (code, _, stderr) = run_cli(&["frontier", spec, "--points", bad]);
        assert_eq!(code, 2, "{bad}: {stderr}");
        assert!(stderr.contains("points"), "{stderr}");
    }
}
