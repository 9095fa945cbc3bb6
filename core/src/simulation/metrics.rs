//! Tracking metrics of one simulated case, accumulated step by step.

use nalgebra::{Matrix3, Vector2, Vector3};
use serde::{Deserialize, Serialize};

/// A run counts as diverged, and stops, when |e_x| or |e_y| exceeds this many times its error
/// box bound (or an error is not finite). The TS model equals the plant only inside the box, so
/// a run ten times outside it (a hundred times its area) is far from anything the certificate
/// speaks of, yet not so far that a transient which returns is cut short. Relative to the box, a
/// 2 cm box is not judged by the 1 m that suited the paper's 10 cm one (ten times it, as before).
/// The heading error wraps to (-pi, pi] and cannot diverge.
pub(crate) const DIVERGENCE_BOX_MULTIPLE: f64 = 10.0;

/// Below this fraction of V(e(0)) the decay ratio is measured against the floor instead of the
/// envelope V(e(0)) exp(-gamma t): at 1e-16 of V(e(0)) the error is 1e-8 of its start, still six
/// digits above the rounding of the poses (1e-16 m at a metre) it is computed from, so the floor
/// only keeps a ratio of two roundings from being read as a slow decay.
const DECAY_FLOOR: f64 = 1e-16;

/// The table's Lyapunov function V(e) = e' X^-1 e and the decay rate its guarantee claims: a run
/// measured against them reports its largest level and how close it came to the proven decay.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Lyapunov {
    /// X^-1.
    pub(crate) p: Matrix3<f64>,
    pub(crate) decay_rate: f64,
}

/// What one case achieved. Errors are true (not measured) tracking errors.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct Metrics {
    /// Over the whole run: the initial error's transient included.
    pub rms_position_error: f64,
    /// Over the run's second half, the tracking phase: the transient from the initial error
    /// (which the gains, not the observer, govern) is over, and what remains is how well the
    /// loop follows the reference with the outputs it has. `null` when the run stopped first.
    pub rms_position_error_tracking: Option<f64>,
    pub max_position_error: f64,
    pub rms_heading_error: f64,
    pub max_heading_error: f64,
    pub final_position_error: f64,
    pub final_heading_error: f64,
    /// Largest |u_B| (the feedback part the input limit of Lemma 2 bounds).
    pub max_feedback_input: f64,
    /// Time with |u_B|^2 > sigma^2.
    pub time_over_input_limit: f64,
    /// Time with the error outside the error box the gains are certified on.
    pub time_outside_error_box: f64,
    /// Time with a premise outside its bounds, where the controller clamps its grade (the
    /// reference's speeds or the errors left the polytope).
    pub time_outside_premise_bounds: f64,
    /// A table's verification: max_t V(e(t)), V = e' X^-1 e of the table's certificate, sampled
    /// at every integration step (absent in a plain simulation, which has no certificate).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_level: Option<f64>,
    /// A table's verification: max_t V(e(t)) / (V(e(0)) exp(-decay_rate t)), at every step: at
    /// most 1 where the guarantee's decay holds (the envelope is floored at 1e-16 V(e(0))).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_decay_ratio: Option<f64>,
    /// Stopped when |e_x| or |e_y| passed 10 times its error box bound, or an error was not
    /// finite.
    pub diverged: bool,
    /// When the run was stopped for diverging.
    pub diverged_at: Option<f64>,
    pub simulated_time: f64,
}

/// Running sums for [`Metrics`].
#[derive(Clone, Debug)]
pub(crate) struct Accumulator {
    dt: f64,
    sigma_squared: f64,
    error_box: [f64; 3],
    /// When the tracking phase starts (s).
    tracking_from: f64,
    tracking_steps: usize,
    sum_tracking_pos2: f64,
    steps: usize,
    sum_pos2: f64,
    sum_head2: f64,
    max_pos2: f64,
    last_pos2: f64,
    max_u2: f64,
    lyapunov: Option<Lyapunov>,
    /// V(e(0)), once recorded.
    initial_level: Option<f64>,
    m: Metrics,
}

