//! The verification of certified gains: closed-loop simulations of the table's reference with
//! delayed, noisy outputs, over a seeded set of scenarios, and the verdict. The certificate
//! proves the LMIs; the verification shows the gains, the observers and the predictor running
//! where the certificate promises convergence, under the conditions a robot meets: a camera's
//! noise, a delay that is not exactly tau, a start anywhere in the certified region.

use crate::certificate::guarantee::Guarantee;
use crate::control::controller::{Pose, OUTSIDE_PREMISE_BOUNDS};
use crate::model::gains::{ControllerGains, ObserverGains};
use crate::model::matrix::from_rows;
use crate::simulation::cases::{Case, Noise};
use crate::simulation::metrics::Metrics;
use crate::simulation::scenarios::{CaseSpread, ProofCheck, Ratio, Scenario, ScenarioReport};
use crate::simulation::verdict::{Failure, Judged};
use crate::simulation::{
    Plan, RunConditions, Simulation, SimulationReport, SimulationSettings, MAX_TRACE_POINTS,
    SCENARIO_TRACE_POINTS,
};
use crate::spec::input::{non_negative, InputError};
use crate::spec::specification::{Specification, ValidSpec};
use crate::synthesis::Synthesis;
use crate::trajectory::reference::ReferenceChoice;
use crate::trajectory::Trajectory;
use nalgebra::{Matrix3, Vector3};
use rand::{rngs::StdRng, Rng, SeedableRng};
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

/// Scenarios a table's verification runs by default: the nominal one and 15 drawn.
pub(crate) const DEFAULT_SCENARIOS: usize = 16;
/// Most scenarios one request may ask for (each is four closed loops over the whole reference).
pub(crate) const MAX_SCENARIOS: usize = 64;
/// The actual delay is drawn in tau (1 -/+ band); the default band is +-25%.
pub(crate) const DEFAULT_DELAY_BAND: f64 = 0.25;
/// Drawn delays stay below this fraction of the predictor's largest tolerated delay pi/(2l).
const TOLERATED_DELAY_FRACTION: f64 = 0.9;

/// A lab camera's noise: 2 mm in position, 0.01 rad in heading (standard deviations).
pub(crate) fn camera_noise() -> Option<Noise> {
    Some(Noise { position_std: 0.002, heading_std: 0.01, seed: None })
}

fn default_scenarios() -> usize {
    DEFAULT_SCENARIOS
}

fn default_delay_band() -> f64 {
    DEFAULT_DELAY_BAND
}

/// How a table is verified: all optional, realistic by default.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct VerificationSettings {
    /// Fixed RK4 step (s, default 0.001); inputs are held over a step. Delays are rounded to
    /// whole steps. The whole verification (scenarios x cases x horizon / step) may take at most
    /// 2,000,000 integration steps.
    #[serde(default = "crate::simulation::default_step")]
    pub step: f64,
    /// Measurement noise of every scenario but the ideal case (default: a lab camera, 2 mm and
    /// 0.01 rad; `null` turns it off). Without a seed, one is derived from the specification's
    /// hash, so a table is reproducible byte for byte; each scenario adds its index.
    #[serde(default = "camera_noise")]
    pub noise: Option<Noise>,
    /// `printed` reproduces Eq. 22 as printed (it diverges).
    #[serde(default)]
    pub predictor_sign: crate::control::controller::PredictorSign,
    /// Slow a given `trajectory` uniformly until it fits the polytope's velocity bounds; without
    /// it, a trajectory that leaves them is refused (the default reference is always fitted).
    #[serde(default)]
    pub slow_down_to_fit: bool,
    /// The cases to simulate (default all four). The case the table prescribes must be among
    /// them; `ideal` is simulated even when left out (and counts in the work limit): in the
    /// scenarios the proof covers it is the loop the proof is about, and the table is refused
    /// when it contradicts the proof.
    #[serde(default = "crate::simulation::all_cases")]
    pub cases: Vec<Case>,
    /// How many scenarios decide the verdict (1 to 64, default 16): the nominal one (the
    /// specification's initial error, delay tau) and the rest drawn. Scenarios x cases x horizon
    /// / step must not exceed 2,000,000 integration steps (16 x 4 of the paper's 11.7 s reference
    /// at 1 ms are 0.75 million).
    #[serde(default = "default_scenarios")]
    #[cfg_attr(feature = "openapi", schema(minimum = 1, maximum = 64))]
    pub scenarios: usize,
    /// The measurements' actual delay is drawn uniformly in tau (1 -/+ delay_band), 0 to 0.9
    /// (default 0.25), and always below 0.9 of the predictor's largest tolerated delay.
    #[serde(default = "default_delay_band")]
    pub delay_band: f64,
    /// The robot the table is for (`{}`: a small lab robot, 100 Hz, 30 ms wheel servos; see
    /// `Robot`): the verification simulates its control period and actuators, the table records
    /// it, and its runtime refuses another control period. Absent: the ideal kinematic unicycle
    /// commanded every `step` (1 ms), which is 35-70 times kinder to the tracking error than a
    /// robot with motors.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub robot: Option<crate::simulation::robot::Robot>,
}

