//! `examples/client.py --run`: the Python robot's runtime (class `Runtime`, a port of
//! `core/src/control/runtime.rs` operation for operation) against the Rust runtime over whole closed
//! loops. Each loop is run by the Rust runtime on the exact unicycle; every step's inputs (the
//! reference, the measurement with its age, or none) are written to a run file, replayed by
//! client.py from a signed table, and every output (u, u_B, the error fed back, the grades, the
//! flags) compared: tau > 0 (the predictor) at 1 ms with 132.5 and 132 periods of delay and at
//! 10 ms with 13.2 and a measurement every other period, tau = 0 (the TS observer) at 10 ms; each
//! with refused measurements (negative ages), old ones beyond the predictor's reach, a dropout,
//! and headings across pi (the reference's and the sensor's given in (-pi, pi]). The init
//! refusals are checked too: through `--run` (another control period, a broken first
//! measurement; a period within 1e-9 accepted, its one step over the input limit) and on the
//! class itself (l tau >= pi/2, no gain, a tau beyond the history), each beside the Rust
//! runtime's refusal of the same numbers.
//!
//! python3 with the client's packages (`pip install -r tests/python/requirements.txt`) is
//! needed: without it these tests say so and pass locally, and fail under CI (`CI` set).

use crate::common::{python, python_client};
use nalgebra::{Vector2, Vector3};
use pdc_core::angle::wrap;
use pdc_core::controller::{unicycle_step, Pose, Reference};
use pdc_core::runtime::{Measurement, Runtime, RuntimeConfig, RuntimeError, HISTORY_CAPACITY};
use pdc_core::GainTable;
use serde_json::{json, Value};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

/// 1e-12: both runtimes do the same operations in the same order on O(1) numbers, with the same
/// C library's sin, cos and fmod, and the run file carries every input as its shortest
/// round-trip decimal (read back to the same bits): what may remain is rounding (~1e-16, which a
/// closed loop contracts), while any slip (a sign, a history entry off by one, an age not
/// interpolated, a missed wrap or clamp) moves the outputs by far more.
const TOLERANCE: f64 = 1e-12;

/// The paper-feasible request with `changes` (top-level keys), made into a table.
fn table_with(changes: &[(&str, Value)]) -> GainTable {
    crate::common::tables::paper_feasible_table(changes)
}

/// tau = 0.132 s at 1 ms (the fixture's step), at 10 ms, and tau = 0 at 10 ms.
fn tables() -> &'static [GainTable; 3] {
    static TABLES: OnceLock<[GainTable; 3]> = OnceLock::new();
    TABLES.get_or_init(|| {
        [
            table_with(&[]),
            table_with(&[("simulation", json!({"step": 0.01}))]),
            table_with(&[
                ("delay", json!({"tau": 0.0})),
                ("simulation", json!({"step": 0.01, "noise": null})),
            ]),
        ]
    })
}

/// The tables signed by a key of our own, and the JWKS pinning it.
struct Signed {
    _dir: tempfile::TempDir,
    jws: Vec<PathBuf>,
    jwks: PathBuf,
}

fn signed() -> &'static Signed {
    static SIGNED: OnceLock<Signed> = OnceLock::new();
    SIGNED.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let keyring = pdc_gains::signing::Keyring::open(&dir.path().join("data")).unwrap();
        let jwks = dir.path().join("jwks.json");
        std::fs::write(&jwks, serde_json::to_string(&keyring.jwks()).unwrap()).unwrap();
        let jws = tables()
            .iter()
            .enumerate()
            .map(|(i, table)| {
                let path = dir.path().join(format!("table-{i}.jws"));
                std::fs::write(&path, keyring.sign(serde_json::to_string(table).unwrap().as_bytes()))
                    .unwrap();
                path
            })
            .collect();
        Signed { _dir: dir, jws, jwks }
    })
}

