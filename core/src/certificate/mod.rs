//! The certificate: every LMI re-checked from the returned matrices, independently of the solver.
//!
//! Nothing here touches the LMI layer or Clarabel (only the refutation's tests solve, to have
//! dual points to check): each condition is formed again from the vertex matrices and the gains
//! with fixed-size f64 arithmetic and judged by its symmetric eigenvalues.
//! A family holds when its worst margin is at least [`CERTIFIED_MARGIN`]; margins are signed so
//! that positive is good (`-lambda_max` for a `< 0` condition, `lambda_min` for a `> 0` one).

pub(crate) mod exact;
pub(crate) mod guarantee;
pub(crate) mod refutation;

use crate::model::matrix::sym_eigenvalues;
use crate::model::polytope::{Polytope, RULES};
use nalgebra::{DMatrix, Matrix2x3, Matrix3};
use serde::{Deserialize, Serialize};

/// The margin every strict LMI is certified with: `Y <= -1e-6 I`, `X >= 1e-6 I`, and the same for
/// the non-strict ones of Lemma 2 (a stronger claim than the paper needs). The solver imposes twice
/// this, so that its residuals (about 1e-8 at default tolerances) cannot break the claim.
pub(crate) const CERTIFIED_MARGIN: f64 = 1e-6;

/// A margin meets the claim (NaN never does).
fn meets(margin: f64) -> bool {
    margin >= CERTIFIED_MARGIN
}

/// Tuan's weight 2/(r-1).
const W: f64 = 2.0 / (RULES as f64 - 1.0);

/// The worst margin of one family of LMIs and where it occurs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FamilyMargin {
    pub holds: bool,
    pub worst_margin: f64,
    /// The condition with the worst margin, e.g. `Y_3,11` or `rule 5`.
    pub worst_at: String,
    pub count: usize,
}

impl FamilyMargin {
    fn from_margins(items: impl IntoIterator<Item = (String, f64)>) -> Self {
        let mut worst = (String::new(), f64::INFINITY);
        let mut count = 0;
        for (label, m) in items {
            count += 1;
            if m < worst.1 || m.is_nan() {
                worst = (label, m);
            }
        }
        Self { holds: worst.1 >= CERTIFIED_MARGIN, worst_margin: worst.1, worst_at: worst.0, count }
    }
}

fn neg_margin(m: &Matrix3<f64>) -> f64 {
    -sym_eigenvalues(&DMatrix::from_column_slice(3, 3, m.as_slice()))[2]
}

fn pos_margin(m: &DMatrix<f64>) -> f64 {
    sym_eigenvalues(m)[0]
}

/// One eigenvalue `re + i im` of a closed-loop vertex matrix.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Eigenvalue {
    pub re: f64,
    pub im: f64,
}

/// Is the invariant ellipsoid {e' X^-1 e <= 1} inside the error box? Per axis `X_kk / b_k^2 <= 1`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EllipsoidInBox {
    pub holds: bool,
    /// `X_kk / b_k^2` for e_x, e_y, e_theta: the ellipsoid's half-width over the box's, squared.
    pub ratios: [f64; 3],
}

/// The certificate of PDC gains (Lemma 1 + Lemma 2).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ControllerCertificate {
    pub holds: bool,
    pub margin: f64,
    pub decay_rate: f64,
    pub sigma_squared: f64,
    pub x_positive: FamilyMargin,
    pub lemma1_diagonal: FamilyMargin,
    pub lemma1_pairs: FamilyMargin,
    pub lemma2_initial_error: FamilyMargin,
    pub lemma2_input: FamilyMargin,
    /// Rules whose Lemma 2 input block fails for this X.
    pub lemma2_violating_rules: Vec<usize>,
    /// Eigenvalues of A_i - B_i F_i, rule by rule.
    pub closed_loop_eigenvalues: Vec<[Eigenvalue; 3]>,
    pub max_closed_loop_real_part: f64,
    pub ellipsoid_in_box: EllipsoidInBox,
}

