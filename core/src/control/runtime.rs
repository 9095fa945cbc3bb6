//! The robot's runtime: everything a controller does in one control period, from a gain table's
//! numbers. A robot calls [`Runtime::new`] once, then [`Runtime::step`] every control period; the
//! verification runs this very code (`simulation::cases`), and the C99 runtime
//! (`examples/c/pdc_controller.{h,c}`, `pdc_runtime_*`) follows it operation for operation, held
//! to it within 1e-12 over whole closed loops (`core/tests/integration/c_runtime.rs`).
//!
//! Every choice a robot integrator used to make alone is made here, once:
//!
//! - **Estimator.** A table with a delay (tau > 0) is run with the predictor observer (Eq. 22,
//!   sign corrected): the law acts on the predicted pose's error. A table without one (tau = 0)
//!   is run with the TS observer (Eq. 17): the law schedules on the measured error and feeds back
//!   the observer's estimate, integrated over the control period by one RK4 step.
//!   [`Estimator::Direct`] (the measured error fed back as it is) exists for the verification's
//!   ideal and raw cases.
//! - **Start.** The estimate starts at the first measurement (the predictor's pose, and every
//!   past pose in its history: the robot is taken to have stood there), the TS observer's error
//!   estimate at that measurement's error. Started from the origin instead, a robot was measured
//!   0.21 m off and 0.7 s outside the error box.
//! - **History.** The predictor's estimate is kept at every control instant *before* that
//!   period's step: entry 0 is q_hat(now), entry i is q_hat(i periods ago). Stored after the step,
//!   the comparison is one period off (4.9 mm of tracking error where 0.54 mm was due).
//! - **Delay.** The correction compares a measurement with the estimate at the instant it was
//!   taken: `age` seconds ago, interpolated linearly between the two history entries around it
//!   (heading difference wrapped), so a delay of 13.2 periods is 13.2, not 13 (which more than
//!   doubled the tracking error). An age within 1e-9 of a whole number of periods is taken as
//!   whole (`0.132 / 0.001` is not exactly 132 in floating point). A step without a new
//!   measurement reuses the last one, a period older.
//! - **Reach.** A measurement older than the predictor tolerates (`pi / (2 l)`, where the delayed
//!   loop loses stability) or than the history holds is not used: the step predicts without a
//!   correction and says so ([`Flags::stale`]). A measurement that is not finite or has a
//!   negative age is refused the same way ([`Flags::rejected`]).
//! - **Limits.** Each step returns `u_B` and whether `|u_B|^2` exceeds the table's sigma^2, the
//!   grades and whether a premise lay outside its bounds (its grade clamped).

use crate::control::controller::{rk4, tracking_error, unicycle_step, PdcController, Pose, Reference};
use crate::model::angle::wrap;
use crate::model::polytope::RULES;
use nalgebra::{Vector2, Vector3};
use std::f64::consts::FRAC_PI_2;
use thiserror::Error;

/// Control periods the history holds, at most (the C runtime's `PDC_RUNTIME_HISTORY`, which has
/// no allocation): tau = 0.132 s at 1 ms takes 134, and the predictor's reach with its fastest
/// gain (`pi e tau / 2`, 4.3 tau) 566.
pub const HISTORY_CAPACITY: usize = 1024;

/// An age within this many periods of a whole number of them is taken as whole.
const WHOLE_PERIODS: f64 = 1e-9;

/// Which estimate the law feeds back.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Estimator {
    /// The predictor observer (Eq. 22, corrected): a table with tau > 0.
    Predictor,
    /// The TS observer (Eq. 17) on the measured error: a table with tau = 0.
    TsObserver,
    /// The measured error as it is (the verification's ideal and raw cases).
    Direct,
}

