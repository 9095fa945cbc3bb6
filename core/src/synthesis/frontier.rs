//! The design frontier of a specification: how much input (sigma^2, Lemma 2 with the
//! specification's e(0)) each decay rate costs, from 0 up to the largest decay rate Lemma 1
//! allows, and the largest observer decay rate (Lemma 3). An engineer reads the trade-off from
//! one answer instead of running one synthesis per point.
//!
//! Every number here is certified, as the nearest feasible settings are: each largest decay rate
//! is the certified end of a bisection, and each point's sigma^2 is one for which a certified
//! synthesis exists (the optimum plus a headroom of [`nearest::SIGMA_HEADROOM`]).

use super::controller_problem;
use super::nearest::{self, largest_feasible};
use super::pdc::{ControllerProblem, SigmaSquared};
use super::search::{certified_controller, certified_observer};
use crate::input::InputError;
use crate::polytope::Polytope;
use crate::specification::ValidSpec;
use serde::{Deserialize, Serialize};

/// Grid points when the request names none.
pub const DEFAULT_POINTS: usize = 12;

/// Most grid points a request may ask for: each costs a few solves (~30 ms on one core).
pub const MAX_POINTS: usize = 32;

/// Largest decay rate searched: beyond it the answer is reported as this bound (`unbounded`).
pub const DECAY_RATE_CAP: f64 = 1.0e3;

/// The number of decay rates, checked.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Grid(usize);

impl Grid {
    /// 2 to [`MAX_POINTS`] points (both ends of the range at least).
    pub fn new(points: usize) -> Result<Self, InputError> {
        if (2..=MAX_POINTS).contains(&points) {
            Ok(Self(points))
        } else {
            Err(InputError::new("points", format!("must be 2 to {MAX_POINTS} (got {points})")))
        }
    }

    pub fn points(self) -> usize {
        self.0
    }
}

impl Default for Grid {
    fn default() -> Self {
        Self(DEFAULT_POINTS)
    }
}

/// One point of the frontier.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct FrontierPoint {
    pub decay_rate: f64,
    /// The smallest certified sigma^2 at this decay rate; `null` when none was found (at the
    /// largest decay rate the margins are tight and the solver may not certify one).
    pub smallest_sigma_squared: Option<f64>,
}

/// What the specification asked for, to mark on the plot.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct RequestedPoint {
    pub decay_rate: f64,
    pub sigma_squared: f64,
    pub observer_decay_rate: f64,
}

/// The trade-off between decay rate and input limit for one specification.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct Frontier {
    pub requested: RequestedPoint,
    /// The largest decay rate Lemma 1 allows whatever the input (certified; to a relative
    /// 1e-3); `null` when Lemma 1 fails even at 0 (the polytope cannot be stabilized).
    pub largest_decay_rate: Option<f64>,
    /// Lemma 1 still held at [`DECAY_RATE_CAP`]: the search stopped there.
    pub decay_rate_unbounded: bool,
    /// The points, from decay rate 0 to `largest_decay_rate` evenly.
    pub points: Vec<FrontierPoint>,
    /// The largest observer decay rate Lemma 3 allows (certified; `null` when none).
    pub observer_largest_decay_rate: Option<f64>,
    /// Lemma 3 still held at [`DECAY_RATE_CAP`].
    pub observer_decay_rate_unbounded: bool,
}

