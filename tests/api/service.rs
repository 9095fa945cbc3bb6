//! Black-box tests of `pdc-gains serve`: the real binary on an ephemeral port, over HTTP.

use crate::common::server::{problem, Server};
use crate::common::{fixture, read_fixture, tools};
use base64::engine::general_purpose::{STANDARD, URL_SAFE_NO_PAD};
use base64::Engine;
use ed25519_dalek::{Signature, Verifier, VerifyingKey};
use reqwest::Method;
use serde_json::{json, Value};
use std::os::unix::fs::PermissionsExt;
use std::path::Path;

fn feasible() -> String {
    std::fs::read_to_string(fixture("paper-feasible/request.json")).unwrap()
}

fn with(mut base: Value, f: impl FnOnce(&mut Value)) -> String {
    f(&mut base);
    base.to_string()
}

/// Creates the feasible table, returning (id, response body).
fn create(server: &Server, body: &str) -> (String, String) {
    let response = server.post("/v1/gain-tables", body);
    assert_eq!(response.status().as_u16(), 201);
    let location = response.headers()["location"].to_str().unwrap().to_string();
    let text = response.text().unwrap();
    let doc: Value = serde_json::from_str(&text).unwrap();
    let id = doc["id"].as_str().unwrap().to_string();
    assert_eq!(location, format!("/v1/gain-tables/{id}"));
    (id, text)
}

/// Verifies the compact JWS against the served JWKS, returning the payload bytes.
fn verify_jws(server: &Server, jws: &str) -> Vec<u8> {
    let jwks: Value = server.get("/.well-known/jwks.json").json().unwrap();
    let (input, sig) = jws.rsplit_once('.').unwrap();
    let (header, payload) = input.split_once('.').unwrap();
    let header: Value = serde_json::from_slice(&URL_SAFE_NO_PAD.decode(header).unwrap()).unwrap();
    assert_eq!(header["alg"], "EdDSA");
    let jwk =
        jwks["keys"].as_array().unwrap().iter().find(|k| k["kid"] == header["kid"]).expect("kid in JWKS");
    let x: [u8; 32] = URL_SAFE_NO_PAD.decode(jwk["x"].as_str().unwrap()).unwrap().try_into().unwrap();
    let signature = Signature::from_slice(&URL_SAFE_NO_PAD.decode(sig).unwrap()).unwrap();
    VerifyingKey::from_bytes(&x).unwrap().verify(input.as_bytes(), &signature).expect("the JWS verifies");
    URL_SAFE_NO_PAD.decode(payload).unwrap()
}

/// The raw `table` member of a document, byte for byte.
fn raw_table(document: &str) -> &str {
    let start = document.find("\"table\":").unwrap() + "\"table\":".len();
    &document[start..document.rfind(",\"jws\":").unwrap()]
}

/// Whether the independent JWS verifier can run: python3 with PyJWT and cryptography. It is part
/// of the acceptance: under CI a missing one fails (`.ci/run` installs them), elsewhere the
/// Python part is a named skip.
fn python_verifier() -> bool {
    tools::python_modules(
        &["jwt", "cryptography"],
        "the independent JWS verifier (tests/python/verify_jws.py)",
    )
}

