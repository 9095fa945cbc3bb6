//! pdc-core: the numerical core of pdc-gains. From a specification to a verified gain table, and
//! back on the robot: offline verification, exports and the controller it runs.
//!
//! The pipeline's stages, one folder each, in order; a module imports only from its own stage or
//! an earlier one (`tests/integration/layout.rs` checks it, and that no imports run in a circle
//! besides the solver's `lmi::dense_ipm`/`lmi::problem` pair):
//!
//! 1. `spec/` -> the specification an engineer writes, and the strict JSON input it is read from
//! 2. `model/` -> the TS polytope, the predictor's delay analysis, the gain types and their rows
//! 3. `lmi/` -> the LMI problems and the two solvers (Clarabel, the dense interior point)
//! 4. `certificate/` -> the independent re-check of gains: floating, exact, refutations, guarantee
//! 5. `synthesis/` -> PDC and observer gains from the LMIs, the frontier, given gains certified
//! 6. `trajectory/` -> the reference: a planned Bezier path and its velocity profile
//! 7. `control/` -> the controller with its predictor observer, and the runtime a robot steps
//! 8. `simulation/` -> the closed loop simulated on the cases, measured and judged
//! 9. `verification/` -> the randomized scenarios a table is verified on
//! 10. `table/` -> a table specification, the pipeline [`make_table`], the gain table, its figures
//! 11. `deploy/` -> on the robot's side: [`export`]s and [`offline_verify`] of a finished table
//!
//! [`certify_given_gains`] certifies gains an engineer brings. `lib.rs` is the facade: the
//! public paths below re-export the stages' types.
//!
//! No I/O, no process-wide settings, no threads of its own: the caller passes how many threads a
//! verification may use ([`Effort`]); the BLAS is the reference one, linked statically by
//! `build.rs`, which has no threads or global state either. Every input is parsed into a validated type first; errors are [`InputError`]s
//! naming the field.

#![warn(unreachable_pub)]

mod certificate;
mod control;
mod deploy;
mod lmi;
mod model;
mod simulation;
mod spec;
mod synthesis;
mod table;
mod trajectory;
mod verification;

pub use control::{controller, runtime};
pub use deploy::{export, offline_verify};
pub use model::angle;
pub use table::plot;

/// A digest of this build's core sources and lock file (16 hex digits): builds with the same id
/// give the same verdicts, so a remembered infeasible answer is reused only by such a build.
pub const SOURCE_ID: &str = env!("PDC_CORE_SOURCE_ID");

pub use certificate::guarantee::{CoverableFraction, Coverage, DelayStanding, Guarantee, GuaranteeProof};
pub use certificate::refutation::{
    recheck as recheck_refutation, DualPoint, Refutation, RefutationKind, RefutedConditions,
};
pub use simulation::cases::Case;
pub use simulation::robot::Robot;
pub use simulation::{Simulation, SimulationError, SimulationReport, SimulationRequest};
pub use spec::input::{deserialize, from_json, InputError};
pub use spec::specification::{
    DelaySpec, ErrorBox, InputLimit, ObserverSpec, Specification, ValidSpec, VelocityBounds,
};
pub use synthesis::frontier::{frontier, Frontier, FrontierPoint, Grid, RequestedPoint};
pub use synthesis::frontier::{
    DECAY_RATE_CAP, DEFAULT_POINTS as FRONTIER_DEFAULT_POINTS, MAX_POINTS as FRONTIER_MAX_POINTS,
};
pub use synthesis::given_gains::{certify_given_gains, CertificationRequest};
pub use synthesis::{
    synthesize, synthesize_on, FailedCondition, Infeasibility, NearestFeasible, Outcome, Synthesis, Undecided,
};
pub use table::frontier_request::FrontierRequest;
pub use table::gain_table::{is_table_id, table_id, GainTable, Provenance, SolverInfo};
pub use table::pipeline::{
    make_table, report_of, simulate, Effort, FailedVerification, Refusal, VerifiedTable,
};
#[cfg(feature = "openapi")]
pub use table::specification::TableSpecificationDoc;
pub use table::specification::{TableSpecification, UnplannedSpecification};
pub use trajectory::{fit, TrajectoryPlanRequest, TrajectoryReport, TrajectoryRequest};

/// The stages behind [`make_table`], one by one: for benchmarks, and for engineers timing or
/// checking one of them. The pipeline is the way to a table.
pub mod stages {
    pub use crate::certificate::exact::nudge::{nudge_below_margin, Nudged};
    pub use crate::certificate::exact::{ldl_positive_definite, prove_exact, ExactCertificate, ExactClaim};
    pub use crate::certificate::{certify_controller, certify_observer, ControllerClaim};
    pub use crate::lmi::{Accuracy, Method, SolverSettings, Verdict};
    pub use crate::model::gains::GainSet;
    pub use crate::model::gains::PolytopeReport;
    pub use crate::model::polytope::Polytope;
    pub use crate::simulation::Plan;
    pub use crate::synthesis::controller_problem;
    pub use crate::synthesis::duals::bench_support::DualInput;
    pub use crate::synthesis::guarantee_with_fraction;
    pub use crate::synthesis::pdc::{
        ControllerCandidate, ControllerProblem, Encoding, MarginChoice, SigmaSquared,
    };
    pub use crate::synthesis::search::{certified_controller, certified_observer, Search};
    pub use crate::verification::{run_scenarios, Verification};
}
