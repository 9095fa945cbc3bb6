//! The solver policy: for each kind of question, which methods run, in which order, how
//! accurately, and what counts as a proof. The searches (`synthesis/`) name these; no other module
//! picks a method or a tolerance.
//!
//! **What counts as a proof.** Nothing a solver says. A point counts once the certificate
//! (`certificate/`) re-checks its matrices with margin; a solver's `Candidate` is only a
//! candidate. A refutation counts once the exact check of `certificate::refutation` (its
//! `proven_bound`, on the dual point made exact) certifies it, and that check takes either
//! method's dual point alike: the dense method's refutes as well as Clarabel's. A solver's
//! `Infeasible` (Clarabel's alone: the dense method never says it) ends a search, since a more
//! accurate solve would say the same, but proves nothing.
//!
//! **The questions.**
//!
//! | question | methods, in order | accuracy |
//! |---|---|---|
//! | find a point ([`FIND_POINT`]: Lemmas 1 + 2, Lemma 3) | dense, Clarabel, Clarabel | [`Accuracy::DENSE_PASS`], [`Accuracy::EARLY_STOP`], [`Accuracy::DEFAULT`] |
//! | find a point, where the dense pass was just tried ([`FIND_POINT_BY_CLARABEL`]) | Clarabel, Clarabel | early stop, default |
//! | a first look at the symmetric restriction ([`FIRST_LOOK`]) | dense | dense pass |
//! | an optimum that steers a search ([`dense_first`] with [`STEER`]: nearest feasible point, largest decay rate) | dense, then Clarabel where it does not converge | dense pass, early stop |
//! | an optimum that is reported ([`dense_first`] with [`REPORT`]: the symmetric smallest sigma^2) | dense, then Clarabel where it does not converge | dense pass, default |
//! | a point or an optimum by Clarabel alone ([`BY_CLARABEL_ALONE`]: given gains' X and P, a frontier's full smallest sigma^2) | Clarabel | default |
//! | the covered fraction's largest t (`synthesis/coverage.rs`, symmetric then full) | dense, Clarabel; dense, Clarabel | [`FRACTION_BY_DENSE`], early stop; dense pass, default |
//! | refute ([`REFUTE`]: the smallest sigma^2 at the certified margin, the largest margin at the requested sigma^2, Lemma 1 alone's ray) | dense, then Clarabel | dense pass ([`BOUND_BY_DENSE`] for the smallest sigma^2, [`for_bound`]), default |
//!
//! The tolerances themselves, and why each, are [`Accuracy`]'s and [`SolverSettings`]'s.

use super::problem::{Accuracy, Method, SolverSettings, Verdict};

/// Find a point: the dense method (about 2.7 times faster a solve), then Clarabel's early
/// stop, then Clarabel's defaults; the first candidate that certifies ends the search.
pub(crate) const FIND_POINT: [SolverSettings; 3] =
    [SolverSettings::DENSE, SolverSettings::FAST, SolverSettings::ACCURATE];

/// [`FIND_POINT`] without its dense pass: where the dense method was just tried on the same
/// problem (a decision's closing full search), and for the frontier's Lemma 1 probes.
pub(crate) const FIND_POINT_BY_CLARABEL: [SolverSettings; 2] =
    [SolverSettings::FAST, SolverSettings::ACCURATE];

/// A first look: the dense method alone, on the symmetric restriction (most feasible requests end
/// there).
pub(crate) const FIRST_LOOK: [SolverSettings; 1] = [SolverSettings::DENSE];

/// The fallback of an optimum that only steers a search (its answer is certified at the end):
/// Clarabel's early stop.
pub(crate) const STEER: SolverSettings = SolverSettings::FAST;

/// The fallback of an optimum that is reported as a number: Clarabel's defaults.
pub(crate) const REPORT: SolverSettings = SolverSettings::ACCURATE;

/// A point or an optimum by Clarabel alone, at its defaults: the given gains' X and P, the full
/// problem's smallest sigma^2 on a frontier where the symmetric restriction does not apply.
pub(crate) const BY_CLARABEL_ALONE: SolverSettings = SolverSettings::ACCURATE;

/// Refute: the solves whose dual points the exact check is given, the dense method first, then
/// Clarabel at its defaults (the smallest sigma^2 through [`for_bound`]).
pub(crate) const REFUTE: [SolverSettings; 2] = [SolverSettings::DENSE, SolverSettings::ACCURATE];

/// The dense method's settings for the smallest sigma^2 whose dual point is to refute: a 1e-5
/// gap where the search's early stop asks 1e-6. On the paper's request its dual residual stalls
/// near 1e-6 from the 30th iteration on, and the eight more it took to end on short steps
/// (a quarter of the solve) bought nothing: the refutation corrects the dual point onto its
/// equations exactly anyway, and 1e-5 of sigma^2 is a hundredth of the 0.1% the bound is to be
/// within of the optimum.
pub(crate) const BOUND_BY_DENSE: SolverSettings = SolverSettings {
    method: Method::Dense,
    accuracy: Accuracy { tol_gap_abs: 1e-5, tol_gap_rel: 1e-5, tol_feas: 1e-5, ..Accuracy::DENSE_PASS },
};

/// The dense method to a 1e-3 relative gap, for the covered fraction's largest t: t is lowered by
/// its headroom anyway, and the looser gap saves 4 of its 24 iterations on the paper-feasible
/// request (t 5e-5 relative lower).
pub(crate) const FRACTION_BY_DENSE: SolverSettings = SolverSettings {
    method: Method::Dense,
    accuracy: Accuracy { tol_gap_rel: 1e-3, tol_gap_abs: 1e-3, ..Accuracy::DENSE_PASS },
};

/// The settings a bound is solved with: [`BOUND_BY_DENSE`] for the dense method, `settings`
/// otherwise.
pub(crate) fn for_bound(settings: SolverSettings) -> SolverSettings {
    if settings.method == Method::Dense {
        BOUND_BY_DENSE
    } else {
        settings
    }
}

/// Whether a solve's verdict ends a search for a point: Clarabel's "infeasible" (a more accurate
/// solve would say the same). It refutes nothing.
pub(crate) fn ends_search(settings: SolverSettings, verdict: Verdict) -> bool {
    verdict == Verdict::Infeasible && settings.method == Method::Clarabel
}

/// Whether a solve by `settings` that ended `verdict` after `iterations` gave up early: the dense
/// method stops within a few iterations where no point exists (its steps stay short), so an early
/// "undecided" of it hints that the problem is infeasible.
pub(crate) fn gave_up_early(settings: SolverSettings, verdict: Verdict, iterations: u32) -> bool {
    settings.method == Method::Dense
        && verdict == Verdict::Undecided
        && iterations < SolverSettings::DENSE.accuracy.max_iter / 2
}

/// An optimum the dense method is tried on first, and `fallback` (Clarabel) where it does not
/// converge: `solve` runs one solve with the settings given (`None`: the problem does not apply),
/// `verdict` reads its answer.
pub(crate) fn dense_first<T>(
    fallback: SolverSettings,
    mut solve: impl FnMut(SolverSettings) -> Option<T>,
    verdict: impl Fn(&T) -> Verdict,
) -> Option<T> {
    let dense = solve(SolverSettings::DENSE)?;
    if verdict(&dense) == Verdict::Candidate {
        return Some(dense);
    }
    solve(fallback)
}
