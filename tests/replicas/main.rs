//! Two replicas of the real binary on one real PostgreSQL (started by the tests, see
//! `tests/common/postgres.rs`), as `deploy/compose.yaml` runs them: each replica has a data dir
//! of its own, the signing key comes from one shared keys directory made once with
//! `keys rotate`, and every replica is given the same API token file.
//!
//! Every wait is a poll with a deadline; every test talks to 127.0.0.1 only.

#[path = "../common/mod.rs"]
mod common;
#[path = "../common/postgres.rs"]
#[allow(dead_code)]
mod pg_server;

use common::read_fixture;
use common::server::{problem, Server};
use pg_server::Postgres;
use serde_json::{json, Value};
use std::path::Path;
use std::process::Command;
use std::sync::{Arc, Barrier, Mutex};
use std::time::{Duration, Instant};

/// The tests synthesize on a 2-core machine: one at a time, so that none times the other's load.
static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

struct Cluster {
    pg: Postgres,
    url: String,
    /// Holds `keys/` (the shared key) and `token`.
    shared: tempfile::TempDir,
    dirs: Vec<tempfile::TempDir>,
}

impl Cluster {
    /// PostgreSQL, an empty database, the shared key and token; `None` when skipped locally.
    fn new() -> Option<Cluster> {
        let pg = Postgres::start()?;
        let url = pg.create_database("pdc_gains");
        let shared = tempfile::tempdir().unwrap();
        let rotated = Command::new(env!("CARGO_BIN_EXE_pdc-gains"))
            .args(["keys", "rotate", "--data-dir"])
            .arg(shared.path())
            .output()
            .unwrap();
        assert!(rotated.status.success(), "keys rotate: {}", String::from_utf8_lossy(&rotated.stderr));
        let token = shared.path().join("token");
        std::fs::write(&token, "0123456789abcdef0123456789abcdef\n").unwrap();
        set_mode(&token, 0o600);
        Some(Cluster { pg, url, shared, dirs: Vec::new() })
    }

    /// A replica with a data dir of its own (`keys` links to the shared keys directory; the
    /// token is the shared one, also at `api-token` where the test helper reads it).
    fn replica(&mut self) -> Server {
        let dir = tempfile::tempdir().unwrap();
        std::os::unix::fs::symlink(self.shared.path().join("keys"), dir.path().join("keys")).unwrap();
        std::fs::copy(self.shared.path().join("token"), dir.path().join("api-token")).unwrap();
        set_mode(&dir.path().join("api-token"), 0o600);
        let token = dir.path().join("api-token").display().to_string();
        let server = Server::start(
            dir.path(),
            &["--database-url", &self.url, "--api-token-file", &token, "--synthesis-workers", "1"],
        );
        self.dirs.push(dir);
        server
    }

    fn rows(&self) -> usize {
        self.pg.sql("pdc_gains", "SELECT count(*) FROM gain_tables").parse().unwrap()
    }
}

fn set_mode(path: &Path, mode: u32) {
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(path, std::fs::Permissions::from_mode(mode)).unwrap();
}

/// The feasible paper case with its own simulation step: a distinct specification per `k`.
fn spec(k: u32) -> String {
    let mut v = read_fixture("paper-feasible/request.json");
    v["simulation"] = json!({"step": 0.002 + f64::from(k) * 0.0001});
    v.to_string()
}

/// Asserts two documents are the same bytes, naming them (not printing megabytes) when not.
fn same(left: &str, right: &str, what: &str) {
    let brief = |d: &str| {
        let v: Value = serde_json::from_str(d).unwrap_or(Value::Null);
        format!("{} bytes, id {}, created_at {}", d.len(), v["id"], v["table"]["provenance"]["created_at"])
    };
    assert!(left == right, "{what}: {} vs {}", brief(left), brief(right));
}

fn id_of(document: &str) -> String {
    serde_json::from_str::<Value>(document).unwrap()["id"].as_str().unwrap().to_string()
}

