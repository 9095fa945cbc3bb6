//! An LMI program (linear objective, PSD constraints on affine matrices) and its translation to
//! Clarabel's standard form.
//!
//! Clarabel solves `min q'x  s.t.  s = b - A x in K`. For a constraint `G(x) = C + sum x_k F_k >= 0`
//! of size n the slack is `svec(G(x))` in `PSDTriangleConeT(n)`: the upper triangle by columns,
//! off-diagonal entries times sqrt 2. Hence `b = svec(C)` and `A[:, k] = -svec(F_k)`. Size-1
//! constraints become nonnegative-orthant rows, which Clarabel handles without a dense block.

use super::dense_ipm::{self, Ending};
use super::expr::{AffineMatrix, Var};
use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettings, DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};
use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};
use std::f64::consts::SQRT_2;

/// One named constraint `matrix >= 0`.
#[derive(Clone, Debug)]
pub(crate) struct PsdConstraint {
    pub matrix: AffineMatrix,
}

/// Minimise `objective' x` subject to every constraint being positive semidefinite.
#[derive(Clone, Debug, Default)]
pub(crate) struct LmiProblem {
    pub variables: usize,
    pub objective: Vec<(Var, f64)>,
    pub constraints: Vec<PsdConstraint>,
    /// How far inside the cone the returned dual point is kept: per constraint, a diagonal `D_k`
    /// (empty: as the solver leaves it). The solver is given the objective `q - sum_k L_k^*(D_k)`
    /// (`L_k` the linear part of constraint k) and `D_k` is added to every block of its dual
    /// point: that is a dual point of *this* problem (its equations `sum_k L_k^*(Z_k) = q` hold
    /// as well as the solver met its own) with every block at least `D_k`. Why: at an optimum the
    /// dual blocks are singular, and the rounding a refutation makes exact pushes their zero
    /// eigenvalues either way; `D_k` well above that rounding keeps them positive. The price is
    /// the primal's shift: its optimum moves by about `sum_k <D_k, G_k(x*)>`. A zero entry of
    /// `D_k` keeps a direction the dual cannot leave (a face every dual point lies on) out of it.
    pub dual_interior: Vec<Vec<f64>>,
}

/// Which method solves: the dense interior-point method of [`super::dense_ipm`] or Clarabel. Which
/// one runs for which question, in which order, is [`super::strategy`]'s.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Method {
    /// Answers candidates or "undecided", never "infeasible"; its dual points refute as well as
    /// Clarabel's (see [`super::strategy`]).
    Dense,
    /// Reports written before the dense method existed name no method: they were Clarabel's.
    #[default]
    Clarabel,
}

/// How accurately a method solves: its stopping tolerances and iteration limit.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Accuracy {
    pub tol_gap_abs: f64,
    pub tol_gap_rel: f64,
    pub tol_feas: f64,
    pub max_iter: u32,
}

impl Accuracy {
    /// Clarabel's own defaults.
    pub const DEFAULT: Self = Self { tol_gap_abs: 1e-8, tol_gap_rel: 1e-8, tol_feas: 1e-8, max_iter: 200 };
    /// Early stop: enough for a feasibility point that is then re-checked with margin. Clarabel's
    /// solves that converge take 12 to 40 iterations; one that has not after 50 is stalling at
    /// tight margins (a frontier's last point took 200 twice), and the accurate retry or a higher
    /// value follows.
    pub const EARLY_STOP: Self = Self { tol_gap_abs: 1e-6, tol_gap_rel: 1e-6, tol_feas: 1e-7, max_iter: 50 };
    /// The early stop's tolerances within 40 iterations: the dense method's solves take 9 to 26
    /// iterations, 36 on the full problem near the largest decay rate; on an infeasible problem
    /// its steps stay short and it gives up within ~15.
    pub const DENSE_PASS: Self = Self { max_iter: 40, ..Self::EARLY_STOP };
}

/// Which method solves, and how accurately. The JSON is flat, as before the two were separated
/// (`{"method": "dense", "tol_gap_abs": ..., "max_iter": 40}`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SolverSettings {
    #[serde(default)]
    pub method: Method,
    #[serde(flatten)]
    pub accuracy: Accuracy,
}

