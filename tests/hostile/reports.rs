//! Anonymous report clients (issue 22, items 3, 8 and 11): `report.svg` fetched, revalidated and
//! HEADed by 128 connections at once leaves a robot's profile fetch and `/readyz` prompt; under
//! `--require-token-for-reads` no read answer may be kept by a shared cache; `Accept` is
//! negotiated case-insensitively and with its weights.

use crate::common::read_fixture;
use crate::common::server::Server;
use reqwest::blocking::Response;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio::io::{AsyncReadExt, AsyncWriteExt};

/// Connections of the anonymous crowd, and how long it fetches.
const CROWD: usize = 128;
const LOAD: Duration = Duration::from_secs(5);

/// A service with the paper-feasible table and profile `fleet` pointing at it.
fn service_with_profile(extra: &[&str]) -> (tempfile::TempDir, Server, String) {
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(dir.path(), extra);
    let body = read_fixture("paper-feasible/request.json").to_string();
    let created = server.post("/v1/gain-tables", &body);
    assert_eq!(created.status(), 201);
    let id = created.json::<serde_json::Value>().unwrap()["id"].as_str().unwrap().to_string();
    let put =
        server.send_json(reqwest::Method::PUT, "/v1/profiles/fleet", &format!("{{\"table_id\":\"{id}\"}}"));
    assert_eq!(put.status(), 201);
    (dir, server, id)
}

/// What the crowd got back.
#[derive(Default)]
struct Tally {
    ok: AtomicU64,
    not_modified: AtomicU64,
    busy: AtomicU64,
    other: AtomicU64,
    reconnects: AtomicU64,
}

/// Reads one response: its status, its body skipped by `Content-Length` (none after a HEAD or
/// a 304).
async fn read_response(
    stream: &mut tokio::net::TcpStream,
    head: bool,
    buf: &mut Vec<u8>,
) -> std::io::Result<u16> {
    buf.clear();
    let mut chunk = [0u8; 64 * 1024];
    let end = loop {
        if let Some(i) = buf.windows(4).position(|w| w == b"\r\n\r\n") {
            break i + 4;
        }
        let n = stream.read(&mut chunk).await?;
        if n == 0 {
            return Err(std::io::ErrorKind::UnexpectedEof.into());
        }
        buf.extend_from_slice(&chunk[..n]);
    };
    let text = String::from_utf8_lossy(&buf[..end]).to_ascii_lowercase();
    let status: u16 = text.get(9..12).and_then(|s| s.parse().ok()).unwrap_or(0);
    let length: usize = text
        .lines()
        .find_map(|l| l.strip_prefix("content-length:"))
        .and_then(|v| v.trim().parse().ok())
        .unwrap_or(0);
    let mut left = if head || status == 304 { 0 } else { length.saturating_sub(buf.len() - end) };
    while left > 0 {
        let n = stream.read(&mut chunk[..left.min(64 * 1024)]).await?;
        if n == 0 {
            return Err(std::io::ErrorKind::UnexpectedEof.into());
        }
        left -= n;
    }
    Ok(status)
}

/// One anonymous client: sends `request` on a keep-alive connection again and again until
/// `until`, reading every answer (a closed connection is opened again).
async fn anonymous_client(addr: String, request: Arc<String>, head: bool, until: Instant, tally: Arc<Tally>) {
    let mut buf = Vec::with_capacity(128 * 1024);
    while Instant::now() < until {
        let Ok(mut stream) = tokio::net::TcpStream::connect(&addr).await else {
            tokio::time::sleep(Duration::from_millis(10)).await;
            continue;
        };
        while Instant::now() < until {
            if stream.write_all(request.as_bytes()).await.is_err() {
                break;
            }
            let counter = match read_response(&mut stream, head, &mut buf).await {
                Ok(200) => &tally.ok,
                Ok(304) => &tally.not_modified,
                Ok(503) => &tally.busy,
                Ok(_) => &tally.other,
                Err(_) => break,
            };
            counter.fetch_add(1, Ordering::Relaxed);
        }
        tally.reconnects.fetch_add(1, Ordering::Relaxed);
    }
}

