//! A refutation made from a solver's dual point ([`refute`]): corrected in f64 onto the dual
//! equations, read as exact rationals, its last residue absorbed exactly, then held to the exact
//! check before it is published (the module's doc, "How it is made").

use super::check::{f64_at_most, integers, proven_bound, ExactData};
use super::conditions::{add_block_grad, full_grad, Block, Grad, Vertices, TUAN_SCALED, UP};
use super::document::{margin_text, DualPoint, Refutation, RefutationKind, RefutedConditions};
use crate::certificate::exact::dyadic;
use crate::model::polytope::RULES;
use nalgebra::{DMatrix, DVector};
use num_bigint::BigInt;
use num_rational::BigRational;
use num_traits::{One, Signed, Zero};

/// A block with an eigenvalue below minus this (relative) is not one that rounding moved: the
/// point is no dual point, and shifting it would only make a trivial bound.
const SHIFT_LIMIT: f64 = 1e-6;
/// Rounds of the correction (iterative refinement: each takes the previous one's rounding and
/// the Tikhonov term's bias).
const ROUNDS: usize = 6;
/// Blocks whose smallest eigenvalue is at least this, relative to the largest entry, move in the
/// correction.
const ROBUST: f64 = 1e-9;
/// The floor the other blocks are lifted to, relative to the largest entry.
const FLOOR: f64 = 1e-11;
/// The Tikhonov term of the correction's Gram matrix, relative to its largest diagonal entry.
const TIKHONOV: f64 = 1e-9;

/// The dual point's blocks from svec order (upper triangle by columns, off-diagonal entries
/// times sqrt 2), full and row-major.
pub(super) fn read_svec(z: &[f64], blocks: &[Block]) -> Result<Vec<Vec<f64>>, String> {
    let want: usize = blocks.iter().map(|b| b.size() * (b.size() + 1) / 2).sum();
    if z.len() != want {
        return Err(format!("the dual point has {} entries where the conditions have {want}", z.len()));
    }
    if let Some(i) = z.iter().position(|v| !v.is_finite()) {
        return Err(format!("the dual point's entry {i} is {}", z[i]));
    }
    let mut it = z.iter();
    Ok(blocks
        .iter()
        .map(|b| {
            let n = b.size();
            let mut m = vec![0.0; n * n];
            for c in 0..n {
                for r in 0..=c {
                    let v = *it.next().unwrap_or(&0.0);
                    let v = if r == c { v } else { v / std::f64::consts::SQRT_2 };
                    (m[n * r + c], m[n * c + r]) = (v, v);
                }
            }
            m
        })
        .collect())
}

/// What a dual point is: a bound (from an optimum) or a Farkas ray, and for a ray whether it
/// lies on Lemma 1's face.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Shape {
    Bound,
    /// A Farkas ray: every Tuan block has a zero first row and column (the primal's recession
    /// direction `M_j = [[-1, 0, 0], [0, 0, 0]]` makes every `-N_ij` grow by `c e_0 e_0'`), and
    /// with `x_face` so has the X floor (for Lemma 1 alone, `X = e_0 e_0'` is then one too: `A_i
    /// e_0 = (0, -w, 0)` leaves `Y_ij` zero on that face). Input blocks have zero `R` and `S`.
    Farkas {
        x_face: bool,
    },
}

/// The rows and columns of a block the correction may move (the rest is zero): all of them, but
/// for a Farkas ray only 1..2 of the Tuan blocks (and of the X floor on its face) and only the X
/// part of the input blocks (sigma^2's equation is `sum_i tr Z22_i = 0`, so their lower-right
/// and off-diagonal parts are zero).
fn movable(b: Block, shape: Shape) -> Vec<usize> {
    match (b, shape) {
        (Block::Tuan(..), Shape::Farkas { .. }) | (Block::XFloor, Shape::Farkas { x_face: true }) => {
            vec![1, 2]
        }
        (Block::Input(_), Shape::Farkas { .. }) => vec![0, 1, 2],
        (b, _) => (0..b.size()).collect(),
    }
}

/// One block's `L_k(e_a)` (on its movable part) for every variable a it involves.
type BlockMaps = Vec<(usize, DMatrix<f64>)>;

