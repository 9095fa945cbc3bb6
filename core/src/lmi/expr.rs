//! Affine matrix expressions over scalar decision variables.
//!
//! An LMI is written the way it reads on paper (`X A' + A X - M' B' - B M + gamma X`) by
//! combining [`AffineMatrix`] values with constant matrices. Each entry is an [`AffineExpr`]:
//! a constant plus a sparse combination of decision variables. This keeps the lemma code close
//! to the paper while the solver translation (see [`super::problem`]) stays generic.

use nalgebra::DMatrix;

/// Index of a scalar decision variable.
pub(crate) type Var = usize;

/// `constant + sum coeff * x[var]`, with at most one term per variable after [`Self::compact`].
#[derive(Clone, Debug, Default, PartialEq)]
pub(crate) struct AffineExpr {
    pub constant: f64,
    pub terms: Vec<(Var, f64)>,
}

impl AffineExpr {
    pub(crate) fn constant(c: f64) -> Self {
        Self { constant: c, terms: Vec::new() }
    }

    pub(crate) fn var(v: Var) -> Self {
        Self { constant: 0.0, terms: vec![(v, 1.0)] }
    }

    /// `self += k * other`.
    pub(crate) fn add_scaled(&mut self, k: f64, other: &AffineExpr) {
        if k == 0.0 {
            return;
        }
        self.constant += k * other.constant;
        for &(v, c) in &other.terms {
            match self.terms.iter_mut().find(|(w, _)| *w == v) {
                Some((_, d)) => *d += k * c,
                None => self.terms.push((v, k * c)),
            }
        }
    }

    /// Drops exact zeros left by cancellation, so the solver sees the true sparsity.
    pub(crate) fn compact(&mut self) {
        self.terms.retain(|&(_, c)| c != 0.0);
    }

    /// The coefficient of `v` (0 where it does not appear).
    pub(crate) fn coefficient(&self, v: Var) -> f64 {
        self.terms.iter().filter(|t| t.0 == v).map(|t| t.1).sum()
    }

    /// Value at the point `x`.
    pub(crate) fn eval(&self, x: &[f64]) -> f64 {
        self.constant + self.terms.iter().map(|&(v, c)| c * x[v]).sum::<f64>()
    }
}

/// A dense matrix of affine expressions, row-major.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct AffineMatrix {
    rows: usize,
    cols: usize,
    data: Vec<AffineExpr>,
}

impl AffineMatrix {
    pub(crate) fn zeros(rows: usize, cols: usize) -> Self {
        Self { rows, cols, data: vec![AffineExpr::default(); rows * cols] }
    }

    pub(crate) fn from_fn(rows: usize, cols: usize, mut f: impl FnMut(usize, usize) -> AffineExpr) -> Self {
        let mut data = Vec::with_capacity(rows * cols);
        for r in 0..rows {
            for c in 0..cols {
                data.push(f(r, c));
            }
        }
        Self { rows, cols, data }
    }

    pub(crate) fn constant(m: &DMatrix<f64>) -> Self {
        Self::from_fn(m.nrows(), m.ncols(), |r, c| AffineExpr::constant(m[(r, c)]))
    }

    pub(crate) fn identity(n: usize, scale: f64) -> Self {
        Self::from_fn(n, n, |r, c| AffineExpr::constant(if r == c { scale } else { 0.0 }))
    }

    /// `e * I` for an affine scalar `e` (e.g. `t I` or `sigma^2 I` with `sigma^2` a variable).
    pub(crate) fn diagonal(n: usize, e: &AffineExpr) -> Self {
        Self::from_fn(n, n, |r, c| if r == c { e.clone() } else { AffineExpr::default() })
    }

    /// The variables any entry involves, sorted, each once.
    pub(crate) fn variables(&self) -> Vec<Var> {
        let mut vars: Vec<Var> = self.data.iter().flat_map(|e| e.terms.iter().map(|t| t.0)).collect();
        vars.sort_unstable();
        vars.dedup();
        vars
    }

    pub(crate) fn rows(&self) -> usize {
        self.rows
    }

    pub(crate) fn cols(&self) -> usize {
        self.cols
    }

    pub(crate) fn get(&self, r: usize, c: usize) -> &AffineExpr {
        &self.data[r * self.cols + c]
    }

    fn get_mut(&mut self, r: usize, c: usize) -> &mut AffineExpr {
        &mut self.data[r * self.cols + c]
    }

    pub(crate) fn transpose(&self) -> Self {
        Self::from_fn(self.cols, self.rows, |r, c| self.get(c, r).clone())
    }

    /// `self + k * other`.
    pub(crate) fn plus_scaled(mut self, k: f64, other: &AffineMatrix) -> Self {
        assert_eq!((self.rows, self.cols), (other.rows, other.cols), "shape");
        for (a, b) in self.data.iter_mut().zip(&other.data) {
            a.add_scaled(k, b);
        }
        self
    }

    pub(crate) fn plus(self, other: &AffineMatrix) -> Self {
        self.plus_scaled(1.0, other)
    }

    pub(crate) fn minus(self, other: &AffineMatrix) -> Self {
        self.plus_scaled(-1.0, other)
    }

