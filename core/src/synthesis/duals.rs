//! The solves refutations are made from: solver side, nothing of it is trusted; the certificate
//! ([`crate::certificate::refutation`]) checks what comes of them, and never solves itself.

/// A solver's dual point with its conditions, for timing [`refute`](crate::certificate::refutation::refute) from outside the crate
/// (`core/benches/refutation.rs`). It solves with the LMI layer, which the certificate itself
/// never does: it is support for benchmarks, not part of the proof.
#[doc(hidden)]
pub(crate) mod bench_support {
    use crate::certificate::refutation::{refute, Refutation, RefutationKind, RefutedConditions};
    use crate::lmi::{SolverSettings, Verdict};
    use crate::synthesis::pdc::{ControllerProblem, Encoding, SigmaSquared};

    pub struct DualInput {
        pub kind: RefutationKind,
        pub conditions: RefutedConditions,
        pub z: Vec<f64>,
    }

    impl DualInput {
        /// Solves `problem` in the full encoding: a bound from an optimum of a smallest-sigma^2
        /// problem, a Farkas ray where the solver says infeasible; `None` otherwise.
        pub fn solve(problem: &ControllerProblem, settings: SolverSettings) -> Option<Self> {
            let (lmi, _) = problem.build(Encoding::Full)?;
            let sol = lmi.solve(settings);
            let kind = match (sol.verdict, problem.sigma_squared) {
                (Verdict::Candidate, SigmaSquared::Minimize) => RefutationKind::SigmaSquaredBound,
                (Verdict::Infeasible, _) => RefutationKind::Infeasible,
                _ => return None,
            };
            let lemma2 = problem.sigma_squared != SigmaSquared::Unconstrained;
            let conditions = RefutedConditions::new(
                &problem.polytope.premises,
                problem.decay_rate,
                lemma2.then_some(problem.initial_error),
                problem.ellipsoid_box,
            );
            Some(Self { kind, conditions, z: sol.z })
        }

        pub fn refute(&self) -> Result<Refutation, String> {
            refute(self.kind, self.conditions.clone(), &self.z)
        }
    }
}

/// The solve a refutation of Lemma 1 alone is made from (solver side: nothing of it is trusted,
/// [`refute`](crate::certificate::refutation::refute) checks what comes of it).
pub(crate) mod lemma1_ray {
    use crate::lmi::{AffineExpr, AffineMatrix, SolverReport, SolverSettings, Verdict};
    use crate::synthesis::pdc::{ControllerProblem, Encoding, MarginChoice, SigmaSquared};

    /// The shift that keeps the ray inside its face first tried (relative to the ray's
    /// normalisation `sum_ij tr Z_ij + z_t = 1`): well above the solver's dual residual (~1e-9),
    /// below the room inside the face near the largest decay rate (1e-7 leaves none on the
    /// paper's polytope 2% past it): see [`solve`].
    pub(crate) const SHIFT: f64 = 1e-8;

    /// A solve of Lemma 1 alone's largest margin, on its face.
    pub(crate) struct Ray {
        /// The dual point in the refutation's layout (svec order, 3x3 blocks, zero first rows and
        /// columns), without the `t <= 1` entry.
        pub z: Vec<f64>,
        /// The largest margin the solve reached (where `verdict` is a candidate).
        pub margin: Option<f64>,
        pub verdict: Verdict,
        pub report: SolverReport,
    }

    /// Lemma 1 alone's largest margin (`max t` subject to `X >= I`, `-N_ij >= t I`, `t <= 1`),
    /// its X floor and Tuan conditions restricted to rows and columns 1..2: every Farkas ray lies
    /// on that face (see `Shape` in `certificate::refutation::construction`), so the restricted
    /// problem's dual is a ray with exact zeros there, where the full problem's dual is only near
    /// them (a solver converges to a face at the square root of its tolerance). The dual is kept `shift` inside (every restricted
    /// block at least `shift I`, `z_t` at least `shift`). Where the margin is negative, the dual
    /// without `z_t` is a Farkas ray of Lemma 1 at any margin below `-t`: its X and M equations
    /// are homogeneous and `m sum_ij tr Z_ij + tr Z_floor > 0`.
    pub(crate) fn solve(problem: &ControllerProblem, settings: SolverSettings, shift: f64) -> Option<Ray> {
        let roomy = ControllerProblem {
            sigma_squared: SigmaSquared::Unconstrained,
            ellipsoid_box: None,
            margin: MarginChoice::Largest,
            ..problem.clone()
        };
        let (mut lmi, layout) = roomy.build(Encoding::Full)?;
        let t = layout.margin?;
        for c in &mut lmi.constraints {
            if c.matrix.rows() == 3 {
                let m = &c.matrix;
                c.matrix = AffineMatrix::from_fn(2, 2, |r, cc| m.get(r + 1, cc + 1).clone());
            }
        }
        // X_00, M_j's first row and M_j[1][0] now enter no condition: left out (free variables of
        // no condition leave the dense method's Newton system singular).
        let mut used = vec![false; lmi.variables];
        for &(v, _) in &lmi.objective {
            used[v] = true;
        }
        for c in &lmi.constraints {
            let n = c.matrix.rows();
            for (r, cc) in (0..n).flat_map(|r| (0..n).map(move |cc| (r, cc))) {
                for &(v, k) in &c.matrix.get(r, cc).terms {
                    used[v] |= k != 0.0;
                }
            }
        }
        let mut index = vec![usize::MAX; lmi.variables];
        let mut kept = 0;
        for (v, u) in used.iter().enumerate() {
            if *u {
                index[v] = kept;
                kept += 1;
            }
        }
        let renumber = |e: &AffineExpr| AffineExpr {
            constant: e.constant,
            terms: e.terms.iter().filter(|(_, k)| *k != 0.0).map(|&(v, k)| (index[v], k)).collect(),
        };
        for c in &mut lmi.constraints {
            let m = &c.matrix;
            c.matrix = AffineMatrix::from_fn(m.rows(), m.cols(), |r, cc| renumber(m.get(r, cc)));
        }
        lmi.objective = lmi.objective.iter().map(|&(v, k)| (index[v], k)).collect();
        lmi.variables = kept;
        let t = index[t];
        lmi.dual_interior = lmi.constraints.iter().map(|c| vec![shift; c.matrix.rows()]).collect();
        let sol = lmi.solve(settings);
        let margin = sol.x.get(t).copied();
        if sol.z.len() != 3 * (lmi.constraints.len() - 1) + 1 {
            return Some(Ray { z: Vec::new(), margin, verdict: sol.verdict, report: sol.report });
        }
        // 2x2 svec (0,0), (0,1), (1,1) into 3x3 svec (0,0), (0,1), (1,1), (0,2), (1,2), (2,2) at
        // (1,1), (1,2), (2,2).
        let z = sol.z[..sol.z.len() - 1].chunks(3).flat_map(|b| [0.0, 0.0, b[0], 0.0, b[1], b[2]]).collect();
        Some(Ray { z, margin, verdict: sol.verdict, report: sol.report })
    }
}
