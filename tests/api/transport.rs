//! TLS on the service's own listener, with certificates made at test time (rcgen): a client
//! that trusts the service's CA gets through; one that trusts another CA, or speaks plain HTTP
//! to the TLS port, does not; a renewed pair is taken on SIGHUP without a restart.

use crate::common::server::Server;
use rcgen::{BasicConstraints, CertificateParams, DnType, IsCa, Issuer, KeyPair};
use reqwest::blocking::Client;
use std::io::Write;
use std::os::unix::fs::OpenOptionsExt;
use std::path::Path;
use std::time::{Duration, Instant};

/// A certificate authority made for one test.
struct Authority {
    pem: String,
    issuer: Issuer<'static, KeyPair>,
}

impl Authority {
    fn new(name: &str) -> Self {
        let mut params = CertificateParams::new(Vec::<String>::new()).unwrap();
        params.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
        params.distinguished_name.push(DnType::CommonName, name);
        let key = KeyPair::generate().unwrap();
        let pem = params.self_signed(&key).unwrap().pem();
        Self { pem, issuer: Issuer::new(params, key) }
    }

    /// A server certificate for 127.0.0.1 and localhost: (chain PEM, key PEM).
    fn server_pair(&self) -> (String, String) {
        let params = CertificateParams::new(vec!["127.0.0.1".into(), "localhost".into()]).unwrap();
        let key = KeyPair::generate().unwrap();
        let cert = params.signed_by(&key, &self.issuer).unwrap();
        (cert.pem(), key.serialize_pem())
    }

    /// A client that trusts this authority only.
    fn client(&self) -> Client {
        Client::builder()
            .use_rustls_tls()
            .add_root_certificate(reqwest::Certificate::from_pem(self.pem.as_bytes()).unwrap())
            .timeout(Duration::from_secs(60))
            .build()
            .unwrap()
    }
}

fn write_file(path: &Path, text: &str, mode: u32) {
    let mut file =
        std::fs::OpenOptions::new().write(true).create(true).truncate(true).mode(mode).open(path).unwrap();
    file.write_all(text.as_bytes()).unwrap();
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(path, std::fs::Permissions::from_mode(mode)).unwrap();
}

/// Writes the pair where the service reads it; returns the flags that name it.
fn install(dir: &Path, (cert, key): &(String, String)) -> Vec<String> {
    let (cert_path, key_path) = (dir.join("tls.crt"), dir.join("tls.key"));
    write_file(&cert_path, cert, 0o644);
    write_file(&key_path, key, 0o600);
    vec![
        "--tls-cert".into(),
        cert_path.display().to_string(),
        "--tls-key".into(),
        key_path.display().to_string(),
    ]
}

fn start_tls(data: &Path, flags: &[String]) -> Server {
    let server = Server::builder(data).args(flags).start();
    assert!(server.base.starts_with("https://"), "{}", server.base);
    server
}

fn healthz(client: &Client, server: &Server) -> reqwest::Result<reqwest::blocking::Response> {
    client.get(server.url("/healthz")).send()
}

/// The whole error chain, for asserting on the cause of a refused connection.
fn causes(e: &dyn std::error::Error) -> String {
    let mut text = e.to_string();
    let mut cause = e.source();
    while let Some(c) = cause {
        text.push_str(": ");
        text.push_str(&c.to_string());
        cause = c.source();
    }
    text
}