/// `client.py --table JWS --jwks JWKS --run FILE`: (exit code, answer, stderr).
fn client_run(jws: &Path, run: &Value) -> (i32, Value, String) {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("run.json");
    std::fs::write(&file, run.to_string()).unwrap();
    python_client(&[
        "--table",
        jws.to_str().unwrap(),
        "--jwks",
        signed().jwks.to_str().unwrap(),
        "--run",
        file.to_str().unwrap(),
    ])
}

/// How a closed loop measures: the plant integrated `substeps` times per control period, its
/// pose taken `delay_substeps` substeps before the instant and handed over with `age`, a
/// measurement every `every`-th period; `stale_age` is the age of the old measurements.
#[derive(Clone, Copy, Debug)]
struct Sensing {
    period: f64,
    substeps: usize,
    delay_substeps: usize,
    age: f64,
    every: usize,
    steps: usize,
    stale_age: f64,
}

/// The reference: the unicycle driven by smooth v_r, w_r inside the velocity bounds (v in
/// [0.0138, 0.755], |w| <= 2.5529), integrated exactly over each period from `START`, its
/// heading given in (-pi, pi] (the runtimes' own estimates grow on past pi).
fn references(sensing: &Sensing) -> Vec<Reference> {
    let mut pose = START;
    (0..sensing.steps)
        .map(|k| {
            let t = k as f64 * sensing.period;
            let (v, w) = (0.35 + 0.2 * (0.9 * t).sin(), 0.9 * (0.45 * t).sin() + 0.3 * (1.3 * t).cos());
            let r = Reference { pose: Vector3::new(pose.x, pose.y, wrap(pose.z)), v, w };
            pose = unicycle_step(&pose, &Vector2::new(v, w), &Vector3::zeros(), sensing.period);
            r
        })
        .collect()
}

/// Where the reference starts: heading 2.8, so that it crosses pi within a second.
const START: Pose = Vector3::new(0.0, 0.0, 2.8);

fn pose_json(p: &Pose) -> Value {
    json!([p.x, p.y, p.z])
}

fn measurement_json(m: &Option<Measurement>) -> Value {
    m.map_or(Value::Null, |m| json!({"pose": pose_json(&m.pose), "age": m.age}))
}

/// A step's output as client.py writes it.
fn command_json(c: &pdc_core::runtime::Command) -> Value {
    json!({
        "u": [c.u.x, c.u.y],
        "u_b": [c.u_b.x, c.u_b.y],
        "error": [c.error.x, c.error.y, c.error.z],
        "grades": c.grades.to_vec(),
        "flags": {
            "outside": c.flags.outside,
            "over_input_limit": c.flags.over_input_limit,
            "stale": c.flags.stale,
            "rejected": c.flags.rejected,
        },
    })
}

