//! Verification by closed-loop simulation (paper Sections 5 and 6): the reference trajectory,
//! delayed outputs, and the four controllers compared.

pub(crate) mod cases;
pub(crate) mod metrics;
pub(crate) mod robot;
pub(crate) mod scenarios;
pub(crate) mod verdict;

use crate::control::controller::{PdcController, Pose, PredictorObserver, PredictorSign, Reference};
use crate::model::gains::{gains_from_rows, GainSet};
use crate::model::matrix::Rows;
use crate::model::polytope::Polytope;
use crate::model::predictor::{analyze, PredictorAnalysis};
use crate::spec::input::{finite, non_negative, positive, InputError};
use crate::spec::specification::{Specification, ValidSpec};
use crate::synthesis::{Infeasibility, Undecided};
use crate::trajectory::{fit, PolytopeFit, Trajectory, TrajectoryRequest};
use cases::{Case, CaseMetrics, Loop, Noise, TracePoint};
use metrics::{Lyapunov, Metrics};
use nalgebra::{Matrix2x3, Matrix3};
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Most integration steps one case may take (e.g. 2000 s at the default 1 ms): the reference
/// is held at every step (40 bytes each, so at most 80 MB).
pub(crate) const MAX_STEPS: usize = 2_000_000;
/// Most integration steps one request may ask for in all: steps per case x cases x scenarios (a
/// plain simulation is one scenario). The paper's default verification (16 scenarios x 4 cases
/// of the 11.7 s reference at 1 ms) takes 0.75 million. The cap bounds what an admitted job
/// costs, so that the last of the jobs admission lets wait still answers within 5 s (see the
/// docs/operators.md, Limits).
pub(crate) const MAX_WORK_STEPS: usize = 2_000_000;
/// The longest delay tau, as a share of the simulated horizon. The first measurement reaches
/// the controller at t = tau (in a verification's drawn scenarios at up to tau (1 +
/// delay_band) <= 1.9 tau, still before the run's second half, its tracking phase), and the
/// predictor's estimation error decays at best like exp(-t / tau) (the double root -1/tau of
/// its fastest gain, l tau = 1/e; every stable gain has l tau < pi/2): a quarter leaves at
/// least three of those time constants of measured feedback. Beyond, the run verifies an open
/// loop on a perfect model. It also bounds each delay line (tau / step + 1 poses, 24 bytes
/// each) by a quarter of [`MAX_STEPS`].
pub(crate) const MAX_DELAY_SHARE: f64 = 0.25;
/// Most trace points kept per case for the plots.
pub(crate) const MAX_TRACE_POINTS: usize = 4000;
/// Most trace points kept per case of a drawn scenario: `report.svg` draws those runs as the
/// light lines of an envelope, 200 vertices each; recording 4000 would write ~45 MB per default
/// verification for nothing.
pub(crate) const SCENARIO_TRACE_POINTS: usize = 200;

/// The paper's experimental initial pose (Section 7): 0.41 m, 0.68 m, 248 deg.
pub(crate) fn paper_initial_pose() -> InitialPose {
    InitialPose { x: 0.41, y: 0.68, theta: 248f64.to_radians() }
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct InitialPose {
    pub x: f64,
    pub y: f64,
    pub theta: f64,
}

pub(crate) fn default_step() -> f64 {
    1e-3
}

pub(crate) fn all_cases() -> Vec<Case> {
    Case::ALL.to_vec()
}

/// How to simulate: all optional, with the paper's choices as defaults.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct SimulationSettings {
    /// Fixed RK4 step (s, default 0.001); inputs are held over a step. The delay is rounded to
    /// whole steps. The horizon (the trajectory's duration, after any slow-down) over the step, times
    /// the cases, may be at most 2,000,000 integration steps.
    #[serde(default = "default_step")]
    pub step: f64,
    #[serde(default = "paper_initial_pose")]
    pub initial_pose: InitialPose,
    #[serde(default)]
    pub noise: Option<Noise>,
    /// `printed` reproduces Eq. 22 as printed (it diverges).
    #[serde(default)]
    pub predictor_sign: PredictorSign,
    /// Slow the reference uniformly until it fits the polytope's velocity bounds.
    #[serde(default)]
    pub slow_down_to_fit: bool,
    #[serde(default = "all_cases")]
    pub cases: Vec<Case>,
    /// The robot to simulate: its control period (commands held over it, the plant integrated
    /// at `step`), its wheel servos' lag and wheel-speed limit; the ideal case stays the
    /// certificate's kinematic loop. Absent: the ideal kinematic unicycle commanded every step.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub robot: Option<robot::Robot>,
}

