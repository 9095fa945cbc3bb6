//! The exact certificate: the table's published numbers, read as exact rationals, proven to
//! satisfy every LMI of Lemmas 1-3 with the margin 1/1000000, with no rounding anywhere.
//!
//! **Which numbers.** A robot parses the decimals of the signed JSON table into f64 and computes
//! with those. serde_json writes every f64 in shortest round-trip form, so each decimal parses
//! back to exactly the f64 that was published: proving those f64 values is proving the table as
//! published (a decimal names its f64 uniquely). Every finite f64 is a dyadic rational
//! `m 2^e`; [`BigRational::from_float`] converts it without rounding, which is checked (the
//! rational converts back to the same f64 and its denominator is a power of two). What is proven is
//! the f64 values, not the real numbers the decimals spell (the f64 of `0.1` is not 1/10).
//!
//! **Which polytope.** The vertices come from the table's published premise bounds
//! (`membership.premises`: w_r, v_r_sinc_e_theta, e_y, e_x). Three of the lower bounds and all
//! upper bounds are exact copies of specification numbers (`-w_max`, `v_max`, `-y`, `-x`, ...,
//! negation is exact), so they are used as published. `mu_min = v_min sinc(theta bound)` goes
//! through `sin`, a division and a product: its f64 may exceed the real value by a few ulps
//! (libm's `sin` is within 1 ulp, the division and the product add half an ulp each, 2^-52
//! relative per ulp, so the relative error is below 2^-50). The proof lowers it by a relative
//! 2^-40 ([`MU_MIN_ROUNDING_BITS`]), a thousand times that error, so the proven box contains both
//! the true premise range and the published box. Tuan's conditions with margin m at the 16
//! vertices of a box give `sum_ij h_i h_j Y_ij <= -(m / (2 + w)) I` for all convex weights h
//! (Tuan's theorem applied to `Y_ij + m/(2 + w) I`), i.e. on the whole box, hence on the true
//! range inside it: the proof is for the PDC law with sector memberships on the proven box, the
//! exact TS representation of Eq. 4 there. (A robot grading n2 on the published bound
//! differs from that law by less than 2^-40 mu_min / (mu_max - mu_min) in one grade, as it differs
//! from it by the f64 rounding of its own membership arithmetic; no certificate of published
//! numbers covers a robot's rounding.)
//!
//! **Which conditions.** Exactly those of [`super`] (`core/src/certificate/mod.rs`), whose margins
//! are judged in f64: `sym(M) - m I` is proven positive definite (strict, so `>= m` holds) for
//! X > 0, Lemma 1 (`Y_ij = (A_i - B_i F_j) X + X (A_i - B_i F_j)' + gamma X`, the 16 `-Y_ii` and
//! the 240 ordered pairs `-(w Y_ii + Y_ij + Y_ji)` with Tuan's weight `w = 2/15` exactly), Lemma 2
//! (the 4x4 initial-error block `[1 e0'; e0 X]` and the 16 5x5 input blocks
//! `[X (F_i X)'; F_i X sigma^2 I]`), P > 0 and Lemma 3 (`Y_ij = P (A_i - K_j) + (P (A_i - K_j))' +
//! 2 alpha P`, 256). X and P must be exactly symmetric (the Lyapunov argument needs it; the
//! solver's are, entry for entry), and `X_kk <= b_k^2` when the ellipsoid in the box is claimed.
//! The specification's numbers (gamma, sigma^2, e(0), alpha, the box) are their f64 values.
//!
//! **How.** Every input is `N / 2^K` for one common K. Each condition, multiplied by a positive
//! integer (`2 * 10^6 * 2^(kK)`, times 15 for the pairs), becomes an integer matrix with the same
//! definiteness, tested by fraction-free LDL^T (Bareiss elimination): its pivots are the leading
//! principal minors `D_k`, LDL^T's `d_k = D_k / D_(k-1)`, and the matrix is positive definite
//! exactly when every pivot is positive (Sylvester). Big integers never round, so the verdict is
//! exact; [`ldl_positive_definite`] is the same test over [`BigRational`], the reference the tests
//! hold the integer one to.

use crate::model::gains::{ControllerGains, ObserverGains};
use crate::model::matrix::Rows;
use crate::model::polytope::{PremiseBounds, RULES};
use crate::spec::specification::ValidSpec;
use num_bigint::BigInt;
use num_rational::BigRational;
use num_traits::float::FloatCore;
use num_traits::{One, Signed, Zero};
use serde::{Deserialize, Serialize};

/// The margin every condition is proven with is `1 / MARGIN_DENOMINATOR` (= CERTIFIED_MARGIN).
pub(crate) const MARGIN_DENOMINATOR: u32 = 1_000_000;

/// The proof lowers mu_min by `mu_min * 2^-MU_MIN_ROUNDING_BITS` (outward: the box only grows).
pub(crate) const MU_MIN_ROUNDING_BITS: u32 = 40;

/// Tuan's weight 2/(r-1) is `TUAN_NUMERATOR / TUAN_DENOMINATOR` exactly.
const TUAN_NUMERATOR: u32 = 2;
const TUAN_DENOMINATOR: u32 = RULES as u32 - 1;

pub(crate) const EXACT_METHOD: &str = "the f64 values of the published decimals (shortest round-trip form, so each decimal is exactly its f64) read as exact dyadic rationals; the polytope from the published premise bounds with mu_min lowered by a relative 2^-40 (its f64 carries sin's rounding, a few ulps); X > 0, Lemma 1 (16 + 240 with weight 2/15), Lemma 2 (initial error, 16 input blocks), P > 0 and Lemma 3 (256) each proven sym(M) - (1/1000000) I positive definite by fraction-free LDL^T (Bareiss) on the matrix scaled to integers, X and P exactly symmetric, X_kk <= b_k^2 when the ellipsoid in the box is claimed";

/// The result of the exact proof.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ExactCertificate {
    pub holds: bool,
    pub method: String,
    /// The margin every condition is proven with, as an exact fraction.
    pub margin: String,
    /// How many conditions were proven or refuted.
    pub checked: usize,
    /// The conditions that do not hold, e.g. `lemma1 pair Y_3,11` (empty when `holds`).
    pub failed: Vec<String>,
}

impl Default for ExactCertificate {
    /// A table made before the exact certificate existed: nothing proven.
    fn default() -> Self {
        Self {
            holds: false,
            method: "not computed".into(),
            margin: margin_text(),
            checked: 0,
            failed: vec!["not computed".into()],
        }
    }
}

fn margin_text() -> String {
    format!("1/{MARGIN_DENOMINATOR}")
}

/// The published numbers the exact proof is about.
#[derive(Clone, Copy, Debug)]
pub struct ExactClaim<'a> {
    /// The table's `membership.premises`, in the order w_r, v_r_sinc_e_theta, e_y, e_x.
    pub premises: &'a [PremiseBounds],
    /// F_i, 16 of 2x3 row-major.
    pub controller_gains: &'a [Rows],
    pub lyapunov_x: &'a Rows,
    /// K_i, 16 of 3x3 row-major.
    pub observer_gains: &'a [Rows],
    pub lyapunov_p: &'a Rows,
    pub decay_rate: f64,
    pub sigma_squared: f64,
    pub initial_error: [f64; 3],
    pub observer_decay_rate: f64,
    /// The error box when the ellipsoid in it is claimed (`require_ellipsoid_in_box`).
    pub ellipsoid_box: Option<[f64; 3]>,
}

impl<'a> ExactClaim<'a> {
    /// What the exact certificate proves for the published gains of `spec`, over the published
    /// premise bounds: the claim a synthesis makes and a robot checks again.
    pub fn new(
        spec: &ValidSpec,
        premises: &'a [PremiseBounds],
        controller: &'a ControllerGains,
        observer: &'a ObserverGains,
    ) -> Self {
        Self {
            premises,
            controller_gains: &controller.gains,
            lyapunov_x: &controller.lyapunov_x,
            observer_gains: &observer.gains,
            lyapunov_p: &observer.lyapunov_p,
            decay_rate: spec.decay_rate,
            sigma_squared: spec.input_limit.sigma_squared,
            initial_error: spec.input_limit.initial_error,
            observer_decay_rate: spec.observer.decay_rate,
            ellipsoid_box: spec.require_ellipsoid_in_box.then(|| spec.error_box.bounds()),
        }
    }
}