/// What a runtime is built from: a table's numbers and the period it is called at.
#[derive(Clone, Debug)]
pub struct RuntimeConfig {
    pub controller: PdcController,
    /// The control period the table was verified for (s).
    pub control_period: f64,
    /// The delay the table was made for (s).
    pub tau: f64,
    /// The predictor's gain l; `None` when tau = 0.
    pub predictor_gain: Option<f64>,
    /// The table's input limit: `|u_B|^2` above it is flagged.
    pub sigma_squared: f64,
    pub estimator: Estimator,
}

impl Estimator {
    /// The estimator a table prescribes: the predictor where it has a delay, the TS observer
    /// where it has none.
    pub fn prescribed(tau: f64) -> Self {
        if tau > 0.0 {
            Estimator::Predictor
        } else {
            Estimator::TsObserver
        }
    }
}

/// Why a runtime refuses a table.
#[derive(Debug, Error, PartialEq)]
pub enum RuntimeError {
    #[error("the control period {0} s is not a positive number")]
    ControlPeriod(f64),
    #[error("the robot runs at a control period of {robot} s, the table was verified for {table} s")]
    OtherControlPeriod { robot: f64, table: f64 },
    #[error("tau = {0} s is not a non-negative number")]
    Tau(f64),
    #[error("the predictor needs a gain l > 0 for tau = {tau} s (got {gain:?})")]
    PredictorGain { tau: f64, gain: Option<f64> },
    #[error("l tau = {0} is not below pi/2: the predictor's delayed loop is unstable")]
    Unstable(f64),
    #[error("tau = {tau} s is {periods} control periods, more than the history's {capacity}")]
    History { tau: f64, periods: f64, capacity: usize },
    #[error("sigma^2 = {0} is not a positive number")]
    SigmaSquared(f64),
    #[error("the first measurement is not finite or has a negative age")]
    FirstMeasurement,
}

/// A pose measurement and how long ago it was taken (s).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Measurement {
    pub pose: Pose,
    pub age: f64,
}

impl Measurement {
    fn usable(&self) -> bool {
        self.pose.iter().all(|v| v.is_finite()) && self.age.is_finite() && self.age >= 0.0
    }
}

/// What one step reports beside the command.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Flags {
    /// A premise lay outside its bounds: its grade was clamped.
    pub outside: bool,
    /// `|u_B|^2` exceeded the table's sigma^2.
    pub over_input_limit: bool,
    /// The predictor had no usable measurement within its reach: it predicted without one.
    pub stale: bool,
    /// This step's measurement was not finite or had a negative age, and was not used.
    pub rejected: bool,
}

/// One control period's output.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Command {
    /// `(v, w)` to apply until the next step.
    pub u: Vector2<f64>,
    /// The feedback part `-sum h_i F_i e_hat`.
    pub u_b: Vector2<f64>,
    /// The error the law fed back: the predicted pose's, the TS observer's estimate, or the
    /// measured one.
    pub error: Vector3<f64>,
    /// The memberships h_i.
    pub grades: [f64; RULES],
    pub flags: Flags,
}

/// The runtime's state between control periods.
#[derive(Clone, Debug)]
pub struct Runtime {
    config: RuntimeConfig,
    /// The oldest age a correction uses (s).
    reach: f64,
    /// q_hat at the last control instants, newest at `head` (a ring of [`HISTORY_CAPACITY`] for
    /// a robot; as long as the delay asks in a simulation).
    history: Vec<Pose>,
    head: usize,
    q_hat: Pose,
    e_hat: Vector3<f64>,
    last: Option<Measurement>,
}