/// The least-squares correction onto the dual equations in f64: `Z += L(lambda)` (L the
/// conditions' linear parts, the adjoint of the gradient) with `(grad L) lambda` the residual,
/// from the Gram matrix of the gradients of the symmetric unit matrices of every movable entry.
struct Correction {
    sigma: bool,
    /// Per block: its movable rows and columns, and `L_k(e_a)` (on them) for every variable a it
    /// involves.
    maps: Vec<(Vec<usize>, BlockMaps)>,
    /// The variables no movable entry reaches (their equations are zero on the movable entries,
    /// identically): the Gram matrix is singular there, and the residual zero.
    null: Vec<usize>,
}

/// A gradient as the functional's values on the variables' basis: `E_rr` and `E_rc + E_cr` for
/// X, `E_rc` for each M_j, and sigma^2.
fn coordinates(g: &Grad<f64>, sigma: bool) -> Vec<f64> {
    let mut out: Vec<f64> =
        UP.iter().zip(&g.x).map(|((r, c), v)| if r == c { *v } else { 2.0 * v }).collect();
    out.extend(g.m.iter().flatten());
    if sigma {
        out.push(g.s);
    }
    out
}

impl Correction {
    fn new(v: &Vertices<f64>, blocks: &[Block], shape: Shape, sigma: bool) -> Self {
        let vars = 6 + 6 * RULES + usize::from(sigma);
        let mut reached = vec![false; vars];
        let mut maps = Vec::with_capacity(blocks.len());
        for &b in blocks {
            let n = b.size();
            let idx = movable(b, shape);
            let m = idx.len();
            let mut bm: BlockMaps = Vec::new();
            for c in 0..m {
                for r in 0..=c {
                    let mut z = vec![0.0; n * n];
                    (z[n * idx[r] + idx[c]], z[n * idx[c] + idx[r]]) = (1.0, 1.0);
                    let mut g = Grad::zero();
                    add_block_grad(v, b, &z, &mut g);
                    let norm2 = if r == c { 1.0 } else { 2.0 };
                    for (a, ga) in coordinates(&g, sigma).into_iter().enumerate().filter(|(_, x)| *x != 0.0) {
                        reached[a] = true;
                        let entry = match bm.iter_mut().position(|(v, _)| *v == a) {
                            Some(e) => e,
                            None => {
                                bm.push((a, DMatrix::zeros(m, m)));
                                bm.len() - 1
                            }
                        };
                        bm[entry].1[(r, c)] += ga / norm2;
                        if r != c {
                            bm[entry].1[(c, r)] += ga / norm2;
                        }
                    }
                }
            }
            maps.push((idx, bm));
        }
        // For a Farkas ray the Tuan blocks' first rows and columns are zero, so M_j's first row
        // and its `[1][0]` are reached by nothing (`B_i' Z`'s first row is `-Z`'s first row, and
        // its `[1][0]` is `e_y Z_00 - e_x Z_10 - Z_20`); nor, on the X floor's face, is `X_00`
        // (`H_i(Z)_00 = -2 w Z_10 + gamma Z_00`). This covers the Gram matrix's null direction of
        // a whole ray, `M_j = Phi_j = [[e_y, -e_x, -1], [1, 0, 0]]` (vertex j's), which moves no
        // Tuan condition: it lies in those entries.
        let null = (0..vars).filter(|a| !reached[*a]).collect();
        Self { sigma, maps, null }
    }

    fn residual(
        &self,
        v: &Vertices<f64>,
        blocks: &[Block],
        z: &[Vec<f64>],
        kind: RefutationKind,
    ) -> DVector<f64> {
        let g = full_grad(v, blocks, z);
        let mut r: Vec<f64> = coordinates(&g, self.sigma).iter().map(|x| -x).collect();
        if self.sigma && kind == RefutationKind::SigmaSquaredBound {
            let last = r.len() - 1;
            r[last] += TUAN_SCALED as f64;
        }
        DVector::from_vec(r)
    }

