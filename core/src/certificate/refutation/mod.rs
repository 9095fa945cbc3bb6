//! The exact refutation: a dual point of the Lemma 1 + 2 conditions, in rational arithmetic, that
//! proves no gains are certifiable below a sigma^2 (or at all), and can be re-checked by anyone.
//!
//! **Which conditions.** The LMIs the certificate checks, at its margin `m = 1/1000000`, over the
//! polytope the exact certificate proves on (`exact.rs`: the published premise bounds, mu_min
//! lowered by a relative 2^-40). Lowering mu_min is the direction that keeps a refutation sound
//! *for this service*: every table it publishes is proven on that box, so a refutation of that
//! box's LMIs says that no table for the request can pass the exact proof.
//!
//! The numbers, all exact: every f64 of `conditions` is read as the dyadic rational it is
//! (`decay_rate`, `premises[p].lo/hi`, `initial_error`, `ellipsoid_box`). `premises` must be
//! exactly `w_r, v_r_sinc_e_theta, e_y, e_x` in that order. mu_min = `premises[1].lo`, as the
//! dyadic `n / 2^e`, is replaced by `n (2^40 - sign(n)) / 2^(e + 40)` (that is,
//! `mu_min - |mu_min| 2^-40`). Vertex `i` (0..16) takes premise p's `hi` where bit `8 >> p` of
//! `i` is set (p = 0 most significant), its `lo` otherwise; with those `w, mu, e_y, e_x`,
//! `A_i = [[0, w, 0], [-w, 0, mu], [0, 0, 0]]`, `B_i = [[-1, e_y], [0, -e_x], [0, -1]]`,
//! `Y_ij = A_i X + X A_i' - B_i M_j - M_j' B_i' + gamma X` and Tuan's weight `w = 2/15`:
//!
//! | block | condition (each `>= 0`) | size |
//! |---|---|---|
//! | `x_floor` | `X - f I` (`f = m`, or `f = 1` for Lemma 1 alone, which is homogeneous) | 3 |
//! | `lemma1[16 i + j]` | `-N_ij - m I`, `N_ii = Y_ii`, `N_ij = w Y_ii + Y_ij + Y_ji` | 3 |
//! | `initial_error` | `[1 e0'; e0 X] - m I` (with Lemma 2) | 4 |
//! | `input[i]` | `[X M_i'; M_i sigma^2 I] - m I` (with Lemma 2) | 5 |
//! | `ellipsoid_box[k]` | `b_k^2 - X_kk` (when the box is imposed; no margin, as the exact proof of a table checks it) | 1 |
//!
//! Variables: X (symmetric 3x3), M_0..M_15 (2x3), sigma^2 (with Lemma 2). `f` is
//! `conditions.x_floor`: `"1/1000000"` where Lemma 2 or the box is imposed, `"1"` otherwise (the
//! check refuses any other).
//!
//! **What a dual point proves.** Write each condition as `G_k(x) = C_k + sum_v x_v F_kv >= 0`.
//! Rational `Z_k >= 0` (checked exactly) with `sum_k <F_kv, Z_k> = q_v` for every variable v
//! (checked exactly) give, for every x meeting every condition,
//! `q'x = sum_k <G_k(x) - C_k, Z_k> >= -sum_k <C_k, Z_k> =: bound` (weak duality).
//! - `sigma_squared_bound`: q = e_(sigma^2) (the sigma^2 equation is `sum_i tr Z22_i = 1`, Z22
//!   the lower-right 2x2 of `input[i]`; every X and M equation is 0): sigma^2 >= bound for every
//!   certifiable point, so no gains certifiable at margin m exist below `bound`.
//!   `sigma_squared_lower_bound` is the largest f64 at or below `bound` (the check demands only
//!   `sigma_squared_lower_bound <= bound`, exactly).
//! - `infeasible`: q = 0 (sigma^2's equation `sum_i tr Z22_i = 0` too, with Lemma 2) and
//!   `bound > 0`: `0 >= bound > 0` for any point, so none exists.
//!
//! The equations written out (`<P, Q> = tr(P'Q)`; `Z` of `lemma1[16 i + j]` is `Z_ij`; of
//! `input[i]`: `[[P_i, R_i'], [R_i, S_i]]` with P 3x3, R 2x3, S 2x2; of `initial_error`:
//! `[[a, b'], [b, E]]` with E 3x3; `z_k` of `ellipsoid_box[k]`; `H_i(Z) = A_i' Z + Z A_i + gamma Z`):
//! - X (a symmetric 3x3 equation; its 6 upper-triangle entries): `Z_floor
//!   - sum_i H_i(Z_ii) - sum_(i != j) ((1 + w) H_i(Z_ij) + H_j(Z_ij)) + E + sum_i P_i
//!   - sum_k z_k e_k e_k' = 0`;
//! - M_j (2x3): `2 B_j' Z_jj + sum_(k != j) (2 w B_j' Z_jk + 2 B_k' Z_jk + 2 B_k' Z_kj) + 2 R_j = 0`;
//! - sigma^2: `sum_i tr S_i = 1` (bound) or `0` (infeasible).
//!
//! and `bound = m (sum_ij tr Z_ij + tr Z_init + sum_i tr Z_input_i) + f tr Z_floor - a - 2 e0'b
//! - sum_k b_k^2 z_k`.
//!
//! **The JSON.** Every number of `dual` (and `bound`, `margin`, `x_floor`) is an exact rational
//! as text: `"n/d"` (d > 0, num_rational's Display, which Python's `fractions.Fraction(str)`
//! parses) or an integer `"n"`. Each matrix is given whole, as rows (no svec, no scaling of
//! off-diagonal entries); the check reads every entry and refuses a matrix that is not exactly
//! symmetric (`Z[r][c] != Z[c][r]`) or not of its block's size. Blocks: `x_floor` 3x3, `lemma1`
//! 256 of 3x3 in the order `16 i + j`, `initial_error` 4x4 and `input` 16 of 5x5 exactly when
//! `conditions.initial_error` is given, `ellipsoid_box` 3 scalars exactly when
//! `conditions.ellipsoid_box` is given. Positive semidefiniteness is checked exactly (integer
//! fraction-free LDL^T for definite blocks, rational LDL^T allowing zero pivots with zero columns
//! otherwise); scalars must be `>= 0`. `bound` must equal the recomputed bound exactly.
//!
//! **How it is made.** The solver's dual point (f64, in svec order) is corrected in f64 onto the
//! equations: every block's eigenvalues below 1e-11 of the largest entry are lifted to it, then
//! the least squares correction is restricted to each block's robust range (`Z_k += P_k L_k(y)
//! P_k`, P_k the projector onto its eigenvectors with eigenvalues at least 1e-9 of the largest
//! entry, L the conditions' linear parts; one Cholesky factorisation with a Tikhonov term, six
//! rounds of iterative refinement), then it is read as exact rationals and the last
//! rounding residue is absorbed exactly: for a bound, M_j's residual into `input[j]`'s R, sigma^2's
//! into `input[0]`'s S, X's into `x_floor`. A Farkas ray lies on a face of the cone, and is made
//! on it: every `lemma1` block has a zero first row and column (the primal's recession direction
//! `M_j = [[-1, 0, 0], [0, 0, 0]]` for every j grows every `-N_ij` by `c e_0 e_0'`), and for
//! Lemma 1 alone so has `x_floor` (on that face `X = e_0 e_0'` is one too), S and R of the input
//! blocks are zero; those entries are set to zero exactly and everything above moves the rest
//! only. On that face M_j's first row and `[1][0]` are identically zero (and, for Lemma 1 alone,
//! X's `[0][0]`); M_j's `[1][1]` and `[1][2]` residue goes into `lemma1[17 j]`'s `Z_12`, `Z_22`,
//! X's `[0][1]` and `[0][2]` (for Lemma 1 alone) into `Z_11` of two diagonal blocks `lemma1[17 j]`,
//! `lemma1[17 (j ^ 1)]` first, the rest of X's into `x_floor`. For Lemma 1 alone the ray comes
//! from the largest margin (`max t`: `X >= I`, `-N_ij >= t I`, `t <= 1`) restricted to that
//! face, its dual kept 1e-8 inside it (where t < 0 its dual without t's entry is a ray). The
//! result is checked by [`recheck`], the same function a client calls. Nothing of the solver is
//! trusted: a point that fails the check refutes nothing.
//!
//! **The files.** [`document`] is the refutation as published; `conditions` the conditions'
//! algebra (the vertex data, the blocks, the dual equations' gradient), written once for f64,
//! integers and rationals; `check` the exact check ([`recheck`]); `construction` the making of a
//! refutation from a solver's dual point ([`refute`]).