/// The crowd on one thread of its own (one runtime: a process of the attacker's, not 128
/// threads competing with the service for the two cores), for [`LOAD`]; each connection sends
/// the request `requests` gives its number.
fn crowd(
    server: &Server,
    requests: impl Fn(usize) -> (String, bool),
) -> (std::thread::JoinHandle<()>, Arc<Tally>) {
    let addr = server.base.trim_start_matches("http://").to_string();
    let tally = Arc::new(Tally::default());
    let clients: Vec<(Arc<String>, bool)> =
        (0..CROWD).map(&requests).map(|(r, h)| (Arc::new(r), h)).collect();
    let t = Arc::clone(&tally);
    let handle = std::thread::spawn(move || {
        let runtime = tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap();
        runtime.block_on(async move {
            let until = Instant::now() + LOAD;
            let tasks: Vec<_> = clients
                .into_iter()
                .map(|(request, head)| {
                    tokio::spawn(anonymous_client(addr.clone(), request, head, until, Arc::clone(&t)))
                })
                .collect();
            for task in tasks {
                let _ = task.await;
            }
        });
    });
    (handle, tally)
}

/// Times of `n` GETs of `path` on one keep-alive connection, `pause` apart.
fn timed_gets(
    server: &Server,
    path: &str,
    n: usize,
    pause: Duration,
    stop: Option<&AtomicBool>,
) -> Vec<Duration> {
    let client = reqwest::blocking::Client::builder().timeout(Duration::from_secs(30)).build().unwrap();
    let mut times = Vec::new();
    for _ in 0..n {
        if stop.is_some_and(|s| s.load(Ordering::Relaxed)) {
            break;
        }
        let started = Instant::now();
        let response = client.get(server.url(path)).send().unwrap();
        assert_eq!(response.status(), 200, "{path}");
        response.bytes().unwrap();
        times.push(started.elapsed());
        std::thread::sleep(pause);
    }
    times
}

fn median(times: &mut [Duration]) -> Duration {
    times.sort();
    times[times.len() / 2]
}

/// The robot's profile fetch and `/readyz`, idle and beside the crowd: the fetch's median stays
/// within `within` times its idle median, and `/readyz` under 100 ms: 95% of the probes, and every one
/// under 1 s, a readiness probe's common timeout (before, its median was 1.1 s). Not every probe
/// under 100 ms: on a 2-core machine shared with other jobs (builds), one in a hundred or so is
/// delayed by the machine, not by the service (seen: 31-86 ms at a load average of 8). Returns
/// the tally for the caller's checks.
fn robots_stay_prompt_beside(
    server: &Server,
    what: &str,
    within: u32,
    requests: impl Fn(usize) -> (String, bool),
) -> Arc<Tally> {
    let profile = "/v1/profiles/fleet/gain-table";
    timed_gets(server, profile, 10, Duration::ZERO, None);
    let mut idle = timed_gets(server, profile, 40, Duration::from_millis(5), None);
    let idle = median(&mut idle);
    let (load, tally) = crowd(server, requests);
    // Let the crowd connect and reach its pace first.
    std::thread::sleep(Duration::from_millis(500));
    let done = AtomicBool::new(false);
    let (mut fetches, mut ready) = std::thread::scope(|s| {
        let fetches = s.spawn(|| timed_gets(server, profile, 200, Duration::from_millis(20), Some(&done)));
        let ready = s.spawn(|| timed_gets(server, "/readyz", 200, Duration::from_millis(20), Some(&done)));
        std::thread::sleep(LOAD - Duration::from_millis(1000));
        done.store(true, Ordering::Relaxed);
        (fetches.join().unwrap(), ready.join().unwrap())
    });
    load.join().unwrap();
    let loaded = median(&mut fetches);
    let slowest_fetch = *fetches.last().unwrap();
    let ready_median = median(&mut ready);
    let ready_p95 = ready[ready.len() * 95 / 100];
    let slowest_ready = *ready.last().unwrap();
    let answered = tally.ok.load(Ordering::Relaxed) + tally.not_modified.load(Ordering::Relaxed);
    eprintln!(
        "{CROWD} connections {what} for {LOAD:?}: {} 200, {} 304, {} 503, {} other, {} reconnects; \
         profile fetch median {idle:?} idle, {loaded:?} loaded (slowest {slowest_fetch:?}, {} fetches); \
         /readyz median {ready_median:?}, p95 {ready_p95:?}, slowest {slowest_ready:?} ({} probes)",
        tally.ok.load(Ordering::Relaxed),
        tally.not_modified.load(Ordering::Relaxed),
        tally.busy.load(Ordering::Relaxed),
        tally.other.load(Ordering::Relaxed),
        tally.reconnects.load(Ordering::Relaxed),
        fetches.len(),
        ready.len(),
    );
    assert!(answered >= CROWD as u64, "the crowd was served: {answered} answers");
    assert_eq!(tally.other.load(Ordering::Relaxed), 0, "only 200, 304 or 503");
    // `within` times the idle median, which is under a millisecond: on a 2-core CI machine that
    // also runs the other suites' processes, 10 ms is the floor (the old code took 1.9 s).
    let bound = (idle * within).max(Duration::from_millis(10));
    assert!(loaded <= bound, "profile fetch median {loaded:?} loaded, {idle:?} idle (bound {bound:?})");
    assert!(ready_p95 < Duration::from_millis(100), "/readyz p95 {ready_p95:?}");
    assert!(slowest_ready < Duration::from_secs(1), "slowest /readyz {slowest_ready:?}");
    assert!(fetches.len() >= 20 && ready.len() >= 20, "{} fetches, {} probes", fetches.len(), ready.len());
    tally
}

