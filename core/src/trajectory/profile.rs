//! The speed profile along one segment under the friction ellipse (paper Section 2.3.2).
//!
//! On a fine grid of the Bezier parameter: the curvature limit `v <= sqrt(a_r,max / |kappa|)`,
//! then a forward pass (accelerate from v_start) and a backward pass (decelerate into v_end).
//! Between two nodes the tangential acceleration is constant, `(v_b^2 - v_a^2) / (2 ds)`, and each
//! pass keeps it inside the ellipse at *both* ends of the interval,
//! `|a_t| <= a_t,max sqrt(1 - (v^2 kappa / a_r,max)^2)`, so the ellipse holds at every node.

use super::bezier::Bezier;

/// Grid intervals per segment. Travel time converges as O(1/N^2); the tests check it.
pub(crate) const DEFAULT_INTERVALS: usize = 4000;

/// Acceleration limits of the robot.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Limits {
    pub tangential: f64,
    pub radial: f64,
}

impl Limits {
    /// Tangential acceleration the ellipse leaves at speed^2 `v2` on curvature `kappa`.
    fn available(&self, v2: f64, kappa: f64) -> f64 {
        let r = v2 * kappa.abs() / self.radial;
        self.tangential * (1.0 - r * r).max(0.0).sqrt()
    }
}

/// Nodes of the profile: parameter, arc length, speed^2, curvature, and time.
#[derive(Clone, Debug, Default)]
pub(crate) struct Profile {
    pub eta: Vec<f64>,
    pub s: Vec<f64>,
    pub v2: Vec<f64>,
    pub kappa: Vec<f64>,
    pub t: Vec<f64>,
}

/// Why a profile cannot be built.
#[derive(Clone, Debug, PartialEq)]
pub(crate) enum ProfileError {
    /// The start speed is above what the curve and limits allow at the start (max speed given).
    StartTooFast(f64),
    /// The end speed cannot be reached (or is above the curvature limit); the reachable maximum.
    EndUnreachable(f64),
    /// Zero speed on two consecutive nodes: the robot would never arrive.
    Stalls,
    /// The curve stops and turns on the spot (zero tangent): no finite curvature.
    Cusp,
}

impl Limits {
    /// Largest speed^2 `x` in `[base, hi]` reachable from speed^2 `base` over `ds` on curvature
    /// `kappa`: `x - base <= 2 ds a_t sqrt(1 - (x |kappa| / a_r)^2)`.
    ///
    /// Closed form, not a search: with `c = 2 ds a_t` and `q = |kappa| / a_r`, the left side
    /// minus the right increases in `x` on `[base, 1/q]`, from at most 0 to at least 0, so the
    /// answer is its root there, the larger root of the squared equation
    /// `(1 + c^2 q^2) x^2 - 2 base x + base^2 - c^2 = 0`. (A 60-step bisection at every node took
    /// 85% of planning: ~1 s for 64 segments.) Past `1/q` the ellipse leaves no tangential
    /// acceleration, so from `q base >= 1` nothing above `base` is reachable.
    fn largest_reachable(&self, base: f64, hi: f64, ds: f64, kappa: f64) -> f64 {
        let (c, q) = (2.0 * ds * self.tangential, kappa.abs() / self.radial);
        if q * base >= 1.0 {
            return base;
        }
        let a = 1.0 + c * c * q * q;
        let root = (base + c * (a - q * q * base * base).max(0.0).sqrt()) / a;
        root.clamp(base, hi)
    }
}

/// One pass over the nodes in `order`, starting from speed^2 `v2_start`, never above `cap`.
fn pass(cap: &[f64], kappa: &[f64], ds: &[f64], limits: &Limits, v2_start: f64, forward: bool) -> Vec<f64> {
    let n = cap.len();
    let mut v2 = vec![0.0; n];
    let idx = |k: usize| if forward { k } else { n - 1 - k };
    v2[idx(0)] = v2_start.min(cap[idx(0)]);
    for k in 0..n - 1 {
        let (a, b) = (idx(k), idx(k + 1));
        let step = ds[a.min(b)];
        let base = v2[a];
        let reach = (base + 2.0 * step * limits.available(base, kappa[a])).min(cap[b]);
        v2[b] = if reach <= base { reach } else { limits.largest_reachable(base, reach, step, kappa[b]) };
    }
    v2
}