/// Runs the independent JWS verifier on table `id` (when `python`, what [`python_verifier`] said).
fn python_verify(python: bool, server: &Server, id: &str) {
    if !python {
        return;
    }
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/python/verify_jws.py");
    let out = std::process::Command::new("python3").arg(script).arg(&server.base).arg(id).output().unwrap();
    assert!(
        out.status.success(),
        "verify_jws.py failed (pip install -r tests/python/requirements.txt):\n{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

fn list_ids(server: &Server) -> Vec<String> {
    let page: Value = server.get("/v1/gain-tables?limit=100").json().unwrap();
    page["items"].as_array().unwrap().iter().map(|s| s["id"].as_str().unwrap().to_string()).collect()
}

#[test]
fn a_table_is_created_signed_and_survives_kill_9_restart_and_key_rotation() {
    let python = python_verifier();
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(dir.path(), &[]);
    let (id, created) = create(&server, &feasible());
    server.kill9();

    let server = Server::start(dir.path(), &[]);
    let fetched = server.get(&format!("/v1/gain-tables/{id}"));
    assert_eq!(fetched.status().as_u16(), 200);
    let fetched = fetched.text().unwrap();
    assert_eq!(fetched, created, "the table after kill -9 is the one answered with 201");
    let doc: Value = serde_json::from_str(&fetched).unwrap();
    let jose = server
        .client
        .get(server.url(&format!("/v1/gain-tables/{id}")))
        .header("accept", "application/jose")
        .send()
        .unwrap();
    assert_eq!(jose.headers()["content-type"], "application/jose");
    let jws = jose.text().unwrap();
    assert_eq!(jws, doc["jws"].as_str().unwrap());
    assert_eq!(verify_jws(&server, &jws), raw_table(&fetched).as_bytes(), "payload = served table bytes");

    let table = &doc["table"];
    assert_eq!(table["id"], id.as_str());
    assert_eq!(table["controller"]["gains"].as_array().unwrap().len(), 16);
    assert_eq!(table["controller"]["gains"][0].as_array().unwrap().len(), 2);
    assert_eq!(table["controller"]["gains"][0][0].as_array().unwrap().len(), 3);
    assert_eq!(table["observer"]["gains"][15].as_array().unwrap().len(), 3);
    assert!(table["controller"]["lyapunov_x"].is_array() && table["observer"]["lyapunov_p"].is_array());
    assert_eq!(table["membership"]["premises"].as_array().unwrap().len(), 4);
    assert!(table["rule_order"].as_str().unwrap().contains("rule i"));
    let gain = table["predictor"]["gain"].as_f64().unwrap();
    assert!((gain - 1.0 / (std::f64::consts::E * 0.132)).abs() < 1e-12);
    assert_eq!(table["predictor"]["tau"], 0.132);
    assert_eq!(table["certificate"]["holds"], true);
    assert_eq!(table["certificate"]["exact"]["holds"], true, "{}", table["certificate"]["exact"]);
    assert_eq!(table["certificate"]["exact"]["margin"], "1/1000000");
    // The contract's paths: verification metrics per case at the top of `verification`.
    for case in ["predictor", "ts_observer"] {
        assert!(table["verification"][case]["rms_position_error"].as_f64().is_some(), "{case}");
    }
    assert_eq!(table["specification"]["input_limit"]["sigma_squared"], 12.0);
    let provenance = &table["provenance"];
    assert_eq!(provenance["solver"]["name"], "clarabel");
    assert_eq!(&provenance["specification_hash"].as_str().unwrap()[..32], id);
    assert!(provenance["created_at"].as_str().unwrap().ends_with('Z'));

    // The same specification, formatted differently: 200 and the very same table.
    let compact = serde_json::to_string(&read_fixture("paper-feasible/request.json")).unwrap();
    let again = server.post("/v1/gain-tables", &compact);
    assert_eq!(again.status().as_u16(), 200);
    assert_eq!(again.text().unwrap(), created);
    assert_eq!(list_ids(&server), std::slice::from_ref(&id));
    let report = server.get(&format!("/v1/gain-tables/{id}/report.svg"));
    assert_eq!(report.status().as_u16(), 200);
    let unknown = problem(server.get("/v1/gain-tables/0123456789abcdef0123456789abcdef/report.svg"), 404);
    assert!(unknown["detail"].as_str().unwrap().contains("no gain table"));
    python_verify(python, &server, &id);
    assert!(server.stop().success(), "graceful shutdown on SIGTERM");

    let rotated = std::process::Command::new(env!("CARGO_BIN_EXE_pdc-gains"))
        .args(["keys", "rotate", "--data-dir"])
        .arg(dir.path())
        .output()
        .unwrap();
    assert!(rotated.status.success());
    let new_kid = String::from_utf8(rotated.stdout).unwrap().trim().to_string();
    let server = Server::start(dir.path(), &[]);
    let jwks: Value = server.get("/.well-known/jwks.json").json().unwrap();
    assert_eq!(jwks["keys"].as_array().unwrap().len(), 2);
    assert_eq!(server.get(&format!("/v1/gain-tables/{id}")).text().unwrap(), created, "restart keeps tables");
    python_verify(python, &server, &id);
    let other =
        with(read_fixture("paper-feasible/request.json"), |v| v["simulation"] = json!({"step": 0.002}));
    let (other_id, other_doc) = create(&server, &other);
    assert_ne!(other_id, id);
    let other_doc: Value = serde_json::from_str(&other_doc).unwrap();
    assert_eq!(other_doc["table"]["provenance"]["key_id"], new_kid.as_str());
    assert_eq!(other_doc["table"]["specification"]["simulation"]["step"], 0.002);
    assert_eq!(other_doc["table"]["verification"]["step"], 0.002);
    python_verify(python, &server, &other_id);
}

#[test]
fn an_infeasible_specification_is_422_with_the_nearest_feasible_settings() {
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(dir.path(), &[]);
    let body = std::fs::read_to_string(fixture("paper/request.json")).unwrap();
    let p = problem(server.post("/v1/gain-tables", &body), 422);
    assert_eq!(p["failed"][0]["condition"], "lemma2_input_limit");
    let sigma = p["nearest_feasible"]["sigma_squared"].as_f64().unwrap();
    assert!(sigma > 5.0 && sigma < 12.0, "{sigma}");
    assert!(p["nearest_feasible"]["decay_rate"].as_f64().unwrap() < 0.05);
    // Remembered, not searched again: the same answer, and no synthesis started for it.
    let syntheses = || {
        let metrics = server.get("/metrics").text().unwrap();
        metrics.lines().find_map(|l| l.strip_prefix("pdc_syntheses_total ")).unwrap().to_string()
    };
    let before = syntheses();
    assert_eq!(problem(server.post("/v1/gain-tables", &body), 422), p, "the answer is remembered");
    assert_eq!(syntheses(), before);
    assert!(list_ids(&server).is_empty(), "nothing stored");
}

#[test]
fn certified_gains_that_fail_verification_or_an_unstable_predictor_are_not_signed() {
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(dir.path(), &[]);
    let base = read_fixture("paper-feasible/request.json");
    // l tau = 20 x 0.132 = 2.64 > pi/2: refused before any synthesis, naming the field.
    let unstable = with(base.clone(), |v| v["delay"]["predictor_gain"] = json!(20.0));
    let p = problem(server.post("/v1/gain-tables", &unstable), 422);
    assert_eq!(p["field"], "delay.predictor_gain");
    assert!(p["detail"].as_str().unwrap().contains("pi/2"), "{p}");
    // Eq. 22 as printed (the wrong sign) makes the prescribed predictor case diverge once the
    // measurements are noisy (without noise its estimate stays exact): the gains are certified,
    // but no table is signed, and the failed verification is returned.
    let noise = json!({"position_std": 0.002, "heading_std": 0.01, "seed": 1});
    let printed = with(base, |v| v["simulation"] = json!({"predictor_sign": "printed", "noise": noise}));
    let p = problem(server.post("/v1/gain-tables", &printed), 422);
    assert_eq!(p["type"], "urn:pdc-gains:problem:verification-failed");
    assert_eq!(p["verification"]["predictor"]["diverged"], true);
    assert!(p["detail"].as_str().unwrap().contains("predictor case diverged"), "{p}");
    assert!(list_ids(&server).is_empty(), "nothing stored");
}

#[test]
fn certification_of_the_printed_gains_is_reported_and_not_stored() {
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(dir.path(), &[]);
    let body = std::fs::read_to_string(fixture("paper/printed-gains.json")).unwrap();
    let response = server.post("/v1/certifications", &body);
    assert_eq!(response.status().as_u16(), 200);
    let report: Value = response.json().unwrap();
    assert_eq!(report["holds"], false);
    assert_eq!(report["lemma1"]["holds"], true);
    assert!(list_ids(&server).is_empty());
    let bad = with(read_fixture("paper/printed-gains.json"), |v| v["controller_gains"] = json!("no"));
    assert_eq!(problem(server.post("/v1/certifications", &bad), 422)["field"], "controller_gains");
}

#[test]
fn a_profile_follows_the_table_it_points_at() {
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(dir.path(), &[]);
    let put = |name: &str, id: &str| {
        server.send_json(Method::PUT, &format!("/v1/profiles/{name}"), &json!({"table_id": id}).to_string())
    };
    problem(put("robot-1", "0123456789abcdef0123456789abcdef"), 404);
    assert_eq!(problem(put("Robot_1", "x"), 400)["field"], "name");
    let (id, created) = create(&server, &feasible());
    assert_eq!(put("robot-1", &id).status().as_u16(), 201);
    assert_eq!(put("robot-1", &id).status().as_u16(), 200);
    let followed = server.get("/v1/profiles/robot-1/gain-table");
    assert_eq!(followed.status().as_u16(), 200);
    assert_eq!(followed.text().unwrap(), created);
    let jose = server
        .client
        .get(server.url("/v1/profiles/robot-1/gain-table"))
        .header("accept", "application/jose")
        .send()
        .unwrap();
    assert_eq!(jose.headers()["content-type"], "application/jose");
    verify_jws(&server, &jose.text().unwrap());
    problem(server.get("/v1/profiles/nobody/gain-table"), 404);
    let extra = json!({"table_id": id, "extra": 1}).to_string();
    problem(server.send_json(Method::PUT, "/v1/profiles/robot-1", &extra), 422);
}

#[test]
fn writes_need_the_token_and_a_refused_write_changes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(dir.path(), &[]);
    let attempts = [
        (Method::POST, "/v1/gain-tables"),
        (Method::POST, "/v1/certifications"),
        (Method::PUT, "/v1/profiles/p"),
        (Method::POST, "/v1/trajectories"),
        (Method::POST, "/v1/simulations"),
    ];
    for (method, path) in attempts {
        for token in [None, Some("wrong-token-wrong-token")] {
            let mut request = server
                .client
                .request(method.clone(), server.url(path))
                .header("content-type", "application/json")
                .body(feasible());
            if let Some(t) = token {
                request = request.bearer_auth(t);
            }
            let response = request.send().unwrap();
            assert_eq!(response.headers()["www-authenticate"], "Bearer");
            problem(response, 401);
        }
    }
    assert!(list_ids(&server).is_empty(), "nothing was created");
    problem(server.get("/v1/profiles/p/gain-table"), 404);
    // The scheme is case-insensitive: a lower-case `bearer` with the right token is let through
    // (to a 404 for the unknown table, not a 401).
    let lower = server
        .client
        .put(server.url("/v1/profiles/p"))
        .header("authorization", format!("bearer {}", server.token()))
        .header("content-type", "application/json")
        .body(json!({"table_id": "0123456789abcdef0123456789abcdef"}).to_string())
        .send()
        .unwrap();
    assert_ne!(lower.status().as_u16(), 401);
    drop(server);

    let server = Server::start(dir.path(), &["--require-token-for-reads"]);
    problem(server.get("/v1/gain-tables"), 401);
    problem(server.get("/.well-known/jwks.json"), 401);
    assert_eq!(
        server.authorized(server.client.get(server.url("/v1/gain-tables"))).send().unwrap().status().as_u16(),
        200
    );
    assert_eq!(server.get("/healthz").status().as_u16(), 200);
}

#[test]
fn every_kind_of_bad_input_is_a_problem_naming_the_field() {
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(dir.path(), &[]);
    let base = read_fixture("paper-feasible/request.json");
    assert_eq!(problem(server.post("/v1/gain-tables", "{\"velocity_bounds\": "), 400)["field"], "");
    let unknown = with(base.clone(), |v| v["extra"] = json!(1));
    assert!(problem(server.post("/v1/gain-tables", &unknown), 422)["detail"]
        .as_str()
        .unwrap()
        .contains("extra"));
    let wrong_type = with(base.clone(), |v| v["error_box"]["theta"] = json!("wide"));
    assert_eq!(problem(server.post("/v1/gain-tables", &wrong_type), 422)["field"], "error_box.theta");
    let invalid = with(base.clone(), |v| v["velocity_bounds"]["v_min"] = json!(0.0));
    assert_eq!(problem(server.post("/v1/gain-tables", &invalid), 422)["field"], "velocity_bounds.v_min");
    let outside = with(base.clone(), |v| v["input_limit"]["initial_error"][1] = json!(0.5));
    assert_eq!(
        problem(server.post("/v1/gain-tables", &outside), 422)["field"],
        "input_limit.initial_error[1]"
    );
    let huge = feasible().replace("\"decay_rate\": 0.05", "\"decay_rate\": 1e999");
    let p = server.post("/v1/gain-tables", &huge);
    let status = p.status().as_u16();
    assert!(matches!(status, 400 | 422), "{status}");
    assert!(problem(p, status)["field"].is_string());
    let missing = with(base.clone(), |v| {
        v.as_object_mut().unwrap().remove("observer");
    });
    assert!(problem(server.post("/v1/gain-tables", &missing), 422)["detail"]
        .as_str()
        .unwrap()
        .contains("observer"));
    problem(server.post("/v1/gain-tables", "[1, 2]"), 422);
    let no_type =
        server.authorized(server.client.post(server.url("/v1/gain-tables"))).body(feasible()).send().unwrap();
    problem(no_type, 415);
    let oversized = format!("{{\"pad\": \"{}\"}}", "x".repeat(1024 * 1024 + 1024));
    // The server answers before reading the whole body and then closes the connection: keep the
    // client from reusing it.
    let too_large = server
        .authorized(server.client.post(server.url("/v1/gain-tables")))
        .header("content-type", "application/json")
        .header("connection", "close")
        .body(oversized)
        .send()
        .unwrap();
    problem(too_large, 413);
    problem(server.get("/no/such/route"), 404);
    problem(server.get("/v1/gain-tables/0123456789abcdef0123456789abcdef"), 404);
    problem(server.get("/v1/gain-tables/..%2F..%2Fetc"), 404);
    let wrong_method = server.client.delete(server.url("/v1/gain-tables")).send().unwrap();
    assert_eq!(wrong_method.headers()["allow"], "POST,GET,HEAD");
    problem(wrong_method, 405);
    assert_eq!(problem(server.get("/v1/gain-tables?limit=0"), 400)["field"], "limit");
    assert_eq!(problem(server.get("/v1/gain-tables?limit=many"), 400)["field"], "limit");
    assert_eq!(problem(server.get("/v1/gain-tables/x?format=pdf"), 400)["field"], "format");
    // Not UTF-8 in a path parameter: problem+json naming it, not axum's plain text.
    assert_eq!(problem(server.get("/v1/gain-tables/%FF"), 400)["field"], "id");
    assert_eq!(problem(server.get("/v1/profiles/%C3%28/gain-table"), 400)["field"], "name");
    problem(server.get("/v1/keys/unknown.pem"), 404);
    // An invented method is a 405 and is counted as OTHER, so clients cannot grow the metrics.
    let invented = reqwest::Method::from_bytes(b"FOO123").unwrap();
    problem(server.client.request(invented, server.url("/healthz")).send().unwrap(), 405);
    let metrics = server.get("/metrics").text().unwrap();
    assert!(metrics.contains("method=\"OTHER\"") && !metrics.contains("FOO123"), "{metrics}");
    assert!(list_ids(&server).is_empty());
}

#[test]
fn a_full_synthesis_queue_answers_503_with_retry_after() {
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(dir.path(), &["--synthesis-workers", "1", "--synthesis-queue", "0"]);
    // The worker's job must outlast the wait below: a frontier of 24 points is several seconds of
    // solves (an infeasible synthesis, this test's first job once, now answers in under 0.7 s).
    let spec: serde_json::Value = serde_json::from_str(&feasible()).unwrap();
    let slow = serde_json::json!({"specification": spec, "points": 24}).to_string();
    std::thread::scope(|s| {
        let first = s.spawn(|| server.post("/v1/frontiers", &slow).status().as_u16());
        std::thread::sleep(std::time::Duration::from_millis(700));
        let busy = server.post("/v1/gain-tables", &feasible());
        assert_eq!(busy.headers()["retry-after"], "5");
        problem(busy, 503);
        assert_eq!(server.get("/healthz").status().as_u16(), 200, "reads stay available");
        assert_eq!(first.join().unwrap(), 200);
    });
    let metrics = server.get("/metrics").text().unwrap();
    assert!(metrics.contains("pdc_syntheses_rejected_total 1"), "{metrics}");
    assert!(metrics.contains("pdc_http_request_duration_seconds_bucket"));
}

#[test]
fn the_private_key_and_token_stay_private() {
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(dir.path(), &[]);
    let (id, table) = create(&server, &feasible());
    let key_file = dir.path().join("keys/key-0001.pem");
    for file in [&key_file, &dir.path().join("api-token")] {
        assert_eq!(
            std::fs::metadata(file).unwrap().permissions().mode() & 0o777,
            0o600,
            "{}",
            file.display()
        );
    }
    let pem = std::fs::read_to_string(&key_file).unwrap();
    let b64: String = pem.lines().filter(|l| !l.starts_with("-----")).collect();
    let der = STANDARD.decode(&b64).unwrap();
    // PKCS#8: the seed follows OCTET STRING { OCTET STRING (32) } = 04 22 04 20.
    let at = der.windows(4).position(|w| w == [0x04, 0x22, 0x04, 0x20]).expect("an Ed25519 PKCS#8 key") + 4;
    let seed = &der[at..at + 32];
    let secrets =
        [b64.clone(), URL_SAFE_NO_PAD.encode(seed), STANDARD.encode(seed), hex::encode(seed), server.token()];
    let jwks: Value = server.get("/.well-known/jwks.json").json().unwrap();
    let kid = jwks["keys"][0]["kid"].as_str().unwrap().to_string();
    assert!(jwks["keys"][0].get("d").is_none());
    let mut bodies = vec![table, serde_json::to_string(&jwks).unwrap()];
    for path in [
        "/openapi.json",
        "/metrics",
        "/healthz",
        "/readyz",
        "/v1/gain-tables",
        &format!("/v1/keys/{kid}.pem"),
        &format!("/v1/gain-tables/{id}"),
    ] {
        let response = server.get(path);
        assert_eq!(response.status().as_u16(), 200, "{path}");
        bodies.push(response.text().unwrap());
    }
    assert!(bodies.iter().any(|b| b.contains("BEGIN PUBLIC KEY")));
    for body in &bodies {
        for secret in &secrets {
            assert!(!body.contains(secret.as_str()), "a secret leaked");
        }
    }
    let docs = server.get("/docs/");
    assert_eq!(docs.status().as_u16(), 200);
    assert!(docs.text().unwrap().contains("swagger"));
}

#[test]
fn the_healthcheck_subcommand_reports_the_service_state() {
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(dir.path(), &[]);
    let addr = server.base.trim_start_matches("http://").to_string();
    let check = |addr: &str| {
        std::process::Command::new(env!("CARGO_BIN_EXE_pdc-gains"))
            .args(["healthcheck", "--addr", addr])
            .output()
            .unwrap()
            .status
            .success()
    };
    assert!(check(&addr));
    assert_eq!(server.get("/readyz").status().as_u16(), 200);
    assert!(server.stop().success());
    assert!(!check(&addr), "a stopped service is unhealthy");
}
