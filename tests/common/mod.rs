//! Helpers shared by the integration tests: run the real binary and read its JSON.
#![allow(dead_code)]

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Command;

pub fn fixture(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures").join(rel)
}

/// Runs `pdc-gains ARGS`, returning (exit code, stdout parsed as JSON or Null, stderr).
pub fn run_cli(args: &[&str]) -> (i32, Value, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_pdc-gains")).args(args).output().expect("binary runs");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let json = serde_json::from_str(&stdout).unwrap_or(Value::Null);
    (out.status.code().unwrap_or(-1), json, String::from_utf8_lossy(&out.stderr).into_owned())
}

/// Writes `value` to a temporary JSON file and returns its path (kept alive by the returned dir).
pub fn temp_json(value: &Value) -> (tempfile::TempDir, PathBuf) {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = dir.path().join("request.json");
    std::fs::write(&path, serde_json::to_string_pretty(value).unwrap()).unwrap();
    (dir, path)
}

pub fn read_fixture(rel: &str) -> Value {
    serde_json::from_str(&std::fs::read_to_string(fixture(rel)).unwrap()).unwrap()
}
/// Whether python3 runs with the packages `examples/client.py` imports (requests, cryptography):
/// the one tool policy of `tools` (the Python re-checks are a second implementation, not an
/// option: under CI a missing one fails). Call it before any use of python3 and return (or
/// leave the Python part out) when it is false.
///
/// Asked once per test (libtest runs each test on a thread of its own): a test that asks again
/// gets the same answer without a second probe or a second skip line.
pub fn python() -> bool {
    thread_local! {
        static ANSWER: std::cell::Cell<Option<bool>> = const { std::cell::Cell::new(None) };
    }
    ANSWER.with(|answer| {
        let ok = answer.get().unwrap_or_else(|| {
            tools::python_modules(
                &["requests", "cryptography"],
                "the Python client's checks (examples/client.py)",
            )
        });
        answer.set(Some(ok));
        ok
    })
}

/// Runs `examples/client.py ARGS`: (exit code, stdout parsed as JSON or Null, stderr).
pub fn python_client(args: &[&str]) -> (i32, Value, String) {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/client.py");
    let out = Command::new("python3").arg(script).args(args).output().expect("python3 runs");
    let stdout = String::from_utf8_lossy(&out.stdout);
    (
        out.status.code().unwrap_or(-1),
        serde_json::from_str(stdout.trim()).unwrap_or(Value::Null),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// The point at which the client tests ask `examples/client.py` for u: v_r = 0.3, w_r = 0.1,
/// e = (0.01, -0.02, 0.3).
pub const CLIENT_POINT: [&str; 8] = ["--v-r", "0.3", "--w-r", "0.1", "--e", "0.01", "-0.02", "0.3"];

/// `examples/client.py --table TABLE --jwks JWKS EXTRA...` at [`CLIENT_POINT`]: (exit code,
/// stdout parsed as JSON or Null, stderr).
pub fn python_client_at_point(table: &Path, jwks: &Path, extra: &[&str]) -> (i32, Value, String) {
    let files = ["--table", table.to_str().unwrap(), "--jwks", jwks.to_str().unwrap()];
    python_client(&[&files[..], extra, &CLIENT_POINT].concat())
}

pub mod server;
pub mod tables;
pub mod tools;