fn report_request(id: &str, method: &str, extra: &str) -> String {
    format!("{method} /v1/gain-tables/{id}/report.svg HTTP/1.1\r\nHost: 127.0.0.1\r\n{extra}\r\n")
}

/// Issue 22's acceptance: 128 anonymous connections fetching `report.svg` with gzip for 5 s.
/// Before, each request re-encoded the report (11-13 ms of CPU): the robot's fetch median went
/// from 1.4 ms to 505 ms and `/readyz` to 1.1 s.
#[test]
fn anonymous_report_downloads_leave_robots_and_readiness_prompt() {
    let _alone = crate::LOADED.blocking_lock();
    let (_dir, server, id) = service_with_profile(&[]);
    let request = report_request(&id, "GET", "Accept-Encoding: gzip\r\n");
    let tally =
        robots_stay_prompt_beside(&server, "GETting report.svg (gzip)", 10, |_| (request.clone(), false));
    assert!(tally.ok.load(Ordering::Relaxed) >= CROWD as u64, "the reports were sent, not refused");
}

/// Revalidations (If-None-Match with the report's tag) and HEADs, in all three codings, cost no
/// encoding: before, each of them re-encoded the report like a GET (11-13 ms of CPU). Answers
/// without a body come about twice as fast as the downloads, so this crowd is a flood of the
/// smallest requests the service answers, the floor any route has: the bound is 20 times the
/// idle median (seen: 3-9 times; before, hundreds of times).
#[test]
fn report_revalidations_and_heads_do_no_work() {
    let _alone = crate::LOADED.blocking_lock();
    let (_dir, server, id) = service_with_profile(&[]);
    let url = server.url(&format!("/v1/gain-tables/{id}/report.svg"));
    let codings = ["gzip", "zstd", "identity"];
    let tags: Vec<String> = codings
        .iter()
        .map(|c| {
            let head = server.client.head(&url).header("accept-encoding", *c).send().unwrap();
            check_head(head, c);
            let got = server.client.get(&url).header("accept-encoding", *c).send().unwrap();
            assert_eq!(got.status(), 200);
            got.headers()["etag"].to_str().unwrap().to_string()
        })
        .collect();
    assert_eq!(reports_drawn(&server), 1, "HEADs draw nothing, and the other codings are recoded");
    let tally = robots_stay_prompt_beside(&server, "revalidating and HEADing report.svg", 20, |n| {
        let coding = codings[n % 3];
        if n % 2 == 0 {
            let extra = format!("Accept-Encoding: {coding}\r\nIf-None-Match: {}\r\n", tags[n % 3]);
            (report_request(&id, "GET", &extra), false)
        } else {
            (report_request(&id, "HEAD", &format!("Accept-Encoding: {coding}\r\n")), true)
        }
    });
    assert!(tally.not_modified.load(Ordering::Relaxed) >= (CROWD / 2) as u64);
    assert_eq!(tally.busy.load(Ordering::Relaxed), 0, "nothing to refuse: no work was asked for");
    assert_eq!(reports_drawn(&server), 1, "the crowd drew nothing");
}