/// The premise names, in the order the vertex matrices read them.
const PREMISES: [&str; 4] = ["w_r", "v_r_sinc_e_theta", "e_y", "e_x"];

type Mat = Vec<Vec<BigInt>>;

fn zeros(r: usize, c: usize) -> Mat {
    vec![vec![BigInt::zero(); c]; r]
}

fn mul(a: &Mat, b: &Mat) -> Mat {
    let mut out = zeros(a.len(), b[0].len());
    for (i, row) in out.iter_mut().enumerate() {
        for (j, o) in row.iter_mut().enumerate() {
            for (k, bk) in b.iter().enumerate() {
                if !a[i][k].is_zero() && !bk[j].is_zero() {
                    *o += &a[i][k] * &bk[j];
                }
            }
        }
    }
    out
}

fn transpose(a: &Mat) -> Mat {
    (0..a[0].len()).map(|j| a.iter().map(|r| r[j].clone()).collect()).collect()
}

fn scaled(a: &Mat, s: &BigInt) -> Mat {
    a.iter().map(|r| r.iter().map(|x| x * s).collect()).collect()
}

/// Positive definiteness of a symmetric integer matrix by fraction-free LDL^T (Bareiss): the
/// k-th pivot is the k-th leading principal minor, every division is exact.
pub(crate) fn integer_positive_definite(mut m: Mat) -> bool {
    let n = m.len();
    let mut previous = BigInt::one();
    for k in 0..n {
        if !m[k][k].is_positive() {
            return false;
        }
        let (head, tail) = m.split_at_mut(k + 1);
        let pivot_row = &head[k];
        for (offset, row) in tail.iter_mut().enumerate() {
            let i = k + 1 + offset;
            // The updated matrix stays symmetric: only its upper triangle is computed and read.
            for j in i..n {
                let numerator = &row[j] * &pivot_row[k] - &pivot_row[i] * &pivot_row[j];
                debug_assert!((&numerator % &previous).is_zero(), "Bareiss divisions are exact");
                row[j] = numerator / &previous;
            }
        }
        previous = m[k][k].clone();
    }
    true
}

/// Positive definiteness of a symmetric rational matrix by LDL^T (Cholesky without square
/// roots): `d_j = s_jj - sum_k l_jk^2 d_k > 0` for every j. Only the lower triangle is read.
pub fn ldl_positive_definite(s: &[Vec<BigRational>]) -> bool {
    let n = s.len();
    let mut l = vec![vec![BigRational::zero(); n]; n];
    let mut d = vec![BigRational::zero(); n];
    for j in 0..n {
        let mut dj = s[j][j].clone();
        for k in 0..j {
            dj -= &l[j][k] * &l[j][k] * &d[k];
        }
        if !dj.is_positive() {
            return false;
        }
        for i in j + 1..n {
            let mut v = s[i][j].clone();
            for k in 0..j {
                v -= &l[i][k] * &l[j][k] * &d[k];
            }
            l[i][j] = v / &dj;
        }
        d[j] = dj;
    }
    true
}

/// Collects the conditions, proven or not.
struct Proof {
    margin: BigInt,
    checked: usize,
    failed: Vec<String>,
}

impl Proof {
    fn record(&mut self, name: impl FnOnce() -> String, holds: bool) {
        self.checked += 1;
        if !holds {
            self.failed.push(name());
        }
    }

    /// `sym(N / c) - m I` positive definite, with `m = 1 / MARGIN_DENOMINATOR`: times
    /// `2 c MARGIN_DENOMINATOR`, `MARGIN_DENOMINATOR (N + N') - 2 c I`.
    fn at_least_margin(&mut self, name: impl FnOnce() -> String, n: &Mat, c: &BigInt) {
        let two_c = c * 2;
        let s: Mat = (0..n.len())
            .map(|i| {
                (0..n.len())
                    .map(|j| {
                        let v = (&n[i][j] + &n[j][i]) * &self.margin;
                        if i == j {
                            v - &two_c
                        } else {
                            v
                        }
                    })
                    .collect()
            })
            .collect();
        self.record(name, integer_positive_definite(s));
    }
}

/// Every input number as an integer over one common denominator 2^K.
struct Scale {
    k: u64,
}

/// An f64 as an exact dyadic rational `numerator / 2^k`, checked exact: `(numerator, k)`.
/// IEEE 754 decoding gives `v = sign mantissa 2^exponent` exactly (what [`BigRational::from_float`]
/// does, without its gcd); the check multiplies back in f64, where powers of two scale exactly.
pub(crate) fn dyadic(v: f64) -> Option<(BigInt, u64)> {
    if !v.is_finite() {
        return None;
    }
    if v == 0.0 {
        return Some((BigInt::zero(), 0));
    }
    let (mut mantissa, mut exponent, sign) = FloatCore::integer_decode(v);
    let zeros = mantissa.trailing_zeros();
    mantissa >>= zeros;
    exponent += zeros as i16;
    let (numerator, k) = if exponent >= 0 {
        (BigInt::from(mantissa) << exponent.unsigned_abs(), 0)
    } else {
        (BigInt::from(mantissa), u64::from(exponent.unsigned_abs()))
    };
    // mantissa < 2^53 is an f64; times 2^exponent in steps that stay in range gives v back.
    let mut back = mantissa as f64;
    let mut e = i32::from(exponent);
    while e != 0 {
        let step = e.clamp(-1000, 1000);
        back *= 2f64.powi(step);
        e -= step;
    }
    (back == v.abs()).then(|| (numerator * sign, k))
}

/// The numbers of a claim as dyadic rationals, with names for the error messages.
struct Reader {
    values: Vec<(BigInt, u64)>,
    error: Option<String>,
}

impl Reader {
    fn number(&mut self, name: impl FnOnce() -> String, v: f64) -> usize {
        match dyadic(v) {
            Some(d) => self.values.push(d),
            None => {
                if self.error.is_none() {
                    self.error = Some(format!("{} = {v} is not a finite number", name()));
                }
                self.values.push((BigInt::zero(), 0));
            }
        }
        self.values.len() - 1
    }

    fn matrix(&mut self, name: &str, rows: &Rows, r: usize, c: usize) -> Option<Vec<Vec<usize>>> {
        if rows.len() != r || rows.iter().any(|row| row.len() != c) {
            self.error.get_or_insert_with(|| format!("{name} is not a {r}x{c} matrix"));
            return None;
        }
        Some(
            rows.iter()
                .enumerate()
                .map(|(i, row)| {
                    row.iter()
                        .enumerate()
                        .map(|(j, &v)| self.number(|| format!("{name}[{i}][{j}]"), v))
                        .collect()
                })
                .collect(),
        )
    }

    fn matrices(&mut self, name: &str, all: &[Rows], r: usize, c: usize) -> Option<Vec<Vec<Vec<usize>>>> {
        if all.len() != RULES {
            self.error.get_or_insert_with(|| format!("{name} must hold {RULES} matrices"));
            return None;
        }
        all.iter().enumerate().map(|(i, m)| self.matrix(&format!("{name}[{i}]"), m, r, c)).collect()
    }
}

impl Scale {
    fn int(&self, v: &(BigInt, u64)) -> BigInt {
        &v.0 << (self.k - v.1)
    }
}

/// The claim's numbers as integers `N` with value `N / D`, `D = 2^K`.
struct Integers {
    d: BigInt,
    /// `D A_i`, `D B_i` per vertex.
    a: Vec<Mat>,
    b: Vec<Mat>,
    f: Vec<Mat>,
    x: Mat,
    k: Vec<Mat>,
    p: Mat,
    gamma: BigInt,
    sigma2: BigInt,
    e0: Vec<BigInt>,
    alpha: BigInt,
    ellipsoid_box: Option<Vec<BigInt>>,
}

