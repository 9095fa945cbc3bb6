//! The conditions' algebra, written once for f64 (the correction), exact integers over a common
//! denominator (the check) and rationals (the exact absorption): the vertex data, the blocks in
//! the order of the module's table, and the gradient of `x -> sum_k <L_k(x), Z_k>` that the dual
//! equations set to their targets (block by block, and aggregated over the Tuan blocks).

use crate::model::polytope::RULES;
use num_bigint::BigInt;
use num_rational::BigRational;
use num_traits::Zero;
use std::ops::{Add, Mul, Neg, Sub};

/// Tuan's weight `w = 2/15` enters as `15 (1 + w) = 17`: every gradient is computed times 15.
pub(super) const TUAN_SCALED: i64 = 15;
const TUAN_SCALED_PLUS_W: i64 = 17;
/// `15 w`.
const TUAN_SCALED_W: i64 = 2;

/// The upper triangle of a symmetric 3x3 matrix.
pub(super) const UP: [(usize, usize); 6] = [(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)];

/// The arithmetic the dual equations are written in once: f64 (the correction), exact integers
/// over a common denominator (the check) and rationals (the exact absorption).
pub(super) trait Ring:
    Clone + Default + Zero + Add<Output = Self> + Sub<Output = Self> + Mul<Output = Self> + Neg<Output = Self>
{
    fn int(v: i64) -> Self;
}

impl Ring for f64 {
    fn int(v: i64) -> Self {
        v as f64
    }
}

impl Ring for BigInt {
    fn int(v: i64) -> Self {
        BigInt::from(v)
    }
}

impl Ring for BigRational {
    fn int(v: i64) -> Self {
        BigRational::from_integer(BigInt::from(v))
    }
}

fn acc<T: Ring>(slot: &mut T, v: T) {
    let t = std::mem::take(slot);
    *slot = t + v;
}

/// The vertex data, every number times `unit` (1 in f64 and rationals, the common denominator
/// 2^K in integers): `A_i = [[0, w, 0], [-w, 0, mu], [0, 0, 0]]`, `B_i = [[-1, e_y], [0, -e_x],
/// [0, -1]]`.
pub(super) struct Vertices<T> {
    pub(super) w: Vec<T>,
    mu: Vec<T>,
    ey: Vec<T>,
    pub(super) ex: Vec<T>,
    gamma: T,
    pub(super) unit: T,
}

impl<T: Ring> Vertices<T> {
    /// Vertex i takes premise p's upper bound where bit `8 >> p` of i is set.
    pub(super) fn new(premises: &[[T; 2]], gamma: T, unit: T) -> Self {
        let at = |p: usize| -> Vec<T> {
            (0..RULES).map(|i| premises[p][usize::from(i & (8 >> p) != 0)].clone()).collect()
        };
        Self { w: at(0), mu: at(1), ey: at(2), ex: at(3), gamma, unit }
    }

    /// `A_i' Z + Z A_i + gamma Z` (upper triangle) of a symmetric 3x3 `z` (row-major).
    fn h(&self, i: usize, z: &[T]) -> Sym<T> {
        let (w, mu) = (&self.w[i], &self.mu[i]);
        // S = A' Z: row 0 = -w Z_1, row 1 = w Z_0, row 2 = mu Z_1.
        let s = |r: usize, c: usize| -> T {
            match r {
                0 => -(w.clone() * z[3 + c].clone()),
                1 => w.clone() * z[c].clone(),
                _ => mu.clone() * z[3 + c].clone(),
            }
        };
        UP.map(|(r, c)| s(r, c) + s(c, r) + self.gamma.clone() * z[3 * r + c].clone())
    }

    /// `B_i' Z` (2x3, row-major) of a symmetric 3x3 `z`.
    fn bt(&self, i: usize, z: &[T]) -> Sym<T> {
        let (ey, ex, u) = (&self.ey[i], &self.ex[i], &self.unit);
        std::array::from_fn(|k| {
            let c = k % 3;
            if k < 3 {
                -(u.clone() * z[c].clone())
            } else {
                ey.clone() * z[c].clone() - ex.clone() * z[3 + c].clone() - u.clone() * z[6 + c].clone()
            }
        })
    }
}