impl Default for VerificationSettings {
    fn default() -> Self {
        Self {
            step: crate::simulation::default_step(),
            noise: camera_noise(),
            predictor_sign: Default::default(),
            slow_down_to_fit: false,
            cases: crate::simulation::all_cases(),
            scenarios: DEFAULT_SCENARIOS,
            delay_band: DEFAULT_DELAY_BAND,
            robot: None,
        }
    }
}

impl VerificationSettings {
    /// Every check that needs neither the trajectory nor the gains.
    pub fn check(&self) -> Result<(), InputError> {
        if !(1..=MAX_SCENARIOS).contains(&self.scenarios) {
            return Err(InputError::new(
                "simulation.scenarios",
                format!("must be from 1 to {MAX_SCENARIOS} (each scenario is four closed loops)"),
            ));
        }
        let band = non_negative("simulation.delay_band", self.delay_band)?;
        if band > 0.9 {
            return Err(InputError::new("simulation.delay_band", "must not exceed 0.9"));
        }
        self.simulation(Pose::zeros()).check()
    }

    /// The settings of one plain simulation from the nominal initial pose (the scenarios are
    /// run on top of it).
    pub(crate) fn simulation(&self, initial_pose: Pose) -> SimulationSettings {
        SimulationSettings {
            step: self.step,
            initial_pose: crate::simulation::InitialPose {
                x: initial_pose.x,
                y: initial_pose.y,
                theta: initial_pose.z,
            },
            noise: self.noise,
            predictor_sign: self.predictor_sign,
            // A table's reference comes fitted (`trajectory::reference`, which honours
            // `slow_down_to_fit`): the plan simulates exactly it, never slowed again, so that the
            // reference the table stores is the one simulated.
            slow_down_to_fit: false,
            cases: with_ideal(&self.cases),
            robot: self.robot,
        }
    }
}

/// The requested cases and the ideal one after them when it is missing: the check of the proof
/// needs it, and it is the cheapest case (appended last, a repeat in the request is still named
/// at its own index).
fn with_ideal(cases: &[Case]) -> Vec<Case> {
    let mut cases = cases.to_vec();
    if !cases.contains(&Case::Ideal) {
        cases.push(Case::Ideal);
    }
    cases
}

/// The robot's pose whose tracking error from `reference` is `e` (the inverse of
/// [`crate::control::controller::tracking_error`]).
pub(crate) fn pose_at_error(reference: &Pose, e: &Vector3<f64>) -> Pose {
    let theta = reference.z - e.z;
    let (s, c) = theta.sin_cos();
    let (dx, dy) = (c * e.x - s * e.y, s * e.x + c * e.y);
    Pose::new(reference.x - dx, reference.y - dy, theta)
}

/// A parsed and validated table specification ([`crate::table::specification::TableSpecification::validate`]):
/// what a verification runs on.
#[derive(Clone, Debug)]
pub struct ValidTableSpecification {
    pub spec: ValidSpec,
    /// The planned reference (the paper's when none was given).
    pub trajectory: Trajectory,
    /// Which reference, and how it was fitted to the polytope.
    pub reference: ReferenceChoice,
    pub simulation: VerificationSettings,
    /// The seed of the verification's scenarios (see [`base_seed`]).
    pub seed: u64,
}

/// A verification: the nominal simulation (with its traces, for the figures), the report with
/// every scenario, and every scenario's simulation for the envelope of the figures.
#[derive(Clone, Debug)]
pub struct Verification {
    pub(crate) nominal: Simulation,
    pub(crate) scenarios: Vec<Simulation>,
}

impl Verification {
    pub(crate) fn report(&self) -> &SimulationReport {
        &self.nominal.report
    }
}

/// The seed of a table's draws: the noise's when given, else the first 64 bits of the
/// specification hash (so equal specifications draw equal scenarios).
pub(crate) fn base_seed(settings: &VerificationSettings, specification_hash: &str) -> u64 {
    settings
        .noise
        .and_then(|n| n.seed)
        .unwrap_or_else(|| u64::from_str_radix(&specification_hash[..16], 16).expect("a hash is hex"))
}