    /// The correction restricted to each block's robust range: `Z_k += P_k L_k(y) P_k`, `P_k`
    /// the projector `proj[k]` (on the block's movable rows and columns), `y` from the Gram
    /// matrix of the restricted maps (plus a Tikhonov term where the ranges leave a direction
    /// nearly uncovered, whose bias the following rounds take: iterative refinement). One
    /// Cholesky factorisation for every round.
    fn correct_projected(
        &self,
        v: &Vertices<f64>,
        blocks: &[Block],
        z: &mut [Vec<f64>],
        kind: RefutationKind,
        proj: &[DMatrix<f64>],
    ) -> Result<(), String> {
        let vars = 6 + 6 * RULES + usize::from(self.sigma);
        let mut gram = DMatrix::<f64>::zeros(vars, vars);
        let restricted: Vec<Vec<(usize, DMatrix<f64>)>> = self
            .maps
            .iter()
            .zip(proj)
            .map(|((_, maps), p)| maps.iter().map(|(a, la)| (*a, p * la * p)).collect())
            .collect();
        for maps in &restricted {
            for (a, la) in maps {
                for (b, lb) in maps {
                    gram[(*a, *b)] += la.dot(lb);
                }
            }
        }
        let scale = gram.diagonal().max();
        for &a in &self.null {
            gram[(a, a)] += scale;
        }
        for a in 0..vars {
            gram[(a, a)] += TIKHONOV * scale;
        }
        let cholesky = gram.cholesky().ok_or("the restricted dual equations' Gram matrix is singular")?;
        for _ in 0..ROUNDS {
            let lambda = cholesky.solve(&self.residual(v, blocks, z, kind));
            for (k, maps) in restricted.iter().enumerate() {
                let idx = &self.maps[k].0;
                let m = idx.len();
                if maps.is_empty() {
                    continue;
                }
                let n = blocks[k].size();
                let mut l = DMatrix::<f64>::zeros(m, m);
                for (a, la) in maps {
                    l += la * lambda[*a];
                }
                for r in 0..m {
                    for c in 0..m {
                        z[k][n * idx[r] + idx[c]] += 0.5 * (l[(r, c)] + l[(c, r)]);
                    }
                }
            }
        }
        Ok(())
    }
}

/// The movable part (rows and columns `idx`) of a full row-major `n x n` block.
fn sub(z: &[f64], n: usize, idx: &[usize]) -> DMatrix<f64> {
    DMatrix::from_fn(idx.len(), idx.len(), |r, c| z[n * idx[r] + idx[c]])
}

/// The smallest eigenvalue of a block's movable part.
fn smallest_eigenvalue(z: &[f64], n: usize, idx: &[usize]) -> f64 {
    match idx.len() {
        1 => z[n * idx[0] + idx[0]],
        _ => sub(z, n, idx).symmetric_eigenvalues().min(),
    }
}

