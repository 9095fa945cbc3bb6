//! The exact refutation of the paper's request (sigma^2 = 5): from Clarabel's dual point of the
//! smallest-sigma^2 problem at the certified margin to a rechecked proof that sigma^2 >= 11.54.
//! Run with `cargo bench -p pdc-core --bench refutation`.

use criterion::{criterion_group, criterion_main, Criterion};
use pdc_core::from_json;
use pdc_core::stages::{controller_problem, DualInput, MarginChoice, Polytope, SigmaSquared, SolverSettings};
use pdc_core::Specification;
use std::hint::black_box;

fn paper_refutation(c: &mut Criterion) {
    let spec: Specification = from_json(include_str!("../../fixtures/paper/request.json")).unwrap();
    let spec = spec.validate().unwrap();
    let polytope = Polytope::from_spec(&spec);
    let mut problem = controller_problem(&spec, &polytope);
    problem.sigma_squared = SigmaSquared::Minimize;
    problem.margin = MarginChoice::Certified;
    let mut group = c.benchmark_group("refutation");
    group.sample_size(30);
    let bound = DualInput::solve(&problem, SolverSettings::ACCURATE).expect("an optimum");
    group.bench_function("paper_sigma_squared_bound", |b| b.iter(|| black_box(bound.refute().unwrap())));
    let refutation = bound.refute().unwrap();
    group.bench_function("paper_recheck", |b| {
        b.iter(|| black_box(pdc_core::recheck_refutation(black_box(&refutation)).unwrap()))
    });
    // Lemma 1 alone at decay rate 1 (the polytope's largest is ~0.088): the Farkas ray.
    problem.sigma_squared = SigmaSquared::Unconstrained;
    problem.ellipsoid_box = None;
    problem.decay_rate = 1.0;
    // (Skipped while the Farkas kind does not yet refute this ray.)
    let ray = DualInput::solve(&problem, SolverSettings::ACCURATE).expect("infeasible");
    if ray.refute().is_ok() {
        group.bench_function("paper_lemma1_infeasible", |b| b.iter(|| black_box(ray.refute().unwrap())));
    }
    group.finish();
}

criterion_group!(benches, paper_refutation);
criterion_main!(benches);
