//! The C99 controller runtime (`examples/c/pdc_controller.{h,c}`) against the Rust runtime
//! (`pdc_core::controller`, `pdc_core::runtime`): compiled with `-std=c99 -Wall -Wextra -Werror`
//! beside a real table's C header, equal within 1e-12 on 200 random inputs and over whole closed
//! loops (tau > 0 and tau = 0, control periods of 1 and 10 ms, fractional delays, dropped
//! measurements), and a C robot's tau = 0 loop equal to the verification's TS-observer case.
//! 1e-12 because both follow the same operations in the same order on O(1) numbers, and libm's
//! sin/cos are within an ulp of Rust's: what remains is rounding (~1e-16, and a closed loop
//! contracts what it feeds back), far below the tolerance, while any slip of the law (a sign, a
//! swapped premise, a missed clamp or wrap, a history entry off by one) moves the results by far
//! more.

use nalgebra::{Matrix2x3, Matrix3, Vector2, Vector3};
use pdc_core::controller::{
    tracking_error, unicycle_step, PdcController, Pose, PredictorObserver, PredictorSign, Reference,
};
use pdc_core::runtime::{Measurement, Runtime};
use pdc_core::{make_table, Effort, GainTable, Provenance, SolverInfo, TableSpecification};
use rand::{rngs::StdRng, Rng, SeedableRng};
use serde_json::Value;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

fn paper_feasible_table() -> GainTable {
    table_with(&[])
}