impl SolverSettings {
    /// Clarabel at its own defaults.
    pub const ACCURATE: Self = Self { method: Method::Clarabel, accuracy: Accuracy::DEFAULT };
    /// Clarabel's early stop.
    pub const FAST: Self = Self { method: Method::Clarabel, accuracy: Accuracy::EARLY_STOP };
    /// The dense method at the early stop's tolerances, tried before Clarabel where a candidate is
    /// sought: four to five times faster an iteration on the PDC problems, about 2.7 times a solve.
    pub const DENSE: Self = Self { method: Method::Dense, accuracy: Accuracy::DENSE_PASS };

    fn clarabel(&self) -> DefaultSettings<f64> {
        DefaultSettingsBuilder::default()
            .verbose(false)
            .tol_gap_abs(self.accuracy.tol_gap_abs)
            .tol_gap_rel(self.accuracy.tol_gap_rel)
            .tol_feas(self.accuracy.tol_feas)
            .max_iter(self.accuracy.max_iter)
            .max_threads(1)
            // The LMIs are 3x3 to 5x5: nothing to gain from splitting them. Clarabel found 10
            // of the symmetric encoding's cones decomposable (the zeros of X = T X T), and the
            // paper-feasible request took 14 iterations that way, 12 without (8% less time).
            .chordal_decomposition_enable(false)
            .build()
            .expect("static solver settings are valid")
    }
}

/// What the solver concluded, by either method (the dense one never says `Infeasible`). Nothing of
/// it is a proof: a [`Verdict::Candidate`]'s point counts once the certificate re-checks it, and
/// an `Infeasible` only ends a search; what refutes is a dual point the exact check of
/// `certificate::refutation` certifies (see [`super::strategy`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Verdict {
    Candidate,
    Infeasible,
    Undecided,
}

/// A plain record of the solver run, in the spirit of Clarabel's `DefaultInfo`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SolverReport {
    pub status: String,
    pub iterations: u32,
    pub solve_time_s: f64,
    pub primal_residual: f64,
    pub dual_residual: f64,
    pub gap_relative: f64,
    pub objective: f64,
    pub variables: usize,
    pub cones: usize,
    pub settings: SolverSettings,
}

#[derive(Clone, Debug)]
pub(crate) struct LmiSolution {
    pub verdict: Verdict,
    pub x: Vec<f64>,
    /// The dual point, in the order of [`LmiProblem::slacks`].
    pub z: Vec<f64>,
    pub report: SolverReport,
}

impl LmiProblem {
    pub(crate) fn new(variables: usize) -> Self {
        Self { variables, ..Self::default() }
    }

    /// Adds `matrix >= 0` (the matrix must be symmetric by construction).
    pub(crate) fn psd(&mut self, mut matrix: AffineMatrix) {
        assert_eq!(matrix.rows(), matrix.cols(), "LMI must be square");
        matrix.compact();
        self.constraints.push(PsdConstraint { matrix });
    }

    pub(crate) fn minimize(&mut self, var: Var, coeff: f64) {
        self.objective.push((var, coeff));
    }

    /// Solves with the method the settings name (falling back from one to the other is the
    /// searches' choice, not this layer's).
    pub(crate) fn solve(&self, settings: SolverSettings) -> LmiSolution {
        if !self.dual_interior.is_empty() {
            return self.solve_interior(settings);
        }
        match settings.method {
            Method::Dense => self.solve_dense(settings),
            Method::Clarabel => self.solve_clarabel(settings),
        }
    }

