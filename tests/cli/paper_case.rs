//! The paper's own case (Section 6): its request, and its printed gains.

use crate::common::{fixture, read_fixture, run_cli, temp_json};
use pdc_core::from_json;
use pdc_core::Specification;
use pdc_core::{certify_given_gains, CertificationRequest};
use pdc_core::{synthesize, Outcome};
use serde_json::Value;

fn paper_spec() -> Specification {
    from_json(&std::fs::read_to_string(fixture("paper/request.json")).unwrap()).unwrap()
}

fn outcome(spec: Specification) -> Outcome {
    synthesize(&spec.validate().unwrap())
}

/// Whether the pipeline `POST /v1/gain-tables` runs (synthesis, certificates, exact proof,
/// verification by simulation) makes a table of `spec`.
fn makes_a_table(spec: &Specification) -> bool {
    let text = serde_json::to_string(spec).unwrap();
    let request = pdc_core::TableSpecification::from_json(&text).unwrap();
    pdc_core::make_table(request, None, pdc_core::Effort { threads: 2 }).is_ok()
}

/// An infeasible answer is proven when its refutation re-checks exactly (`recheck_refutation`
/// recomputes every block's definiteness, every dual equation and the bound from the dual data
/// alone) and what it proves covers the request: a sigma^2 bound above `sigma_squared`, or no
/// solution at all. Solver statuses and objectives count for nothing.
fn proven_by_refutation(report: &pdc_core::Infeasibility, sigma_squared: f64) -> bool {
    let Some(r) = &report.refutation else { return false };
    pdc_core::recheck_refutation(r).is_ok()
        && match r.kind {
            pdc_core::RefutationKind::Infeasible => true,
            pdc_core::RefutationKind::SigmaSquaredBound => {
                r.sigma_squared_lower_bound.is_some_and(|b| b > sigma_squared)
            }
        }
}

/// `proven_by_refutation` can fail: a stated bound past the proven one, one dual number changed,
/// or no refutation at all are not proofs.
#[test]
fn a_broken_refutation_is_not_a_proof() {
    let Outcome::Infeasible(report) = outcome(paper_spec()) else {
        panic!("the paper's request must be infeasible")
    };
    assert!(proven_by_refutation(&report, 5.0));
    let r = report.refutation.clone().unwrap();
    let bound = r.sigma_squared_lower_bound.unwrap();
    // Within 0.1% of the smallest sigma^2 at margin 1e-6 (11.543, an independent solver's).
    assert!((bound - 11.543).abs() < 1e-3 * 11.543, "{bound}");
    let mut raised = report.clone();
    raised.refutation.as_mut().unwrap().sigma_squared_lower_bound = Some(bound * (1.0 + 1e-9));
    assert!(!proven_by_refutation(&raised, 5.0));
    let mut changed = report.clone();
    let entry = &mut changed.refutation.as_mut().unwrap().dual.lemma1[37][0][0];
    *entry = format!("{}1", entry.split('/').next().unwrap());
    assert!(!proven_by_refutation(&changed, 5.0));
    let mut none = report.clone();
    none.refutation = None;
    assert!(!proven_by_refutation(&none, 5.0));
    // A proof of sigma^2 >= 11.54 does not refute a request at 12.
    assert!(!proven_by_refutation(&report, 12.0));
}

#[test]
fn the_paper_request_is_infeasible_with_certified_nearest_settings() {
    let Outcome::Infeasible(report) = outcome(paper_spec()) else {
        panic!("the paper's request must be infeasible")
    };
    assert!(proven_by_refutation(&report, 5.0));
    let conditions: Vec<&str> = report.failed.iter().map(|f| f.condition.as_str()).collect();
    assert_eq!(conditions, ["lemma2_input_limit"], "{:?}", report.failed);
    let sigma2 = report.nearest_feasible.sigma_squared.expect("a larger sigma^2 works");
    let gamma = report.nearest_feasible.decay_rate.expect("a smaller decay rate works");
    assert!(sigma2 > 5.0 && gamma < 0.05 && gamma > 0.0, "{sigma2} {gamma}");

    // The suggested sigma^2 is feasible (a table, through the pipeline POST /v1/gain-tables runs,
    // verification included) and 1% below it is not.
    let mut at = paper_spec();
    at.input_limit.sigma_squared = sigma2;
    assert!(matches!(outcome(at.clone()), Outcome::Certified(s) if s.certificate.holds));
    assert!(makes_a_table(&at), "sigma^2 {sigma2}");
    at.input_limit.sigma_squared = 0.99 * sigma2;
    assert!(matches!(outcome(at), Outcome::Infeasible(r) if proven_by_refutation(&r, 0.99 * sigma2)));

    // The suggested decay rate is feasible at sigma^2 = 5 (a table) and 1% above it is not.
    let mut at = paper_spec();
    at.decay_rate = gamma;
    assert!(matches!(outcome(at.clone()), Outcome::Certified(s) if s.certificate.holds));
    assert!(makes_a_table(&at), "decay rate {gamma}");
    at.decay_rate = 1.01 * gamma;
    // Never certified there; infeasible only with its proof (the exact refutation does not yet
    // survive every dual point: issue 24's note counts the undecided answers).
    match outcome(at) {
        Outcome::Infeasible(r) => assert!(proven_by_refutation(&r, 5.0)),
        Outcome::Undecided(u) => assert!(!u.tried.is_empty()),
        Outcome::Certified(_) => panic!("1% above the largest decay rate was certified"),
    }
}

