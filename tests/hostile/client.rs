//! `examples/client.py`, the reference robot client, against misbehaving servers: stand-ins on
//! 127.0.0.1 that trickle, send 150 MB, answer as proxies do (408, 429, 401) or serve malformed
//! JWS. With a valid table in `--cache` each time, the robot must start from it within its
//! deadline, never hold more than its size cap, and refuse what does not verify with a message
//! and exit 1, never a traceback. Every client run is bounded (a wrapper kills it after 40 s) and
//! its peak RSS is measured (`ru_maxrss` of the waited child).

use crate::common::server::Server;
use crate::common::{python, CLIENT_POINT};
use serde_json::{json, Value};
use std::io::{Read, Write};
use std::net::{TcpListener, TcpStream};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;
use std::time::{Duration, Instant};

const PROFILE: &str = "robot-1";

/// A table signed by the real service (run with `--require-token-for-reads`), its JWKS and the
/// data dir that holds its key and its profile `robot-1`.
struct Fixture {
    dir: tempfile::TempDir,
    jws: String,
    jwks: String,
    id: String,
}

fn fixture() -> &'static Fixture {
    static FIXTURE: OnceLock<Fixture> = OnceLock::new();
    FIXTURE.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let server = Server::start(dir.path(), &["--require-token-for-reads"]);
        let request = std::fs::read_to_string(crate::common::fixture("paper-feasible/request.json")).unwrap();
        let created: Value = server.post("/v1/gain-tables", &request).json().unwrap();
        let id = created["id"].as_str().expect("a table").to_string();
        let body = json!({"table_id": id}).to_string();
        let put = server.send_json(reqwest::Method::PUT, &format!("/v1/profiles/{PROFILE}"), &body);
        assert_eq!(put.status().as_u16(), 201);
        let jwks = server.authorized(server.client.get(server.url("/.well-known/jwks.json"))).send().unwrap();
        let jwks = jwks.text().unwrap();
        let jws = created["jws"].as_str().unwrap().to_string();
        server.stop();
        Fixture { dir, jws, jwks, id }
    })
}

/// A robot's files: the pinned JWKS and a cache holding the valid table.
struct Robot {
    dir: tempfile::TempDir,
}

impl Robot {
    fn new() -> Robot {
        let robot = Robot { dir: tempfile::tempdir().unwrap() };
        std::fs::write(robot.path("jwks.json"), &fixture().jwks).unwrap();
        std::fs::write(robot.path("cache.jws"), &fixture().jws).unwrap();
        robot
    }

    fn path(&self, name: &str) -> PathBuf {
        self.dir.path().join(name)
    }

    fn write(&self, name: &str, contents: &str) -> PathBuf {
        let path = self.path(name);
        std::fs::write(&path, contents).unwrap();
        path
    }

    /// The robot's start-up from `base` with its cache, `extra` options first.
    fn start(&self, base: &str, extra: &[&str]) -> Run {
        let (jwks, cache) = (self.path("jwks.json"), self.path("cache.jws"));
        let mut args: Vec<String> = extra.iter().map(|s| s.to_string()).collect();
        args.extend(["--base", base, "--profile", PROFILE, "--jwks"].map(String::from));
        args.push(jwks.display().to_string());
        args.push("--cache".into());
        args.push(cache.display().to_string());
        run_client(&args)
    }

    /// The client on a table file (no service).
    fn read(&self, table: &Path) -> Run {
        self.read_with(table, &[])
    }

    /// The client on a table file, `extra` options first.
    fn read_with(&self, table: &Path, extra: &[&str]) -> Run {
        let jwks = self.path("jwks.json");
        let mut args: Vec<String> = extra.iter().map(|s| s.to_string()).collect();
        args.extend([
            "--table".into(),
            table.display().to_string(),
            "--jwks".into(),
            jwks.display().to_string(),
        ]);
        run_client(&args)
    }
}

/// One run of the client: exit code (124: killed at the bound), its JSON answer, stderr (without
/// the wrapper's line), wall time and peak RSS.
#[derive(Debug)]
struct Run {
    code: i32,
    out: Value,
    stderr: String,
    elapsed: Duration,
    peak_rss_kib: u64,
}