    /// [`Self::solve`] with the dual point kept `dual_interior` inside the cone (see the field).
    fn solve_interior(&self, settings: SolverSettings) -> LmiSolution {
        assert_eq!(self.dual_interior.len(), self.constraints.len(), "one shift per constraint");
        let mut shifted = LmiProblem { dual_interior: Vec::new(), ..self.clone() };
        for (con, d) in self.constraints.iter().zip(&self.dual_interior) {
            for (r, &d) in d.iter().enumerate() {
                shifted.objective.extend(con.matrix.get(r, r).terms.iter().map(|&(v, k)| (v, -d * k)));
            }
        }
        let mut sol = shifted.solve(settings);
        if sol.z.is_empty() {
            return sol;
        }
        let mut offset = 0;
        for (con, d) in self.constraints.iter().zip(&self.dual_interior) {
            for (c, d) in d.iter().enumerate().take(con.matrix.rows()) {
                // svec's diagonal entries, the last of each column, are unscaled.
                offset += c + 1;
                sol.z[offset - 1] += d;
            }
        }
        let q = self.objective_vector();
        sol.report.objective = sol.x.iter().zip(&q).map(|(x, q)| x * q).sum();
        sol
    }

    /// A shift of `d` on every diagonal entry of every constraint, divided by the entry's
    /// constant where that exceeds 1: the shift costs the dual bound `D_k(r) C_k(r, r)`, and
    /// a large constant (a fixed sigma^2 of 1000 on an input block that is slack) would
    /// otherwise make that cost the bound's whole margin.
    pub(crate) fn scaled_interior(&self, d: f64) -> Vec<Vec<f64>> {
        self.constraints
            .iter()
            .map(|c| (0..c.matrix.rows()).map(|r| d / c.matrix.get(r, r).constant.abs().max(1.0)).collect())
            .collect()
    }

    /// The diagonal entries of every constraint at `x`, in order.
    pub(crate) fn diagonal_slacks(&self, x: &[f64]) -> Vec<f64> {
        self.constraints
            .iter()
            .flat_map(|c| (0..c.matrix.rows()).map(move |r| c.matrix.get(r, r).eval(x)))
            .collect()
    }

    fn objective_vector(&self) -> Vec<f64> {
        let mut q = vec![0.0; self.variables];
        for &(v, c) in &self.objective {
            q[v] += c;
        }
        q
    }

    /// The dense method's answer: a candidate, or "undecided" where it did not converge.
    fn solve_dense(&self, settings: SolverSettings) -> LmiSolution {
        let start = std::time::Instant::now();
        let tol = dense_ipm::Tolerances {
            gap_rel: settings.accuracy.tol_gap_rel,
            feas: settings.accuracy.tol_feas,
            max_iter: settings.accuracy.max_iter,
        };
        let sol = dense_ipm::solve(self, tol);
        let verdict = match sol.ending {
            Ending::Feasible | Ending::Optimal => Verdict::Candidate,
            Ending::NotConverged => Verdict::Undecided,
        };
        LmiSolution {
            verdict,
            x: sol.x,
            z: sol.z,
            report: SolverReport {
                status: format!("{:?}", sol.ending),
                iterations: sol.iterations,
                solve_time_s: start.elapsed().as_secs_f64(),
                primal_residual: sol.primal_residual,
                dual_residual: sol.dual_residual,
                gap_relative: sol.gap_relative,
                objective: sol.objective,
                variables: self.variables,
                cones: self.constraints.len(),
                settings,
            },
        }
    }

    /// Assembles the standard form directly as CSC triplets and solves it with Clarabel.
    fn solve_clarabel(&self, settings: SolverSettings) -> LmiSolution {
        let (a, b, cones) = self.standard_form();
        let q = self.objective_vector();
        let p = CscMatrix::zeros((self.variables, self.variables));
        let mut solver = DefaultSolver::new(&p, &q, &a, &b, &cones, settings.clarabel())
            .expect("the LMI layer assembles dimensionally consistent problems");
        solver.solve();
        let info = &solver.info;
        let verdict = match solver.solution.status {
            SolverStatus::Solved | SolverStatus::AlmostSolved => Verdict::Candidate,
            SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => Verdict::Infeasible,
            _ => Verdict::Undecided,
        };
        LmiSolution {
            verdict,
            x: solver.solution.x.clone(),
            z: solver.solution.z.clone(),
            report: SolverReport {
                status: format!("{:?}", solver.solution.status),
                iterations: info.iterations,
                solve_time_s: info.solve_time,
                primal_residual: info.res_primal,
                dual_residual: info.res_dual,
                gap_relative: info.gap_rel,
                objective: info.cost_primal,
                variables: self.variables,
                cones: cones.len(),
                settings,
            },
        }
    }

