//! The exact check of a refutation ([`recheck`], the function a client calls, and the proof
//! [`refute`](super::refute) runs on what it is about to publish): the conditions' numbers read
//! as exact dyadic rationals, every block of the dual point positive semidefinite, every dual
//! equation met, and the bound recomputed, all in exact arithmetic.

use super::conditions::{full_grad, Block, Grad, Layout, Vertices, TUAN_SCALED, UP};
use super::document::{margin_text, DualPoint, Refutation, RefutationKind, RefutedConditions};
use crate::certificate::exact::{
    dyadic, integer_positive_definite, proven_premises, sym3_positive_definite, Sym3, MARGIN_DENOMINATOR,
};
use crate::model::polytope::RULES;
use num_bigint::BigInt;
use num_rational::BigRational;
use num_traits::{One, Signed, ToPrimitive, Zero};

/// The exact numbers of the conditions: vertices as rationals and as integers over `2^K`.
pub(super) struct ExactData {
    pub(super) rational: Vertices<BigRational>,
    pub(super) integer: Vertices<BigInt>,
    pub(super) f64s: Vertices<f64>,
    margin: BigRational,
    x_floor: BigRational,
    e0: Option<[BigRational; 3]>,
    /// `b_k^2` per face.
    b2: Option<[BigRational; 3]>,
}

fn exact_number(name: &str, v: f64) -> Result<(BigInt, u64), String> {
    dyadic(v).ok_or_else(|| format!("{name} = {v} is not a finite number"))
}

fn dyadic_rational((n, k): &(BigInt, u64)) -> BigRational {
    BigRational::new(n.clone(), BigInt::one() << *k)
}

impl ExactData {
    pub(super) fn new(c: &RefutedConditions) -> Result<Self, String> {
        let premises = proven_premises(&c.premises)?;
        let gamma = exact_number("decay_rate", c.decay_rate)?;
        let k = premises.iter().flatten().chain([&gamma]).map(|v| v.1).max().unwrap_or(0);
        let int = |v: &(BigInt, u64)| &v.0 << (k - v.1);
        let ints: Vec<[BigInt; 2]> = premises.iter().map(|p| [int(&p[0]), int(&p[1])]).collect();
        let rats: Vec<[BigRational; 2]> =
            premises.iter().map(|p| [dyadic_rational(&p[0]), dyadic_rational(&p[1])]).collect();
        let floats: Vec<[f64; 2]> = rats
            .iter()
            .map(|p| [p[0].to_f64().unwrap_or(f64::NAN), p[1].to_f64().unwrap_or(f64::NAN)])
            .collect();
        let e0 =
            c.initial_error.map(|e| [0, 1, 2].map(|i| exact_number(&format!("initial_error[{i}]"), e[i])));
        let e0 = match e0 {
            Some([a, b, cc]) => Some([a?, b?, cc?].map(|v| dyadic_rational(&v))),
            None => None,
        };
        let b2 = match c.ellipsoid_box {
            Some(b) => {
                let [a, bb, cc] = [0, 1, 2].map(|i| exact_number(&format!("ellipsoid_box[{i}]"), b[i]));
                Some([a?, bb?, cc?].map(|v| {
                    let r = dyadic_rational(&v);
                    &r * &r
                }))
            }
            None => None,
        };
        let x_floor: BigRational =
            c.x_floor.parse().map_err(|_| format!("x_floor = {:?} is not a rational", c.x_floor))?;
        Ok(Self {
            rational: Vertices::new(&rats, dyadic_rational(&gamma), BigRational::one()),
            integer: Vertices::new(&ints, int(&gamma), BigInt::one() << k),
            f64s: Vertices::new(&floats, c.decay_rate, 1.0),
            margin: BigRational::new(BigInt::one(), BigInt::from(MARGIN_DENOMINATOR)),
            x_floor,
            e0,
            b2,
        })
    }
}

