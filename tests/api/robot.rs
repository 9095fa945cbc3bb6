//! Robot-side integration, end to end against the real binary: offline verification
//! (`pdc-gains verify`), the ROS 2 and C exports, and the Python reference client
//! (`examples/client.py`) compared with the Rust runtime.

use crate::common::server::{problem, Server};
use crate::common::{
    fixture, python, python_client as client, python_client_at_point as client_at_point, run_cli, tools,
    CLIENT_POINT,
};
use base64::engine::general_purpose::URL_SAFE_NO_PAD;
use base64::Engine;
use nalgebra::{Matrix2x3, Vector3};
use pdc_core::controller::{PdcController, Reference};
use rand::{Rng, SeedableRng};
use serde_json::{json, Value};
use std::path::{Path, PathBuf};
use std::process::Command;

const FUTURE: &str = "2100-01-01T00:00:00Z";
const PAST: &str = "2001-01-01T00:00:00Z";

/// The feasible paper case with this `not_after`.
fn request(not_after: &str) -> String {
    let mut v: Value =
        serde_json::from_str(&std::fs::read_to_string(fixture("paper-feasible/request.json")).unwrap())
            .unwrap();
    v["not_after"] = json!(not_after);
    v.to_string()
}

fn create(server: &Server, body: &str) -> Value {
    let response = server.post("/v1/gain-tables", body);
    assert_eq!(response.status().as_u16(), 201);
    response.json().unwrap()
}

fn write(dir: &Path, name: &str, contents: &str) -> PathBuf {
    let path = dir.join(name);
    std::fs::write(&path, contents).unwrap();
    path
}

/// Changes one byte of the decoded part `index` (1 payload, 2 signature) of a compact JWS.
fn alter(jws: &str, index: usize) -> String {
    let mut parts: Vec<String> = jws.split('.').map(str::to_string).collect();
    let mut bytes = URL_SAFE_NO_PAD.decode(&parts[index]).unwrap();
    let i = bytes.len() / 2;
    bytes[i] ^= 0x01;
    parts[index] = URL_SAFE_NO_PAD.encode(bytes);
    parts.join(".")
}

/// The table with F_1[0][0] increased by 100, signed again by the service's own key: the
/// signature holds, the certificate does not.
fn edited_gain(server: &Server, table: &Value) -> String {
    let mut t = table.clone();
    let f = t["controller"]["gains"][0][0][0].as_f64().unwrap();
    t["controller"]["gains"][0][0][0] = json!(f + 100.0);
    let keys = pdc_gains::signing::Keyring::open(&server.data_dir).unwrap();
    keys.sign(serde_json::to_string(&t).unwrap().as_bytes())
}

/// `pdc-gains verify FILE --jwks JWKS [extra]`: (exit code, report).
fn verify(table: &Path, pin: &[&str], extra: &[&str]) -> (i32, Value, String) {
    let mut args = vec!["verify", table.to_str().unwrap()];
    args.extend_from_slice(pin);
    args.extend_from_slice(extra);
    run_cli(&args)
}

fn assert_rejected(result: (i32, Value, String), reason: &str) {
    let (code, report, stderr) = result;
    assert_eq!(code, 1, "{report} {stderr}");
    assert_eq!(report["accepted"], false);
    let reasons = report["reasons"].to_string();
    assert!(reasons.contains(reason), "expected {reason:?} in {reasons}");
    assert!(stderr.contains("rejected"), "{stderr}");
}

/// Asserts the client's answer (`client_at_point`'s) is a refusal for `reason`.
fn assert_client_rejects((code, out, stderr): (i32, Value, String), reason: &str) {
    assert_eq!(code, 1, "{out} {stderr}");
    assert_eq!(out["accepted"], false);
    assert!(out["reason"].as_str().unwrap().contains(reason), "expected {reason:?} in {out}");
}

fn controller(table: &Value) -> PdcController {
    let premises = table["membership"]["premises"].as_array().unwrap();
    let bounds =
        [0, 1, 2, 3].map(|p| (premises[p]["lo"].as_f64().unwrap(), premises[p]["hi"].as_f64().unwrap()));
    let f = table["controller"]["gains"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| Matrix2x3::from_fn(|r, c| m[r][c].as_f64().unwrap()))
        .collect();
    PdcController::new(bounds, f, Vec::new())
}

