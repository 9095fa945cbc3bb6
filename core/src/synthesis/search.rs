//! Solve, then certify: the solver's answer counts only once the independent re-check holds.
//!
//! Each search tries the cheap encoding with the dense method first and escalates (Clarabel at
//! early-stop accuracy, at its default tolerances, then the full encoding) only when the
//! certificate fails or the cheap encoding finds nothing. No solver status refutes: only an
//! exact refutation ([`crate::certificate::refutation`]) from the full problem's dual point at
//! the certified margin does, and what neither certifies nor refutes is undecided.

use super::observer::{solve_observer, ObserverCandidate};
use super::pdc::{ControllerCandidate, ControllerProblem, Encoding, MarginChoice, SigmaSquared};
use super::PolytopeReport;
use crate::certificate::refutation::{self, Refutation, RefutationKind, RefutedConditions};
use crate::certificate::{
    certify_controller, certify_observer, ControllerCertificate, ControllerClaim, ObserverCertificate,
};
use crate::lmi::{Method, SolverReport, SolverSettings, Verdict};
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
    /// Proven: an exact refutation (re-checked) says no certifiable point exists. A solver's
    /// status alone never ends a search here.
    Refuted(Box<Refutation>),
    /// No certified answer and no proof that none exists: what was tried.
    Undecided(String),
}

impl<C, K> Search<C, K> {
    pub fn is_certified(&self) -> bool {
        matches!(self, Search::Certified(..))
    }
}

/// The settings each attempt tries in turn: the dense method, then Clarabel's early stop and its
/// defaults.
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

/// One encoding, with each of `accuracies` in turn. A solver's "infeasible" ends the attempt
/// (a more accurate solve would say the same) but refutes nothing.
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
            (Verdict::Infeasible, _) if settings.method == Method::Clarabel => break,
            _ => {}
        }
    }
    Search::Undecided(last)
}

fn undecided<C, K>(last: &str) -> Search<C, K> {
    Search::Undecided(format!("the solver ended with status {last} and its answer did not pass the re-check"))
}

/// Lemma 1 + 2, certified against `error_box` (which the certificate reports on): a search for a
/// point, which never refutes.
pub fn certified_controller(
    problem: &ControllerProblem,
    error_box: [f64; 3],
    runs: &mut Vec<SolverRun>,
) -> Search<ControllerCandidate, ControllerCertificate> {
    let last = match attempt(problem, Encoding::Symmetric, &ACCURACIES, error_box, runs) {
        Search::Certified(c, k) => return Search::Certified(c, k),
        Search::Refuted(r) => return Search::Refuted(r),
        Search::Undecided(last) => last,
    };
    match attempt(problem, Encoding::Full, &ACCURACIES, error_box, runs) {
        Search::Certified(c, k) => Search::Certified(c, k),
        Search::Refuted(r) => Search::Refuted(r),
        Search::Undecided(full) => undecided(if full == "no solver run" { &last } else { &full }),
    }
}

/// Stage name of the full problem's smallest-sigma^2 solve at the certified margin.
pub(crate) const SMALLEST_SIGMA_STAGE: &str = "smallest sigma^2 full";

/// Stage name of the solve of the point with the most room at the requested sigma^2.
pub(crate) const LARGEST_MARGIN_STAGE: &str = "largest margin full";

/// The exact refutation a solve's dual point makes, if it makes one: from an optimum of the
/// smallest sigma^2 (a bound), or from a solver's ray of infeasibility. `conditions` describes
/// the problem `problem` poses (Lemma 2 when it has sigma^2, the box when imposed).
pub(crate) fn refutation_from(
    problem: &ControllerProblem,
    solved: &ControllerCandidate,
) -> Result<Refutation, String> {
    // Any dual point is worth checking: the dense method at the certified margin stalls on its
    // dual residual (3e-7 on the paper's request, where it asks 1e-7) at a gap of 7e-8, and its
    // point, corrected exactly, still proves a bound. The check decides, not the status.
    let kind = match solved.verdict {
        Verdict::Infeasible => RefutationKind::Infeasible,
        _ if problem.sigma_squared == SigmaSquared::Minimize => RefutationKind::SigmaSquaredBound,
        _ => {
            return Err(format!(
                "the solve ended {}: no ray of infeasibility to refute with",
                solved.report.status
            ))
        }
    };
    if solved.dual.is_empty() || !solved.dual.iter().all(|v| v.is_finite()) {
        return Err(format!("the solve ended {} without a finite dual point", solved.report.status));
    }
    let premises = PolytopeReport::new(problem.polytope).premises;
    let lemma2 = problem.sigma_squared != SigmaSquared::Unconstrained;
    // Lemma 1 alone is homogeneous: X >= I fixes its scale (as `ControllerProblem::build` does).
    let floor =
        if lemma2 || problem.ellipsoid_box.is_some() { refutation::margin_text() } else { "1".into() };
    let conditions = RefutedConditions {
        premises,
        decay_rate: problem.decay_rate,
        initial_error: lemma2.then_some(problem.initial_error),
        ellipsoid_box: problem.ellipsoid_box,
        x_floor: floor,
    };
    refutation::refute(kind, conditions, &solved.dual)
}

