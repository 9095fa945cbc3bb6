//! The engineers' pages (`/`, `/profiles`, `/tables/{id}`, `/design`): server-rendered HTML
//! with a strict Content-Security-Policy, nothing from another origin, every echoed value
//! escaped; a missing table's page is 404. (`scripts/test-browser` drives them in Chromium.)

use crate::common::fixture;
use crate::common::server::Server;
use reqwest::blocking::Response;

/// Asserts a page: the status, HTML, the CSP, no URL of another origin; returns the body.
fn page(server: &Server, response: Response, status: u16) -> String {
    assert_eq!(response.status().as_u16(), status, "{}", response.url());
    let h = response.headers();
    assert_eq!(h["content-type"], "text/html; charset=utf-8");
    let csp = h["content-security-policy"].to_str().unwrap();
    assert!(csp.starts_with("default-src 'self'"), "{csp}");
    assert!(!csp.contains("unsafe-inline") && !csp.contains("unsafe-eval"), "{csp}");
    assert_eq!(h["x-content-type-options"], "nosniff");
    let body = response.text().unwrap();
    assert!(body.starts_with("<!DOCTYPE html><html lang=\"en\">"), "{}", &body[..80.min(body.len())]);
    for scheme in ["http://", "https://"] {
        for (at, _) in body.match_indices(scheme) {
            assert!(body[at..].starts_with(&server.base), "a URL of another origin at {at}: {}", &body[at..]);
        }
    }
    for inline in ["<script>", " style=", "<style", " onclick=", " onload=", "javascript:"] {
        assert!(!body.contains(inline), "inline script or style ({inline}) breaks the CSP");
    }
    body
}

fn create(server: &Server) -> String {
    let body = std::fs::read_to_string(fixture("paper-feasible/request.json")).unwrap();
    let response = server.post("/v1/gain-tables", &body);
    assert!(response.status().is_success(), "{}", response.status());
    response.json::<serde_json::Value>().unwrap()["id"].as_str().unwrap().to_string()
}

#[test]
fn the_pages_are_html_under_a_strict_csp_and_a_missing_table_is_404() {
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(dir.path(), &[]);
    let empty = page(&server, server.get("/"), 200);
    assert!(empty.contains("No tables here yet"), "{empty}");

    let id = create(&server);
    let put =
        server.send_json(reqwest::Method::PUT, "/v1/profiles/robot-1", &format!("{{\"table_id\":\"{id}\"}}"));
    assert_eq!(put.status().as_u16(), 201);

    let list = page(&server, server.get("/"), 200);
    assert!(list.contains(&format!("href=\"/tables/{id}\"")), "the list links the table");
    let profiles = page(&server, server.get("/profiles"), 200);
    assert!(profiles.contains("robot-1") && profiles.contains(&format!("href=\"/tables/{id}\"")));
    let put =
        server.send_json(reqwest::Method::PUT, "/v1/profiles/robot-2", &format!("{{\"table_id\":\"{id}\"}}"));
    assert_eq!(put.status().as_u16(), 201);
    let first = page(&server, server.get("/profiles?limit=1"), 200);
    assert!(
        first.contains("href=\"/profiles?after=robot-1&amp;limit=1\""),
        "the next page keeps the page size"
    );
    let second = page(&server, server.get("/profiles?after=robot-1&limit=1"), 200);
    assert!(
        second.contains("<td><code>robot-2</code></td>") && !second.contains("<td><code>robot-1</code></td>"),
        "{second}"
    );

    let table = page(&server, server.get(&format!("/tables/{id}")), 200);
    for expected in [
        format!("src=\"/v1/gain-tables/{id}/report.svg\""),
        format!("href=\"/tables/{id}/table.jws\""),
        format!("href=\"/v1/gain-tables/{id}?format=ros2\""),
        format!("href=\"/v1/gain-tables/{id}?format=c-header\""),
        "lemma1_pairs".into(),
        "lemma3_diagonal".into(),
        "l·τ".into(),
        "RMS position error".into(),
    ] {
        assert!(table.contains(&expected), "the table page shows {expected}");
    }
    let jws = server.get(&format!("/tables/{id}/table.jws"));
    assert_eq!(jws.headers()["content-type"], "application/jose");
    let doc: serde_json::Value = server.get(&format!("/v1/gain-tables/{id}")).json().unwrap();
    assert_eq!(jws.text().unwrap(), doc["jws"].as_str().unwrap(), "the download is the table's JWS");

    let design = page(&server, server.get("/design"), 200);
    assert!(design.contains("<label for=\"token\">") && design.contains("<label for=\"specification\">"));
    assert!(design.contains("\"sigma_squared\": 12.0"), "prefilled with the feasible example");

    page(&server, server.get("/tables/0123456789abcdef0123456789abcdef"), 404);
    page(&server, server.get("/tables/nope"), 404);
    let js = server.get("/ui/app.js");
    assert_eq!(js.status().as_u16(), 200);
    assert!(js.headers()["content-type"].to_str().unwrap().starts_with("text/javascript"));
    assert!(!js.text().unwrap().contains("localStorage"), "the token stays in sessionStorage");
}

