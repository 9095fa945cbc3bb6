//! The nearest feasible settings when a request is infeasible.
//!
//! sigma^2 enters Lemma 2 linearly, so the smallest sigma^2 for the requested decay rate is one SDP.
//! The decay rate multiplies X (a generalised eigenvalue problem), so the largest decay rate for
//! the requested sigma^2 is found by bisection: feasibility is monotone in gamma, because a
//! solution at gamma is one at every smaller gamma.
//! Every value suggested here has been synthesised and certified, not only solved.

use super::pdc::{ControllerProblem, Encoding, SigmaSquared};
use super::search::{certified_controller, certified_observer, SolverRun};
use crate::lmi::{SolverSettings, Verdict};
use crate::polytope::Polytope;

/// Relative resolution of the decay-rate bisections.
pub(crate) const BISECTION_RELATIVE_TOLERANCE: f64 = 1e-3;

/// Headroom added to the smallest sigma^2, so that the suggestion is strictly feasible (at the
/// optimum itself the margins are tight and a fresh solve may stall).
pub(crate) const SIGMA_HEADROOM: f64 = 1e-3;

/// Largest `g` in `[0, infeasible_at)` with `feasible(g)`, to the bisection tolerance; `None` when
/// even `g = 0` fails.
pub(crate) fn largest_feasible(infeasible_at: f64, mut feasible: impl FnMut(f64) -> bool) -> Option<f64> {
    if !feasible(0.0) {
        return None;
    }
    let (mut lo, mut hi) = (0.0, infeasible_at);
    while hi - lo > BISECTION_RELATIVE_TOLERANCE * hi {
        let mid = 0.5 * (lo + hi);
        if feasible(mid) {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    Some(lo)
}

/// The smallest sigma^2 (plus headroom) for which Lemma 1 + 2 hold at `problem.decay_rate`,
/// confirmed by a certified synthesis at the suggested value.
pub(crate) fn smallest_sigma_squared(
    problem: &ControllerProblem,
    error_box: [f64; 3],
    runs: &mut Vec<SolverRun>,
) -> Option<f64> {
    let minimize = ControllerProblem { sigma_squared: SigmaSquared::Minimize, ..problem.clone() };
    let optimum = minimize.solve(Encoding::Full, SolverSettings::ACCURATE)?;
    runs.push(SolverRun {
        stage: "smallest sigma^2".into(),
        verdict: optimum.verdict,
        certified: false,
        report: optimum.report.clone(),
    });
    if optimum.verdict != Verdict::Candidate || !optimum.sigma_squared.is_finite() {
        return None;
    }
    let mut suggestion = optimum.sigma_squared * (1.0 + SIGMA_HEADROOM);
    for _ in 0..3 {
        let fixed = ControllerProblem { sigma_squared: SigmaSquared::Fixed(suggestion), ..problem.clone() };
        if certified_controller(&fixed, error_box, runs).is_certified() {
            return Some(suggestion);
        }
        suggestion *= 1.01;
    }
    None
}

/// The largest decay rate below the requested one for which Lemma 1 + 2 hold at the requested sigma^2.
pub(crate) fn largest_decay_rate(
    problem: &ControllerProblem,
    error_box: [f64; 3],
    runs: &mut Vec<SolverRun>,
) -> Option<f64> {
    largest_feasible(problem.decay_rate, |gamma| {
        let trial = ControllerProblem { decay_rate: gamma, ..problem.clone() };
        certified_controller(&trial, error_box, runs).is_certified()
    })
}

/// The largest observer decay rate below `alpha` for which Lemma 3 holds.
pub(crate) fn largest_observer_decay_rate(
    polytope: &Polytope,
    alpha: f64,
    runs: &mut Vec<SolverRun>,
) -> Option<f64> {
    largest_feasible(alpha, |a| certified_observer(polytope, a, runs).is_certified())
}