/// The paper-feasible request with `changes` (top-level keys, e.g. `delay`, `simulation`).
fn table_with(changes: &[(&str, Value)]) -> GainTable {
    crate::tables::paper_feasible_table(changes)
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

/// `cc` with the C runtime and `driver` (`pdc_check.c` or `pdc_loop.c`), the table's header
/// under its served name in `dir`; `None` (a named skip, a failure under CI) without `cc`.
fn compile(dir: &Path, table: &GainTable, driver: &str) -> Option<PathBuf> {
    if !crate::tools::cc("comparing the C runtime with the Rust one") {
        return None;
    }
    let name = pdc_core::export::c_header_file_name(&table.id);
    std::fs::write(dir.join(&name), pdc_core::export::c_header(table)).unwrap();
    let examples = Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/c");
    let exe = dir.join(format!("{}_{}", driver.trim_end_matches(".c"), table.id));
    let out = Command::new("cc")
        .args(["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-O2"])
        .arg(format!("-DPDC_TABLE_HEADER=\"{name}\""))
        .arg("-I")
        .arg(dir)
        .arg("-I")
        .arg(&examples)
        .arg("-o")
        .arg(&exe)
        .arg(examples.join(driver))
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
    let Some(exe) = compile(&dir, &table, "pdc_check.c") else { return };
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

/// One step's output, from either runtime.
#[derive(Clone, Debug, PartialEq)]
struct Out {
    flags: i32,
    numbers: Vec<f64>,
}

impl Out {
    fn of(c: &pdc_core::runtime::Command) -> Self {
        let f = c.flags;
        let flags = i32::from(f.outside)
            | i32::from(f.over_input_limit) << 1
            | i32::from(f.stale) << 2
            | i32::from(f.rejected) << 3;
        let mut numbers = vec![c.u.x, c.u.y, c.u_b.x, c.u_b.y, c.error.x, c.error.y, c.error.z];
        numbers.extend_from_slice(&c.grades);
        Self { flags, numbers }
    }

    fn u(&self) -> Vector2<f64> {
        Vector2::new(self.numbers[0], self.numbers[1])
    }
}

/// The C runtime behind its driver's pipes.
struct CRuntime {
    child: std::process::Child,
    input: std::process::ChildStdin,
    output: std::io::BufReader<std::process::ChildStdout>,
}

impl CRuntime {
    fn start(exe: &Path) -> Self {
        let mut child = Command::new(exe).stdin(Stdio::piped()).stdout(Stdio::piped()).spawn().unwrap();
        let input = child.stdin.take().unwrap();
        let output = std::io::BufReader::new(child.stdout.take().unwrap());
        Self { child, input, output }
    }

    fn ask(&mut self, line: String) -> Vec<String> {
        use std::io::BufRead;
        writeln!(self.input, "{line}").unwrap();
        self.input.flush().unwrap();
        let mut answer = String::new();
        self.output.read_line(&mut answer).unwrap();
        answer.split_whitespace().skip(1).map(str::to_string).collect()
    }

    fn init(&mut self, robot_period: f64, first: &Pose, age: f64, reference: &Pose) -> i32 {
        let line = format!(
            "i {robot_period:e} {:e} {:e} {:e} {age:e} {:e} {:e} {:e}",
            first.x, first.y, first.z, reference.x, reference.y, reference.z
        );
        self.ask(line)[0].parse().unwrap()
    }

    fn step(&mut self, m: Option<Measurement>, r: &Reference) -> Out {
        let (has, p, age) = m.map_or((0, Pose::zeros(), 0.0), |m| (1, m.pose, m.age));
        let line = format!(
            "s {has} {:e} {:e} {:e} {age:e} {:e} {:e} {:e} {:e} {:e}",
            p.x, p.y, p.z, r.pose.x, r.pose.y, r.pose.z, r.v, r.w
        );
        let fields = self.ask(line);
        Out {
            flags: fields[0].parse().unwrap(),
            numbers: fields[1..].iter().map(|v| v.parse().unwrap()).collect(),
        }
    }
}

impl Drop for CRuntime {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// How a closed loop measures: the plant integrated `substeps` times per control period, its
/// pose measured `delay_substeps` substeps late and handed over with `age`; only every
/// `every`-th period brings a measurement.
#[derive(Clone, Copy, Debug)]
struct Sensing {
    period: f64,
    substeps: usize,
    delay_substeps: usize,
    age: f64,
    every: usize,
}

/// A closed loop on the exact unicycle (inputs held over the period): the runtime's outputs,
/// step by step, and the plant's pose at each control instant.
fn closed_loop(
    sensing: Sensing,
    references: &[Reference],
    initial: Pose,
    mut runtime: impl FnMut(Option<Measurement>, &Reference) -> Out,
) -> (Vec<Out>, Vec<Pose>) {
    let h = sensing.period / sensing.substeps as f64;
    let mut poses = vec![initial];
    let mut outs = Vec::with_capacity(references.len());
    let mut at_instants = Vec::with_capacity(references.len());
    for (k, r) in references.iter().enumerate() {
        let now = k * sensing.substeps;
        let taken = now.checked_sub(sensing.delay_substeps).map_or(initial, |i| poses[i]);
        let m = (k % sensing.every == 0).then_some(Measurement { pose: taken, age: sensing.age });
        at_instants.push(poses[now]);
        let out = runtime(m, r);
        let u = out.u();
        for _ in 0..sensing.substeps {
            let q = *poses.last().unwrap();
            poses.push(unicycle_step(&q, &u, &Vector3::zeros(), h));
        }
        outs.push(out);
    }
    (outs, at_instants)
}

/// The paper's reference (planned from its fixture) sampled every `period`.
fn paper_references(period: f64) -> Vec<Reference> {
    let text = include_str!("../../../fixtures/trajectory/paper-1.73m.json");
    let request: pdc_core::TrajectoryRequest = pdc_core::from_json(text).unwrap();
    let trajectory = request.plan().unwrap();
    trajectory
        .samples(period)
        .iter()
        .map(|s| Reference { pose: Vector3::new(s.x, s.y, s.theta), v: s.v, w: s.w })
        .collect()
}

fn tau_0_table() -> GainTable {
    table_with(&[
        ("delay", serde_json::json!({"tau": 0.0})),
        ("simulation", serde_json::json!({"step": 0.01, "noise": null})),
    ])
}

#[test]
fn the_c_runtime_equals_the_rust_runtime_over_closed_loops() {
    let dir = std::env::temp_dir().join(format!("pdc-c-loops-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let fast = paper_feasible_table();
    let slow = table_with(&[("simulation", serde_json::json!({"step": 0.01}))]);
    let still = tau_0_table();
    let runs = [
        // 1 ms, tau = 132 periods exactly, and 132.5 (the plant at 0.5 ms).
        (&fast, Sensing { period: 1e-3, substeps: 1, delay_substeps: 132, age: 0.132, every: 1 }),
        (&fast, Sensing { period: 1e-3, substeps: 2, delay_substeps: 265, age: 0.1325, every: 1 }),
        // 10 ms, tau = 13.2 periods, a measurement every other period (a 50 Hz camera).
        (&slow, Sensing { period: 1e-2, substeps: 10, delay_substeps: 132, age: 0.132, every: 2 }),
        // tau = 0 at 10 ms: the TS observer.
        (&still, Sensing { period: 1e-2, substeps: 10, delay_substeps: 0, age: 0.0, every: 1 }),
    ];
    for (table, sensing) in runs {
        let Some(exe) = compile(&dir, table, "pdc_loop.c") else { return };
        let references = paper_references(sensing.period);
        let initial = Vector3::new(0.41, 0.68, 248f64.to_radians());
        let config = pdc_core::runtime::RuntimeConfig::from_table(table);
        let first = Measurement { pose: initial, age: sensing.age };
        let mut rust = Runtime::new(config, sensing.period, first, &references[0]).unwrap();
        let (rust_outs, rust_poses) =
            closed_loop(sensing, &references, initial, |m, r| Out::of(&rust.step(m, r)));
        let mut c = CRuntime::start(&exe);
        assert_eq!(c.init(sensing.period, &initial, sensing.age, &references[0].pose), 0);
        let (c_outs, c_poses) = closed_loop(sensing, &references, initial, |m, r| c.step(m, r));
        let mut worst = 0.0f64;
        for (k, (a, b)) in rust_outs.iter().zip(&c_outs).enumerate() {
            assert_eq!(a.flags, b.flags, "flags at step {k} ({sensing:?})");
            for (x, y) in a.numbers.iter().zip(&b.numbers) {
                worst = worst.max((x - y).abs());
                assert!((x - y).abs() <= 1e-12, "step {k}: Rust {x}, C {y} ({sensing:?})");
            }
        }
        // Not equal by both failing: the loop tracks (the paper's path leaves this polytope's
        // premise bounds at its turns, so the error is judged over the run's second half).
        let half = &rust_poses[rust_poses.len() / 2..];
        let refs = &references[references.len() / 2..];
        let rms = (half.iter().zip(refs).map(|(q, r)| (q.xy() - r.pose.xy()).norm_squared()).sum::<f64>()
            / half.len() as f64)
            .sqrt();
        assert!(rms < 0.05, "the loop does not track: RMS {rms} m over the second half ({sensing:?})");
        assert!((rust_poses.last().unwrap() - c_poses.last().unwrap()).norm() <= 1e-11);
        eprintln!(
            "{} steps at {} s, age {} s: largest difference {worst:e}, tracking RMS {rms:.2e} m",
            references.len(),
            sensing.period,
            sensing.age
        );
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A C robot runs a tau = 0 table as its verification did: the TS observer on the kinematic
/// plant, every command and pose within 1e-9 of the verification's nominal TS-observer run
/// (the same reference, start and control period, no noise). 1e-9 where the runtimes agree to
/// 1e-12: the plant here integrates each period as the verification does, but sums differ in
/// rounding over 1,170 steps.
#[test]
fn a_c_robot_runs_a_tau_0_table_as_its_verification_did() {
    let text = include_str!("../../../fixtures/paper-feasible/request.json");
    let mut json: Value = serde_json::from_str(text).unwrap();
    json["delay"] = serde_json::json!({"tau": 0.0});
    json["simulation"] = serde_json::json!({"step": 0.01, "noise": null});
    let request = TableSpecification::from_json(&json.to_string()).unwrap();
    let verified = make_table(request, None, Effort { threads: 2 }).expect("verified");
    let trace = &verified
        .nominal()
        .traces
        .iter()
        .find(|(case, _)| *case == pdc_core::Case::TsObserver)
        .expect("the TS observer was simulated")
        .1;
    let provenance = Provenance {
        service_version: "c-runtime-test".into(),
        solver: SolverInfo::clarabel(),
        specification_hash: verified.specification().hash(),
        created_at: "2026-12-17T00:00:00Z".into(),
        key_id: "test".into(),
    };
    let table = verified.clone().into_table(provenance);
    assert_eq!(table.predictor.gain, None);
    let dir = std::env::temp_dir().join(format!("pdc-c-tau0-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let Some(exe) = compile(&dir, &table, "pdc_loop.c") else { return };
    let references: Vec<Reference> = trace
        .iter()
        .map(|p| Reference { pose: Vector3::from(p.reference), v: p.u_reference[0], w: p.u_reference[1] })
        .collect();
    // Every step traced (1,170 at 10 ms, under the 4,000 points kept): the whole run compared.
    assert!(trace.windows(2).all(|w| (w[1].t - w[0].t - 0.01).abs() < 1e-9), "a step is missing");
    let initial = Vector3::from(trace[0].pose);
    let mut c = CRuntime::start(&exe);
    assert_eq!(c.init(0.01, &initial, 0.0, &references[0].pose), 0);
    let sensing = Sensing { period: 0.01, substeps: 1, delay_substeps: 0, age: 0.0, every: 1 };
    let (outs, poses) = closed_loop(sensing, &references, initial, |m, r| c.step(m, r));
    let mut worst = 0.0f64;
    for (k, ((out, pose), point)) in outs.iter().zip(&poses).zip(trace).enumerate() {
        let du = (out.u() - Vector2::from(point.u)).norm();
        let dq = (pose - Vector3::from(point.pose)).norm();
        worst = worst.max(du).max(dq);
        assert!(du <= 1e-9 && dq <= 1e-9, "step {k}: u off by {du:e}, pose by {dq:e}");
    }
    eprintln!(
        "C robot vs the verification's TS observer: largest difference {worst:e} over {} steps",
        outs.len()
    );
    // A table verified at 10 ms refuses a robot at 1 ms, in C as in Rust.
    let mut other = CRuntime::start(&exe);
    assert_eq!(other.init(0.001, &initial, 0.0, &references[0].pose), -2);
    let config = pdc_core::runtime::RuntimeConfig::from_table(&table);
    let refused = Runtime::new(config, 0.001, Measurement { pose: initial, age: 0.0 }, &references[0]);
    assert!(matches!(refused, Err(pdc_core::runtime::RuntimeError::OtherControlPeriod { .. })));
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Started from the first delayed measurement, the nominal scenario's predictor never asks more
/// feedback than sqrt(sigma^2) (started from the origin, a robot asked 6.1 where 3.46 is allowed).
#[test]
fn the_nominal_start_stays_within_the_input_limit() {
    let table = paper_feasible_table();
    let limit = table.specification.specification.input_limit.sigma_squared.sqrt();
    let predictor = table.verification.cases.predictor.as_ref().expect("the predictor was simulated");
    assert!(
        predictor.max_feedback_input <= limit && predictor.time_over_input_limit == 0.0,
        "max |u_B| {} against sqrt(sigma^2) = {limit}, {} s over",
        predictor.max_feedback_input,
        predictor.time_over_input_limit
    );
}
