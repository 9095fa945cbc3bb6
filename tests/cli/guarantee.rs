//! What a table proves, from the robot's side: `pdc-gains synth` prints the claim first, and
//! `pdc-gains verify` re-proves the guarantee from the signed numbers and, with
//! `--require-covered`, refuses a table whose proof does not cover its requested initial error.

use crate::common::server::Server;
use serde_json::Value;
use std::process::Command;
use std::sync::OnceLock;

/// The paper's feasible request with its initial error scaled.
fn request(scale: f64) -> String {
    let text = std::fs::read_to_string(crate::common::fixture("paper-feasible/request.json")).unwrap();
    let mut v: Value = serde_json::from_str(&text).unwrap();
    let e0 = v["input_limit"]["initial_error"].as_array().unwrap().clone();
    v["input_limit"]["initial_error"] = e0.iter().map(|e| Value::from(e.as_f64().unwrap() * scale)).collect();
    v.to_string()
}

/// Signed documents of the paper's table (start not covered) and of a fifth of its start.
struct Signed {
    dir: tempfile::TempDir,
}

fn signed() -> &'static Signed {
    static SIGNED: OnceLock<Signed> = OnceLock::new();
    SIGNED.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let server = Server::start(&dir.path().join("data"), &[]);
        for (name, scale) in [("paper", 1.0), ("fifth", 0.2)] {
            let created = server.post("/v1/gain-tables", &request(scale));
            assert_eq!(created.status().as_u16(), 201, "{name}");
            let id = created.json::<Value>().unwrap()["id"].as_str().unwrap().to_string();
            let document = server.get(&format!("/v1/gain-tables/{id}")).text().unwrap();
            std::fs::write(dir.path().join(format!("{name}.json")), document).unwrap();
        }
        std::fs::write(dir.path().join("jwks.json"), server.get("/.well-known/jwks.json").text().unwrap())
            .unwrap();
        server.stop();
        Signed { dir }
    })
}

/// `pdc-gains verify` of a signed document: (exit code, report, stderr).
fn verify(name: &str, extra: &[&str]) -> (i32, Value, String) {
    let dir = signed().dir.path();
    let out = Command::new(env!("CARGO_BIN_EXE_pdc-gains"))
        .arg("verify")
        .arg(dir.join(format!("{name}.json")))
        .arg("--jwks")
        .arg(dir.join("jwks.json"))
        .args(extra)
        .output()
        .unwrap();
    let report = serde_json::from_slice(&out.stdout).unwrap();
    (out.status.code().unwrap_or(-1), report, String::from_utf8_lossy(&out.stderr).into_owned())
}

fn check<'a>(report: &'a Value, name: &str) -> Option<&'a Value> {
    report["checks"].as_array().unwrap().iter().find(|c| c["name"] == name)
}

#[test]
fn verify_re_proves_the_guarantee_and_refuses_an_uncovered_start_when_required() {
    let (code, report, stderr) = verify("paper", &[]);
    assert_eq!(code, 0, "{report}");
    assert_eq!(report["verdict"], "start_not_covered");
    assert_eq!(check(&report, "guarantee").unwrap()["holds"], true, "{report}");
    assert!(check(&report, "coverage").is_none(), "coverage is checked only when required");
    assert!(stderr.starts_with("start_not_covered: Proven"), "the claim first: {stderr}");

    let (code, report, stderr) = verify("paper", &["--require-covered"]);
    assert_eq!(code, 1, "{report}");
    assert_eq!(report["accepted"], false);
    let coverage = check(&report, "coverage").unwrap();
    assert_eq!(coverage["holds"], false);
    assert!(coverage["detail"].as_str().unwrap().contains("does not cover"), "{coverage}");
    assert!(stderr.contains("rejected: coverage"), "{stderr}");

    let (code, report, _) = verify("fifth", &["--require-covered"]);
    assert_eq!(code, 0, "{report}");
    assert_eq!(report["verdict"], "covered");
    assert_eq!(check(&report, "coverage").unwrap()["holds"], true);
}

/// The table says what `verify` recomputes: the signed verdict and guarantee are the verifier's.
#[test]
fn the_signed_verdict_is_the_recomputed_one() {
    for (name, verdict) in [("paper", "start_not_covered"), ("fifth", "covered")] {
        let text = std::fs::read_to_string(signed().dir.path().join(format!("{name}.json"))).unwrap();
        let table = &serde_json::from_str::<Value>(&text).unwrap()["table"];
        assert_eq!(table["verdict"], verdict, "{name}");
        assert_eq!(table["guarantee"]["verdict"], verdict, "{name}");
        assert_eq!(table["guarantee"]["initial_error_covered"], verdict == "covered", "{name}");
        let (_, report, _) = verify(name, &[]);
        assert_eq!(report["verdict"], verdict, "{name}");
        assert_eq!(report["claim"], table["guarantee"]["claim"], "{name}");
    }
}

/// `synth` prints the verdict and claim on stderr before the JSON on stdout.
#[test]
fn synth_prints_the_claim_first() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("request.json");
    std::fs::write(&path, request(1.0)).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_pdc-gains")).arg("synth").arg(&path).output().unwrap();
    assert!(out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    let first = stderr.lines().next().unwrap_or_default();
    let answer: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(first, format!("start_not_covered: {}", answer["guarantee"]["claim"].as_str().unwrap()));
    assert_eq!(answer["verdict"], "start_not_covered");
}