/// Checks the premise names and reads their bounds into `rd`, mu_min lowered: the indices of
/// each premise's (lo, hi).
fn read_premises(rd: &mut Reader, premises: &[PremiseBounds]) -> Result<Vec<(usize, usize)>, String> {
    if premises.len() != 4 || premises.iter().zip(PREMISES).any(|(p, name)| p.name != name) {
        let names: Vec<&str> = premises.iter().map(|p| p.name.as_str()).collect();
        return Err(format!("premises: expected {PREMISES:?}, the table has {names:?}"));
    }
    let mut bounds = Vec::new();
    for (p, pb) in premises.iter().enumerate() {
        let lo = rd.number(|| format!("premises[{p}].lo"), pb.lo);
        let hi = rd.number(|| format!("premises[{p}].hi"), pb.hi);
        bounds.push((lo, hi));
    }
    // mu_min lowered by |mu_min| 2^-40: n 2^-e becomes n (2^40 - sign) 2^-(e + 40), exactly.
    let (mu_lo, _) = bounds[1];
    let (n, e) = rd.values[mu_lo].clone();
    let lowered = &n * ((BigInt::one() << MU_MIN_ROUNDING_BITS) - n.signum());
    rd.values[mu_lo] = (lowered, e + u64::from(MU_MIN_ROUNDING_BITS));
    Ok(bounds)
}

/// The premise bounds exactly as the proof reads them (w_r, v_r_sinc_e_theta, e_y, e_x; each
/// `(lo, hi)` as `(numerator, k)` with value `numerator / 2^k`), mu_min lowered by a relative
/// 2^-40: the polytope a refutation is about too.
pub(crate) fn proven_premises(premises: &[PremiseBounds]) -> Result<Vec<[(BigInt, u64); 2]>, String> {
    let mut rd = Reader { values: Vec::new(), error: None };
    let bounds = read_premises(&mut rd, premises)?;
    if let Some(e) = rd.error {
        return Err(e);
    }
    Ok(bounds.iter().map(|&(lo, hi)| [rd.values[lo].clone(), rd.values[hi].clone()]).collect())
}

fn read(claim: &ExactClaim) -> Result<Integers, String> {
    let mut rd = Reader { values: Vec::new(), error: None };
    let bounds = read_premises(&mut rd, claim.premises)?;
    let f = rd.matrices("controller.gains", claim.controller_gains, 2, 3);
    let x = rd.matrix("controller.lyapunov_x", claim.lyapunov_x, 3, 3);
    let k = rd.matrices("observer.gains", claim.observer_gains, 3, 3);
    let p = rd.matrix("observer.lyapunov_p", claim.lyapunov_p, 3, 3);
    let gamma = rd.number(|| "decay_rate".into(), claim.decay_rate);
    let sigma2 = rd.number(|| "input_limit.sigma_squared".into(), claim.sigma_squared);
    let e0: Vec<usize> =
        (0..3).map(|i| rd.number(|| format!("initial_error[{i}]"), claim.initial_error[i])).collect();
    let alpha = rd.number(|| "observer.decay_rate".into(), claim.observer_decay_rate);
    let ebox: Option<Vec<usize>> =
        claim.ellipsoid_box.map(|b| (0..3).map(|i| rd.number(|| format!("error_box[{i}]"), b[i])).collect());
    if let Some(e) = rd.error {
        return Err(e);
    }
    let (Some(f), Some(x), Some(k), Some(p)) = (f, x, k, p) else {
        return Err("matrices: wrong shapes".into());
    };
    let scale = Scale { k: rd.values.iter().map(|v| v.1).max().unwrap_or(0) };
    let int = |i: usize| scale.int(&rd.values[i]);
    let mat =
        |m: &Vec<Vec<usize>>| -> Mat { m.iter().map(|r| r.iter().map(|&i| int(i)).collect()).collect() };
    let d = BigInt::one() << scale.k;
    let (mut a, mut b) = (Vec::new(), Vec::new());
    for rule in 0..RULES {
        // Rule i = rule + 1: bit p (b1 most significant) takes the upper bound of premise p.
        let at = |p: usize| {
            let (lo, hi) = bounds[p];
            int(if rule & (8 >> p) != 0 { hi } else { lo })
        };
        let (w, mu, e_y, e_x) = (at(0), at(1), at(2), at(3));
        let z = BigInt::zero;
        // premise_a and model_b of polytope.rs, times D.
        a.push(vec![vec![z(), w.clone(), z()], vec![-w, z(), mu], vec![z(), z(), z()]]);
        b.push(vec![vec![-d.clone(), e_y], vec![z(), -e_x], vec![z(), -d.clone()]]);
    }
    Ok(Integers {
        a,
        b,
        f: f.iter().map(mat).collect(),
        x: mat(&x),
        k: k.iter().map(mat).collect(),
        p: mat(&p),
        gamma: int(gamma),
        sigma2: int(sigma2),
        e0: e0.into_iter().map(int).collect(),
        alpha: int(alpha),
        ellipsoid_box: ebox.map(|b| b.into_iter().map(int).collect()),
        d,
    })
}

/// The upper triangle (00, 01, 02, 11, 12, 22) of a symmetric 3x3 integer matrix.
pub(crate) type Sym3 = [BigInt; 6];
const UPPER: [(usize, usize); 6] = [(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)];

/// `k (h + h')` of a 3x3 `h`.
fn sym_sum(h: &Mat, k: &BigInt) -> Sym3 {
    UPPER.map(|(r, c)| (&h[r][c] + &h[c][r]) * k)
}

/// Positive definiteness of a symmetric 3x3 integer matrix by the same fraction-free elimination
/// as [`integer_positive_definite`], unrolled: the pivots `s00`, `s00 s11 - s01^2` and, for the
/// last, `s00` times the determinant (the exact division by `s00 > 0` does not change its sign).
pub(crate) fn sym3_positive_definite(s: &Sym3) -> bool {
    if !s[0].is_positive() {
        return false;
    }
    let m11 = &s[0] * &s[3] - &s[1] * &s[1];
    if !m11.is_positive() {
        return false;
    }
    let m12 = &s[0] * &s[4] - &s[1] * &s[2];
    let m22 = &s[0] * &s[5] - &s[2] * &s[2];
    (&m11 * &m22 - &m12 * &m12).is_positive()
}

/// Tuan's 16 + 240 conditions `-Y_ii - m I > 0` and `-(w Y_ii + Y_ij + Y_ji) - m I > 0`, given
/// `z[i][j] = 2 c MARGIN_DENOMINATOR sym(Y_ij)` (the upper triangle of `MARGIN_DENOMINATOR (N + N')`
/// for `Y_ij = N / c`): times `2 c MARGIN_DENOMINATOR` (and the pairs times 15), `-z_ii - 2c I` and
/// `-(2 z_ii + 15 z_ij + 15 z_ji) - 30 c I`.
fn prove_tuan(proof: &mut Proof, lemma: &str, z: &[Vec<Sym3>], c: &BigInt) {
    let (wn, wd) = (i64::from(TUAN_NUMERATOR), i64::from(TUAN_DENOMINATOR));
    let two_c = c * 2;
    let two_cw = &two_c * wd;
    let on_diagonal = |k: usize| UPPER[k].0 == UPPER[k].1;
    for (i, zi) in z.iter().enumerate() {
        let s: Sym3 = std::array::from_fn(|k| if on_diagonal(k) { -&zi[i][k] - &two_c } else { -&zi[i][k] });
        proof.record(|| format!("{lemma} diagonal Y_{},{}", i + 1, i + 1), sym3_positive_definite(&s));
    }
    // -(wn z_ii) - 2 c wd I per i, and -wd (z_ij + z_ji), shared by the pairs (i, j) and (j, i).
    let first: Vec<Sym3> = z
        .iter()
        .enumerate()
        .map(|(i, zi)| {
            std::array::from_fn(|k| {
                let v = -(&zi[i][k] * wn);
                if on_diagonal(k) {
                    v - &two_cw
                } else {
                    v
                }
            })
        })
        .collect();
    let mixed = |i: usize, j: usize| -> Sym3 { std::array::from_fn(|k| -((&z[i][j][k] + &z[j][i][k]) * wd)) };
    let mixed: Vec<Vec<Sym3>> = (0..RULES).map(|i| (0..i).map(|j| mixed(i, j)).collect()).collect();
    for (i, fi) in first.iter().enumerate() {
        for j in (0..RULES).filter(|&j| j != i) {
            let m = &mixed[i.max(j)][i.min(j)];
            let s: Sym3 = std::array::from_fn(|k| &fi[k] + &m[k]);
            proof.record(|| format!("{lemma} pair Y_{},{}", i + 1, j + 1), sym3_positive_definite(&s));
        }
    }
}