#[test]
fn robot_side_verification_exports_and_reference_client() {
    let dir = tempfile::tempdir().unwrap();
    let work = tempfile::tempdir().unwrap();
    let w = work.path();
    let server = Server::start(dir.path(), &[]);
    let fresh = create(&server, &request(FUTURE));
    let expired = create(&server, &request(PAST));
    let id = fresh["id"].as_str().unwrap();
    let table = &fresh["table"];
    assert_eq!(table["not_after"], FUTURE);
    assert_eq!(table["specification"]["not_after"], FUTURE);
    assert_ne!(expired["id"], fresh["id"], "not_after is part of the content hash");
    let bad = problem(server.post("/v1/gain-tables", &request("tomorrow")), 422);
    assert_eq!(bad["field"], "not_after");

    let jwks = server.get("/.well-known/jwks.json").text().unwrap();
    let jwks_file = write(w, "jwks.json", &jwks);
    let kid = table["provenance"]["key_id"].as_str().unwrap();
    let pem_file = write(w, "key.pem", &server.get(&format!("/v1/keys/{kid}.pem")).text().unwrap());
    let other = tempfile::tempdir().unwrap();
    let other_jwks =
        serde_json::to_string(&pdc_gains::signing::Keyring::open(other.path()).unwrap().jwks()).unwrap();
    let wrong_jwks = write(w, "wrong-jwks.json", &other_jwks);
    let pin = ["--jwks", jwks_file.to_str().unwrap()];
    let wrong = ["--jwks", wrong_jwks.to_str().unwrap()];

    let jws = fresh["jws"].as_str().unwrap();
    let jws_file = write(w, "table.jws", jws);
    let doc_file = write(w, "table.json", &server.get(&format!("/v1/gain-tables/{id}")).text().unwrap());
    let payload_file = write(w, "payload.jws", &alter(jws, 1));
    let signature_file = write(w, "signature.jws", &alter(jws, 2));
    let edited_file = write(w, "edited.jws", &edited_gain(&server, table));
    let expired_file = write(w, "expired.jws", expired["jws"].as_str().unwrap());

    // The Rust verifier, through the real binary.
    for (file, pin) in [
        (&jws_file, &pin[..]),
        (&doc_file, &pin[..]),
        (&jws_file, &["--key", pem_file.to_str().unwrap()][..]),
    ] {
        let (code, report, stderr) = verify(file, pin, &[]);
        assert_eq!(code, 0, "{report} {stderr}");
        assert_eq!(report["accepted"], true);
        assert_eq!(report["table_id"], id);
        assert_eq!(report["kid"], kid);
        let names: Vec<&str> =
            report["checks"].as_array().unwrap().iter().map(|c| c["name"].as_str().unwrap()).collect();
        for name in [
            "signature",
            "identity",
            "controller_certificate",
            "observer_certificate",
            "exact_certificate",
            "expiry",
        ] {
            assert!(names.contains(&name), "{name} in {names:?}");
        }
    }
    assert_rejected(verify(&jws_file, &wrong, &[]), "unknown key");
    assert_rejected(verify(&payload_file, &pin, &[]), "signature");
    assert_rejected(verify(&signature_file, &pin, &[]), "signature");
    assert_rejected(verify(&edited_file, &pin, &[]), "controller_certificate");
    assert_rejected(verify(&edited_file, &pin, &[]), "exact_certificate: ");
    assert_rejected(verify(&expired_file, &pin, &[]), "expired at 2001-01-01T00:00:00Z");
    let (code, report, _) = verify(&expired_file, &pin, &["--allow-expired"]);
    assert_eq!((code, &report["accepted"]), (0, &json!(true)), "{report}");
    let (code, _, stderr) = run_cli(&["verify", jws_file.to_str().unwrap()]);
    assert_eq!(code, 2, "{stderr}");

    exports(&server, id, table, w, &jws_file);

    if python() {
        reference_client(
            &server,
            id,
            table,
            w,
            &jws_file,
            &jwks_file,
            &wrong_jwks,
            &payload_file,
            &signature_file,
            &edited_file,
            &expired_file,
        );
    }
    key_rotation(server, &jws_file, &jwks_file);
}

