//! Infeasible means proven: the paper's 422 carries an exact refutation, which `pdc-gains verify`
//! (the core's check) and `examples/client.py --check-refutation` (a second implementation, in
//! Python's fractions, written from the module doc of `core/src/certificate/refutation/mod.rs`)
//! both accept, and both refuse once a bound is raised past the proven one, one number of the
//! dual point or of the conditions is changed, or the refutation is gone.
//!
//! python3 (with the client's packages, `pip install -r tests/python/requirements.txt`) is needed:
//! without it these tests say so and pass locally, and fail under CI (`CI` set).

use crate::common::{fixture, python, python_client as client, run_cli, temp_json};
use serde_json::{json, Value};
use std::path::{Path, PathBuf};
use std::process::Command;

/// The independent solver's smallest sigma^2 of the paper's request at margin 1e-6 (issue 24).
const INDEPENDENT_SMALLEST_SIGMA2: f64 = 11.543;

fn examples() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("examples")
}

/// `pdc-gains synth` of the paper's request (sigma^2 = 5): infeasible, with a refutation.
fn paper_answer() -> Value {
    let (code, out, stderr) = run_cli(&["synth", fixture("paper/request.json").to_str().unwrap()]);
    assert_eq!((code, out["status"].as_str()), (1, Some("infeasible")), "{stderr}");
    assert!(out["refutation"].is_object(), "the infeasible answer carries its refutation: {stderr}");
    out
}

/// The paper's refutation made by the core itself (`stages::DualInput`: Clarabel's dual point of
/// the smallest-sigma^2 problem at the certified margin, made exact), as `synth` prints an
/// infeasible answer: what the re-checks are tested on whatever the synthesis's wiring does.
fn core_answer() -> Value {
    use pdc_core::stages::{
        controller_problem, DualInput, MarginChoice, Polytope, SigmaSquared, SolverSettings,
    };
    let spec: pdc_core::Specification =
        pdc_core::from_json(&std::fs::read_to_string(fixture("paper/request.json")).unwrap()).unwrap();
    let spec = spec.validate().unwrap();
    let polytope = Polytope::from_spec(&spec);
    let mut problem = controller_problem(&spec, &polytope);
    problem.sigma_squared = SigmaSquared::Minimize;
    problem.margin = MarginChoice::Certified;
    let refutation =
        DualInput::solve(&problem, SolverSettings::ACCURATE).expect("an optimum").refute().unwrap();
    json!({"status": "infeasible", "margin": "1/1000000", "failed": [], "refutation": refutation,
        "nearest_feasible": {"sigma_squared": null, "decay_rate": null}, "solver_runs": []})
}

/// One re-check's (exit code, report, stderr).
type Run = (i32, Value, String);

/// Both re-checks of `answer`: (`pdc-gains verify` exit code and report, client.py's).
fn both(answer: &Value) -> (Run, Option<Run>) {
    let (_dir, path) = temp_json(answer);
    let rust = run_cli(&["verify", path.to_str().unwrap()]);
    let python = python().then(|| client(&["--check-refutation", path.to_str().unwrap()]));
    (rust, python)
}

fn assert_both_refuse(answer: &Value, what: &str) {
    let ((code, report, stderr), python) = both(answer);
    assert_eq!((code, report["refutation"].as_str()), (1, Some("not_proven")), "verify, {what}: {stderr}");
    assert!(stderr.contains("not proven"), "{what}: {stderr}");
    if let Some((code, report, stderr)) = python {
        assert_eq!(
            (code, report["refutation"].as_str()),
            (1, Some("not_proven")),
            "client.py, {what}: {stderr}"
        );
    }
}

/// `"n/d"` or `"n"` changed to another rational (so a generic dual point breaks an equation or
/// the bound; zero becomes 1/1000).
fn changed(entry: &Value) -> Value {
    let s = entry.as_str().expect("dual entries are text");
    let (n, d) = s.split_once('/').unwrap_or((s, "1"));
    if n.trim_start_matches('-') == "0" {
        return json!("1/1000");
    }
    json!(format!("{n}/{d}0"))
}