/// Proves (or refutes) every condition of the claim exactly.
pub fn prove_exact(claim: &ExactClaim) -> ExactCertificate {
    let mut proof = Proof { margin: BigInt::from(MARGIN_DENOMINATOR), checked: 0, failed: Vec::new() };
    match read(claim) {
        Ok(n) => prove_integers(&mut proof, &n),
        Err(e) => proof.record(|| e, false),
    }
    ExactCertificate {
        holds: proof.failed.is_empty(),
        method: EXACT_METHOD.into(),
        margin: margin_text(),
        checked: proof.checked,
        failed: proof.failed,
    }
}

fn prove_integers(proof: &mut Proof, n: &Integers) {
    let d = &n.d;
    let d2 = d * d;
    let d3 = &d2 * d;
    let md = &proof.margin.clone();
    // Controller: X symmetric, X > 0 (X = x / D).
    proof.record(|| "X symmetric".into(), n.x == transpose(&n.x));
    proof.at_least_margin(|| "X > 0".into(), &n.x, d);
    // Lemma 1, times D^3: Y_ij = H + H' + D gamma X with H = D (A_i X) - B_i (F_j X), hats dropped
    // (D^2 G X = (D A_i - B_i F_j) X over D^3). Only sym(Y) is tested: z_ij = MD (Y_ij + Y_ij')
    // = U_i - V_ij with U_i = 2 MD sym2(D A_i X) + MD D gamma sym2(X), V_ij = 2 MD sym2(B_i F_j X)
    // and sym2(H) = H + H'. B_i depends on the rule's last two bits only (its e_y and e_x).
    let two_md = md * 2;
    let gamma_x = sym_sum(&n.x, &(d * &n.gamma * md));
    let u: Vec<Sym3> =
        n.a.iter()
            .map(|a| {
                let h = sym_sum(&mul(a, &n.x), &(d * &two_md));
                std::array::from_fn(|k| &h[k] + &gamma_x[k])
            })
            .collect();
    let fx: Vec<Mat> = n.f.iter().map(|f| mul(f, &n.x)).collect();
    let v: Vec<Vec<Sym3>> =
        (0..4).map(|bits| fx.iter().map(|fx| sym_sum(&mul(&n.b[bits], fx), &two_md)).collect()).collect();
    let z: Vec<Vec<Sym3>> = (0..RULES)
        .map(|i| (0..RULES).map(|j| std::array::from_fn(|k| &u[i][k] - &v[i & 3][j][k])).collect())
        .collect();
    prove_tuan(proof, "lemma1", &z, &d3);
    // Lemma 2, initial error: [1 e0'; e0 X] = [D, e0'; e0, X] / D.
    let mut init = zeros(4, 4);
    init[0][0] = d.clone();
    for r in 0..3 {
        init[0][r + 1] = n.e0[r].clone();
        init[r + 1][0] = n.e0[r].clone();
        init[r + 1][1..].clone_from_slice(&n.x[r]);
    }
    proof.at_least_margin(|| "lemma2 initial error".into(), &init, d);
    // Lemma 2, input blocks: [X (F X)'; F X sigma^2 I] = [D X, (F X)'; F X, D sigma^2 I] / D^2.
    let dx = scaled(&n.x, d);
    let ds2 = d * &n.sigma2;
    for (i, fx) in fx.iter().enumerate() {
        let mut block = zeros(5, 5);
        for r in 0..3 {
            block[r][..3].clone_from_slice(&dx[r]);
            for c in 0..2 {
                block[r][3 + c] = fx[c][r].clone();
                block[3 + c][r] = fx[c][r].clone();
            }
        }
        block[3][3] = ds2.clone();
        block[4][4] = ds2.clone();
        proof.at_least_margin(|| format!("lemma2 input rule {}", i + 1), &block, &d2);
    }
    // The invariant ellipsoid inside the box: X_kk / D <= b_k^2 / D^2, i.e. D X_kk <= b_k^2.
    if let Some(b) = &n.ellipsoid_box {
        for (k, axis) in ["e_x", "e_y", "e_theta"].iter().enumerate() {
            proof.record(|| format!("ellipsoid in box {axis}"), d * &n.x[k][k] <= &b[k] * &b[k]);
        }
    }
    // Observer: P symmetric, P > 0, Lemma 3 times D^2: Y_ij = H + H' + 2 alpha P with
    // H = P A_i - P K_j.
    proof.record(|| "P symmetric".into(), n.p == transpose(&n.p));
    proof.at_least_margin(|| "P > 0".into(), &n.p, d);
    // z_ij = MD (Y_ij + Y_ij') = 2 MD sym2(P A_i) + 2 MD alpha sym2(P) - 2 MD sym2(P K_j).
    let alpha_p = sym_sum(&n.p, &(&n.alpha * &two_md));
    let u: Vec<Sym3> =
        n.a.iter()
            .map(|a| {
                let h = sym_sum(&mul(&n.p, a), &two_md);
                std::array::from_fn(|k| &h[k] + &alpha_p[k])
            })
            .collect();
    let v: Vec<Sym3> = n.k.iter().map(|k| sym_sum(&mul(&n.p, k), &two_md)).collect();
    let z: Vec<Vec<Sym3>> = (0..RULES)
        .map(|i| (0..RULES).map(|j| std::array::from_fn(|k| &u[i][k] - &v[j][k])).collect())
        .collect();
    prove_tuan(proof, "lemma3", &z, &d2);
}

/// Test support: a table nudged to just below the margin, shared with the verifier's tests and,
/// through [`crate::stages`], the root crate's test of the Python client (`tests/cli/offline_python.rs`).
#[doc(hidden)]
pub(crate) mod nudge {
    use super::*;
    use crate::certificate::{input_block, lemma1_y, neg_margin, pos_margin, W};
    use crate::model::gains::{ControllerGains, ObserverGains, PolytopeReport};
    use crate::model::polytope::Polytope;
    use crate::spec::specification::ValidSpec;
    use nalgebra::{Matrix2x3, Matrix3};

    /// The table's matrices, nudged.
    pub struct Nudged {
        pub controller: ControllerGains,
        pub observer: ObserverGains,
        /// The last f64 of the entry at which the proof still holds, and the first at which it fails.
        pub holds_at: f64,
        pub fails_at: f64,
        /// The entry moved, e.g. `controller.gains[10][1][2]`.
        pub entry: String,
        /// The LMI aimed at (the f64 certificate's worst among those that involve a gain).
        pub target: String,
        at: (bool, usize, usize, usize),
        /// Its f64 margin (eigenvalue) at `fails_at`.
        pub f64_margin: f64,
    }

    impl Nudged {
        /// The matrices with the moved entry set to `v` instead.
        pub fn with(&self, v: f64) -> (ControllerGains, ObserverGains) {
            let (mut c, mut o) = (self.controller.clone(), self.observer.clone());
            *entry(&mut c, &mut o, self.at) = v;
            (c, o)
        }
    }

    #[derive(Clone, Copy)]
    enum Lmi {
        Lemma1Diagonal(usize),
        Lemma1Pair(usize, usize),
        Lemma2Input(usize),
        Lemma3Diagonal(usize),
        Lemma3Pair(usize, usize),
    }

    impl Lmi {
        fn name(self) -> String {
            match self {
                Lmi::Lemma1Diagonal(i) => format!("lemma1 diagonal Y_{},{}", i + 1, i + 1),
                Lmi::Lemma1Pair(i, j) => format!("lemma1 pair Y_{},{}", i + 1, j + 1),
                Lmi::Lemma2Input(i) => format!("lemma2 input rule {}", i + 1),
                Lmi::Lemma3Diagonal(i) => format!("lemma3 diagonal Y_{},{}", i + 1, i + 1),
                Lmi::Lemma3Pair(i, j) => format!("lemma3 pair Y_{},{}", i + 1, j + 1),
            }
        }