/// One closed loop with the Rust runtime: the run file of its inputs, its outputs as client.py
/// writes them, and the plant's position error over the second half (RMS, m).
fn rust_loop(table: &GainTable, sensing: Sensing) -> (Value, Vec<Value>, f64) {
    let refs = references(&sensing);
    let h = sensing.period / sensing.substeps as f64;
    let initial = START + Vector3::new(0.12, -0.05, -0.25);
    let mut poses = vec![initial];
    // The plant's pose `back` substeps before now (the start before the run began), as a
    // sensor reports it: heading in (-pi, pi].
    let taken = |poses: &[Pose], back: usize| {
        let q = (poses.len() - 1).checked_sub(back).map_or(initial, |i| poses[i]);
        Vector3::new(q.x, q.y, wrap(q.z))
    };
    let first = Measurement { pose: initial, age: sensing.age };
    let mut runtime =
        Runtime::new(RuntimeConfig::from_table(table), sensing.period, first, &refs[0]).unwrap();
    let (old, dropout) = (sensing.steps / 2, 3 * sensing.steps / 4);
    let dropout_steps = (0.6 / sensing.period).round() as usize;
    let (mut steps, mut outs, mut squares) = (Vec::new(), Vec::new(), Vec::new());
    for (k, r) in refs.iter().enumerate() {
        let fresh = Measurement { pose: taken(&poses, sensing.delay_substeps), age: sensing.age };
        let m = if k == 0 {
            Some(first)
        } else if k % 97 == 0 {
            // Refused: a negative age.
            Some(Measurement { age: -sensing.period, ..fresh })
        } else if (old..old + 30).contains(&k) {
            // Beyond the predictor's reach (pi / (2 l) = 0.56 s for the default gain).
            let back = (sensing.stale_age / h).round() as usize;
            Some(Measurement { pose: taken(&poses, back), age: sensing.stale_age })
        } else if (dropout..dropout + dropout_steps).contains(&k) || k % sensing.every != 0 {
            None
        } else {
            Some(fresh)
        };
        steps.push(json!({
            "reference": {"pose": pose_json(&r.pose), "v_r": r.v, "w_r": r.w},
            "measurement": measurement_json(&m),
        }));
        let c = runtime.step(m, r);
        outs.push(command_json(&c));
        let q = *poses.last().unwrap();
        if k >= sensing.steps / 2 {
            squares.push((q.xy() - r.pose.xy()).norm_squared());
        }
        for _ in 0..sensing.substeps {
            let q = *poses.last().unwrap();
            poses.push(unicycle_step(&q, &c.u, &Vector3::zeros(), h));
        }
    }
    let rms = (squares.iter().sum::<f64>() / squares.len() as f64).sqrt();
    (json!({"control_period": sensing.period, "steps": steps}), outs, rms)
}

/// The largest difference between two step outputs' numbers; the flags must be equal.
fn difference(k: usize, rust: &Value, python: &Value) -> f64 {
    assert_eq!(rust["flags"], python["flags"], "flags at step {k}: Rust {rust}, Python {python}");
    let mut worst = 0.0f64;
    for field in ["u", "u_b", "error", "grades"] {
        let (a, b) = (rust[field].as_array().unwrap(), python[field].as_array().unwrap());
        assert_eq!(a.len(), b.len(), "{field} at step {k}");
        for (x, y) in a.iter().zip(b) {
            let (x, y) = (x.as_f64().unwrap(), y.as_f64().unwrap());
            let d = (x - y).abs();
            assert!(d <= TOLERANCE, "{field} at step {k}: Rust {x}, Python {y} ({python})");
            worst = worst.max(d);
        }
    }
    worst
}

#[test]
fn the_python_runtime_equals_the_rust_runtime_over_closed_loops() {
    if !python() {
        return;
    }
    let runs = [
        // 1 ms, tau = 132.5 periods (the plant at 0.5 ms).
        (
            0,
            Sensing {
                period: 1e-3,
                substeps: 2,
                delay_substeps: 265,
                age: 0.1325,
                every: 1,
                steps: 4000,
                stale_age: 0.7,
            },
        ),
        // 1 ms, tau = 132 whole periods (0.132 / 0.001 is not exactly 132 in floating point).
        (
            0,
            Sensing {
                period: 1e-3,
                substeps: 1,
                delay_substeps: 132,
                age: 0.132,
                every: 1,
                steps: 3000,
                stale_age: 0.7,
            },
        ),
        // 10 ms, tau = 13.2 periods, a measurement every other period (a 50 Hz camera).
        (
            1,
            Sensing {
                period: 1e-2,
                substeps: 10,
                delay_substeps: 132,
                age: 0.132,
                every: 2,
                steps: 1500,
                stale_age: 0.7,
            },
        ),
        // tau = 0 at 10 ms: the TS observer (an age says nothing to it, the stale steps are
        // only old poses).
        (
            2,
            Sensing {
                period: 1e-2,
                substeps: 10,
                delay_substeps: 0,
                age: 0.0,
                every: 1,
                steps: 1500,
                stale_age: 0.2,
            },
        ),
    ];
    for (i, sensing) in runs {
        let (run, rust, rms) = rust_loop(&tables()[i], sensing);
        let (code, answer, stderr) = client_run(&signed().jws[i], &run);
        assert_eq!((code, &answer["accepted"]), (0, &json!(true)), "{sensing:?}: {stderr}");
        let python = answer["steps"].as_array().unwrap();
        assert_eq!(python.len(), rust.len());
        let worst =
            rust.iter().zip(python).enumerate().map(|(k, (a, b))| difference(k, a, b)).fold(0.0, f64::max);
        // The run took every path: clamped grades, refused, missing and (with the predictor)
        // stale measurements, and tracked (not equal by both failing).
        let count = |flag: &str| rust.iter().filter(|s| s["flags"][flag] == true).count();
        let (outside, rejected, stale) = (count("outside"), count("rejected"), count("stale"));
        let missing = run["steps"].as_array().unwrap().iter().filter(|s| s["measurement"].is_null()).count();
        assert!(outside > 0 && rejected > 0 && missing > 0, "{sensing:?}: {outside} {rejected} {missing}");
        assert_eq!(stale > 0, i < 2, "{sensing:?}: {stale} stale steps");
        assert!(rms < 0.05, "the loop does not track: RMS {rms} m over the second half ({sensing:?})");
        eprintln!(
            "{} steps at {} s, age {} s: Python vs Rust largest difference {worst:e} ({outside} outside, \
             {rejected} rejected, {missing} missing, {stale} stale; tracking RMS {rms:.2e} m)",
            rust.len(),
            sensing.period,
            sensing.age
        );
    }
}