/// `pdc_reports_drawn_total`: reports drawn from their tables since the start.
fn reports_drawn(server: &Server) -> u64 {
    let metrics = server.get("/metrics").text().unwrap();
    metrics.lines().find_map(|l| l.strip_prefix("pdc_reports_drawn_total ")).unwrap().trim().parse().unwrap()
}

/// A HEAD answers the GET's headers without a body; its length, when sent, is the GET's.
fn check_head(head: Response, coding: &str) {
    assert_eq!(head.status(), 200, "HEAD ({coding})");
    let headers = head.headers().clone();
    assert_eq!(headers["content-type"], "image/svg+xml");
    assert!(headers.contains_key("etag"));
    let encoding = headers.get("content-encoding").map(|v| v.to_str().unwrap().to_string());
    assert_eq!(encoding.as_deref(), (coding != "identity").then_some(coding), "HEAD ({coding})");
    assert!(head.bytes().unwrap().is_empty());
    if let Some(length) = headers.get("content-length") {
        assert_ne!(length, "0", "HEAD ({coding}): a length, when sent, is the body's");
    }
}

/// The caching headers of `path` fetched with the token.
fn cache_headers(server: &Server, path: &str, accept: Option<&str>) -> (u16, String, String) {
    let mut request = server.authorized(server.client.get(server.url(path)));
    if let Some(accept) = accept {
        request = request.header("accept", accept);
    }
    let response = request.send().unwrap();
    let get =
        |name: &str| response.headers().get(name).map_or(String::new(), |v| v.to_str().unwrap().to_string());
    (response.status().as_u16(), get("cache-control"), get("vary"))
}

/// Under `--require-token-for-reads` every read answer is `Cache-Control: private` and varies on
/// `Authorization`: before, `report.svg` said `public, max-age=31536000, immutable` and varied
/// on `Accept-Encoding` alone, so a shared cache in front would have served it without a token.
#[test]
fn reads_that_need_a_token_are_kept_out_of_shared_caches() {
    let (_dir, server, id) = service_with_profile(&["--require-token-for-reads"]);
    let kid = {
        let jwks: serde_json::Value = server
            .authorized(server.client.get(server.url("/.well-known/jwks.json")))
            .send()
            .unwrap()
            .json()
            .unwrap();
        jwks["keys"][0]["kid"].as_str().unwrap().to_string()
    };
    let report = format!("/v1/gain-tables/{id}/report.svg");
    let reads = [
        report.as_str(),
        &format!("/v1/gain-tables/{id}"),
        &format!("/v1/gain-tables/{id}?format=ros2"),
        &format!("/v1/gain-tables/{id}?format=c-header"),
        "/v1/gain-tables",
        "/v1/profiles",
        "/v1/profiles/fleet/gain-table",
        "/v1/profiles/fleet/history",
        "/v1/audit",
        "/.well-known/jwks.json",
        &format!("/v1/keys/{kid}.pem"),
        "/metrics",
        "/openapi.json",
        "/",
        "/profiles",
        &format!("/tables/{id}"),
        &format!("/tables/{id}/table.jws"),
        "/design",
        "/ui/app.js",
        "/ui/style.css",
    ];
    for path in reads {
        for accept in [None, Some("application/jose")] {
            let (status, cache_control, vary) = cache_headers(&server, path, accept);
            assert_eq!(status, 200, "{path}");
            let directives: Vec<String> =
                cache_control.split(',').map(|d| d.trim().to_ascii_lowercase()).collect();
            assert!(directives.contains(&"private".into()), "{path}: Cache-Control {cache_control:?}");
            assert!(!directives.contains(&"public".into()), "{path}: Cache-Control {cache_control:?}");
            let varies = vary.split(',').any(|v| v.trim().eq_ignore_ascii_case("authorization"));
            assert!(varies, "{path}: Vary {vary:?}");
        }
    }
    // The report keeps its lifetime and its coding variants, privately.
    let (_, cache_control, vary) = cache_headers(&server, &report, None);
    assert_eq!(cache_control, "private, no-cache");
    assert_eq!(vary, "Accept-Encoding, Authorization");
    // A table's two representations are told apart too.
    let (_, _, vary) = cache_headers(&server, &format!("/v1/gain-tables/{id}"), None);
    assert_eq!(vary, "Accept, Authorization");
}