/// Absorbs the exact residual of every dual equation into designated blocks. Bound: M_j's into
/// input j's off-diagonal part, sigma^2's into input 0's `Z_33`. Farkas (every Tuan block on its
/// face, first row and column zero): M_j's first row and `[1][0]` are identically zero there
/// (checked); its `[1][1]` and `[1][2]` go to Tuan's diagonal block (j, j) (`B_j' Z`'s second
/// row is `(0, -e_x Z_11 - Z_12, -e_x Z_12 - Z_22)` there: `Z_12` and `Z_22` take them). With
/// the X floor on its face too (Lemma 1 alone), `X_00`'s residue is identically zero (checked)
/// and `X_01`, `X_02`'s, which the floor's face cannot take, go to `Z_11` of two diagonal blocks
/// (j1, j1 ^ 1) (`H_j(Z)_01 = -w Z_11`, `H_j(Z)_02 = -w Z_12`: with the `Z_12` M_j then needs,
/// two equations in two unknowns, solvable where `w != 0` and the two `e_x` differ) before the M
/// residue is taken. Then X's into the X floor (on its face: its lower-right 2x2).
fn absorb(
    shape: Shape,
    data: &ExactData,
    blocks: &[Block],
    x_target: Block,
    tuan_low: &[f64],
    zq: &mut [Vec<BigRational>],
) -> Result<(), String> {
    let (n, d) = integers(zq);
    let g = full_grad(&data.integer, blocks, &n);
    let ud = &data.integer.unit * &d;
    let q = |v: &BigInt| BigRational::new(-v, ud.clone());
    // 15 (q - grad), exactly.
    let mut rho = Grad::<BigRational> {
        x: g.x.each_ref().map(q),
        m: g.m.iter().map(|m| m.each_ref().map(q)).collect(),
        s: q(&g.s),
    };
    if shape == Shape::Bound {
        rho.s += BigRational::from_integer(TUAN_SCALED.into());
    }
    let at = |b: Block| blocks.iter().position(|x| *x == b).ok_or_else(|| format!("no block {}", b.name()));
    let fifteen = BigRational::from_integer(TUAN_SCALED.into());
    let thirty = BigRational::from_integer((2 * TUAN_SCALED).into());
    let rv = &data.rational;
    let add = |zq: &mut [Vec<BigRational>],
               rho: &mut Grad<BigRational>,
               b: Block,
               dz: Vec<BigRational>|
     -> Result<(), String> {
        let k = at(b)?;
        let mut gd = Grad::zero();
        add_block_grad(rv, b, &dz, &mut gd);
        for (z, v) in zq[k].iter_mut().zip(dz) {
            *z += v;
        }
        for (r, v) in rho.x.iter_mut().zip(gd.x) {
            *r -= v;
        }
        for (rm, gm) in rho.m.iter_mut().zip(gd.m) {
            for (r, v) in rm.iter_mut().zip(gm) {
                *r -= v;
            }
        }
        rho.s -= gd.s;
        Ok(())
    };
    match shape {
        Shape::Bound => {
            for j in 0..RULES {
                let mut dz = vec![BigRational::zero(); 25];
                for k in 0..6 {
                    let v = &rho.m[j][k] / &thirty;
                    (dz[5 * (3 + k / 3) + k % 3], dz[5 * (k % 3) + 3 + k / 3]) = (v.clone(), v);
                }
                add(zq, &mut rho, Block::Input(j), dz)?;
            }
            let mut dz = vec![BigRational::zero(); 25];
            dz[18] = &rho.s / &fifteen;
            add(zq, &mut rho, Block::Input(0), dz)?;
        }
        Shape::Farkas { x_face } => {
            if let Some(j) = (0..RULES).find(|&j| rho.m[j][..4].iter().any(|v| !v.is_zero())) {
                return Err(format!("M_{j}'s residual is not zero off the Tuan blocks' face"));
            }
            let mut a = vec![BigRational::zero(); RULES];
            if x_face {
                if !rho.x[0].is_zero() {
                    return Err("X_00's residual is not zero off the face".into());
                }
                // sum_j 15 w_j a_j = rho X_01; sum_j 15 w_j b_j = rho X_02 with b_j = -e_x a_j -
                // rho M_j[1][1] / 30.
                let p = &rho.x[1] / &fifteen;
                let mut q = -(&rho.x[2] / &fifteen);
                for j in 0..RULES {
                    q -= &rv.w[j] * &rho.m[j][4] / &thirty;
                }
                let (j1, j2) = (0..RULES)
                    .filter(|&j| {
                        let k = j ^ 1;
                        !rv.w[j].is_zero() && !rv.w[k].is_zero() && rv.ex[j] != rv.ex[k]
                    })
                    .map(|j| (j, j ^ 1))
                    .max_by(|x, y| {
                        tuan_low[x.0].min(tuan_low[x.1]).total_cmp(&tuan_low[y.0].min(tuan_low[y.1]))
                    })
                    .ok_or("no two Tuan blocks take X's off-diagonal residue (w = 0 or e_x fixed)")?;
                let (e1, e2) = (&rv.ex[j1], &rv.ex[j2]);
                a[j1] = (&p * e2 - &q) / (&rv.w[j1] * (e2 - e1));
                a[j2] = (&q - &p * e1) / (&rv.w[j2] * (e2 - e1));
            }
            for (j, aj) in a.into_iter().enumerate() {
                let ex = &rv.ex[j];
                let b = -(ex * &aj) - &rho.m[j][4] / &thirty;
                let c = -(ex * &b) - &rho.m[j][5] / &thirty;
                if aj.is_zero() && b.is_zero() && c.is_zero() {
                    continue;
                }
                let zero = BigRational::zero;
                let dz = vec![zero(), zero(), zero(), zero(), aj, b.clone(), zero(), b, c];
                add(zq, &mut rho, Block::Tuan(j, j), dz)?;
            }
        }
    }
    // X's equation takes `15 E` from an X floor's Z = E, an initial-error block's lower-right
    // 3x3 and an input block's upper-left 3x3.
    let (n, off) = match x_target {
        Block::InitialError => (4, 1),
        Block::Input(_) => (5, 0),
        _ => (3, 0),
    };
    let mut dz = vec![BigRational::zero(); n * n];
    for (k, (r, c)) in UP.iter().enumerate() {
        let v = &rho.x[k] / &fifteen;
        (dz[n * (r + off) + c + off], dz[n * (c + off) + r + off]) = (v.clone(), v);
    }
    add(zq, &mut rho, x_target, dz)
}

