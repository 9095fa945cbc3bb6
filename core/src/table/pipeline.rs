//! The one place where a gain table is made: a table specification in, a verified table body or
//! a refusal out. `pdc-gains synth` and `POST /v1/gain-tables` both call [`make_table`]; what
//! they add (printing; signing and storing) needs the clock, a key or a disk, so it stays there.

use crate::simulation::cases::Case;
use crate::simulation::verdict::FailureKind;
use crate::simulation::{Plan, Simulation, SimulationError, SimulationReport, SimulationRequest};
use crate::spec::input::InputError;
use crate::spec::specification::ValidSpec;
use crate::synthesis::{synthesize_on, Infeasibility, Outcome, Synthesis, Undecided};
use crate::table::gain_table::{GainTable, Provenance};
use crate::table::specification::TableSpecification;
use crate::trajectory::Trajectory;
use crate::verification::ValidTableSpecification;
use crate::verification::{failure, Verification};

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

    /// The verification's nominal run with its traces (every step of each case, or every few
    /// up to 4000 points): what a robot's closed loop is compared with.
    pub fn nominal(&self) -> &crate::simulation::Simulation {
        &self.verification.nominal
    }

    /// Draws the verification's figures (`report.svg`): only for a caller that keeps
    /// them. `None` when they cannot be drawn within [`crate::table::plot::MAX_REPORT_BYTES`].
    pub fn draw_report(&self) -> Option<String> {
        crate::table::plot::verification_report(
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

/// A table's `report.svg`, derived from the table alone: the loops its figure draws run again
/// (the same scenarios from the same seed, on the same gains: a run is deterministic whatever
/// `effort`; the cases the figure does not draw are left out, about half of the work) and drawn
/// as [`VerifiedTable::draw_report`] draws it, byte for byte. The figure is not
/// stored with the table; the service renders it on demand. `Ok(None)` when it cannot be drawn
/// within [`crate::table::plot::MAX_REPORT_BYTES`]; an error when the table's specification no
/// longer validates or the table has no guarantee (one made before guarantees existed).
pub fn report_of(table: &GainTable, effort: Effort) -> Result<Option<String>, InputError> {
    let valid = table.specification.clone().validate_planned(None)?;
    let guarantee = table.guarantee.as_ref().ok_or_else(|| {
        InputError::new(
            "guarantee",
            "the table has none (made by an older version): no report can be derived",
        )
    })?;
    let certified = crate::verification::Certified {
        controller: &table.controller,
        observer: &table.observer,
        guarantee,
    };
    let traces = crate::verification::figure_traces(&valid, certified, effort.threads)?;
    Ok(crate::table::plot::report_of_traces(&traces))
}

/// Why no table is made. Each is an answer to the caller, not a failure of the pipeline.
#[derive(Clone, Debug)]
pub enum Refusal {
    /// An input the checks before synthesis reject (including bounds a trajectory supplied).
    Invalid(InputError),
    /// No certifiable gains exist (an exact refutation proves it); the nearest feasible settings
    /// are in the report.
    Infeasible(Box<Infeasibility>),
    /// Neither certified gains nor a refutation: what was tried. Not to be stored or cached.
    Undecided(Box<Undecided>),
    /// Certified gains whose verification failed: the prescribed case diverged or, from a start
    /// the proof covers, left the error box or passed the input limit, or the ideal loop
    /// contradicted the proof. Nothing is signed.
    VerificationFailed(Box<FailedVerification>),
}

/// Certified gains that failed their verification, with the evidence.
#[derive(Clone, Debug)]
pub struct FailedVerification {
    /// What failed (the first failed check; `verification.scenarios.verdict.failed` has all).
    pub kind: FailureKind,
    /// The case that failed it: the prescribed one, or `ideal` for a check of the proof.
    pub case: Case,
    /// The first scenario it failed in (0: the nominal one).
    pub scenario: usize,
    /// When it diverged (s); for another check, the end of the run (it is over the whole run).
    pub at: f64,
    /// What was measured against what, in one line.
    pub reason: String,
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
        Outcome::Undecided(u) => Err(SimulationError::Undecided(u)),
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
        Outcome::Undecided(u) => return Err(Refusal::Undecided(u)),
        Outcome::Certified(s) => *s,
    };
    verify(request, &valid, synthesis, effort)
}

/// Verifies certified gains by simulation and refuses them on the verdict's first failure.
fn verify(
    request: TableSpecification,
    valid: &ValidTableSpecification,
    synthesis: Synthesis,
    effort: Effort,
) -> Result<VerifiedTable, Refusal> {
    let mut verification =
        crate::verification::run_scenarios(valid, &synthesis, effort.threads).map_err(Refusal::Invalid)?;
    verification.nominal.report.reference = Some(valid.reference.clone());
    if let Some(f) = failure(&verification) {
        return Err(Refusal::VerificationFailed(Box::new(FailedVerification {
            kind: f.kind,
            case: f.case,
            scenario: f.scenario,
            at: f.at,
            reason: f.reason,
            synthesis,
            verification: verification.nominal.report,
        })));
    }
    Ok(VerifiedTable { specification: request, valid: valid.spec.clone(), synthesis, verification })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The paper's request with e(0) scaled by 0.2: covered, so every scenario is one the proof
    /// speaks of.
    fn covered_request() -> TableSpecification {
        let mut v: serde_json::Value =
            serde_json::from_str(include_str!("../../../fixtures/paper-feasible/request.json")).unwrap();
        for k in 0..3 {
            v["input_limit"]["initial_error"][k] =
                (0.2 * v["input_limit"]["initial_error"][k].as_f64().unwrap()).into();
        }
        TableSpecification::from_json(&v.to_string()).unwrap()
    }

    /// The verdict of the covered request's true synthesis with its guarantee doctored.
    fn doctored(doctor: impl Fn(&mut Synthesis)) -> Result<VerifiedTable, Refusal> {
        let request = covered_request();
        let valid = request.clone().validate_planned(None).unwrap();
        let Outcome::Certified(synthesis) = synthesize_on(&valid.spec, 2) else { panic!("certified") };
        let mut synthesis = *synthesis;
        assert!(synthesis.guarantee.initial_error_covered, "{}", synthesis.guarantee.claim);
        doctor(&mut synthesis);
        verify(request, &valid, synthesis, Effort { threads: 2 })
    }

    /// The report derived from the stored table is the one drawn when the table was made.
    #[test]
    fn a_report_derived_from_the_table_is_the_one_drawn_when_it_was_made() {
        let request =
            TableSpecification::from_json(include_str!("../../../fixtures/paper-feasible/request.json"))
                .unwrap();
        let made = make_table(request, None, Effort { threads: 2 }).expect("a table");
        let drawn = made.draw_report().expect("a report");
        let provenance = Provenance {
            service_version: "test".into(),
            solver: crate::table::gain_table::SolverInfo::clarabel(),
            specification_hash: made.specification().hash(),
            created_at: "2026-01-01T00:00:00Z".into(),
            key_id: "k".into(),
        };
        let table = made.into_table(provenance);
        // Through JSON, as the service stores and reads it.
        let table: GainTable = serde_json::from_str(&serde_json::to_string(&table).unwrap()).unwrap();
        for threads in [1, 3] {
            let start = std::time::Instant::now();
            let derived = report_of(&table, Effort { threads }).unwrap().expect("a report");
            eprintln!("derived on {threads} thread(s) in {:?}, {} bytes", start.elapsed(), derived.len());
            assert!(
                derived == drawn,
                "the derived report differs ({} vs {} bytes)",
                derived.len(),
                drawn.len()
            );
        }
    }

    fn refused_for(result: Result<VerifiedTable, Refusal>) -> FailureKind {
        match result {
            Err(Refusal::VerificationFailed(f)) => {
                assert!(!f.verification.scenarios.as_ref().unwrap().verdict.passed);
                f.kind
            }
            Err(other) => panic!("refused otherwise: {other:?}"),
            Ok(_) => panic!("a broken proof was signed"),
        }
    }

    /// The true guarantee passes; one that claims a 50 times faster decay, a level set 4 times
    /// larger (drawn starts then leave the box's ellipsoid) or a quarter of the input bound is
    /// caught by the ideal case, each by its own check.
    #[test]
    fn a_broken_proof_is_refused_by_the_ideal_case() {
        let passed = doctored(|_| {}).expect("the true guarantee passes");
        assert!(passed.verification().scenarios.as_ref().unwrap().verdict.passed);
        let decay = doctored(|s| s.guarantee.decay_rate *= 50.0);
        assert_eq!(refused_for(decay), FailureKind::SlowerThanProvenDecay);
        let input = doctored(|s| s.guarantee.input_bound *= 0.25);
        assert_eq!(refused_for(input), FailureKind::OverProvenInputBound);
        // Starts drawn in a level set 4 times the true one reach twice the box along an axis.
        let level = doctored(|s| s.guarantee.covered_level *= 4.0);
        assert_eq!(refused_for(level), FailureKind::LeftCoveredRegion);
    }
}
