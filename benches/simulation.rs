//! The paper's whole-trajectory simulation at 1 ms: all four cases (ideal, raw delayed, TS
//! observer, predictor), with the printed gains and tau = 0.132 s.

use criterion::{criterion_group, criterion_main, Criterion};
use pdc_gains::simulation::{Plan, SimulationRequest};
use pdc_gains::spec::from_json;
use std::hint::black_box;

fn paper_simulation(c: &mut Criterion) {
    let req: SimulationRequest =
        from_json(include_str!("../fixtures/simulation/paper-printed-gains.json")).unwrap();
    let plan = Plan::new(&req).unwrap();
    let mut group = c.benchmark_group("simulation");
    group.sample_size(30);
    group.bench_function("paper_four_cases_1ms", |b| b.iter(|| black_box(plan.run())));
    group.bench_function("plan_and_run", |b| b.iter(|| black_box(Plan::new(black_box(&req)).unwrap().run())));
    group.finish();
}

criterion_group!(benches, paper_simulation);
criterion_main!(benches);