impl Run {
    fn assert_from_cache(&self, why: &str) {
        assert_eq!(self.code, 0, "{self:?}");
        assert_eq!(self.out["source"], "cache", "{self:?}");
        assert_eq!(self.out["table_id"].as_str(), Some(fixture().id.as_str()));
        assert!(self.stderr.contains(why) && self.stderr.contains("running the cached table"), "{self:?}");
        assert!(!self.stderr.contains("Traceback"), "{}", self.stderr);
    }

    fn assert_refused(&self, reason: &str) {
        assert_eq!(self.code, 1, "{self:?}");
        assert_eq!(self.out["accepted"], false, "{self:?}");
        let got = self.out["reason"].as_str().unwrap_or_default();
        assert!(got.contains(reason), "expected {reason:?} in {got:?}");
        assert!(!self.stderr.contains("Traceback"), "{}", self.stderr);
    }
}

/// Runs the client under a python wrapper that kills it after 40 s and reports the peak RSS of
/// the waited child (`ru_maxrss`, KiB on Linux), so the wrapper's own memory is not counted.
fn run_client(args: &[String]) -> Run {
    const WRAPPER: &str = "import resource, subprocess, sys\n\
        try:\n    code = subprocess.run([sys.executable] + sys.argv[1:], timeout=40).returncode\n\
        except subprocess.TimeoutExpired:\n    code = 124\n\
        sys.stderr.write('\\npeak_rss_kib %d\\n' % resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)\n\
        sys.exit(code)\n";
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/client.py");
    let full: Vec<String> = args.iter().cloned().chain(CLIENT_POINT.map(String::from)).collect();
    let started = Instant::now();
    let out = Command::new("python3").args(["-c", WRAPPER]).arg(script).args(&full).output().unwrap();
    let elapsed = started.elapsed();
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    let (stderr, peak) = stderr.rsplit_once("\npeak_rss_kib ").expect("the wrapper reports the peak RSS");
    Run {
        code: out.status.code().unwrap_or(-1),
        out: serde_json::from_slice(&out.stdout).unwrap_or(Value::Null),
        stderr: stderr.to_string(),
        elapsed,
        peak_rss_kib: peak.trim().parse().unwrap(),
    }
}

/// What a stand-in does once it has read a request's head.
#[derive(Clone)]
enum Behaviour {
    /// A whole answer: status line, content type, body.
    Answer(&'static str, &'static str, String),
    /// The status line and then a header, one byte every `interval`, for up to 60 s.
    TrickleHead(Duration),
    /// A whole head (Content-Length 100000), then the body one byte every `interval`, up to 60 s.
    TrickleBody(Duration),
    /// `bytes` of body as fast as the client takes them, with or without a Content-Length.
    Huge { bytes: usize, length: bool },
}

/// A stand-in service on 127.0.0.1 doing `behaviour` for each of up to 8 connections; its
/// threads are detached and end with the connection, 60 s, or the test process.
fn stand_in(behaviour: Behaviour) -> String {
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let base = format!("http://{}", listener.local_addr().unwrap());
    std::thread::spawn(move || {
        for stream in listener.incoming().take(8) {
            let Ok(stream) = stream else { continue };
            let behaviour = behaviour.clone();
            std::thread::spawn(move || serve(stream, &behaviour));
        }
    });
    base
}

