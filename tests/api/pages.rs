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

/// The attributes of the first `<TAG class="CLASS" ...>` in `svg`, as name/value pairs.
fn element<'a>(svg: &'a str, tag: &str, class: &str) -> Vec<(&'a str, &'a str)> {
    let start = svg.find(&format!("<{tag} class=\"{class}\"")).unwrap_or_else(|| panic!("no {tag}.{class}"));
    let end = start + svg[start..].find('>').unwrap();
    let mut attrs = Vec::new();
    let mut rest = &svg[start + tag.len() + 1..end];
    while let Some(eq) = rest.find("=\"") {
        let name = rest[..eq].trim();
        let close = eq + 2 + rest[eq + 2..].find('"').unwrap();
        attrs.push((name, &rest[eq + 2..close]));
        rest = &rest[close + 1..];
    }
    attrs
}

fn attr(attrs: &[(&str, &str)], name: &str) -> f64 {
    attrs.iter().find(|(n, _)| *n == name).unwrap_or_else(|| panic!("no {name}")).1.parse().unwrap()
}

/// The horizontal and vertical half-extent and centre of a path's points (`M x y L x y ... Z`).
fn path_extent(d: &str) -> ([f64; 2], [f64; 2]) {
    let numbers: Vec<f64> = d
        .split(|c: char| c == 'M' || c == 'L' || c == 'Z' || c.is_whitespace())
        .filter_map(|s| s.parse().ok())
        .collect();
    assert!(numbers.len() >= 64 && numbers.len().is_multiple_of(2), "{d}");
    let mut half = [0.0; 2];
    let mut centre = [0.0; 2];
    for axis in 0..2 {
        let values = numbers.iter().skip(axis).step_by(2);
        let (lo, hi) = values.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &v| (lo.min(v), hi.max(v)));
        half[axis] = (hi - lo) / 2.0;
        centre[axis] = (hi + lo) / 2.0;
    }
    (half, centre)
}

/// The paper-feasible table's page opens with its verdict and claim (before the certificate
/// line), and draws the guarantee: in each panel the box, the covered ellipse, the ellipse
/// through e(0) and e(0). The covered ellipse's extent along each axis, in units of the box's,
/// is recomputed here from the table's own X and box: `sqrt(c* X_kk) / b_k`, c* = min_k b_k^2 /
/// X_kk, which is 1 on the binding axis; within 1 % (the page samples the ellipse at 96 points,
/// 0.05 % short at most, and rounds to 0.01 px of a 240 px panel). e(0)'s point sits at
/// `e0_k / b_k` box half-widths from the centre, within 1 %.
#[test]
fn the_table_page_opens_with_the_claim_and_draws_the_guarantee() {
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(dir.path(), &[]);
    let id = create(&server);
    let doc: serde_json::Value = server.get(&format!("/v1/gain-tables/{id}")).json().unwrap();
    let t = &doc["table"];
    assert_eq!(t["verdict"], "start_not_covered");
    let html = page(&server, server.get(&format!("/tables/{id}")), 200);

    let claim = t["guarantee"]["claim"].as_str().unwrap();
    let escaped =
        claim.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;").replace('"', "&quot;");
    let at_claim = html.find(&escaped).expect("the page shows the claim");
    let at_certificate = html.find("LMI certificate").expect("the certificate line");
    assert!(at_claim < at_certificate, "the claim comes before the certificate");
    assert!(html[..at_claim].contains("requested start NOT covered"), "the verdict heads the claim");
    assert!(
        html[..at_claim].find("<h1>").is_some()
            && !html[html.find("</h1>").unwrap()..at_claim].contains("<h2")
    );
    assert!(!html.contains("Invariant ellipsoid in the error box"), "the old label is gone");
    assert!(html.contains("level-1 ellipsoid"), "the ellipsoid-in-box line says what it is");

    let svg_at = html.find("<svg class=\"guarantee\"").expect("an inline SVG");
    let svg = &html[svg_at..svg_at + html[svg_at..].find("</svg>").unwrap()];
    assert!(svg.contains("role=\"img\"") && svg.contains("<title") && svg.contains("<desc"));
    let x: Vec<Vec<f64>> = serde_json::from_value(t["controller"]["lyapunov_x"].clone()).unwrap();
    let b = &t["specification"]["error_box"];
    let half_box = [b["x"].as_f64().unwrap(), b["y"].as_f64().unwrap(), b["theta"].as_f64().unwrap()];
    let e0: Vec<f64> =
        serde_json::from_value(t["specification"]["input_limit"]["initial_error"].clone()).unwrap();
    let c_star = (0..3).map(|k| half_box[k].powi(2) / x[k][k]).fold(f64::INFINITY, f64::min);
    let published = t["guarantee"]["covered_level"].as_f64().unwrap();
    assert!((published / c_star - 1.0).abs() < 0.01, "c* {published} published, {c_star} recomputed");

    let panels: Vec<&str> = svg.split("<g class=\"panel\"").skip(1).collect();
    assert_eq!(panels.len(), 2, "two panels");
    let mut binding_checked = 0;
    for (panel, (name, axes)) in panels.iter().zip([("x-y", [0, 1]), ("y-theta", [1, 2])]) {
        assert!(panel.starts_with(&format!(" data-plane=\"{name}\"")), "{name}");
        assert_eq!(panel.matches("<rect class=\"box\"").count(), 1, "{name}: one box");
        assert_eq!(panel.matches("<path class=\"covered\"").count(), 1, "{name}: the covered ellipse");
        assert_eq!(
            panel.matches("<path class=\"start-level\"").count(),
            1,
            "{name}: the ellipse through e(0)"
        );
        assert_eq!(panel.matches("<circle class=\"e0\"").count(), 1, "{name}: e(0)");
        let rect = element(panel, "rect", "box");
        let box_half = [attr(&rect, "width") / 2.0, attr(&rect, "height") / 2.0];
        let box_centre = [attr(&rect, "x") + box_half[0], attr(&rect, "y") + box_half[1]];
        let covered = element(panel, "path", "covered");
        let (half, centre) = path_extent(covered.iter().find(|(n, _)| *n == "d").unwrap().1);
        let point = element(panel, "circle", "e0");
        let at = [attr(&point, "cx"), attr(&point, "cy")];
        for (screen, k) in axes.into_iter().enumerate() {
            let expected = (c_star * x[k][k]).sqrt() / half_box[k];
            let drawn = half[screen] / box_half[screen];
            assert!(
                (drawn / expected - 1.0).abs() < 0.01,
                "{name} axis {k}: drawn {drawn}, expected {expected}"
            );
            assert!((centre[screen] - box_centre[screen]).abs() < 0.05, "{name}: the ellipse is centred");
            if (expected - 1.0).abs() < 1e-9 {
                binding_checked += 1;
            }
            // The vertical SVG axis points down.
            let sign = if screen == 1 { -1.0 } else { 1.0 };
            let offset = sign * (at[screen] - box_centre[screen]) / box_half[screen];
            assert!((offset - e0[k] / half_box[k]).abs() < 0.01, "{name}: e(0) along axis {k} at {offset}");
        }
    }
    assert!(binding_checked >= 1, "the binding axis is drawn touching the box");
}