/// Raises the eigenvalues of a block's movable part (rows and columns `idx`) below `floor` to
/// it; returns the projector onto its eigenvectors with eigenvalues at least `robust`.
fn lift(z: &mut [f64], n: usize, idx: &[usize], floor: f64, robust: f64) -> DMatrix<f64> {
    let m = idx.len();
    let eig = sub(z, n, idx).symmetric_eigen();
    let mut d = DMatrix::<f64>::zeros(m, m);
    let mut p = DMatrix::<f64>::zeros(m, m);
    for (i, &l) in eig.eigenvalues.iter().enumerate() {
        let v = eig.eigenvectors.column(i);
        if l < floor {
            d += v * v.transpose() * (floor - l);
        }
        if l >= robust {
            p += v * v.transpose();
        }
    }
    for r in 0..m {
        for c in 0..m {
            z[n * idx[r] + idx[c]] += 0.5 * (d[(r, c)] + d[(c, r)]);
        }
    }
    p
}

fn statement(kind: RefutationKind, c: &RefutedConditions, lower: Option<f64>) -> String {
    let m = margin_text();
    let polytope = "on the polytope of the premise bounds with mu_min lowered by a relative 2^-40, as the exact certificate proves";
    let lemma2 = c.initial_error.map(|e| format!(" and Lemma 2 from e(0) = {e:?}")).unwrap_or_default();
    let ebox =
        c.ellipsoid_box.map(|b| format!(", the invariant ellipsoid in the box {b:?}")).unwrap_or_default();
    match (kind, lower) {
        (RefutationKind::SigmaSquaredBound, Some(s)) => format!(
            "no gains certifiable at margin {m} exist with sigma^2 below {s} (Lemma 1 at decay rate {}{lemma2}{ebox}, {polytope})",
            c.decay_rate
        ),
        _ if c.initial_error.is_none() && c.ellipsoid_box.is_none() => format!(
            "no PDC gains reach decay rate {} on this polytope, whatever the input limit (Lemma 1's conditions at margin {m} have no solution, {polytope})",
            c.decay_rate
        ),
        _ => format!(
            "no gains certifiable at margin {m} exist at any sigma^2 (Lemma 1 at decay rate {}{lemma2}{ebox}, {polytope})",
            c.decay_rate
        ),
    }
}

const METHOD: &str = "a dual point of the conditions at margin 1/1000000 (the solver's, corrected in f64 onto the dual equations by least squares, blocks near singular shifted, then read as exact dyadic rationals and its last residue absorbed exactly); every block checked positive semidefinite exactly (fraction-free LDL^T on integers, rational LDL^T where singular), every dual equation checked exactly, and the bound -sum_k <C_k, Z_k> computed exactly: weak duality";