/// Every block's entries as integers over one common denominator `d` (the lcm of theirs).
pub(super) fn integers(z: &[Vec<BigRational>]) -> (Vec<Vec<BigInt>>, BigInt) {
    let mut d = BigInt::one();
    let mut last = BigInt::one();
    for v in z.iter().flatten() {
        let den = v.denom();
        if *den == last || (&d % den).is_zero() {
            continue;
        }
        // lcm(d, den) = d den / gcd = d times the reduced denominator of d / den.
        let reduced = BigRational::new(d.clone(), den.clone());
        d = &d * reduced.denom();
        last = den.clone();
    }
    let n = z.iter().map(|b| b.iter().map(|v| v.numer() * (&d / v.denom())).collect()).collect();
    (n, d)
}

/// Positive semidefiniteness of a symmetric rational matrix (full, row-major, `n x n`): LDL^T
/// without pivoting, where a zero pivot must have a zero column below it (in a PSD matrix it
/// does, and skipping it leaves the Schur complement unchanged).
pub(super) fn rational_psd(mut a: Vec<BigRational>, n: usize) -> bool {
    for k in 0..n {
        let p = a[n * k + k].clone();
        if p.is_negative() {
            return false;
        }
        if p.is_zero() {
            if (k + 1..n).any(|i| !a[n * i + k].is_zero()) {
                return false;
            }
            continue;
        }
        for i in k + 1..n {
            if a[n * i + k].is_zero() {
                continue;
            }
            let f = &a[n * i + k] / &p;
            for j in k + 1..=i {
                let t = &f * &a[n * j + k];
                a[n * i + j] -= t;
            }
        }
    }
    true
}

/// Exactly positive semidefinite: integer Bareiss (positive definite) first, the rational
/// semidefinite LDL^T where that fails.
fn block_psd(n: usize, ints: &[BigInt], rats: &[BigRational]) -> bool {
    let definite = match n {
        1 => !ints[0].is_negative(),
        3 => {
            let s: Sym3 = UP.map(|(r, c)| ints[3 * r + c].clone());
            sym3_positive_definite(&s)
        }
        _ => integer_positive_definite((0..n).map(|r| ints[n * r..n * (r + 1)].to_vec()).collect()),
    };
    definite || rational_psd(rats.to_vec(), n)
}

/// The dual equations' targets `q` (times `15 unit d`): sigma^2's is 1 for a bound, all others 0.
fn residual_is_zero(
    kind: RefutationKind,
    g: &Grad<BigInt>,
    scale: &BigInt,
    blocks: &[Block],
) -> Result<(), String> {
    let true_value = |v: &BigInt| BigRational::new(v.clone(), scale.clone());
    for (k, (r, c)) in UP.iter().enumerate() {
        if !g.x[k].is_zero() {
            return Err(format!("equation X[{r}][{c}]: residual {}", -true_value(&g.x[k])));
        }
    }
    for (j, m) in g.m.iter().enumerate() {
        for (k, v) in m.iter().enumerate() {
            if !v.is_zero() {
                return Err(format!("equation M_{j}[{}][{}]: residual {}", k / 3, k % 3, -true_value(v)));
            }
        }
    }
    let has_sigma = blocks.iter().any(|b| matches!(b, Block::Input(_)));
    let want = if kind == RefutationKind::SigmaSquaredBound { scale.clone() } else { BigInt::zero() };
    if has_sigma && g.s != want {
        return Err(format!("equation sigma^2: residual {}", true_value(&(want - &g.s))));
    }
    Ok(())
}

