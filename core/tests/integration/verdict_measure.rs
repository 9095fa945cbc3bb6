//! Measurements behind the verification's verdict, printed and held to what docs/method.md reports
//! (run with `--ignored --nocapture`, about a minute;
//! `SPECS=n` for more random specifications): per request, over its covered scenarios, the ideal
//! case's largest V(e(t)) / V(e(0)) and V / covered_level, its decay ratio and |u_B|, and the
//! prescribed case's time outside the error box and over the input limit.

use pdc_core::{make_table, Effort, Refusal, TableSpecification};
use rand::{rngs::StdRng, Rng, SeedableRng};
use serde_json::{json, Value};

fn report(request: &Value) -> Value {
    let request = TableSpecification::from_json(&request.to_string()).unwrap();
    match make_table(request, None, Effort { threads: 2 }) {
        Ok(t) => serde_json::to_value(t.verification()).unwrap(),
        Err(Refusal::VerificationFailed(f)) => {
            println!("  refused: {:?} {}", f.kind, f.reason);
            serde_json::to_value(&f.verification).unwrap()
        }
        Err(e) => {
            println!("  not made: {e:?}");
            Value::Null
        }
    }
}

fn summarise(name: &str, v: &Value) {
    if v.is_null() {
        return;
    }
    let s = &v["scenarios"];
    let level = s["level"].as_f64().unwrap();
    let list = s["list"].as_array().unwrap();
    let covered: Vec<&Value> = list.iter().filter(|x| x["covered"] == true).collect();
    let mx = |f: &dyn Fn(&Value) -> f64, l: &[&Value]| l.iter().map(|x| f(x)).fold(0.0, f64::max);
    let rise = mx(
        &|x| x["ideal"]["max_level"].as_f64().unwrap() / x["level"].as_f64().unwrap().max(1e-300),
        &covered,
    );
    let lvl = mx(&|x| x["ideal"]["max_level"].as_f64().unwrap() / level, &covered);
    let dec = mx(&|x| x["ideal"]["max_decay_ratio"].as_f64().unwrap(), &covered);
    let u = mx(&|x| x["ideal"]["max_feedback_input"].as_f64().unwrap(), &covered);
    let tb = mx(&|x| x["time_outside_error_box"].as_f64().unwrap(), &covered);
    let tu = mx(&|x| x["time_over_input_limit"].as_f64().unwrap(), &covered);
    let tb_all = mx(&|x| x["time_outside_error_box"].as_f64().unwrap(), &list.iter().collect::<Vec<_>>());
    let tu_all = mx(&|x| x["time_over_input_limit"].as_f64().unwrap(), &list.iter().collect::<Vec<_>>());
    let nb = covered.iter().filter(|x| x["time_outside_error_box"].as_f64().unwrap() > 0.0).count();
    let nu = covered.iter().filter(|x| x["time_over_input_limit"].as_f64().unwrap() > 0.0).count();
    println!(
        "{name}: covered {}/{} c*={level:.4} ideal: max V/V0 {rise:.9} max V/c* {lvl:.6} decay ratio {dec:.6} max|uB| {u:.4}; prescribed covered: box {tb:.3}s ({nb} scen) input {tu:.3}s ({nu} scen); all: box {tb_all:.3}s input {tu_all:.3}s; passed {}",
        covered.len(),
        list.len(),
        s["verdict"]["passed"]
    );
    // What docs/method.md reports as measured: from a covered start the ideal V never rises (beyond
    // the verdict's 1e-3 tolerance) and stays below c*, and a passed verdict had the prescribed
    // case inside the box and the input limit in every covered scenario.
    assert!(
        rise <= 1.0 + 1e-3 && lvl <= 1.0 + 1e-3 && dec <= 1.0 + 1e-3,
        "{name}: the ideal loop left the proof"
    );
    if s["verdict"]["passed"] == true {
        assert!(nb == 0 && nu == 0, "{name}: passed with time outside the box or over the limit");
    }
}

fn random_request(seed: u64) -> Value {
    let mut r = StdRng::seed_from_u64(seed);
    let (x, y, th) = (r.random_range(0.05..0.5), r.random_range(0.05..0.5), r.random_range(0.3..1.5));
    let v_min = r.random_range(0.01..0.1);
    let frac = [r.random_range(-0.5..0.5), r.random_range(-0.5..0.5), r.random_range(-0.5..0.5)];
    json!({
        "velocity_bounds": {"v_min": v_min, "v_max": v_min + r.random_range(0.3..1.0), "w_max": r.random_range(1.0..3.0)},
        "error_box": {"x": x, "y": y, "theta": th},
        "decay_rate": r.random_range(0.0..0.3),
        "input_limit": {"sigma_squared": r.random_range(5.0..50.0), "initial_error": [frac[0]*x, frac[1]*y, frac[2]*th]},
        "observer": {"decay_rate": r.random_range(0.0..0.5)},
        "delay": {"tau": r.random_range(0.0..0.2), "predictor_gain": null}
    })
}

#[test]
#[ignore]
fn covered_scenarios_behave_as_proven_on_random_specifications() {
    let paper: Value =
        serde_json::from_str(include_str!("../../../fixtures/paper-feasible/request.json")).unwrap();
    summarise("paper", &report(&paper));
    let mut small = paper.clone();
    for k in 0..3 {
        small["input_limit"]["initial_error"][k] =
            json!(0.2 * paper["input_limit"]["initial_error"][k].as_f64().unwrap());
    }
    summarise("paper x0.2", &report(&small));
    let mut coarse = small.clone();
    coarse["simulation"] = json!({"step": 0.01});
    summarise("paper x0.2 step 10ms", &report(&coarse));
    let mut doctored_noise = small.clone();
    doctored_noise["simulation"] = json!({"noise": null});
    summarise("paper x0.2 no noise", &report(&doctored_noise));
    for seed in 0..std::env::var("SPECS").ok().and_then(|s| s.parse().ok()).unwrap_or(8u64) {
        let req = random_request(seed);
        println!("seed {seed}: {}", req);
        summarise(&format!("random {seed}"), &report(&req));
    }
}