impl Default for SimulationSettings {
    fn default() -> Self {
        Self {
            step: default_step(),
            initial_pose: paper_initial_pose(),
            noise: None,
            predictor_sign: PredictorSign::default(),
            slow_down_to_fit: false,
            cases: all_cases(),
            robot: None,
        }
    }
}

/// A simulation request: the specification, optionally the gains (else they are synthesised),
/// the reference trajectory and the settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct SimulationRequest {
    pub specification: Specification,
    #[serde(default)]
    pub controller_gains: Option<Vec<Rows>>,
    #[serde(default)]
    pub observer_gains: Option<Vec<Rows>>,
    pub trajectory: TrajectoryRequest,
    #[serde(default)]
    pub simulation: SimulationSettings,
}

/// Why a simulation cannot run.
#[derive(Debug, Error)]
pub enum SimulationError {
    #[error(transparent)]
    Invalid(#[from] InputError),
    /// No gains were given and the specification has no certified ones.
    #[error("the specification has no certified gains")]
    Infeasible(Box<Infeasibility>),
    /// No gains were given, and neither certified gains nor a refutation came of the synthesis.
    #[error("the synthesis could neither certify gains nor prove that none exist")]
    Undecided(Box<Undecided>),
}

/// Per-case metrics and the settings they were obtained with; the gain table's `verification`
/// block. The cases sit at the top level (`verification.predictor.rms_position_error`, as the
/// service's contract names them).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct SimulationReport {
    pub tau: f64,
    /// The delay actually simulated: tau rounded to whole steps.
    pub simulated_delay: f64,
    pub step: f64,
    /// The predictor observer's delay analysis (gain used, tolerated delay); its simulated
    /// metrics are `predictor`.
    pub predictor_analysis: PredictorAnalysis,
    pub predictor_sign: PredictorSign,
    pub fit: PolytopeFit,
    /// The slow-down factor applied to the reference (1 when none).
    pub slow_down: f64,
    pub duration: f64,
    pub initial_pose: InitialPose,
    pub noise: Option<Noise>,
    #[serde(flatten)]
    pub cases: CaseMetrics,
    /// A table's verification: every scenario, and the spread of each case's metrics over them
    /// (the cases above are the nominal scenario). Absent for a plain simulation.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scenarios: Option<scenarios::ScenarioReport>,
    /// A table's verification: the reference it ran on and how it was fitted to the polytope.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reference: Option<crate::trajectory::reference::ReferenceChoice>,
    /// The robot simulated (absent: the ideal kinematic unicycle, commanded every `step`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub robot: Option<robot::Robot>,
}

impl SimulationReport {
    /// The control period the runs were simulated with: the robot's, else every step. A
    /// robot's runtime refuses a table verified for another.
    pub fn control_period(&self) -> f64 {
        self.robot.map_or(self.step, |r| r.control_period)
    }
}

/// A trace per case, for the plots.
pub(crate) type Traces = Vec<(Case, Vec<TracePoint>)>;

/// A finished simulation: the report and, for the plots, a trace per case.
#[derive(Clone, Debug)]
pub struct Simulation {
    pub report: SimulationReport,
    pub traces: Traces,
}

/// A validated simulation, ready to run.
#[derive(Clone, Debug)]
pub struct Plan {
    spec: ValidSpec,
    controller: PdcController,
    trajectory: Trajectory,
    settings: SimulationSettings,
    fit: PolytopeFit,
    slow_down: f64,
    delay_steps: usize,
    predictor: PredictorAnalysis,
    /// The reference at every step, computed once.
    references: Vec<Reference>,
    /// A table's certificate, when its runs are measured against it.
    lyapunov: Option<Lyapunov>,
}

