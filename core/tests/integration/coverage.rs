//! The coverable fraction of e(0) on the paper-feasible request, against independent checks: a
//! fresh synthesis that must cover `t e(0)`, the covered region recomputed from its X with
//! nalgebra's inverse, and the same request a little above the fraction.

use nalgebra::{Matrix3, Vector3};
use pdc_core::{from_json, synthesize, CoverableFraction, Coverage, Outcome, Specification, Synthesis};

fn feasible() -> Specification {
    from_json(include_str!("../../../fixtures/paper-feasible/request.json")).unwrap()
}

/// The synthesis of the paper-feasible request with e(0) = `initial_error`, the proof required to
/// cover it.
fn covering(initial_error: [f64; 3]) -> Outcome {
    let mut spec = feasible();
    spec.input_limit.initial_error = initial_error;
    spec.require_ellipsoid_in_box = true;
    synthesize(&spec.validate().unwrap())
}

fn fraction_of_the_paper_feasible_request() -> CoverableFraction {
    let Outcome::Certified(s) = synthesize(&feasible().validate().unwrap()) else { panic!("feasible") };
    assert_eq!(s.verdict, Coverage::StartNotCovered, "{}", s.guarantee.claim);
    s.guarantee.coverable_fraction.clone().expect("a start not covered gets its coverable fraction")
}

/// `e' X^-1 e` by nalgebra's inverse, and `c* = min_k b_k^2 / X_kk`: independent of the exact
/// arithmetic the guarantee states them in.
fn level_and_covered_level(s: &Synthesis, e: [f64; 3], b: [f64; 3]) -> (f64, f64) {
    let x = Matrix3::from_fn(|r, c| s.controller.lyapunov_x[r][c]);
    let e = Vector3::from(e);
    let level = (e.transpose() * x.try_inverse().expect("X > 0") * e)[0];
    let covered = (0..3).map(|k| b[k] * b[k] / x[(k, k)]).fold(f64::INFINITY, f64::min);
    (level, covered)
}

/// (a) and (b): the fraction t is in (0, 1) and `t e(0)` is what it says; a synthesis asked to
/// cover `t e(0)` certifies and covers it, by its guarantee and by the region recomputed from its
/// X; 2% above the solver's optimum the same request is not certified (the unit tests of
/// `coverage` hold that optimum within 1% of the largest fraction the synthesis problem admits,
/// so 2% is past it with room for the solvers' tolerances).
#[test]
fn the_paper_feasible_request_covers_a_fraction_of_its_start_and_no_more() {
    let fraction = fraction_of_the_paper_feasible_request();
    let t = fraction.fraction;
    assert!(t > 0.0 && t < 1.0, "{t}");
    assert!(t <= fraction.solver_optimum && t >= 0.99 * fraction.solver_optimum, "{fraction:?}");
    let spec = feasible();
    let e0 = spec.input_limit.initial_error;
    for (scaled, e) in fraction.initial_error.iter().zip(e0) {
        assert!((scaled - t * e).abs() <= 1e-15 * e.abs(), "{fraction:?}");
    }

    let Outcome::Certified(s) = covering(fraction.initial_error) else { panic!("t e(0) must certify") };
    assert!(s.certificate.holds && s.certificate.exact.holds);
    assert_eq!(s.verdict, Coverage::Covered, "{}", s.guarantee.claim);
    assert!(s.guarantee.initial_error_covered);
    let (level, covered) = level_and_covered_level(&s, fraction.initial_error, spec.error_box.bounds());
    assert!(level <= covered, "V(t e0) = {level} > c* = {covered}");
    // The guarantee's published levels, rounded to their safe sides, bracket nalgebra's.
    assert!(
        s.guarantee.covered_level <= covered * (1.0 + 1e-12),
        "{} vs {covered}",
        s.guarantee.covered_level
    );
    assert!(s.guarantee.initial_error_level >= level * (1.0 - 1e-12));

    let beyond = e0.map(|e| 1.02 * fraction.solver_optimum * e);
    // Not certified 2% above the optimum: refuted, or undecided where the exact refutation's
    // Farkas kind does not survive the solver's ray yet (issue 24's note).
    assert!(!matches!(covering(beyond), Outcome::Certified(_)), "2% above the optimum is not coverable");
}