/// Six numbers: a symmetric 3x3's upper triangle ([`UP`]) or a 2x3 row-major.
pub(super) type Sym<T> = [T; 6];

/// One condition of the module's table.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Block {
    XFloor,
    Tuan(usize, usize),
    InitialError,
    Input(usize),
    Face(usize),
}

impl Block {
    pub(super) fn size(self) -> usize {
        match self {
            Block::XFloor | Block::Tuan(..) => 3,
            Block::InitialError => 4,
            Block::Input(_) => 5,
            Block::Face(_) => 1,
        }
    }

    pub(super) fn name(self) -> String {
        match self {
            Block::XFloor => "x_floor".into(),
            Block::Tuan(i, j) => format!("lemma1[{}]", RULES * i + j),
            Block::InitialError => "initial_error".into(),
            Block::Input(i) => format!("input[{i}]"),
            Block::Face(k) => format!("ellipsoid_box[{k}]"),
        }
    }
}

/// Which conditions are imposed.
#[derive(Clone, Copy, Debug)]
pub(super) struct Layout {
    pub(super) lemma2: bool,
    pub(super) boxed: bool,
}

impl Layout {
    /// The blocks in the order of the module's table (and of `ControllerProblem::build`).
    pub(super) fn blocks(self) -> Vec<Block> {
        let mut b = vec![Block::XFloor];
        b.extend((0..RULES).flat_map(|i| (0..RULES).map(move |j| Block::Tuan(i, j))));
        if self.lemma2 {
            b.push(Block::InitialError);
            b.extend((0..RULES).map(Block::Input));
        }
        if self.boxed {
            b.extend((0..3).map(Block::Face));
        }
        b
    }
}

/// `15 unit` times the gradient of `x -> sum_k <L_k(x), Z_k>` (L_k the linear part of block k):
/// X as a symmetric matrix's upper triangle, each M_j as 2x3, sigma^2.
#[derive(Clone, Debug, PartialEq)]
pub(super) struct Grad<T> {
    pub(super) x: Sym<T>,
    pub(super) m: Vec<Sym<T>>,
    pub(super) s: T,
}

impl<T: Ring> Grad<T> {
    pub(super) fn zero() -> Self {
        Self { x: Default::default(), m: vec![Default::default(); RULES], s: T::zero() }
    }
}

/// Adds one block's gradient (times `15 unit`) to `g`; `z` is the block, full and row-major.
/// Tuan (i, i): X gets `-(A_i' Z + Z A_i + gamma Z)`, M_i gets `2 B_i' Z`; Tuan (i, j):
/// X gets `-((1 + w) H_i + H_j)`, M_i gets `2 w B_i' Z + 2 B_j' Z`, M_j gets `2 B_i' Z`;
/// the X floor gives X `Z`; the initial-error block its lower-right 3x3; input i gives X its
/// upper-left 3x3 `P`, M_i `2 R` (R its lower-left 2x3) and sigma^2 `Z_33 + Z_44`; face k gives
/// `X_kk` `-z`.
pub(super) fn add_block_grad<T: Ring>(v: &Vertices<T>, b: Block, z: &[T], g: &mut Grad<T>) {
    let n = b.size();
    let u15 = v.unit.clone() * T::int(TUAN_SCALED);
    let e = |r: usize, c: usize| z[n * r + c].clone();
    match b {
        Block::XFloor => {
            for (k, (r, c)) in UP.iter().enumerate() {
                acc(&mut g.x[k], u15.clone() * e(*r, *c));
            }
        }
        Block::Tuan(i, j) if i == j => {
            let h = v.h(i, z);
            let bt = v.bt(i, z);
            for k in 0..6 {
                acc(&mut g.x[k], -(T::int(TUAN_SCALED) * h[k].clone()));
                acc(&mut g.m[i][k], T::int(2 * TUAN_SCALED) * bt[k].clone());
            }
        }
        Block::Tuan(i, j) => {
            let (hi, hj) = (v.h(i, z), v.h(j, z));
            let (bi, bj) = (v.bt(i, z), v.bt(j, z));
            for k in 0..6 {
                acc(
                    &mut g.x[k],
                    -(T::int(TUAN_SCALED_PLUS_W) * hi[k].clone() + T::int(TUAN_SCALED) * hj[k].clone()),
                );
                acc(
                    &mut g.m[i][k],
                    T::int(2 * TUAN_SCALED_W) * bi[k].clone() + T::int(2 * TUAN_SCALED) * bj[k].clone(),
                );
                acc(&mut g.m[j][k], T::int(2 * TUAN_SCALED) * bi[k].clone());
            }
        }
        Block::InitialError => {
            for (k, (r, c)) in UP.iter().enumerate() {
                acc(&mut g.x[k], u15.clone() * e(r + 1, c + 1));
            }
        }
        Block::Input(i) => {
            for (k, (r, c)) in UP.iter().enumerate() {
                acc(&mut g.x[k], u15.clone() * e(*r, *c));
            }
            for k in 0..6 {
                acc(&mut g.m[i][k], u15.clone() * T::int(2) * e(3 + k / 3, k % 3));
            }
            acc(&mut g.s, u15 * (e(3, 3) + e(4, 4)));
        }
        Block::Face(k) => {
            let d = [0, 3, 5][k];
            acc(&mut g.x[d], -(u15 * e(0, 0)));
        }
    }
}