/// Polls `path` until it answers `status`, or panics at the deadline.
fn wait_for(server: &Server, path: &str, status: u16, within: Duration) -> reqwest::blocking::Response {
    let deadline = Instant::now() + within;
    loop {
        let response = server.client.get(server.url(path)).timeout(Duration::from_secs(15)).send();
        match response {
            Ok(r) if r.status().as_u16() == status => return r,
            other => {
                assert!(
                    Instant::now() < deadline,
                    "{path} did not answer {status} within {within:?}: {other:?}"
                );
                std::thread::sleep(Duration::from_millis(100));
            }
        }
    }
}

#[test]
fn a_table_and_a_profile_written_on_a_are_served_by_b() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let Some(mut cluster) = Cluster::new() else { return };
    let (a, b) = (cluster.replica(), cluster.replica());
    let created = a.post("/v1/gain-tables", &spec(0));
    assert_eq!(created.status().as_u16(), 201);
    let document = created.text().unwrap();
    let id = id_of(&document);
    let on_b = b.get(&format!("/v1/gain-tables/{id}"));
    assert_eq!(on_b.status().as_u16(), 200);
    same(&on_b.text().unwrap(), &document, "B serves A's table byte for byte");
    let report = b.get(&format!("/v1/gain-tables/{id}/report.svg"));
    assert_eq!(report.status().as_u16(), 200, "the report is shared too");
    let page: Value = b.get("/v1/gain-tables").json().unwrap();
    assert_eq!(page["items"][0]["id"], id.as_str());
    // The same specification on B is found, not made again.
    let again = b.post("/v1/gain-tables", &spec(0));
    assert_eq!(again.status().as_u16(), 200);
    same(&again.text().unwrap(), &document, "B finds A's table");
    // A profile put on A is followed on B; moved on B, followed on A.
    let put = a.send_json(reqwest::Method::PUT, "/v1/profiles/lab", &json!({"table_id": id}).to_string());
    assert_eq!(put.status().as_u16(), 201);
    same(&b.get("/v1/profiles/lab/gain-table").text().unwrap(), &document, "B follows A's profile");
    let other = b.post("/v1/gain-tables", &spec(1));
    assert_eq!(other.status().as_u16(), 201);
    let other = other.text().unwrap();
    let moved = b.send_json(
        reqwest::Method::PUT,
        "/v1/profiles/lab",
        &json!({"table_id": id_of(&other)}).to_string(),
    );
    assert_eq!(moved.status().as_u16(), 200);
    same(&a.get("/v1/profiles/lab/gain-table").text().unwrap(), &other, "A follows B's profile");
    // Both sign with the shared key: one key in the JWKS of each.
    let jwks = |s: &Server| s.get("/.well-known/jwks.json").json::<Value>().unwrap();
    assert_eq!(jwks(&a), jwks(&b));
    assert_eq!(jwks(&a)["keys"].as_array().unwrap().len(), 1);
    assert_eq!(cluster.rows(), 2);
}

#[test]
fn a_replica_on_postgresql_refuses_to_start_without_the_shared_key() {
    let Some(cluster) = Cluster::new() else { return };
    let empty = tempfile::tempdir().unwrap();
    // Bounded (30 s); a start that listens fails the test.
    let refused =
        Server::builder(empty.path()).args(["--database-url", &cluster.url]).start_expecting_failure();
    let (ok, stderr) = (refused.status.success(), refused.log);
    assert!(!ok, "started without a key: {stderr}");
    assert!(stderr.contains("holds no signing key") && stderr.contains("keys rotate"), "{stderr}");
    assert!(!empty.path().join("keys").exists(), "no key was generated");
}

