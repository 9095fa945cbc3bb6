//! Storage faults (issue 10, parts 2, 6, 7, 8): a database deleted, read-only, corrupt or on a
//! full disk never turns into an acknowledged write that is lost, a 500 or a false `/readyz`;
//! reports are derived from the tables (not stored) and served in every encoding; concurrent profile PUTs keep the
//! later one; slow report readers hold nothing.
//!
//! The server runs as `nobody` when the tests run as root (else a read-only mode would not stop
//! it), from a copy of the binary that `nobody` can reach wherever the checkout is (see
//! [`ServerBinary`]); the full-disk test mounts a small tmpfs and is skipped, saying so, where
//! mounting is not permitted.

use crate::common::fixture;
use crate::common::server::{Builder, Server};
use reqwest::blocking::Response;
use serde_json::Value;
use std::io::{Read, Write};
use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};
use std::process::{Command, ExitStatus, Stdio};
use std::sync::{Arc, Barrier, Mutex, Weak};
use std::time::{Duration, Instant};

const DB: &str = "gain-tables.sqlite";
const NOBODY: u32 = 65534;

fn is_root() -> bool {
    // SAFETY: geteuid has no preconditions.
    unsafe { libc::geteuid() == 0 }
}

/// The paper's feasible case, made a distinct table by its `not_after` (same synthesis cost).
fn paper_case(n: u32) -> String {
    let mut v: Value =
        serde_json::from_str(&std::fs::read_to_string(fixture("paper-feasible/request.json")).unwrap())
            .unwrap();
    v["not_after"] = Value::String(format!("2030-01-{:02}T00:00:{:02}Z", 1 + n / 60, n % 60));
    v.to_string()
}

/// A data directory the server can own: `nobody`'s when running as root.
fn data_dir() -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    give_to_server(dir.path());
    dir
}

fn give_to_server(path: &Path) {
    if !is_root() {
        return;
    }
    std::os::unix::fs::chown(path, Some(NOBODY), Some(NOBODY)).unwrap();
    if path.is_dir() {
        for entry in std::fs::read_dir(path).unwrap() {
            give_to_server(&entry.unwrap().path());
        }
    }
}

fn chmod(path: &Path, mode: u32) {
    std::fs::set_permissions(path, std::fs::Permissions::from_mode(mode)).unwrap();
}

/// The binary as `nobody` can run it. Cargo's copy may sit in a checkout `nobody` cannot
/// enter (a clone in `mktemp -d`, or in root's home: mode 0700), so under root the server runs
/// from a link (or, across file systems, a copy) in a directory of its own under the system's
/// temporary directory, mode 0755. Shared by the services running at once; removed with the
/// last of them.
struct ServerBinary {
    path: PathBuf,
    _dir: Option<tempfile::TempDir>,
}

impl ServerBinary {
    fn get() -> Arc<ServerBinary> {
        static SHARED: Mutex<Weak<ServerBinary>> = Mutex::new(Weak::new());
        let mut shared = SHARED.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(binary) = shared.upgrade() {
            return binary;
        }
        let binary = Arc::new(Self::reachable());
        *shared = Arc::downgrade(&binary);
        binary
    }

    fn reachable() -> ServerBinary {
        let built = PathBuf::from(env!("CARGO_BIN_EXE_pdc-gains"));
        if !is_root() {
            return ServerBinary { path: built, _dir: None };
        }
        let dir = tempfile::Builder::new().prefix("pdc-gains-bin").tempdir().unwrap();
        chmod(dir.path(), 0o755);
        let path = dir.path().join("pdc-gains");
        if std::fs::hard_link(&built, &path).is_err() {
            std::fs::copy(&built, &path).unwrap();
        }
        chmod(&path, 0o755);
        ServerBinary { path, _dir: Some(dir) }
    }
}

/// `pdc-gains serve` on 127.0.0.1:0, as `nobody` under root, from a binary `nobody` can reach.
/// Its log is kept for assertions.
struct Service {
    server: Server,
    _binary: Arc<ServerBinary>,
}

impl std::ops::Deref for Service {
    type Target = Server;
    fn deref(&self) -> &Server {
        &self.server
    }
}