impl Runtime {
    /// A robot's runtime for `config`, called every `robot_period` seconds: refused when that is
    /// not the period the table was verified for (to 1e-9 relative), when the predictor's delay
    /// condition `0 < l tau < pi/2` fails, or when tau needs more history than
    /// [`HISTORY_CAPACITY`]. Started from the first measurement and the reference at that
    /// instant.
    pub fn new(
        config: RuntimeConfig,
        robot_period: f64,
        first: Measurement,
        reference: &Reference,
    ) -> Result<Self, RuntimeError> {
        let t = config.control_period;
        if !(t.is_finite() && t > 0.0) {
            return Err(RuntimeError::ControlPeriod(t));
        }
        // Written so that a NaN robot period is refused too.
        let same_period = (robot_period - t).abs() <= 1e-9 * t;
        if !same_period {
            return Err(RuntimeError::OtherControlPeriod { robot: robot_period, table: t });
        }
        if !(config.tau.is_finite() && config.tau >= 0.0) {
            return Err(RuntimeError::Tau(config.tau));
        }
        if !(config.sigma_squared.is_finite() && config.sigma_squared > 0.0) {
            return Err(RuntimeError::SigmaSquared(config.sigma_squared));
        }
        let reach = match (config.estimator, config.predictor_gain) {
            (Estimator::Predictor, Some(l)) if l.is_finite() && l > 0.0 && config.tau > 0.0 => {
                if l * config.tau >= FRAC_PI_2 {
                    return Err(RuntimeError::Unstable(l * config.tau));
                }
                let periods = config.tau / t;
                if periods + 2.0 > HISTORY_CAPACITY as f64 {
                    return Err(RuntimeError::History {
                        tau: config.tau,
                        periods,
                        capacity: HISTORY_CAPACITY,
                    });
                }
                (FRAC_PI_2 / l).min((HISTORY_CAPACITY - 2) as f64 * t)
            }
            (Estimator::Predictor, gain) => {
                return Err(RuntimeError::PredictorGain { tau: config.tau, gain });
            }
            _ => 0.0,
        };
        if !first.usable() {
            return Err(RuntimeError::FirstMeasurement);
        }
        Ok(Self::started(config, reach, HISTORY_CAPACITY, first, reference))
    }

    /// The verification's runtime: the same steps, without the robot's refusals, so that a
    /// simulation can show what an unstable gain or Eq. 22's printed sign (a negative gain)
    /// does. Its history holds `delay_periods` (the delay the predictor is built for) and two
    /// more; every measurement it holds is used.
    pub(crate) fn simulated(
        config: RuntimeConfig,
        delay_periods: usize,
        first: Measurement,
        reference: &Reference,
    ) -> Self {
        let capacity = (delay_periods + 2).max(HISTORY_CAPACITY);
        let reach = (capacity - 2) as f64 * config.control_period;
        Self::started(config, reach, capacity, first, reference)
    }

    fn started(
        config: RuntimeConfig,
        reach: f64,
        capacity: usize,
        first: Measurement,
        reference: &Reference,
    ) -> Self {
        let mut runtime = Self {
            config,
            reach,
            history: vec![first.pose; capacity],
            head: 0,
            q_hat: first.pose,
            e_hat: Vector3::zeros(),
            last: None,
        };
        runtime.reset(first, reference);
        runtime
    }

    /// Starts again from `first`, as [`Runtime::new`] does.
    pub fn reset(&mut self, first: Measurement, reference: &Reference) {
        self.q_hat = first.pose;
        self.history.fill(first.pose);
        self.head = 0;
        self.e_hat = tracking_error(&reference.pose, &first.pose);
        self.last = Some(first);
    }

    /// The current estimate of the pose (the predictor's) and of the error (the TS observer's).
    pub fn estimate(&self) -> (Pose, Vector3<f64>) {
        (self.q_hat, self.e_hat)
    }