/// What both re-checks say of the paper's refutation `answer`, and the acceptance's numbers.
fn assert_the_paper_refutation_is_accepted(answer: &Value) {
    let r = &answer["refutation"];
    assert_eq!(answer["margin"], "1/1000000");
    assert_eq!((r["kind"].as_str(), r["margin"].as_str()), (Some("sigma_squared_bound"), Some("1/1000000")));
    let bound = r["sigma_squared_lower_bound"].as_f64().unwrap();
    // Acceptance: within 0.1% of the independent solver's smallest sigma^2 at margin 1e-6, and
    // (a proof) not above it: the refutation is a lower bound on the true smallest sigma^2.
    let (lo, hi) = (INDEPENDENT_SMALLEST_SIGMA2 * (1.0 - 1e-3), INDEPENDENT_SMALLEST_SIGMA2 * (1.0 + 1e-4));
    assert!((lo..=hi).contains(&bound), "{bound}");
    assert!(bound > 5.0, "it refutes the request");
    let statement = r["statement"].as_str().unwrap();
    let ((code, report, stderr), python) = both(answer);
    assert_eq!((code, report["refutation"].as_str()), (0, Some("proven")), "{stderr}");
    assert_eq!(report["kind"], "sigma_squared_bound");
    assert_eq!(report["bound"], r["bound"], "the stated exact bound is the recomputed one");
    assert_eq!(report["statement"], statement);
    assert!(stderr.contains(&format!("proven: {statement}")), "{stderr}");
    if let Some((code, report_py, stderr)) = python {
        assert_eq!((code, report_py["refutation"].as_str()), (0, Some("proven")), "{stderr}");
        // The same exact rational from both implementations (Python prints it reduced).
        assert_eq!(report_py["bound"], report["bound"], "{stderr}");
        assert!(report_py["bound_approx"].as_f64().unwrap() >= bound);
    }
    // The problem+json body is re-checked alike: the same members at the top level.
    let problem = json!({
        "type": "urn:pdc-gains:problem:infeasible", "title": "Unprocessable Entity", "status": 422,
        "detail": "d", "failed": answer["failed"], "nearest_feasible": answer["nearest_feasible"],
        "margin": answer["margin"], "refutation": answer["refutation"],
    });
    let ((code, _, stderr), python) = both(&problem);
    assert_eq!(code, 0, "{stderr}");
    if let Some((code, _, stderr)) = python {
        assert_eq!(code, 0, "{stderr}");
    }
}

#[test]
fn the_cores_refutation_of_the_paper_request_is_accepted_by_both_rechecks() {
    assert_the_paper_refutation_is_accepted(&core_answer());
}

/// End to end: `pdc-gains synth` answers the paper's request with its refutation (the synthesis's
/// wiring of the exact refutation).
#[test]
fn the_paper_request_is_refuted_by_synth_and_both_rechecks_accept_it() {
    let answer = paper_answer();
    assert!(!answer["failed"].as_array().unwrap().is_empty());
    assert_the_paper_refutation_is_accepted(&answer);
}

#[test]
fn a_bound_raised_past_the_proven_one_or_a_changed_number_fails_both_rechecks() {
    let answer = core_answer();
    let bound = answer["refutation"]["sigma_squared_lower_bound"].as_f64().unwrap();
    let edit = |f: &dyn Fn(&mut Value)| {
        let mut a = answer.clone();
        f(&mut a["refutation"]);
        a
    };
    // The stated f64 bound just past the exact one (1e-9 relative: far above f64 rounding).
    assert_both_refuse(
        &edit(&|r| r["sigma_squared_lower_bound"] = json!(bound * (1.0 + 1e-9))),
        "raised bound",
    );
    // One number of the dual point, in several blocks (a symmetric pair counts as one number of
    // the symmetric matrix; a single off-diagonal entry breaks its symmetry).
    let symmetric = |block: &'static str, k: Option<usize>, i: usize, j: usize| {
        move |r: &mut Value| {
            let z = match k {
                Some(k) => &mut r["dual"][block][k],
                None => &mut r["dual"][block],
            };
            let new = changed(&z[i][j]);
            z[i][j] = new.clone();
            z[j][i] = new;
        }
    };
    assert_both_refuse(&edit(&symmetric("lemma1", Some(37), 0, 1)), "lemma1[37][0][1]");
    assert_both_refuse(&edit(&symmetric("lemma1", Some(255), 2, 2)), "lemma1[255][2][2]");
    assert_both_refuse(&edit(&symmetric("x_floor", None, 1, 1)), "x_floor[1][1]");
    assert_both_refuse(&edit(&symmetric("initial_error", None, 0, 3)), "initial_error[0][3]");
    assert_both_refuse(&edit(&symmetric("input", Some(5), 3, 3)), "input[5][3][3]");
    assert_both_refuse(&edit(&symmetric("input", Some(11), 4, 0)), "input[11][4][0]");
    assert_both_refuse(
        &edit(&|r| {
            let new = changed(&r["dual"]["lemma1"][200][1][2]);
            r["dual"]["lemma1"][200][1][2] = new;
        }),
        "lemma1[200][1][2] alone",
    );
    // One number of the conditions.
    assert_both_refuse(&edit(&|r| r["conditions"]["decay_rate"] = json!(0.0501)), "decay_rate");
    assert_both_refuse(&edit(&|r| r["conditions"]["premises"][0]["hi"] = json!(2.6)), "w_r hi");
    assert_both_refuse(&edit(&|r| r["conditions"]["initial_error"][2] = json!(-0.8)), "initial_error");
}

