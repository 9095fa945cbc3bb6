//! Solve, then certify: the solver's answer counts only once the independent re-check holds.
//!
//! Each search tries the cheap encoding at early-stop accuracy first and escalates (default
//! tolerances, then the full encoding) only when the certificate fails or the cheap encoding says
//! "infeasible", which for the symmetric restriction proves nothing.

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

const ACCURACIES: [SolverSettings; 2] = [SolverSettings::FAST, SolverSettings::ACCURATE];

/// Lemma 1 + 2, certified against `error_box` (which the certificate reports on).
pub fn certified_controller(
    problem: &ControllerProblem,
    error_box: [f64; 3],
    runs: &mut Vec<SolverRun>,
) -> Search<ControllerCandidate, ControllerCertificate> {
    let mut last = String::from("no solver run");
    for encoding in [Encoding::Symmetric, Encoding::Full] {
        for settings in ACCURACIES {
            let Some(candidate) = problem.solve(encoding, settings) else { break };
            let stage = format!("lemma1+2 {}", if encoding == Encoding::Full { "full" } else { "symmetric" });
            let certificate = (candidate.verdict == Verdict::Candidate).then(|| {
                let claim = ControllerClaim {
                    polytope: problem.polytope,
                    decay_rate: problem.decay_rate,
                    sigma_squared: candidate.sigma_squared,
                    initial_error: problem.initial_error,
                    error_box,
                };
                let mut cert = certify_controller(&claim, &candidate.gains, &candidate.x);
                if problem.sigma_squared == SigmaSquared::Unconstrained {
                    // Lemma 2 was not imposed: only Lemma 1 and X > 0 are claimed.
                    cert.holds =
                        cert.x_positive.holds && cert.lemma1_diagonal.holds && cert.lemma1_pairs.holds;
                }
                if problem.ellipsoid_box.is_some() {
                    cert.holds &= cert.ellipsoid_in_box.holds;
                }
                cert
            });
            let certified = certificate.as_ref().is_some_and(|c| c.holds);
            last = candidate.report.status.clone();
            let verdict = candidate.verdict;
            runs.push(SolverRun { stage, verdict, certified, report: candidate.report.clone() });
            match (verdict, certificate) {
                (_, Some(cert)) if cert.holds => return Search::Certified(candidate, cert),
                (Verdict::Infeasible, _) if encoding == Encoding::Full => return Search::Infeasible,
                (Verdict::Infeasible, _) => break,
                _ => {}
            }
        }
    }
    Search::Undecided(format!("the solver ended with status {last} and its answer did not pass the re-check"))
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