/// A drawn scenario: its initial error, its delay (s) and its noise seed.
type Drawn = (Vector3<f64>, f64, Option<u64>);

/// Draws the scenarios: the nominal one, then initial errors uniform in the level set
/// `{e' X^-1 e <= level}` (a uniform direction, radius by the cube root of a uniform, mapped by
/// X's Cholesky factor L: e = L w gives e' X^-1 e = |w|^2), delays stratified over the band.
fn draw(
    spec: &ValidSpec,
    x: &Matrix3<f64>,
    level: f64,
    settings: &VerificationSettings,
    seed: u64,
) -> Vec<Drawn> {
    let chol = x.cholesky().map(|c| c.l()).unwrap_or_else(Matrix3::zeros);
    let tau = spec.delay.tau;
    let tolerated = crate::model::predictor::analyze(tau, spec.delay.predictor_gain)
        .largest_tolerated_delay
        .map_or(f64::INFINITY, |d| TOLERATED_DELAY_FRACTION * d);
    let hi = (tau * (1.0 + settings.delay_band)).min(tolerated);
    let lo = (tau * (1.0 - settings.delay_band)).min(hi);
    let mut rng = StdRng::seed_from_u64(seed);
    let noise_seed = |k: usize| settings.noise.map(|_| seed.wrapping_add(k as u64));
    let mut list = vec![(Vector3::from(spec.input_limit.initial_error), tau, noise_seed(0))];
    // Delays stratified over the band (one stratum per drawn scenario, drawn in its middle
    // half, in shuffled order): they cover the band and differ by half a stratum at least.
    let drawn = settings.scenarios.saturating_sub(1);
    let mut strata: Vec<usize> = (0..drawn).collect();
    for i in (1..strata.len()).rev() {
        strata.swap(i, rng.random_range(0..=i));
    }
    for (k, stratum) in (1..settings.scenarios).zip(strata) {
        let direction = Vector3::from_fn(|_, _| rng.sample::<f64, _>(StandardNormal));
        let radius = rng.random::<f64>().cbrt() * level.sqrt();
        let e = chol * direction.normalize() * radius;
        let within = 0.25 + 0.5 * rng.random::<f64>();
        let delay = lo + (hi - lo).max(0.0) * (stratum as f64 + within) / drawn as f64;
        list.push((e, delay, noise_seed(k)));
    }
    list
}

/// Synthesized gains as matrices, held to the magnitude limit a table's readers hold them to
/// (`pdc-gains verify` and the robots refuse larger ones). The request has no gain fields, so a
/// gain beyond it is blamed on the rate that asked for it: `observer.decay_rate` for the
/// observer's, `decay_rate` for the controller's.
pub(crate) fn synthesized_gains(synthesis: &Synthesis) -> Result<crate::model::gains::GainSet, InputError> {
    certified_gains(&synthesis.controller, &synthesis.observer)
}

/// [`synthesized_gains`] of the gains alone (as a table holds them).
fn certified_gains(
    controller: &ControllerGains,
    observer: &ObserverGains,
) -> Result<crate::model::gains::GainSet, InputError> {
    let (controller, observer) = (&controller.gains, &observer.gains);
    crate::model::gains::gains_from_rows(controller, Some(observer)).map_err(|e| {
        let (field, gains) = if e.field.starts_with("observer_gains") {
            ("observer.decay_rate", "observer")
        } else {
            ("decay_rate", "controller")
        };
        InputError::new(
            field,
            format!(
                "the {gains} gains certified for it are beyond what a table may hold (a gain's {}): \
                 ask for a smaller {field}",
                e.reason
            ),
        )
    })
}

/// Verifies certified gains: every scenario, every requested case (and the ideal one), on
/// `threads` threads, each run measured against the certificate's V = e' X^-1 e; the verdict is
/// in the report (`scenarios.verdict`), [`failure`] reads it. [`crate::make_table`] calls it;
/// it is public for the benchmark of the default scenario set.
pub fn run_scenarios(
    request: &ValidTableSpecification,
    synthesis: &Synthesis,
    threads: usize,
) -> Result<Verification, InputError> {
    let certified = Certified {
        controller: &synthesis.controller,
        observer: &synthesis.observer,
        guarantee: &synthesis.guarantee,
    };
    run_scenarios_of(request, certified, threads)
}

/// What a verification needs of certified gains: the gains, X and the guarantee. A synthesis
/// holds them, and so does the table made from it (so a table's verification can be run again,
/// the same, from the table alone).
#[derive(Clone, Copy)]
pub(crate) struct Certified<'a> {
    pub(crate) controller: &'a ControllerGains,
    pub(crate) observer: &'a ObserverGains,
    pub(crate) guarantee: &'a Guarantee,
}