/// The Python client: start-up from the profile, u against the Rust runtime, the same rejections.
#[allow(clippy::too_many_arguments)]
fn reference_client(
    server: &Server,
    id: &str,
    table: &Value,
    w: &Path,
    jws_file: &Path,
    jwks_file: &Path,
    wrong_jwks: &Path,
    payload_file: &Path,
    signature_file: &Path,
    edited_file: &Path,
    expired_file: &Path,
) {
    // The Python client: start-up from the profile, then the same rejections.
    let put =
        server.send_json(reqwest::Method::PUT, "/v1/profiles/robot-1", &json!({"table_id": id}).to_string());
    assert_eq!(put.status().as_u16(), 201);
    let ctl = controller(table);
    let mut rng = rand::rngs::StdRng::seed_from_u64(7);
    let spec = &table["specification"];
    let (bx, by, bt) = (
        spec["error_box"]["x"].as_f64().unwrap(),
        spec["error_box"]["y"].as_f64().unwrap(),
        spec["error_box"]["theta"].as_f64().unwrap(),
    );
    let vb = &spec["velocity_bounds"];
    let (v_min, v_max, w_max) =
        (vb["v_min"].as_f64().unwrap(), vb["v_max"].as_f64().unwrap(), vb["w_max"].as_f64().unwrap());
    let cases: Vec<(f64, f64, Vector3<f64>)> = (0..200)
        .map(|_| {
            (
                rng.random_range(v_min..=v_max),
                rng.random_range(-w_max..=w_max),
                Vector3::new(
                    rng.random_range(-bx..=bx),
                    rng.random_range(-by..=by),
                    rng.random_range(-bt..=bt),
                ),
            )
        })
        .collect();
    let cases_json: Vec<Value> =
        cases.iter().map(|(v, wr, e)| json!({"v_r": v, "w_r": wr, "e": [e.x, e.y, e.z]})).collect();
    let cases_file = write(w, "cases.json", &Value::from(cases_json).to_string());
    let (code, out, stderr) = client(&[
        "--base",
        &server.base,
        "--profile",
        "robot-1",
        "--jwks",
        jwks_file.to_str().unwrap(),
        "--cases",
        cases_file.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{out} {stderr}");
    assert_eq!(out["table_id"], id);
    let u = out["u"].as_array().unwrap();
    assert_eq!(u.len(), cases.len());
    for ((v_r, w_r, e), u) in cases.iter().zip(u) {
        let s = ctl.schedule(*v_r, *w_r, e);
        let reference = Reference { pose: Vector3::zeros(), v: *v_r, w: *w_r };
        let expected = ctl.command(&reference, e, &ctl.feedback(&s, e));
        for k in 0..2 {
            let got = u[k].as_f64().unwrap();
            assert!((got - expected[k]).abs() <= 1e-12, "u[{k}] = {got}, Rust {} at {e:?}", expected[k]);
        }
    }
    let one = client_at_point(jws_file, jwks_file, &[]);
    assert_eq!(one.0, 0, "{one:?}");
    assert_client_rejects(client_at_point(jws_file, wrong_jwks, &[]), "unknown key");
    assert_client_rejects(client_at_point(payload_file, jwks_file, &[]), "signature");
    assert_client_rejects(client_at_point(signature_file, jwks_file, &[]), "signature");
    assert_client_rejects(client_at_point(edited_file, jwks_file, &[]), "certificate: Lemma");
    assert_client_rejects(client_at_point(expired_file, jwks_file, &[]), "expired");
    let (code, out, stderr) = client_at_point(expired_file, jwks_file, &["--allow-expired"]);
    assert_eq!(code, 0, "{out} {stderr}");
}

/// After `keys rotate`, `keys jwks` lists the old and the new key before the service signs with
/// the new one; the old table keeps verifying with that JWKS, and the JWKS served after the
/// restart is the same.
fn key_rotation(server: Server, jws_file: &Path, old_jwks: &Path) {
    let data_dir = server.data_dir.clone();
    let data = data_dir.to_str().unwrap();
    let (code, _, stderr) = run_cli(&["keys", "rotate", "--data-dir", data]);
    assert_eq!(code, 0, "{stderr}");
    let (code, jwks, stderr) = run_cli(&["keys", "jwks", "--data-dir", data]);
    assert_eq!(code, 0, "{stderr}");
    assert_eq!(jwks["keys"].as_array().unwrap().len(), 2);
    let new_jwks = write(jws_file.parent().unwrap(), "rotated-jwks.json", &jwks.to_string());
    let (code, report, _) = verify(jws_file, &["--jwks", new_jwks.to_str().unwrap()], &[]);
    assert_eq!(code, 0, "old tables verify with the rotated JWKS: {report}");
    server.stop();
    let server = Server::start(&data_dir, &[]);
    let served: Value = server.get("/.well-known/jwks.json").json().unwrap();
    assert_eq!(served, jwks, "the JWKS shipped before the restart is the one served after it");
    let fresh = create(&server, &request("2099-01-01T00:00:00Z"));
    let jws = write(jws_file.parent().unwrap(), "rotated.jws", fresh["jws"].as_str().unwrap());
    assert_rejected(verify(&jws, &["--jwks", old_jwks.to_str().unwrap()], &[]), "unknown key");
    let (code, report, _) = verify(&jws, &["--jwks", new_jwks.to_str().unwrap()], &[]);
    assert_eq!(code, 0, "{report}");
}

/// The ROS 2 parameter file and the C header, over HTTP and offline.
fn exports(server: &Server, id: &str, table: &Value, w: &Path, jws_file: &Path) {
    let ros2 = server.get(&format!("/v1/gain-tables/{id}?format=ros2&node=my_robot"));
    assert_eq!(ros2.status().as_u16(), 200);
    assert_eq!(ros2.headers()["content-type"], "application/yaml");
    let yaml = ros2.text().unwrap();
    let (code, offline, stderr) = {
        let out = Command::new(env!("CARGO_BIN_EXE_pdc-gains"))
            .args(["export", jws_file.to_str().unwrap(), "--format", "ros2", "--node", "my_robot"])
            .output()
            .unwrap();
        (
            out.status.code(),
            String::from_utf8(out.stdout).unwrap(),
            String::from_utf8_lossy(&out.stderr).into_owned(),
        )
    };
    assert_eq!(code, Some(0), "{stderr}");
    assert_eq!(offline, yaml, "the offline export is the served one");
    let default_node = server.get(&format!("/v1/gain-tables/{id}?format=ros2")).text().unwrap();
    assert!(default_node.contains("\npdc_controller:\n  ros__parameters:\n"));

    let parsed: Value = serde_norway::from_str(&yaml).unwrap();
    let p = &parsed["my_robot"]["ros__parameters"];
    assert_eq!(p["table_id"], id);
    assert_eq!(p["specification_hash"], table["provenance"]["specification_hash"]);
    for (name, count, rows, cols) in [
        ("controller_gains", Some(16), 2, 3),
        ("observer_gains", Some(16), 3, 3),
        ("lyapunov_x", None, 3, 3),
        ("lyapunov_p", None, 3, 3),
    ] {
        let flat = p[name].as_array().unwrap_or_else(|| panic!("{name} in {p}"));
        assert_eq!(flat.len(), count.unwrap_or(1) * rows * cols, "{name}");
        assert!(flat.iter().all(Value::is_f64), "{name} are doubles");
        assert_eq!(p[format!("{name}_rows")], rows);
        assert_eq!(p[format!("{name}_cols")], cols);
        if let Some(n) = count {
            assert_eq!(p[format!("{name}_count")], n);
        }
    }
    // F_i[r][c] at (i-1)*6 + 3r + c, exactly.
    let f = &table["controller"]["gains"];
    for (i, r, c) in [(0, 0, 0), (4, 1, 2), (15, 1, 1)] {
        assert_eq!(p["controller_gains"][i * 6 + 3 * r + c].as_f64(), f[i][r][c].as_f64());
    }
    assert_eq!(p["premise_lo"].as_array().unwrap().len(), 4);
    assert_eq!(p["predictor_tau"].as_f64(), Some(0.132));
    assert_eq!(p["predictor_gain"].as_f64(), table["predictor"]["gain"].as_f64());
    if tools::python_modules(&["yaml"], "PyYAML's reading of the ROS 2 parameter file") {
        // PyYAML (YAML 1.1) must read every number of a double array as a float.
        let check = "import sys, yaml; p = yaml.safe_load(open(sys.argv[1]))['my_robot']['ros__parameters']; \
                     assert all(isinstance(x, float) for k in ('controller_gains', 'observer_gains', 'lyapunov_x', \
                     'lyapunov_p', 'premise_lo', 'premise_hi') for x in p[k]), p; \
                     assert len(p['controller_gains']) == 96 and len(p['observer_gains']) == 144; print('ok')";
        let file = write(w, "params.yaml", &yaml);
        let out = Command::new("python3").args(["-c", check]).arg(&file).output().unwrap();
        assert!(out.status.success(), "PyYAML: {}", String::from_utf8_lossy(&out.stderr));
    }

    let header = server.get(&format!("/v1/gain-tables/{id}?format=c-header"));
    assert_eq!(header.status().as_u16(), 200);
    assert!(header.headers()["content-type"].to_str().unwrap().starts_with("text/x-c"));
    let header = header.text().unwrap();
    assert!(
        header.contains(id) && header.contains(table["provenance"]["specification_hash"].as_str().unwrap())
    );
    write(w, "pdc_gains.h", &header);
    let program = r#"#include <stdio.h>
#include "pdc_gains.h"
#include "pdc_gains.h"
int main(void) {
    printf("%.17g %.17g %.17g %.17g %d %s\n", PDC_F[0][0][0], PDC_K[15][2][1], PDC_PREMISE_LO[1],
           PDC_PREDICTOR_GAIN, PDC_RULES, PDC_TABLE_ID);
    return 0;
}
"#;
    let source = write(w, "main.c", program);
    if tools::cc("compiling the exported C header") {
        let exe = w.join("main");
        let out = Command::new("cc")
            .args(["-std=c99", "-Wall", "-Wextra", "-Werror", "-o"])
            .arg(&exe)
            .arg(&source)
            .current_dir(w)
            .output()
            .unwrap();
        assert!(out.status.success(), "cc: {}", String::from_utf8_lossy(&out.stderr));
        let out = Command::new(&exe).output().unwrap();
        let printed = String::from_utf8(out.stdout).unwrap();
        let fields: Vec<&str> = printed.split_whitespace().collect();
        let number = |i: usize| fields[i].parse::<f64>().unwrap();
        assert_eq!(number(0), f[0][0][0].as_f64().unwrap(), "F_1[0][0] exactly");
        assert_eq!(number(1), table["observer"]["gains"][15][2][1].as_f64().unwrap());
        assert_eq!(number(2), table["membership"]["premises"][1]["lo"].as_f64().unwrap());
        assert_eq!(number(3), table["predictor"]["gain"].as_f64().unwrap());
        assert_eq!(fields[4], "16");
        assert_eq!(fields[5], id);
    }

    let json_doc = server.get(&format!("/v1/gain-tables/{id}?format=json"));
    assert_eq!(json_doc.headers()["content-type"], "application/json");
    let bad = problem(server.get(&format!("/v1/gain-tables/{id}?format=xml")), 400);
    assert_eq!(bad["field"], "format");
    let bad = problem(server.get(&format!("/v1/gain-tables/{id}?format=ros2&node=bad-name")), 400);
    assert_eq!(bad["field"], "node");
    problem(server.get("/v1/gain-tables/00000000000000000000000000000000?format=ros2"), 404);
    let (code, _, stderr) = run_cli(&["export", jws_file.to_str().unwrap(), "--format", "xml"]);
    assert_eq!(code, 2, "{stderr}");
}

/// A stand-in service on 127.0.0.1 that answers every request with `status`, `content_type`
/// and `body`, until the test ends (its thread is detached; each answer closes the connection).
fn stub_service(status: &str, content_type: &str, body: &str) -> String {
    use std::io::{Read, Write};
    let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let base = format!("http://{}", listener.local_addr().unwrap());
    let answer = format!(
        "HTTP/1.1 {status}\r\nContent-Type: {content_type}\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{body}",
        body.len()
    );
    std::thread::spawn(move || {
        for stream in listener.incoming().take(20) {
            let Ok(mut stream) = stream else { continue };
            stream.set_read_timeout(Some(std::time::Duration::from_secs(5))).unwrap();
            let (mut head, mut buf) = (Vec::new(), [0u8; 1024]);
            while !head.windows(4).any(|w| w == b"\r\n\r\n") {
                match stream.read(&mut buf) {
                    Ok(0) | Err(_) => break,
                    Ok(n) => head.extend_from_slice(&buf[..n]),
                }
            }
            let _ = stream.write_all(answer.as_bytes());
        }
    });
    base
}

/// The robot's start-up with `examples/client.py --cache`: the last verified table on disk, used
/// (verified again) when the service is stopped or answers 5xx; a served table that does not
/// verify never replaces it; a tampered or expired cache is refused (expired: unless
/// `--allow-expired`).
#[test]
fn a_robot_starts_from_its_verified_cache_when_the_service_is_down() {
    if !python() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let work = tempfile::tempdir().unwrap();
    let w = work.path();
    let server = Server::start(dir.path(), &[]);
    let fresh = create(&server, &request(FUTURE));
    let expired = create(&server, &request(PAST));
    let id = fresh["id"].as_str().unwrap();
    let put =
        server.send_json(reqwest::Method::PUT, "/v1/profiles/robot-1", &json!({"table_id": id}).to_string());
    assert_eq!(put.status().as_u16(), 201);
    let jwks = write(w, "jwks.json", &server.get("/.well-known/jwks.json").text().unwrap());
    let jwks = jwks.to_str().unwrap().to_string();
    let cache = w.join("cache.jws");
    let cache_arg = cache.to_str().unwrap().to_string();
    let start = |base: &str, extra: &[&str]| {
        let mut args = vec!["--base", base, "--profile", "robot-1", "--jwks", &jwks, "--cache", &cache_arg];
        args.extend_from_slice(extra);
        args.extend_from_slice(&CLIENT_POINT);
        client(&args)
    };

    // Service up: the table is fetched, verified, run, and only then cached.
    let (code, out, stderr) = start(&server.base, &[]);
    assert_eq!(code, 0, "{out} {stderr}");
    assert_eq!((out["table_id"].as_str(), out["source"].as_str()), (Some(id), Some("service")));
    let cached = std::fs::read_to_string(&cache).unwrap();
    assert_eq!(cached.trim(), fresh["jws"].as_str().unwrap());
    let u_service = out["u"].clone();

    // A service that serves a table which does not verify: refused, and the cache is kept.
    let tampered = alter(fresh["jws"].as_str().unwrap(), 1);
    let bad = stub_service("200 OK", "application/jose", &tampered);
    let (code, out, stderr) = start(&bad, &[]);
    assert_eq!(code, 1, "{out} {stderr}");
    assert!(out["reason"].as_str().unwrap().contains("signature"), "{out}");
    assert_eq!(std::fs::read_to_string(&cache).unwrap(), cached, "a table that fails replaced the cache");

    // A 5xx: the cached table, verified again, with the same command.
    let failing = stub_service("503 Service Unavailable", "application/problem+json", "{}");
    let (code, out, stderr) = start(&failing, &[]);
    assert_eq!(code, 0, "{out} {stderr}");
    assert_eq!((out["table_id"].as_str(), out["source"].as_str()), (Some(id), Some("cache")));
    assert!(stderr.contains("answered 503") && stderr.contains("running the cached table"), "{stderr}");
    assert_eq!(out["u"], u_service);
    // A 4xx is the service's answer, not an outage: no fallback.
    let missing = stub_service("404 Not Found", "application/problem+json", "{}");
    assert_eq!(start(&missing, &[]).0, 1);

    // The service stopped: the robot still starts, from its cache.
    let base = server.base.clone();
    server.stop();
    let (code, out, stderr) = start(&base, &[]);
    assert_eq!(code, 0, "{out} {stderr}");
    assert_eq!((out["table_id"].as_str(), out["source"].as_str()), (Some(id), Some("cache")));
    assert!(stderr.contains("unreachable"), "{stderr}");
    assert_eq!(out["u"], u_service);

    // A tampered cache is refused, and so is an expired one unless --allow-expired.
    std::fs::write(&cache, &tampered).unwrap();
    let (code, out, _) = start(&base, &[]);
    assert_eq!(code, 1);
    let reason = out["reason"].as_str().unwrap();
    assert!(reason.contains("cached table is refused") && reason.contains("signature"), "{reason}");
    std::fs::write(&cache, expired["jws"].as_str().unwrap()).unwrap();
    let (code, out, _) = start(&base, &[]);
    assert_eq!(code, 1);
    assert!(out["reason"].as_str().unwrap().contains("expired"), "{out}");
    let (code, out, stderr) = start(&base, &["--allow-expired"]);
    assert_eq!(code, 0, "{out} {stderr}");
    assert_eq!((&out["table_id"], out["source"].as_str()), (&expired["id"], Some("cache")));
    // No cache at all: refused, saying why.
    std::fs::remove_file(&cache).unwrap();
    let (code, out, _) = start(&base, &[]);
    assert_eq!(code, 1);
    assert!(out["reason"].as_str().unwrap().contains("the cache cannot be read"), "{out}");
}

/// A leap second: RFC 3339 allows `23:59:60` as the last second of a UTC month, and the service
/// signs the `not_after` as given. `pdc-gains verify` reads it with the `time` crate, as the
/// instant just before the next second (23:59:59.999999999); the client reads it the same way
/// (to the microsecond): both accept a future one and both refuse a past one as expired. A
/// `:60` anywhere else is refused by the service and the client alike.
#[test]
fn a_leap_second_not_after_is_read_alike_by_verify_and_the_client() {
    let python = python();
    let dir = tempfile::tempdir().unwrap();
    let work = tempfile::tempdir().unwrap();
    let w = work.path();
    let server = Server::start(dir.path(), &[]);
    let jwks = write(w, "jwks.json", &server.get("/.well-known/jwks.json").text().unwrap());
    let pin = ["--jwks", jwks.to_str().unwrap()];
    for (not_after, valid) in [("2099-12-31T23:59:60Z", true), ("2016-12-31T23:59:60Z", false)] {
        let created = create(&server, &request(not_after));
        assert_eq!(created["table"]["not_after"], not_after, "stored as given");
        let file = write(w, "leap.jws", created["jws"].as_str().unwrap());
        let (code, report, stderr) = verify(&file, &pin, &[]);
        if valid {
            assert_eq!(code, 0, "{report} {stderr}");
        } else {
            assert_rejected((code, report, stderr), "expired at 2016-12-31T23:59:60Z");
        }
        if python {
            if valid {
                let (code, out, stderr) = client_at_point(&file, &jwks, &[]);
                assert_eq!(code, 0, "{out} {stderr}");
            } else {
                let refused = client_at_point(&file, &jwks, &[]);
                assert_client_rejects(refused, "expiry: expired at 2016-12-31T23:59:60Z");
            }
        }
    }
    for not_leap in ["2030-06-15T12:00:60Z", "2030-06-30T23:59:60+02:00"] {
        let bad = problem(server.post("/v1/gain-tables", &request(not_leap)), 422);
        assert_eq!(bad["field"], "not_after", "{not_leap}");
    }
    if python {
        let check = "import sys; sys.path.insert(0, sys.argv[1]); import client\n\
            for text in ('2016-12-31T23:59:60Z', '2017-01-01T00:59:60+01:00', '2016-12-31T23:59:60.5z'):\n    \
                assert client.parse_rfc3339(text).isoformat() == '2016-12-31T23:59:59.999999+00:00', text\n\
            for text in ('2030-06-15T12:00:60Z', '2030-06-30T23:59:60+02:00', '2030-06-30T23:59:61Z'):\n    \
                try:\n        client.parse_rfc3339(text)\n    except ValueError:\n        continue\n    \
                raise AssertionError(text)\n";
        let examples = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples");
        let out = Command::new("python3").args(["-c", check]).arg(examples).output().unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    }
}