    /// One control period: `measurement` (or `None` when none arrived since the last step),
    /// the reference at this instant; the command to apply until the next step.
    pub fn step(&mut self, measurement: Option<Measurement>, reference: &Reference) -> Command {
        let t = self.config.control_period;
        let mut flags = Flags::default();
        match measurement {
            Some(m) if m.usable() => self.last = Some(m),
            other => {
                flags.rejected = other.is_some();
                if let Some(last) = &mut self.last {
                    last.age += t;
                }
            }
        }
        let measured = self.last.map_or(self.q_hat, |m| m.pose);
        if self.config.estimator == Estimator::Predictor {
            self.remember(self.q_hat);
        }
        let ctl = &self.config.controller;
        let (error, u_b, u, outside) = match self.config.estimator {
            Estimator::Direct => {
                let e = tracking_error(&reference.pose, &measured);
                let s = ctl.schedule(reference.v, reference.w, &e);
                let u_b = ctl.feedback(&s, &e);
                (e, u_b, ctl.command(reference, &e, &u_b), s)
            }
            Estimator::TsObserver => {
                let e = tracking_error(&reference.pose, &measured);
                let s = ctl.schedule(reference.v, reference.w, &e);
                let u_b = ctl.feedback(&s, &self.e_hat);
                let u = ctl.command(reference, &self.e_hat, &u_b);
                let model = ctl.observer_model(&s);
                let current = self.e_hat;
                self.e_hat = rk4(&self.e_hat, t, |x| model.rate(x, &u_b, &e));
                (current, u_b, u, s)
            }
            Estimator::Predictor => {
                let e = tracking_error(&reference.pose, &self.q_hat);
                let s = ctl.schedule(reference.v, reference.w, &e);
                let u_b = ctl.feedback(&s, &e);
                let u = ctl.command(reference, &e, &u_b);
                let c = match self.last.filter(|m| m.age <= self.reach) {
                    Some(m) => {
                        let then = self.estimate_at(m.age);
                        let d = m.pose - then;
                        Vector3::new(d.x, d.y, wrap(d.z)) * self.config.predictor_gain.unwrap_or(0.0)
                    }
                    None => {
                        flags.stale = true;
                        Vector3::zeros()
                    }
                };
                self.q_hat = unicycle_step(&self.q_hat, &u, &c, t);
                (e, u_b, u, s)
            }
        };
        flags.outside = outside.outside;
        flags.over_input_limit = u_b.norm_squared() > self.config.sigma_squared;
        Command { u, u_b, error, grades: outside.h, flags }
    }

    /// Stores q_hat(now) as history entry 0.
    fn remember(&mut self, q: Pose) {
        self.head = (self.head + 1) % self.history.len();
        self.history[self.head] = q;
    }

    /// History entry `i` (0 = now, `i` below the capacity); entries never written hold the start.
    fn entry(&self, i: usize) -> Pose {
        let n = self.history.len();
        self.history[(self.head + n - i) % n]
    }

    /// q_hat `age` seconds ago: linear between the entries around it, heading difference wrapped.
    fn estimate_at(&self, age: f64) -> Pose {
        let periods = age / self.config.control_period;
        let whole = periods.round();
        if (periods - whole).abs() <= WHOLE_PERIODS {
            return self.entry(whole as usize);
        }
        let i = periods.floor();
        let f = periods - i;
        let (newer, older) = (self.entry(i as usize), self.entry(i as usize + 1));
        let d = older - newer;
        Vector3::new(newer.x + f * d.x, newer.y + f * d.y, newer.z + f * wrap(d.z))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix2x3, Matrix3};

    fn config(tau: f64, gain: Option<f64>) -> RuntimeConfig {
        let bounds = [(-1.0, 1.0), (0.1, 1.0), (-0.5, 0.5), (-0.5, 0.5)];
        RuntimeConfig {
            controller: PdcController::new(
                bounds,
                vec![Matrix2x3::zeros(); RULES],
                vec![Matrix3::zeros(); RULES],
            ),
            control_period: 0.01,
            tau,
            predictor_gain: gain,
            sigma_squared: 1.0,
            estimator: Estimator::prescribed(tau),
        }
    }

    fn at(pose: Pose, age: f64) -> Measurement {
        Measurement { pose, age }
    }

    fn still() -> Reference {
        Reference { pose: Pose::zeros(), v: 0.0, w: 0.0 }
    }