/// The closed loops of certified gains and the conditions of every scenario (drawn from the
/// seed): all that [`run_scenarios_of`] and [`figure_traces`] run.
struct ScenarioRuns {
    plan: Plan,
    /// X^-1, the Lyapunov matrix the scenarios' levels are measured in.
    p: Matrix3<f64>,
    drawn: Vec<Drawn>,
    runs: Vec<RunConditions>,
}

fn scenario_runs(
    request: &ValidTableSpecification,
    certified: Certified<'_>,
) -> Result<ScenarioRuns, InputError> {
    let Certified { controller, observer, guarantee } = certified;
    let (f, k) = certified_gains(controller, observer)?;
    let settings = &request.simulation;
    let start = request.trajectory.sample(0.0);
    let start = Pose::new(start.x, start.y, start.theta);
    let e0 = Vector3::from(request.spec.input_limit.initial_error);
    let simulation = settings.simulation(pose_at_error(&start, &e0));
    let x: Matrix3<f64> = from_rows("controller.lyapunov_x", &controller.lyapunov_x)?;
    let p = x.try_inverse().ok_or_else(|| InputError::new("controller.lyapunov_x", "is singular"))?;
    let plan = Plan::for_gains(&request.spec, f, k, request.trajectory.clone(), simulation)?
        .with_lyapunov(p, guarantee.decay_rate);
    let drawn = draw(&request.spec, &x, guarantee.covered_level, settings, request.seed);
    let dt = plan.step();
    let reference = plan.reference_start();
    let runs: Vec<RunConditions> = drawn
        .iter()
        .enumerate()
        .map(|(index, (e, delay, seed))| RunConditions {
            initial_pose: pose_at_error(&reference, e),
            delay_steps: (delay / dt).round() as usize,
            noise: settings.noise.map(|n| Noise { seed: *seed, ..n }),
            // The nominal run is drawn in full; the others as the envelope's light lines.
            trace_points: if index == 0 { MAX_TRACE_POINTS } else { SCENARIO_TRACE_POINTS },
        })
        .collect();
    Ok(ScenarioRuns { plan, p, drawn, runs })
}

/// The cases a table's report draws the envelope of every scenario for: the prescribed one,
/// and the TS observer (what the predictor is compared with).
pub(crate) fn envelope_cases(prescribed: Case) -> Vec<Case> {
    let mut cases = vec![prescribed];
    if prescribed != Case::TsObserver {
        cases.push(Case::TsObserver);
    }
    cases
}

/// What a table's report draws: every case of the nominal scenario, and the envelope cases
/// ([`envelope_cases`]) of every scenario, the nominal first.
pub(crate) struct FigureTraces {
    pub(crate) nominal: crate::simulation::Traces,
    pub(crate) envelopes: Vec<(Case, Vec<Vec<crate::simulation::cases::TracePoint>>)>,
}

/// [`FigureTraces`] of certified gains, simulating only the loops the figure draws (about half
/// of a verification's): the same traces as [`run_scenarios_of`], bit for bit, since each
/// case's loop is independent of the others.
pub(crate) fn figure_traces(
    request: &ValidTableSpecification,
    certified: Certified<'_>,
    threads: usize,
) -> Result<FigureTraces, InputError> {
    let ScenarioRuns { plan, runs, .. } = scenario_runs(request, certified)?;
    let envelope = envelope_cases(prescribed_case(&request.spec));
    let all = request.simulation.cases.clone();
    let wanted: Vec<(RunConditions, &[Case])> = runs
        .into_iter()
        .enumerate()
        .map(|(i, run)| (run, if i == 0 { all.as_slice() } else { envelope.as_slice() }))
        .collect();
    let traces = plan.traces_of(&wanted, threads);
    let envelopes = envelope
        .iter()
        .map(|&case| {
            let runs =
                traces.iter().filter_map(|t| t.iter().find(|(c, _)| *c == case).map(|(_, t)| t.clone()));
            (case, runs.collect())
        })
        .collect();
    let nominal = traces.into_iter().next().unwrap_or_default();
    Ok(FigureTraces { nominal, envelopes })
}

