//! Solve, then certify: the solver's answer counts only once the independent re-check holds.
//!
//! Each search tries the cheap encoding with the dense method first and escalates (Clarabel at
//! early-stop accuracy, at its default tolerances, then the full encoding) only when the
//! certificate fails or the cheap encoding finds nothing; the symmetric restriction's
//! "infeasible" proves nothing, and the dense method never says it.

use super::observer::{solve_observer, ObserverCandidate};
use super::pdc::{ControllerCandidate, ControllerProblem, Encoding, SigmaSquared};
use crate::certificate::{
    certify_controller, certify_observer, ControllerCertificate, ControllerClaim, ObserverCertificate,
};
use crate::lmi::{SolverReport, SolverSettings, Verdict};
use crate::polytope::Polytope;
use serde::{Deserialize, Serialize};

/// One solver run, as recorded in the certificate: what was solved and whether its answer passed.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SolverRun {
    /// e.g. `lemma1+2 symmetric`, `lemma3`.
    pub stage: String,
    pub verdict: Verdict,
    /// Whether the independent re-check of this run's answer held.
    pub certified: bool,
    pub report: SolverReport,
}

/// How a search ended.
#[derive(Clone, Debug)]
pub enum Search<C, K> {
    Certified(C, K),
    /// The solver proved primal infeasibility of the full conditions.
    Infeasible,
    /// No certified answer and no proof of infeasibility (numerical trouble).
    Undecided(String),
}

impl<C, K> Search<C, K> {
    pub fn is_certified(&self) -> bool {
        matches!(self, Search::Certified(..))
    }
}

/// The settings each attempt tries in turn: the dense method, then Clarabel's early stop and its
/// defaults (the only ones whose "infeasible" counts).
const ACCURACIES: [SolverSettings; 3] =
    [SolverSettings::DENSE, SolverSettings::FAST, SolverSettings::ACCURATE];

/// How the attempts at one encoding ended; `Undecided` holds the solver's last status alone.
type Attempt = Search<ControllerCandidate, ControllerCertificate>;

/// Re-checks a candidate of `problem` against every LMI `problem` imposes, with the sigma^2 the
/// problem fixes (or, when it fixes none, the candidate's own).
pub(crate) fn certify_candidate(
    problem: &ControllerProblem,
    candidate: &ControllerCandidate,
    error_box: [f64; 3],
) -> ControllerCertificate {
    let sigma_squared = match problem.sigma_squared {
        SigmaSquared::Fixed(s) => s,
        _ => candidate.sigma_squared,
    };
    let claim = ControllerClaim {
        polytope: problem.polytope,
        decay_rate: problem.decay_rate,
        sigma_squared,
        initial_error: problem.initial_error,
        error_box,
    };
    let mut cert = certify_controller(&claim, &candidate.gains, &candidate.x);
    if problem.sigma_squared == SigmaSquared::Unconstrained {
        // Lemma 2 was not imposed: only Lemma 1 and X > 0 are claimed.
        cert.holds = cert.x_positive.holds && cert.lemma1_diagonal.holds && cert.lemma1_pairs.holds;
    }
    if problem.ellipsoid_box.is_some() {
        cert.holds &= cert.ellipsoid_in_box.holds;
    }
    cert
}

/// One encoding, with each of `accuracies` in turn.
fn attempt(
    problem: &ControllerProblem,
    encoding: Encoding,
    accuracies: &[SolverSettings],
    error_box: [f64; 3],
    runs: &mut Vec<SolverRun>,
) -> Attempt {
    let mut last = String::from("no solver run");
    for &settings in accuracies {
        let Some(candidate) = problem.solve(encoding, settings) else { break };
        let stage = format!("lemma1+2 {}", encoding.name());
        let certificate = (candidate.verdict == Verdict::Candidate)
            .then(|| certify_candidate(problem, &candidate, error_box));
        let certified = certificate.as_ref().is_some_and(|c| c.holds);
        last = candidate.report.status.clone();
        let verdict = candidate.verdict;
        runs.push(SolverRun { stage, verdict, certified, report: candidate.report.clone() });
        match (verdict, certificate) {
            (_, Some(cert)) if cert.holds => return Search::Certified(candidate, cert),
            (Verdict::Infeasible, _) => return Search::Infeasible,
            _ => {}
        }
    }
    Search::Undecided(last)
}

fn undecided<C, K>(last: &str) -> Search<C, K> {
    Search::Undecided(format!("the solver ended with status {last} and its answer did not pass the re-check"))
}

/// Lemma 1 + 2, certified against `error_box` (which the certificate reports on).
pub fn certified_controller(
    problem: &ControllerProblem,
    error_box: [f64; 3],
    runs: &mut Vec<SolverRun>,
) -> Search<ControllerCandidate, ControllerCertificate> {
    let last = match attempt(problem, Encoding::Symmetric, &ACCURACIES, error_box, runs) {
        Search::Certified(c, k) => return Search::Certified(c, k),
        // The symmetric restriction's infeasibility proves nothing: the full problem decides.
        Search::Infeasible => String::from("no solver run"),
        Search::Undecided(last) => last,
    };
    match attempt(problem, Encoding::Full, &ACCURACIES, error_box, runs) {
        Search::Certified(c, k) => Search::Certified(c, k),
        Search::Infeasible => Search::Infeasible,
        Search::Undecided(full) => undecided(if full == "no solver run" { &last } else { &full }),
    }
}