/// The frontier of `spec` on `grid` decay rates.
pub fn frontier(spec: &ValidSpec, grid: Grid) -> Frontier {
    let polytope = Polytope::from_spec(spec);
    let problem = controller_problem(spec, &polytope);
    let error_box = spec.error_box.bounds();
    let mut runs = Vec::new();
    let lemma1 = |gamma: f64, runs: &mut Vec<_>| {
        let trial = ControllerProblem {
            decay_rate: gamma,
            sigma_squared: SigmaSquared::Unconstrained,
            ellipsoid_box: None,
            ..problem.clone()
        };
        certified_controller(&trial, error_box, runs).is_certified()
    };
    let (largest, unbounded) = largest_up_to_cap(spec.decay_rate, |g| lemma1(g, &mut runs));
    let points = largest.map_or_else(Vec::new, |top| {
        (0..grid.points())
            .map(|k| {
                let decay_rate = top * k as f64 / (grid.points() - 1) as f64;
                let at = ControllerProblem { decay_rate, ..problem.clone() };
                let smallest_sigma_squared = nearest::smallest_sigma_squared(&at, error_box, &mut runs);
                FrontierPoint { decay_rate, smallest_sigma_squared }
            })
            .collect()
    });
    let (observer, observer_unbounded) = largest_up_to_cap(spec.observer.decay_rate, |a| {
        certified_observer(&polytope, a, &mut runs).is_certified()
    });
    Frontier {
        requested: RequestedPoint {
            decay_rate: spec.decay_rate,
            sigma_squared: spec.input_limit.sigma_squared,
            observer_decay_rate: spec.observer.decay_rate,
        },
        largest_decay_rate: largest,
        decay_rate_unbounded: unbounded,
        points,
        observer_largest_decay_rate: observer,
        observer_decay_rate_unbounded: observer_unbounded,
    }
}

/// The largest feasible value in `[0, DECAY_RATE_CAP]`, and whether the cap itself was feasible.
/// Feasibility is monotone (a solution at gamma is one at every smaller gamma), so the bracket
/// grows fourfold from `start` until a value fails (fourfold: a bracket step costs a solve, as
/// does a bisection step, and the observer's is often unbounded), then [`largest_feasible`]
/// bisects below it.
fn largest_up_to_cap(start: f64, mut feasible: impl FnMut(f64) -> bool) -> (Option<f64>, bool) {
    let mut upper = start.clamp(0.05, DECAY_RATE_CAP);
    let mut known_feasible = 0.0;
    while feasible(upper) {
        if upper >= DECAY_RATE_CAP {
            return (Some(DECAY_RATE_CAP), true);
        }
        known_feasible = upper;
        upper = (4.0 * upper).min(DECAY_RATE_CAP);
    }
    if known_feasible > 0.0 {
        // feasible(0) is implied by feasible(known_feasible): bisect [known_feasible, upper).
        let offset = largest_feasible(upper - known_feasible, |d| feasible(known_feasible + d));
        return (offset.map(|d| known_feasible + d), false);
    }
    (largest_feasible(upper, feasible), false)
}

/// A `POST /v1/frontiers` body: `{"specification": <a table request>, "points": 12}`.
#[derive(Clone, Debug)]
pub struct FrontierRequest {
    pub specification: crate::UnplannedSpecification,
    pub grid: Grid,
}

impl FrontierRequest {
    /// Parses strictly: unknown members are refused, and `points`, when present, must be an
    /// integer from 2 to [`MAX_POINTS`] (`null` too is refused: it is what JavaScript's
    /// `JSON.stringify` makes of NaN).
    pub fn from_json(text: &str) -> Result<Self, InputError> {
        let mut members: serde_json::Map<String, serde_json::Value> = crate::input::from_json(text)?;
        let specification = members.remove("specification").ok_or_else(|| {
            InputError::new("specification", "is required (the body of POST /v1/gain-tables)")
        })?;
        let grid = match members.remove("points") {
            None => Grid::default(),
            Some(value) => Grid::new(points(&value)?)?,
        };
        if let Some(unknown) = members.keys().next() {
            return Err(InputError::new(unknown.as_str(), "unknown member (expected specification, points)"));
        }
        let specification = crate::UnplannedSpecification::from_json(&specification.to_string())
            .map_err(|e| e.within("specification"))?;
        specification.check().map_err(|e| e.within("specification"))?;
        Ok(Self { specification, grid })
    }
}

fn points(value: &serde_json::Value) -> Result<usize, InputError> {
    value.as_u64().and_then(|n| usize::try_from(n).ok()).ok_or_else(|| {
        InputError::new("points", format!("must be an integer from 2 to {MAX_POINTS} (got {value})"))
    })
}
