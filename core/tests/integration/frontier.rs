//! The design frontier against independent checks: the same answer on every thread count, each
//! point's sigma^2 certified by a synthesis at that value and refuted (an exact proof, re-checked)
//! half a percent below it, and Lemma 1 refuted 1% past the largest decay rate.

use pdc_core::stages::{
    controller_problem, Encoding, MarginChoice, Polytope, SigmaSquared, SolverSettings, Verdict,
};
use pdc_core::{
    from_json, frontier, recheck_refutation, synthesize, Grid, Infeasibility, Outcome, RefutationKind,
    Specification, ValidSpec,
};
use serde_json::{json, Value};

fn paper_feasible() -> Value {
    serde_json::from_str(include_str!("../../../fixtures/paper-feasible/request.json")).unwrap()
}

/// The paper-feasible specification at another decay rate and sigma^2.
fn at(decay_rate: f64, sigma_squared: f64) -> ValidSpec {
    let mut v = paper_feasible();
    v["decay_rate"] = json!(decay_rate);
    v["input_limit"]["sigma_squared"] = json!(sigma_squared);
    from_json::<Specification>(&v.to_string()).unwrap().validate().unwrap()
}

/// The refusal of `spec`: never certified, never undecided (these requests are well away from
/// the boundary, and the refutations are made from dual points inside the cone), and proven: an
/// exact refutation that the re-check a client runs accepts (a solver status or a failed search
/// is not one).
fn refuted(spec: &ValidSpec, what: &str) -> Box<Infeasibility> {
    let refusal = match synthesize(spec) {
        Outcome::Infeasible(refusal) => refusal,
        Outcome::Undecided(u) => panic!("{what}: undecided: {}\n{:?}", u.reason, u.tried),
        Outcome::Certified(_) => panic!("{what}: certified"),
    };
    let refutation = refusal
        .refutation
        .as_ref()
        .unwrap_or_else(|| panic!("{what}: infeasible without a refutation: {:?}", refusal.failed));
    if let Err(why) = recheck_refutation(refutation) {
        panic!("{what}: the refutation does not re-check: {why}");
    }
    refusal
}

/// The full problem's smallest sigma^2 at the certified margin, by Clarabel at its default
/// tolerances: a second method beside the frontier's (the symmetric restriction by the dense
/// method, confirmed by a synthesis).
fn full_optimum_at_certified_margin(spec: &ValidSpec) -> f64 {
    let polytope = Polytope::from_spec(spec);
    let mut problem = controller_problem(spec, &polytope);
    problem.sigma_squared = SigmaSquared::Minimize;
    problem.margin = MarginChoice::Certified;
    let optimum = problem.solve(Encoding::Full, SolverSettings::ACCURATE).unwrap();
    assert_eq!(optimum.verdict, Verdict::Candidate, "at decay rate {}", spec.decay_rate);
    optimum.sigma_squared
}

/// Every number is a function of the specification and the grid: 1, 2 and 4 threads give the same
/// frontier, to the bit (the searches used to probe one decay rate per thread each round, and the
/// CLI and the service, on different thread counts, disagreed in the 6th digit).
#[test]
fn the_frontier_is_the_same_on_one_two_and_four_threads() {
    let spec: Specification =
        from_json(include_str!("../../../fixtures/paper-feasible/request.json")).unwrap();
    let spec = spec.validate().unwrap();
    let grid = Grid::new(4).unwrap();
    let one = frontier(&spec, grid, 1);
    assert!(
        one.largest_decay_rate.is_some() && one.points.iter().any(|p| p.smallest_sigma_squared.is_some())
    );
    for threads in [2, 4] {
        assert_eq!(frontier(&spec, grid, threads), one, "{threads} threads against 1");
    }
}

