//! The design frontier of the paper-feasible case on the default grid (12 decay rates, each
//! point's sigma^2 confirmed by a synthesis at it: search, f64 certificate and exact proof; the
//! largest decay rates of Lemma 1 and Lemma 3), on 2 threads (the answer is the same on any
//! number; only the time changes).
//! Run with `cargo bench -p pdc-core --bench frontier`.

use criterion::{criterion_group, criterion_main, Criterion};
use pdc_core::{from_json, frontier, Grid, Specification};
use std::hint::black_box;

fn paper_feasible(c: &mut Criterion) {
    let spec: Specification = from_json(include_str!("../../fixtures/paper-feasible/request.json")).unwrap();
    let spec = spec.validate().unwrap();
    let mut group = c.benchmark_group("frontier");
    group.sample_size(10);
    group.bench_function("paper_feasible_default_grid", |b| {
        b.iter(|| black_box(frontier(black_box(&spec), Grid::default(), 2)))
    });
    group.finish();
}

criterion_group!(benches, paper_feasible);
criterion_main!(benches);
