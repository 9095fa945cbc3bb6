//! The C99 controller runtime (`examples/c/pdc_controller.{h,c}`) against the Rust runtime
//! (`pdc_core::controller`): compiled with `-std=c99 -Wall -Wextra -Werror` beside a real
//! table's C header, and equal within 1e-12 on 200 random inputs. 1e-12 because both follow the
//! same operations in the same order on O(1) numbers, and libm's sin/cos are within an ulp of
//! Rust's: what remains is rounding (~1e-16), far below the tolerance, while any slip of the law
//! (a sign, a swapped premise, a missed clamp or wrap) moves the results by far more.

use nalgebra::{Matrix2x3, Matrix3, Vector2, Vector3};
use pdc_core::controller::{tracking_error, PdcController, PredictorObserver, PredictorSign, Reference};
use pdc_core::{make_table, Effort, GainTable, Provenance, SolverInfo, TableSpecification};
use rand::{rngs::StdRng, Rng, SeedableRng};
use serde_json::Value;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

fn paper_feasible_table() -> GainTable {
    let text = include_str!("../../fixtures/paper-feasible/request.json");
    let request = TableSpecification::from_json(text).unwrap();
    let provenance = Provenance {
        service_version: "c-runtime-test".into(),
        solver: SolverInfo::clarabel(),
        specification_hash: request.hash(),
        created_at: "2026-12-17T00:00:00Z".into(),
        key_id: "test".into(),
    };
    make_table(request, None, Effort { threads: 2 }).expect("verified").into_table(provenance)
}

/// The table's numbers as the Rust runtime holds them, read from its JSON.
fn rust_runtime(table: &Value) -> (PdcController, f64) {
    let premises = table["membership"]["premises"].as_array().unwrap();
    let bounds: [(f64, f64); 4] =
        std::array::from_fn(|p| (premises[p]["lo"].as_f64().unwrap(), premises[p]["hi"].as_f64().unwrap()));
    let entry = |m: &Value, r: usize, c: usize| m[r][c].as_f64().unwrap();
    let f = table["controller"]["gains"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| Matrix2x3::from_fn(|r, c| entry(m, r, c)))
        .collect();
    let k = table["observer"]["gains"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| Matrix3::from_fn(|r, c| entry(m, r, c)))
        .collect();
    (PdcController::new(bounds, f, k), table["predictor"]["gain"].as_f64().unwrap())
}

/// `cc` with the C runtime and the driver, the table's header as `pdc_gains.h` in `dir`.
fn compile(dir: &Path) -> Option<PathBuf> {
    if Command::new("cc").arg("--version").output().is_err() {
        assert!(std::env::var_os("CI").is_none(), "no cc on a CI machine");
        eprintln!("SKIPPED: no C compiler (cc), the C runtime was not compared");
        return None;
    }
    let examples = Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/c");
    let exe = dir.join("pdc_check");
    let out = Command::new("cc")
        .args(["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-O2", "-I"])
        .arg(dir)
        .arg("-I")
        .arg(&examples)
        .arg("-o")
        .arg(&exe)
        .arg(examples.join("pdc_check.c"))
        .arg(examples.join("pdc_controller.c"))
        .arg("-lm")
        .output()
        .unwrap();
    assert!(out.status.success(), "cc: {}", String::from_utf8_lossy(&out.stderr));
    Some(exe)
}