#[test]
fn an_answer_without_its_refutation_is_not_proven() {
    let answer = core_answer();
    let mut gone = answer.clone();
    gone.as_object_mut().unwrap().remove("refutation");
    assert_both_refuse(&gone, "no refutation");
    let mut null = answer.clone();
    null["refutation"] = Value::Null;
    assert_both_refuse(&null, "refutation null");
    // An undecided answer is not an infeasibility: nothing to believe.
    let undecided = json!({"type": "urn:pdc-gains:problem:undecided", "title": "Unprocessable Entity",
        "status": 422, "detail": "undecided: no method converged", "reason": "no method converged",
        "tried": ["clarabel"], "solver_runs": []});
    assert_both_refuse(&undecided, "undecided");
    let ((_, _, stderr), _) = both(&undecided);
    assert!(stderr.contains("undecided, not infeasible"), "{stderr}");
    // Not an answer at all: bad input (2), as for an unreadable file.
    let certified = json!({"status": "certified"});
    let ((code, _, stderr), _) = both(&certified);
    assert_eq!(code, 2, "{stderr}");
}

/// A refutation made by hand from the module doc's conditions alone: every block zero but the 16
/// input blocks, `diag(0, 0, 0, 1/32, 1/32)` each, so that `sum_i tr Z22_i = 1`, every X and M
/// equation is 0, and the bound is `m sum_i tr Z_i = 1/1000000` (sigma^2 >= m, which
/// `[X M'; M sigma^2 I] >= m I` states outright). Semidefinite blocks (zero pivots) included.
fn hand_made(answer: &Value) -> Value {
    let zero = |n: usize| vec![vec!["0".to_string(); n]; n];
    let mut input = zero(5);
    input[3][3] = "1/32".into();
    input[4][4] = "1/32".into();
    let mut made = answer.clone();
    let r = &mut made["refutation"];
    r["sigma_squared_lower_bound"] = json!(1e-6); // the f64 below 1/1000000
    r["bound"] = json!("1/1000000");
    r["dual"] = json!({
        "x_floor": zero(3), "lemma1": vec![zero(3); 256], "initial_error": zero(4),
        "input": vec![input; 16],
    });
    made
}

#[test]
fn python_accepts_a_hand_made_refutation_and_refuses_its_changes() {
    if !python() {
        return;
    }
    let conditions = json!({
        "premises": [
            {"name": "w_r", "lo": -2.5529, "hi": 2.5529},
            {"name": "v_r_sinc_e_theta", "lo": 0.008785, "hi": 0.755},
            {"name": "e_y", "lo": -0.1, "hi": 0.1}, {"name": "e_x", "lo": -0.1, "hi": 0.1}],
        "decay_rate": 0.05, "initial_error": [0.01, -0.02, -std::f64::consts::FRAC_PI_4],
        "ellipsoid_box": null, "x_floor": "1/1000000"
    });
    let answer = json!({"status": "infeasible", "refutation": {
        "kind": "sigma_squared_bound", "statement": "sigma^2 >= 1/1000000", "margin": "1/1000000",
        "method": "by hand", "conditions": conditions}});
    let made = hand_made(&answer);
    let check = |a: &Value| {
        let (_dir, path) = temp_json(a);
        client(&["--check-refutation", path.to_str().unwrap()])
    };
    let (code, report, stderr) = check(&made);
    assert_eq!((code, report["bound"].as_str()), (0, Some("1/1000000")), "{stderr}");
    for (what, change) in [
        ("bound stated above", json!({"bound": "1/999999"})),
        ("f64 bound above", json!({"sigma_squared_lower_bound": 1.0000001e-6})),
        ("another margin", json!({"margin": "1/2000000"})),
    ] {
        let mut a = made.clone();
        for (k, v) in change.as_object().unwrap() {
            a["refutation"][k] = v.clone();
        }
        assert_eq!(check(&a).0, 1, "{what}");
    }
    let mut a = made.clone();
    a["refutation"]["dual"]["input"][3][4][4] = json!("1/16"); // sigma^2 equation: 33/32
    let (code, report, _) = check(&a);
    assert_eq!(code, 1);
    assert!(report["reason"].as_str().unwrap().contains("sigma^2"), "{report}");
    let mut a = made.clone();
    a["refutation"]["dual"]["input"][3][4][4] = json!("-1/32"); // not semidefinite
    assert_eq!(check(&a).0, 1);
    let mut a = made.clone();
    a["refutation"]["dual"]["lemma1"][17][0][0] = json!("1"); // an X equation
    assert_eq!(check(&a).0, 1);
    let mut a = made;
    a["refutation"]["dual"]["lemma1"][17][0][0] = json!("1.0"); // not an exact rational
    assert_eq!(check(&a).0, 1);
}

