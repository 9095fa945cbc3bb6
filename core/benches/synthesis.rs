//! The paper's case (feasible variant): Lemma 1 + 2, Lemma 3, the certificate re-check in f64 and
//! the exact proof of the published numbers.
//! Run with `cargo bench -p pdc-core --bench synthesis`.

use criterion::{criterion_group, criterion_main, Criterion};
use pdc_core::from_json;
use pdc_core::stages::controller_problem;
use pdc_core::stages::Encoding;
use pdc_core::stages::Polytope;
use pdc_core::stages::{certified_controller, certified_observer, Search};
use pdc_core::stages::{certify_controller, certify_observer, ControllerClaim};
use pdc_core::stages::{prove_exact, ExactClaim};
use pdc_core::Specification;
use pdc_core::{synthesize, Outcome};
use std::hint::black_box;

fn paper_case(c: &mut Criterion) {
    let spec: Specification = from_json(include_str!("../../fixtures/paper-feasible/request.json")).unwrap();
    let spec = spec.validate().unwrap();
    let polytope = Polytope::from_spec(&spec);
    let problem = controller_problem(&spec, &polytope);
    let error_box = [spec.error_box.x, spec.error_box.y, spec.error_box.theta];

    let mut group = c.benchmark_group("paper_case");
    group.sample_size(30);
    group.bench_function("lemma1_2_certified", |b| {
        b.iter(|| {
            let mut runs = Vec::new();
            black_box(certified_controller(black_box(&problem), error_box, &mut runs))
        })
    });
    group.bench_function("lemma1_2_full_encoding_solve", |b| {
        b.iter(|| black_box(problem.solve(Encoding::Full, pdc_core::stages::SolverSettings::FAST)))
    });
    // One solve of the symmetric restriction by each method: the dense one first, Clarabel's early
    // stop where it does not converge.
    for (name, settings) in [
        ("lemma1_2_symmetric_solve_dense", pdc_core::stages::SolverSettings::DENSE),
        ("lemma1_2_symmetric_solve_clarabel", pdc_core::stages::SolverSettings::FAST),
    ] {
        group.bench_function(name, |b| b.iter(|| black_box(problem.solve(Encoding::Symmetric, settings))));
    }
    group.bench_function("lemma3_certified", |b| {
        b.iter(|| {
            let mut runs = Vec::new();
            black_box(certified_observer(&polytope, spec.observer.decay_rate, &mut runs))
        })
    });
    let mut runs = Vec::new();
    let Search::Certified(ctrl, _) = certified_controller(&problem, error_box, &mut runs) else {
        panic!("feasible")
    };
    let Search::Certified(obs, _) = certified_observer(&polytope, spec.observer.decay_rate, &mut runs) else {
        panic!("feasible")
    };
    let claim = ControllerClaim {
        polytope: &polytope,
        decay_rate: spec.decay_rate,
        sigma_squared: spec.input_limit.sigma_squared,
        initial_error: spec.input_limit.initial_error,
        error_box,
    };
    group.bench_function("certificate", |b| {
        b.iter(|| {
            black_box(certify_controller(&claim, &ctrl.gains, &ctrl.x));
            black_box(certify_observer(&polytope, &obs.gains, &obs.p, spec.observer.decay_rate))
        })
    });
    // Every LMI of Lemmas 1-3 proven in exact arithmetic from the numbers a table publishes.
    let Outcome::Certified(published) = synthesize(&spec) else { panic!("feasible") };
    let claim =
        ExactClaim::new(&spec, &published.polytope.premises, &published.controller, &published.observer);
    assert!(prove_exact(&claim).holds);
    group.bench_function("exact_certificate_paper_feasible", |b| {
        b.iter(|| black_box(prove_exact(black_box(&claim))))
    });
    // What a synthesis whose gains do not cover e(0) adds: the guarantee with the coverable
    // fraction (its SDP, the f64 re-check and the exact proof at t e(0)).
    assert!(published.guarantee.coverable_fraction.is_some());
    group.bench_function("guarantee_with_coverable_fraction", |b| {
        b.iter(|| black_box(pdc_core::stages::guarantee_with_fraction(&spec, black_box(&published))))
    });
    group.bench_function("synthesize_end_to_end", |b| b.iter(|| black_box(synthesize(&spec))));
    group.finish();
}