/// The init refusals through `--run`: another control period, a first measurement with a
/// negative age (exit 1, `runtime: ...`), a run without a first measurement (exit 2).
#[test]
fn the_python_runtime_refuses_what_the_rust_runtime_refuses() {
    if !python() {
        return;
    }
    let table = &tables()[1];
    let reference = Reference { pose: Pose::zeros(), v: 0.3, w: 0.1 };
    let first = Measurement { pose: Vector3::new(0.01, -0.02, 0.1), age: 0.132 };
    let run = |period: f64, m: &Option<Measurement>| {
        json!({"control_period": period, "steps": [{
            "reference": {"pose": [0.0, 0.0, 0.0], "v_r": reference.v, "w_r": reference.w},
            "measurement": measurement_json(m),
        }]})
    };
    let rust = |period: f64, m: Measurement| {
        Runtime::new(RuntimeConfig::from_table(table), period, m, &reference).err()
    };
    let cases = [
        (
            1e-3,
            first,
            "runtime: the robot runs at a control period of 0.001 s, the table was verified for 0.01 s",
        ),
        (
            1e-2,
            Measurement { age: -0.01, ..first },
            "runtime: the first measurement is not finite or has a negative age",
        ),
    ];
    for (period, m, reason) in cases {
        assert!(rust(period, m).is_some(), "Rust accepts {period} {m:?}");
        let (code, answer, stderr) = client_run(&signed().jws[1], &run(period, &Some(m)));
        assert_eq!(
            (code, &answer["accepted"], answer["reason"].as_str()),
            (1, &json!(false), Some(reason)),
            "{stderr}"
        );
        assert!(stderr.contains(&format!("rejected: {reason}")), "{stderr}");
    }
    // Within 1e-9 relative of the table's period is the same period, in both; started 2.5 m
    // off, the one step asks more feedback than sigma^2 allows (the flag the loops never raise).
    let close = 1e-2 * (1.0 + 5e-10);
    let far = Measurement { pose: Vector3::new(-2.0, 1.5, 0.6), age: 0.132 };
    let mut runtime = Runtime::new(RuntimeConfig::from_table(table), close, far, &reference).unwrap();
    let step = command_json(&runtime.step(Some(far), &reference));
    assert_eq!(step["flags"]["over_input_limit"], true, "{step}");
    let (code, answer, stderr) = client_run(&signed().jws[1], &run(close, &Some(far)));
    assert_eq!((code, answer["steps"].as_array().map(Vec::len)), (0, Some(1)), "{stderr}");
    difference(0, &step, &answer["steps"][0]);
    let (code, _, stderr) = client_run(&signed().jws[1], &run(1e-2, &None));
    assert_eq!(code, 2, "{stderr}");
    assert!(stderr.contains("the first step's measurement starts the runtime"), "{stderr}");
}