impl Profile {
    pub(crate) fn build(
        curve: &Bezier,
        limits: &Limits,
        v_start: f64,
        v_end: f64,
        intervals: usize,
    ) -> Result<Self, ProfileError> {
        let n = intervals + 1;
        let eta: Vec<f64> = (0..n).map(|k| k as f64 / intervals as f64).collect();
        let points: Vec<_> = eta.iter().map(|&e| curve.at(e)).collect();
        let kappa: Vec<f64> = points.iter().map(|p| p.curvature()).collect();
        if kappa.iter().any(|k| !k.is_finite()) {
            return Err(ProfileError::Cusp);
        }
        let ds: Vec<f64> = eta.windows(2).map(|w| curve.arc_length(w[0], w[1])).collect();
        let mut s = vec![0.0; n];
        for k in 1..n {
            s[k] = s[k - 1] + ds[k - 1];
        }
        let cap: Vec<f64> =
            kappa.iter().map(|k| if *k == 0.0 { f64::INFINITY } else { limits.radial / k.abs() }).collect();
        let (vs2, ve2) = (v_start * v_start, v_end * v_end);
        let fwd = pass(&cap, &kappa, &ds, limits, vs2, true);
        let bwd = pass(&cap, &kappa, &ds, limits, ve2, false);
        let v2: Vec<f64> = fwd.iter().zip(&bwd).map(|(a, b)| a.min(*b)).collect();
        let tol = |x: f64| 1e-9 * (1.0 + x);
        if v2[0] < vs2 - tol(vs2) {
            return Err(ProfileError::StartTooFast(v2[0].sqrt()));
        }
        if v2[n - 1] < ve2 - tol(ve2) {
            return Err(ProfileError::EndUnreachable(v2[n - 1].sqrt()));
        }
        let mut t = vec![0.0; n];
        for k in 1..n {
            let vsum = v2[k - 1].sqrt() + v2[k].sqrt();
            if vsum <= 0.0 {
                return Err(ProfileError::Stalls);
            }
            t[k] = t[k - 1] + 2.0 * ds[k - 1] / vsum;
        }
        Ok(Self { eta, s, v2, kappa, t })
    }

    pub(crate) fn duration(&self) -> f64 {
        *self.t.last().unwrap_or(&0.0)
    }

    pub(crate) fn length(&self) -> f64 {
        *self.s.last().unwrap_or(&0.0)
    }

    /// Parameter, speed and tangential acceleration at time `t` (clamped to the segment), with
    /// constant acceleration inside each interval. `hint` is a node index at or before `t` (the
    /// previous answer's, when sampling forward in time), so a sweep costs O(1) per sample.
    pub(crate) fn at_time(&self, t: f64, hint: &mut usize) -> (f64, f64, f64) {
        let n = self.t.len();
        let t = t.clamp(0.0, self.duration());
        if *hint >= n - 1 || self.t[*hint] > t {
            *hint = self.t.partition_point(|&x| x <= t).saturating_sub(1);
        }
        while *hint < n - 2 && self.t[*hint + 1] <= t {
            *hint += 1;
        }
        let k = (*hint).min(n - 2);
        let (va, vb) = (self.v2[k].sqrt(), self.v2[k + 1].sqrt());
        let ds = self.s[k + 1] - self.s[k];
        let accel = if ds > 0.0 { (self.v2[k + 1] - self.v2[k]) / (2.0 * ds) } else { 0.0 };
        let tau = t - self.t[k];
        let v = (va + accel * tau).clamp(va.min(vb), va.max(vb));
        let ds_t = (va * tau + 0.5 * accel * tau * tau).clamp(0.0, ds);
        let frac = if ds > 0.0 { ds_t / ds } else { 0.0 };
        let eta = self.eta[k] + frac * (self.eta[k + 1] - self.eta[k]);
        (eta, v, accel)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The closed form against a plain bisection of the inequality (the former method), on
    /// random speeds, steps and curvatures: they agree to 1e-12 relative, and the answer
    /// satisfies the ellipse within rounding.
    #[test]
    fn closed_form_reach_equals_the_bisection() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand::rngs::StdRng::seed_from_u64(7);
        let bisect = |l: &Limits, base: f64, hi: f64, ds: f64, kappa: f64| {
            let ok = |x: f64| x - base <= 2.0 * ds * l.available(x, kappa);
            if ok(hi) {
                return hi;
            }
            let (mut lo, mut hi) = (base, hi);
            for _ in 0..200 {
                let mid = 0.5 * (lo + hi);
                if ok(mid) {
                    lo = mid
                } else {
                    hi = mid
                }
            }
            lo
        };
        for _ in 0..20_000 {
            let l = Limits { tangential: rng.random_range(0.05..3.0), radial: rng.random_range(0.05..3.0) };
            let kappa: f64 = if rng.random_bool(0.1) { 0.0 } else { rng.random_range(-20.0..20.0) };
            let ds = 10f64.powf(rng.random_range(-6.0..-1.0));
            let base = rng.random_range(0.0..1.5) * l.radial / kappa.abs().max(0.5);
            let hi = base + 2.0 * ds * l.available(base, kappa) * rng.random_range(0.5..2.0);
            if hi <= base {
                continue;
            }
            let (fast, slow) = (l.largest_reachable(base, hi, ds, kappa), bisect(&l, base, hi, ds, kappa));
            assert!((fast - slow).abs() <= 1e-12 * (1.0 + slow), "{fast} vs {slow}");
            assert!(fast - base <= 2.0 * ds * l.available(fast, kappa) + 1e-12 * (1.0 + fast));
        }
    }
}
