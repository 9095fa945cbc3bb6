//! The verification of certified gains: the closed-loop simulation of the table's reference with
//! delayed outputs, and its verdict. The certificate proves the LMIs; the verification shows the
//! gains, the observers and the predictor running on the reference a robot will follow.

use crate::input::InputError;
use crate::simulation::cases::Case;
use crate::simulation::metrics::Metrics;
use crate::simulation::{Plan, Simulation, SimulationReport};
use crate::specification::Specification;
use crate::synthesis::Synthesis;
use crate::table_specification::ValidTableSpecification;

/// The case a table prescribes to robots: the predictor observer when there is a delay to
/// compensate, else the TS observer.
pub(crate) fn prescribed_case(spec: &Specification) -> Case {
    if spec.delay.tau > 0.0 {
        Case::Predictor
    } else {
        Case::TsObserver
    }
}

/// The verification's verdict: the prescribed case, when it was simulated and diverged. Such
/// gains are certified but not fit to run (e.g. the reference leaves the polytope with the
/// slow-down turned off), so no table is signed. Other cases may diverge: raw delayed feedback
/// is the baseline the observers are compared with.
pub(crate) fn failed_case(spec: &Specification, report: &SimulationReport) -> Option<(Case, Metrics)> {
    let case = prescribed_case(spec);
    let metrics = match case {
        Case::Predictor => report.cases.predictor.as_ref(),
        _ => report.cases.ts_observer.as_ref(),
    }?;
    metrics.diverged.then(|| (case, metrics.clone()))
}

/// Verifies certified gains by simulating the request's reference with them, on `threads`
/// threads (see [`Plan::run_on`]).
pub(crate) fn simulate(
    request: &ValidTableSpecification,
    synthesis: &Synthesis,
    threads: usize,
) -> Result<Simulation, InputError> {
    let (f, k) =
        crate::given_gains::gains_from_rows(&synthesis.controller.gains, Some(&synthesis.observer.gains))?;
    let plan = Plan::for_gains(&request.spec, f, k, request.trajectory.clone(), request.simulation.clone())?;
    Ok(plan.run_on(threads))
}