/// The smallest sigma^2 of the full problem at the certified margin: the dense method, Clarabel
/// accurately where it does not converge or where its dual point proves nothing. Returns the
/// optimum (for the suggestions) and the exact refutation it makes, if any.
pub(crate) fn smallest_sigma_decided(
    problem: &ControllerProblem,
    runs: &mut Vec<SolverRun>,
    tried: &mut Vec<String>,
) -> (Option<ControllerCandidate>, Option<Result<Refutation, String>>) {
    let minimize = ControllerProblem {
        sigma_squared: SigmaSquared::Minimize,
        margin: MarginChoice::Certified,
        ..problem.clone()
    };
    let mut best: (Option<ControllerCandidate>, Option<Result<Refutation, String>>) = (None, None);
    for settings in [SolverSettings::DENSE, SolverSettings::ACCURATE] {
        let Some(solved) = minimize.solve(Encoding::Full, settings) else { break };
        runs.push(SolverRun {
            stage: SMALLEST_SIGMA_STAGE.into(),
            verdict: solved.verdict,
            certified: false,
            report: solved.report.clone(),
        });
        let refutation = match lemma1_ray(&minimize, &solved) {
            // Without the box, a ray of infeasibility of Lemma 1 + 2 is one of Lemma 1 alone (see
            // `lemma1_ray`): the stronger statement, at no extra solve.
            Some((lemma1, ray)) => {
                refutation_from(&lemma1, &ray).or_else(|_| refutation_from(&minimize, &solved))
            }
            None => refutation_from(&minimize, &solved),
        };
        tried.push(format!(
            "smallest sigma^2 at margin {} (full encoding, {:?}): {}{}",
            refutation::margin_text(),
            settings.method,
            solved.report.status,
            match &refutation {
                Ok(r) => format!(", refutation proven: {}", r.statement),
                Err(why) => format!(", no refutation ({why})"),
            }
        ));
        let proven = refutation.is_ok();
        let better = best.0.as_ref().is_none_or(|b| b.verdict != Verdict::Candidate);
        if better && solved.sigma_squared.is_finite() {
            best.0 = Some(solved);
        }
        best.1 = Some(refutation);
        if proven {
            break;
        }
    }
    best
}

/// Lemma 1 alone, with its ray of infeasibility, from a ray of the smallest-sigma^2 problem
/// without the box. Lemma 2 cannot make that problem infeasible (sigma^2 is free and X scales),
/// and in its ray the sigma^2 equation `sum tr Z22_i = 0` forces every Z22_i, hence every Z12_i,
/// to vanish: the input blocks and the initial-error block only add positive semidefinite terms
/// to X's equation. Folding them into X's floor (its dual `Z_x + sum Z11_i + Z_e[1.., 1..]`) leaves
/// a ray of Lemma 1 with X >= I. `None` where the layout does not apply.
fn lemma1_ray<'a>(
    problem: &ControllerProblem<'a>,
    solved: &ControllerCandidate,
) -> Option<(ControllerProblem<'a>, ControllerCandidate)> {
    let rules = crate::polytope::RULES;
    let (floor, tuan, initial, input) = (6, rules * rules * 6, 10, 15);
    if solved.verdict != Verdict::Infeasible
        || problem.ellipsoid_box.is_some()
        || problem.sigma_squared == SigmaSquared::Unconstrained
        || solved.dual.len() != floor + tuan + initial + rules * input
    {
        return None;
    }
    let z = &solved.dual;
    let mut x_floor: Vec<f64> = z[..floor].to_vec();
    // svec of a 3x3 is the first six entries of the svec of a 5x5 (upper triangle by columns);
    // the initial-error block's X is its rows and columns 1..=3.
    let e = floor + tuan;
    let initial_x = [z[e + 2], z[e + 4], z[e + 5], z[e + 7], z[e + 8], z[e + 9]];
    for (k, v) in x_floor.iter_mut().enumerate() {
        *v += initial_x[k];
        for i in 0..rules {
            *v += z[e + initial + i * input + k];
        }
    }
    x_floor.extend_from_slice(&z[floor..floor + tuan]);
    let lemma1 = ControllerProblem { sigma_squared: SigmaSquared::Unconstrained, ..problem.clone() };
    Some((lemma1, ControllerCandidate { dual: x_floor, ..solved.clone() }))
}

