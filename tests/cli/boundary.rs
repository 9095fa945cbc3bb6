//! Requests just around the smallest sigma^2, where a refutation at the wrong margin, or a solver
//! status taken for a proof, would call infeasible what is certifiable.
//!
//! For seeded random specifications, s1 = s*(1e-6) and s2 = s*(2e-6) are the smallest sigma^2 of
//! the full problem at the certified margin and at the search margin, solved by Clarabel
//! directly (not through the synthesis's decision). At sigma^2 = s1 (1 + 0.002) and at the middle
//! of [s1, s2], gains exist whose every LMI an eigenvalue check (the f64 certificate) passes at
//! 1e-6: no answer there may say infeasible. At s1 (1 - 0.002) an infeasible answer must carry a
//! refutation that re-checks in Rust and in Python (`examples/client.py`, fractions). Undecided
//! answers are allowed, counted and printed.

use crate::common::{python, python_client, temp_json};
use pdc_core::stages::{
    certify_controller, controller_problem, ControllerClaim, Encoding, MarginChoice, Polytope, SigmaSquared,
    SolverSettings, Verdict,
};
use pdc_core::{
    synthesize, DelaySpec, ErrorBox, InputLimit, ObserverSpec, Outcome, Specification, VelocityBounds,
};

/// A small deterministic generator (SplitMix64): the specifications are the same on every run.
struct Seeded(u64);

impl Seeded {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        (z ^ (z >> 31)) as f64 / u64::MAX as f64
    }

    fn within(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next()
    }
}

/// A random specification in the ranges of the property tests, at a decay rate Lemma 1 allows.
fn random_spec(rng: &mut Seeded) -> Specification {
    let v_min = rng.within(0.05, 0.5);
    let (x, y, theta) = (rng.within(0.05, 0.5), rng.within(0.05, 0.5), rng.within(0.2, 2.0));
    Specification {
        velocity_bounds: VelocityBounds {
            v_min,
            v_max: v_min + rng.within(0.1, 1.5),
            w_max: rng.within(0.2, 3.0),
        },
        error_box: ErrorBox { x, y, theta },
        decay_rate: rng.within(0.0, 0.05),
        input_limit: InputLimit {
            sigma_squared: 1.0,
            initial_error: [
                rng.within(-1.0, 1.0) * x,
                rng.within(-1.0, 1.0) * y,
                rng.within(-1.0, 1.0) * theta,
            ],
        },
        observer: ObserverSpec { decay_rate: rng.within(0.0, 1.0) },
        delay: DelaySpec { tau: 0.1, predictor_gain: None },
        require_ellipsoid_in_box: false,
    }
}

/// The smallest sigma^2 of the full problem at `margin`, by Clarabel at its default tolerances.
fn smallest(spec: &Specification, margin: MarginChoice) -> Option<f64> {
    let valid = spec.clone().validate().ok()?;
    let polytope = Polytope::from_spec(&valid);
    let problem = pdc_core::stages::ControllerProblem {
        sigma_squared: SigmaSquared::Minimize,
        margin,
        ..controller_problem(&valid, &polytope)
    };
    let solved = problem.solve(Encoding::Full, SolverSettings::ACCURATE)?;
    (solved.verdict == Verdict::Candidate).then_some(solved.sigma_squared)
}

/// Gains at `sigma_squared` whose every LMI the eigenvalue certificate passes at 1e-6, if the
/// point with the most room there has them.
fn witness_exists(spec: &Specification, sigma_squared: f64) -> bool {
    let valid = spec.clone().validate().unwrap();
    let polytope = Polytope::from_spec(&valid);
    let problem = pdc_core::stages::ControllerProblem {
        sigma_squared: SigmaSquared::Fixed(sigma_squared),
        margin: MarginChoice::Largest,
        ..controller_problem(&valid, &polytope)
    };
    let Some(point) = problem.solve(Encoding::Full, SolverSettings::ACCURATE) else { return false };
    let claim = ControllerClaim {
        polytope: &polytope,
        decay_rate: valid.decay_rate,
        sigma_squared,
        initial_error: valid.input_limit.initial_error,
        error_box: valid.error_box.bounds(),
    };
    point.verdict == Verdict::Candidate && certify_controller(&claim, &point.gains, &point.x).holds
}

fn at(spec: &Specification, sigma_squared: f64) -> Specification {
    let mut s = spec.clone();
    s.input_limit.sigma_squared = sigma_squared;
    s
}

/// Re-checks a refutation with Python's fractions (a second implementation of the check): whether
/// `examples/client.py --check-refutation` accepts it.
fn python_rechecks(report: &pdc_core::Infeasibility) -> bool {
    let (_dir, file) =
        temp_json(&serde_json::json!({ "status": "infeasible", "refutation": report.refutation }));
    python_client(&["--check-refutation", file.to_str().unwrap()]).0 == 0
}

#[test]
fn no_false_refutation_near_the_smallest_sigma_squared() {
    // The second implementation is not optional: under CI a missing python3 fails here (the tool
    // policy); elsewhere the Python re-check is a named skip and the rest runs.
    let python = python();
    let mut rng = Seeded(24);
    let (mut specs, mut undecided, mut refuted_below) = (0, Vec::new(), 0);
    while specs < 12 {
        let spec = random_spec(&mut rng);
        let (Some(s1), Some(s2)) =
            (smallest(&spec, MarginChoice::Certified), smallest(&spec, MarginChoice::Search))
        else {
            continue;
        };
        specs += 1;
        assert!(s2 >= s1 * (1.0 - 1e-7), "a larger margin cannot lower the optimum: {s1} {s2}");
        let gap = 0.5 * (s1 + s2);
        for (name, sigma_squared) in
            [("below", s1 * (1.0 - 0.002)), ("above", s1 * (1.0 + 0.002)), ("gap", gap)]
        {
            let spec = at(&spec, sigma_squared);
            match synthesize(&spec.clone().validate().unwrap()) {
                Outcome::Infeasible(report) => {
                    assert!(
                        name == "below" || !witness_exists(&spec, sigma_squared),
                        "spec {specs} {name}: infeasible at {sigma_squared} (s1 {s1}, s2 {s2}) where certified gains exist"
                    );
                    let r = report.refutation.as_ref().expect("an infeasible answer carries its proof");
                    pdc_core::recheck_refutation(r).expect("the refutation re-checks");
                    if python {
                        assert!(
                            python_rechecks(&report),
                            "spec {specs} {name}: Python refuses the refutation"
                        );
                    }
                    refuted_below += usize::from(name == "below");
                }
                Outcome::Undecided(u) => undecided.push(format!("spec {specs} {name}: {}", u.reason)),
                Outcome::Certified(s) => {
                    assert!(name != "below", "spec {specs}: certified below s*(1e-6)");
                    assert!(s.certificate.holds);
                }
            }
        }
    }
    println!("undecided: {} of 36 answers; refuted below: {refuted_below} of 12", undecided.len());
    for u in &undecided {
        println!("  {u}");
    }
    // Below the optimum at the certified margin a refutation exists; the exact refutation does not
    // yet survive every dual point (the rest are undecided, counted above and in issue 24's note).
    assert!(refuted_below >= 1, "none of 12 requests below s* was refuted");
}