fn check_settings(s: &SimulationSettings) -> Result<(), InputError> {
    positive("simulation.step", s.step)?;
    let p = &s.initial_pose;
    finite("simulation.initial_pose.x", p.x)?;
    finite("simulation.initial_pose.y", p.y)?;
    finite("simulation.initial_pose.theta", p.theta)?;
    if let Some(n) = &s.noise {
        non_negative("simulation.noise.position_std", n.position_std)?;
        non_negative("simulation.noise.heading_std", n.heading_std)?;
    }
    if s.cases.is_empty() {
        return Err(InputError::new("simulation.cases", "must name at least one case"));
    }
    if let Some(robot) = &s.robot {
        robot.check("simulation.robot", s.step)?;
    }
    distinct_cases(&s.cases)
}

/// What a request asks to be simulated beyond its settings: how many scenarios, and where its
/// specification's fields sit in it (`delay.tau` in a table's request, `specification.delay.tau`
/// in a simulation's).
#[derive(Clone, Debug)]
pub struct Workload {
    scenarios: usize,
    specification_at: &'static str,
}

impl Workload {
    /// A plain simulation (`POST /v1/simulations`): one scenario, the specification nested.
    pub fn simulation() -> Self {
        Self { scenarios: 1, specification_at: "specification" }
    }

    /// A table's verification of `scenarios` scenarios, the specification at the top level.
    pub fn table(scenarios: usize) -> Self {
        Self { scenarios, specification_at: "" }
    }

    fn specification_field(&self, field: &str) -> String {
        match self.specification_at {
            "" => field.to_string(),
            at => format!("{at}.{field}"),
        }
    }
}

/// A delay that leaves the run measurements to verify (see [`MAX_DELAY_SHARE`]).
fn check_delay(tau: f64, horizon: f64, workload: &Workload) -> Result<(), InputError> {
    let most = MAX_DELAY_SHARE * horizon;
    if tau <= most {
        return Ok(());
    }
    Err(InputError::new(
        workload.specification_field("delay.tau"),
        format!(
            "{tau} s is more than {MAX_DELAY_SHARE} of the {horizon:.3} s simulated horizon (at most \
             {most:.4} s): no measurement reaches the controller before t = tau (in a verification, \
             up to tau (1 + delay_band)), and the predictor needs several tau after it, so the run \
             would verify an open loop; give a longer trajectory"
        ),
    ))
}

/// At most [`MAX_WORK_STEPS`] integration steps in all, naming the setting that brings the
/// request within it: fewer scenarios when one scenario fits, else the step.
fn check_work(steps: usize, cases: usize, workload: &Workload) -> Result<(), InputError> {
    let per_scenario = steps.saturating_mul(cases);
    let work = per_scenario.saturating_mul(workload.scenarios);
    if work <= MAX_WORK_STEPS {
        return Ok(());
    }
    let asked = format!(
        "{} scenario(s) x {cases} case(s) x {steps} steps = {work} integration steps, more than \
         {MAX_WORK_STEPS}",
        workload.scenarios
    );
    if workload.scenarios > 1 && per_scenario <= MAX_WORK_STEPS {
        let fit = MAX_WORK_STEPS / per_scenario;
        return Err(InputError::new(
            "simulation.scenarios",
            format!("{asked}: at most {fit} scenario(s) of this horizon fit (or a larger simulation.step)"),
        ));
    }
    Err(InputError::new(
        "simulation.step",
        format!("{asked}: take a larger step, fewer simulation.cases or a shorter trajectory"),
    ))
}

/// Each case at most once: a repeat would be simulated and drawn again for nothing, so a request
/// of a few kilobytes could ask for minutes of work and a report of hundreds of megabytes.
fn distinct_cases(cases: &[Case]) -> Result<(), InputError> {
    for (i, case) in cases.iter().enumerate() {
        if let Some(first) = cases[..i].iter().position(|c| c == case) {
            return Err(InputError::new(
                format!("simulation.cases[{i}]"),
                format!(
                    "repeats `{}` (already at simulation.cases[{first}]): each case at most once",
                    case.name()
                ),
            ));
        }
    }
    Ok(())
}