/// The dual point's blocks in table order, each full and row-major, parsed and checked square
/// of the right size and exactly symmetric.
fn parse_dual(layout: Layout, blocks: &[Block], d: &DualPoint) -> Result<Vec<Vec<BigRational>>, String> {
    let counts = [
        ("lemma1", d.lemma1.len(), RULES * RULES),
        ("input", d.input.len(), if layout.lemma2 { RULES } else { 0 }),
        ("ellipsoid_box", d.ellipsoid_box.len(), if layout.boxed { 3 } else { 0 }),
        ("initial_error", usize::from(d.initial_error.is_some()), usize::from(layout.lemma2)),
    ];
    for (name, got, want) in counts {
        if got != want {
            return Err(format!("dual.{name}: {got} blocks where the conditions have {want}"));
        }
    }
    let parse = |name: &dyn Fn() -> String, s: &str| -> Result<BigRational, String> {
        s.parse::<BigRational>().map_err(|_| format!("{} = {s:?} is not an exact rational", name()))
    };
    let matrix = |b: Block, rows: &[Vec<String>]| -> Result<Vec<BigRational>, String> {
        let n = b.size();
        if rows.len() != n || rows.iter().any(|r| r.len() != n) {
            return Err(format!("{} is not a {n}x{n} matrix", b.name()));
        }
        let mut out = Vec::with_capacity(n * n);
        for (r, row) in rows.iter().enumerate() {
            for (c, v) in row.iter().enumerate() {
                out.push(parse(&|| format!("{}[{r}][{c}]", b.name()), v)?);
            }
        }
        for r in 0..n {
            for c in 0..r {
                if out[n * r + c] != out[n * c + r] {
                    return Err(format!("{} is not symmetric at [{r}][{c}]", b.name()));
                }
            }
        }
        Ok(out)
    };
    let (mut tuan, mut input) = (d.lemma1.iter(), d.input.iter());
    let mut faces = d.ellipsoid_box.iter();
    blocks
        .iter()
        .map(|&b| match b {
            Block::XFloor => matrix(b, &d.x_floor),
            Block::Tuan(..) => matrix(b, tuan.next().map_or(&[][..], |m| &m[..])),
            Block::InitialError => matrix(b, d.initial_error.as_deref().unwrap_or(&[])),
            Block::Input(_) => matrix(b, input.next().map_or(&[][..], |m| &m[..])),
            Block::Face(_) => Ok(vec![parse(&|| b.name(), faces.next().map_or("", |s| s.as_str()))?]),
        })
        .collect()
}

/// `-sum_k <C_k, Z_k>`: the margin times the trace of every block but the floor and the faces,
/// `f tr Z_floor`, minus `Z_00 + 2 e0' Z_(1..3, 0)` of the initial-error block, minus
/// `b_k^2 z_k` of each face (no margin on the box). On the blocks as integers `n` over their
/// common denominator `d` ([`integers`]): sums of integers, a dozen rational products, one
/// division (rational sums of ~190-bit fractions cost a gcd each, and took 2 ms a bound).
pub(super) fn dual_bound(data: &ExactData, blocks: &[Block], n: &[Vec<BigInt>], d: &BigInt) -> BigRational {
    let (mut traces, mut floor) = (BigInt::zero(), BigInt::zero());
    let mut minus = BigRational::zero();
    let trace = |nb: &[BigInt], size: usize| (0..size).fold(BigInt::zero(), |t, i| t + &nb[size * i + i]);
    let whole = |v: &BigInt| BigRational::from_integer(v.clone());
    for (b, nb) in blocks.iter().zip(n) {
        match b {
            Block::XFloor => floor += trace(nb, 3),
            Block::Tuan(..) | Block::Input(_) => traces += trace(nb, b.size()),
            Block::InitialError => {
                traces += trace(nb, 4);
                minus += whole(&nb[0]);
                if let Some(e0) = &data.e0 {
                    for (r, e) in e0.iter().enumerate() {
                        minus += e * whole(&(&nb[4 * (r + 1)] * 2));
                    }
                }
            }
            Block::Face(k) => {
                if let Some(b2) = &data.b2 {
                    // `b_k^2 - X_kk >= 0` with no margin: the exact proof of a table accepts
                    // X_kk <= b_k^2, so a refutation must not ask more of the box.
                    minus += &b2[*k] * whole(&nb[0]);
                }
            }
        }
    }
    (&data.x_floor * whole(&floor) + &data.margin * whole(&traces) - minus) / whole(d)
}

