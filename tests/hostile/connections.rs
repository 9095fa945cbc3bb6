//! Hostile clients: connections. Silent, half-header, slow-header, never-ending-body and idle
//! keep-alive connections once stayed open forever, filled the file descriptor table so that
//! new clients got no answer, and kept SIGTERM from ending the process. Each test here opens such
//! connections to the real binary on 127.0.0.1 and shows that the server closes them on time,
//! keeps answering new clients meanwhile, and exits on time.

use crate::common::fixture;
use crate::common::server::Server;
use std::process::Command;
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;
use tokio::time::{sleep, timeout};

/// Generous bound on anything that should be prompt: the suite shares 2 cores with other tests.
const PROMPT: Duration = Duration::from_secs(1);

/// The real binary on a data directory of its own, with these flags (and optionally this file
/// descriptor limit); the directory lives as long as the returned guard.
fn start(flags: &[&str], fd_limit: Option<u64>) -> (tempfile::TempDir, Server) {
    let data_dir = tempfile::tempdir().unwrap();
    let mut builder = Server::builder(data_dir.path()).args(flags);
    if let Some(limit) = fd_limit {
        builder = builder.fd_limit(limit);
    }
    let server = builder.start();
    (data_dir, server)
}

/// This test process opens more than a thousand sockets: raise its own soft limit.
fn raise_own_fd_limit() {
    let mut rl = libc::rlimit { rlim_cur: 0, rlim_max: 0 };
    // SAFETY: getrlimit writes into the struct, setrlimit reads it.
    unsafe {
        assert_eq!(libc::getrlimit(libc::RLIMIT_NOFILE, &mut rl), 0);
        rl.rlim_cur = rl.rlim_max;
        libc::setrlimit(libc::RLIMIT_NOFILE, &rl);
        assert_eq!(libc::getrlimit(libc::RLIMIT_NOFILE, &mut rl), 0);
    }
    assert!(rl.rlim_cur > 2500, "this test needs more than 2,500 descriptors, has {}", rl.rlim_cur);
}

/// A response as read off the socket.
#[derive(Debug)]
struct Reply {
    status: u16,
    head: String,
    body: String,
}

impl Reply {
    fn header(&self, name: &str) -> Option<&str> {
        self.head.lines().find_map(|l| {
            let (n, v) = l.split_once(':')?;
            n.trim().eq_ignore_ascii_case(name).then(|| v.trim())
        })
    }

    fn problem(&self) -> serde_json::Value {
        assert_eq!(self.header("content-type"), Some("application/problem+json"), "{self:?}");
        let p: serde_json::Value = serde_json::from_str(&self.body).unwrap();
        assert_eq!(p["status"], self.status);
        p
    }
}

/// Reads one response with a `Content-Length` body (what this service sends).
async fn read_reply(stream: &mut TcpStream) -> std::io::Result<Reply> {
    let mut buf = Vec::new();
    let mut chunk = [0u8; 4096];
    let head_end = loop {
        if let Some(i) = buf.windows(4).position(|w| w == b"\r\n\r\n") {
            break i + 4;
        }
        let n = stream.read(&mut chunk).await?;
        if n == 0 {
            return Err(std::io::ErrorKind::UnexpectedEof.into());
        }
        buf.extend_from_slice(&chunk[..n]);
    };
    let head = String::from_utf8_lossy(&buf[..head_end]).into_owned();
    let status = head.split(' ').nth(1).and_then(|s| s.parse().ok()).unwrap_or(0);
    let mut reply = Reply { status, head, body: String::new() };
    let length: usize = reply.header("content-length").and_then(|v| v.parse().ok()).unwrap_or(0);
    while buf.len() < head_end + length {
        let n = stream.read(&mut chunk).await?;
        if n == 0 {
            return Err(std::io::ErrorKind::UnexpectedEof.into());
        }
        buf.extend_from_slice(&chunk[..n]);
    }
    reply.body = String::from_utf8_lossy(&buf[head_end..head_end + length]).into_owned();
    Ok(reply)
}

/// A GET on a new connection; its reply and how long it took (connect included).
async fn timed_get(addr: &str, path: &str) -> (Reply, Duration) {
    let started = Instant::now();
    let reply = timeout(Duration::from_secs(30), async {
        let mut s = TcpStream::connect(addr).await?;
        s.write_all(format!("GET {path} HTTP/1.1\r\nHost: t\r\nConnection: close\r\n\r\n").as_bytes())
            .await?;
        read_reply(&mut s).await
    })
    .await
    .expect("a new GET is answered")
    .expect("the reply reads whole");
    (reply, started.elapsed())
}

