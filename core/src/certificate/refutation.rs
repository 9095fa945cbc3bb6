//! The exact refutation: a dual point of the Lemma 1 + 2 conditions, in rational arithmetic, that
//! proves no gains are certifiable below a sigma^2 (or at all), and can be re-checked by anyone.
//!
//! **Which conditions.** The LMIs the certificate checks, at its margin `m = 1/1000000`, over the
//! polytope the exact certificate proves on (`exact.rs`: the published premise bounds, mu_min
//! lowered by a relative 2^-40). Lowering mu_min is the direction that keeps a refutation sound
//! *for this service*: every table it publishes is proven on that box, so a refutation of that
//! box's LMIs says that no table for the request can pass the exact proof. With
//! `A_i = [[0, w, 0], [-w, 0, mu], [0, 0, 0]]`, `B_i = [[-1, e_y], [0, -e_x], [0, -1]]` at vertex
//! i (rule order, premise p's upper bound where bit p of i - 1 is set, b1 most significant),
//! `Y_ij = A_i X + X A_i' - B_i M_j - M_j' B_i' + gamma X` and Tuan's weight `w = 2/15`:
//!
//! | block | condition (each `>= 0`) | size |
//! |---|---|---|
//! | `x_floor` | `X - f I` (`f = m`, or `f = 1` for Lemma 1 alone, which is homogeneous) | 3 |
//! | `lemma1[16 i + j]` | `-N_ij - m I`, `N_ii = Y_ii`, `N_ij = w Y_ii + Y_ij + Y_ji` | 3 |
//! | `initial_error` | `[1 e0'; e0 X] - m I` (with Lemma 2) | 4 |
//! | `input[i]` | `[X M_i'; M_i sigma^2 I] - m I` (with Lemma 2) | 5 |
//! | `ellipsoid_box[k]` | `b_k^2 - m - X_kk` (when the box is imposed) | 1 |
//!
//! Variables: X (symmetric 3x3), M_1..M_16 (2x3), sigma^2 (with Lemma 2).
//!
//! **What a dual point proves.** Write each condition as `G_k(x) = C_k + sum_v x_v F_kv >= 0`.
//! Rational `Z_k >= 0` (checked exactly, LDL^T) with `sum_k <F_kv, Z_k> = q_v` for every
//! variable v (checked exactly) give, for every x meeting every condition,
//! `q'x = sum_k <G_k(x) - C_k, Z_k> >= -sum_k <C_k, Z_k> =: bound` (weak duality).
//! - `sigma_squared_bound`: q = e_(sigma^2) (the sigma^2 equation is `sum_i tr Z22_i = 1`, Z22
//!   the lower-right 2x2 of `input[i]`; every X and M equation is 0): sigma^2 >= bound for every
//!   certifiable point, so no gains certifiable at margin m exist below `bound`.
//! - `infeasible`: q = 0 and `bound > 0`: `0 >= bound > 0` for any point, so none exists.
//!
//! **How it is made.** The solver's dual point (f64, in svec order) is corrected in f64 onto the
//! equations (least squares), blocks that lost definiteness are shifted, then it is read as exact
//! rationals and the last rounding residue is absorbed exactly; the result is checked by
//! [`recheck`], the same function a client calls. Nothing of the solver is trusted: a point that
//! fails the check refutes nothing.

use crate::polytope::PremiseBounds;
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
    /// `X_kk <= b_k^2 - m` is imposed, when present.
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
    format!("1/{}", super::exact::MARGIN_DENOMINATOR)
}

/// Makes a refutation from a solver's dual point `z` (svec order, blocks in the order of the
/// module's table, as `ControllerProblem::build` lays them out for the full encoding) of the
/// problem `conditions` describes, minimising sigma^2 when `kind` is `SigmaSquaredBound`
/// (`z` from an optimum), a certificate of infeasibility when `Infeasible` (`z` the solver's ray).
/// `Err` names why no proof came of it; the result has passed [`recheck`].
pub(crate) fn refute(
    kind: RefutationKind,
    conditions: RefutedConditions,
    z: &[f64],
) -> Result<Refutation, String> {
    let _ = (kind, conditions, z);
    Err("the exact refutation is not built yet".into())
}

/// Re-checks a refutation exactly: every block positive semidefinite, every dual equation, the
/// bound recomputed (and, for `sigma_squared_bound`, at least the stated f64 bound; for
/// `infeasible`, positive). Returns the exact bound as text; `Err` names the first failure.
pub fn recheck(refutation: &Refutation) -> Result<String, String> {
    let _ = refutation;
    Err("the exact refutation check is not built yet".into())
}