/// What a dual point `z` of the conditions `data` and `blocks` describe proves, exactly: every
/// block positive semidefinite, every dual equation met (sigma^2's with 1 for a bound), and the
/// bound. `Err` names the first failure. The one proof [`recheck`] runs on a parsed refutation
/// and [`refute`](super::refute) on the numbers it is about to publish.
pub(super) fn proven_bound(
    kind: RefutationKind,
    data: &ExactData,
    blocks: &[Block],
    z: &[Vec<BigRational>],
) -> Result<BigRational, String> {
    let (n, d) = integers(z);
    for ((b, ints), rats) in blocks.iter().zip(&n).zip(z) {
        if !block_psd(b.size(), ints, rats) {
            return Err(format!("{} not positive semidefinite", b.name()));
        }
    }
    let g = full_grad(&data.integer, blocks, &n);
    residual_is_zero(kind, &g, &(&data.integer.unit * BigInt::from(TUAN_SCALED) * &d), blocks)?;
    Ok(dual_bound(data, blocks, &n, &d))
}

/// The largest f64 at or below `q`, proven so exactly.
pub(super) fn f64_at_most(q: &BigRational) -> Option<f64> {
    let mut f = q.to_f64().filter(|f| f.is_finite())?;
    for _ in 0..4 {
        if BigRational::from_float(f)? > *q {
            f = f.next_down();
        }
    }
    for _ in 0..4 {
        let up = f.next_up();
        if up.is_finite() && BigRational::from_float(up)? <= *q {
            f = up;
        }
    }
    (BigRational::from_float(f)? <= *q && BigRational::from_float(f.next_up()).is_none_or(|u| u > *q))
        .then_some(f)
}

/// The checks shared by [`recheck`] and [`refute`]: the exact bound, or the first failure.
fn check(r: &Refutation) -> Result<BigRational, String> {
    if r.margin != margin_text() {
        return Err(format!("margin: {:?}, the certificate's is {:?}", r.margin, margin_text()));
    }
    let c = &r.conditions;
    if c.x_floor != c.expected_x_floor() {
        return Err(format!("x_floor: {:?}, these conditions impose {:?}", c.x_floor, c.expected_x_floor()));
    }
    if r.kind == RefutationKind::SigmaSquaredBound && c.initial_error.is_none() {
        return Err("a sigma^2 bound needs Lemma 2 (conditions.initial_error)".into());
    }
    let data = ExactData::new(c)?;
    let layout = c.layout();
    let blocks = layout.blocks();
    let z = parse_dual(layout, &blocks, &r.dual)?;
    let bound = proven_bound(r.kind, &data, &blocks, &z)?;
    let stated: BigRational =
        r.bound.parse().map_err(|_| format!("bound = {:?} is not an exact rational", r.bound))?;
    if stated != bound {
        return Err(format!("bound: stated {stated}, the dual point gives {bound}"));
    }
    match r.kind {
        RefutationKind::SigmaSquaredBound => {
            let Some(s) = r.sigma_squared_lower_bound else {
                return Err("sigma_squared_lower_bound missing".into());
            };
            match BigRational::from_float(s) {
                Some(q) if q <= bound => {}
                _ => return Err(format!("sigma_squared_lower_bound {s} exceeds the proven bound {bound}")),
            }
        }
        RefutationKind::Infeasible => {
            if !bound.is_positive() {
                return Err(format!("bound {bound} is not positive: nothing is refuted"));
            }
        }
    }
    Ok(bound)
}

/// Re-checks a refutation exactly: every block positive semidefinite, every dual equation, the
/// bound recomputed (and, for `sigma_squared_bound`, at least the stated f64 bound; for
/// `infeasible`, positive). Returns the exact bound as text; `Err` names the first failure.
pub fn recheck(refutation: &Refutation) -> Result<String, String> {
    check(refutation).map(|b| b.to_string())
}
