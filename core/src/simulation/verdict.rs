//! The verdict of a table's verification: which simulated facts refuse a table.
//!
//! Two kinds of check, both only in the scenarios whose initial error the proof covers
//! (`{e' X^-1 e <= covered_level}`), since outside it the proof says nothing a run could
//! contradict:
//!
//! - **The proof's own loop.** The ideal case (undelayed, noise-free state feedback on the true
//!   error) is the loop the guarantee is about: it must stay in the covered region, decay at the
//!   proven rate and keep `|u_B|` within the proven bound. A failure there is a bug in the proof
//!   or in the simulator, never a matter of tuning.
//! - **The prescribed case** (the predictor when tau > 0, else the TS observer), which a robot
//!   runs: with the delay and the noise, nothing is proven, so its time outside the error box
//!   and over the input limit is measured and held to a budget.
//!
//! The prescribed case diverging (10 times the box) in any scenario, covered or not, refuses too.

use super::cases::{Case, CaseMetrics};
use super::metrics::Metrics;
use crate::certificate::guarantee::Guarantee;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Relative tolerance of the ideal case's checks against the proof (level, decay ratio, input
/// bound). The plant is integrated exactly for a held input (`unicycle_step`), so the only
/// departures from the continuous-time proof are rounding (1e-16 relative) and the zero-order
/// hold: the input is computed from e(t_n) and held for one step, so over a step the loop
/// departs from the proven one by `|u_B(e(t)) - u_B(e(t_n))| <= |F| |e'| dt`, a relative change
/// of V's rate of order `|A_cl| dt`, which the proof's own margin (the LMIs hold strictly) and
/// the real loop's faster decay absorb. Measured (`tests/integration/verdict_measure.rs`, the
/// paper's fixture, it with e(0) x 0.2 at 1 ms and at 10 ms, four random specifications; 16
/// scenarios each): in every covered scenario V(e(t)) never rose above V(e(0)) (max V(t) / V(0)
/// = 1 to 9 digits, at t = 0), so the decay ratio's maximum is its value 1 at t = 0, V stayed
/// at most 0.97 covered_level and |u_B| at most 0.85 of sigma; 1e-3 leaves rounding a
/// thousandfold room and still refuses a proof wrong by 0.1%.
pub(crate) const PROOF_TOLERANCE: f64 = 1e-3;

/// The prescribed case's budget, in a covered scenario, of time outside the error box and of
/// time over the input limit, in integration steps: none, beyond one step of rounding at the
/// boundary. Measured (as [`PROOF_TOLERANCE`]): the predictor, with the camera's noise and the
/// drawn delays, spent 0 s outside the box and 0 s over the limit in every covered scenario, so
/// a budget of zero refuses no legitimate design seen, and it is what the robot engineer reads
/// into a covered start: it stays where the model is valid and within its input limit.
pub(crate) const PRESCRIBED_BUDGET_STEPS: f64 = 1.0;

/// What refused a table.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum FailureKind {
    /// The prescribed case passed 10 times the error box (or an error was not finite).
    Diverged,
    /// The ideal case left the covered region (V above covered_level, or an error outside the
    /// error box, which the covered ellipsoid lies in) from a covered start: the proof is wrong.
    LeftCoveredRegion,
    /// The ideal case's V fell slower than the proven `exp(-decay_rate t)`: the proof is wrong.
    SlowerThanProvenDecay,
    /// The ideal case needed `|u_B|` above the proven input bound: the proof is wrong.
    OverProvenInputBound,
    /// The prescribed case left the error box from a covered start.
    OutsideErrorBox,
    /// The prescribed case's `|u_B|` passed sigma from a covered start.
    OverInputLimit,
}

impl FailureKind {
    /// The name the JSON gives it (e.g. `left_covered_region`).
    pub fn name(&self) -> &'static str {
        match self {
            Self::Diverged => "diverged",
            Self::LeftCoveredRegion => "left_covered_region",
            Self::SlowerThanProvenDecay => "slower_than_proven_decay",
            Self::OverProvenInputBound => "over_proven_input_bound",
            Self::OutsideErrorBox => "outside_error_box",
            Self::OverInputLimit => "over_input_limit",
        }
    }
}