/// The certificate of TS observer gains (Lemma 3 with decay rate).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ObserverCertificate {
    pub holds: bool,
    pub margin: f64,
    pub decay_rate: f64,
    pub p_positive: FamilyMargin,
    pub lemma3_diagonal: FamilyMargin,
    pub lemma3_pairs: FamilyMargin,
    /// Eigenvalues of A_i - K_i, rule by rule.
    pub error_eigenvalues: Vec<[Eigenvalue; 3]>,
    pub max_error_real_part: f64,
}

/// What Lemma 1 and 2 are checked against.
#[derive(Clone, Debug)]
pub struct ControllerClaim<'a> {
    pub polytope: &'a Polytope,
    pub decay_rate: f64,
    pub sigma_squared: f64,
    pub initial_error: [f64; 3],
    pub error_box: [f64; 3],
}

/// The closed-loop vertex matrix of rule i under gain j: A_i - B_i F_j.
fn closed(p: &Polytope, f: &[Matrix2x3<f64>], i: usize, j: usize) -> Matrix3<f64> {
    p.vertices[i].a - p.vertices[i].b * f[j]
}

/// Y_ij = (A_i - B_i F_j) X + X (A_i - B_i F_j)' + gamma X, which is Lemma 1's Y_ij with M_j = F_j X.
fn lemma1_y(
    p: &Polytope,
    f: &[Matrix2x3<f64>],
    x: &Matrix3<f64>,
    gamma: f64,
    i: usize,
    j: usize,
) -> Matrix3<f64> {
    let g = closed(p, f, i, j) * x;
    g + g.transpose() + x * gamma
}

fn tuan_margins(y: impl Fn(usize, usize) -> Matrix3<f64>) -> (FamilyMargin, FamilyMargin) {
    let diagonal = FamilyMargin::from_margins(
        (0..RULES).map(|i| (format!("Y_{},{}", i + 1, i + 1), neg_margin(&y(i, i)))),
    );
    let pairs = FamilyMargin::from_margins((0..RULES).flat_map(|i| {
        let y = &y;
        (0..RULES)
            .filter(move |&j| j != i)
            .map(move |j| (format!("Y_{},{}", i + 1, j + 1), neg_margin(&(y(i, i) * W + y(i, j) + y(j, i)))))
    }));
    (diagonal, pairs)
}

fn eigenvalues(m: &Matrix3<f64>) -> [Eigenvalue; 3] {
    let ev = m.complex_eigenvalues();
    let mut out = [Eigenvalue { re: 0.0, im: 0.0 }; 3];
    for (o, e) in out.iter_mut().zip(ev.iter()) {
        *o = Eigenvalue { re: e.re, im: e.im };
    }
    out.sort_by(|a, b| b.re.total_cmp(&a.re).then(b.im.total_cmp(&a.im)));
    out
}

fn max_real(ev: &[[Eigenvalue; 3]]) -> f64 {
    ev.iter().flatten().map(|e| e.re).fold(f64::NEG_INFINITY, f64::max)
}

/// The largest real part of any eigenvalue of the matrices (e.g. every vertex's closed loop).
pub(crate) fn max_real_part(matrices: impl IntoIterator<Item = Matrix3<f64>>) -> f64 {
    let spectra: Vec<[Eigenvalue; 3]> = matrices.into_iter().map(|m| eigenvalues(&m)).collect();
    max_real(&spectra)
}

/// The 5x5 Lemma 2 input block [X, X F_i'; F_i X, sigma^2 I].
fn input_block(x: &Matrix3<f64>, f: &Matrix2x3<f64>, sigma2: f64) -> DMatrix<f64> {
    let m = f * x;
    let mut b = DMatrix::zeros(5, 5);
    b.view_mut((0, 0), (3, 3)).copy_from(x);
    b.view_mut((3, 0), (2, 3)).copy_from(&m);
    b.view_mut((0, 3), (3, 2)).copy_from(&m.transpose());
    b[(3, 3)] = sigma2;
    b[(4, 4)] = sigma2;
    b
}

/// Lemma 2's input-block margin of each rule, for this X.
pub(crate) fn input_block_margins(x: &Matrix3<f64>, f: &[Matrix2x3<f64>], sigma2: f64) -> Vec<f64> {
    f.iter().map(|fi| pos_margin(&input_block(x, fi, sigma2))).collect()
}