impl SimulationSettings {
    /// The checks that need no trajectory (microseconds): a request can be refused before it is
    /// admitted to the solver threads.
    pub fn check(&self) -> Result<(), InputError> {
        check_settings(self)
    }
}

impl Plan {
    /// Validates everything; when the request brings no gains, `synthesized` makes them (the
    /// caller's choice: simulation is a later stage than synthesis and does not drive it).
    pub fn new(
        request: &SimulationRequest,
        synthesized: impl FnOnce(&ValidSpec) -> Result<GainSet, SimulationError>,
    ) -> Result<Self, SimulationError> {
        let spec = request.specification.clone().validate().map_err(|e| e.within("specification"))?;
        check_settings(&request.simulation)?;
        let trajectory = request.trajectory.plan().map_err(|e| e.within("trajectory"))?;
        // The horizon, the delay and the work are checked before any synthesis or allocation.
        Self::timing(&spec, trajectory.clone(), &request.simulation, &Workload::simulation())?;
        let polytope = Polytope::from_spec(&spec);
        let (f, k) = match (&request.controller_gains, &request.observer_gains) {
            (Some(f), k) => gains_from_rows(f, k.as_deref())?,
            (None, Some(_)) => {
                return Err(
                    InputError::new("controller_gains", "is required when observer_gains are given").into()
                )
            }
            (None, None) => synthesized(&spec)?,
        };
        Ok(Self::assemble(spec, &polytope, f, k, trajectory, request.simulation.clone())?)
    }

    /// A plan for gains already at hand (e.g. from a synthesis just made).
    pub fn for_gains(
        spec: &ValidSpec,
        f: Vec<Matrix2x3<f64>>,
        k: Vec<Matrix3<f64>>,
        trajectory: Trajectory,
        settings: SimulationSettings,
    ) -> Result<Self, InputError> {
        check_settings(&settings)?;
        Self::assemble(spec.clone(), &Polytope::from_spec(spec), f, k, trajectory, settings)
    }

    fn assemble(
        spec: ValidSpec,
        polytope: &Polytope,
        f: Vec<Matrix2x3<f64>>,
        k: Vec<Matrix3<f64>>,
        trajectory: Trajectory,
        settings: SimulationSettings,
    ) -> Result<Self, InputError> {
        if k.is_empty() && settings.cases.contains(&Case::TsObserver) {
            return Err(InputError::new("observer_gains", "are required for the ts_observer case"));
        }
        let bounds = [0, 1, 2, 3].map(|i| (polytope.premises[i].lo, polytope.premises[i].hi));
        let controller = PdcController::new(bounds, f, k);
        let (fit, slow_down, trajectory) = Self::timing(&spec, trajectory, &settings, &Workload::table(1))?;
        let delay_steps = (spec.delay.tau / settings.step).round() as usize;
        let predictor = analyze(spec.delay.tau, spec.delay.predictor_gain);
        let references = trajectory
            .sweep(settings.step)
            .map(|s| Reference { pose: Pose::new(s.x, s.y, s.theta), v: s.v, w: s.w })
            .collect();
        Ok(Self {
            spec,
            controller,
            trajectory,
            settings,
            fit,
            slow_down,
            delay_steps,
            predictor,
            references,
            lyapunov: None,
        })
    }

    /// Measures every run against a certificate's V = e' X^-1 e (`p` = X^-1) and the decay
    /// rate its guarantee claims (a table's verification; see [`Metrics::max_level`]).
    pub(crate) fn with_lyapunov(mut self, p: Matrix3<f64>, decay_rate: f64) -> Self {
        self.lyapunov = Some(Lyapunov { p, decay_rate });
        self
    }

    /// Checks settings, horizon, delay and work for a reference without simulating anything: a
    /// request can be rejected before any synthesis runs.
    pub fn check(
        spec: &ValidSpec,
        trajectory: &Trajectory,
        settings: &SimulationSettings,
        workload: &Workload,
    ) -> Result<(), InputError> {
        check_settings(settings)?;
        Self::timing(spec, trajectory.clone(), settings, workload).map(|_| ())
    }