/// The gradient of every block at once (times `15 unit`), the Tuan blocks aggregated by the
/// vertex matrices they meet: X gets `-sum_i H_i(W_i)` with `W_i = 15 Z_ii + 17 sum_(j != i)
/// Z_ij + 15 sum_(k != i) Z_ki`, M_i gets `B_i'(30 Z_ii + 4 sum_(j != i) Z_ij) + 30 sum_(j != i)
/// B_j'(Z_ij + Z_ji)`. The same sums as [`add_block_grad`] block by block (a test holds them
/// equal), with 16 products by A_i and 80 by B_j' instead of 256 and 496.
pub(super) fn full_grad<T: Ring>(v: &Vertices<T>, blocks: &[Block], z: &[Vec<T>]) -> Grad<T> {
    let mut g = Grad::zero();
    let zero9 = || -> Vec<T> { vec![T::zero(); 9] };
    let mut w: Vec<Vec<T>> = (0..RULES).map(|_| zero9()).collect();
    let mut own: Vec<Vec<T>> = (0..RULES).map(|_| zero9()).collect();
    // other[i][class]: sum over j != i of class (e_y, e_x bits) of Z_ij + Z_ji.
    let mut other: Vec<Vec<Vec<T>>> = (0..RULES).map(|_| (0..4).map(|_| zero9()).collect()).collect();
    let add9 = |to: &mut Vec<T>, from: &[T], k: i64| {
        for (t, f) in to.iter_mut().zip(from) {
            acc(t, if k == 1 { f.clone() } else { T::int(k) * f.clone() });
        }
    };
    for (b, zb) in blocks.iter().zip(z) {
        match *b {
            Block::Tuan(i, j) if i == j => {
                add9(&mut w[i], zb, TUAN_SCALED);
                add9(&mut own[i], zb, 2 * TUAN_SCALED);
            }
            Block::Tuan(i, j) => {
                add9(&mut w[i], zb, TUAN_SCALED_PLUS_W);
                add9(&mut w[j], zb, TUAN_SCALED);
                add9(&mut own[i], zb, 2 * TUAN_SCALED_W);
                add9(&mut other[i][j & 3], zb, 1);
                add9(&mut other[j][i & 3], zb, 1);
            }
            other_block => add_block_grad(v, other_block, zb, &mut g),
        }
    }
    for i in 0..RULES {
        let h = v.h(i, &w[i]);
        let bt = v.bt(i, &own[i]);
        for k in 0..6 {
            acc(&mut g.x[k], -h[k].clone());
            acc(&mut g.m[i][k], bt[k].clone());
        }
        for (class, sum) in other[i].iter().enumerate() {
            if sum.iter().all(|x| x.is_zero()) {
                continue;
            }
            // B_j' depends on j's class only: its e_y and e_x are those of vertex `class`.
            for (slot, b) in g.m[i].iter_mut().zip(v.bt(class, sum)) {
                acc(slot, T::int(2 * TUAN_SCALED) * b);
            }
        }
    }
    g
}
