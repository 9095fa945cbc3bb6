//! A synthesis request as clients send it: the specification, optionally with a reference
//! trajectory (which may supply the velocity bounds) and simulation settings for verification.

use crate::simulation::cases::Case;
use crate::simulation::metrics::Metrics;
use crate::simulation::{Plan, Simulation, SimulationReport, SimulationSettings};
use crate::spec::{SpecError, Specification, ValidSpec};
use crate::synthesis::Synthesis;
use crate::trajectory::{Trajectory, TrajectoryRequest};
use serde::{Deserialize, Serialize};

/// The paper's reference (two parts of 1.73 m): the verification trajectory when none is given.
pub const PAPER_TRAJECTORY: &str = include_str!("../fixtures/trajectory/paper-1.73m.json");

/// The specification fields, plus optional `trajectory` and `simulation` objects.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SynthesisRequest {
    #[serde(flatten)]
    pub specification: Specification,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub trajectory: Option<TrajectoryRequest>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub simulation: Option<SimulationSettings>,
    /// RFC 3339 instant after which robots refuse the table (signed and hashed with the rest).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub not_after: Option<String>,
}

/// Parses an RFC 3339 instant (`2027-01-01T00:00:00Z`), naming `field` when it is not one.
pub fn parse_rfc3339(field: &str, text: &str) -> Result<time::OffsetDateTime, SpecError> {
    time::OffsetDateTime::parse(text, &time::format_description::well_known::Rfc3339)
        .map_err(|e| SpecError::new(field, format!("must be an RFC 3339 date-time ({e})")))
}

/// A parsed and validated request.
#[derive(Clone, Debug)]
pub struct ValidRequest {
    pub spec: ValidSpec,
    /// The planned reference (the paper's when none was given).
    pub trajectory: Trajectory,
    pub trajectory_given: bool,
    pub simulation: SimulationSettings,
}

fn nested<T: serde::de::DeserializeOwned>(key: &str, value: serde_json::Value) -> Result<T, SpecError> {
    crate::spec::from_value::<T>(value).map_err(|e| {
        SpecError::new(
            if e.field.is_empty() { key.to_string() } else { format!("{key}.{}", e.field) },
            e.reason,
        )
    })
}

impl SynthesisRequest {
    /// Parses JSON strictly (unknown fields are rejected: the optional parts are split off and the
    /// rest is parsed as a [`Specification`]). When `velocity_bounds` is absent and a trajectory is
    /// given, the trajectory's own bounds are used.
    pub fn from_json(text: &str) -> Result<Self, SpecError> {
        let mut map: serde_json::Map<String, serde_json::Value> = crate::spec::from_json(text)?;
        let trajectory: Option<TrajectoryRequest> =
            map.remove("trajectory").filter(|v| !v.is_null()).map(|v| nested("trajectory", v)).transpose()?;
        let simulation: Option<SimulationSettings> =
            map.remove("simulation").filter(|v| !v.is_null()).map(|v| nested("simulation", v)).transpose()?;
        let not_after = match map.remove("not_after") {
            None | Some(serde_json::Value::Null) => None,
            Some(serde_json::Value::String(t)) => {
                parse_rfc3339("not_after", &t)?;
                Some(t)
            }
            Some(_) => return Err(SpecError::new("not_after", "must be an RFC 3339 date-time string")),
        };
        if !map.contains_key("velocity_bounds") {
            if let Some(t) = &trajectory {
                let bounds = t
                    .plan()
                    .map_err(|e| SpecError::new(format!("trajectory.{}", e.field), e.reason))?
                    .bounds();
                map.insert("velocity_bounds".into(), serde_json::to_value(bounds).expect("bounds serialize"));
            }
        }
        let specification = crate::spec::specification_from_value(
            serde_json::Value::Object(map),
            &["trajectory", "simulation", "not_after"],
        )?;
        Ok(Self { specification, trajectory, simulation, not_after })
    }

