//! The reference trajectory (paper Section 2.3): endpoints, friction ellipse, convergence, the
//! paper's 1.73 m part, the fit to the polytope, and bad inputs.

use pdc_core::from_json;
use pdc_core::VelocityBounds;
use pdc_core::{fit, TrajectoryRequest};

fn paper() -> TrajectoryRequest {
    from_json(include_str!("../../../fixtures/trajectory/paper.json")).unwrap()
}

fn angle_diff(a: f64, b: f64) -> f64 {
    pdc_core::angle::wrap(a - b).abs()
}

#[test]
fn segments_start_and_end_where_and_how_the_request_says() {
    for d in [None, Some(1.0), Some(0.4)] {
        let mut req = paper();
        for s in &mut req.segments {
            s.d_start = d;
            s.d_end = d;
        }
        let traj = req.plan().unwrap();
        let report = traj.report();
        let mut t0 = 0.0;
        for (seg, summary) in req.segments.iter().zip(&report.segments) {
            for (t, w) in [(t0, &seg.start), (t0 + summary.duration, &seg.end)] {
                let s = traj.sample(t);
                assert!((s.x - w.x).abs() < 1e-9 && (s.y - w.y).abs() < 1e-9, "{d:?} position at {t}");
                assert!(angle_diff(s.theta, w.theta) < 1e-9, "{d:?} heading at {t}");
                // Speeds at segment ends: exact at the ends of the profile.
                assert!((s.v - w.v).abs() < 1e-9, "{d:?} speed at {t}: {} vs {}", s.v, w.v);
            }
            t0 += summary.duration;
        }
        assert!((report.duration - t0).abs() < 1e-9);
        let last = report.samples.last().unwrap();
        assert!((last.t - report.duration).abs() < 1e-12);
    }
}

/// (a_t / a_t,max)^2 + (a_r / a_r,max)^2 <= 1 at every sample. a_t by central differences of
/// the sampled speed, a_r = v w. Tolerance 0.5%: the profile holds the ellipse exactly at its
/// grid nodes; between them the curvature is interpolated (grid of 4000 per segment) and the
/// central difference averages the acceleration over 20 ms.
#[test]
fn the_friction_ellipse_holds_at_every_sample() {
    let req = paper();
    let report = req.plan().unwrap().report();
    let (at, ar) = (req.max_tangential_acceleration, req.max_radial_acceleration);
    let mut worst: f64 = 0.0;
    for w in report.samples.windows(3) {
        let a_t = (w[2].v - w[0].v) / (w[2].t - w[0].t);
        let a_r = w[1].v * w[1].w;
        worst = worst.max((a_t / at).powi(2) + (a_r / ar).powi(2));
    }
    assert!(worst <= 1.005, "worst ellipse value {worst}");
    // And the limits are actually used: the profile is not trivially slow.
    assert!(worst > 0.95, "worst ellipse value {worst}");
}

#[test]
fn the_travel_time_converges_as_the_grid_is_refined() {
    let req = paper();
    let t: Vec<f64> =
        [500, 1000, 2000, 4000, 8000].iter().map(|&n| req.plan_with(n).unwrap().duration()).collect();
    let diffs: Vec<f64> = t.windows(2).map(|w| (w[1] - w[0]).abs()).collect();
    for w in diffs.windows(2) {
        assert!(w[1] < 0.6 * w[0] + 1e-9, "not converging: {t:?}");
    }
    assert!(diffs[3] < 1e-3, "{t:?}");
}

/// The paper's first part has length 1.73 m (Section 2.3); a d_start = d_end giving it exists,
/// near 1 as the notes found.
#[test]
fn the_papers_1_73_m_part_exists() {
    let length = |d: f64| {
        let mut req = paper();
        req.segments.truncate(1);
        req.segments[0].d_start = Some(d);
        req.segments[0].d_end = Some(d);
        req.plan().unwrap().length()
    };
    let (mut lo, mut hi) = (0.3, 2.0);
    assert!(length(lo) < 1.73 && length(hi) > 1.73);
    for _ in 0..50 {
        let mid = 0.5 * (lo + hi);
        if length(mid) < 1.73 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    assert!((length(lo) - 1.73).abs() < 1e-6);
    assert!((0.9..1.1).contains(&lo), "d = {lo}");
}

#[test]
fn the_reference_is_checked_against_the_polytope_and_slowed_to_fit() {
    let mut req = paper();
    for s in &mut req.segments {
        s.d_start = Some(1.0);
        s.d_end = Some(1.0);
    }
    let traj = req.plan().unwrap();
    let polytope = VelocityBounds { v_min: 0.0138, v_max: 0.755, w_max: 2.5529 };
    let f = fit(&traj.bounds(), &polytope);
    assert!(!f.fits);
    assert!(f.w_above_max > 0.0 && f.v_below_min == 0.0);
    let k = f.slow_down_factor.expect("slowing down fits this reference");
    assert!(k > 0.0 && k < 1.0);
    let slowed = traj.clone().slowed(k).bounds();
    assert!(slowed.w_max <= polytope.w_max * (1.0 + 1e-12) && slowed.v_max <= polytope.v_max * (1.0 + 1e-12));
    assert!(slowed.v_min >= polytope.v_min);
    assert!(fit(&slowed, &polytope).v_above_max < 1e-12);
    // Slowing down scales time by 1/k.
    assert!((traj.clone().slowed(k).duration() - traj.duration() / k).abs() < 1e-9);
    // A reference slower than the polytope's v_min cannot be fixed by slowing down.
    let slow = VelocityBounds { v_min: 0.05, ..polytope };
    assert_eq!(fit(&traj.bounds(), &slow).slow_down_factor, None);
}

#[test]
fn bad_trajectories_name_the_field() {
    type Mutation = Box<dyn Fn(&mut TrajectoryRequest)>;
    let cases: Vec<(Mutation, &str)> = vec![
        (Box::new(|r| r.segments[0].end = r.segments[0].start.clone()), "segments[0]"),
        (Box::new(|r| r.segments[1].start.x = f64::NAN), "segments[1].start.x"),
        (Box::new(|r| r.max_tangential_acceleration = -0.5), "max_tangential_acceleration"),
        (Box::new(|r| r.max_radial_acceleration = 0.0), "max_radial_acceleration"),
        (Box::new(|r| r.sample_period = 0.0), "sample_period"),
        (Box::new(|r| r.sample_period = 1e-7), "sample_period"),
        (Box::new(|r| r.segments.clear()), "segments"),
        (Box::new(|r| r.segments[1].start.y = 0.9), "segments[1].start"),
        (Box::new(|r| r.segments[0].d_start = Some(-1.0)), "segments[0].d_start"),
        (
            Box::new(|r| {
                r.segments.truncate(1);
                r.segments[0].end.v = 5.0
            }),
            "segments[0].end.v",
        ),
        (Box::new(|r| r.segments[0].start.v = -0.1), "segments[0].start.v"),
    ];
    for (mutate, field) in cases {
        let mut r = paper();
        mutate(&mut r);
        let err = r.plan().unwrap_err();
        assert_eq!(err.field, field, "{err}");
    }
}