/// Stage name of the full problem's smallest-sigma^2 solve in the solver runs.
pub(crate) const SMALLEST_SIGMA_STAGE: &str = "smallest sigma^2 full";

/// Stage name of the symmetric relaxation's smallest-sigma^2 solve.
pub(crate) const SMALLEST_SIGMA_RELAXATION_STAGE: &str = "smallest sigma^2 symmetric relaxation";

/// Whether the smallest sigma^2 of the full problem or of a relaxation of it refutes `requested`:
/// Clarabel found no solution at all, or the solve's checked lower bound exceeds `requested`
/// (closer calls are left to a fixed-sigma^2 solve of the full problem).
fn refutes(optimum: &ControllerCandidate, requested: f64) -> bool {
    match optimum.verdict {
        // Lemma 1 (with the box, when imposed) has no solution at any sigma^2.
        Verdict::Infeasible => true,
        Verdict::Candidate => optimum.lower_bound.is_some_and(|b| b > requested),
        Verdict::Undecided => false,
    }
}

/// [`certified_controller`] for a fixed sigma^2, deciding with accurate solves of the smallest
/// sigma^2 where the dense method finds no certified point of the symmetric restriction: the
/// symmetric relaxation's first, then the full problem's. Either refutes the request (a checked
/// lower bound on its smallest sigma^2 above it, or no solution at all); the full problem's, when
/// it was solved, is also where the nearest feasible settings start, so it is returned for them. Clarabel is not asked about
/// the restriction: its "infeasible" would prove nothing, and a feasible request the dense method
/// misses still gets its table from the full problem's search below.
pub(crate) fn certified_controller_or_smallest_sigma(
    problem: &ControllerProblem,
    error_box: [f64; 3],
    runs: &mut Vec<SolverRun>,
) -> (Search<ControllerCandidate, ControllerCertificate>, Option<ControllerCandidate>) {
    let SigmaSquared::Fixed(requested) = problem.sigma_squared else {
        return (certified_controller(problem, error_box, runs), None);
    };
    if let Search::Certified(c, k) =
        attempt(problem, Encoding::Symmetric, &[SolverSettings::DENSE], error_box, runs)
    {
        return (Search::Certified(c, k), None);
    }
    let minimize = ControllerProblem { sigma_squared: SigmaSquared::Minimize, ..problem.clone() };
    // The symmetric relaxation (half the full problem's cones) refutes most infeasible requests:
    // its smallest sigma^2 is at most 1.5% below the full problem's on the paper's polytope.
    let record = |runs: &mut Vec<SolverRun>, c: &ControllerCandidate| {
        runs.push(SolverRun {
            stage: SMALLEST_SIGMA_RELAXATION_STAGE.into(),
            verdict: c.verdict,
            certified: false,
            report: c.report.clone(),
        })
    };
    let relaxed = minimize
        .solve_dense_first(Encoding::SymmetricRelaxation, SolverSettings::ACCURATE, |c| record(runs, c));
    if let Some(relaxed) = relaxed {
        if refutes(&relaxed, requested) {
            return (Search::Infeasible, None);
        }
    }
    let Some(optimum) = minimize.solve(Encoding::Full, SolverSettings::ACCURATE) else {
        return (certified_controller(problem, error_box, runs), None);
    };
    runs.push(SolverRun {
        stage: SMALLEST_SIGMA_STAGE.into(),
        verdict: optimum.verdict,
        certified: false,
        report: optimum.report.clone(),
    });
    if refutes(&optimum, requested) {
        return (Search::Infeasible, Some(optimum));
    }
    let search = match attempt(problem, Encoding::Full, &ACCURACIES, error_box, runs) {
        Search::Certified(c, k) => Search::Certified(c, k),
        Search::Infeasible => Search::Infeasible,
        Search::Undecided(last) => undecided(&last),
    };
    (search, Some(optimum))
}

/// Lemma 3 at observer decay rate `alpha`, certified.
pub fn certified_observer(
    polytope: &Polytope,
    alpha: f64,
    runs: &mut Vec<SolverRun>,
) -> Search<ObserverCandidate, ObserverCertificate> {
    let mut last = String::from("no solver run");
    for settings in ACCURACIES {
        let candidate = solve_observer(polytope, alpha, settings);
        let certificate = (candidate.verdict == Verdict::Candidate)
            .then(|| certify_observer(polytope, &candidate.gains, &candidate.p, alpha));
        let certified = certificate.as_ref().is_some_and(|c| c.holds);
        last = candidate.report.status.clone();
        runs.push(SolverRun {
            stage: "lemma3".into(),
            verdict: candidate.verdict,
            certified,
            report: candidate.report.clone(),
        });
        match (candidate.verdict, certificate) {
            (_, Some(cert)) if cert.holds => return Search::Certified(candidate, cert),
            (Verdict::Infeasible, _) => return Search::Infeasible,
            _ => {}
        }
    }
    Search::Undecided(format!("the solver ended with status {last} and its answer did not pass the re-check"))
}