#[test]
fn the_same_specification_on_a_and_b_at_once_gives_one_row_and_identical_bytes() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let Some(mut cluster) = Cluster::new() else { return };
    let replicas = [Arc::new(cluster.replica()), Arc::new(cluster.replica())];
    let barrier = Arc::new(Barrier::new(2));
    let threads: Vec<_> = replicas
        .iter()
        .map(|server| {
            let (server, barrier) = (Arc::clone(server), Arc::clone(&barrier));
            std::thread::spawn(move || {
                barrier.wait();
                let response = server.post("/v1/gain-tables", &spec(7));
                (response.status().as_u16(), response.text().unwrap())
            })
        })
        .collect();
    let mut answers: Vec<(u16, String)> = threads.into_iter().map(|t| t.join().unwrap()).collect();
    answers.sort();
    assert_eq!((answers[0].0, answers[1].0), (200, 201), "one created, the other found it: {answers:?}");
    same(&answers[0].1, &answers[1].1, "both answer with the bytes stored");
    assert_eq!(cluster.rows(), 1);
    let id = id_of(&answers[0].1);
    for server in &replicas {
        same(&server.get(&format!("/v1/gain-tables/{id}")).text().unwrap(), &answers[0].1, "served after");
    }
}

#[test]
fn kill_9_of_a_while_it_writes_loses_no_acknowledged_table() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let Some(mut cluster) = Cluster::new() else { return };
    let a = Arc::new(cluster.replica());
    let b = cluster.replica();
    // Writers post distinct specifications one after another; A is killed once two have been
    // acknowledged, with the others in flight.
    let acknowledged: Arc<Mutex<Vec<(String, String)>>> = Arc::default();
    let writers: Vec<_> = (0..3)
        .map(|w| {
            let (a, acknowledged) = (Arc::clone(&a), Arc::clone(&acknowledged));
            std::thread::spawn(move || {
                for k in 0..4 {
                    let Ok(response) = a
                        .authorized(a.client.post(a.url("/v1/gain-tables")))
                        .header("content-type", "application/json")
                        .body(spec(10 + w * 4 + k))
                        .send()
                    else {
                        return; // A is gone
                    };
                    let status = response.status().as_u16();
                    let Ok(text) = response.text() else { return };
                    if status == 201 {
                        acknowledged.lock().unwrap().push((id_of(&text), text));
                    } else if status != 503 {
                        panic!("unexpected {status}: {text}");
                    }
                }
            })
        })
        .collect();
    let deadline = Instant::now() + Duration::from_secs(300);
    while acknowledged.lock().unwrap().len() < 2 {
        assert!(Instant::now() < deadline, "no two tables were acknowledged in time");
        std::thread::sleep(Duration::from_millis(20));
    }
    a.signal(libc::SIGKILL);
    for w in writers {
        w.join().unwrap();
    }
    let acknowledged = acknowledged.lock().unwrap().clone();
    assert!(acknowledged.len() >= 2);
    for (id, document) in &acknowledged {
        let served = b.get(&format!("/v1/gain-tables/{id}"));
        assert_eq!(served.status().as_u16(), 200, "acknowledged table {id} lost");
        same(&served.text().unwrap(), document, "B serves the acknowledged table");
    }
    let rows = cluster.rows();
    eprintln!("{} tables acknowledged before the kill, {rows} stored", acknowledged.len());
    assert!(rows >= acknowledged.len());
}