    /// The fit to the polytope, the slow-down applied, and the checks of the horizon: its steps,
    /// the delay it leaves measurements in, the work in all.
    fn timing(
        spec: &ValidSpec,
        trajectory: Trajectory,
        settings: &SimulationSettings,
        workload: &Workload,
    ) -> Result<(PolytopeFit, f64, Trajectory), InputError> {
        let fit = fit(&trajectory.bounds(), &spec.velocity_bounds);
        // Slowed relative to any slow-down already applied (a table's reference comes fitted).
        let trajectory = match (settings.slow_down_to_fit, fit.slow_down_factor) {
            (true, Some(k)) if k < 1.0 => {
                let applied = trajectory.slow_down();
                trajectory.slowed(applied * k)
            }
            _ => trajectory,
        };
        let slow_down = trajectory.slow_down();
        let steps = (trajectory.duration() / settings.step).ceil();
        if steps > MAX_STEPS as f64 {
            return Err(InputError::new(
                "simulation.step",
                format!(
                    "the {:.3} s horizon would need {steps} steps, more than {MAX_STEPS}",
                    trajectory.duration()
                ),
            ));
        }
        check_delay(spec.delay.tau, trajectory.duration(), workload)?;
        check_work(steps as usize, settings.cases.len(), workload)?;
        Ok((fit, slow_down, trajectory))
    }

    /// Runs the requested cases on `threads` threads (at least one: the caller's; they are
    /// independent). How many is the caller's choice: the core has no default.
    pub fn run_on(&self, threads: usize) -> Simulation {
        let mut runs = self.run_all(&[self.nominal()], threads);
        runs.pop().expect("one run per conditions")
    }

    /// The conditions the settings describe: their initial pose, the delay tau (rounded to whole
    /// steps) and their noise.
    pub(crate) fn nominal(&self) -> RunConditions {
        let p = &self.settings.initial_pose;
        RunConditions {
            initial_pose: Pose::new(p.x, p.y, p.theta),
            delay_steps: self.delay_steps,
            noise: self.settings.noise,
            trace_points: MAX_TRACE_POINTS,
        }
    }

    /// Where the reference starts (the pose an initial tracking error is measured from).
    pub(crate) fn reference_start(&self) -> Pose {
        self.references[0].pose
    }

    pub(crate) fn step(&self) -> f64 {
        self.settings.step
    }

    /// Runs every requested case under each of `runs`, on `threads` threads; one simulation per
    /// conditions, in order. The controller keeps the nominal delay (its predictor is built for
    /// tau) whatever delay the measurements really have.
    pub(crate) fn run_all(&self, runs: &[RunConditions], threads: usize) -> Vec<Simulation> {
        let loops: Vec<Loop> = runs.iter().map(|r| self.loop_for(r)).collect();
        let jobs: Vec<(usize, Case)> =
            (0..loops.len()).flat_map(|l| self.settings.cases.iter().map(move |&c| (l, c))).collect();
        let mut results = run_cases(&loops, &jobs, threads).into_iter();
        runs.iter()
            .map(|run| {
                let mut metrics = CaseMetrics::default();
                let mut traces = Vec::new();
                for (case, (m, t)) in results.by_ref().take(self.settings.cases.len()) {
                    metrics.set(case, m);
                    traces.push((case, t));
                }
                Simulation { report: self.report(run, metrics), traces }
            })
            .collect()
    }

    /// The traces alone of each run's `cases` that the settings ask for (in the settings'
    /// order), on `threads` threads: what a figure draws, at the cost of the loops it draws
    /// only. Each case's loop is independent of the others, so a trace is the one
    /// [`Self::run_all`] gives for the same conditions, bit for bit.
    pub(crate) fn traces_of(&self, runs: &[(RunConditions, &[Case])], threads: usize) -> Vec<Traces> {
        let loops: Vec<Loop> = runs.iter().map(|(r, _)| self.loop_for(r)).collect();
        let jobs: Vec<(usize, Case)> = runs
            .iter()
            .enumerate()
            .flat_map(|(l, (_, wanted))| {
                self.settings.cases.iter().filter(|c| wanted.contains(c)).map(move |&c| (l, c))
            })
            .collect();
        let mut traces = vec![Vec::new(); runs.len()];
        for ((l, _), (case, (_, trace))) in jobs.iter().zip(run_cases(&loops, &jobs, threads)) {
            traces[*l].push((case, trace));
        }
        traces
    }