mod check;
mod conditions;
mod construction;
mod document;

pub use check::recheck;
pub(crate) use construction::refute;
pub(crate) use document::margin_text;
pub use document::{DualPoint, Refutation, RefutationKind, RefutedConditions};

#[cfg(test)]
mod tests {
    use super::check::*;
    use super::conditions::*;
    use super::construction::*;
    use super::document::*;
    use crate::lmi::{SolverSettings, Verdict};
    use crate::model::polytope::Polytope;
    use crate::spec::input::from_json;
    use crate::spec::specification::{Specification, ValidSpec};
    use crate::synthesis::controller_problem;
    use crate::synthesis::pdc::{ControllerProblem, Encoding, MarginChoice, SigmaSquared};
    use num_bigint::BigInt;
    use num_rational::BigRational;
    use num_traits::{One, Signed, ToPrimitive, Zero};

    /// The smallest sigma^2 at margin 1e-6 of the paper's request, from an independent solver
    /// (quoted by issue 24).
    const PAPER_SMALLEST_SIGMA_SQUARED: f64 = 11.543;

    fn paper() -> (ValidSpec, Polytope) {
        let spec: Specification = from_json(include_str!("../../../../fixtures/paper/request.json")).unwrap();
        let spec = spec.validate().unwrap();
        let polytope = Polytope::from_spec(&spec);
        (spec, polytope)
    }

