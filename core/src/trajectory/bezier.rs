//! The cubic Bezier curve of one segment (paper Eqs. 5-8).

use nalgebra::Vector2;

/// A cubic Bezier from `p0` heading `theta_start` to `p3` heading `theta_end`, with control points
/// `p1 = p0 + d_start (cos, sin) theta_start` and `p2 = p3 - d_end (cos, sin) theta_end`.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct Bezier {
    pub p: [Vector2<f64>; 4],
}

/// Position, first and second derivative with respect to the parameter eta.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Point {
    pub pos: Vector2<f64>,
    pub d1: Vector2<f64>,
    pub d2: Vector2<f64>,
}

impl Point {
    /// Signed curvature (Eq. 8).
    pub(crate) fn curvature(&self) -> f64 {
        let speed = self.d1.norm();
        (self.d1.x * self.d2.y - self.d1.y * self.d2.x) / (speed * speed * speed)
    }

    /// Heading of the tangent.
    pub(crate) fn heading(&self) -> f64 {
        self.d1.y.atan2(self.d1.x)
    }
}

impl Bezier {
    pub(crate) fn new(start: (f64, f64, f64), end: (f64, f64, f64), d_start: f64, d_end: f64) -> Self {
        let p0 = Vector2::new(start.0, start.1);
        let p3 = Vector2::new(end.0, end.1);
        let p1 = p0 + d_start * Vector2::new(start.2.cos(), start.2.sin());
        let p2 = p3 - d_end * Vector2::new(end.2.cos(), end.2.sin());
        Self { p: [p0, p1, p2, p3] }
    }

    pub(crate) fn at(&self, eta: f64) -> Point {
        let [p0, p1, p2, p3] = self.p;
        let u = 1.0 - eta;
        let pos =
            p0 * (u * u * u) + p1 * (3.0 * eta * u * u) + p2 * (3.0 * eta * eta * u) + p3 * (eta * eta * eta);
        let d1 = ((p1 - p0) * (u * u) + (p2 - p1) * (2.0 * eta * u) + (p3 - p2) * (eta * eta)) * 3.0;
        let d2 = ((p2 - p1 * 2.0 + p0) * u + (p3 - p2 * 2.0 + p1) * eta) * 6.0;
        Point { pos, d1, d2 }
    }

    /// Arc length between two parameters, by 5-point Gauss-Legendre (exact enough for a
    /// polynomial speed on a fine grid: the error is O(h^10)).
    pub(crate) fn arc_length(&self, a: f64, b: f64) -> f64 {
        const X: [f64; 5] = [
            0.0,
            -0.538_469_310_105_683,
            0.538_469_310_105_683,
            -0.906_179_845_938_664,
            0.906_179_845_938_664,
        ];
        const W: [f64; 5] = [
            0.568_888_888_888_889,
            0.478_628_670_499_366,
            0.478_628_670_499_366,
            0.236_926_885_056_189,
            0.236_926_885_056_189,
        ];
        let (m, h) = (0.5 * (a + b), 0.5 * (b - a));
        X.iter().zip(W).map(|(x, w)| w * self.at(m + h * x).d1.norm()).sum::<f64>() * h
    }

    /// Bending energy `integral kappa^2 ds`, the fairness measure used to choose control distances.
    pub(crate) fn bending_energy(&self) -> f64 {
        const N: usize = 200;
        (0..N)
            .map(|k| {
                let (a, b) = (k as f64 / N as f64, (k + 1) as f64 / N as f64);
                let mid = self.at(0.5 * (a + b));
                let kappa = mid.curvature();
                kappa * kappa * mid.d1.norm() * (b - a)
            })
            .sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn derivatives_match_finite_differences() {
        let b = Bezier::new((0.4, 0.7, -1.2), (1.5, 0.9, 0.3), 0.8, 0.6);
        let h = 1e-6;
        for eta in [0.1, 0.5, 0.93] {
            let (lo, mid, hi) = (b.at(eta - h), b.at(eta), b.at(eta + h));
            assert!(((hi.pos - lo.pos) / (2.0 * h) - mid.d1).norm() < 1e-6);
            assert!(((hi.d1 - lo.d1) / (2.0 * h) - mid.d2).norm() < 1e-5);
        }
        // A circle-like check of the curvature sign: turning left is positive.
        let left = Bezier::new((0.0, 0.0, 0.0), (1.0, 1.0, std::f64::consts::FRAC_PI_2), 0.55, 0.55);
        assert!(left.at(0.5).curvature() > 0.0);
    }
}
