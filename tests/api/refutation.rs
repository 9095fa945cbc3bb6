//! The 422 of an infeasible request carries its exact refutation and the margin, which both
//! re-checks accept (the core's through `pdc-gains verify`, and the Python client's); a stored
//! infeasibility without a refutation (an older version's) is never served again.
//!
//! An undecided answer cannot be provoked through the API with a fixed request (it is what a
//! synthesis answers when nothing converges, which no fixture is known to do): that it is its own
//! problem type and is never remembered is tested at unit level in `src/http/gain_tables.rs`
//! (`refusal_tests`).

use crate::common::server::{problem, Server};
use crate::common::{fixture, python, python_client as client, run_cli};

fn paper() -> String {
    std::fs::read_to_string(fixture("paper/request.json")).unwrap()
}

#[test]
fn the_422_of_an_infeasible_request_carries_its_refutation_and_both_rechecks_accept_it() {
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(dir.path(), &[]);
    let p = problem(server.post("/v1/gain-tables", &paper()), 422);
    assert_eq!(p["type"], "urn:pdc-gains:problem:infeasible");
    assert_eq!(p["margin"], "1/1000000");
    assert_eq!(p["failed"][0]["condition"], "lemma2_input_limit");
    let r = &p["refutation"];
    assert_eq!(r["kind"], "sigma_squared_bound", "{p}");
    assert!(r["sigma_squared_lower_bound"].as_f64().unwrap() > 5.0);
    let statement = r["statement"].as_str().unwrap();
    assert!(p["detail"].as_str().unwrap().contains(statement), "the detail says what is proven: {p}");
    // The same answer as the CLI's, and re-checked by both implementations.
    let (_, cli, _) = run_cli(&["synth", fixture("paper/request.json").to_str().unwrap()]);
    assert_eq!(p["refutation"], cli["refutation"]);
    let body = dir.path().join("answer.json");
    std::fs::write(&body, p.to_string()).unwrap();
    let (code, report, stderr) = run_cli(&["verify", body.to_str().unwrap()]);
    assert_eq!((code, report["refutation"].as_str()), (0, Some("proven")), "{stderr}");
    if python() {
        let (code, report, stderr) = client(&["--check-refutation", body.to_str().unwrap()]);
        assert_eq!((code, report["refutation"].as_str()), (0, Some("proven")), "{stderr}");
        // The client's own request: the 422 is believed only once re-checked, and about it.
        let token = dir.path().join("api-token");
        let spec = fixture("paper/request.json");
        let args = [
            "--base",
            &server.base,
            "--create",
            spec.to_str().unwrap(),
            "--token-file",
            token.to_str().unwrap(),
        ];
        let (code, report, stderr) = client(&args);
        assert_eq!((code, report["infeasible"].as_str()), (1, Some("proven")), "{report} {stderr}");
        assert!(stderr.contains(&format!("proven infeasible: {statement}")), "{stderr}");
    }
    // A proven answer is remembered: the same body again.
    assert_eq!(problem(server.post("/v1/gain-tables", &paper()), 422), p);
    server.stop();
}

#[test]
fn a_stored_answer_without_a_refutation_is_not_served_again() {
    let dir = tempfile::tempdir().unwrap();
    // The store is made by a first start.
    Server::start(dir.path(), &[]).stop();
    let request = pdc_core::UnplannedSpecification::from_json(&paper()).unwrap();
    let hash = request.with_given_bounds().expect("the bounds are given").unwrap().hash();
    let build = format!("{}+core.{}", env!("CARGO_PKG_VERSION"), pdc_core::SOURCE_ID);
    // An infeasibility as an older version stored it (no margin, no refutation), marked.
    let stale = serde_json::json!({
        "failed": [{"condition": "stale-marker", "reason": "stored before refutations were exact"}],
        "nearest_feasible": {"sigma_squared": 99.0, "decay_rate": 0.001},
        "solver_runs": []
    });
    let parsed: pdc_core::Infeasibility = serde_json::from_value(stale.clone()).unwrap();
    assert!(
        parsed.refutation.is_none(),
        "it parses (so only its missing refutation keeps it from being served)"
    );
    let db = rusqlite::Connection::open(dir.path().join("gain-tables.sqlite")).unwrap();
    db.execute(
        "INSERT INTO infeasible_answers (specification_hash, service_version, answer_json) VALUES (?1, ?2, ?3)",
        rusqlite::params![hash, build, stale.to_string()],
    )
    .unwrap();
    drop(db);
    let server = Server::start(dir.path(), &[]);
    for _ in 0..2 {
        let p = problem(server.post("/v1/gain-tables", &paper()), 422);
        assert_eq!(p["type"], "urn:pdc-gains:problem:infeasible");
        assert_eq!(
            p["failed"][0]["condition"], "lemma2_input_limit",
            "solved again, not the stale answer: {p}"
        );
        assert_ne!(p["nearest_feasible"]["sigma_squared"], 99.0);
    }
    server.stop();
}