/// The start of the service on `dir` (bounded to 60 s), as `nobody` under root.
fn builder(binary: &ServerBinary, dir: &Path) -> Builder {
    let builder = Server::builder(dir).program(&binary.path).within(Duration::from_secs(60));
    if is_root() {
        // A working directory `nobody` can enter (the test's may be in the private checkout).
        builder.run_as(NOBODY, NOBODY).current_dir(Path::new("/"))
    } else {
        builder
    }
}

impl Service {
    fn start(dir: &Path) -> Service {
        let binary = ServerBinary::get();
        Service { server: builder(&binary, dir).start(), _binary: binary }
    }

    fn send(&self, method: reqwest::Method, path: &str, body: String) -> Response {
        self.server.send_json(method, path, &body)
    }

    fn post_table(&self, n: u32) -> Response {
        self.send(reqwest::Method::POST, "/v1/gain-tables", paper_case(n))
    }

    /// Creates table `n`, returning its id.
    fn create(&self, n: u32) -> String {
        let response = self.post_table(n);
        assert_eq!(response.status().as_u16(), 201, "{}", response.text().unwrap_or_default());
        response.json::<Value>().unwrap()["id"].as_str().unwrap().to_string()
    }

    fn put_profile(&self, name: &str, id: &str) -> Response {
        self.send(reqwest::Method::PUT, &format!("/v1/profiles/{name}"), format!("{{\"table_id\":\"{id}\"}}"))
    }

    fn ids(&self) -> Vec<String> {
        let page: Value = self.get("/v1/gain-tables?limit=100").json().unwrap();
        page["items"].as_array().unwrap().iter().map(|s| s["id"].as_str().unwrap().to_string()).collect()
    }

    /// SIGTERM, and the exit.
    fn stop(self) -> ExitStatus {
        self.server.stop()
    }
}

/// A start that must fail: its exit status and log, within 60 s.
fn refused_start(dir: &Path) -> (ExitStatus, String) {
    let exited = builder(&ServerBinary::get(), dir).start_expecting_failure();
    (exited.status, exited.log)
}

/// Asserts a problem+json with this status and kind.
fn problem(response: Response, status: u16, kind: &str) -> Value {
    let body = crate::common::server::problem(response, status);
    assert_eq!(body["type"], format!("urn:pdc-gains:problem:{kind}"), "{body}");
    body
}

/// Polls `/readyz` until it answers `status`, returning how long that took (at most `within`).
fn readyz_becomes(service: &Service, status: u16, within: Duration) -> Duration {
    let started = Instant::now();
    loop {
        let response = service.get("/readyz");
        if response.status().as_u16() == status {
            if status != 200 {
                problem(response, status, "store-unavailable");
            }
            return started.elapsed();
        }
        assert!(started.elapsed() < within, "/readyz not {status} within {within:?}");
        std::thread::sleep(Duration::from_millis(100));
    }
}

#[test]
fn a_deleted_database_acknowledges_no_write_and_a_restart_has_every_acknowledged_one() {
    let dir = data_dir();
    let service = Service::start(dir.path());
    let kept = service.create(0);
    assert_eq!(service.put_profile("fleet", &kept).status().as_u16(), 201);
    for suffix in ["", "-wal", "-shm"] {
        std::fs::remove_file(dir.path().join(format!("{DB}{suffix}"))).unwrap();
    }
    let took = readyz_becomes(&service, 503, Duration::from_secs(5));
    eprintln!("/readyz 503 {took:?} after the files were deleted");
    problem(service.put_profile("other", &kept), 503, "store-unavailable");
    let refused = service.post_table(1);
    problem(refused, 503, "store-unavailable");
    readyz_becomes(&service, 503, Duration::ZERO);
    assert!(service.logged("written back").is_some(), "the rescue is logged");
    assert!(service.stop().success());

    let service = Service::start(dir.path());
    readyz_becomes(&service, 200, Duration::from_secs(5));
    assert_eq!(
        service.ids(),
        std::slice::from_ref(&kept),
        "the acknowledged table is kept, the refused one absent"
    );
    let followed: Value = service.get("/v1/profiles/fleet/gain-table").json().unwrap();
    assert_eq!(followed["id"], kept.as_str());
    assert_eq!(service.get("/v1/profiles/other/gain-table").status().as_u16(), 404);
}