#[test]
fn a_client_that_trusts_another_certificate_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let ours = Authority::new("pdc-gains test CA");
    let flags = install(dir.path(), &ours.server_pair());
    let server = start_tls(&dir.path().join("data"), &flags);
    let client = ours.client();

    // The trusted client reads and writes over TLS.
    assert_eq!(healthz(&client, &server).unwrap().status(), 200);
    let spec = std::fs::read_to_string(crate::common::fixture("paper-feasible/request.json")).unwrap();
    let created = server
        .authorized(client.post(server.url("/v1/gain-tables")))
        .header("content-type", "application/json")
        .body(spec)
        .send()
        .unwrap();
    assert_eq!(created.status(), 201);

    // A client with another trust anchor stops at the handshake: no request, no token sent.
    let stranger = Authority::new("some other CA").client();
    let refused = healthz(&stranger, &server).unwrap_err();
    let why = causes(&refused);
    assert!(why.contains("certificate") || why.contains("UnknownIssuer"), "{why}");

    // Plain HTTP to the TLS port gets no answer, and the service goes on serving.
    let plain = Client::builder().timeout(Duration::from_secs(20)).build().unwrap();
    let http_url = server.url("/healthz").replacen("https://", "http://", 1);
    assert!(plain.get(&http_url).send().is_err(), "plain HTTP was answered on the TLS port");
    assert_eq!(healthz(&client, &server).unwrap().status(), 200);
    let metrics = client.get(server.url("/metrics")).send().unwrap().text().unwrap();
    let failed = metrics
        .lines()
        .find_map(|l| l.strip_prefix("pdc_tls_handshakes_failed_total "))
        .and_then(|v| v.trim().parse::<u64>().ok())
        .expect("the handshake failure counter");
    assert!(failed >= 2, "both refused handshakes are counted: {failed}");

    // The image's health check speaks TLS with the service's certificate, and only with it.
    let addr = server.addr();
    let healthcheck = |extra: &[&str]| {
        let (code, _, stderr) = crate::common::run_cli(&[&["healthcheck", "--addr", addr], extra].concat());
        (code, stderr)
    };
    assert_eq!(healthcheck(&["--tls-cert", &flags[1]]), (0, String::new()));
    let other = dir.path().join("other.crt");
    write_file(&other, &Authority::new("other").server_pair().0, 0o644);
    let (code, stderr) = healthcheck(&["--tls-cert", other.to_str().unwrap()]);
    assert_eq!(code, 1, "{stderr}");
    assert!(stderr.contains("certificate") || stderr.contains("UnknownIssuer"), "{stderr}");
    assert_eq!(healthcheck(&[]).0, 1, "plain HTTP to the TLS port is not healthy");
}

#[test]
fn a_renewed_certificate_is_served_after_sighup_and_a_broken_one_is_not() {
    let dir = tempfile::tempdir().unwrap();
    let (old, new) = (Authority::new("old CA"), Authority::new("new CA"));
    let flags = install(dir.path(), &old.server_pair());
    let server = start_tls(&dir.path().join("data"), &flags);
    assert_eq!(healthz(&old.client(), &server).unwrap().status(), 200);
    assert!(healthz(&new.client(), &server).is_err());

    install(dir.path(), &new.server_pair());
    server.hangup();
    // Bounded: the reload is a file read on the blocking pool.
    let deadline = Instant::now() + Duration::from_secs(10);
    while healthz(&new.client(), &server).is_err() {
        assert!(Instant::now() < deadline, "the renewed certificate was not served within 10 s of SIGHUP");
        std::thread::sleep(Duration::from_millis(50));
    }
    assert!(healthz(&old.client(), &server).is_err(), "the old certificate is no longer served");

    // A half-written renewal (a key that is not the certificate's) is refused; the pair in use stays.
    let (cert, _) = new.server_pair();
    let (_, other_key) = new.server_pair();
    install(dir.path(), &(cert, other_key));
    server.hangup();
    std::thread::sleep(Duration::from_millis(500));
    assert_eq!(healthz(&new.client(), &server).unwrap().status(), 200);
}

#[test]
fn a_start_without_a_usable_tls_pair_fails_and_says_why() {
    let dir = tempfile::tempdir().unwrap();
    let ca = Authority::new("CA");
    let flags = install(dir.path(), &ca.server_pair());
    let data = dir.path().join("data");
    // Bounded (30 s): a start that wrongly goes on serving fails the test.
    let serve = |listen: &str, extra: &[&str]| {
        let refused = Server::builder(&data).listen(listen).args(extra).start_expecting_failure();
        (refused.status.code(), refused.log)
    };
    let cert = flags[1].as_str();
    let key = flags[3].as_str();

    // A key others may read is refused, as for the signing keys.
    std::fs::set_permissions(key, std::os::unix::fs::PermissionsExt::from_mode(0o644)).unwrap();
    let (code, stderr) = serve("127.0.0.1:0", &["--tls-cert", cert, "--tls-key", key]);
    assert_ne!(code, Some(0));
    assert!(stderr.contains("tls.key") && stderr.contains("chmod"), "{stderr}");

    // A certificate without its key is a usage error.
    let (code, stderr) = serve("127.0.0.1:0", &["--tls-cert", cert]);
    assert_eq!(code, Some(2), "{stderr}");
    assert!(stderr.contains("--tls-key"), "{stderr}");

    // Plain HTTP off loopback would send tokens in clear: refused before anything binds.
    let (code, stderr) = serve("0.0.0.0:0", &[]);
    assert_ne!(code, Some(0));
    assert!(stderr.contains("--allow-plain-http") && stderr.contains("--tls-cert"), "{stderr}");
}