/// Re-checks Lemma 1 and 2 (and reports the ellipsoid-in-box condition) for gains `f` and `x`.
pub fn certify_controller(
    claim: &ControllerClaim,
    f: &[Matrix2x3<f64>],
    x: &Matrix3<f64>,
) -> ControllerCertificate {
    let p = claim.polytope;
    let x_positive = FamilyMargin::from_margins([(
        "X".to_string(),
        pos_margin(&DMatrix::from_column_slice(3, 3, x.as_slice())),
    )]);
    let (lemma1_diagonal, lemma1_pairs) = tuan_margins(|i, j| lemma1_y(p, f, x, claim.decay_rate, i, j));
    let e0 = claim.initial_error;
    let mut init = DMatrix::zeros(4, 4);
    init[(0, 0)] = 1.0;
    for k in 0..3 {
        init[(0, k + 1)] = e0[k];
        init[(k + 1, 0)] = e0[k];
    }
    init.view_mut((1, 1), (3, 3)).copy_from(x);
    let lemma2_initial_error = FamilyMargin::from_margins([("initial error".to_string(), pos_margin(&init))]);
    let input = input_block_margins(x, f, claim.sigma_squared);
    let lemma2_violating_rules = (0..RULES).filter(|&i| !meets(input[i])).map(|i| i + 1).collect();
    let lemma2_input =
        FamilyMargin::from_margins(input.iter().enumerate().map(|(i, &m)| (format!("rule {}", i + 1), m)));
    let closed_loop_eigenvalues: Vec<_> = (0..RULES).map(|i| eigenvalues(&closed(p, f, i, i))).collect();
    let ratios = [0, 1, 2].map(|k| x[(k, k)] / (claim.error_box[k] * claim.error_box[k]));
    let ellipsoid_in_box = EllipsoidInBox { holds: ratios.iter().all(|&r| r <= 1.0), ratios };
    let holds = [&x_positive, &lemma1_diagonal, &lemma1_pairs, &lemma2_initial_error, &lemma2_input]
        .iter()
        .all(|f| f.holds);
    ControllerCertificate {
        holds,
        margin: CERTIFIED_MARGIN,
        decay_rate: claim.decay_rate,
        sigma_squared: claim.sigma_squared,
        x_positive,
        lemma1_diagonal,
        lemma1_pairs,
        lemma2_initial_error,
        lemma2_input,
        lemma2_violating_rules,
        max_closed_loop_real_part: max_real(&closed_loop_eigenvalues),
        closed_loop_eigenvalues,
        ellipsoid_in_box,
    }
}

/// Lemma 1 alone (no input limit): used when certifying given gains.
pub(crate) fn lemma1_margins(
    p: &Polytope,
    f: &[Matrix2x3<f64>],
    x: &Matrix3<f64>,
    gamma: f64,
) -> (FamilyMargin, FamilyMargin) {
    tuan_margins(|i, j| lemma1_y(p, f, x, gamma, i, j))
}

/// Re-checks Lemma 3 with decay rate alpha: `(A_i - K_j)' P + P (A_i - K_j) + 2 alpha P < 0`.
pub fn certify_observer(
    p: &Polytope,
    k: &[Matrix3<f64>],
    pm: &Matrix3<f64>,
    alpha: f64,
) -> ObserverCertificate {
    let p_positive = FamilyMargin::from_margins([(
        "P".to_string(),
        pos_margin(&DMatrix::from_column_slice(3, 3, pm.as_slice())),
    )]);
    let y = |i: usize, j: usize| {
        let g = pm * (p.vertices[i].a - k[j]);
        g + g.transpose() + pm * (2.0 * alpha)
    };
    let (lemma3_diagonal, lemma3_pairs) = tuan_margins(y);
    let error_eigenvalues: Vec<_> = (0..RULES).map(|i| eigenvalues(&(p.vertices[i].a - k[i]))).collect();
    ObserverCertificate {
        holds: p_positive.holds && lemma3_diagonal.holds && lemma3_pairs.holds,
        margin: CERTIFIED_MARGIN,
        decay_rate: alpha,
        p_positive,
        lemma3_diagonal,
        lemma3_pairs,
        max_error_real_part: max_real(&error_eigenvalues),
        error_eigenvalues,
    }
}