/// An exact refutation of Lemma 1 alone at `problem.decay_rate` (no box, any input): from
/// Clarabel's ray of infeasibility of the full problem at the certified margin, made exact.
/// `None` where Clarabel finds a point or its ray proves nothing.
pub(crate) fn refute_lemma1(problem: &ControllerProblem, runs: &mut Vec<SolverRun>) -> Option<Refutation> {
    // Lemma 1 alone's largest margin on the face every Farkas ray lies on, its dual kept inside
    // the face (`refutation::lemma1_ray`): where the margin is negative, that dual is a ray, and
    // `refute` makes it exact. The dense method first, Clarabel where it proves nothing; a few
    // shifts, as the room inside the face shrinks near the largest decay rate.
    let conditions = RefutedConditions::new(
        &PolytopeReport::new(problem.polytope).premises,
        problem.decay_rate,
        None,
        None,
    );
    for settings in [SolverSettings::DENSE, SolverSettings::ACCURATE] {
        let mut tried: Vec<f64> = Vec::new();
        let mut shift = refutation::lemma1_ray::SHIFT;
        while !tried.contains(&shift) && tried.len() < 3 {
            tried.push(shift);
            let ray = refutation::lemma1_ray::solve(problem, settings, shift)?;
            let refuted = (!ray.z.is_empty())
                .then(|| refutation::refute(RefutationKind::Infeasible, conditions.clone(), &ray.z).ok())
                .flatten();
            let solved = ray.verdict == Verdict::Candidate;
            runs.push(SolverRun {
                stage: format!("lemma1 largest margin on the face (dual shift {shift:e})"),
                verdict: if refuted.is_some() { Verdict::Infeasible } else { Verdict::Undecided },
                certified: refuted.is_some(),
                report: ray.report,
            });
            if refuted.is_some() {
                return refuted;
            }
            // Room at the margin: Lemma 1 alone holds (scaled), nothing to refute.
            if solved && ray.margin.is_some_and(|t| t >= 0.0) {
                return None;
            }
            // The dense method that does not converge does not at another shift either. A solve
            // that ended without an optimum had too large a shift (no ray that far inside: the
            // shifted primal is unbounded); one whose ray the rounding broke, too small a one.
            if !solved && settings.method == Method::Dense {
                break;
            }
            shift = if solved { shift * 10.0 } else { shift / 10.0 };
        }
    }
    None
}

/// Whether a refutation proves the request at `requested` sigma^2 infeasible.
fn refutes(refutation: &Refutation, requested: f64) -> bool {
    match refutation.kind {
        RefutationKind::Infeasible => true,
        RefutationKind::SigmaSquaredBound => {
            refutation.sigma_squared_lower_bound.is_some_and(|b| b > requested)
        }
    }
}