#[test]
fn a_read_only_database_serves_reads_and_refuses_writes_at_run_time_and_at_start() {
    let dir = data_dir();
    let db = dir.path().join(DB);
    let service = Service::start(dir.path());
    let id = service.create(0);
    chmod(&db, 0o444);
    readyz_becomes(&service, 503, Duration::from_secs(5));
    problem(service.put_profile("fleet", &id), 503, "store-unavailable");
    assert_eq!(service.get(&format!("/v1/gain-tables/{id}")).status().as_u16(), 200, "reads go on");
    chmod(&db, 0o644);
    readyz_becomes(&service, 200, Duration::from_secs(5));
    assert!(service.stop().success());

    chmod(&db, 0o444);
    let service = Service::start(dir.path());
    readyz_becomes(&service, 503, Duration::ZERO);
    assert_eq!(service.get(&format!("/v1/gain-tables/{id}")).status().as_u16(), 200, "reads are served");
    problem(service.put_profile("fleet", &id), 503, "store-unavailable");
    problem(service.post_table(1), 503, "store-unavailable");
    assert_eq!(service.ids(), [id]);
}

#[test]
fn a_database_with_pages_overwritten_is_refused_at_start_naming_the_file() {
    let dir = data_dir();
    let db = dir.path().join(DB);
    let service = Service::start(dir.path());
    service.create(0);
    service.create(1);
    assert!(service.stop().success());
    let mut bytes = std::fs::read(&db).unwrap();
    let page = 4096;
    let middle = bytes.len() / 2 / page * page;
    bytes[middle..middle + 2 * page].fill(0xA5);
    std::fs::write(&db, &bytes).unwrap();
    let (status, log) = refused_start(dir.path());
    assert!(!status.success(), "a corrupt database must not be served:\n{log}");
    assert!(log.contains(&db.display().to_string()) && log.contains("corrupt"), "{log}");
}

/// A tmpfs of `size` mounted at a fresh directory, unmounted on drop.
struct Tmpfs(tempfile::TempDir);

impl Tmpfs {
    fn mount(size: &str) -> Option<Tmpfs> {
        let dir = tempfile::tempdir().unwrap();
        let status = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={size},mode=0777"), "tmpfs"])
            .arg(dir.path())
            .stderr(Stdio::null())
            .status()
            .ok()?;
        status.success().then_some(Tmpfs(dir))
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg("-l").arg(self.0.path()).status();
    }
}

/// Writes zeros until the file system is full.
fn fill(path: &Path) {
    let mut f = std::fs::File::create(path).unwrap();
    let block = vec![0u8; 64 * 1024];
    while f.write_all(&block).is_ok() {}
    let _ = f.sync_all();
}

/// `pdc_syntheses_total` from `/metrics`: syntheses admitted since the start.
fn syntheses(service: &Service) -> u64 {
    counter(service, "pdc_syntheses_total")
}

/// `pdc_reports_drawn_total` from `/metrics`: reports drawn from their tables since the start.
fn reports_drawn(service: &Service) -> u64 {
    counter(service, "pdc_reports_drawn_total")
}

fn counter(service: &Service, name: &str) -> u64 {
    let metrics = service.get("/metrics").text().unwrap();
    let prefix = format!("{name} ");
    metrics.lines().find_map(|l| l.strip_prefix(&prefix)).unwrap().trim().parse().unwrap()
}

/// The 507 comes before any synthesis (issue 22: on a 3 MiB tmpfs each refused POST first
/// synthesized for 0.75-0.92 s): no synthesis is admitted for a table that could not be stored.
#[test]
fn a_full_disk_answers_507_and_stores_nothing_of_the_refused_write() {
    let Some(tmpfs) = Tmpfs::mount("8m") else {
        crate::common::tools::skip(
            "a tmpfs to fill",
            "cannot mount one here (needs root with CAP_SYS_ADMIN)",
        );
        return;
    };
    let dir = tmpfs.0.path().join("data");
    std::fs::create_dir(&dir).unwrap();
    give_to_server(&dir);
    let service = Service::start(&dir);
    let kept = service.create(0);
    let filler = tmpfs.0.path().join("filler");
    fill(&filler);
    problem(service.put_profile("fleet", &kept), 507, "insufficient-storage");
    let before = syntheses(&service);
    problem(service.post_table(1), 507, "insufficient-storage");
    assert_eq!(syntheses(&service), before, "the 507 came before a synthesis");
    assert_eq!(service.ids(), std::slice::from_ref(&kept), "nothing of the refused table");
    assert_eq!(service.get("/v1/profiles/fleet/gain-table").status().as_u16(), 404);
    std::fs::remove_file(&filler).unwrap();
    let later = service.create(1);
    assert_eq!(service.put_profile("fleet", &later).status().as_u16(), 201);
    readyz_becomes(&service, 200, Duration::ZERO);
    assert!(service.stop().success());
    let service = Service::start(&dir);
    let mut both = vec![kept, later];
    both.sort();
    assert_eq!(service.ids(), both);
}