impl Accumulator {
    /// `duration` is the reference's: the tracking phase is its second half.
    pub(crate) fn new(
        dt: f64,
        duration: f64,
        sigma_squared: f64,
        error_box: [f64; 3],
        lyapunov: Option<Lyapunov>,
    ) -> Self {
        Self {
            dt,
            sigma_squared,
            error_box,
            tracking_from: 0.5 * duration,
            tracking_steps: 0,
            sum_tracking_pos2: 0.0,
            steps: 0,
            sum_pos2: 0.0,
            sum_head2: 0.0,
            max_pos2: 0.0,
            last_pos2: 0.0,
            max_u2: 0.0,
            lyapunov,
            initial_level: None,
            m: Metrics {
                rms_position_error: 0.0,
                rms_position_error_tracking: None,
                max_position_error: 0.0,
                rms_heading_error: 0.0,
                max_heading_error: 0.0,
                final_position_error: 0.0,
                final_heading_error: 0.0,
                max_feedback_input: 0.0,
                time_over_input_limit: 0.0,
                time_outside_error_box: 0.0,
                time_outside_premise_bounds: 0.0,
                max_level: lyapunov.map(|_| 0.0),
                max_decay_ratio: lyapunov.map(|_| 0.0),
                diverged: false,
                diverged_at: None,
                simulated_time: 0.0,
            },
        }
    }

    /// Records one step; returns false when the run has diverged and must stop. Norms are kept
    /// squared (their square roots taken once, in [`Self::finish`]): this runs every step of
    /// every case.
    pub(crate) fn record(
        &mut self,
        t: f64,
        e: &Vector3<f64>,
        u_b: &Vector2<f64>,
        outside_premises: bool,
    ) -> bool {
        let pos2 = e.x * e.x + e.y * e.y;
        let head = e.z.abs();
        let b = self.error_box;
        let far = |k: usize| e[k].abs() > DIVERGENCE_BOX_MULTIPLE * b[k];
        if !(pos2.is_finite() && head.is_finite()) || far(0) || far(1) {
            self.m.diverged = true;
            self.m.diverged_at = Some(t);
            return false;
        }
        self.steps += 1;
        self.sum_pos2 += pos2;
        if t >= self.tracking_from {
            self.tracking_steps += 1;
            self.sum_tracking_pos2 += pos2;
        }
        self.sum_head2 += head * head;
        self.max_pos2 = self.max_pos2.max(pos2);
        self.last_pos2 = pos2;
        self.record_level(t, e);
        let m = &mut self.m;
        m.max_heading_error = m.max_heading_error.max(head);
        m.final_heading_error = head;
        let u2 = u_b.norm_squared();
        if u2.is_finite() {
            self.max_u2 = self.max_u2.max(u2);
        }
        if u2 > self.sigma_squared {
            m.time_over_input_limit += self.dt;
        }
        if e.x.abs() > b[0] || e.y.abs() > b[1] || e.z.abs() > b[2] {
            m.time_outside_error_box += self.dt;
        }
        if outside_premises {
            m.time_outside_premise_bounds += self.dt;
        }
        m.simulated_time = t;
        true
    }

    /// V(e(t)) against its largest so far and against the proven envelope V(e(0)) exp(-gamma t).
    fn record_level(&mut self, t: f64, e: &Vector3<f64>) {
        let Some(l) = self.lyapunov else { return };
        let v = e.dot(&(l.p * e));
        let v0 = *self.initial_level.get_or_insert(v);
        let envelope = (v0 * (-l.decay_rate * t).exp()).max(DECAY_FLOOR * v0 + f64::MIN_POSITIVE);
        let m = &mut self.m;
        m.max_level = m.max_level.map(|x| x.max(v));
        m.max_decay_ratio = m.max_decay_ratio.map(|x| x.max(v / envelope));
    }