/// The point with the most room at the requested sigma^2 (one margin variable on every LMI,
/// maximised): where it beats the certified margin, its gains certify; it finds the points
/// between s*(1e-6) and s*(2e-6) that the search margin misses.
fn largest_margin_point(
    problem: &ControllerProblem,
    error_box: [f64; 3],
    runs: &mut Vec<SolverRun>,
    tried: &mut Vec<String>,
) -> Option<(ControllerCandidate, ControllerCertificate)> {
    let roomy = ControllerProblem { margin: MarginChoice::Largest, ..problem.clone() };
    for settings in [SolverSettings::DENSE, SolverSettings::ACCURATE] {
        let candidate = roomy.solve(Encoding::Full, settings)?;
        let certificate = (candidate.verdict == Verdict::Candidate)
            .then(|| certify_candidate(problem, &candidate, error_box));
        let certified = certificate.as_ref().is_some_and(|c| c.holds);
        runs.push(SolverRun {
            stage: LARGEST_MARGIN_STAGE.into(),
            verdict: candidate.verdict,
            certified,
            report: candidate.report.clone(),
        });
        tried.push(format!(
            "the point with the most room at the requested sigma^2 (full encoding, {:?}): {}, margin {:.3e}, {}",
            settings.method,
            candidate.report.status,
            candidate.margin.unwrap_or(f64::NAN),
            if certified { "certified" } else { "not certified at the margin" }
        ));
        if let Some(cert) = certificate.filter(|c| c.holds) {
            return Some((candidate, cert));
        }
    }
    None
}

/// How the decision on a fixed-sigma^2 request ended.
pub(crate) struct Decision {
    pub search: Search<ControllerCandidate, ControllerCertificate>,
    /// The full problem's smallest sigma^2 at the certified margin, when it was solved: where the
    /// nearest feasible settings start.
    pub smallest: Option<ControllerCandidate>,
    /// What was tried, for an undecided answer.
    pub tried: Vec<String>,
}

/// [`certified_controller`] for a fixed sigma^2, deciding: the dense method on the symmetric
/// restriction first (most feasible requests end there); else the smallest sigma^2 of the full
/// problem at the certified margin, whose dual point, made exact, refutes the request when its
/// bound exceeds it (or, where the solver finds no solution at all, its ray proves that); else
/// the point with the most room at the requested sigma^2, then the full search. Undecided only
/// when none of these settles it.
pub(crate) fn decide_controller(
    problem: &ControllerProblem,
    error_box: [f64; 3],
    runs: &mut Vec<SolverRun>,
) -> Decision {
    let mut tried = Vec::new();
    let SigmaSquared::Fixed(requested) = problem.sigma_squared else {
        let search = certified_controller(problem, error_box, runs);
        return Decision { search, smallest: None, tried };
    };
    if let Search::Certified(c, k) =
        attempt(problem, Encoding::Symmetric, &[SolverSettings::DENSE], error_box, runs)
    {
        return Decision { search: Search::Certified(c, k), smallest: None, tried };
    }
    tried.push(
        "the symmetric restriction by the dense method at the search margin: no certified point".into(),
    );
    let (smallest, refutation) = smallest_sigma_decided(problem, runs, &mut tried);
    if let Some(Ok(r)) = refutation {
        if refutes(&r, requested) {
            return Decision { search: Search::Refuted(Box::new(r)), smallest, tried };
        }
    }
    if let Some((c, k)) = largest_margin_point(problem, error_box, runs, &mut tried) {
        return Decision { search: Search::Certified(c, k), smallest, tried };
    }
    let search = match attempt(problem, Encoding::Full, &ACCURACIES[1..], error_box, runs) {
        Search::Certified(c, k) => Search::Certified(c, k),
        Search::Refuted(r) => Search::Refuted(r),
        Search::Undecided(last) => {
            tried.push(format!(
                "the full encoding by Clarabel at the search margin: {last}, no certified point"
            ));
            Search::Undecided(format!(
                "no certified point at sigma^2 = {requested}, and no exact refutation below it{}",
                match &smallest {
                    Some(s) if s.verdict == Verdict::Candidate && s.sigma_squared > requested * (1.0 + 1e-6) => format!(
                        " (the solver's smallest sigma^2 at the certified margin is about {:.6}, above the request, but its dual point gave no exact proof)",
                        s.sigma_squared
                    ),
                    Some(s) if s.verdict == Verdict::Candidate => format!(
                        " (the solver's smallest sigma^2 at the certified margin is about {:.6}, within the solver's reach of the request)",
                        s.sigma_squared
                    ),
                    _ => String::new(),
                }
            ))
        }
    };
    Decision { search, smallest, tried }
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
        // Lemma 3 with C = I holds at every decay rate (P = I, N_j = c I for c large), so a
        // solver's "infeasible" here is numerical trouble, never an answer.
        if let Some(cert) = certificate.filter(|c| c.holds) {
            return Search::Certified(candidate, cert);
        }
    }
    Search::Undecided(format!(
        "Lemma 3: the solver ended with status {last} and its answer did not pass the re-check"
    ))
}