fn serve(mut stream: TcpStream, behaviour: &Behaviour) {
    stream.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    let (mut head, mut buf) = (Vec::new(), [0u8; 1024]);
    while !head.windows(4).any(|w| w == b"\r\n\r\n") {
        match stream.read(&mut buf) {
            Ok(0) | Err(_) => return,
            Ok(n) => head.extend_from_slice(&buf[..n]),
        }
    }
    let trickle = |stream: &mut TcpStream, bytes: &[u8], interval: Duration| {
        let until = Instant::now() + Duration::from_secs(60);
        for b in bytes.iter().cycle() {
            if Instant::now() > until || stream.write_all(&[*b]).is_err() {
                return;
            }
            std::thread::sleep(interval);
        }
    };
    match behaviour {
        Behaviour::Answer(status, content_type, body) => {
            let answer = format!(
                "HTTP/1.1 {status}\r\nContent-Type: {content_type}\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{body}",
                body.len()
            );
            let _ = stream.write_all(answer.as_bytes());
        }
        Behaviour::TrickleHead(interval) => trickle(&mut stream, b"HTTP/1.1 200 OK\r\nX-Slow: a", *interval),
        Behaviour::TrickleBody(interval) => {
            let head = "HTTP/1.1 200 OK\r\nContent-Type: application/jose\r\nContent-Length: 100000\r\n\r\n";
            if stream.write_all(head.as_bytes()).is_ok() {
                trickle(&mut stream, b"eyJhbGciOiJFZERTQSJ9", *interval);
            }
        }
        Behaviour::Huge { bytes, length } => {
            let length = if *length { format!("Content-Length: {bytes}\r\n") } else { String::new() };
            let head = format!(
                "HTTP/1.1 200 OK\r\nContent-Type: application/jose\r\n{length}Connection: close\r\n\r\n"
            );
            let chunk = vec![b'A'; 64 * 1024];
            let mut sent = 0;
            let mut ok = stream.write_all(head.as_bytes()).is_ok();
            while ok && sent < *bytes {
                ok = stream.write_all(&chunk).is_ok();
                sent += chunk.len();
            }
        }
    }
}

/// The client's own constants, read by importing it.
fn client_constant(name: &str) -> f64 {
    let examples = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples");
    let code = format!("import sys; sys.path.insert(0, sys.argv[1]); import client; print(client.{name})");
    let out = Command::new("python3").args(["-c", &code]).arg(examples).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8_lossy(&out.stdout).trim().parse().unwrap()
}

/// The default deadline of an attempt is at most 35 s, and `--help` says so; so is the cap.
#[test]
fn the_default_deadline_and_the_size_cap_are_stated() {
    if !python() {
        return;
    }
    let deadline = client_constant("DEFAULT_DEADLINE_S");
    assert!(deadline > 0.0 && deadline <= 35.0, "default deadline {deadline} s");
    assert!(client_constant("MAX_DEADLINE_S") <= 35.0);
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/client.py");
    let help = Command::new("python3").arg(&script).arg("--help").output().unwrap();
    let help = String::from_utf8_lossy(&help.stdout).split_whitespace().collect::<Vec<_>>().join(" ");
    assert!(help.contains(&format!("(default {deadline} s, at most 35 s)")), "{help}");
    let cap = client_constant("MAX_ANSWER_BYTES");
    assert!(help.contains(&format!("answers above {} MiB are abandoned", cap / 1048576.0)), "{help}");
    let robot = Robot::new();
    let run = robot.start("http://127.0.0.1:9", &["--deadline", "36"]);
    assert_eq!(run.code, 2, "a deadline above 35 s is bad usage: {run:?}");
}

/// A byte every 0.5 s never trips a per-read timeout, and the whole answer would take over a
/// minute: the robot runs its cache once its 2 s deadline has passed. The bound on the wall time
/// is the deadline plus 15 s for Python's start and the cache's exact re-verification on a
/// loaded 2-core machine, far below the minute the trickle lasts.
#[test]
fn a_trickling_server_is_abandoned_at_the_deadline_and_the_cache_runs() {
    if !python() {
        return;
    }
    let robot = Robot::new();
    for behaviour in [
        Behaviour::TrickleHead(Duration::from_millis(500)),
        Behaviour::TrickleBody(Duration::from_millis(500)),
    ] {
        let run = robot.start(&stand_in(behaviour), &["--deadline", "2"]);
        run.assert_from_cache("no whole answer within the 2 s deadline");
        eprintln!("trickle: cache running after {:?}", run.elapsed);
        assert!(run.elapsed < Duration::from_secs(17), "{:?}", run.elapsed);
    }
}