/// A connection that sent half a request head, then nothing.
async fn half_head(addr: &str) -> TcpStream {
    let mut s = TcpStream::connect(addr).await.unwrap();
    s.write_all(b"GET /healthz HTTP/1.1\r\nHost: t\r\nX-Unfinished: ").await.unwrap();
    s
}

/// A keep-alive connection that has completed one request.
async fn idle_keep_alive(addr: &str) -> TcpStream {
    let mut s = TcpStream::connect(addr).await.unwrap();
    s.write_all(b"GET /healthz HTTP/1.1\r\nHost: t\r\n\r\n").await.unwrap();
    assert_eq!(read_reply(&mut s).await.unwrap().status, 200);
    s
}

/// A POST whose body never arrives whole: it announces a length and sends a few bytes.
async fn endless_body(addr: &str, token: &str) -> TcpStream {
    endless_body_to(addr, token, "POST", "/v1/gain-tables").await
}

/// [`endless_body`] to any route that takes one.
async fn endless_body_to(addr: &str, token: &str, method: &str, path: &str) -> TcpStream {
    let mut s = TcpStream::connect(addr).await.unwrap();
    let head = format!(
        "{method} {path} HTTP/1.1\r\nHost: t\r\nAuthorization: Bearer {token}\r\n\
         Content-Type: application/json\r\nContent-Length: 100000\r\n\r\n{{\"a\""
    );
    s.write_all(head.as_bytes()).await.unwrap();
    s
}

/// Reads until the server closes (EOF or reset): how long after `since`, or None within `limit`.
async fn closed_after(mut s: TcpStream, since: Instant, limit: Duration) -> Option<Duration> {
    let mut sink = [0u8; 1024];
    let closed = timeout(limit.saturating_sub(since.elapsed()), async {
        loop {
            match s.read(&mut sink).await {
                Ok(0) | Err(_) => break,
                Ok(_) => {}
            }
        }
    })
    .await;
    closed.is_ok().then(|| since.elapsed())
}

/// Watches each connection until the server closes it; the close times, each counted from its
/// own instant.
fn watch_all(streams: Vec<(TcpStream, Instant)>, limit: Duration) -> tokio::task::JoinSet<Option<Duration>> {
    let mut set = tokio::task::JoinSet::new();
    for (s, since) in streams {
        set.spawn(closed_after(s, since, limit));
    }
    set
}

async fn close_times(mut set: tokio::task::JoinSet<Option<Duration>>) -> Vec<Option<Duration>> {
    let mut times = Vec::new();
    while let Some(t) = set.join_next().await {
        times.push(t.unwrap());
    }
    times
}

/// Asserts every connection closed, none before `earliest` and all by `latest`.
fn assert_closed_between(what: &str, times: &[Option<Duration>], earliest: Duration, latest: Duration) {
    let open = times.iter().filter(|t| t.is_none()).count();
    assert_eq!(open, 0, "{open} of {} {what} still open after {latest:?}", times.len());
    let first = times.iter().flatten().min().unwrap();
    let last = times.iter().flatten().max().unwrap();
    assert!(*first >= earliest, "{what}: the first closed after {first:?}, before {earliest:?}");
    assert!(*last <= latest, "{what}: the last closed after {last:?}, past {latest:?}");
}

/// New GETs while the hostile connections are open: each must answer 200 within `bound`.
async fn keep_probing(addr: &str, for_how_long: Duration, bound: Duration) -> usize {
    let started = Instant::now();
    let mut probes = 0;
    while started.elapsed() < for_how_long {
        let (reply, took) = timed_get(addr, "/healthz").await;
        assert_eq!(reply.status, 200);
        assert!(took < bound, "a new GET took {took:?} with the hostile connections open");
        probes += 1;
        sleep(Duration::from_millis(250)).await;
    }
    probes
}