    /// The checks that need no planning (microseconds): the specification's fields, that the
    /// predictor observer a table would prescribe is stable (`0 < l tau < pi/2`), and that the
    /// verification simulates the case the table prescribes. A table is for robots to run, so an
    /// unstable predictor is refused here; `POST /v1/simulations` still simulates one, to show it
    /// diverge.
    pub fn check_fields(&self) -> Result<ValidSpec, SpecError> {
        let spec = self.specification.clone().validate()?;
        let delay = &self.specification.delay;
        let analysis = crate::predictor::analyze(delay.tau, delay.predictor_gain);
        if let (false, Some(l)) = (analysis.stable, analysis.gain) {
            return Err(SpecError::new(
                "delay.predictor_gain",
                format!(
                    "l tau = {:.4} is not below pi/2: the predictor observer is unstable for tau = {} s \
                     (gains below {:.4} are stable)",
                    l * delay.tau,
                    delay.tau,
                    std::f64::consts::FRAC_PI_2 / delay.tau
                ),
            ));
        }
        let prescribed = prescribed_case(&self.specification);
        // The default settings simulate every case.
        if !self.simulation.as_ref().is_none_or(|s| s.cases.contains(&prescribed)) {
            return Err(SpecError::new(
                "simulation.cases",
                format!(
                    "must include `{}`: the verification must cover the case the table prescribes to robots",
                    prescribed.name()
                ),
            ));
        }
        Ok(spec)
    }

    pub fn validate(self) -> Result<ValidRequest, SpecError> {
        let spec = self.check_fields()?;
        let trajectory_given = self.trajectory.is_some();
        let trajectory_request = match self.trajectory {
            Some(t) => t,
            None => crate::spec::from_json(PAPER_TRAJECTORY).expect("the embedded trajectory parses"),
        };
        let trajectory = trajectory_request
            .plan()
            .map_err(|e| SpecError::new(format!("trajectory.{}", e.field), e.reason))?;
        let simulation = self
            .simulation
            .unwrap_or_else(|| SimulationSettings { slow_down_to_fit: true, ..Default::default() });
        // Check the settings now, so a bad value is a 4xx before any synthesis runs.
        Plan::check(&spec, &trajectory, &simulation)?;
        Ok(ValidRequest { spec, trajectory, trajectory_given, simulation })
    }
}

/// The case a table prescribes to robots: the predictor observer when there is a delay to
/// compensate, else the TS observer.
pub fn prescribed_case(spec: &Specification) -> Case {
    if spec.delay.tau > 0.0 {
        Case::Predictor
    } else {
        Case::TsObserver
    }
}

/// The verification's verdict: the prescribed case, when it was simulated and diverged. Such
/// gains are certified but not fit to run (e.g. the reference leaves the polytope with the
/// slow-down turned off), so no table is signed. Other cases may diverge: raw delayed feedback
/// is the baseline the observers are compared with.
pub fn failed_case(spec: &Specification, report: &SimulationReport) -> Option<(Case, Metrics)> {
    let case = prescribed_case(spec);
    let metrics = match case {
        Case::Predictor => report.cases.predictor.as_ref(),
        _ => report.cases.ts_observer.as_ref(),
    }?;
    metrics.diverged.then(|| (case, metrics.clone()))
}

/// Verifies certified gains by simulating the request's reference with them, on `threads`
/// threads (see [`Plan::run_on`]).
pub fn verify(
    request: &ValidRequest,
    synthesis: &Synthesis,
    threads: usize,
) -> Result<Simulation, SpecError> {
    let (f, k) =
        crate::certification::gains_from_rows(&synthesis.controller.gains, Some(&synthesis.observer.gains))?;
    let plan = Plan::for_gains(&request.spec, f, k, request.trajectory.clone(), request.simulation.clone())?;
    Ok(plan.run_on(threads))
}