/// Infeasible requests answered end to end: the refutation and both nearest settings (the smallest
/// sigma^2 at the requested decay rate, the largest decay rate at the requested sigma^2), each
/// certified. The paper's own request, and the feasible variant tightened three ways.
fn infeasible(c: &mut Criterion) {
    let feasible = include_str!("../../fixtures/paper-feasible/request.json");
    let tightened = |f: &dyn Fn(&mut Specification)| {
        let mut spec: Specification = from_json(feasible).unwrap();
        f(&mut spec);
        spec.validate().unwrap()
    };
    let paper: Specification = from_json(include_str!("../../fixtures/paper/request.json")).unwrap();
    let cases = [
        ("paper_request", paper.validate().unwrap()),
        ("decay_rate_0.07", tightened(&|s| s.decay_rate = 0.07)),
        ("sigma_squared_2", tightened(&|s| s.input_limit.sigma_squared = 2.0)),
        (
            "decay_rate_0.065_sigma_squared_8",
            tightened(&|s| {
                s.decay_rate = 0.065;
                s.input_limit.sigma_squared = 8.0;
            }),
        ),
    ];
    let mut group = c.benchmark_group("infeasible");
    group.sample_size(10);
    for (name, spec) in &cases {
        let Outcome::Infeasible(report) = synthesize(spec) else { panic!("{name} must be infeasible") };
        assert!(
            report.nearest_feasible.sigma_squared.is_some() && report.nearest_feasible.decay_rate.is_some()
        );
        group.bench_function(*name, |b| b.iter(|| black_box(synthesize(black_box(spec)))));
    }
    group.finish();
}

/// A small deterministic generator (SplitMix64): the same requests on every run.
struct Seeded(u64);

impl Seeded {
    fn within(&mut self, lo: f64, hi: f64) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        lo + (hi - lo) * ((z ^ (z >> 31)) as f64 / u64::MAX as f64)
    }
}

/// Seeded random requests (the property tests' ranges) that are infeasible, half of them with a
/// decay rate Lemma 1 alone cannot reach: each answered end to end, refutation and nearest
/// settings included. Issue 24 asks for at most 150 ms median and 400 ms worst (idle, 2 cores).
fn random_infeasible(c: &mut Criterion) {
    let mut rng = Seeded(2024);
    let (mut lemma1, mut lemma2) = (0, 0);
    let mut cases = Vec::new();
    while lemma1 + lemma2 < 8 {
        let v_min = rng.within(0.05, 0.5);
        let (x, y, theta) = (rng.within(0.05, 0.5), rng.within(0.05, 0.5), rng.within(0.2, 2.0));
        let spec = Specification {
            velocity_bounds: pdc_core::VelocityBounds {
                v_min,
                v_max: v_min + rng.within(0.1, 1.5),
                w_max: rng.within(0.2, 3.0),
            },
            error_box: pdc_core::ErrorBox { x, y, theta },
            decay_rate: rng.within(0.0, 0.5),
            input_limit: pdc_core::InputLimit {
                sigma_squared: rng.within(0.5, 20.0),
                initial_error: [
                    rng.within(-1.0, 1.0) * x,
                    rng.within(-1.0, 1.0) * y,
                    rng.within(-1.0, 1.0) * theta,
                ],
            },
            observer: pdc_core::ObserverSpec { decay_rate: rng.within(0.0, 1.0) },
            delay: pdc_core::DelaySpec { tau: 0.1, predictor_gain: None },
            require_ellipsoid_in_box: false,
        };
        let Ok(valid) = spec.validate() else { continue };
        // Answers that are not certified: proven infeasible, or undecided where the exact
        // refutation does not survive the dual point (timed all the same: it is the answer).
        let lemma1_fails = match synthesize(&valid) {
            Outcome::Infeasible(report) => report.failed.iter().any(|f| f.condition == "lemma1_decay_rate"),
            Outcome::Undecided(u) => u.reason.contains("Lemma 1 alone") || valid.decay_rate > 0.2,
            Outcome::Certified(_) => continue,
        };
        match lemma1_fails {
            true if lemma1 < 4 => lemma1 += 1,
            false if lemma2 < 4 => lemma2 += 1,
            _ => continue,
        }
        let kind = if lemma1_fails { "lemma1" } else { "lemma2" };
        cases.push((format!("random_{}_{kind}", cases.len()), valid));
    }
    let mut group = c.benchmark_group("infeasible_random");
    group.sample_size(10);
    for (name, spec) in &cases {
        group.bench_function(name.as_str(), |b| b.iter(|| black_box(synthesize(black_box(spec)))));
    }
    group.finish();
}

criterion_group!(benches, paper_case, infeasible, random_infeasible);
criterion_main!(benches);