    /// A lower bound on the optimal value from a dual point `z` (either solver's, in svec order)
    /// that is checked rather than trusted: `z` is corrected to meet `sum_k <F_kv, Z_k> = q_v`
    /// exactly (the least-squares correction `Z_k += sum_v y_v F_kv`, from the Gram matrix of the
    /// F's), and where every corrected `Z_k` is positive semidefinite (by eigenvalues), weak
    /// duality gives `q'x >= -sum_k <C_k, Z_k>` for every feasible x. `None` where the corrected
    /// point is not dual feasible. Exact up to the rounding of the f64 arithmetic here (relative
    /// 1e-12 on these problems, far below any margin a refutation uses).
    pub(crate) fn verified_lower_bound(&self, z: &[f64]) -> Option<f64> {
        let m = self.variables;
        let mut q: DVector<f64> = DVector::zeros(m);
        for &(v, c) in &self.objective {
            q[v] += c;
        }
        let mut offset = 0;
        let mut blocks = Vec::with_capacity(self.constraints.len());
        for con in &self.constraints {
            let n = con.matrix.rows();
            let mut zk = DMatrix::zeros(n, n);
            for c in 0..n {
                for r in 0..=c {
                    let value = if r == c { z[offset] } else { z[offset] / SQRT_2 };
                    (zk[(r, c)], zk[(c, r)]) = (value, value);
                    offset += 1;
                }
            }
            let coefficient = |v: Var| DMatrix::from_fn(n, n, |r, c| con.matrix.get(r, c).coefficient(v));
            let vars = con.matrix.variables();
            let f: Vec<DMatrix<f64>> = vars.iter().map(|&v| coefficient(v)).collect();
            let c = DMatrix::from_fn(n, n, |r, col| con.matrix.get(r, col).constant);
            blocks.push((zk, c, vars, f));
        }
        let mut residual = q;
        let mut gram: DMatrix<f64> = DMatrix::zeros(m, m);
        for (zk, _, vars, f) in &blocks {
            for (i, (&u, fu)) in vars.iter().zip(f).enumerate() {
                residual[u] -= fu.dot(zk);
                for (&v, fv) in vars.iter().zip(f).take(i + 1) {
                    let g = fu.dot(fv);
                    gram[(u, v)] += g;
                    if u != v {
                        gram[(v, u)] += g;
                    }
                }
            }
        }
        let y = gram.cholesky()?.solve(&residual);
        // nalgebra's symmetric QR below never returns on a NaN.
        if !y.iter().chain(z).all(|v| v.is_finite()) {
            return None;
        }
        let mut bound = 0.0;
        for (zk, c, vars, f) in &blocks {
            let mut corrected = zk.clone();
            for (&v, fv) in vars.iter().zip(f) {
                corrected += fv * y[v];
            }
            if corrected.symmetric_eigenvalues().min() < 0.0 {
                return None;
            }
            bound -= c.dot(&corrected);
        }
        bound.is_finite().then_some(bound)
    }

    /// Every constraint's entries in Clarabel's svec order (upper triangle by columns), each with
    /// its svec scale (1 on the diagonal, sqrt 2 off it).
    fn svec_entries(&self) -> impl Iterator<Item = (f64, &super::expr::AffineExpr)> {
        self.constraints.iter().flat_map(|con| {
            let m = &con.matrix;
            (0..m.rows()).flat_map(move |c| {
                (0..=c).map(move |r| {
                    debug_assert!(same_expr(m.get(r, c), m.get(c, r)), "LMI not symmetric at ({r},{c})");
                    (if r == c { 1.0 } else { SQRT_2 }, m.get(r, c))
                })
            })
        })
    }