    #[test]
    fn a_robot_runtime_refuses_what_the_table_does_not_allow() {
        let first = at(Pose::zeros(), 0.1);
        let new = |c: RuntimeConfig, period: f64| Runtime::new(c, period, first, &still()).err();
        assert!(matches!(new(config(0.1, Some(2.0)), 0.02), Some(RuntimeError::OtherControlPeriod { .. })));
        // l tau = 1.6 >= pi/2: unstable.
        assert_eq!(new(config(0.1, Some(16.0)), 0.01), Some(RuntimeError::Unstable(16.0 * 0.1)));
        assert!(matches!(new(config(0.1, None), 0.01), Some(RuntimeError::PredictorGain { .. })));
        // 1023 periods of delay do not fit 1024 entries and the two around the interpolation.
        assert!(matches!(new(config(10.23, Some(0.1)), 0.01), Some(RuntimeError::History { .. })));
        assert!(new(config(0.1, Some(2.0)), 0.01).is_none());
        assert!(new(config(0.0, None), 0.01).is_none());
        let bad = at(Pose::new(f64::NAN, 0.0, 0.0), 0.1);
        assert_eq!(
            Runtime::new(config(0.1, Some(2.0)), 0.01, bad, &still()).err(),
            Some(RuntimeError::FirstMeasurement)
        );
    }

    /// The history holds q_hat before each step; a fractional age interpolates between two
    /// entries, heading across +-pi the short way.
    #[test]
    fn the_estimate_at_an_age_interpolates_the_history() {
        let mut rt = Runtime::new(config(0.1, Some(2.0)), 0.01, at(Pose::zeros(), 0.1), &still()).unwrap();
        rt.history.fill(Pose::zeros());
        for k in 0..4 {
            let angle = if k % 2 == 0 { 3.1 } else { -3.1 };
            rt.remember(Pose::new(k as f64, 0.0, angle));
        }
        // Entries, newest first: x = 3, 2, 1, 0.
        assert_eq!(rt.estimate_at(0.0).x, 3.0);
        assert_eq!(rt.estimate_at(0.02).x, 1.0);
        let between = rt.estimate_at(0.015);
        assert!((between.x - 1.5).abs() < 1e-12, "{between}");
        // From -3.1 to 3.1 the short way passes pi, not 0.
        assert!((between.z.abs() - std::f64::consts::PI).abs() < 1e-9, "{between}");
        // 0.03 / 0.01 is 2.9999999999999996 in floating point: taken as 3 whole periods.
        assert_eq!(rt.estimate_at(0.03).x, 0.0);
    }

    #[test]
    fn old_missing_or_broken_measurements_are_said_and_not_used() {
        let mut rt = Runtime::new(config(0.1, Some(2.0)), 0.01, at(Pose::zeros(), 0.1), &still()).unwrap();
        let fresh = rt.step(Some(at(Pose::new(0.1, 0.0, 0.0), 0.1)), &still());
        assert!(!fresh.flags.stale && !fresh.flags.rejected && !fresh.flags.over_input_limit);
        // Corrected towards the measurement: q_hat moved by l (0.1 - 0) dt in x.
        assert!((rt.estimate().0.x - 2.0 * 0.1 * 0.01).abs() < 1e-15);
        let broken = rt.step(Some(at(Pose::new(f64::NAN, 0.0, 0.0), 0.1)), &still());
        assert!(broken.flags.rejected && !broken.flags.stale);
        // pi / (2 l) = 0.785 s: a measurement 0.9 s old is beyond the predictor's reach.
        let before = rt.estimate().0;
        let old = rt.step(Some(at(Pose::new(0.1, 0.0, 0.0), 0.9)), &still());
        assert!(old.flags.stale && !old.flags.rejected);
        assert_eq!(rt.estimate().0, before, "a stale step predicts without a correction");
    }
}