/// [`run_scenarios`] of certified gains, wherever they are held.
pub(crate) fn run_scenarios_of(
    request: &ValidTableSpecification,
    certified: Certified<'_>,
    threads: usize,
) -> Result<Verification, InputError> {
    let guarantee = certified.guarantee;
    let ScenarioRuns { plan, p, drawn, runs } = scenario_runs(request, certified)?;
    let settings = &request.simulation;
    let cases = settings.cases.clone();
    let dt = plan.step();
    let mut simulations = plan.run_all(&runs, threads);
    let prescribed = prescribed_case(&request.spec);
    // The drawn errors are covered by construction (the claim under test); the nominal one
    // when the guarantee says so.
    let covered: Vec<bool> = (0..drawn.len()).map(|i| i > 0 || guarantee.initial_error_covered).collect();
    let list: Vec<Scenario> = drawn
        .iter()
        .zip(&runs)
        .zip(&simulations)
        .enumerate()
        .map(|(index, (((e, _, seed), run), simulation))| {
            let metrics = &simulation.report.cases;
            let judged = metrics.get(prescribed);
            let ideal = metrics.get(Case::Ideal).expect("the ideal case is always simulated");
            Scenario {
                index,
                initial_error: [e.x, e.y, e.z],
                level: e.dot(&(p * e)),
                covered: covered[index],
                delay: run.delay_steps as f64 * dt,
                noise_seed: *seed,
                rms_position_error: cases
                    .iter()
                    .filter_map(|&c| metrics.get(c).map(|m| (c, m)))
                    .map(|(c, m)| (c.name().to_string(), (!m.diverged).then_some(m.rms_position_error)))
                    .collect(),
                ideal: ProofCheck {
                    max_level: ideal.max_level.unwrap_or(f64::NAN),
                    max_decay_ratio: ideal.max_decay_ratio.unwrap_or(f64::NAN),
                    max_feedback_input: ideal.max_feedback_input,
                },
                time_outside_error_box: judged.map_or(0.0, |m| m.time_outside_error_box),
                time_over_input_limit: judged.map_or(0.0, |m| m.time_over_input_limit),
            }
        })
        .collect();
    let judged: Vec<(bool, &crate::simulation::cases::CaseMetrics)> =
        covered.iter().zip(&simulations).map(|(&c, s)| (c, &s.report.cases)).collect();
    let verdict = Judged { guarantee, prescribed, step: dt }.verdict(&judged, &cases);
    let spreads = cases
        .iter()
        .map(|&case| {
            let runs: Vec<&Metrics> = simulations.iter().filter_map(|s| s.report.cases.get(case)).collect();
            (case.name().to_string(), CaseSpread::of(&runs))
        })
        .collect::<std::collections::BTreeMap<_, _>>();
    let (ts, predictor) = (spreads.get("ts_observer"), spreads.get("predictor"));
    let ratio =
        ts.zip(predictor).and_then(|(ts, p)| Ratio::of(&ts.rms_position_error, &p.rms_position_error));
    let tracking_ratio = ts
        .and_then(|ts| ts.rms_position_error_tracking.as_ref())
        .zip(predictor.and_then(|p| p.rms_position_error_tracking.as_ref()))
        .and_then(|(ts, p)| Ratio::of(ts, p));
    let mut nominal = simulations.remove(0);
    nominal.report.scenarios = Some(ScenarioReport {
        method: format!(
            "scenario 0: the specification's initial error, delay tau; 1..{}: initial errors uniform \
             in {{e' X^-1 e <= level}} (level = the guarantee's covered_level, the largest level set \
             inside the error box, where the certificate promises convergence), delays stratified \
             over tau (1 -/+ delay_band), below {} of the predictor's largest tolerated delay, noise \
             seeded by seed + index; {}",
            settings.scenarios.saturating_sub(1),
            TOLERATED_DELAY_FRACTION,
            OUTSIDE_PREMISE_BOUNDS
        ),
        seed: request.seed,
        delay_band: settings.delay_band,
        level: guarantee.covered_level,
        verdict,
        list,
        cases: spreads,
        ts_observer_over_predictor_rms: ratio,
        ts_observer_over_predictor_tracking_rms: tracking_ratio,
    });
    Ok(Verification { nominal, scenarios: simulations })
}

/// The case a table prescribes to robots: the predictor observer when there is a delay to
/// compensate, else the TS observer.
pub(crate) fn prescribed_case(spec: &Specification) -> Case {
    if spec.delay.tau > 0.0 {
        Case::Predictor
    } else {
        Case::TsObserver
    }
}

/// The first failed check of a verification's verdict (see [`crate::simulation::verdict`]):
/// such gains are certified but not fit to run, or their proof is contradicted, so no table is
/// signed. Cases other than the ideal and the prescribed one are not judged: raw delayed
/// feedback is the baseline the observers are compared with, and may diverge.
pub(crate) fn failure(verification: &Verification) -> Option<Failure> {
    let scenarios = verification.report().scenarios.as_ref()?;
    scenarios.verdict.failed.first().cloned()
}