/// 150 MB as fast as it is taken, with and without a Content-Length: abandoned past the cap,
/// the cache runs, and the peak RSS stays within that of a normal start plus the cap (and 8 MiB
/// for the allocator's slack).
#[test]
fn an_answer_past_the_size_cap_is_abandoned_and_memory_stays_within_it() {
    if !python() {
        return;
    }
    let robot = Robot::new();
    let normal =
        robot.start(&stand_in(Behaviour::Answer("200 OK", "application/jose", fixture().jws.clone())), &[]);
    assert_eq!((normal.code, &normal.out["source"]), (0, &json!("service")), "{normal:?}");
    for length in [true, false] {
        let run = robot.start(&stand_in(Behaviour::Huge { bytes: 150_000_000, length }), &[]);
        run.assert_from_cache("byte cap");
        let cap_kib = client_constant("MAX_ANSWER_BYTES") as u64 / 1024;
        let allowed = normal.peak_rss_kib + cap_kib + 8 * 1024;
        eprintln!(
            "peak RSS: a normal start {} KiB, 150 MB (Content-Length: {length}) {} KiB",
            normal.peak_rss_kib, run.peak_rss_kib
        );
        assert!(
            run.peak_rss_kib <= allowed,
            "peak RSS {} KiB, a normal start {} KiB, cap {cap_kib} KiB (Content-Length: {length})",
            run.peak_rss_kib,
            normal.peak_rss_kib
        );
    }
}

/// 5xx, 408 (a proxy's timeout), 429 (rate limited) and 401 say nothing about the table: the
/// verified cache runs. 404 (no such profile) and a redirect are the service's own answer: no
/// fallback, a refusal naming the status.
#[test]
fn proxy_answers_fall_back_to_the_cache_and_the_services_own_do_not() {
    if !python() {
        return;
    }
    let robot = Robot::new();
    for (status, why) in [
        ("408 Request Timeout", "answered 408"),
        ("429 Too Many Requests", "answered 429"),
        ("401 Unauthorized", "answered 401: it refuses the token (no --token-file given)"),
        ("503 Service Unavailable", "answered 503"),
    ] {
        let base = stand_in(Behaviour::Answer(status, "text/html", "<html>busy</html>".into()));
        robot.start(&base, &[]).assert_from_cache(why);
    }
    for (status, why) in [("404 Not Found", "answered 404"), ("301 Moved Permanently", "answered 301")] {
        let base = stand_in(Behaviour::Answer(status, "application/problem+json", "{}".into()));
        robot.start(&base, &[]).assert_refused(why);
    }
}

fn b64(bytes: &[u8]) -> String {
    use base64::Engine;
    base64::engine::general_purpose::URL_SAFE_NO_PAD.encode(bytes)
}

