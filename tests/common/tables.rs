//! Tables made by the pipeline alone (`make_table`: no service, no signature), for the tests of
//! the runtimes and of the offline checks. pdc-core's test binary includes this file by path
//! (`#[path]`), as it does `tools.rs`.

use pdc_core::{make_table, Effort, GainTable, Provenance, SolverInfo, TableSpecification};
use serde_json::Value;

/// The paper-feasible request (`fixtures/paper-feasible/request.json`) with `changes` (top-level
/// keys, e.g. `delay`, `simulation`, `not_after`), made into a verified table with a test's
/// provenance. Panics when it is not verified.
pub fn paper_feasible_table(changes: &[(&str, Value)]) -> GainTable {
    let mut json: Value =
        serde_json::from_str(include_str!("../../fixtures/paper-feasible/request.json")).unwrap();
    for (key, value) in changes {
        json[*key] = value.clone();
    }
    let request = TableSpecification::from_json(&json.to_string()).unwrap();
    let provenance = Provenance {
        service_version: "test".into(),
        solver: SolverInfo::clarabel(),
        specification_hash: request.hash(),
        created_at: "2026-01-01T00:00:00Z".into(),
        key_id: "test".into(),
    };
    make_table(request, None, Effort { threads: 2 }).expect("verified").into_table(provenance)
}