/// One failed check.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct Failure {
    pub kind: FailureKind,
    pub case: Case,
    /// The scenario (0: the nominal one).
    pub scenario: usize,
    /// When the run diverged; else the end of the run (the check is over the whole run).
    pub at: f64,
    /// What was measured against what, in one line.
    pub reason: String,
}

/// How one case was judged.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct CaseVerdict {
    /// `proof_check` (ideal), `prescribed`, or `compared` (simulated for comparison, not judged).
    pub role: String,
    /// `null` for a case not judged.
    pub passed: Option<bool>,
}

/// The verification's verdict.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct Verdict {
    /// No check failed: the table may be signed.
    pub passed: bool,
    /// The rule applied, in one line.
    pub method: String,
    /// Scenarios whose initial error the proof covers (those the checks apply in).
    pub covered_scenarios: usize,
    /// Per simulated case.
    #[cfg_attr(feature = "openapi", schema(value_type = Object))]
    pub cases: BTreeMap<String, CaseVerdict>,
    /// Every failed check, in scenario order (empty when `passed`).
    pub failed: Vec<Failure>,
}

impl Default for Verdict {
    /// A table made before the verdict tested the proof: it was signed because its prescribed
    /// case did not diverge (a position error below 1 m) in any scenario, and nothing more.
    fn default() -> Self {
        Self {
            passed: true,
            method: "not recorded: the table was made when only divergence (a position error above 1 m) refused a table".into(),
            covered_scenarios: 0,
            cases: BTreeMap::new(),
            failed: Vec::new(),
        }
    }
}

/// What a verdict is judged against: the guarantee's numbers, the case a robot runs, the step.
pub(crate) struct Judged<'a> {
    pub(crate) guarantee: &'a Guarantee,
    pub(crate) prescribed: Case,
    pub(crate) step: f64,
}