/// Sends GETs of the report and never reads the answers.
fn stalled_report_readers(service: &Service, id: &str, n: usize) -> Vec<std::net::TcpStream> {
    let addr = service.base.trim_start_matches("http://");
    (0..n)
        .map(|_| {
            let mut s = std::net::TcpStream::connect(addr).unwrap();
            write!(s, "GET /v1/gain-tables/{id}/report.svg HTTP/1.1\r\nHost: x\r\n\r\n").unwrap();
            s
        })
        .collect()
}

fn report(service: &Service, id: &str, accept_encoding: Option<&str>) -> Response {
    let mut request = service.client.get(service.url(&format!("/v1/gain-tables/{id}/report.svg")));
    if let Some(a) = accept_encoding {
        request = request.header("accept-encoding", a);
    }
    request.send().unwrap()
}

/// A GET of the report with `If-None-Match: tag`.
fn revalidate(service: &Service, id: &str, tag: &str) -> Response {
    let url = service.url(&format!("/v1/gain-tables/{id}/report.svg"));
    service.client.get(url).header("if-none-match", tag).send().unwrap()
}

fn header<'a>(response: &'a Response, name: &str) -> &'a str {
    response.headers().get(name).map_or("", |v| v.to_str().unwrap())
}

/// zstd or gzip when accepted, plain otherwise, the same bytes; caching headers; 304. The
/// first request draws the report (it is derived from the table, not stored), once: the other
/// codings are recoded from it. (Its time is measured by scripts/bench-reports, not here.)
fn check_report_encodings(service: &Service, id: &str) {
    let drawn = reports_drawn(service);
    let zstd = report(service, id, Some("gzip, zstd"));
    assert_eq!(zstd.status().as_u16(), 200);
    assert_eq!(reports_drawn(service), drawn + 1, "the first request draws the report");
    assert_eq!(header(&zstd, "content-encoding"), "zstd");
    let unzstd = zstd::stream::decode_all(&zstd.bytes().unwrap()[..]).unwrap();
    let gzip = report(service, id, Some("gzip, deflate"));
    assert_eq!(gzip.status().as_u16(), 200);
    assert_eq!(header(&gzip, "content-encoding"), "gzip");
    assert_eq!(header(&gzip, "content-type"), "image/svg+xml");
    assert_eq!(header(&gzip, "vary"), "Accept-Encoding");
    assert_eq!(header(&gzip, "cache-control"), "public, no-cache");
    let gzip_tag = header(&gzip, "etag").to_string();
    let compressed = gzip.bytes().unwrap();
    let mut unzipped = Vec::new();
    flate2::read::GzDecoder::new(&compressed[..]).read_to_end(&mut unzipped).unwrap();

    let plain = report(service, id, None);
    assert_eq!(plain.status().as_u16(), 200);
    assert_eq!(header(&plain, "content-encoding"), "");
    assert_eq!(header(&plain, "content-type"), "image/svg+xml");
    let plain_tag = header(&plain, "etag").to_string();
    assert_ne!(gzip_tag, plain_tag, "one validator per representation");
    let plain = plain.bytes().unwrap();
    assert_eq!(unzipped, plain, "the same SVG in both encodings");
    assert_eq!(unzstd, plain, "the same SVG in zstd");
    assert!(
        plain.starts_with(b"<svg") && plain.len() > 4 * compressed.len(),
        "{} -> {}",
        plain.len(),
        compressed.len()
    );
    assert_eq!(report(service, id, Some("gzip;q=0")).headers().get("content-encoding"), None);

    assert_eq!(revalidate(service, id, &plain_tag).status().as_u16(), 304);
    assert_eq!(reports_drawn(service), drawn + 1, "other codings and the 304 draw nothing");
    eprintln!("report.svg: {} bytes plain, {} gzip", plain.len(), compressed.len());
}

