//! Named write tokens: a token file of `name token` lines, re-read on SIGHUP.

use crate::common::server::{problem, Server};
use reqwest::blocking::Response;
use std::os::unix::fs::PermissionsExt;
use std::path::Path;
use std::time::{Duration, Instant};

pub const ALICE: &str = "alice-0123456789abcdef";
pub const BOB: &str = "bob-0123456789abcdef00";
pub const CAROL: &str = "carol-0123456789abcdef";

pub fn write_token_file(path: &Path, text: &str) {
    std::fs::write(path, text).unwrap();
    std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o600)).unwrap();
}

/// A service whose token file names alice and bob.
pub fn start_with_writers(dir: &Path) -> (Server, std::path::PathBuf) {
    let file = dir.join("tokens");
    write_token_file(&file, &format!("# writers of the lab\nalice {ALICE}\nbob {BOB}\n"));
    let server = Server::start(&dir.join("data"), &["--api-token-file", file.to_str().unwrap()]);
    (server, file)
}

/// A PUT of profile `name` to `table_id` with `token`.
pub fn put_profile(server: &Server, token: &str, name: &str, table_id: &str) -> Response {
    server
        .client
        .put(server.url(&format!("/v1/profiles/{name}")))
        .bearer_auth(token)
        .header("content-type", "application/json")
        .body(serde_json::json!({ "table_id": table_id }).to_string())
        .send()
        .unwrap()
}

#[test]
fn a_token_not_in_the_file_gets_401_and_a_reload_adds_and_revokes_writers() {
    let dir = tempfile::tempdir().unwrap();
    let (server, file) = start_with_writers(dir.path());
    let unknown_table = "0".repeat(64);
    // Known tokens get past the token check (to the 404 of the unknown table), others do not.
    for token in [ALICE, BOB] {
        assert_eq!(put_profile(&server, token, "lab", &unknown_table).status(), 404, "{token}");
    }
    for token in [CAROL, "alice", &ALICE[..ALICE.len() - 1], ""] {
        let body = problem(put_profile(&server, token, "lab", &unknown_table), 401);
        assert_eq!(body["type"].as_str().map(|t| t.ends_with("unauthorized")), Some(true), "{body}");
    }
    assert!(!server.data_dir.join("api-token").exists(), "no token is generated beside a token file");

    // bob leaves, carol arrives: SIGHUP, no restart.
    write_token_file(&file, &format!("alice {ALICE}\ncarol {CAROL}\n"));
    server.hangup();
    let deadline = Instant::now() + Duration::from_secs(10);
    while put_profile(&server, CAROL, "lab", &unknown_table).status() == 401 {
        assert!(Instant::now() < deadline, "carol's token was not taken within 10 s of SIGHUP");
        std::thread::sleep(Duration::from_millis(50));
    }
    assert_eq!(put_profile(&server, BOB, "lab", &unknown_table).status(), 401, "bob is revoked");

    // A broken file is not taken: the writers in force stay.
    write_token_file(&file, "alice short\n");
    server.hangup();
    std::thread::sleep(Duration::from_millis(500));
    assert_eq!(put_profile(&server, CAROL, "lab", &unknown_table).status(), 404);
}

#[test]
fn a_token_file_others_can_read_or_with_a_bad_line_stops_the_start() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("tokens");
    let serve = || {
        let out = std::process::Command::new("timeout")
            .args(["30", env!("CARGO_BIN_EXE_pdc-gains"), "serve", "--listen", "127.0.0.1:0"])
            .arg("--data-dir")
            .arg(dir.path().join("data"))
            .arg("--api-token-file")
            .arg(&file)
            .output()
            .unwrap();
        (out.status.code(), String::from_utf8_lossy(&out.stderr).into_owned())
    };
    write_token_file(&file, &format!("alice {ALICE}\n"));
    std::fs::set_permissions(&file, std::fs::Permissions::from_mode(0o644)).unwrap();
    let (code, stderr) = serve();
    assert_ne!(code, Some(0));
    assert!(stderr.contains("chmod") && stderr.contains("tokens"), "{stderr}");

    write_token_file(&file, &format!("alice {ALICE}\nbob {ALICE}\n"));
    let (code, stderr) = serve();
    assert_ne!(code, Some(0));
    assert!(stderr.contains("line 2") && stderr.contains("alice"), "{stderr}");
    assert!(!stderr.contains(ALICE), "a token never reaches the log: {stderr}");
}