    fn loop_for(&self, run: &RunConditions) -> Loop<'_> {
        Loop {
            references: &self.references,
            controller: &self.controller,
            predictor: self
                .predictor
                .gain
                .map(|gain| PredictorObserver { gain, sign: self.settings.predictor_sign }),
            dt: self.settings.step,
            delay_steps: run.delay_steps,
            model_delay_steps: self.delay_steps,
            initial_pose: run.initial_pose,
            noise: run.noise,
            sigma_squared: self.spec.input_limit.sigma_squared,
            error_box: self.spec.error_box.bounds(),
            lyapunov: self.lyapunov,
            trace_every: (self.references.len() / run.trace_points.max(1)).max(1),
            robot: self.settings.robot,
        }
    }

    fn report(&self, run: &RunConditions, cases: CaseMetrics) -> SimulationReport {
        let dt = self.settings.step;
        let q = run.initial_pose;
        SimulationReport {
            tau: self.spec.delay.tau,
            simulated_delay: run.delay_steps as f64 * dt,
            step: dt,
            predictor_analysis: self.predictor.clone(),
            predictor_sign: self.settings.predictor_sign,
            fit: self.fit.clone(),
            slow_down: self.slow_down,
            duration: self.trajectory.duration(),
            initial_pose: InitialPose { x: q.x, y: q.y, theta: q.z },
            noise: run.noise,
            cases,
            scenarios: None,
            reference: None,
            robot: self.settings.robot,
        }
    }
}

/// One closed-loop run's conditions: where the robot starts, the delay its measurements really
/// have (in steps), and their noise. A plan's nominal run takes them from its settings; a
/// verification draws more ([`crate::verification`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct RunConditions {
    pub(crate) initial_pose: Pose,
    pub(crate) delay_steps: usize,
    pub(crate) noise: Option<Noise>,
    /// Most trace points to keep per case (for the plots).
    pub(crate) trace_points: usize,
}

/// Runs every case of every loop on `threads` threads (the caller's and `threads - 1` more),
/// each taking the next (loop, case) from a queue ordered by expected cost (observer cases
/// first), so that the threads finish close together. Results come loop by loop, each in the
/// order of `cases`.
/// Runs each job (a loop by index, a case) on `threads` threads; the results in the jobs' order.
fn run_cases(
    loops: &[Loop],
    jobs: &[(usize, Case)],
    threads: usize,
) -> Vec<(Case, (Metrics, Vec<TracePoint>))> {
    let cost = |c: &Case| match c {
        Case::TsObserver => 0,
        Case::Predictor => 1,
        Case::Ideal => 2,
        Case::RawDelayed => 3,
    };
    let mut queue: Vec<(usize, &Loop, Case)> =
        jobs.iter().enumerate().map(|(order, &(l, case))| (order, &loops[l], case)).collect();
    queue.sort_by_key(|(order, _, c)| (cost(c), *order));
    let next = std::sync::atomic::AtomicUsize::new(0);
    let work = || {
        let mut done = Vec::new();
        loop {
            let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            let Some(&(order, lp, case)) = queue.get(i) else { return done };
            done.push((order, case, lp.run(case)));
        }
    };
    let mut all = std::thread::scope(|scope| {
        let others: Vec<_> = (1..threads.min(queue.len())).map(|_| scope.spawn(work)).collect();
        let mut mine = work();
        for other in others {
            mine.extend(other.join().expect("a simulation case does not panic"));
        }
        mine
    });
    all.sort_by_key(|(order, ..)| *order);
    all.into_iter().map(|(_, case, result)| (case, result)).collect()
}