fn feasible_request() -> String {
    std::fs::read_to_string(fixture("paper-feasible/request.json")).unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn unfinished_heads_and_idle_keep_alives_close_by_the_default_idle_timeout_while_new_clients_are_served(
) {
    let _alone = crate::LOADED.lock().await;
    raise_own_fd_limit();
    let (_dir, service) = start(&[], None);
    let addr = service.addr().to_string();
    let mut heads = Vec::new();
    let mut idle = Vec::new();
    for _ in 0..300 {
        heads.push((half_head(&addr).await, Instant::now()));
        idle.push((idle_keep_alive(&addr).await, Instant::now()));
    }
    let heads = watch_all(heads, Duration::from_secs(30));
    let idle = watch_all(idle, Duration::from_secs(30));
    let probes = keep_probing(&addr, Duration::from_secs(3), PROMPT).await;
    assert!(probes >= 5);
    // The default idle timeout is 5 s: nothing closes in the first 4 s, everything by 12 s
    // (well inside the 30 s the issue asks for).
    let (earliest, latest) = (Duration::from_secs(4), Duration::from_secs(12));
    assert_closed_between("unfinished heads", &close_times(heads).await, earliest, latest);
    assert_closed_between("idle keep-alives", &close_times(idle).await, earliest, latest);
    assert_eq!(timed_get(&addr, "/healthz").await.0.status, 200);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_head_sent_one_byte_a_second_is_closed_by_the_default_header_read_timeout() {
    let (_dir, service) = start(&[], None);
    let mut s = TcpStream::connect(service.addr()).await.unwrap();
    let started = Instant::now();
    s.write_all(b"GET /healthz HTTP/1.1\r\nHost: t\r\nX-Slow: ").await.unwrap();
    // Each byte comes well within the idle timeout (5 s): only the header timeout can end it.
    let closed = loop {
        sleep(Duration::from_secs(1)).await;
        if s.write_all(b"a").await.is_err() || started.elapsed() > Duration::from_secs(20) {
            break started.elapsed();
        }
        let mut probe = [0u8; 1];
        // The server sends nothing unless it closes (a 408 first, or EOF, or a reset).
        if timeout(Duration::from_millis(1), s.read(&mut probe)).await.is_ok() {
            break started.elapsed();
        }
    };
    assert!(closed >= Duration::from_secs(9), "closed after {closed:?}, before the 10 s header read timeout");
    assert!(closed <= Duration::from_secs(14), "still open after {closed:?}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_body_that_never_ends_gets_408_within_the_body_read_timeout() {
    let (_dir, service) = start(&["--body-read-timeout", "2s"], None);
    let token = service.token();
    // Announced length, a few bytes, then nothing.
    let mut silent = endless_body(service.addr(), &token).await;
    // Chunked, a byte every 300 ms: a per-read timeout would never fire.
    let mut trickle = TcpStream::connect(service.addr()).await.unwrap();
    let head = format!(
        "POST /v1/gain-tables HTTP/1.1\r\nHost: t\r\nAuthorization: Bearer {token}\r\n\
         Content-Type: application/json\r\nTransfer-Encoding: chunked\r\n\r\n"
    );
    trickle.write_all(head.as_bytes()).await.unwrap();
    let started = Instant::now();
    let (mut reader, mut writer) = trickle.into_split();
    let feeder = tokio::spawn(async move {
        while writer.write_all(b"1\r\n \r\n").await.is_ok() && started.elapsed() < Duration::from_secs(20) {
            sleep(Duration::from_millis(300)).await;
        }
    });
    let silent_reply = timeout(Duration::from_secs(10), read_reply(&mut silent)).await.unwrap().unwrap();
    let mut buf = Vec::new();
    let trickle_reply = timeout(Duration::from_secs(10), async {
        let mut chunk = [0u8; 4096];
        loop {
            let n = reader.read(&mut chunk).await?;
            buf.extend_from_slice(&chunk[..n]);
            if n == 0 || String::from_utf8_lossy(&buf).contains("}") {
                return Ok::<_, std::io::Error>(String::from_utf8_lossy(&buf).into_owned());
            }
        }
    })
    .await
    .unwrap()
    .unwrap();
    let took = started.elapsed();
    feeder.abort();
    assert!(took >= Duration::from_millis(1500), "answered after {took:?}, before the 2 s body timeout");
    assert!(took <= Duration::from_secs(5), "answered after {took:?}");
    assert_eq!(silent_reply.status, 408, "{silent_reply:?}");
    let p = silent_reply.problem();
    assert_eq!(p["type"], "urn:pdc-gains:problem:body-timeout");
    assert!(p["detail"].as_str().unwrap().contains("2 s"), "{p}");
    assert!(trickle_reply.starts_with("HTTP/1.1 408"), "{trickle_reply}");
    // The rest of the body is never read: the connection is closed, not kept alive.
    assert!(closed_after(silent, Instant::now(), Duration::from_secs(5)).await.is_some());
}

/// Every route with a body reads it through one extractor, so each answers a late body 408 (as
/// the OpenAPI document says of each), before its handler looks at anything: the profile named
/// here does not exist, and the answer is still 408, not 404.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_route_that_takes_a_body_answers_a_late_one_408() {
    let (_dir, service) = start(&["--body-read-timeout", "1s"], None);
    let token = service.token();
    let routes = [
        ("POST", "/v1/gain-tables"),
        ("POST", "/v1/certifications"),
        ("POST", "/v1/simulations"),
        ("POST", "/v1/trajectories"),
        ("POST", "/v1/frontiers"),
        ("PUT", "/v1/profiles/nobody-made-this"),
    ];
    let mut waiting = Vec::new();
    for (method, path) in routes {
        waiting.push((method, path, endless_body_to(service.addr(), &token, method, path).await));
    }
    let started = Instant::now();
    for (method, path, mut stream) in waiting {
        let reply = timeout(Duration::from_secs(10), read_reply(&mut stream)).await.unwrap().unwrap();
        assert_eq!(reply.status, 408, "{method} {path}: {reply:?}");
        assert_eq!(reply.problem()["type"], "urn:pdc-gains:problem:body-timeout", "{method} {path}");
    }
    assert!(started.elapsed() <= Duration::from_secs(6), "answered after {:?}", started.elapsed());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigterm_closes_idle_connections_at_once_lets_an_in_flight_synthesis_finish_and_exits() {
    raise_own_fd_limit();
    let (_dir, mut service) = start(&[], None);
    let addr = service.addr().to_string();
    let mut hostile = Vec::new();
    for _ in 0..100 {
        hostile.push(half_head(&addr).await);
        hostile.push(idle_keep_alive(&addr).await);
    }
    // A synthesis whose body is half sent when the signal comes, and completed after it.
    let body = feasible_request();
    let (first, second) = body.as_bytes().split_at(body.len() / 2);
    let mut post = TcpStream::connect(&addr).await.unwrap();
    let head = format!(
        "POST /v1/gain-tables HTTP/1.1\r\nHost: t\r\nAuthorization: Bearer {}\r\n\
         Content-Type: application/json\r\nContent-Length: {}\r\n\r\n",
        service.token(),
        body.len()
    );
    post.write_all(head.as_bytes()).await.unwrap();
    post.write_all(first).await.unwrap();
    sleep(Duration::from_millis(300)).await;
    let signalled = Instant::now();
    service.terminate();
    let closing = watch_all(hostile.into_iter().map(|s| (s, signalled)).collect(), Duration::from_secs(10));
    assert_closed_between("idle connections", &close_times(closing).await, Duration::ZERO, PROMPT * 2);
    assert!(TcpStream::connect(&addr).await.is_err(), "no new connection after the signal");
    post.write_all(second).await.unwrap();
    let reply = timeout(Duration::from_secs(30), read_reply(&mut post)).await.unwrap().unwrap();
    assert_eq!(reply.status, 201, "the in-flight synthesis finished and was stored: {reply:?}");
    let status = service.exited_within(Duration::from_secs(30)).await.expect("exits within 30 s of SIGTERM");
    assert!(status.success(), "{status:?}");
    assert!(signalled.elapsed() < Duration::from_secs(30));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_shutdown_timeout_ends_the_process_whatever_clients_do() {
    let (_dir, mut service) = start(&["--shutdown-timeout", "3s"], None);
    let addr = service.addr().to_string();
    let token = service.token();
    // Held in flight by a body that never ends (the body timeout, 30 s, is longer).
    let _endless = endless_body(&addr, &token).await;
    let _head = half_head(&addr).await;
    let _idle = idle_keep_alive(&addr).await;
    sleep(Duration::from_millis(200)).await;
    let signalled = Instant::now();
    service.terminate();
    let status = service.exited_within(Duration::from_secs(15)).await.expect("exits despite its clients");
    let took = signalled.elapsed();
    assert!(status.success(), "{status:?}");
    assert!(
        took >= Duration::from_millis(2500),
        "exited after {took:?}: the in-flight request was not waited for"
    );
    assert!(took <= Duration::from_secs(8), "exited after {took:?}, the shutdown timeout is 3 s");
    assert!(service.logged("shutdown timeout reached").is_some());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn with_1024_descriptors_1100_idle_connections_do_not_stop_a_new_client() {
    let _alone = crate::LOADED.lock().await;
    raise_own_fd_limit();
    // Long timeouts: only the connection cap may close them.
    let flags = ["--idle-timeout", "120s", "--header-read-timeout", "120s"];
    let (_dir, service) = start(&flags, Some(1024));
    let limit = service.logged("file descriptor limit").expect("the limit is logged");
    assert!(limit.contains("soft=1024"), "{limit}");
    let addr = service.addr().to_string();
    let mut sockets = Vec::new();
    for i in 0..1100 {
        let mut s = TcpStream::connect(&addr).await.unwrap();
        if i % 2 == 0 {
            let _ = s.write_all(b"GET /healthz HTTP/1.1\r\nHost: t\r\n\r\n").await;
        }
        sockets.push(s);
    }
    for _ in 0..5 {
        let (reply, took) = timed_get(&addr, "/healthz").await;
        assert_eq!(reply.status, 200);
        assert!(took < Duration::from_secs(2), "a new GET took {took:?} past 1,100 idle connections");
    }
    let (metrics, _) = timed_get(&addr, "/metrics").await;
    let evicted = metric(&metrics.body, "pdc_http_connections_evicted_total");
    assert!(evicted >= f64::from(1100 - 896), "evicted {evicted}: the cap is 1024 less 128 reserved");
    assert!(metric(&metrics.body, "pdc_http_connections_open") <= 896.0 + 1.0);
    assert!(service.logged("accept error").is_none(), "the cap kept the server off EMFILE");
}

fn metric(text: &str, name: &str) -> f64 {
    text.lines()
        .find_map(|l| l.strip_prefix(name)?.strip_prefix(' ')?.parse().ok())
        .unwrap_or_else(|| panic!("{name} in {text}"))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn at_the_cap_idle_connections_make_room_and_busy_ones_get_an_immediate_503() {
    let flags = ["--max-connections", "8", "--idle-timeout", "60s", "--header-read-timeout", "60s"];
    let (_dir, service) = start(&flags, None);
    let addr = service.addr().to_string();
    let mut idle = Vec::new();
    for _ in 0..8 {
        idle.push(idle_keep_alive(&addr).await);
    }
    let (reply, took) = timed_get(&addr, "/healthz").await;
    assert_eq!(reply.status, 200, "an idle connection made room");
    assert!(took < PROMPT, "{took:?}");
    // Eight requests in flight: nothing can make room.
    let token = service.token();
    let mut busy = Vec::new();
    for _ in 0..8 {
        busy.push(endless_body(&addr, &token).await);
    }
    sleep(Duration::from_millis(300)).await;
    let (reply, took) = timed_get(&addr, "/healthz").await;
    assert!(took < PROMPT, "the refusal came after {took:?}");
    assert_eq!(reply.status, 503, "{reply:?}");
    assert_eq!(reply.header("retry-after"), Some("1"));
    assert_eq!(reply.problem()["type"], "urn:pdc-gains:problem:too-many-connections");
    drop(busy);
    // The clients gone, their connections close and new clients are served again.
    let started = Instant::now();
    let metrics = loop {
        let (reply, _) = timed_get(&addr, "/metrics").await;
        if reply.status == 200 || started.elapsed() > Duration::from_secs(10) {
            break reply;
        }
        sleep(Duration::from_millis(100)).await;
    };
    assert_eq!(metrics.status, 200);
    assert!(metric(&metrics.body, "pdc_http_connections_refused_total") >= 1.0);
    assert!(metric(&metrics.body, "pdc_http_connections_evicted_total") >= 8.0);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_oversized_head_is_431_and_keep_alive_still_serves_several_requests() {
    let (_dir, service) = start(&[], None);
    let mut s = TcpStream::connect(service.addr()).await.unwrap();
    let big = format!("GET /healthz HTTP/1.1\r\nHost: t\r\nX-Big: {}\r\n\r\n", "a".repeat(20 * 1024));
    let _ = s.write_all(big.as_bytes()).await;
    let reply = timeout(Duration::from_secs(5), read_reply(&mut s)).await.unwrap().unwrap();
    assert_eq!(reply.status, 431);
    // One connection, three requests, each answered.
    let mut s = TcpStream::connect(service.addr()).await.unwrap();
    for path in ["/healthz", "/readyz", "/healthz"] {
        s.write_all(format!("GET {path} HTTP/1.1\r\nHost: t\r\n\r\n").as_bytes()).await.unwrap();
        let reply = timeout(Duration::from_secs(5), read_reply(&mut s)).await.unwrap().unwrap();
        assert_eq!(reply.status, 200, "{path} on a kept-alive connection");
    }
}

#[test]
fn the_connection_flags_show_their_defaults() {
    let out = Command::new(env!("CARGO_BIN_EXE_pdc-gains")).args(["serve", "--help"]).output().unwrap();
    let help = String::from_utf8_lossy(&out.stdout);
    for (flag, default) in [
        ("--header-read-timeout", "10s"),
        ("--body-read-timeout", "30s"),
        ("--idle-timeout", "5s"),
        ("--max-connections", "1024"),
        ("--shutdown-timeout", "20s"),
    ] {
        let at = help.find(flag).unwrap_or_else(|| panic!("{flag} in {help}"));
        let rest = &help[at..];
        let shown = rest.find(&format!("[default: {default}]")).unwrap_or(usize::MAX);
        let next_flag = rest[2..].find("\n  -").map_or(usize::MAX, |i| i + 2);
        assert!(shown < next_flag, "{flag} shows [default: {default}] in {help}");
    }
    let bad = Command::new(env!("CARGO_BIN_EXE_pdc-gains"))
        .args(["serve", "--idle-timeout", "0s"])
        .output()
        .unwrap();
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("--idle-timeout"));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_request_still_in_flight_at_the_shutdown_timeout_gets_a_503_not_a_torn_connection() {
    let (_dir, mut service) = start(&["--shutdown-timeout", "2s"], None);
    // In flight until the deadline: a body that never ends (the body timeout, 30 s, is longer).
    let mut endless = endless_body(service.addr(), &service.token()).await;
    sleep(Duration::from_millis(200)).await;
    let signalled = Instant::now();
    service.terminate();
    let reply = timeout(Duration::from_secs(10), read_reply(&mut endless))
        .await
        .expect("an answer within 10 s of SIGTERM")
        .expect("a whole response, not a torn connection");
    let took = signalled.elapsed();
    assert_eq!(reply.status, 503, "{reply:?}");
    assert_eq!(reply.problem()["type"], "urn:pdc-gains:problem:shutting-down");
    assert_eq!(reply.header("retry-after"), Some("5"), "{reply:?}");
    assert!(took >= Duration::from_millis(1500), "answered after {took:?}, before the 2 s shutdown timeout");
    assert!(closed_after(endless, Instant::now(), Duration::from_secs(5)).await.is_some(), "then closed");
    let status = service.exited_within(Duration::from_secs(10)).await.expect("exits after the 503");
    assert!(status.success(), "{status:?}");
}

/// A self-signed certificate for 127.0.0.1 (rcgen) in `dir`: the `serve` flags that name it,
/// and a client configuration that trusts exactly it.
fn tls_pair(dir: &std::path::Path) -> (Vec<String>, Arc<rustls::ClientConfig>) {
    use std::os::unix::fs::PermissionsExt;
    let made = rcgen::generate_simple_self_signed(vec!["127.0.0.1".to_string()]).unwrap();
    let (cert, key) = (dir.join("tls.crt"), dir.join("tls.key"));
    std::fs::write(&cert, made.cert.pem()).unwrap();
    std::fs::write(&key, made.signing_key.serialize_pem()).unwrap();
    std::fs::set_permissions(&key, std::fs::Permissions::from_mode(0o600)).unwrap();
    let client = pdc_gains::tls::pinned_client_config(&cert).unwrap();
    let flags = ["--tls-cert", cert.to_str().unwrap(), "--tls-key", key.to_str().unwrap()];
    (flags.map(String::from).to_vec(), client)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_silent_tls_connection_closes_at_the_idle_timeout_like_a_plain_one() {
    let files = tempfile::tempdir().unwrap();
    let (flags, _) = tls_pair(files.path());
    let flags: Vec<&str> = flags.iter().map(String::as_str).collect();
    // The defaults: idle timeout 5 s, header read timeout 10 s.
    let (_dir, service) = start(&flags, None);
    let mut silent = Vec::new();
    for _ in 0..3 {
        silent.push((TcpStream::connect(service.addr()).await.unwrap(), Instant::now()));
    }
    // And one that sent half a ClientHello's record header, then nothing.
    let mut half = TcpStream::connect(service.addr()).await.unwrap();
    half.write_all(&[0x16, 0x03, 0x01]).await.unwrap();
    silent.push((half, Instant::now()));
    let times = close_times(watch_all(silent, Duration::from_secs(15))).await;
    assert_closed_between("silent TLS connections", &times, Duration::from_secs(4), Duration::from_secs(8));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_tls_handshake_counts_toward_the_head_budget_from_the_accept() {
    let files = tempfile::tempdir().unwrap();
    let (flags, client) = tls_pair(files.path());
    let mut flags: Vec<&str> = flags.iter().map(String::as_str).collect();
    // A long idle timeout: only the head budget (4 s) may close it.
    flags.extend(["--header-read-timeout", "4s", "--idle-timeout", "60s"]);
    let (_dir, service) = start(&flags, None);
    let tcp = TcpStream::connect(service.addr()).await.unwrap();
    let accepted = Instant::now();
    sleep(Duration::from_secs(3)).await;
    let name = rustls::pki_types::ServerName::IpAddress(std::net::Ipv4Addr::LOCALHOST.into());
    let secured =
        timeout(Duration::from_secs(5), tokio_rustls::TlsConnector::from(client).connect(name, tcp))
            .await
            .expect("the handshake completes")
            .expect("the handshake succeeds");
    let handshake_done = accepted.elapsed();
    let (mut reader, mut writer) = tokio::io::split(secured);
    writer.write_all(b"GET /healthz HTTP/1.1\r\nHost: t\r\nX-Slow: ").await.unwrap();
    // A byte every 300 ms: never idle, never a whole head.
    let closed = loop {
        if writer.write_all(b"a").await.is_err() || writer.flush().await.is_err() {
            break accepted.elapsed();
        }
        let mut probe = [0u8; 64];
        if timeout(Duration::from_millis(300), reader.read(&mut probe)).await.is_ok() {
            break accepted.elapsed();
        }
        if accepted.elapsed() > Duration::from_secs(15) {
            panic!("still open 15 s after the accept (handshake done after {handshake_done:?})");
        }
    };
    assert!(closed >= Duration::from_millis(3500), "closed after {closed:?}, before the 4 s budget");
    assert!(
        closed <= Duration::from_millis(5500),
        "closed {closed:?} after the accept, the handshake done after {handshake_done:?}: the head \
         budget is 4 s from the accept, handshake included"
    );
}

/// A signal sent the moment `listening on` is logged finds its handler: the service registers
/// SIGTERM, SIGINT and SIGHUP before it says it listens. Before, it registered them after, and
/// a SIGTERM sent at once (by the thread that reads the line) killed the process by its default
/// action at the first try.
#[test]
fn signals_sent_the_moment_the_service_listens_are_handled() {
    const TRIES: usize = 12;
    let bound = Duration::from_secs(10);
    for signal in [libc::SIGTERM, libc::SIGINT] {
        for _ in 0..TRIES {
            let dir = tempfile::tempdir().unwrap();
            let mut server = Server::builder(dir.path()).signal_when_listening(signal).start();
            let status = server.wait_for_exit(bound).unwrap_or_else(|| panic!("no exit within {bound:?}"));
            assert!(status.success(), "signal {signal} at once: {status:?}\n{}", server.log());
            assert!(server.logged("shutting down").is_some(), "{}", server.log());
        }
    }
    for _ in 0..TRIES {
        let dir = tempfile::tempdir().unwrap();
        let mut server = Server::builder(dir.path()).signal_when_listening(libc::SIGHUP).start();
        assert!(server.wait_for_log("SIGHUP", bound).is_some(), "SIGHUP at once: {}", server.log());
        assert!(server.wait_for_exit(Duration::ZERO).is_none(), "SIGHUP at once ended the process");
        assert!(server.stop().success());
    }
}