/// One random input line: inside and somewhat outside the polytope (clamped grades), headings
/// beyond +-pi (wrapped differences), steps of 1 to 20 ms.
fn random_case(rng: &mut StdRng, spec: &Value) -> Vec<f64> {
    let b = &spec["error_box"];
    let (bx, by, bt) = (b["x"].as_f64().unwrap(), b["y"].as_f64().unwrap(), b["theta"].as_f64().unwrap());
    let vb = &spec["velocity_bounds"];
    let (v_min, v_max, w_max) =
        (vb["v_min"].as_f64().unwrap(), vb["v_max"].as_f64().unwrap(), vb["w_max"].as_f64().unwrap());
    let mut r = |lo: f64, hi: f64| rng.random_range(lo..=hi);
    let e = [r(-1.2 * bx, 1.2 * bx), r(-1.2 * by, 1.2 * by), r(-1.2 * bt, 1.2 * bt)];
    let e_hat = [e[0] + r(-0.01, 0.01), e[1] + r(-0.01, 0.01), e[2] + r(-0.05, 0.05)];
    let q_hat = [r(-2.0, 2.0), r(-2.0, 2.0), r(-4.0, 4.0)];
    let measured = [r(-2.0, 2.0), r(-2.0, 2.0), r(-4.0, 4.0)];
    let delayed = [measured[0] + r(-0.05, 0.05), measured[1] + r(-0.05, 0.05), r(-4.0, 4.0)];
    let u = [r(-0.2, 1.0), r(-3.0, 3.0)];
    let dt = r(1e-3, 2e-2);
    let reference = [r(-2.0, 2.0), r(-2.0, 2.0), r(-4.0, 4.0)];
    let mut line = vec![r(0.8 * v_min, 1.1 * v_max), r(-1.1 * w_max, 1.1 * w_max)];
    for part in [&e[..], &e_hat, &q_hat, &measured, &delayed, &u, &[dt], &reference] {
        line.extend_from_slice(part);
    }
    line
}

/// What the Rust runtime gives for one line, in the driver's output order.
fn expected(ctl: &PdcController, predictor: &PredictorObserver, x: &[f64]) -> (bool, Vec<f64>) {
    let v3 = |i: usize| Vector3::new(x[i], x[i + 1], x[i + 2]);
    let (v_r, w_r, e, e_hat) = (x[0], x[1], v3(2), v3(5));
    let s = ctl.schedule(v_r, w_r, &e);
    let u_b = ctl.feedback(&s, &e_hat);
    let u = ctl.command(&Reference { pose: Vector3::zeros(), v: v_r, w: w_r }, &e_hat, &u_b);
    let c = predictor.correction(&v3(11), &v3(14));
    let next = predictor.step(&v3(8), &Vector2::new(x[17], x[18]), &c, x[19]);
    let error = tracking_error(&v3(20), &v3(8));
    (s.outside, vec![u.x, u.y, next.x, next.y, next.z, error.x, error.y, error.z])
}

#[test]
fn the_c_runtime_equals_the_rust_runtime_on_200_random_inputs() {
    let table = paper_feasible_table();
    let dir = std::env::temp_dir().join(format!("pdc-c-runtime-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("pdc_gains.h"), pdc_core::export::c_header(&table)).unwrap();
    let Some(exe) = compile(&dir) else { return };
    let json = serde_json::to_value(&table).unwrap();
    let (ctl, gain) = rust_runtime(&json);
    let predictor = PredictorObserver { gain, sign: PredictorSign::Corrected };
    let mut rng = StdRng::seed_from_u64(2026);
    let cases: Vec<Vec<f64>> = (0..200).map(|_| random_case(&mut rng, &json["specification"])).collect();
    let input: String = cases
        .iter()
        .map(|c| c.iter().map(|x| format!("{x:e}")).collect::<Vec<_>>().join(" ") + "\n")
        .collect();
    let mut child = Command::new(&exe).stdin(Stdio::piped()).stdout(Stdio::piped()).spawn().unwrap();
    child.stdin.take().unwrap().write_all(input.as_bytes()).unwrap();
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success(), "the C driver failed");
    let lines: Vec<&str> = std::str::from_utf8(&out.stdout).unwrap().lines().collect();
    assert_eq!(lines.len(), cases.len());
    let (mut outside, mut worst) = (0, 0.0f64);
    for (case, line) in cases.iter().zip(&lines) {
        let fields: Vec<&str> = line.split_whitespace().collect();
        let (rust_outside, rust) = expected(&ctl, &predictor, case);
        assert_eq!(fields[0] == "1", rust_outside, "outside flag at {case:?}");
        outside += usize::from(rust_outside);
        for (k, want) in rust.iter().enumerate() {
            let got: f64 = fields[k + 1].parse().unwrap();
            worst = worst.max((got - want).abs());
            assert!((got - want).abs() <= 1e-12, "output {k}: C {got}, Rust {want} at {case:?}");
        }
    }
    // Both paths of the clamp were taken, and the C side was not trivially equal by printing.
    assert!((20..180).contains(&outside), "{outside} of 200 cases outside the premise bounds");
    eprintln!("C vs Rust: largest difference {worst:e} over 200 cases ({outside} outside the bounds)");
    std::fs::remove_dir_all(&dir).unwrap();
}