#[test]
fn echoed_values_are_escaped() {
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(dir.path(), &[]);
    let attack = "%3Cscript%3Ealert(1)%3C%2Fscript%3E%22%27%26";
    let missing = page(&server, server.get(&format!("/tables/{attack}")), 404);
    assert!(!missing.contains("<script>alert"), "{missing}");
    assert!(missing.contains("&lt;script&gt;alert(1)&lt;/script&gt;&quot;'&amp;"), "{missing}");
    let listed = page(&server, server.get(&format!("/?after={attack}")), 200);
    assert!(!listed.contains("<script>alert") && listed.contains("&lt;script&gt;"), "{listed}");
    let profiles = page(&server, server.get(&format!("/profiles?after={attack}")), 200);
    assert!(!profiles.contains("<script>alert") && profiles.contains("&lt;script&gt;"), "{profiles}");
    let bad = page(&server, server.get("/?limit=1000"), 400);
    assert!(bad.contains("limit"), "{bad}");
}

#[test]
fn the_pages_honour_require_token_for_reads() {
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(dir.path(), &["--require-token-for-reads"]);
    for path in ["/", "/profiles", "/design", "/ui/app.js", "/v1/profiles"] {
        assert_eq!(server.get(path).status().as_u16(), 401, "{path}");
    }
    let response = server.authorized(server.client.get(server.url("/"))).send().unwrap();
    page(&server, response, 200);
}

#[test]
fn profiles_are_listed_as_json_in_pages() {
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(dir.path(), &[]);
    let id = create(&server);
    for name in ["b", "a", "c"] {
        let put = server.send_json(
            reqwest::Method::PUT,
            &format!("/v1/profiles/{name}"),
            &format!("{{\"table_id\":\"{id}\"}}"),
        );
        assert_eq!(put.status().as_u16(), 201);
    }
    let first: serde_json::Value = server.get("/v1/profiles?limit=2").json().unwrap();
    let names: Vec<&str> =
        first["items"].as_array().unwrap().iter().map(|p| p["name"].as_str().unwrap()).collect();
    assert_eq!(names, ["a", "b"]);
    assert_eq!(first["next"], "b");
    assert_eq!(first["items"][0]["table_id"], id.as_str());
    assert!(first["items"][0]["updated_at"].as_str().unwrap().ends_with('Z'));
    let rest: serde_json::Value = server.get("/v1/profiles?limit=2&after=b").json().unwrap();
    assert_eq!(rest["items"].as_array().unwrap().len(), 1);
    assert_eq!(rest["next"], serde_json::Value::Null);
    let bad = server.get("/v1/profiles?limit=0");
    let problem = crate::common::server::problem(bad, 400);
    assert_eq!(problem["field"], "limit");
}