/// Makes a refutation from a solver's dual point `z` (svec order, blocks in the order of the
/// module's table, as `ControllerProblem::build` lays them out for the full encoding) of the
/// problem `conditions` describes, minimising sigma^2 when `kind` is `SigmaSquaredBound`
/// (`z` from an optimum), a certificate of infeasibility when `Infeasible` (`z` the solver's ray).
/// `Err` names why no proof came of it; the result has passed the proof [`recheck`] runs, on
/// the numbers it publishes.
pub(crate) fn refute(
    kind: RefutationKind,
    conditions: RefutedConditions,
    z: &[f64],
) -> Result<Refutation, String> {
    if kind == RefutationKind::SigmaSquaredBound && conditions.initial_error.is_none() {
        return Err("a sigma^2 bound needs Lemma 2 (conditions.initial_error)".into());
    }
    let data = ExactData::new(&conditions)?;
    let layout = conditions.layout();
    let blocks = layout.blocks();
    let farkas = kind == RefutationKind::Infeasible;
    let shape = if farkas { Shape::Farkas { x_face: !layout.lemma2 && !layout.boxed } } else { Shape::Bound };
    let mut zf = read_svec(z, &blocks)?;
    let largest = |zf: &[Vec<f64>]| zf.iter().flatten().fold(0.0f64, |m, v| m.max(v.abs()));
    if farkas {
        // A ray has no scale: make its largest entry 1; and put it on its face (every entry
        // outside the movable rows and columns is zero on every ray).
        let s = largest(&zf);
        if s == 0.0 {
            return Err("the dual point is zero".into());
        }
        for (b, zb) in blocks.iter().zip(zf.iter_mut()) {
            let n = b.size();
            let keep = movable(*b, shape);
            for (e, v) in zb.iter_mut().enumerate() {
                *v = if keep.contains(&(e / n)) && keep.contains(&(e % n)) { *v / s } else { 0.0 };
            }
        }
    }
    // Each block's robust range (eigenvectors with eigenvalues at least ROBUST of the largest
    // entry) takes the whole correction, `Z_k += P_k L_k(y) P_k` with `P_k` its projector: a step
    // of the residual's size keeps it definite there. The rest of each block (nearly singular
    // directions, negative ones included) is only lifted to a tiny floor (FLOOR of the largest
    // entry), and the lift's residual corrected with the rest.
    let big = largest(&zf);
    let mut proj = Vec::with_capacity(blocks.len());
    for (b, zb) in blocks.iter().zip(zf.iter_mut()) {
        let (n, idx) = (b.size(), movable(*b, shape));
        let low = smallest_eigenvalue(zb, n, &idx);
        if low < -SHIFT_LIMIT * big {
            return Err(format!("{} is far from positive semidefinite (eigenvalue {low:e})", b.name()));
        }
        let p = lift(zb, n, &idx, FLOOR * big, ROBUST * big);
        proj.push(p);
    }
    let correction = Correction::new(&data.f64s, &blocks, shape, layout.lemma2 && !farkas);
    correction.correct_projected(&data.f64s, &blocks, &mut zf, kind, &proj)?;
    // X's exact residue goes to the most definite block that adds to X's equation alone.
    let x_target = blocks
        .iter()
        .zip(&zf)
        .filter(|(b, _)| {
            matches!(b, Block::XFloor | Block::InitialError | Block::Input(_)) && !farkas
                || **b == Block::XFloor
        })
        .map(|(b, zb)| (*b, smallest_eigenvalue(zb, b.size(), &movable(*b, shape))))
        .fold((Block::XFloor, f64::NEG_INFINITY), |a, c| if c.1 > a.1 { c } else { a })
        .0;
    let mut zq: Vec<Vec<BigRational>> = zf
        .iter()
        .map(|zb| {
            zb.iter()
                .map(|&v| {
                    dyadic(v)
                        .map(|(n, k)| BigRational::new_raw(n, BigInt::one() << k))
                        .ok_or_else(|| format!("the corrected dual point holds {v}"))
                })
                .collect::<Result<Vec<_>, _>>()
        })
        .collect::<Result<_, _>>()?;
    // The face blocks' margins on their movable parts: which diagonal Tuan blocks take X's
    // off-diagonal residue when the X floor is on its face.
    let tuan_low: Vec<f64> = (0..RULES)
        .map(|j| {
            let k = blocks.iter().position(|b| *b == Block::Tuan(j, j)).unwrap_or(0);
            smallest_eigenvalue(&zf[k], 3, &movable(blocks[k], shape))
        })
        .collect();
    absorb(shape, &data, &blocks, x_target, &tuan_low, &mut zq)?;
    // The proof `recheck` runs, on these very numbers (their text, parsed, is the same rationals).
    let bound = proven_bound(kind, &data, &blocks, &zq)?;
    if !bound.is_positive() {
        return Err(format!(
            "the dual point bounds {} by {bound}: it refutes nothing",
            if farkas { "0" } else { "sigma^2" }
        ));
    }
    let lower = match kind {
        RefutationKind::SigmaSquaredBound => {
            Some(f64_at_most(&bound).ok_or_else(|| format!("the bound {bound} has no f64 below it"))?)
        }
        RefutationKind::Infeasible => None,
    };
    let refutation = Refutation {
        kind,
        statement: statement(kind, &conditions, lower),
        margin: margin_text(),
        sigma_squared_lower_bound: lower,
        bound: bound.to_string(),
        method: METHOD.into(),
        dual: dual_point(&blocks, &zq),
        conditions,
    };
    Ok(refutation)
}

fn to_rows(b: &[BigRational], n: usize) -> Vec<Vec<String>> {
    (0..n).map(|r| (0..n).map(|c| b[n * r + c].to_string()).collect()).collect()
}

fn dual_point(blocks: &[Block], z: &[Vec<BigRational>]) -> DualPoint {
    let mut d = DualPoint::default();
    for (b, zb) in blocks.iter().zip(z) {
        match b {
            Block::XFloor => d.x_floor = to_rows(zb, 3),
            Block::Tuan(..) => d.lemma1.push(to_rows(zb, 3)),
            Block::InitialError => d.initial_error = Some(to_rows(zb, 4)),
            Block::Input(_) => d.input.push(to_rows(zb, 5)),
            Block::Face(_) => d.ellipsoid_box.push(zb[0].to_string()),
        }
    }
    d
}