        /// The gains it involves: (observer?, rule).
        fn gains(self) -> Vec<(bool, usize)> {
            match self {
                Lmi::Lemma1Diagonal(i) | Lmi::Lemma2Input(i) => vec![(false, i)],
                Lmi::Lemma1Pair(i, j) => vec![(false, i), (false, j)],
                Lmi::Lemma3Diagonal(i) => vec![(true, i)],
                Lmi::Lemma3Pair(i, j) => vec![(true, i), (true, j)],
            }
        }

        /// Its margin in f64, as the f64 certificate computes it.
        fn margin(self, p: &Polytope, spec: &ValidSpec, c: &ControllerGains, o: &ObserverGains) -> f64 {
            let f: Vec<Matrix2x3<f64>> = c.gains.iter().map(|g| Matrix2x3::from_fn(|r, k| g[r][k])).collect();
            let x = Matrix3::from_fn(|r, k| c.lyapunov_x[r][k]);
            let kk: Vec<Matrix3<f64>> = o.gains.iter().map(|g| Matrix3::from_fn(|r, k| g[r][k])).collect();
            let pm = Matrix3::from_fn(|r, k| o.lyapunov_p[r][k]);
            let y1 = |i, j| lemma1_y(p, &f, &x, spec.decay_rate, i, j);
            let y3 = |i: usize, j: usize| {
                let g = pm * (p.vertices[i].a - kk[j]);
                g + g.transpose() + pm * (2.0 * spec.observer.decay_rate)
            };
            match self {
                Lmi::Lemma1Diagonal(i) => neg_margin(&y1(i, i)),
                Lmi::Lemma1Pair(i, j) => neg_margin(&(y1(i, i) * W + y1(i, j) + y1(j, i))),
                Lmi::Lemma2Input(i) => pos_margin(&input_block(&x, &f[i], spec.input_limit.sigma_squared)),
                Lmi::Lemma3Diagonal(i) => neg_margin(&y3(i, i)),
                Lmi::Lemma3Pair(i, j) => neg_margin(&(y3(i, i) * W + y3(i, j) + y3(j, i))),
            }
        }
    }

    fn parse(label: &str) -> Vec<usize> {
        label
            .split(|ch: char| !ch.is_ascii_digit())
            .filter(|t| !t.is_empty())
            .map(|t| t.parse::<usize>().unwrap() - 1)
            .collect()
    }

