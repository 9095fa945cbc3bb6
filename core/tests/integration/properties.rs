//! Property tests: random valid specifications never panic and give either certified gains (whose
//! certificate holds) or an infeasibility report; invalid ones give the field-named error.

use pdc_core::from_json;
use pdc_core::{synthesize, Outcome};
use pdc_core::{DelaySpec, ErrorBox, InputLimit, ObserverSpec, Specification, VelocityBounds};
use proptest::prelude::*;

fn valid_spec() -> impl Strategy<Value = Specification> {
    (
        (0.005f64..0.5, 0.0f64..1.5, 0.1f64..5.0),
        (0.02f64..0.5, 0.02f64..0.5, 0.1f64..3.0),
        (0.0f64..0.5, 0.5f64..50.0, prop::array::uniform3(-1.0f64..1.0)),
        (0.0f64..1.0, 0.0f64..0.3, any::<bool>()),
    )
        .prop_map(|((v_min, dv, w_max), (x, y, theta), (gamma, sigma2, frac), (alpha, tau, in_box))| {
            Specification {
                velocity_bounds: VelocityBounds { v_min, v_max: v_min + dv, w_max },
                error_box: ErrorBox { x, y, theta },
                decay_rate: gamma,
                input_limit: InputLimit {
                    sigma_squared: sigma2,
                    initial_error: [frac[0] * x, frac[1] * y, frac[2] * theta],
                },
                observer: ObserverSpec { decay_rate: alpha },
                delay: DelaySpec { tau, predictor_gain: None },
                require_ellipsoid_in_box: in_box,
            }
        })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 12, ..ProptestConfig::default() })]

    #[test]
    fn valid_specs_are_certified_or_explained(spec in valid_spec()) {
        let valid = spec.clone().validate().expect("the strategy makes valid specifications");
        match synthesize(&valid) {
            Outcome::Certified(s) => {
                prop_assert!(s.certificate.holds);
                // The published numbers are proven exactly too (never Certified otherwise).
                prop_assert!(s.certificate.exact.holds, "{:?}", s.certificate.exact.failed);
                prop_assert_eq!(s.certificate.exact.checked, if spec.require_ellipsoid_in_box { 536 } else { 533 });
                prop_assert!(s.certificate.controller.lemma1_pairs.worst_margin >= s.certificate.controller.margin);
                prop_assert_eq!(s.controller.gains.len(), 16);
                if spec.require_ellipsoid_in_box {
                    prop_assert!(s.certificate.controller.ellipsoid_in_box.holds);
                }
            }
            Outcome::Infeasible(r) => {
                prop_assert!(!r.failed.is_empty());
                for f in &r.failed {
                    prop_assert!(!f.reason.is_empty());
                }
                if let Some(s2) = r.nearest_feasible.sigma_squared {
                    prop_assert!(s2.is_finite() && s2 > 0.0);
                }
                if let Some(g) = r.nearest_feasible.decay_rate {
                    prop_assert!(g >= 0.0 && g < spec.decay_rate.max(f64::MIN_POSITIVE));
                }
            }
            Outcome::Undecided(u) => {
                prop_assert!(!u.reason.is_empty() && !u.tried.is_empty(), "{:?}", u);
            }
        }
    }
}

/// One invalid value per field, with the field the error must name.
fn invalid() -> impl Strategy<Value = (usize, f64)> {
    (0usize..10, prop_oneof![Just(f64::NAN), Just(f64::INFINITY), Just(-1.0), Just(0.0), Just(1e9)])
}

fn break_field(spec: &mut Specification, which: usize, bad: f64) -> Option<&'static str> {
    // Values that happen to be valid for a field are skipped (e.g. 0 is a valid decay rate).
    let (field, ok_if): (&str, fn(f64) -> bool) = match which {
        0 => {
            spec.velocity_bounds.v_min = bad;
            ("velocity_bounds.v_min", |v| v > 0.0 && v <= 0.755)
        }
        1 => {
            spec.velocity_bounds.v_max = bad;
            ("velocity_bounds.v_max", |v| (0.0138..=1e3).contains(&v))
        }
        2 => {
            spec.velocity_bounds.w_max = bad;
            ("velocity_bounds.w_max", |v| v > 0.0 && v <= 1e3)
        }
        3 => {
            spec.error_box.x = bad;
            ("error_box.x", |v| (0.01..=1e3).contains(&v))
        }
        4 => {
            spec.error_box.theta = bad;
            ("error_box.theta", |v| (std::f64::consts::FRAC_PI_4..std::f64::consts::PI).contains(&v))
        }
        5 => {
            spec.decay_rate = bad;
            ("decay_rate", |v| (0.0..=1e3).contains(&v))
        }
        6 => {
            spec.input_limit.sigma_squared = bad;
            ("input_limit.sigma_squared", |v| v > 0.0 && v <= 1e3)
        }
        7 => {
            spec.input_limit.initial_error[2] = bad;
            ("input_limit.initial_error[2]", |v| v.abs() <= std::f64::consts::FRAC_PI_2)
        }
        8 => {
            spec.observer.decay_rate = bad;
            ("observer.decay_rate", |v| (0.0..=1e3).contains(&v))
        }
        _ => {
            spec.delay.tau = bad;
            ("delay.tau", |v| (0.0..=1e3).contains(&v))
        }
    };
    (!ok_if(bad)).then_some(field)
}

proptest! {
    #[test]
    fn invalid_specs_name_the_field((which, bad) in invalid()) {
        let mut spec: Specification = from_json(include_str!("../../../fixtures/paper/request.json")).unwrap();
        if let Some(field) = break_field(&mut spec, which, bad) {
            let err = spec.validate().unwrap_err();
            prop_assert_eq!(err.field, field);
        }
    }

    #[test]
    fn arbitrary_text_never_panics_the_parser(text in ".{0,200}") {
        match from_json::<Specification>(&text) {
            Ok(spec) => { let _ = spec.validate(); }
            Err(e) => prop_assert!(!e.reason.is_empty()),
        }
    }
}
