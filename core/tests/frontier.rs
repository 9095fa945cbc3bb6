//! The design frontier against independent feasibility checks: each point's sigma^2 admits a
//! certified Lemma 1 + 2 synthesis while 1% less does not, a whole synthesis at a point agrees
//! with it, and Lemma 1 fails 1% past the largest decay rate.

use pdc_core::stages::{certified_controller, controller_problem, Polytope};
use pdc_core::{from_json, frontier, synthesize, Grid, Outcome, Specification, ValidSpec};
use serde_json::{json, Value};

fn paper_feasible() -> Value {
    serde_json::from_str(include_str!("../../fixtures/paper-feasible/request.json")).unwrap()
}

/// The paper-feasible specification at another decay rate and sigma^2.
fn at(decay_rate: f64, sigma_squared: f64) -> ValidSpec {
    let mut v = paper_feasible();
    v["decay_rate"] = json!(decay_rate);
    v["input_limit"]["sigma_squared"] = json!(sigma_squared);
    from_json::<Specification>(&v.to_string()).unwrap().validate().unwrap()
}

/// Lemma 1 + 2 (with the specification's box) certified, by a search of its own.
fn lemma1_2_holds(spec: &ValidSpec) -> bool {
    let polytope = Polytope::from_spec(spec);
    let problem = controller_problem(spec, &polytope);
    certified_controller(&problem, spec.error_box.bounds(), &mut Vec::new()).is_certified()
}

#[test]
fn each_point_is_feasible_while_one_percent_less_sigma_squared_is_not() {
    let spec = at(0.05, 12.0);
    let f = frontier(&spec, Grid::new(6).unwrap(), 2);
    let top = f.largest_decay_rate.expect("Lemma 1 holds on the paper's polytope");
    assert!(!f.decay_rate_unbounded);
    // The requested decay rate is feasible, so the largest one lies beyond it.
    assert!(top > 0.05, "{top}");
    assert_eq!(f.points.len(), 6);
    let mut checked = 0;
    for (k, point) in f.points.iter().enumerate() {
        assert!((point.decay_rate - top * k as f64 / 5.0).abs() < 1e-12, "even grid from 0 to {top}");
        // Decay rate 0 is outside what a specification may ask for (it must be positive).
        let (Some(sigma2), true) = (point.smallest_sigma_squared, point.decay_rate > 0.0) else { continue };
        assert!(lemma1_2_holds(&at(point.decay_rate, sigma2)), "feasible at {point:?}");
        assert!(!lemma1_2_holds(&at(point.decay_rate, 0.99 * sigma2)), "1% below is not, at {point:?}");
        checked += 1;
    }
    assert!(checked >= 4, "only {checked} points checked: {f:?}");
    // sigma^2 grows with the decay rate: faster decay costs input.
    let values: Vec<f64> = f.points.iter().filter_map(|p| p.smallest_sigma_squared).collect();
    assert!(values.windows(2).all(|w| w[0] < w[1]), "{values:?}");
}

#[test]
fn a_synthesis_at_a_point_agrees_and_lemma1_fails_past_the_largest_decay_rate() {
    let spec = at(0.05, 12.0);
    let f = frontier(&spec, Grid::new(3).unwrap(), 2);
    let middle = &f.points[1];
    let sigma2 = middle.smallest_sigma_squared.expect("the middle point has a sigma^2");
    // A whole synthesis asking for 1% less at that decay rate is refused, and names the
    // frontier's value (within 0.5%) as its nearest sigma^2.
    let Outcome::Infeasible(refusal) = synthesize(&at(middle.decay_rate, 0.99 * sigma2)) else {
        panic!("1% below the frontier must be infeasible")
    };
    let nearest = refusal.nearest_feasible.sigma_squared.expect("a nearest sigma^2");
    assert!((nearest / sigma2 - 1.0).abs() < 5e-3, "nearest {nearest} vs frontier {sigma2}");
    assert!(matches!(synthesize(&at(middle.decay_rate, sigma2)), Outcome::Certified(_)));

    let top = f.largest_decay_rate.unwrap();
    let Outcome::Infeasible(past) = synthesize(&at(1.01 * top, 1000.0)) else {
        panic!("1% past the largest decay rate must be infeasible")
    };
    assert_eq!(past.failed[0].condition, "lemma1_decay_rate", "{:?}", past.failed);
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
