//! The paper's whole-trajectory simulation at 1 ms: all four cases (ideal, raw delayed, TS
//! observer, predictor), with the printed gains and tau = 0.132 s; and a table's verification:
//! the default 16 scenarios of the paper's feasible case, all four cases, on two threads.

use criterion::{criterion_group, criterion_main, Criterion};
use pdc_core::from_json;
use pdc_core::stages::{run_scenarios, Plan};
use pdc_core::{SimulationError, SimulationRequest};
use std::hint::black_box;

fn paper_simulation(c: &mut Criterion) {
    let req: SimulationRequest =
        from_json(include_str!("../../fixtures/simulation/paper-printed-gains.json")).unwrap();
    let plan = Plan::new(&req, given_gains_only).unwrap();
    let mut group = c.benchmark_group("simulation");
    group.sample_size(30);
    group.bench_function("paper_four_cases_1ms", |b| b.iter(|| black_box(plan.run_on(2))));
    group.bench_function("plan_and_run", |b| {
        b.iter(|| black_box(Plan::new(black_box(&req), given_gains_only).unwrap().run_on(2)))
    });
    group.finish();
}

fn default_verification(c: &mut Criterion) {
    let request =
        pdc_core::TableSpecification::from_json(include_str!("../../fixtures/paper-feasible/request.json"))
            .unwrap();
    let valid = request.validate().unwrap();
    let pdc_core::Outcome::Certified(synthesis) = pdc_core::synthesize(&valid.spec) else {
        panic!("the paper's feasible case is certified")
    };
    let mut group = c.benchmark_group("verification");
    group.sample_size(20);
    group.bench_function("paper_feasible_16_scenarios_four_cases_2_threads", |b| {
        b.iter(|| black_box(run_scenarios(&valid, &synthesis, 2).unwrap()))
    });
    group.finish();
}

criterion_group!(benches, paper_simulation, default_verification);
criterion_main!(benches);

/// The fixtures bring their gains: a plan for them never asks for a synthesis.
fn given_gains_only(_: &pdc_core::ValidSpec) -> Result<pdc_core::stages::GainSet, SimulationError> {
    panic!("the request brings its gains")
}