    fn problem<'a>(
        spec: &ValidSpec,
        polytope: &'a Polytope,
        sigma: SigmaSquared,
        gamma: f64,
    ) -> ControllerProblem<'a> {
        let base = controller_problem(spec, polytope);
        let lemma2 = sigma != SigmaSquared::Unconstrained;
        ControllerProblem {
            sigma_squared: sigma,
            margin: MarginChoice::Certified,
            decay_rate: gamma,
            ellipsoid_box: if lemma2 { base.ellipsoid_box } else { None },
            ..base
        }
    }

    fn conditions_of(p: &ControllerProblem) -> RefutedConditions {
        let lemma2 = p.sigma_squared != SigmaSquared::Unconstrained;
        RefutedConditions::new(
            &p.polytope.premises,
            p.decay_rate,
            lemma2.then_some(p.initial_error),
            p.ellipsoid_box,
        )
    }

    /// The paper's smallest-sigma^2 problem solved by `settings`: (conditions, z, primal optimum).
    /// The paper's smallest sigma^2 solved by `settings`, its dual kept `interior` inside the cone
    /// (0: as the solver leaves it).
    fn paper_bound(settings: SolverSettings, interior: f64) -> (RefutedConditions, Vec<f64>, f64) {
        let (spec, polytope) = paper();
        let p = problem(&spec, &polytope, SigmaSquared::Minimize, spec.decay_rate);
        let (mut lmi, _) = p.build(Encoding::Full).unwrap();
        if interior > 0.0 {
            lmi.dual_interior = lmi.scaled_interior(interior);
        }
        let sol = lmi.solve(settings);
        // The dense method stops at its iteration limit at this margin ("undecided", gap ~1e-7):
        // its dual point is close to optimal all the same, and a refutation trusts none of it.
        assert!(
            sol.verdict == Verdict::Candidate || settings.method == crate::lmi::Method::Dense,
            "{:?}",
            sol.report
        );
        (conditions_of(&p), sol.z, sol.report.objective)
    }

    fn q(s: &str) -> BigRational {
        s.parse().unwrap()
    }

    /// `x -> z . svec(G(x))` of the LMI layer's own problem is `-bound(Z) + grad(Z) . x` here, for
    /// a random z and x: block order, svec reading, every block's gradient and constant agree with
    /// what `ControllerProblem::build` imposes (independently assembled by the LMI layer). The LMI
    /// layer's mu_min is not lowered: 2^-40 relative, so 1e-9 relative agreement.
    #[test]
    fn equations_and_bound_are_those_of_the_problem_the_solver_solves() {
        use rand::{Rng, SeedableRng};
        let (spec, polytope) = paper();
        let mut rng = rand::rngs::StdRng::seed_from_u64(24);
        for (sigma, boxed) in [
            (SigmaSquared::Minimize, false),
            (SigmaSquared::Minimize, true),
            (SigmaSquared::Unconstrained, false),
        ] {
            let mut p = problem(&spec, &polytope, sigma, spec.decay_rate);
            p.ellipsoid_box = boxed.then(|| spec.error_box.bounds());
            let (lmi, layout) = p.build(Encoding::Full).unwrap();
            let c = conditions_of(&p);
            let blocks = c.layout().blocks();
            let len: usize = blocks.iter().map(|b| b.size() * (b.size() + 1) / 2).sum();
            let z: Vec<f64> = (0..len).map(|_| rng.random_range(-1.0..1.0)).collect();
            let x: Vec<f64> = (0..lmi.variables).map(|_| rng.random_range(-1.0..1.0)).collect();
            let mut want: f64 = z.iter().zip(lmi.slacks(&x)).map(|(a, b)| a * b).sum();
            if boxed {
                // The solver imposes the box with the margin, the refutation without it (as the
                // exact proof of a table checks it): the faces' constants differ by m.
                want += crate::certificate::CERTIFIED_MARGIN * z[len - 3..].iter().sum::<f64>();
            }
            let data = ExactData::new(&c).unwrap();
            let zf = read_svec(&z, &blocks).unwrap();
            let g = full_grad(&data.f64s, &blocks, &zf);
            let var = |e: &crate::lmi::AffineExpr| e.terms[0].0;
            let mut linear = 0.0;
            for (k, (r, cc)) in UP.iter().enumerate() {
                let scale = if r == cc { 1.0 } else { 2.0 };
                linear += scale * g.x[k] * x[var(layout.x.get(*r, *cc))];
            }
            for (j, m) in layout.m.iter().enumerate() {
                for k in 0..6 {
                    linear += g.m[j][k] * x[var(m.get(k / 3, k % 3))];
                }
            }
            if let Some(s) = layout.sigma2 {
                linear += g.s * x[s];
            }
            linear /= TUAN_SCALED as f64;
            let zq: Vec<Vec<BigRational>> =
                zf.iter().map(|b| b.iter().map(|&v| BigRational::from_float(v).unwrap()).collect()).collect();
            let (n, d) = integers(&zq);
            let constant = -dual_bound(&data, &blocks, &n, &d).to_f64().unwrap();
            let got = constant + linear;
            assert!(
                (got - want).abs() < 1e-9 * want.abs().max(1.0),
                "{sigma:?} box {boxed}: {got} vs {want}"
            );
        }
    }

    /// The aggregated gradient is the block-by-block sum, exactly (random rational blocks).
    #[test]
    fn aggregated_gradient_is_the_sum_of_the_blocks() {
        use rand::{Rng, SeedableRng};
        let (spec, polytope) = paper();
        let p = problem(&spec, &polytope, SigmaSquared::Minimize, spec.decay_rate);
        let c = conditions_of(&p);
        let data = ExactData::new(&c).unwrap();
        let blocks = c.layout().blocks();
        let mut rng = rand::rngs::StdRng::seed_from_u64(7);
        let z: Vec<Vec<BigRational>> = blocks
            .iter()
            .map(|b| {
                let n = b.size();
                let mut m = vec![BigRational::zero(); n * n];
                for r in 0..n {
                    for cc in 0..=r {
                        let v = BigRational::new(
                            rng.random_range(-1000..1000).into(),
                            rng.random_range(1..97).into(),
                        );
                        (m[n * r + cc], m[n * cc + r]) = (v.clone(), v);
                    }
                }
                m
            })
            .collect();
        let mut each = Grad::zero();
        for (b, zb) in blocks.iter().zip(&z) {
            add_block_grad(&data.rational, *b, zb, &mut each);
        }
        assert_eq!(full_grad(&data.rational, &blocks, &z), each);
        // And the integer form over a common denominator is the same, scaled.
        let (n, d) = integers(&z);
        let gi = full_grad(&data.integer, &blocks, &n);
        let ud = &data.integer.unit * &d;
        assert_eq!(BigRational::new(gi.m[5][4].clone(), ud.clone()), each.m[5][4]);
        assert_eq!(BigRational::new(gi.x[2].clone(), ud), each.x[2]);
    }

    fn tampered(r: &Refutation, f: impl FnOnce(&mut Refutation)) -> Result<String, String> {
        let mut t = r.clone();
        f(&mut t);
        recheck(&t)
    }

    fn nudge(s: &mut String) {
        *s = (q(s) + BigRational::new(BigInt::one(), BigInt::one() << 70)).to_string();
    }

    fn assert_bound_refutation(settings: SolverSettings, interior: f64) {
        let (conditions, z, primal) = paper_bound(settings, interior);
        let r = refute(RefutationKind::SigmaSquaredBound, conditions.clone(), &z).unwrap();
        let bound = q(&recheck(&r).unwrap());
        assert_eq!(bound, q(&r.bound));
        let lower = r.sigma_squared_lower_bound.unwrap();
        assert!(BigRational::from_float(lower).unwrap() <= bound);
        assert!(BigRational::from_float(lower.next_up()).unwrap() > bound, "the largest f64 at or below");
        // Weak duality: no dual bound exceeds a feasible point's sigma^2. The solver's primal point
        // is feasible only to its tolerance (1e-8, tol_feas), which moves its objective by about
        // that relative (Clarabel's was 1e-8 relative below the proven bound): 1e-7 relative.
        assert!(lower <= primal * (1.0 + 1e-7), "{lower} > primal {primal}");
        // Within 0.1% of the independent solver's smallest sigma^2 (as issue 24 asks).
        assert!(
            (lower - PAPER_SMALLEST_SIGMA_SQUARED).abs() < 1e-3 * PAPER_SMALLEST_SIGMA_SQUARED,
            "{lower}"
        );
        assert!(r.statement.contains(&lower.to_string()), "{}", r.statement);
        // Claiming one f64 more fails.
        let over = tampered(&r, |t| t.sigma_squared_lower_bound = Some(lower.next_up()));
        assert!(over.unwrap_err().contains("exceeds the proven bound"));
        // Any single number of the dual data changed fails (kept symmetric: an equation breaks).
        let e = tampered(&r, |t| {
            nudge(&mut t.dual.lemma1[37][1][2]);
            nudge(&mut t.dual.lemma1[37][2][1]);
        });
        assert!(e.unwrap_err().starts_with("equation"));
        let e = tampered(&r, |t| {
            nudge(&mut t.dual.input[3][0][4]);
            nudge(&mut t.dual.input[3][4][0]);
        });
        assert!(e.unwrap_err().starts_with("equation M_3[1][0]"));
        let e = tampered(&r, |t| nudge(&mut t.dual.initial_error.as_mut().unwrap()[0][0]));
        assert!(e.unwrap_err().starts_with("bound: stated"), "the constant moves, the equations do not");
        let e = tampered(&r, |t| nudge(&mut t.dual.x_floor[1][1]));
        assert!(e.unwrap_err().starts_with("equation X[1][1]"));
        let e = tampered(&r, |t| nudge(&mut t.dual.lemma1[200][0][1]));
        assert_eq!(e.unwrap_err(), "lemma1[200] is not symmetric at [1][0]");
        // A block made indefinite (its diagonal entry negated).
        let e = tampered(&r, |t| {
            let v = -q(&t.dual.lemma1[9][0][0]);
            t.dual.lemma1[9][0][0] = v.to_string();
        });
        assert_eq!(e.unwrap_err(), "lemma1[9] not positive semidefinite");
        // The bound restated, the margin or the floor changed.
        assert!(tampered(&r, |t| t.bound = "12".into()).unwrap_err().starts_with("bound: stated"));
        assert!(tampered(&r, |t| t.margin = "1/2000000".into()).unwrap_err().starts_with("margin"));
        assert!(tampered(&r, |t| t.conditions.x_floor = "1".into()).unwrap_err().starts_with("x_floor"));
        // The polytope moved (mu_min's published bound raised by 1e-6): the equations break.
        assert!(tampered(&r, |t| t.conditions.premises[1].lo += 1e-6).unwrap_err().starts_with("equation"));
        // Through JSON and back (what a client receives) it still holds.
        let json = serde_json::to_string(&r).unwrap();
        let back: Refutation = serde_json::from_str(&json).unwrap();
        assert_eq!(recheck(&back), Ok(r.bound.clone()));
        // A negated dual point refutes nothing.
        let negated: Vec<f64> = z.iter().map(|v| -v).collect();
        assert!(refute(RefutationKind::SigmaSquaredBound, conditions, &negated).is_err());
        eprintln!("{settings:?}: proven sigma^2 >= {lower} (primal {primal})");
    }

    #[test]
    fn the_paper_s_smallest_sigma_squared_is_refuted_below_from_clarabel_s_dual_point() {
        assert_bound_refutation(SolverSettings::ACCURATE, 0.0);
    }

    /// The dense method's point, as the search takes it: kept inside the cone by the search's
    /// shift. (Its point as the solver leaves it, at a dual residual of ~3e-7, leaves a residue
    /// (~1e-5) that the singular blocks cannot take: that is why the shift exists.)
    #[test]
    fn the_paper_s_smallest_sigma_squared_is_refuted_below_from_the_dense_method_s_dual_point() {
        assert_bound_refutation(SolverSettings::DENSE, crate::synthesis::search::DUAL_INTERIOR);
    }

    /// Lemma 1 alone's refutation as the search makes it, checked and tampered with; the time of
    /// `refute` on the ray and of the whole.
    fn assert_lemma1_refuted(p: &ControllerProblem) -> (f64, f64) {
        let t0 = std::time::Instant::now();
        let mut runs = Vec::new();
        let r = crate::synthesis::search::refute_lemma1(p, &mut runs).unwrap_or_else(|| {
            panic!(
                "gamma {}: no refutation; {:?}",
                p.decay_rate,
                runs.iter().map(|r| (&r.stage, &r.report.status)).collect::<Vec<_>>()
            )
        });
        let whole = t0.elapsed().as_secs_f64();
        assert!(runs.last().is_some_and(|r| r.certified));
        let last = runs.last().map(|r| (r.stage.clone(), r.report.settings.method));
        eprintln!("gamma {}: {} solves, refuted by {last:?}", p.decay_rate, runs.len());
        assert_eq!(r.kind, RefutationKind::Infeasible);
        assert_eq!(r.conditions.x_floor, "1");
        assert!(q(&recheck(&r).unwrap()).is_positive());
        assert!(r.statement.starts_with("no PDC gains reach decay rate"), "{}", r.statement);
        assert!(r.dual.input.is_empty() && r.dual.initial_error.is_none());
        // Every block on the face: first row and column zero.
        for z in std::iter::once(&r.dual.x_floor).chain(&r.dual.lemma1) {
            assert!((0..3).all(|k| q(&z[0][k]).is_zero() && q(&z[k][0]).is_zero()));
        }
        // One number changed (kept symmetric), anywhere: the check fails.
        let e = tampered(&r, |t| {
            nudge(&mut t.dual.lemma1[100][1][2]);
            nudge(&mut t.dual.lemma1[100][2][1]);
        });
        assert!(e.unwrap_err().starts_with("equation"));
        let e = tampered(&r, |t| nudge(&mut t.dual.lemma1[37][2][2]));
        assert!(e.unwrap_err().starts_with("equation"));
        let e = tampered(&r, |t| nudge(&mut t.dual.x_floor[2][2]));
        assert!(e.unwrap_err().starts_with("equation X[2][2]"));
        let e = tampered(&r, |t| {
            nudge(&mut t.dual.lemma1[5][0][1]);
            nudge(&mut t.dual.lemma1[5][1][0]);
        });
        assert!(e.is_err());
        assert!(tampered(&r, |t| t.bound = "1".into()).unwrap_err().starts_with("bound: stated"));
        // The same ray at a decay rate the polytope reaches refutes nothing.
        let mut feasible = r.clone();
        feasible.conditions.decay_rate = 0.01;
        assert!(recheck(&feasible).unwrap_err().starts_with("equation"));
        // Through JSON and back it holds.
        let back: Refutation = serde_json::from_str(&serde_json::to_string(&r).unwrap()).unwrap();
        assert_eq!(recheck(&back), Ok(r.bound.clone()));
        // The refute step alone, on the ray the search used.
        let c = conditions_of(p);
        let ray = crate::synthesis::duals::lemma1_ray::solve(
            p,
            SolverSettings::ACCURATE,
            crate::synthesis::duals::lemma1_ray::SHIFT,
        )
        .unwrap();
        let t0 = std::time::Instant::now();
        let again = refute(RefutationKind::Infeasible, c.clone(), &ray.z);
        let refute_time = t0.elapsed().as_secs_f64();
        if again.is_ok() {
            let negated: Vec<f64> = ray.z.iter().map(|v| -v).collect();
            assert!(refute(RefutationKind::Infeasible, c, &negated).is_err());
        }
        (refute_time, whole)
    }

    fn median(mut v: Vec<f64>) -> f64 {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    }

    /// The paper's polytope above its largest decay rate (~0.088): Lemma 1 alone is infeasible,
    /// the ray on its face refutes it exactly.
    #[test]
    fn lemma1_alone_above_the_largest_decay_rate_is_refuted_from_the_farkas_ray() {
        let (spec, polytope) = paper();
        let mut times = Vec::new();
        for gamma in [0.09, 0.1, 0.2, 0.5] {
            let p = problem(&spec, &polytope, SigmaSquared::Unconstrained, gamma);
            times.push(assert_lemma1_refuted(&p));
        }
        eprintln!(
            "paper: median refute {:.3}s, whole {:.3}s",
            median(times.iter().map(|t| t.0).collect()),
            median(times.iter().map(|t| t.1).collect())
        );
        // Below the largest decay rate there is nothing to refute.
        let p = problem(&spec, &polytope, SigmaSquared::Unconstrained, 0.05);
        assert!(crate::synthesis::search::refute_lemma1(&p, &mut Vec::new()).is_none());
    }

    /// Lemma 1 alone's largest margin (its sign: whether Lemma 1 holds at some margin, scaled).
    fn lemma1_margin(p: &ControllerProblem, gamma: f64) -> f64 {
        let l = ControllerProblem { decay_rate: gamma, margin: MarginChoice::Largest, ..p.clone() };
        l.solve(Encoding::Full, SolverSettings::ACCURATE).and_then(|c| c.margin).unwrap_or(f64::NAN)
    }

    /// Seeded random polytopes (the ranges of the benchmarks' `random_infeasible`) at 1.02 times
    /// their largest decay rate (bisected on the sign of Lemma 1's largest margin).
    #[test]
    fn lemma1_alone_just_above_random_polytopes_largest_decay_rates_is_refuted() {
        use crate::spec::specification::{DelaySpec, ErrorBox, InputLimit, ObserverSpec, VelocityBounds};
        use rand::{Rng, SeedableRng};
        let mut rng = rand::rngs::StdRng::seed_from_u64(2024);
        let (mut tried, mut refuted, mut times) = (0, 0, Vec::new());
        let mut failures = Vec::new();
        while tried < 8 {
            let v_min = rng.random_range(0.05..0.5);
            let (x, y, theta) =
                (rng.random_range(0.05..0.5), rng.random_range(0.05..0.5), rng.random_range(0.2..2.0));
            let spec = Specification {
                velocity_bounds: VelocityBounds {
                    v_min,
                    v_max: v_min + rng.random_range(0.1..1.5),
                    w_max: rng.random_range(0.2..3.0),
                },
                error_box: ErrorBox { x, y, theta },
                decay_rate: 0.1,
                input_limit: InputLimit { sigma_squared: 5.0, initial_error: [0.0, 0.0, 0.0] },
                observer: ObserverSpec { decay_rate: 0.5 },
                delay: DelaySpec { tau: 0.1, predictor_gain: None },
                require_ellipsoid_in_box: false,
            };
            let bounds = format!("{:?}", spec.velocity_bounds);
            let Ok(valid) = spec.validate() else { continue };
            let polytope = Polytope::from_spec(&valid);
            let p = problem(&valid, &polytope, SigmaSquared::Unconstrained, valid.decay_rate);
            let (mut lo, mut hi) = (0.0, 4.0);
            if lemma1_margin(&p, lo).is_nan() || lemma1_margin(&p, lo) <= 0.0 || lemma1_margin(&p, hi) >= 0.0
            {
                continue;
            }
            for _ in 0..20 {
                let mid = 0.5 * (lo + hi);
                if lemma1_margin(&p, mid) > 0.0 {
                    lo = mid;
                } else {
                    hi = mid;
                }
            }
            tried += 1;
            let gamma = 1.02 * hi;
            let p = ControllerProblem { decay_rate: gamma, ..p };
            match std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| assert_lemma1_refuted(&p))) {
                Ok(t) => {
                    refuted += 1;
                    times.push(t);
                }
                Err(_) => failures.push(format!("{bounds} at gamma {gamma}")),
            }
            eprintln!(
                "case {tried}: largest decay rate {hi:.5}, refuted {}",
                failures.len() + refuted == tried && refuted == tried - failures.len()
            );
        }
        eprintln!(
            "random: {refuted}/{tried} refuted, median refute {:.3}s, whole {:.3}s; failed: {failures:?}",
            median(times.iter().map(|t| t.0).collect()),
            median(times.iter().map(|t| t.1).collect())
        );
        assert!(failures.is_empty(), "{failures:?}");
    }

    #[test]
    fn semidefinite_test_decides_singular_matrices() {
        let m = |v: &[i64]| v.iter().map(|&x| BigRational::from_integer(x.into())).collect::<Vec<_>>();
        // Rank 2 (v v' + w w'): PSD, not PD.
        assert!(rational_psd(m(&[2, 3, 4, 3, 5, 7, 4, 7, 10]), 3));
        // A zero pivot with a nonzero column below it: indefinite.
        assert!(!rational_psd(m(&[0, 1, 1, 0]), 2));
        assert!(rational_psd(m(&[0, 0, 0, 1]), 2));
        assert!(!rational_psd(m(&[1, 2, 2, 1]), 2));
        // Rank 2 minus a little: indefinite.
        let mut a = m(&[2, 3, 4, 3, 5, 7, 4, 7, 10]);
        a[8] -= BigRational::new(1.into(), (1u64 << 60).into());
        assert!(!rational_psd(a, 3));
    }

    #[test]
    fn the_f64_bound_is_the_largest_at_or_below() {
        for s in ["1/3", "11543/1000", "-7/10", "5", "1/1000000"] {
            let v = q(s);
            let f = f64_at_most(&v).unwrap();
            assert!(
                BigRational::from_float(f).unwrap() <= v && BigRational::from_float(f.next_up()).unwrap() > v
            );
        }
    }
}
