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
    // Bounded (30 s): a start that wrongly goes on serving fails the test.
    let serve = || {
        let data = dir.path().join("data");
        let refused = Server::builder(&data).arg("--api-token-file").arg(&file).start_expecting_failure();
        (refused.status.code(), refused.log)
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

/// The feasible paper case with this `not_after` (so two writers make two tables).
fn table_request(not_after: &str) -> String {
    let mut v = crate::common::read_fixture("paper-feasible/request.json");
    v["not_after"] = serde_json::json!(not_after);
    v.to_string()
}

fn post_table(server: &Server, token: &str, body: &str) -> Response {
    let request = server.client.post(server.url("/v1/gain-tables")).bearer_auth(token);
    request.header("content-type", "application/json").body(body.to_string()).send().unwrap()
}

fn get_json(server: &Server, token: Option<&str>, path: &str) -> (u16, serde_json::Value) {
    let mut request = server.client.get(server.url(path));
    if let Some(token) = token {
        request = request.bearer_auth(token);
    }
    let response = request.send().unwrap();
    (response.status().as_u16(), response.json().unwrap())
}

#[test]
fn the_audit_names_who_made_each_table_and_moved_each_profile_and_a_history_reads_back_in_order() {
    let dir = tempfile::tempdir().unwrap();
    let (server, _) = start_with_writers(dir.path());
    let id = |r: Response| {
        assert_eq!(r.status(), 201);
        r.json::<serde_json::Value>().unwrap()["id"].as_str().unwrap().to_string()
    };
    let first = id(post_table(&server, ALICE, &table_request("2100-01-01T00:00:00Z")));
    let second = id(post_table(&server, BOB, &table_request("2099-01-01T00:00:00Z")));
    // Asking again for a table that exists records nothing: the trail says who made it.
    assert_eq!(post_table(&server, BOB, &table_request("2100-01-01T00:00:00Z")).status(), 200);
    let moves = [(ALICE, &first, 201), (BOB, &second, 200), (ALICE, &first, 200)];
    for (token, table, status) in moves {
        assert_eq!(put_profile(&server, token, "robot-1", table).status(), status);
    }
    assert_eq!(put_profile(&server, BOB, "robot-2", &second).status(), 201);
    assert_eq!(put_profile(&server, CAROL, "robot-1", &second).status(), 401, "recorded nowhere");

    // The whole trail, in commit order, naming each writer.
    let (status, audit) = get_json(&server, Some(BOB), "/v1/audit");
    assert_eq!(status, 200, "{audit}");
    let items = audit["items"].as_array().unwrap();
    let seen: Vec<(&str, &str, &str, &str)> = items
        .iter()
        .map(|e| {
            let s = |k: &str| e[k].as_str().unwrap_or("");
            (s("by"), s("action"), s("table_id"), s("profile"))
        })
        .collect();
    let expected = [
        ("alice", "table.created", first.as_str(), ""),
        ("bob", "table.created", second.as_str(), ""),
        ("alice", "profile.set", first.as_str(), "robot-1"),
        ("bob", "profile.set", second.as_str(), "robot-1"),
        ("alice", "profile.set", first.as_str(), "robot-1"),
        ("bob", "profile.set", second.as_str(), "robot-2"),
    ];
    assert_eq!(seen, expected, "{audit}");
    let seqs: Vec<i64> = items.iter().map(|e| e["seq"].as_i64().unwrap()).collect();
    assert!(seqs.windows(2).all(|w| w[0] < w[1]), "{seqs:?}");
    assert_eq!(audit["next"], serde_json::Value::Null);

    // Paged: two at a time, the same events.
    let (mut after, mut paged) = (None::<i64>, Vec::new());
    loop {
        let path = match after {
            Some(a) => format!("/v1/audit?limit=2&after={a}"),
            None => "/v1/audit?limit=2".into(),
        };
        let (_, page) = get_json(&server, Some(ALICE), &path);
        paged.extend(page["items"].as_array().unwrap().iter().map(|e| e["seq"].as_i64().unwrap()));
        match page["next"].as_i64() {
            Some(next) => after = Some(next),
            None => break,
        }
    }
    assert_eq!(paged, seqs);

    // The profile's history: each table it pointed at, when, by whom, and the one before.
    let (status, history) = get_json(&server, Some(ALICE), "/v1/profiles/robot-1/history");
    assert_eq!(status, 200, "{history}");
    let steps: Vec<(&str, &str, serde_json::Value)> = history["items"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| (e["by"].as_str().unwrap(), e["table_id"].as_str().unwrap(), e["previous_table_id"].clone()))
        .collect();
    let json = |s: &str| serde_json::json!(s);
    let chain = [
        ("alice", first.as_str(), serde_json::Value::Null),
        ("bob", second.as_str(), json(&first)),
        ("alice", first.as_str(), json(&second)),
    ];
    assert_eq!(steps, chain, "{history}");
    let profile = server.get("/v1/profiles/robot-1/gain-table").json::<serde_json::Value>().unwrap();
    assert_eq!(profile["id"].as_str(), Some(first.as_str()), "the history ends where the profile points");

    // Who-did-what is for writers: no token or an unknown one is 401, even with public reads.
    for token in [None, Some(CAROL)] {
        for path in ["/v1/audit", "/v1/profiles/robot-1/history"] {
            assert_eq!(get_json(&server, token, path).0, 401, "{path} with {token:?}");
        }
    }
    for bad in ["/v1/audit?limit=0", "/v1/audit?limit=1001", "/v1/audit?after=-1", "/v1/audit?after=x"] {
        let (status, body) = get_json(&server, Some(ALICE), bad);
        assert_eq!(status, 400, "{bad}: {body}");
        assert!(["limit", "after"].contains(&body["field"].as_str().unwrap_or("")), "{bad}: {body}");
    }
}