/// A revalidation of a report never drawn is answered 304 from its tag alone, drawing nothing;
/// the same request without the tag draws it (so the count would have shown a render).
fn check_revalidation_without_work(service: &Service, drawn: &str, never_drawn: &str) {
    let tag = header(&report(service, drawn, None), "etag").replace(drawn, never_drawn);
    let before = reports_drawn(service);
    assert_eq!(revalidate(service, never_drawn, &tag).status().as_u16(), 304, "{tag}");
    assert_eq!(reports_drawn(service), before, "a 304 from the tag alone draws nothing");
    assert_eq!(report(service, never_drawn, None).status().as_u16(), 200);
    assert_eq!(reports_drawn(service), before + 1, "without the tag, the report is drawn");
}

/// `/readyz` and a table GET stay prompt while report GETs sit unread.
fn check_readiness_beside_stalled_readers(service: &Service, id: &str) {
    let stalled = stalled_report_readers(service, id, 24);
    std::thread::sleep(Duration::from_millis(500));
    let mut slowest = Duration::ZERO;
    for _ in 0..10 {
        for path in ["/readyz".to_string(), format!("/v1/gain-tables/{id}")] {
            let started = Instant::now();
            assert_eq!(service.get(&path).status().as_u16(), 200);
            slowest = slowest.max(started.elapsed());
        }
    }
    drop(stalled);
    eprintln!("slowest /readyz or table GET beside 24 unread report GETs: {slowest:?}");
    assert!(slowest < Duration::from_secs(1), "{slowest:?}");
}

fn parse_time(s: &str) -> time::OffsetDateTime {
    time::OffsetDateTime::parse(s, &time::format_description::well_known::Rfc3339).unwrap()
}

/// Two PUTs at once, 50 times: the profile keeps the one with the later `updated_at`.
fn check_profile_races(service: &Service, a: &str, b: &str) {
    let mut decided = 0;
    for round in 0..50 {
        let barrier = Arc::new(Barrier::new(2));
        let answers: Vec<(String, String)> = std::thread::scope(|s| {
            let handles: Vec<_> = [a, b]
                .into_iter()
                .map(|id| {
                    let barrier = Arc::clone(&barrier);
                    s.spawn(move || {
                        barrier.wait();
                        let response = service.put_profile("race", id);
                        assert!(response.status().is_success());
                        let body: Value = response.json().unwrap();
                        (id.to_string(), body["updated_at"].as_str().unwrap().to_string())
                    })
                })
                .collect();
            handles.into_iter().map(|h| h.join().unwrap()).collect()
        });
        let (t0, t1) = (parse_time(&answers[0].1), parse_time(&answers[1].1));
        if t0 == t1 {
            continue;
        }
        decided += 1;
        let later = if t0 > t1 { &answers[0].0 } else { &answers[1].0 };
        let kept: Value = service.get("/v1/profiles/race/gain-table").json().unwrap();
        assert_eq!(kept["id"].as_str().unwrap(), later, "round {round}: {answers:?}");
    }
    assert!(decided >= 45, "only {decided} of 50 rounds had distinct times");
}

#[test]
fn paper_tables_take_at_most_50_kib_each_and_serve_their_reports_without_holding_reads() {
    let _alone = crate::LOADED.blocking_lock();
    let dir = data_dir();
    let service = Service::start(dir.path());
    let started = Instant::now();
    let ids: Vec<String> = (0..10).map(|n| service.create(n)).collect();
    eprintln!("10 paper-case tables created in {:?}", started.elapsed());
    check_report_encodings(&service, &ids[0]);
    check_revalidation_without_work(&service, &ids[0], &ids[2]);
    check_readiness_beside_stalled_readers(&service, &ids[0]);
    check_profile_races(&service, &ids[0], &ids[1]);
    assert!(service.stop().success());
    // The clean stop checkpointed the WAL into the file (and removed it).
    let size: u64 = ["", "-wal"]
        .iter()
        .filter_map(|s| std::fs::metadata(dir.path().join(format!("{DB}{s}"))).ok())
        .map(|m| m.len())
        .sum();
    let per_table = size / ids.len() as u64;
    eprintln!("database: {size} bytes for {} tables, {per_table} bytes per table", ids.len());
    // The table (with its 16 scenarios) alone: its report.svg is derived, not stored.
    assert!(per_table <= 50 * 1024, "{per_table} bytes per table");
}