#[test]
fn pdc_gains_verify_agrees_on_the_hand_made_refutation() {
    let made = hand_made(&core_answer());
    let ((code, report, stderr), python) = both(&made);
    assert_eq!((code, report["bound"].as_str()), (0, Some("1/1000000")), "{stderr}");
    if let Some((code, _, stderr)) = python {
        assert_eq!(code, 0, "{stderr}");
    }
}

/// The adjoint client.py checks is the transpose of the conditions: for random rational x and
/// Z, `sum_k <G_k(x), Z_k>` from the conditions built outright equals
/// `sum_k <C_k, Z_k> + <X, GX> + sum_j <M_j, GM_j> + sigma^2 GS` from its `dual_sums`, exactly
/// (with and without Lemma 2 and the box). A wrong sign, weight or factor 2 fails it.
#[test]
fn the_python_adjoint_is_the_transpose_of_the_conditions() {
    if !python() {
        return;
    }
    let out =
        Command::new("python3").args(["-c", ADJOINT_IDENTITY]).arg(examples()).arg("7").output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert_eq!(String::from_utf8_lossy(&out.stdout).trim(), "ok");
}

const ADJOINT_IDENTITY: &str = r#"
import random, sys
from fractions import Fraction
sys.path.insert(0, sys.argv[1])
import client as c

rnd = random.Random(int(sys.argv[2]))
def r():
    return Fraction(rnd.randint(-40, 40), rnd.randint(1, 9))
def sym(n):
    z = [[r() for _ in range(n)] for _ in range(n)]
    return [[z[i][j] if i <= j else z[j][i] for j in range(n)] for i in range(n)]
def inner(a, b):
    return sum((a[i][j] * b[i][j] for i in range(len(a)) for j in range(len(a[0]))), Fraction(0))
m, w = c.MARGIN, Fraction(2, 15)
eye = lambda n: [[Fraction(int(i == j)) for j in range(n)] for i in range(n)]
premises = [{"name": "w_r", "lo": -2.5529, "hi": 2.5529}, {"name": "v_r_sinc_e_theta", "lo": 0.0087, "hi": 0.755},
            {"name": "e_y", "lo": -0.1, "hi": 0.1}, {"name": "e_x", "lo": -0.1, "hi": 0.1}]
vs = c.vertices(c.refuted_box(premises))
for lemma2, box in [(True, True), (True, False), (False, False), (False, True)]:
    gamma, f = Fraction(1, 20), (m if lemma2 or box else Fraction(1))
    e0 = [r(), r(), r()] if lemma2 else None
    b = [r(), r(), r()] if box else None
    X, Ms, s2 = sym(3), [[[r() for _ in range(3)] for _ in range(2)] for _ in range(16)], r()
    zx, zl = sym(3), [sym(3) for _ in range(256)]
    zi, zin = (sym(4), [sym(5) for _ in range(16)]) if lemma2 else (None, [])
    zb = [r() for _ in range(3)] if box else []
    def y(i, j):  # Y_ij = A_i X + X A_i' - B_i M_j - M_j' B_i' + gamma X
        a, bb = vs[i]
        bm = c.matmul(bb, Ms[j])
        return c.add(c.matmul(a, X), c.matmul(X, c.transpose(a)), c.scale(bm, -1), c.scale(c.transpose(bm), -1),
                     c.scale(X, gamma))
    total = inner(c.sub(X, c.scale(eye(3), f)), zx)
    for i in range(16):
        for j in range(16):
            n = y(i, i) if i == j else c.add(c.scale(y(i, i), w), y(i, j), y(j, i))
            total += inner(c.sub(c.scale(n, -1), c.scale(eye(3), m)), zl[16 * i + j])
    if lemma2:
        g = [[Fraction(1)] + e0] + [[e0[k]] + X[k] for k in range(3)]
        total += inner(c.sub(g, c.scale(eye(4), m)), zi)
        for i in range(16):
            mt = c.transpose(Ms[i])
            g = [X[k] + mt[k] for k in range(3)] + [Ms[i][k] + [s2 if q == k else Fraction(0) for q in range(2)]
                                                    for k in range(2)]
            total += inner(c.sub(g, c.scale(eye(5), m)), zin[i])
    for k in range(len(zb)):
        total += (b[k] * b[k] - X[k][k]) * zb[k]
    gx, gm, gs, bound = c.dual_sums(vs, gamma, e0, b, f, zx, zl, zi, zin, zb)
    adjoint = -bound + inner(X, gx) + sum((inner(Ms[j], gm[j]) for j in range(16)), Fraction(0)) \
        + (s2 * gs if lemma2 else 0)
    assert total == adjoint, (lemma2, box, total, adjoint)
print("ok")
"#;
