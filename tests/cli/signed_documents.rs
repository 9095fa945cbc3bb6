//! `pdc-gains verify` and `pdc-gains export` of the `GET /v1/gain-tables/{id}` document
//! `{"id", "table", "jws"}`: only the JWS payload is signed, so its unsigned `table` and `id`
//! must be the payload's. A document edited beside a valid signature (one gain and the predictor
//! gain changed) is refused by both, naming the edited place; it never reaches an export.

use crate::common::run_cli;
use crate::common::server::Server;
use serde_json::{json, Value};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

/// A served table of the paper's feasible case: its GET document, JWKS, and the served exports.
struct Served {
    _dir: tempfile::TempDir,
    document: Value,
    jwks: String,
    ros2: String,
    c_header: String,
}

fn served() -> &'static Served {
    static SERVED: OnceLock<Served> = OnceLock::new();
    SERVED.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let server = Server::start(dir.path(), &[]);
        let request = std::fs::read_to_string(crate::common::fixture("paper-feasible/request.json")).unwrap();
        let created = server.post("/v1/gain-tables", &request);
        assert_eq!(created.status().as_u16(), 201);
        let id = created.json::<Value>().unwrap()["id"].as_str().unwrap().to_string();
        let get = |path: &str| server.get(path).text().unwrap();
        let served = Served {
            document: serde_json::from_str(&get(&format!("/v1/gain-tables/{id}"))).unwrap(),
            jwks: get("/.well-known/jwks.json"),
            ros2: get(&format!("/v1/gain-tables/{id}?format=ros2")),
            c_header: get(&format!("/v1/gain-tables/{id}?format=c-header")),
            _dir: dir,
        };
        server.stop();
        served
    })
}

fn write(dir: &Path, name: &str, contents: &str) -> PathBuf {
    let path = dir.join(name);
    std::fs::write(&path, contents).unwrap();
    path
}

/// `pdc-gains ARGS`: (exit code, stdout, stderr) as text.
fn run(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_pdc-gains")).args(args).output().unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// The edit: F_1[0][0] -15.32 -> 123.456 and the predictor gain -> 99, in the unsigned
/// `table` only; the JWS is untouched, so its signature still verifies.
fn edited(document: &Value) -> Value {
    let mut d = document.clone();
    d["table"]["controller"]["gains"][0][0][0] = json!(123.456);
    d["table"]["predictor"]["gain"] = json!(99.0);
    d
}

#[test]
fn an_edited_document_is_refused_by_verify_and_never_exported() {
    let s = served();
    let work = tempfile::tempdir().unwrap();
    let w = work.path();
    let jwks = write(w, "jwks.json", &s.jwks);
    let jwks = jwks.to_str().unwrap();
    let signed_gain = s.document["table"]["controller"]["gains"][0][0][0].as_f64().unwrap();
    let file = write(w, "edited.json", &edited(&s.document).to_string());
    let file = file.to_str().unwrap();

    let (code, report, stderr) = run_cli(&["verify", file, "--jwks", jwks]);
    assert_eq!(code, 1, "{report} {stderr}");
    assert_eq!(report["accepted"], false);
    let document = report["checks"].as_array().unwrap().iter().find(|c| c["name"] == "document").unwrap();
    assert_eq!(document["holds"], false, "{report}");
    let detail = document["detail"].as_str().unwrap();
    assert!(
        detail.contains("table.controller.gains[0][0][0] (123.456 unsigned")
            && detail.contains(&format!("{} signed", json!(signed_gain)))
            && detail.contains("table.predictor.gain"),
        "{detail}"
    );
    assert!(stderr.contains("rejected: document: "), "{stderr}");
    // The signature itself still holds: the refusal is the document's, not the JWS's.
    let signature = report["checks"].as_array().unwrap().iter().find(|c| c["name"] == "signature").unwrap();
    assert_eq!(signature["holds"], true, "{report}");

    for format in ["c-header", "ros2", "json"] {
        for pin in [&[][..], &["--jwks", jwks][..]] {
            let mut args = vec!["export", file, "--format", format];
            args.extend_from_slice(pin);
            let (code, stdout, stderr) = run(&args);
            assert_eq!(code, 1, "{format} {pin:?}: {stdout} {stderr}");
            assert!(stdout.is_empty(), "{format} {pin:?} printed {stdout}");
            assert!(stderr.contains("table.controller.gains[0][0][0]"), "{format} {pin:?}: {stderr}");
        }
    }

    // An edited id alone is refused too.
    let mut other_id = s.document.clone();
    other_id["id"] = json!("00000000000000000000000000000000");
    let file = write(w, "other-id.json", &other_id.to_string());
    let (code, _, stderr) = run(&["export", file.to_str().unwrap(), "--format", "ros2"]);
    assert_eq!(code, 1, "{stderr}");
    assert!(stderr.contains("at id ("), "{stderr}");
}

/// The intact document, also re-serialized (pretty, so the bytes differ but not the numbers), is
/// verified and exported as the service renders it; a key makes `export` verify first.
#[test]
fn an_intact_document_exports_the_signed_numbers() {
    let s = served();
    let work = tempfile::tempdir().unwrap();
    let w = work.path();
    let jwks = write(w, "jwks.json", &s.jwks);
    let jwks = jwks.to_str().unwrap();
    let other = tempfile::tempdir().unwrap();
    let other_jwks =
        serde_json::to_string(&pdc_gains::signing::Keyring::open(other.path()).unwrap().jwks()).unwrap();
    let other_jwks = write(w, "other-jwks.json", &other_jwks);
    for (name, text) in [
        ("document.json", s.document.to_string()),
        ("pretty.json", serde_json::to_string_pretty(&s.document).unwrap()),
    ] {
        let file = write(w, name, &text);
        let file = file.to_str().unwrap();
        let (code, report, stderr) = run_cli(&["verify", file, "--jwks", jwks]);
        assert_eq!(code, 0, "{name}: {report} {stderr}");
        let (code, ros2, stderr) = run(&["export", file, "--format", "ros2"]);
        assert_eq!((code, ros2.as_str()), (0, s.ros2.as_str()), "{name}: {stderr}");
        assert!(stderr.contains("signature was not checked"), "{stderr}");
        let (code, header, stderr) = run(&["export", file, "--format", "c-header", "--jwks", jwks]);
        assert_eq!((code, header.as_str()), (0, s.c_header.as_str()), "{name}: {stderr}");
        assert!(!stderr.contains("warning"), "{stderr}");
        let (code, stdout, stderr) =
            run(&["export", file, "--format", "ros2", "--jwks", other_jwks.to_str().unwrap()]);
        assert_eq!(code, 1, "a table signed by an unpinned key is not exported: {stdout}");
        assert!(stdout.is_empty() && stderr.contains("unknown key"), "{stderr}");
    }
    // The unsigned table alone carries no signature: nothing to take signed numbers from.
    let bare = write(w, "bare.json", &s.document["table"].to_string());
    let (code, stdout, stderr) = run(&["export", bare.to_str().unwrap(), "--format", "ros2"]);
    assert_eq!(code, 2, "{stdout} {stderr}");
    assert!(stdout.is_empty() && stderr.contains("no \"jws\""), "{stderr}");
}