/// Whether a refusal is the one expected.
type IsRefusal = fn(&RuntimeError) -> bool;

/// The refusals a verified table cannot reach through `--run` (its predictor check refuses an
/// unstable or missing gain first, and a tau beyond the history is no table of these): the class
/// itself, on a table's numbers changed as the Rust runtime's config is, with the same reason.
#[test]
fn the_python_runtime_class_refuses_an_unusable_predictor() {
    if !python() {
        return;
    }
    let table = &tables()[1];
    let reference = Reference { pose: Pose::zeros(), v: 0.3, w: 0.1 };
    let first = Measurement { pose: Pose::zeros(), age: 0.0 };
    let tau = table.predictor.tau;
    let period = table.verification.control_period();
    // (tau, gain, the Rust refusal, the Python reason: its numbers as Python's repr writes them,
    // which is Rust's `{:?}` for these)
    let unstable = 1.01 * std::f64::consts::FRAC_PI_2 / tau;
    let cases: [(f64, Option<f64>, IsRefusal, String); 4] = [
        (
            tau,
            Some(unstable),
            |e| matches!(e, RuntimeError::Unstable(_)),
            format!(
                "l tau = {:?} is not below pi/2: the predictor's delayed loop is unstable",
                unstable * tau
            ),
        ),
        (
            tau,
            None,
            |e| matches!(e, RuntimeError::PredictorGain { .. }),
            format!("the predictor needs a gain l > 0 for tau = {tau:?} s (got null)"),
        ),
        (
            tau,
            Some(-1.0),
            |e| matches!(e, RuntimeError::PredictorGain { .. }),
            format!("the predictor needs a gain l > 0 for tau = {tau:?} s (got -1.0)"),
        ),
        (
            10.23,
            Some(0.1),
            |e| matches!(e, RuntimeError::History { .. }),
            format!(
                "tau = 10.23 s is {:?} control periods, more than the history's {HISTORY_CAPACITY}",
                10.23 / period
            ),
        ),
    ];
    let table_json = serde_json::to_value(table).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("table.json");
    std::fs::write(&file, table_json.to_string()).unwrap();
    let changes: Vec<Value> =
        cases.iter().map(|(tau, gain, _, _)| json!({"tau": tau, "gain": gain})).collect();
    let script = r#"
import json, sys
sys.path.insert(0, sys.argv[1])
import client
table = json.load(open(sys.argv[2]))
out = []
for change in json.loads(sys.argv[3]):
    config = client.runtime_config(table)
    config["tau"], config["predictor_gain"] = change["tau"], change["gain"]
    try:
        client.Runtime(config, config["control_period"], [0.0, 0.0, 0.0], 0.0, ([0.0, 0.0, 0.0], 0.3, 0.1))
        out.append(None)
    except client.RuntimeRefused as e:
        out.append(str(e))
print(json.dumps(out))
"#;
    let examples = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples");
    let out = Command::new("python3")
        .args(["-B", "-c", script])
        .arg(&examples)
        .arg(&file)
        .arg(Value::from(changes).to_string())
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let reasons: Vec<Option<String>> = serde_json::from_slice(&out.stdout).unwrap();
    for ((tau, gain, is, expected), reason) in cases.iter().zip(&reasons) {
        let mut config = RuntimeConfig::from_table(table);
        config.tau = *tau;
        config.predictor_gain = *gain;
        let refused = Runtime::new(config, period, first, &reference).err();
        assert!(refused.as_ref().is_some_and(is), "Rust, tau {tau} gain {gain:?}: {refused:?}");
        assert_eq!(reason.as_deref(), Some(expected.as_str()), "Python (Rust: {})", refused.unwrap());
    }
}