#[test]
fn with_postgresql_stopped_writes_are_503_cached_reads_are_served_and_both_recover() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let Some(mut cluster) = Cluster::new() else { return };
    let (a, b) = (cluster.replica(), cluster.replica());
    let created = a.post("/v1/gain-tables", &spec(30));
    assert_eq!(created.status().as_u16(), 201);
    let document = created.text().unwrap();
    let id = id_of(&document);
    same(&b.get(&format!("/v1/gain-tables/{id}")).text().unwrap(), &document, "B has read it once");
    let put = a.send_json(reqwest::Method::PUT, "/v1/profiles/lab", &json!({"table_id": id}).to_string());
    assert_eq!(put.status().as_u16(), 201);

    cluster.pg.stop();
    for server in [&a, &b] {
        let started = Instant::now();
        let not_ready = wait_for(server, "/readyz", 503, Duration::from_secs(20));
        assert!(started.elapsed() < Duration::from_secs(20));
        problem(not_ready, 503);
        // Writes: 503 problem+json, promptly (bounded pool and operation timeouts).
        let started = Instant::now();
        let body = problem(server.post("/v1/gain-tables", &spec(31)), 503);
        assert_eq!(body["type"], "urn:pdc-gains:problem:store-unavailable");
        let moved =
            server.send_json(reqwest::Method::PUT, "/v1/profiles/lab", &json!({"table_id": id}).to_string());
        problem(moved, 503);
        assert!(started.elapsed() < Duration::from_secs(25), "writes took {:?}", started.elapsed());
        eprintln!("{}: two refused writes in {:?}", server.base, started.elapsed());
        // The table both have seen is still served, byte for byte, in each format.
        let cached = server.get(&format!("/v1/gain-tables/{id}"));
        assert_eq!(cached.status().as_u16(), 200);
        same(&cached.text().unwrap(), &document, "a cached table while PostgreSQL is down");
        assert_eq!(server.get(&format!("/v1/gain-tables/{id}?format=ros2")).status().as_u16(), 200);
        // What is not cached cannot be answered: 503, not a wrong 404.
        problem(server.get(&format!("/v1/gain-tables/{}", "0".repeat(32))), 503);
        assert_eq!(server.get("/healthz").status().as_u16(), 200, "the process itself is fine");
    }

    cluster.pg.restart();
    for server in [&a, &b] {
        wait_for(server, "/readyz", 200, Duration::from_secs(30));
    }
    // Both write again without a restart.
    let made = b.post("/v1/gain-tables", &spec(31));
    assert_eq!(made.status().as_u16(), 201);
    let other = made.text().unwrap();
    let moved = a.send_json(
        reqwest::Method::PUT,
        "/v1/profiles/lab",
        &json!({"table_id": id_of(&other)}).to_string(),
    );
    assert_eq!(moved.status().as_u16(), 200);
    same(&b.get("/v1/profiles/lab/gain-table").text().unwrap(), &other, "B follows A's profile after");
    same(
        &a.get(&format!("/v1/gain-tables/{}", id_of(&other))).text().unwrap(),
        &other,
        "A serves B's table after",
    );
    assert_eq!(cluster.rows(), 2);
}

#[test]
fn with_postgresql_hung_requests_get_503_within_the_timeouts_and_the_replica_recovers() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let Some(mut cluster) = Cluster::new() else { return };
    let a = cluster.replica();
    let created = a.post("/v1/gain-tables", &spec(40));
    assert_eq!(created.status().as_u16(), 201);
    let document = created.text().unwrap();
    let id = id_of(&document);

    cluster.pg.freeze();
    let timed = |what: &str, limit: Duration, f: &dyn Fn() -> reqwest::blocking::Response, status: u16| {
        let started = Instant::now();
        let response = f();
        let took = started.elapsed();
        assert!(took < limit, "{what} took {took:?} with PostgreSQL hung");
        eprintln!("{what}: {status} in {took:?}");
        if status == 200 {
            assert_eq!(response.status().as_u16(), 200, "{what}");
            response.text().unwrap()
        } else {
            problem(response, status).to_string()
        }
    };
    // The probe's timeout is 3 s, an operation's 5 s (see src/store/postgres.rs); a POST reads
    // the table first (one operation), then probes.
    timed("/readyz", Duration::from_secs(8), &|| a.get("/readyz"), 503);
    timed("POST", Duration::from_secs(12), &|| a.post("/v1/gain-tables", &spec(41)), 503);
    let put = || a.send_json(reqwest::Method::PUT, "/v1/profiles/lab", &json!({"table_id": id}).to_string());
    timed("PUT", Duration::from_secs(8), &put, 503);
    let served =
        timed("cached GET", Duration::from_secs(2), &|| a.get(&format!("/v1/gain-tables/{id}")), 200);
    same(&served, &document, "a cached table while PostgreSQL hangs");

    cluster.pg.thaw();
    wait_for(&a, "/readyz", 200, Duration::from_secs(30));
    assert_eq!(a.post("/v1/gain-tables", &spec(41)).status().as_u16(), 201);
    assert_eq!(put().status().as_u16(), 201);
}