    pub(crate) fn finish(mut self) -> Metrics {
        let n = self.steps.max(1) as f64;
        self.m.rms_position_error = (self.sum_pos2 / n).sqrt();
        self.m.rms_position_error_tracking = (self.tracking_steps > 0 && !self.m.diverged)
            .then(|| (self.sum_tracking_pos2 / self.tracking_steps as f64).sqrt());
        self.m.rms_heading_error = (self.sum_head2 / n).sqrt();
        self.m.max_position_error = self.max_pos2.sqrt();
        self.m.final_position_error = self.last_pos2.sqrt();
        self.m.max_feedback_input = self.max_u2.sqrt();
        self.m
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Errors 0.1, 0.2, 0.3, 0.4 m at t = 0, 1, 2, 3 on a 3 s reference: the whole run's RMS is
    /// sqrt(0.30/4), the tracking phase (t >= 1.5) holds 0.3 and 0.4: sqrt(0.25/2). Norms are kept
    /// squared inside, so the maxima are checked too.
    #[test]
    fn whole_run_and_tracking_rms_by_hand() {
        let mut acc = Accumulator::new(1.0, 3.0, 1.0, [1.0, 1.0, 1.0], None);
        for (k, e) in [0.1, 0.2, 0.3, 0.4].iter().enumerate() {
            assert!(acc.record(
                k as f64,
                &Vector3::new(0.6 * e, 0.8 * e, 0.0),
                &Vector2::new(*e, 0.0),
                false
            ));
        }
        let m = acc.finish();
        assert!((m.rms_position_error - (0.30f64 / 4.0).sqrt()).abs() < 1e-15);
        assert!((m.rms_position_error_tracking.unwrap() - (0.25f64 / 2.0).sqrt()).abs() < 1e-15);
        assert!((m.max_position_error - 0.4).abs() < 1e-15 && (m.final_position_error - 0.4).abs() < 1e-15);
        assert!((m.max_feedback_input - 0.4).abs() < 1e-15);
        // A run stopped for diverging before the tracking phase has no tracking RMS.
        let mut early = Accumulator::new(1.0, 3.0, 1.0, [1.0, 1.0, 1.0], None);
        assert!(!early.record(0.0, &Vector3::new(10.5, 0.0, 0.0), &Vector2::zeros(), false));
        assert_eq!(early.finish().rms_position_error_tracking, None);
    }

    /// V = |e|^2 (X = I) at decay rate 1, one-second steps: e_x = 1, 0.5, 0.5 gives V = 1, 0.25,
    /// 0.25 against the envelope 1, e^-1, e^-2: the largest level is 1 (at t = 0) and the decay
    /// ratio 0.25 e^2 (at t = 2, where V stopped falling); without a certificate, neither.
    #[test]
    fn levels_and_the_decay_ratio_by_hand() {
        let lyapunov = Lyapunov { p: Matrix3::identity(), decay_rate: 1.0 };
        let mut acc = Accumulator::new(1.0, 3.0, 1.0, [1.0, 1.0, 1.0], Some(lyapunov));
        for (k, e) in [1.0, 0.5, 0.5].iter().enumerate() {
            assert!(acc.record(k as f64, &Vector3::new(*e, 0.0, 0.0), &Vector2::zeros(), false));
        }
        let m = acc.finish();
        assert_eq!(m.max_level, Some(1.0));
        let ratio = m.max_decay_ratio.unwrap();
        assert!((ratio - 0.25 * 2f64.exp()).abs() < 1e-12, "{ratio}");
        let mut plain = Accumulator::new(1.0, 3.0, 1.0, [1.0, 1.0, 1.0], None);
        assert!(plain.record(0.0, &Vector3::new(0.5, 0.0, 0.0), &Vector2::zeros(), false));
        let m = plain.finish();
        assert_eq!((m.max_level, m.max_decay_ratio), (None, None));
        // Divergence is relative to the box: 9 times a 0.1 m bound runs on, 11 times stops.
        let mut small = Accumulator::new(1.0, 3.0, 1.0, [0.1, 0.1, 1.0], None);
        assert!(small.record(0.0, &Vector3::new(0.0, 0.9, 0.0), &Vector2::zeros(), false));
        assert!(!small.record(1.0, &Vector3::new(0.0, 1.1, 0.0), &Vector2::zeros(), false));
    }
}
