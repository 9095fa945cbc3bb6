//! A refutation as it is published and re-checked: what it proves, the conditions it is about,
//! its dual point and its exact bound (the module's doc says what each field means).

use super::conditions::Layout;
use crate::certificate::exact::MARGIN_DENOMINATOR;
use crate::model::polytope::PremiseBounds;
use serde::{Deserialize, Serialize};

/// What a refutation proves.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum RefutationKind {
    /// No gains certifiable at the margin exist with sigma^2 below `sigma_squared_lower_bound`.
    SigmaSquaredBound,
    /// The conditions have no solution at all (for Lemma 1 alone: at this decay rate, whatever
    /// the input limit).
    Infeasible,
}

/// The conditions a refutation is about (see the module's table).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct RefutedConditions {
    /// The premise bounds, as a table would publish them (w_r, v_r_sinc_e_theta, e_y, e_x); the
    /// check lowers `premises[1].lo` (mu_min) by a relative 2^-40 itself.
    pub premises: Vec<PremiseBounds>,
    pub decay_rate: f64,
    /// Lemma 2 (initial-error and input blocks, sigma^2 a variable) is imposed with this e(0);
    /// `null` for Lemma 1 alone.
    pub initial_error: Option<[f64; 3]>,
    /// `X_kk <= b_k^2` is imposed (no margin, as the exact proof of a table checks it), when present.
    pub ellipsoid_box: Option<[f64; 3]>,
    /// `f` of `X >= f I`, exactly: `1/1000000`, or `1` for Lemma 1 alone.
    pub x_floor: String,
}

/// The dual point, every entry an exact rational as text (`"-12345/1048576"`, or an integer),
/// each matrix as rows.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct DualPoint {
    /// 3x3, for `X - f I >= 0`.
    pub x_floor: Vec<Vec<String>>,
    /// 256 of 3x3: pair (i, j), rules numbered from 0, at index 16 i + j (i == j: the diagonal
    /// condition).
    pub lemma1: Vec<Vec<Vec<String>>>,
    /// 4x4, with Lemma 2.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub initial_error: Option<Vec<Vec<String>>>,
    /// 16 of 5x5, with Lemma 2 (empty without).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub input: Vec<Vec<Vec<String>>>,
    /// 3 scalars, with the box (empty without).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub ellipsoid_box: Vec<String>,
}

/// A proof that no certifiable gains exist (below a sigma^2, or at all), and the data to re-check it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct Refutation {
    pub kind: RefutationKind,
    /// One sentence: what is proven, e.g. "no gains certifiable at margin 1/1000000 exist below
    /// sigma^2 = 11.54".
    pub statement: String,
    /// The margin of every condition, exactly (`1/1000000`).
    pub margin: String,
    /// For `sigma_squared_bound`: the bound as an f64 at or below the exact one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sigma_squared_lower_bound: Option<f64>,
    /// `-sum_k <C_k, Z_k>`, exactly (`"n/d"`).
    pub bound: String,
    /// How it is checked, in one paragraph.
    pub method: String,
    pub conditions: RefutedConditions,
    pub dual: DualPoint,
}

/// The exact margin, as text.
pub(crate) fn margin_text() -> String {
    format!("1/{}", MARGIN_DENOMINATOR)
}

impl RefutedConditions {
    /// The conditions of a problem: Lemma 1 at `decay_rate` on the polytope of `premises`, Lemma 2
    /// from `initial_error` when given, the ellipsoid in `ellipsoid_box` when given; the X floor
    /// is the margin, or 1 for Lemma 1 alone (as `ControllerProblem::build` imposes it).
    pub fn new(
        premises: &[PremiseBounds],
        decay_rate: f64,
        initial_error: Option<[f64; 3]>,
        ellipsoid_box: Option<[f64; 3]>,
    ) -> Self {
        let mut c = Self {
            premises: premises.to_vec(),
            decay_rate,
            initial_error,
            ellipsoid_box,
            x_floor: String::new(),
        };
        c.x_floor = c.expected_x_floor();
        c
    }

    pub(super) fn expected_x_floor(&self) -> String {
        if self.initial_error.is_some() || self.ellipsoid_box.is_some() {
            margin_text()
        } else {
            "1".into()
        }
    }

    pub(super) fn layout(&self) -> Layout {
        Layout { lemma2: self.initial_error.is_some(), boxed: self.ellipsoid_box.is_some() }
    }
}