impl Judged<'_> {
    /// The verdict over every scenario: `(covered, metrics)` in scenario order.
    pub(crate) fn verdict(&self, scenarios: &[(bool, &CaseMetrics)], cases: &[Case]) -> Verdict {
        let mut failed = Vec::new();
        for (index, (covered, metrics)) in scenarios.iter().enumerate() {
            // The proof's checks first: a contradicted proof is the graver finding.
            if let (true, Some(m)) = (*covered, metrics.get(Case::Ideal)) {
                self.proof_checks(index, m, &mut failed);
            }
            if let Some(m) = metrics.get(self.prescribed) {
                self.prescribed_checks(index, *covered, m, &mut failed);
            }
        }
        let judged = |case: Case| failed.iter().all(|f: &Failure| f.case != case);
        let cases = cases
            .iter()
            .map(|&case| {
                let (role, passed) = match case {
                    Case::Ideal => ("proof_check", Some(judged(case))),
                    c if c == self.prescribed => ("prescribed", Some(judged(case))),
                    _ => ("compared", None),
                };
                (case.name().to_string(), CaseVerdict { role: role.into(), passed })
            })
            .collect();
        Verdict {
            passed: failed.is_empty(),
            method: self.method(),
            covered_scenarios: scenarios.iter().filter(|(c, _)| *c).count(),
            cases,
            failed,
        }
    }

    fn method(&self) -> String {
        format!(
            "in every scenario whose initial error the proof covers (e' X^-1 e <= covered_level), the ideal case must stay at V <= covered_level and inside the error box, have V(e(t)) <= V(e(0)) exp(-decay_rate t) and |u_B| <= input_bound, each within a relative {PROOF_TOLERANCE} and sampled at every integration step (else the proof or the simulator is wrong), and the prescribed case ({}) may spend at most {PRESCRIBED_BUDGET_STEPS} step ({} s) outside the error box and over the input limit; in every scenario the prescribed case must not diverge (|e_x| or |e_y| beyond {} times the box)",
            self.prescribed.name(),
            PRESCRIBED_BUDGET_STEPS * self.step,
            super::metrics::DIVERGENCE_BOX_MULTIPLE,
        )
    }

    fn prescribed_checks(&self, scenario: usize, covered: bool, m: &Metrics, failed: &mut Vec<Failure>) {
        let fail = |kind, at, reason| Failure { kind, case: self.prescribed, scenario, at, reason };
        if m.diverged {
            let at = m.diverged_at.unwrap_or(m.simulated_time);
            let reason = format!(
                "the {} case diverged: |e_x| or |e_y| passed {} times its error box bound at t = {at:.3} s",
                self.prescribed.name(),
                super::metrics::DIVERGENCE_BOX_MULTIPLE
            );
            failed.push(fail(FailureKind::Diverged, at, reason));
            return;
        }
        if !covered {
            return;
        }
        let budget = PRESCRIBED_BUDGET_STEPS * self.step * (1.0 + 1e-9);
        let end = m.simulated_time;
        if m.time_outside_error_box > budget {
            let reason = format!(
                "from a covered start the {} case spent {:.3} s outside the error box (budget {budget:.4} s)",
                self.prescribed.name(),
                m.time_outside_error_box
            );
            failed.push(fail(FailureKind::OutsideErrorBox, end, reason));
        }
        if m.time_over_input_limit > budget {
            let reason = format!(
                "from a covered start the {} case spent {:.3} s with |u_B| over sigma (budget {budget:.4} s)",
                self.prescribed.name(),
                m.time_over_input_limit
            );
            failed.push(fail(FailureKind::OverInputLimit, end, reason));
        }
    }

    fn proof_checks(&self, scenario: usize, m: &Metrics, failed: &mut Vec<Failure>) {
        let g = self.guarantee;
        let tol = 1.0 + PROOF_TOLERANCE;
        let at = m.diverged_at.unwrap_or(m.simulated_time);
        // The proof is for the continuous loop; the simulation holds u_B over each step, which a
        // long step (a slow control period) can make break it: the reason says how to tell.
        let hint = format!(
            " (at simulation.step {} s the input is held that long, and the proof is for the continuous loop: \
             if a smaller step passes, the control period is too slow for the proof, else the proof or the simulator is wrong)",
            self.step
        );
        let fail =
            |kind, reason: String| Failure { kind, case: Case::Ideal, scenario, at, reason: reason + &hint };
        let level = m.max_level.unwrap_or(f64::INFINITY);
        let outside = m.time_outside_error_box > PRESCRIBED_BUDGET_STEPS * self.step * (1.0 + 1e-9);
        if m.diverged || outside || !within(level, g.covered_level * tol) {
            let reason = format!(
                "from a covered start the ideal case reached V = {level:.6} (covered_level {:.6}) and spent {:.3} s outside the error box{}",
                g.covered_level,
                m.time_outside_error_box,
                if m.diverged { ", and diverged" } else { "" }
            );
            failed.push(fail(FailureKind::LeftCoveredRegion, reason));
        }
        let ratio = m.max_decay_ratio.unwrap_or(f64::INFINITY);
        if !within(ratio, tol) {
            let reason = format!(
                "the ideal case's V rose to {ratio:.4} times the proven V(e(0)) exp(-{} t)",
                g.decay_rate
            );
            failed.push(fail(FailureKind::SlowerThanProvenDecay, reason));
        }
        if !within(m.max_feedback_input, g.input_bound * tol) {
            let reason = format!(
                "the ideal case needed |u_B| = {:.4} above the proven input_bound {:.4}",
                m.max_feedback_input, g.input_bound
            );
            failed.push(fail(FailureKind::OverProvenInputBound, reason));
        }
    }
}

/// `value <= bound`, false for NaN: a measure that is not a number passes no check.
fn within(value: f64, bound: f64) -> bool {
    value <= bound
}
