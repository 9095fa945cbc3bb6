//! The one place where a gain table is made: a table specification in, a verified table body or
//! a refusal out. `pdc-gains synth` and `POST /v1/gain-tables` both call [`make_table`]; what
//! they add (printing; signing and storing) needs the clock, a key or a disk, so it stays there.

use crate::gain_table::{GainTable, Provenance};
use crate::input::InputError;
use crate::simulation::cases::Case;
use crate::simulation::{Plan, Simulation, SimulationError, SimulationReport, SimulationRequest};
use crate::specification::ValidSpec;
use crate::synthesis::{synthesize_on, Infeasibility, Outcome, Synthesis};
use crate::table_specification::TableSpecification;
use crate::trajectory::Trajectory;
use crate::verification::{failed_case, Verification};

/// How much of the machine the pipeline may use: the caller decides (the service gives a
/// synthesis one thread, so that it never takes more cores than it was admitted for).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Effort {
    /// Threads the work may run on, the caller's included (at least one): the synthesis's
    /// Lemma 3 beside its Lemma 1 + 2, then the verification's independent cases.
    pub threads: usize,
}

/// Certified gains that passed their verification: everything a table holds but its provenance.
#[derive(Clone, Debug)]
pub struct VerifiedTable {
    /// The request, its velocity bounds filled in when the trajectory supplied them.
    specification: TableSpecification,
    valid: ValidSpec,
    synthesis: Synthesis,
    /// Every scenario's report and traces (the traces are what `report.svg` draws).
    verification: Verification,
}

impl VerifiedTable {
    pub fn specification(&self) -> &TableSpecification {
        &self.specification
    }

    pub fn synthesis(&self) -> &Synthesis {
        &self.synthesis
    }

    pub fn verification(&self) -> &SimulationReport {
        self.verification.report()
    }

    /// Draws the verification's figures (`report.svg`): only for a caller that keeps
    /// them. `None` when they cannot be drawn within [`crate::plot::MAX_REPORT_BYTES`].
    pub fn draw_report(&self) -> Option<String> {
        crate::plot::verification_report(
            &self.verification,
            crate::verification::prescribed_case(&self.valid),
        )
    }

    /// The table, with where it comes from: the caller's clock, key and version.
    pub fn into_table(self, provenance: Provenance) -> GainTable {
        let Self { specification, valid, synthesis, verification, .. } = self;
        GainTable::new(specification, &valid, &synthesis, verification.nominal.report, provenance)
    }
}

/// Why no table is made. Each is an answer to the caller, not a failure of the pipeline.
#[derive(Clone, Debug)]
pub enum Refusal {
    /// An input the checks before synthesis reject (including bounds a trajectory supplied).
    Invalid(InputError),
    /// The LMIs have no certified solution; the nearest feasible settings are in the report.
    Infeasible(Box<Infeasibility>),
    /// Certified gains whose prescribed case diverged in the verification: nothing is signed.
    VerificationFailed(Box<FailedVerification>),
}

/// Certified gains that failed their verification, with the evidence.
#[derive(Clone, Debug)]
pub struct FailedVerification {
    /// The case the table would prescribe to robots, which diverged.
    pub case: Case,
    /// The first scenario it diverged in (0: the nominal one).
    pub scenario: usize,
    /// When it diverged (s).
    pub at: f64,
    pub synthesis: Synthesis,
    pub verification: SimulationReport,
}

/// `POST /v1/simulations` and `pdc-gains simulate`: the request's closed loop, with its own gains
/// or, when it brings none, certified ones synthesized for its specification.
pub fn simulate(request: &SimulationRequest, effort: Effort) -> Result<Simulation, SimulationError> {
    let plan = Plan::new(request, |spec| match synthesize_on(spec, effort.threads) {
        Outcome::Certified(s) => {
            Ok(crate::verification::synthesized_gains(&s).map_err(|e| e.within("specification"))?)
        }
        Outcome::Infeasible(r) => Err(SimulationError::Infeasible(r)),
    })?;
    Ok(plan.run_on(effort.threads))
}

/// Validates (planning the trajectory unless `planned` already holds it), synthesizes and
/// certifies, then verifies by simulation.
pub fn make_table(
    request: TableSpecification,
    planned: Option<Trajectory>,
    effort: Effort,
) -> Result<VerifiedTable, Refusal> {
    let valid = request.clone().validate_planned(planned).map_err(Refusal::Invalid)?;
    let synthesis = match synthesize_on(&valid.spec, effort.threads) {
        Outcome::Infeasible(i) => return Err(Refusal::Infeasible(i)),
        Outcome::Certified(s) => *s,
    };
    let mut verification =
        crate::verification::run_scenarios(&valid, &synthesis, effort.threads).map_err(Refusal::Invalid)?;
    verification.nominal.report.reference = Some(valid.reference.clone());
    if let Some((case, scenario, at)) = failed_case(&valid.spec, &verification) {
        return Err(Refusal::VerificationFailed(Box::new(FailedVerification {
            case,
            scenario,
            at,
            synthesis,
            verification: verification.nominal.report,
        })));
    }
    Ok(VerifiedTable { specification: request, valid: valid.spec, synthesis, verification })
}