/// Each point's sigma^2 is certified by a synthesis at that very value, and half a percent below
/// it a synthesis is refused with an exact proof that sigma^2 must exceed what was asked. The
/// points sit at the symmetric restriction's optimum plus 0.1% (0.5% on a retry); the full
/// problem's optimum is at most 1e-6 relative below the restriction's on this polytope, so 0.5%
/// below a point is at least 0.4% below the true optimum, well outside the refutation's
/// tolerance (its bound is within 0.1% of the optimum by the acceptance of issue 24).
///
/// NOTE: the refutations are wired into `synthesize` by the lead (issue 24 item 1); until then
/// the refusals carry no refutation and this test fails on that.
#[test]
fn each_point_is_certified_and_refuted_half_a_percent_below() {
    let spec = at(0.05, 12.0);
    let f = frontier(&spec, Grid::new(6).unwrap(), 2);
    assert_eq!(f.margin, "1/1000000");
    let top = f.largest_decay_rate.expect("Lemma 1 holds on the paper's polytope");
    assert!(!f.decay_rate_unbounded);
    // The requested decay rate is feasible, so the largest one lies beyond it.
    assert!(top > 0.05, "{top}");
    assert_eq!(f.points.len(), 6);
    let mut checked = 0;
    for (k, point) in f.points.iter().enumerate() {
        assert!((point.decay_rate - top * k as f64 / 5.0).abs() < 1e-12, "even grid from 0 to {top}");
        let Some(sigma2) = point.smallest_sigma_squared else { continue };
        let what = format!("{point:?}");
        let Outcome::Certified(s) = synthesize(&at(point.decay_rate, sigma2)) else {
            panic!("a synthesis at the point certifies: {what}")
        };
        assert!(s.certificate.holds && s.certificate.exact.holds, "{what}");
        // The second method: the true optimum at the certified margin lies in [0.995, 1] of the
        // point (1e-7 relative above for the solver's tolerance, 1e-8 gap). Not at decay rate 0:
        // there the optimum (~1e-5) is at the scale of the margin itself and of Clarabel's
        // absolute tolerances, and it answered 1.02e-5 where the point, 7.1e-6, was certified
        // and proven exactly: no independent check.
        if point.decay_rate > 0.0 {
            let optimum = full_optimum_at_certified_margin(&at(point.decay_rate, sigma2));
            assert!(
                optimum <= sigma2 * (1.0 + 1e-7) && optimum > 0.995 * sigma2,
                "{what}: optimum {optimum}"
            );
        }

        let below = 0.995 * sigma2;
        checked += 1;
        let refusal = refuted(&at(point.decay_rate, below), &format!("0.995 x {what}"));
        let refutation = refusal.refutation.as_ref().unwrap();
        assert_eq!(refutation.kind, RefutationKind::SigmaSquaredBound, "{what}");
        let bound = refutation.sigma_squared_lower_bound.expect("a sigma^2 bound states it");
        assert!(bound > below && bound <= sigma2, "{what}: bound {bound} against {below}");
        // The nearest setting it names is the frontier's value, within 0.5%.
        let nearest = refusal.nearest_feasible.sigma_squared.expect("a nearest sigma^2");
        assert!((nearest / sigma2 - 1.0).abs() < 5e-3, "nearest {nearest} vs frontier {sigma2}");
    }
    assert!(checked >= 4, "only {checked} points checked: {f:?}");
    // sigma^2 grows with the decay rate: faster decay costs input.
    let values: Vec<f64> = f.points.iter().filter_map(|p| p.smallest_sigma_squared).collect();
    assert!(values.windows(2).all(|w| w[0] < w[1]), "{values:?}");
}

/// 1% past the largest decay rate nothing is certified, whatever the input limit: the answer is
/// a proven "infeasible" naming Lemma 1. Its proof is either of Lemma 1 alone (the Farkas kind:
/// none at this decay rate) or a sigma^2 bound above the requested 1000 (from the largest-margin
/// point's dual); the reason says which the claim about Lemma 1 rests on.
#[test]
fn lemma1_is_refuted_one_percent_past_the_largest_decay_rate() {
    let spec = at(0.05, 12.0);
    let f = frontier(&spec, Grid::new(2).unwrap(), 2);
    let top = f.largest_decay_rate.unwrap();
    let past = refuted(&at(1.01 * top, 1000.0), "1% past the largest decay rate");
    assert_eq!(past.failed[0].condition, "lemma1_decay_rate", "{:?}", past.failed);
    let refutation = past.refutation.as_ref().unwrap();
    match refutation.kind {
        RefutationKind::Infeasible => assert!(refutation.conditions.initial_error.is_none()),
        RefutationKind::SigmaSquaredBound => {
            assert!(refutation.sigma_squared_lower_bound.unwrap() > 1000.0, "{}", refutation.statement);
            assert!(past.failed[0].reason.contains("not proven for Lemma 1 alone"), "{:?}", past.failed);
        }
    }
}

#[test]
fn grids_outside_two_to_the_cap_are_refused_naming_points() {
    for n in [0, 1, pdc_core::FRONTIER_MAX_POINTS + 1] {
        assert_eq!(Grid::new(n).unwrap_err().field, "points");
    }
    let spec = paper_feasible();
    for bad in [json!(0), json!(33), json!("NaN"), json!(null), json!(2.5), json!(-1)] {
        let body = json!({"specification": spec, "points": bad}).to_string();
        let e = pdc_core::FrontierRequest::from_json(&body).unwrap_err();
        assert_eq!(e.field, "points", "{bad}: {e}");
    }
    let mut nan = spec.clone();
    nan["decay_rate"] = json!("NaN");
    let e = pdc_core::FrontierRequest::from_json(&json!({"specification": nan}).to_string()).unwrap_err();
    assert_eq!(e.field, "specification.decay_rate", "{e}");
    let e = pdc_core::FrontierRequest::from_json(&json!({"specification": spec, "grid": 3}).to_string())
        .unwrap_err();
    assert_eq!(e.field, "grid");
}