    fn entry<'a>(
        c: &'a mut ControllerGains,
        o: &'a mut ObserverGains,
        at: (bool, usize, usize, usize),
    ) -> &'a mut f64 {
        let (observer, g, r, k) = at;
        if observer {
            &mut o.gains[g][r][k]
        } else {
            &mut c.gains[g][r][k]
        }
    }

    /// Finds the f64 certificate's worst LMI among those that involve a gain, moves the gain
    /// entry to which its margin is most sensitive, in the direction that lowers it, and bisects
    /// over f64 values (the proof holds on an interval of them: each LMI is affine in one entry,
    /// its smallest eigenvalue concave) to the first value at which the exact proof fails.
    pub fn nudge_below_margin(
        spec: &ValidSpec,
        report: &PolytopeReport,
        controller: &ControllerGains,
        observer: &ObserverGains,
    ) -> Nudged {
        let p = Polytope::from_spec(spec);
        assert_eq!(report.premises, p.premises.to_vec(), "the table's premises are its specification's");
        let cert = crate::certificate::certify_controller(
            &crate::certificate::ControllerClaim {
                polytope: &p,
                decay_rate: spec.decay_rate,
                sigma_squared: spec.input_limit.sigma_squared,
                initial_error: spec.input_limit.initial_error,
                error_box: spec.error_box.bounds(),
            },
            &controller.gains.iter().map(|g| Matrix2x3::from_fn(|r, k| g[r][k])).collect::<Vec<_>>(),
            &Matrix3::from_fn(|r, k| controller.lyapunov_x[r][k]),
        );
        let ocert = crate::certificate::certify_observer(
            &p,
            &observer.gains.iter().map(|g| Matrix3::from_fn(|r, k| g[r][k])).collect::<Vec<_>>(),
            &Matrix3::from_fn(|r, k| observer.lyapunov_p[r][k]),
            spec.observer.decay_rate,
        );
        let families = [
            (&cert.lemma1_diagonal, 0),
            (&cert.lemma1_pairs, 1),
            (&cert.lemma2_input, 2),
            (&ocert.lemma3_diagonal, 3),
            (&ocert.lemma3_pairs, 4),
        ];
        let (worst, kind) =
            families.iter().min_by(|a, b| a.0.worst_margin.total_cmp(&b.0.worst_margin)).unwrap();
        let at = parse(&worst.worst_at);
        let lmi = match kind {
            0 => Lmi::Lemma1Diagonal(at[0]),
            1 => Lmi::Lemma1Pair(at[0], at[1]),
            2 => Lmi::Lemma2Input(at[0]),
            3 => Lmi::Lemma3Diagonal(at[0]),
            _ => Lmi::Lemma3Pair(at[0], at[1]),
        };
        let holds = |c: &ControllerGains, o: &ObserverGains| {
            prove_exact(&ExactClaim::new(spec, &report.premises, c, o))
        };
        assert!(holds(controller, observer).holds, "a certified table to start from");
        // The most sensitive entry, by central differences of the f64 margin.
        let (mut c, mut o) = (controller.clone(), observer.clone());
        let m0 = lmi.margin(&p, spec, &c, &o);
        let mut best = ((false, 0, 0, 0), 0.0);
        for (observer, g) in lmi.gains() {
            for r in 0..if observer { 3 } else { 2 } {
                for k in 0..3 {
                    let at = (observer, g, r, k);
                    let v = *entry(&mut c, &mut o, at);
                    let h = 1e-6 * v.abs().max(1e-3);
                    *entry(&mut c, &mut o, at) = v + h;
                    let up = lmi.margin(&p, spec, &c, &o);
                    *entry(&mut c, &mut o, at) = v - h;
                    let down = lmi.margin(&p, spec, &c, &o);
                    *entry(&mut c, &mut o, at) = v;
                    let slope = (up - down) / (2.0 * h);
                    if slope.abs() > f64::abs(best.1) {
                        best = (at, slope);
                    }
                }
            }
        }
        let (at, slope) = best;
        let start = *entry(&mut c, &mut o, at);
        let mut step = -2.0 * (m0 - CERTIFIED_MARGIN_F64) / slope;
        let fails = |c: &mut ControllerGains, o: &mut ObserverGains, v: f64| {
            *entry(c, o, at) = v;
            !holds(c, o).holds
        };
        let mut tries = 0;
        while !fails(&mut c, &mut o, start + step) {
            step *= 2.0;
            tries += 1;
            assert!(tries < 30, "the proof never fails along {at:?}");
        }
        let (mut good, mut bad) = (start, start + step);
        loop {
            let mid = good + (bad - good) / 2.0;
            if mid == good || mid == bad {
                break;
            }
            if fails(&mut c, &mut o, mid) {
                bad = mid;
            } else {
                good = mid;
            }
        }
        *entry(&mut c, &mut o, at) = bad;
        let (observer_gain, g, r, k) = at;
        Nudged {
            f64_margin: lmi.margin(&p, spec, &c, &o),
            controller: c,
            observer: o,
            holds_at: good,
            fails_at: bad,
            entry: format!("{}.gains[{g}][{r}][{k}]", if observer_gain { "observer" } else { "controller" }),
            target: lmi.name(),
            at,
        }
    }

    const CERTIFIED_MARGIN_F64: f64 = crate::certificate::CERTIFIED_MARGIN;
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::certificate::CERTIFIED_MARGIN;
    use crate::model::polytope::Polytope;
    use crate::spec::input::from_json;
    use crate::spec::specification::{Specification, ValidSpec};
    use crate::synthesis::{synthesize, Outcome, Synthesis};
    use std::sync::OnceLock;

    const PAPER: &str = include_str!("../../../fixtures/paper-feasible/request.json");

    fn paper_spec() -> ValidSpec {
        let spec: Specification = from_json(PAPER).unwrap();
        spec.validate().unwrap()
    }

    fn paper() -> &'static Synthesis {
        static SYNTHESIS: OnceLock<Synthesis> = OnceLock::new();
        SYNTHESIS.get_or_init(|| match synthesize(&paper_spec()) {
            Outcome::Certified(s) => *s,
            other => panic!("the paper's feasible case: {other:?}"),
        })
    }

    fn claim_of<'a>(spec: &ValidSpec, s: &'a Synthesis) -> ExactClaim<'a> {
        ExactClaim::new(spec, &s.polytope.premises, &s.controller, &s.observer)
    }

    fn r(v: f64) -> BigRational {
        BigRational::from_float(v).unwrap()
    }

    type RMat = Vec<Vec<BigRational>>;

    fn rmat(rows: &Rows) -> RMat {
        rows.iter().map(|row| row.iter().map(|&v| r(v)).collect()).collect()
    }

    fn rmul(a: &RMat, b: &RMat) -> RMat {
        (0..a.len())
            .map(|i| {
                (0..b[0].len())
                    .map(|j| (0..b.len()).fold(BigRational::zero(), |acc, k| acc + &a[i][k] * &b[k][j]))
                    .collect()
            })
            .collect()
    }

    fn rlin(terms: &[(BigRational, &RMat)]) -> RMat {
        let (n, m) = (terms[0].1.len(), terms[0].1[0].len());
        (0..n)
            .map(|i| {
                (0..m)
                    .map(|j| terms.iter().fold(BigRational::zero(), |acc, (s, t)| acc + s * &t[i][j]))
                    .collect()
            })
            .collect()
    }

    fn rt(a: &RMat) -> RMat {
        (0..a[0].len()).map(|j| a.iter().map(|row| row[j].clone()).collect()).collect()
    }

    /// `sym(M) - m I` positive definite, over the rationals.
    fn r_at_least(m: &RMat) -> bool {
        let margin = q(1, 1_000_000);
        let half = q(1, 2);
        let s: RMat = (0..m.len())
            .map(|i| {
                (0..m.len())
                    .map(|j| {
                        let v = (&m[i][j] + &m[j][i]) * &half;
                        if i == j {
                            v - &margin
                        } else {
                            v
                        }
                    })
                    .collect()
            })
            .collect();
        ldl_positive_definite(&s)
    }

    /// The same conditions written again straight from their definitions, over [`BigRational`]
    /// (slow, no scaling to integers): the failed ones, in the order [`prove_exact`] lists them.
    fn reference(c: &ExactClaim) -> (usize, Vec<String>) {
        let mut out: Vec<(String, bool)> = Vec::new();
        let one = BigRational::one();
        let pb = c.premises;
        let mut lo = [0, 1, 2, 3].map(|p| r(pb[p].lo));
        lo[1] = &lo[1] - lo[1].abs() / BigRational::from_integer(BigInt::one() << 40);
        let hi = [0, 1, 2, 3].map(|p| r(pb[p].hi));
        let z = BigRational::zero;
        let vertex = |rule: usize| {
            let at = |p: usize| if rule & (8 >> p) != 0 { hi[p].clone() } else { lo[p].clone() };
            let (w, mu, ey, ex) = (at(0), at(1), at(2), at(3));
            let a = vec![vec![z(), w.clone(), z()], vec![-w, z(), mu], vec![z(), z(), z()]];
            let b = vec![vec![-one.clone(), ey], vec![z(), -ex], vec![z(), -one.clone()]];
            (a, b)
        };
        let vs: Vec<(RMat, RMat)> = (0..RULES).map(vertex).collect();
        let f: Vec<RMat> = c.controller_gains.iter().map(rmat).collect();
        let x = rmat(c.lyapunov_x);
        let k: Vec<RMat> = c.observer_gains.iter().map(rmat).collect();
        let p = rmat(c.lyapunov_p);
        let (gamma, alpha) = (r(c.decay_rate), r(c.observer_decay_rate));
        let w = q(2, 15);
        let neg = -one.clone();
        let tuan = |out: &mut Vec<(String, bool)>, lemma: &str, y: &dyn Fn(usize, usize) -> RMat| {
            let yy: Vec<Vec<RMat>> = (0..RULES).map(|i| (0..RULES).map(|j| y(i, j)).collect()).collect();
            for (i, yi) in yy.iter().enumerate() {
                out.push((
                    format!("{lemma} diagonal Y_{},{}", i + 1, i + 1),
                    r_at_least(&rlin(&[(neg.clone(), &yi[i])])),
                ));
            }
            for (i, yi) in yy.iter().enumerate() {
                for j in (0..RULES).filter(|&j| j != i) {
                    let m = rlin(&[(-w.clone(), &yi[i]), (neg.clone(), &yi[j]), (neg.clone(), &yy[j][i])]);
                    out.push((format!("{lemma} pair Y_{},{}", i + 1, j + 1), r_at_least(&m)));
                }
            }
        };
        out.push(("X symmetric".into(), x == rt(&x)));
        out.push(("X > 0".into(), r_at_least(&x)));
        let y1 = |i: usize, j: usize| {
            let g = rlin(&[(one.clone(), &vs[i].0), (neg.clone(), &rmul(&vs[i].1, &f[j]))]);
            let gx = rmul(&g, &x);
            rlin(&[(one.clone(), &gx), (one.clone(), &rt(&gx)), (gamma.clone(), &x)])
        };
        tuan(&mut out, "lemma1", &y1);
        let e0: Vec<BigRational> = c.initial_error.iter().map(|&v| r(v)).collect();
        let mut init = vec![vec![z(); 4]; 4];
        init[0][0] = one.clone();
        for i in 0..3 {
            init[0][i + 1] = e0[i].clone();
            init[i + 1][0] = e0[i].clone();
            for j in 0..3 {
                init[i + 1][j + 1] = x[i][j].clone();
            }
        }
        out.push(("lemma2 initial error".into(), r_at_least(&init)));
        let s2 = r(c.sigma_squared);
        for (i, fi) in f.iter().enumerate() {
            let fx = rmul(fi, &x);
            let mut b = vec![vec![z(); 5]; 5];
            for rr in 0..3 {
                for cc in 0..3 {
                    b[rr][cc] = x[rr][cc].clone();
                }
                for cc in 0..2 {
                    b[rr][3 + cc] = fx[cc][rr].clone();
                    b[3 + cc][rr] = fx[cc][rr].clone();
                }
            }
            b[3][3] = s2.clone();
            b[4][4] = s2.clone();
            out.push((format!("lemma2 input rule {}", i + 1), r_at_least(&b)));
        }
        if let Some(bx) = c.ellipsoid_box {
            for (kk, axis) in ["e_x", "e_y", "e_theta"].iter().enumerate() {
                out.push((format!("ellipsoid in box {axis}"), x[kk][kk] <= r(bx[kk]) * r(bx[kk])));
            }
        }
        out.push(("P symmetric".into(), p == rt(&p)));
        out.push(("P > 0".into(), r_at_least(&p)));
        let two_alpha = alpha * q(2, 1);
        let y3 = |i: usize, j: usize| {
            let g = rmul(&p, &rlin(&[(one.clone(), &vs[i].0), (neg.clone(), &k[j])]));
            rlin(&[(one.clone(), &g), (one.clone(), &rt(&g)), (two_alpha.clone(), &p)])
        };
        tuan(&mut out, "lemma3", &y3);
        (out.len(), out.into_iter().filter(|(_, ok)| !ok).map(|(n, _)| n).collect())
    }

    fn q(n: i64, d: i64) -> BigRational {
        BigRational::new(n.into(), d.into())
    }

    fn rationals(m: &[&[i64]]) -> Vec<Vec<BigRational>> {
        m.iter().map(|r| r.iter().map(|&v| q(v, 1)).collect()).collect()
    }

    fn integers(m: &[&[i64]]) -> Mat {
        m.iter().map(|r| r.iter().map(|&v| BigInt::from(v)).collect()).collect()
    }

    /// Both tests, the rational LDL^T and the integer Bareiss one, on the same matrix.
    fn both(m: &[&[i64]]) -> (bool, bool) {
        (ldl_positive_definite(&rationals(m)), integer_positive_definite(integers(m)))
    }

    #[test]
    fn ldl_decides_known_matrices() {
        // Positive definite: the 1D Laplacian (pivots 2, 3/2, 4/3).
        assert_eq!(both(&[&[2, -1, 0], &[-1, 2, -1], &[0, -1, 2]]), (true, true));
        // Positive semidefinite and singular (v v' + w w', rank 2): the last pivot is exactly 0.
        assert_eq!(both(&[&[2, 3, 4], &[3, 5, 7], &[4, 7, 10]]), (false, false));
        // Indefinite with positive diagonal (eigenvalues 3, -1 in the leading block).
        assert_eq!(both(&[&[1, 2, 0], &[2, 1, 0], &[0, 0, 1]]), (false, false));
        // A negative first pivot, and the zero matrix.
        assert_eq!(both(&[&[-1, 0], &[0, 5]]), (false, false));
        assert_eq!(both(&[&[0, 0], &[0, 0]]), (false, false));
        // 5x5: the Hilbert matrix (positive definite, condition number ~5e5) in rationals, and
        // 2520 times it in integers.
        let hilbert: Vec<Vec<BigRational>> =
            (0..5).map(|i| (0..5).map(|j| q(1, i + j + 1)).collect()).collect();
        assert!(ldl_positive_definite(&hilbert));
        let h: Mat = (0..5)
            .map(|i| (0..5).map(move |j| BigInt::from(2520 / (i + j + 1))))
            .map(Vec::from_iter)
            .collect();
        assert!(integer_positive_definite(h.clone()));
        // Its last pivot is det(H5) / det(H4) = (1/266716800000) / (1/6048000) = 1/44100, and it
        // moves one for one with the last diagonal entry: lowered by exactly that, H5 is singular;
        // given a thousandth of it back, positive definite again.
        let mut hs = hilbert.clone();
        hs[4][4] -= q(1, 44_100);
        assert!(!ldl_positive_definite(&hs), "exactly singular");
        hs[4][4] += q(1, 44_100_000);
        assert!(ldl_positive_definite(&hs), "a thousandth of the pivot back");
        // A 5x5 that is positive definite in its leading 4x4 and indefinite overall.
        let m =
            [&[4, 1, 0, 0, 2][..], &[1, 4, 1, 0, 0], &[0, 1, 4, 1, 0], &[0, 0, 1, 4, 1], &[2, 0, 0, 1, 0]];
        assert_eq!(both(&m), (false, false));
        let mut m2: Vec<Vec<i64>> = m.iter().map(|r| r.to_vec()).collect();
        m2[4][4] = 4;
        let refs: Vec<&[i64]> = m2.iter().map(Vec::as_slice).collect();
        assert_eq!(both(&refs), (true, true));
    }

    /// The integer test agrees with the rational one on random symmetric matrices, many near
    /// singular (Gram matrices plus a small random shift).
    #[test]
    fn bareiss_agrees_with_rational_ldl() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand::rngs::StdRng::seed_from_u64(11);
        let mut verdicts = [0; 2];
        for _ in 0..400 {
            let n = rng.random_range(1..=5);
            let g: Vec<Vec<i64>> =
                (0..n).map(|_| (0..n).map(|_| rng.random_range(-9..=9)).collect()).collect();
            let shift = rng.random_range(-3..=3);
            let m: Vec<Vec<i64>> = (0..n)
                .map(|i| {
                    (0..n)
                        .map(|j| {
                            (0..n).map(|k| g[i][k] * g[j][k]).sum::<i64>() + if i == j { shift } else { 0 }
                        })
                        .collect()
                })
                .collect();
            let refs: Vec<&[i64]> = m.iter().map(Vec::as_slice).collect();
            let (r, i) = both(&refs);
            assert_eq!(r, i, "{m:?}");
            verdicts[usize::from(r)] += 1;
        }
        assert!(verdicts[0] > 50 && verdicts[1] > 50, "both verdicts exercised: {verdicts:?}");
    }

    #[test]
    fn constants_are_the_f64_certificate_s() {
        assert_eq!(1.0 / f64::from(MARGIN_DENOMINATOR), CERTIFIED_MARGIN);
        assert_eq!(
            f64::from(TUAN_NUMERATOR) / f64::from(TUAN_DENOMINATOR),
            crate::synthesis::lemmas::TUAN_WEIGHT
        );
    }

    #[test]
    fn floats_convert_exactly() {
        for v in [0.1, -0.0088, 1e-300, 5e-324, f64::MAX, 0.0, -0.0, -3.0, 2.5529, 1.5e300] {
            let (n, k) = dyadic(v).unwrap();
            let r = BigRational::new(n.clone(), BigInt::one() << k);
            assert_eq!(r, BigRational::from_float(v).unwrap());
            assert_eq!(num_traits::ToPrimitive::to_f64(&r), Some(v));
            assert!(k == 0 || n.bits() <= 53 && n.trailing_zeros() == Some(0), "reduced: {v}");
        }
        // 0.1 is not 1/10: the f64 is what is proven.
        let (n, k) = dyadic(0.1).unwrap();
        assert_ne!(BigRational::new(n, BigInt::one() << k), q(1, 10));
        assert!(dyadic(f64::NAN).is_none() && dyadic(f64::INFINITY).is_none());
        // Zero is 0 / 1, not 0 / 2^1075: it must not inflate the common denominator.
        assert_eq!(dyadic(-0.0), Some((BigInt::zero(), 0)));
    }

    #[test]
    fn the_paper_table_is_proven_exactly_and_the_rational_reference_agrees() {
        let spec = paper_spec();
        let s = paper();
        let e = &s.certificate.exact;
        assert!(e.holds, "{:?}", e.failed);
        // X sym, X > 0, 16 + 240, initial error, 16 input blocks, P sym, P > 0, 16 + 240.
        assert_eq!(e.checked, 2 + 256 + 1 + 16 + 2 + 256);
        assert_eq!(e.margin, "1/1000000");
        assert!(s.certificate.holds);
        let claim = claim_of(&spec, s);
        assert_eq!(*e, prove_exact(&claim), "the table carries the proof of its own numbers");
        assert_eq!(reference(&claim), (e.checked, Vec::new()));
    }

    /// The vertices proven are those of polytope.rs, with mu_min lowered by exactly 2^-40 of it.
    #[test]
    fn the_proven_vertices_are_the_polytope_s_with_mu_min_lowered() {
        let spec = paper_spec();
        let s = paper();
        let n = read(&claim_of(&spec, s)).unwrap();
        let d = BigRational::from_integer(n.d.clone());
        let polytope = Polytope::from_spec(&spec);
        let mu_lo = polytope.premises[1].lo;
        let lowered = r(mu_lo) * (BigRational::one() - BigRational::new(BigInt::one(), BigInt::one() << 40));
        for (i, v) in polytope.vertices.iter().enumerate() {
            for rr in 0..3 {
                for c in 0..3 {
                    let got = BigRational::from_integer(n.a[i][rr][c].clone()) / &d;
                    let want =
                        if (rr, c) == (1, 2) && !v.upper[1] { lowered.clone() } else { r(v.a[(rr, c)]) };
                    assert_eq!(got, want, "A_{} ({rr}, {c})", i + 1);
                }
                for c in 0..2 {
                    let got = BigRational::from_integer(n.b[i][rr][c].clone()) / &d;
                    assert_eq!(got, r(v.b[(rr, c)]), "B_{} ({rr}, {c})", i + 1);
                }
            }
        }
        assert!(lowered < r(mu_lo) && r(mu_lo) - &lowered < r(mu_lo) * r(1e-12));
    }

    /// An entry moved to the first f64 at which an LMI fails: the margin is missed by less than
    /// one ulp of that entry moves it, far below what f64 eigenvalues resolve, and the exact proof
    /// names the LMI all the same.
    #[test]
    fn a_table_nudged_below_the_margin_by_less_than_f64_noise_fails() {
        let spec = paper_spec();
        let s = paper();
        let nudged = nudge::nudge_below_margin(&spec, &s.polytope, &s.controller, &s.observer);
        assert!(
            nudged.fails_at == nudged.holds_at.next_up() || nudged.fails_at == nudged.holds_at.next_down(),
            "{} and {} are neighbouring f64s",
            nudged.holds_at,
            nudged.fails_at
        );
        let claim = ExactClaim::new(&spec, &s.polytope.premises, &nudged.controller, &nudged.observer);
        let e = prove_exact(&claim);
        assert!(!e.holds);
        assert_eq!(e.failed, std::slice::from_ref(&nudged.target), "{} at {}", nudged.entry, nudged.fails_at);
        // The rational reference agrees, and one ulp back the proof holds.
        assert_eq!(reference(&claim), (e.checked, e.failed.clone()));
        let (c, o) = nudged.with(nudged.holds_at);
        assert!(prove_exact(&ExactClaim::new(&spec, &s.polytope.premises, &c, &o)).holds);
        // f64 sees this LMI at the margin to within its own noise: its eigenvalue is off by a few
        // ulps of |S| (~1e-14 here), and the proof box's 2^-40 widening of mu_min moves the LMI
        // by less than mu_min 2^-40 |X| ~ 1e-14. An error of 1e-11 would still hide the verdict.
        assert!(
            (nudged.f64_margin - CERTIFIED_MARGIN).abs() < 1e-11,
            "f64 margin {:e} of {}",
            nudged.f64_margin,
            nudged.target
        );
        eprintln!(
            "nudged {} from {} to {}: exact fails at {:?}; f64 margin {:e} (f64 says {})",
            nudged.entry,
            nudged.holds_at,
            nudged.fails_at,
            e.failed,
            nudged.f64_margin,
            if nudged.f64_margin >= CERTIFIED_MARGIN { "holds" } else { "fails" }
        );
    }

    #[test]
    fn malformed_tables_fail_with_a_reason_and_no_panic() {
        let spec = paper_spec();
        let s = paper();
        let mut c = s.controller.clone();
        c.gains[3][1][2] += 50.0;
        let e = prove_exact(&ExactClaim::new(&spec, &s.polytope.premises, &c, &s.observer));
        assert!(
            !e.holds && e.failed.iter().any(|f| f.contains("Y_4") || f.contains("rule 4")),
            "{:?}",
            e.failed
        );
        let mut bad = s.controller.clone();
        bad.gains[0][0][0] = f64::NAN;
        let e = prove_exact(&ExactClaim::new(&spec, &s.polytope.premises, &bad, &s.observer));
        assert_eq!(e.failed, ["controller.gains[0][0][0] = NaN is not a finite number"]);
        bad = s.controller.clone();
        bad.lyapunov_x.pop();
        let e = prove_exact(&ExactClaim::new(&spec, &s.polytope.premises, &bad, &s.observer));
        assert_eq!(e.failed, ["controller.lyapunov_x is not a 3x3 matrix"]);
        let mut report = s.polytope.clone();
        report.premises.swap(2, 3);
        let e = prove_exact(&ExactClaim::new(&spec, &report.premises, &s.controller, &s.observer));
        assert!(e.failed[0].starts_with("premises:"), "{:?}", e.failed);
        // An asymmetric X fails as such, even when the LMIs (which see sym(X)) hold.
        let mut asym = s.controller.clone();
        asym.lyapunov_x[0][1] = asym.lyapunov_x[0][1].next_up();
        let e = prove_exact(&ExactClaim::new(&spec, &s.polytope.premises, &asym, &s.observer));
        assert!(e.failed.contains(&"X symmetric".to_string()), "{:?}", e.failed);
    }

    /// A valid specification drawn as core/tests/integration/properties.rs draws them.
    fn random_spec(rng: &mut rand::rngs::StdRng) -> ValidSpec {
        use crate::spec::specification::{DelaySpec, ErrorBox, InputLimit, ObserverSpec, VelocityBounds};
        use rand::Rng;
        let (v_min, dv, w_max) =
            (rng.random_range(0.005..0.5), rng.random_range(0.0..1.5), rng.random_range(0.1..5.0));
        let (x, y, theta) =
            (rng.random_range(0.02..0.5), rng.random_range(0.02..0.5), rng.random_range(0.1..3.0));
        let (gamma, sigma2) = (rng.random_range(0.0..0.5), rng.random_range(0.5..50.0));
        let frac: [f64; 3] = std::array::from_fn(|_| rng.random_range(-1.0..1.0));
        let (alpha, tau, in_box) =
            (rng.random_range(0.0..1.0), rng.random_range(0.0..0.3), rng.random_bool(0.5));
        Specification {
            velocity_bounds: VelocityBounds { v_min, v_max: v_min + dv, w_max },
            error_box: ErrorBox { x, y, theta },
            decay_rate: gamma,
            input_limit: InputLimit {
                sigma_squared: sigma2,
                initial_error: [frac[0] * x, frac[1] * y, frac[2] * theta],
            },
            observer: ObserverSpec { decay_rate: alpha },
            delay: DelaySpec { tau, predictor_gain: None },
            require_ellipsoid_in_box: in_box,
        }
        .validate()
        .expect("valid by construction")
    }

    /// The f64 certificate's verdict (as the search judges it) and the exact one, on one answer.
    fn verdicts(
        spec: &ValidSpec,
        polytope: &Polytope,
        c: &crate::synthesis::pdc::ControllerCandidate,
        o: &crate::synthesis::observer::ObserverCandidate,
    ) -> (bool, ExactCertificate) {
        use crate::certificate::{certify_controller, certify_observer, ControllerClaim};
        use crate::model::gains::{ControllerGains, ObserverGains, PolytopeReport};
        use crate::model::matrix::to_rows;
        let claim = ControllerClaim {
            polytope,
            decay_rate: spec.decay_rate,
            sigma_squared: spec.input_limit.sigma_squared,
            initial_error: spec.input_limit.initial_error,
            error_box: spec.error_box.bounds(),
        };
        let cc = certify_controller(&claim, &c.gains, &c.x);
        let oc = certify_observer(polytope, &o.gains, &o.p, spec.observer.decay_rate);
        let f64_holds = cc.holds && oc.holds && (!spec.require_ellipsoid_in_box || cc.ellipsoid_in_box.holds);
        let report = PolytopeReport::new(polytope);
        let cg = ControllerGains { gains: c.gains.iter().map(to_rows).collect(), lyapunov_x: to_rows(&c.x) };
        let og = ObserverGains { gains: o.gains.iter().map(to_rows).collect(), lyapunov_p: to_rows(&o.p) };
        (f64_holds, prove_exact(&ExactClaim::new(spec, &report.premises, &cg, &og)))
    }

    /// On random specifications (fixed seed) until 50 are certified (50 of 118 are): the answers
    /// the search certifies in f64 are proven exactly too. The solver's 2x margin keeps every LMI
    /// about 1e-6 above the certified margin, against f64 noise of about 1e-14, so a disagreement
    /// would be a bug in one of the two (the nudged table shows where they may differ).
    #[test]
    fn f64_and_exact_verdicts_agree_on_fifty_certified_random_specifications() {
        use crate::synthesis::controller_problem;
        use crate::synthesis::search::{certified_controller, certified_observer, Search};
        use rand::SeedableRng;
        let mut rng = rand::rngs::StdRng::seed_from_u64(20_250_611);
        let (mut drawn, mut certified) = (0, 0);
        while certified < 50 {
            assert!(drawn < 300, "only {certified} of {drawn} specifications certified");
            drawn += 1;
            let spec = random_spec(&mut rng);
            let polytope = Polytope::from_spec(&spec);
            let problem = controller_problem(&spec, &polytope);
            let mut runs = Vec::new();
            let c = certified_controller(&problem, spec.error_box.bounds(), &mut runs);
            let Search::Certified(c, _) = c else { continue };
            let Search::Certified(o, _) = certified_observer(&polytope, spec.observer.decay_rate, &mut runs)
            else {
                continue;
            };
            let (f, e) = verdicts(&spec, &polytope, &c, &o);
            assert!(f, "the search's answer holds in f64");
            assert!(e.holds, "certified answer {drawn} fails exactly: {:?}", e.failed);
            certified += 1;
        }
        eprintln!("{certified} of {drawn} random specifications certified, all proven exactly");
    }
}