/// `examples/client.py` at start-up over HTTPS: with the lab's CA file it fetches and runs the
/// table; trusting another CA it refuses the service (and has no cache to fall back on).
#[test]
fn the_reference_client_fetches_over_tls_only_from_a_service_it_trusts() {
    if !crate::common::python() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let ca = Authority::new("lab CA");
    let flags = install(dir.path(), &ca.server_pair());
    let server = start_tls(&dir.path().join("data"), &flags);
    let client = ca.client();
    let spec = std::fs::read_to_string(crate::common::fixture("paper-feasible/request.json")).unwrap();
    let send = |request: reqwest::blocking::RequestBuilder, body: String| {
        let response =
            server.authorized(request).header("content-type", "application/json").body(body).send();
        response.unwrap().json::<serde_json::Value>().unwrap()
    };
    let table = send(client.post(server.url("/v1/gain-tables")), spec);
    let put = serde_json::json!({ "table_id": table["id"] }).to_string();
    send(client.put(server.url("/v1/profiles/robot-1")), put);
    let jwks = client.get(server.url("/.well-known/jwks.json")).send().unwrap().text().unwrap();
    let (jwks_file, ca_file, other_file) =
        (dir.path().join("jwks.json"), dir.path().join("ca.pem"), dir.path().join("other.pem"));
    std::fs::write(&jwks_file, jwks).unwrap();
    std::fs::write(&ca_file, &ca.pem).unwrap();
    std::fs::write(&other_file, &Authority::new("other CA").pem).unwrap();
    let run = |ca: &Path| {
        let (jwks, ca) = (jwks_file.to_str().unwrap(), ca.to_str().unwrap());
        let profile = ["--base", &server.base, "--profile", "robot-1", "--jwks", jwks, "--ca-file", ca];
        crate::common::python_client(
            &[&profile[..], &["--v-r", "0.3", "--w-r", "0.1", "--e", "0.01", "0", "0.2"]].concat(),
        )
    };
    let (code, out, stderr) = run(&ca_file);
    assert_eq!(code, 0, "{out} {stderr}");
    assert_eq!((&out["table_id"], out["source"].as_str()), (&table["id"], Some("service")));
    let (code, out, stderr) = run(&other_file);
    assert_eq!(code, 1, "{out} {stderr}");
    let reason = out["reason"].as_str().unwrap_or_default();
    assert!(reason.contains("SSL") || reason.contains("certificate"), "{out}");
}

/// A client that connects to the TLS port and never finishes a handshake is closed within the
/// header read timeout, as a plain-HTTP client that sends no head is.
#[test]
fn a_silent_tls_client_is_closed_within_the_header_read_timeout() {
    use std::io::Read;
    let dir = tempfile::tempdir().unwrap();
    let ca = Authority::new("CA");
    let mut flags = install(dir.path(), &ca.server_pair());
    flags.extend(["--header-read-timeout".into(), "1s".into(), "--idle-timeout".into(), "30s".into()]);
    let server = start_tls(&dir.path().join("data"), &flags);
    let addr = server.addr().to_string();
    let mut silent = std::net::TcpStream::connect(&addr).unwrap();
    // A partial ClientHello record header, then nothing.
    std::io::Write::write_all(&mut silent, &[0x16, 0x03, 0x01]).unwrap();
    silent.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    let started = Instant::now();
    let mut buf = [0u8; 64];
    let read = silent.read(&mut buf);
    let waited = started.elapsed();
    // EOF or a reset: either way closed, and well before the 10 s read timeout would end it.
    assert!(waited < Duration::from_secs(5), "still open after {waited:?} ({read:?})");
    assert!(!matches!(read, Ok(n) if n > 0), "no answer to a handshake never finished: {read:?}");
    assert!(waited >= Duration::from_millis(900), "not before the timeout: {waited:?}");
    assert_eq!(healthz(&ca.client(), &server).unwrap().status(), 200);
}