#[test]
fn the_cli_exit_codes_say_feasible_infeasible_and_bad_input() {
    let (code, out, _) = run_cli(&["synth", fixture("paper/request.json").to_str().unwrap()]);
    assert_eq!(code, 1);
    assert_eq!(out["status"], "infeasible");
    assert!(out["nearest_feasible"]["sigma_squared"].as_f64().is_some());

    let (code, out, _) = run_cli(&["synth", fixture("paper-feasible/request.json").to_str().unwrap()]);
    assert_eq!((code, out["status"].as_str()), (0, Some("certified")));

    let mut bad = read_fixture("paper/request.json");
    bad["error_box"]["theta"] = Value::from(3.2);
    let (_dir, path) = temp_json(&bad);
    let (code, out, err) = run_cli(&["synth", path.to_str().unwrap()]);
    assert_eq!((code, out), (2, Value::Null));
    assert!(err.contains("error_box.theta") && err.contains("pi"), "{err}");

    let (code, _, err) = run_cli(&["certify", "/nonexistent/gains.json"]);
    assert_eq!(code, 2);
    assert!(err.contains("/nonexistent/gains.json"), "{err}");
}

fn printed() -> CertificationRequest {
    CertificationRequest::from_json(&std::fs::read_to_string(fixture("paper/printed-gains.json")).unwrap())
        .unwrap()
}

/// The printed F_i satisfy Lemma 1 at gamma = 0.05 but violate Lemma 2 (NOTES.md); the printed K_i
/// satisfy Lemma 3 as the paper states it (no observer decay rate).
#[test]
fn the_printed_gains_pass_lemma_1_and_3_and_fail_lemma_2() {
    let report = certify_given_gains(&printed().validate().unwrap());
    assert!(report.lemma1.holds);
    let largest = report.lemma1.largest_decay_rate.unwrap();
    assert!(largest >= 0.05, "{largest}");
    assert!(!report.lemma2.holds);
    assert!(!report.lemma2.violating_rules.is_empty());
    // |F_i e(0)| > sigma for a rule is a violation whatever X: check it by hand for rule 1.
    let f1 = [-13.9877, -16.5821, -2.9276, 0.6140, -2.6436, -0.5775];
    let e0 = [0.01, -0.02, -std::f64::consts::FRAC_PI_4];
    let u = [f1[0] * e0[0] + f1[1] * e0[1] + f1[2] * e0[2], f1[3] * e0[0] + f1[4] * e0[1] + f1[5] * e0[2]];
    assert!(u[0].hypot(u[1]) > 5f64.sqrt());
    assert!(report.lemma2.necessarily_violating_rules.contains(&1));
    assert!(report.lemma2.smallest_sigma_squared.unwrap() > 5.0);
    let lemma3 = report.lemma3.expect("observer gains were given");
    assert!(lemma3.holds);
    assert!(lemma3.largest_decay_rate.unwrap() > 0.0);
    assert!(!report.holds);
}

#[test]
fn certification_rejects_malformed_gains_by_field() {
    let mut v = read_fixture("paper/printed-gains.json");
    v["controller_gains"][3][1] = serde_json::json!([1.0, 2.0]);
    let err = CertificationRequest::from_json(&v.to_string()).unwrap().validate().unwrap_err();
    assert_eq!(err.field, "controller_gains[3]");
    v["controller_gains"] = serde_json::json!([]);
    let err = CertificationRequest::from_json(&v.to_string()).unwrap().validate().unwrap_err();
    assert_eq!(err.field, "controller_gains");
    let mut v = read_fixture("paper/printed-gains.json");
    v["gains_typo"] = Value::from(1);
    assert!(CertificationRequest::from_json(&v.to_string()).unwrap_err().reason.contains("gains_typo"));
}

/// Regression against `fixtures/paper/expected.json` (values and tolerance explained there).
#[test]
fn the_paper_case_matches_the_expected_results() {
    let expected = read_fixture("paper/expected.json");
    let tol = expected["relative_tolerance"].as_f64().unwrap();
    let close = |got: f64, want: &Value| {
        let want = want.as_f64().unwrap();
        assert!((got - want).abs() <= tol * want.abs(), "{got} vs {want}");
    };
    let (code, out, _) = run_cli(&["synth", fixture("paper/request.json").to_str().unwrap()]);
    let want = &expected["request"];
    assert_eq!((code, &out["status"]), (1, &want["status"]));
    let failed: Vec<&Value> = out["failed"].as_array().unwrap().iter().map(|f| &f["condition"]).collect();
    assert_eq!(failed, want["failed"].as_array().unwrap().iter().collect::<Vec<_>>());
    for key in ["sigma_squared", "decay_rate"] {
        close(out["nearest_feasible"][key].as_f64().unwrap(), &want["nearest_feasible"][key]);
    }
    let (_, out, _) = run_cli(&["certify", fixture("paper/printed-gains.json").to_str().unwrap()]);
    let want = &expected["printed_gains"];
    for lemma in ["lemma1", "lemma2", "lemma3"] {
        assert_eq!(out[lemma]["holds"], want[lemma]["holds"], "{lemma}");
    }
    close(out["lemma1"]["largest_decay_rate"].as_f64().unwrap(), &want["lemma1"]["largest_decay_rate"]);
    close(
        out["lemma2"]["smallest_sigma_squared"].as_f64().unwrap(),
        &want["lemma2"]["smallest_sigma_squared"],
    );
    close(out["lemma3"]["largest_decay_rate"].as_f64().unwrap(), &want["lemma3"]["largest_decay_rate"]);
    assert_eq!(out["lemma2"]["violating_rules"], want["lemma2"]["violating_rules"]);
}