/// With reads open, the report stays publicly cacheable (anyone may read it), revalidated at
/// each use: it is derived, and a newer core may draw it otherwise.
#[test]
fn open_reports_stay_publicly_cacheable() {
    let (_dir, server, id) = service_with_profile(&[]);
    let response = server.get(&format!("/v1/gain-tables/{id}/report.svg"));
    assert_eq!(response.headers()["cache-control"], "public, no-cache");
    assert_eq!(response.headers()["vary"], "Accept-Encoding");
    let table = server.get(&format!("/v1/gain-tables/{id}"));
    assert_eq!(table.headers()["vary"], "Accept");
    assert!(!table.headers().contains_key("cache-control"));
}

/// Media types are case-insensitive and `q=0` means "not acceptable": before, `Application/JOSE`
/// got the JSON document and `application/jose;q=0` the JWS.
#[test]
fn accept_is_negotiated_case_insensitively_and_by_weight() {
    let (_dir, server, _) = service_with_profile(&[]);
    let content_type = |accept: &str| {
        let response = server
            .client
            .get(server.url("/v1/profiles/fleet/gain-table"))
            .header("accept", accept)
            .send()
            .unwrap();
        response.headers()["content-type"].to_str().unwrap().to_string()
    };
    assert_eq!(content_type("Application/JOSE"), "application/jose");
    assert_eq!(content_type("application/jose;q=0"), "application/json");
    assert_eq!(content_type("application/jose;q=0, application/json"), "application/json");
    assert_eq!(content_type("application/json;q=0.5, application/jose"), "application/jose");
    assert_eq!(content_type("application/jose"), "application/jose");
    assert_eq!(content_type("*/*"), "application/json");
}

/// A table stored by an older version (no guarantee, so no report can be derived from it; its
/// report and its whole JWS in the row) is served its stored report, in every coding, and its
/// JWS as stored; a table of this version stores neither (its row has no report).
#[test]
fn a_table_of_an_older_version_serves_the_report_stored_with_it() {
    use pdc_gains::store::{SqliteStore, Store, StoredTable, Svg};
    let (dir, server, id) = service_with_profile(&[]);
    let served: serde_json::Value = server.get(&format!("/v1/gain-tables/{id}")).json().unwrap();
    assert!(server.stop().success());
    let store = SqliteStore::open(&dir.path().join("gain-tables.sqlite")).unwrap();
    assert_eq!(store.report(&id).unwrap(), Some(None), "a table of this version stores no report");
    let mut old_table = served["table"].clone();
    old_table.as_object_mut().unwrap().remove("guarantee");
    let old = "0123456789abcdef0123456789abcdef";
    old_table["id"] = old.into();
    let jws = served["jws"].as_str().unwrap().to_string();
    let row = StoredTable {
        id: old.into(),
        table_json: old_table.to_string(),
        jws: jws.clone(),
        // A key the service holds: it refuses to start on a table whose key it lacks.
        key_id: store.table(&id).unwrap().unwrap().key_id,
        created_at: "2026-01-01T00:00:00Z".into(),
    };
    let stored_svg = "<svg xmlns=\"http://www.w3.org/2000/svg\"><!-- an older version's report --></svg>";
    store.insert_table(&row, "older", Some(&Svg::compress(stored_svg)), "test").unwrap();
    drop(store);

    let server = Server::start(dir.path(), &[]);
    let url = server.url(&format!("/v1/gain-tables/{old}/report.svg"));
    for coding in ["zstd", "gzip", "identity"] {
        let got = server.client.get(&url).header("accept-encoding", coding).send().unwrap();
        assert_eq!(got.status(), 200, "{coding}");
        let bytes = got.bytes().unwrap();
        let plain = match coding {
            "zstd" => zstd::stream::decode_all(&bytes[..]).unwrap(),
            "gzip" => {
                let mut out = Vec::new();
                std::io::Read::read_to_end(&mut flate2::read::GzDecoder::new(&bytes[..]), &mut out).unwrap();
                out
            }
            _ => bytes.to_vec(),
        };
        assert_eq!(String::from_utf8(plain).unwrap(), stored_svg, "{coding}");
    }
    assert_eq!(reports_drawn(&server), 0, "an older table's report is read, not drawn");
    let document: serde_json::Value = server.get(&format!("/v1/gain-tables/{old}")).json().unwrap();
    assert_eq!(document["jws"], jws.as_str(), "a whole JWS is served as stored");
}