/// Headers that are JSON lists, kids that are lists or numbers, and payloads that are not gain
/// tables (signed by the pinned key, so they get past the signature) are refused with exit 1 and
/// the check that failed, from a file and from the service; never a traceback.
#[test]
fn malformed_headers_kids_and_payloads_are_refused_cleanly() {
    if !python() {
        return;
    }
    let keys = pdc_gains::signing::Keyring::open(fixture().dir.path()).unwrap();
    let valid: Vec<&str> = fixture().jws.split('.').collect();
    let with_header = |header: &str| format!("{}.{}.{}", b64(header.as_bytes()), valid[1], valid[2]);
    let mut table: Value = {
        use base64::Engine;
        let payload = base64::engine::general_purpose::URL_SAFE_NO_PAD.decode(valid[1]).unwrap();
        serde_json::from_slice(&payload).unwrap()
    };
    let signed = |payload: &Value| keys.sign(payload.to_string().as_bytes());
    let mut cases = vec![
        (with_header(r#"["EdDSA"]"#), "format: the header is a JSON list"),
        (with_header(r#"{"alg": "EdDSA", "kid": ["a", "b"]}"#), "key: the header's kid is ['a', 'b']"),
        (with_header(r#"{"alg": "EdDSA", "kid": 7}"#), "key: the header's kid is 7"),
        (with_header(r#"{"alg": ["EdDSA"], "kid": "a"}"#), "algorithm: ['EdDSA']"),
        (with_header(&"[".repeat(100_000)), "format: the header is not base64url JSON"),
        (format!("{}.{}.{}", valid[0], "%%%", valid[2]), "signature"),
        (signed(&json!([1, 2])), "payload: not a gain table"),
        (signed(&json!({"id": 5})), "payload: not a gain table"),
        (signed(&json!({"id": "x", "specification": []})), "payload: not a gain table"),
    ];
    // A GET document whose unsigned table was edited beside its intact JWS.
    let mut edited = table.clone();
    edited["controller"]["gains"][0][0][0] = json!(123.456);
    let document = json!({"id": fixture().id, "table": edited, "jws": fixture().jws}).to_string();
    cases.push((
        document,
        "document: the unsigned table differs from the signed JWS payload at table.controller.gains[0][0][0]",
    ));
    table["membership"]["premises"] = json!("four");
    cases.push((signed(&table), "payload: not a gain table"));
    table["membership"]["premises"] = json!([[1, 2], [3, 4], [5, 6], [7, 8]]);
    cases.push((signed(&table), "payload: not a gain table"));
    let robot = Robot::new();
    for (i, (jws, reason)) in cases.iter().enumerate() {
        let file = robot.write(&format!("case-{i}.jws"), jws);
        robot.read(&file).assert_refused(reason);
    }
    // From the service: a served table that does not verify is refused, cache or not.
    let (jws, reason) = &cases[1];
    robot
        .start(&stand_in(Behaviour::Answer("200 OK", "application/jose", jws.clone())), &[])
        .assert_refused(reason);
}

/// Under `--require-token-for-reads` the robot starts with `--token-file`; without one (or with
/// a token the service does not take) the 401 falls back to the verified cache, and with no
/// cache it is refused naming the 401. A token file that cannot be a token is bad usage.
#[test]
fn under_require_token_for_reads_the_robot_starts_with_its_token_file() {
    if !python() {
        return;
    }
    let f = fixture();
    let server = Server::start(f.dir.path(), &["--require-token-for-reads"]);
    let robot = Robot::new();
    let token = robot.write("token", &format!("{}\n", server.token()));
    let token = token.to_str().unwrap();
    let run = robot.start(&server.base, &["--token-file", token]);
    assert_eq!(
        (run.code, &run.out["source"], &run.out["table_id"]),
        (0, &json!("service"), &json!(f.id)),
        "{run:?}"
    );
    robot.start(&server.base, &[]).assert_from_cache("answered 401");
    let wrong = robot.write("wrong-token", "0123456789abcdef0123456789abcdef");
    robot.start(&server.base, &["--token-file", wrong.to_str().unwrap()]).assert_from_cache("answered 401");
    std::fs::remove_file(robot.path("cache.jws")).unwrap();
    let run = robot.start(&server.base, &[]);
    run.assert_refused(
        "answered 401: it refuses the token (no --token-file given), and the cache cannot be read",
    );
    let spaced = robot.write("spaced-token", "two words");
    let run = robot.start(&server.base, &["--token-file", spaced.to_str().unwrap()]);
    assert_eq!(run.code, 2, "{run:?}");
    assert!(run.stderr.contains("--token-file") && !run.stderr.contains("two words"), "{}", run.stderr);
    server.stop();
}

/// `--require-covered`: the paper-feasible table (LMIs proven, e(0) at level 0.9996 outside the
/// covered 0.105) runs without the flag and is refused with it, from a file, from the service
/// (no fallback to a cache: a refusal is not an outage) and from the cache when the service is
/// down. The same request with e(0) scaled by 0.2 (level 0.04) is covered and runs. A table
/// without a guarantee (made before) is refused; a verdict edited to "covered" and signed is
/// refused by the client's own exact re-check of the coverage. Each accepted run prints the
/// claim on stderr.
#[test]
fn require_covered_refuses_a_table_whose_proof_does_not_reach_its_start() {
    if !python() {
        return;
    }
    let f = fixture();
    let payload = |jws: &str| -> Value {
        use base64::Engine;
        let part = jws.split('.').nth(1).unwrap();
        serde_json::from_slice(&base64::engine::general_purpose::URL_SAFE_NO_PAD.decode(part).unwrap())
            .unwrap()
    };
    let not_covered = payload(&f.jws);
    assert_eq!(not_covered["verdict"], "start_not_covered");
    let claim = not_covered["guarantee"]["claim"].as_str().unwrap();

    let server = Server::start(f.dir.path(), &["--require-token-for-reads"]);
    let mut request: Value = serde_json::from_str(
        &std::fs::read_to_string(crate::common::fixture("paper-feasible/request.json")).unwrap(),
    )
    .unwrap();
    for e in request["input_limit"]["initial_error"].as_array_mut().unwrap() {
        *e = json!(e.as_f64().unwrap() * 0.2);
    }
    let created: Value = server.post("/v1/gain-tables", &request.to_string()).json().unwrap();
    let covered_jws = created["jws"].as_str().expect("the scaled request makes a table").to_string();
    assert_eq!(payload(&covered_jws)["verdict"], "covered");
    server.stop();

    let robot = Robot::new();
    let paper = robot.write("paper.jws", &f.jws);
    let run = robot.read(&paper);
    assert_eq!((run.code, &run.out["accepted"]), (0, &json!(true)), "accepted without the flag: {run:?}");
    assert!(run.stderr.contains(&format!("claim: [start_not_covered] {claim}")), "{}", run.stderr);
    let refused = "coverage: the verdict is 'start_not_covered', not 'covered' (--require-covered)";
    let run = robot.read_with(&paper, &["--require-covered"]);
    run.assert_refused(refused);
    assert!(
        run.stderr.contains(&format!("rejected: {refused}")),
        "a clear message on stderr: {}",
        run.stderr
    );

    let scaled = robot.write("scaled.jws", &covered_jws);
    let run = robot.read_with(&scaled, &["--require-covered"]);
    assert_eq!((run.code, &run.out["accepted"]), (0, &json!(true)), "the covered table runs: {run:?}");
    assert!(run.stderr.contains("claim: [covered] "), "{}", run.stderr);

    // From the service: refused, and the (covered) cache does not stand in for it.
    std::fs::write(robot.path("cache.jws"), &covered_jws).unwrap();
    let served = stand_in(Behaviour::Answer("200 OK", "application/jose", f.jws.clone()));
    robot.start(&served, &["--require-covered"]).assert_refused(refused);
    let served = stand_in(Behaviour::Answer("200 OK", "application/jose", covered_jws.clone()));
    let run = robot.start(&served, &["--require-covered"]);
    assert_eq!((run.code, &run.out["source"]), (0, &json!("service")), "{run:?}");
    // The service down and a cache that is not covered: refused, naming both.
    std::fs::write(robot.path("cache.jws"), &f.jws).unwrap();
    let down = stand_in(Behaviour::Answer("503 Service Unavailable", "text/html", "busy".into()));
    robot
        .start(&down, &["--require-covered"])
        .assert_refused(&format!("the service is answered 503, and the cached table is refused: {refused}"));

    let keys = pdc_gains::signing::Keyring::open(f.dir.path()).unwrap();
    let mut before = not_covered.clone();
    before.as_object_mut().unwrap().remove("verdict");
    before.as_object_mut().unwrap().remove("guarantee");
    let before = robot.write("before.jws", &keys.sign(before.to_string().as_bytes()));
    let run = robot.read(&before);
    assert_eq!(run.code, 0, "a table made before still runs without the flag: {run:?}");
    assert!(
        run.stderr.contains("claim: none: the table was made before guarantees were stated"),
        "{}",
        run.stderr
    );
    robot
        .read_with(&before, &["--require-covered"])
        .assert_refused("coverage: the table states no guarantee");
    let mut forged = not_covered.clone();
    forged["verdict"] = json!("covered");
    let forged = robot.write("forged.jws", &keys.sign(forged.to_string().as_bytes()));
    robot
        .read_with(&forged, &["--require-covered"])
        .assert_refused("coverage: the table says covered, but e(0)' X^-1 e(0) = 0.99963");
}