    pub(crate) fn scaled(mut self, k: f64) -> Self {
        for e in &mut self.data {
            e.constant *= k;
            e.terms.iter_mut().for_each(|(_, c)| *c *= k);
        }
        self
    }

    /// `C * self` for a constant `C`.
    pub(crate) fn lmul(&self, c: &DMatrix<f64>) -> Self {
        assert_eq!(c.ncols(), self.rows, "shape");
        let mut out = Self::zeros(c.nrows(), self.cols);
        for i in 0..c.nrows() {
            for k in 0..self.rows {
                let cik = c[(i, k)];
                for j in 0..self.cols {
                    out.get_mut(i, j).add_scaled(cik, self.get(k, j));
                }
            }
        }
        out
    }

    /// `self * C` for a constant `C`.
    pub(crate) fn rmul(&self, c: &DMatrix<f64>) -> Self {
        assert_eq!(self.cols, c.nrows(), "shape");
        let mut out = Self::zeros(self.rows, c.ncols());
        for i in 0..self.rows {
            for k in 0..self.cols {
                for j in 0..c.ncols() {
                    out.get_mut(i, j).add_scaled(c[(k, j)], self.get(i, k));
                }
            }
        }
        out
    }

    /// Assembles a block matrix; every block in a block row has the same number of rows.
    pub(crate) fn block(blocks: &[&[&AffineMatrix]]) -> Self {
        let rows: usize = blocks.iter().map(|row| row[0].rows).sum();
        let cols: usize = blocks[0].iter().map(|b| b.cols).sum();
        let mut out = Self::zeros(rows, cols);
        let mut r0 = 0;
        for row in blocks {
            let mut c0 = 0;
            for b in *row {
                assert_eq!(b.rows, row[0].rows, "block rows");
                for r in 0..b.rows {
                    for c in 0..b.cols {
                        *out.get_mut(r0 + r, c0 + c) = b.get(r, c).clone();
                    }
                }
                c0 += b.cols;
            }
            assert_eq!(c0, cols, "block cols");
            r0 += row[0].rows;
        }
        out
    }

    pub(crate) fn compact(&mut self) {
        self.data.iter_mut().for_each(AffineExpr::compact);
    }

    /// Value at the point `x`.
    #[cfg(test)]
    fn eval(&self, x: &[f64]) -> DMatrix<f64> {
        DMatrix::from_fn(self.rows, self.cols, |r, c| self.get(r, c).eval(x))
    }
}

/// Hands out decision variables and shapes them into matrices.
#[derive(Debug, Default)]
pub(crate) struct VarSpace {
    count: usize,
}

impl VarSpace {
    pub(crate) fn new() -> Self {
        Self::default()
    }

    pub(crate) fn count(&self) -> usize {
        self.count
    }

    pub(crate) fn scalar(&mut self) -> Var {
        self.count += 1;
        self.count - 1
    }

    /// A full `rows x cols` matrix of fresh variables.
    pub(crate) fn matrix(&mut self, rows: usize, cols: usize) -> AffineMatrix {
        AffineMatrix::from_fn(rows, cols, |_, _| AffineExpr::var(self.scalar()))
    }

    /// A symmetric `n x n` matrix whose entries are free where `pattern(r, c)` is true (and zero
    /// elsewhere); one variable per entry of the upper triangle.
    pub(crate) fn symmetric_with(
        &mut self,
        n: usize,
        pattern: impl Fn(usize, usize) -> bool,
    ) -> AffineMatrix {
        let mut upper = vec![None; n * n];
        for c in 0..n {
            for r in 0..=c {
                if pattern(r, c) {
                    upper[r * n + c] = Some(self.scalar());
                }
            }
        }
        AffineMatrix::from_fn(n, n, |r, c| {
            let (a, b) = if r <= c { (r, c) } else { (c, r) };
            upper[a * n + b].map_or_else(AffineExpr::default, AffineExpr::var)
        })
    }

    pub(crate) fn symmetric(&mut self, n: usize) -> AffineMatrix {
        self.symmetric_with(n, |_, _| true)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn products_match_dense_arithmetic() {
        let mut vs = VarSpace::new();
        let x = vs.matrix(2, 3);
        let c = DMatrix::from_row_slice(2, 2, &[1.0, 2.0, -3.0, 0.5]);
        let d = DMatrix::from_row_slice(3, 1, &[0.25, -1.0, 4.0]);
        let point: Vec<f64> = (0..vs.count()).map(|k| k as f64 - 2.5).collect();
        let xv = x.eval(&point);
        let got = x.lmul(&c).rmul(&d).eval(&point);
        let want = &c * &xv * &d;
        assert!((got - want).norm() < 1e-12);
        let sum = x.clone().plus_scaled(2.0, &x).eval(&point);
        assert!((sum - 3.0 * &xv).norm() < 1e-12);
    }

    #[test]
    fn symmetric_variables_are_shared_across_the_diagonal() {
        let mut vs = VarSpace::new();
        let s = vs.symmetric_with(3, |r, c| !(r == 0 && c > 0));
        assert_eq!(vs.count(), 4);
        assert_eq!(s.get(1, 2), s.get(2, 1));
        assert_eq!(s.get(0, 1), &AffineExpr::default());
    }
}