#[test]
fn a_replica_does_not_start_while_postgresql_is_unreachable() {
    let dir = tempfile::tempdir().unwrap();
    let rotated = Command::new(env!("CARGO_BIN_EXE_pdc-gains"))
        .args(["keys", "rotate", "--data-dir"])
        .arg(dir.path())
        .output()
        .unwrap();
    assert!(rotated.status.success());
    // A port nothing listens on (bound, then released).
    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let started = Instant::now();
    let url = format!("postgres://postgres:secret-password@127.0.0.1:{port}/db");
    // Bounded (30 s); a start that listens fails the test.
    let refused = Server::builder(dir.path()).args(["--database-url", &url]).start_expecting_failure();
    let (ok, stderr) = (refused.status.success(), refused.log);
    assert!(!ok, "started without its database: {stderr}");
    assert!(stderr.contains(&format!("127.0.0.1:{port}/db")) && stderr.contains("unavailable"), "{stderr}");
    assert!(!stderr.contains("secret-password"), "the password is never logged: {stderr}");
    assert!(started.elapsed() < Duration::from_secs(20), "took {:?}", started.elapsed());
}

/// `deploy/compose.yaml` cannot be run here; this checks it describes what these tests run.
#[test]
fn the_lab_compose_file_runs_the_layout_these_tests_run() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("deploy/compose.yaml");
    let mut compose: serde_norway::Value =
        serde_norway::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    compose.apply_merge().unwrap();
    let compose: Value = serde_json::to_value(&compose).unwrap();
    let services = compose["services"].as_object().unwrap();
    let replicas: Vec<&Value> = services
        .values()
        .filter(|s| s["command"].as_array().is_some_and(|c| c.first().is_some_and(|c| c == "serve")))
        .collect();
    assert_eq!(replicas.len(), 2, "two replicas");
    for replica in &replicas {
        let env = &replica["environment"];
        assert!(env["PDC_GAINS_DATABASE_URL"].as_str().unwrap().starts_with("postgres://"));
        assert_eq!(env["PDC_GAINS_API_TOKEN_FILE"], replicas[0]["environment"]["PDC_GAINS_API_TOKEN_FILE"]);
        // They listen on 0.0.0.0: over TLS, with a pair from the compose file's secrets.
        assert_eq!(env["PDC_GAINS_ALLOW_PLAIN_HTTP"], Value::Null, "no plain HTTP on the lab network");
        for var in ["PDC_GAINS_API_TOKEN_FILE", "PDC_GAINS_TLS_CERT", "PDC_GAINS_TLS_KEY"] {
            let file = env[var].as_str().unwrap_or_else(|| panic!("{var} is set"));
            let secret = file.strip_prefix("/run/secrets/").unwrap_or_else(|| panic!("{var}: {file}"));
            assert!(replica["secrets"].as_array().unwrap().contains(&json!(secret)), "{var}: {secret}");
            assert!(compose["secrets"][secret]["file"].is_string(), "secret {secret} is defined");
        }
        let command: Vec<&str> =
            replica["command"].as_array().unwrap().iter().map(|c| c.as_str().unwrap()).collect();
        let data_dir = command[command.iter().position(|c| *c == "--data-dir").unwrap() + 1];
        let volumes = replica["volumes"].as_array().unwrap();
        assert!(
            volumes.contains(&json!(format!("keys:{data_dir}/keys:ro"))),
            "the shared keys, read-only: {volumes:?}"
        );
        assert!(replica["healthcheck"]["test"].is_array());
        assert_eq!(replica["depends_on"]["postgres"]["condition"], "service_healthy");
        assert_eq!(replica["depends_on"]["keys-init"]["condition"], "service_completed_successfully");
    }
    assert!(services["postgres"]["healthcheck"]["test"].to_string().contains("pg_isready"));
    let init = services["keys-init"]["command"].to_string();
    assert!(init.contains("keys rotate"), "{init}");
    assert!(services["keys-init"]["volumes"].as_array().unwrap().iter().any(|v| v
        .as_str()
        .unwrap()
        .starts_with("keys:")
        && !v.as_str().unwrap().ends_with(":ro")));
}