    /// The slack `svec(G(x))` of every constraint at `x`: with a dual point `z` of the same
    /// problem, `z . slacks` pairs them the way Clarabel's duality does.
    pub(crate) fn slacks(&self, x: &[f64]) -> Vec<f64> {
        self.svec_entries().map(|(scale, e)| scale * e.eval(x)).collect()
    }

    fn standard_form(&self) -> (CscMatrix<f64>, Vec<f64>, Vec<SupportedConeT<f64>>) {
        let (mut rows, mut cols, mut vals) = (Vec::new(), Vec::new(), Vec::new());
        let mut b = Vec::new();
        for (scale, e) in self.svec_entries() {
            let row = b.len();
            b.push(scale * e.constant);
            for &(v, k) in &e.terms {
                rows.push(row);
                cols.push(v);
                vals.push(-scale * k);
            }
        }
        let cones = self
            .constraints
            .iter()
            .map(|con| match con.matrix.rows() {
                1 => SupportedConeT::NonnegativeConeT(1),
                n => SupportedConeT::PSDTriangleConeT(n),
            })
            .collect();
        let a = CscMatrix::new_from_triplets(b.len(), self.variables, rows, cols, vals);
        (a, b, cones)
    }
}

fn same_expr(a: &super::expr::AffineExpr, b: &super::expr::AffineExpr) -> bool {
    let scale = 1.0 + a.constant.abs();
    if (a.constant - b.constant).abs() > 1e-12 * scale {
        return false;
    }
    let mut x = a.clone();
    x.add_scaled(-1.0, b);
    x.terms.iter().all(|&(_, c)| c.abs() <= 1e-12 * scale.max(1.0))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lmi::VarSpace;
    use nalgebra::DMatrix;

    /// Maximising t subject to C - t I >= 0 gives lambda_min(C): checks the svec convention
    /// (upper triangle by columns, sqrt 2 off the diagonal) against an eigenvalue routine.
    #[test]
    fn max_t_under_c_minus_t_i_is_lambda_min() {
        for settings in [SolverSettings::ACCURATE, SolverSettings::DENSE] {
            max_t_is_lambda_min(settings);
        }
    }

    fn max_t_is_lambda_min(settings: SolverSettings) {
        let c = DMatrix::from_row_slice(
            4,
            4,
            &[
                4.0, 1.0, -2.0, 0.5, //
                1.0, 3.0, 0.3, -1.0, //
                -2.0, 0.3, 5.0, 0.7, //
                0.5, -1.0, 0.7, 2.0,
            ],
        );
        let mut vs = VarSpace::new();
        let t = vs.scalar();
        let mut p = LmiProblem::new(vs.count());
        let ti = AffineMatrix::diagonal(4, &crate::lmi::AffineExpr::var(t));
        p.psd(AffineMatrix::constant(&c).minus(&ti));
        p.minimize(t, -1.0);
        let sol = p.solve(settings);
        assert_eq!(sol.verdict, Verdict::Candidate, "{settings:?}");
        let lmin = c.symmetric_eigenvalues().min();
        // Clarabel's default tolerances are 1e-8 relative on a problem of unit scale, the dense
        // method's 1e-6 (gap) and 1e-7 (residuals).
        assert!((sol.x[t] - lmin).abs() < 1e-5, "{settings:?}: {} vs {}", sol.x[t], lmin);
    }

    #[test]
    fn contradictory_constraints_are_reported_infeasible() {
        let mut vs = VarSpace::new();
        let x = vs.symmetric(2);
        let mut p = LmiProblem::new(vs.count());
        // X >= I and X <= -I cannot both hold.
        p.psd(x.clone().minus(&AffineMatrix::identity(2, 1.0)));
        p.psd(AffineMatrix::identity(2, -1.0).minus(&x));
        assert_eq!(p.solve(SolverSettings::ACCURATE).verdict, Verdict::Infeasible);
        // The dense method never says "infeasible": it gives up, well before its iteration limit.
        let dense = p.solve(SolverSettings::DENSE);
        assert_eq!(dense.verdict, Verdict::Undecided);
        assert!(
            dense.report.iterations < SolverSettings::DENSE.accuracy.max_iter,
            "{}",
            dense.report.iterations
        );
    }
}
