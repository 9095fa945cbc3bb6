//! Runs the real `pdc-gains serve` on an ephemeral port and talks HTTP to it: the one way the
//! tests start the binary as a service.
//!
//! [`Server::start`] is the usual start; [`Server::builder`] configures one (flags, environment,
//! a file descriptor limit, another binary or user) and then starts it expecting it to listen
//! ([`Builder::start`]), to be refused ([`Builder::start_expecting_failure`]), or either
//! ([`Builder::try_start`]). Every start is bounded. The service's standard error (and its
//! standard output, when asked) is kept whole while it runs: [`Server::log`], [`Server::logged`],
//! [`Server::wait_for_log`].

use reqwest::blocking::{Client, RequestBuilder, Response};
use std::ffi::{OsStr, OsString};
use std::io::{BufRead, BufReader, Read};
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::{mpsc, Arc, Mutex};
use std::time::{Duration, Instant};

/// How long a start may take to listen or to exit, unless [`Builder::within`] says otherwise.
pub const START_BOUND: Duration = Duration::from_secs(30);

/// How long [`Server::stop`] waits for the exit: the shutdown timeout (20 s by default) and then
/// some.
pub const STOP_BOUND: Duration = Duration::from_secs(60);

/// The address in the service's `listening on ADDR` log line, if `line` is that line.
pub fn listening_address(line: &str) -> Option<String> {
    let rest = line.split("listening on ").nth(1)?;
    Some(rest.chars().take_while(|c| c.is_ascii_digit() || *c == '.' || *c == ':').collect())
}

/// Everything the service has written to its captured outputs so far, as bytes.
type Log = Arc<Mutex<Vec<u8>>>;

/// A `pdc-gains serve` start being configured; see [`Server::builder`].
#[must_use]
pub struct Builder {
    program: PathBuf,
    data_dir: PathBuf,
    listen: String,
    args: Vec<OsString>,
    /// Applied in order after the defaults: `Some` sets, `None` removes.
    env: Vec<(OsString, Option<OsString>)>,
    fd_limit: Option<u64>,
    log_stdout: bool,
    user: Option<(u32, u32)>,
    current_dir: Option<PathBuf>,
    bound: Duration,
    signal_when_listening: Option<libc::c_int>,
}

/// A start that exited by itself before it listened.
#[derive(Debug)]
pub struct Exited {
    pub status: ExitStatus,
    /// Its standard error (and standard output, with [`Builder::log_stdout`]), whole.
    pub log: String,
    /// From the spawn to the exit.
    pub after: Duration,
}

/// The running service; killed (SIGKILL) and waited for when dropped.
pub struct Server {
    child: Child,
    /// `http://ADDR` or `https://ADDR`, as logged.
    pub base: String,
    pub data_dir: PathBuf,
    pub client: Client,
    log: Log,
    /// The log's length at the end of the `listening on` line.
    listening_at: usize,
}

impl Builder {
    /// Arguments after `serve --listen 127.0.0.1:0 --data-dir DATA_DIR`.
    pub fn args<I, S>(mut self, args: I) -> Self
    where
        I: IntoIterator<Item = S>,
        S: AsRef<OsStr>,
    {
        self.args.extend(args.into_iter().map(|a| a.as_ref().to_os_string()));
        self
    }

    pub fn arg(self, arg: impl AsRef<OsStr>) -> Self {
        self.args([arg])
    }

    /// `--listen ADDR` instead of `127.0.0.1:0`.
    pub fn listen(mut self, addr: &str) -> Self {
        self.listen = addr.to_string();
        self
    }

    /// Sets a variable (the defaults are `NO_COLOR=1` and `RUST_LOG=info`).
    pub fn env(mut self, key: impl AsRef<OsStr>, value: impl AsRef<OsStr>) -> Self {
        self.env.push((key.as_ref().to_os_string(), Some(value.as_ref().to_os_string())));
        self
    }

    /// Removes a variable, a default one included.
    pub fn without_env(mut self, key: impl AsRef<OsStr>) -> Self {
        self.env.push((key.as_ref().to_os_string(), None));
        self
    }

    /// Sets both the soft and the hard `RLIMIT_NOFILE` of the service, as `ulimit -n` would.
    pub fn fd_limit(mut self, limit: u64) -> Self {
        self.fd_limit = Some(limit);
        self
    }

    /// Pipes standard output too (else it goes to /dev/null) and keeps its bytes in the log.
    pub fn log_stdout(mut self) -> Self {
        self.log_stdout = true;
        self
    }

    /// Runs this binary instead of cargo's `pdc-gains`.
    pub fn program(mut self, path: &Path) -> Self {
        self.program = path.to_path_buf();
        self
    }

    /// Runs the service as this user and group (the tests' process must be root).
    pub fn run_as(mut self, uid: u32, gid: u32) -> Self {
        self.user = Some((uid, gid));
        self
    }

    pub fn current_dir(mut self, dir: &Path) -> Self {
        self.current_dir = Some(dir.to_path_buf());
        self
    }

    /// How long the start may take to listen or to exit ([`START_BOUND`] unless set).
    pub fn within(mut self, bound: Duration) -> Self {
        self.bound = bound;
        self
    }

    /// Sends `signal` the instant the `listening on` line is read, from the thread reading the
    /// log, before the start returns: as a supervisor that stops a service the moment it is up.
    pub fn signal_when_listening(mut self, signal: libc::c_int) -> Self {
        self.signal_when_listening = Some(signal);
        self
    }

    fn command(&self) -> Command {
        let mut command = Command::new(&self.program);
        command
            .args(["serve", "--listen", &self.listen, "--data-dir"])
            .arg(&self.data_dir)
            .args(&self.args)
            .env("NO_COLOR", "1")
            .env("RUST_LOG", "info")
            .stdin(Stdio::null())
            .stdout(if self.log_stdout { Stdio::piped() } else { Stdio::null() })
            .stderr(Stdio::piped());
        for (key, value) in &self.env {
            match value {
                Some(value) => command.env(key, value),
                None => command.env_remove(key),
            };
        }
        if let Some((uid, gid)) = self.user {
            command.uid(uid).gid(gid);
        }
        if let Some(dir) = &self.current_dir {
            command.current_dir(dir);
        }
        if let Some(limit) = self.fd_limit {
            // SAFETY: setrlimit is async-signal-safe, and the closure touches nothing else.
            unsafe {
                command.pre_exec(move || {
                    let rl = libc::rlimit { rlim_cur: limit, rlim_max: limit };
                    if libc::setrlimit(libc::RLIMIT_NOFILE, &rl) == 0 {
                        Ok(())
                    } else {
                        Err(std::io::Error::last_os_error())
                    }
                });
            }
        }
        command
    }

    /// Starts the service and waits (bounded) until it listens or exits by itself. Panics when
    /// it does neither within the bound.
    pub fn try_start(self) -> Result<Server, Exited> {
        let began = Instant::now();
        let mut child = self.command().spawn().expect("the binary starts");
        let log: Log = Arc::default();
        if let Some(stdout) = child.stdout.take() {
            let log = Arc::clone(&log);
            std::thread::spawn(move || keep_bytes(stdout, &log));
        }
        // `(base, log length)` once the `listening on` line is kept; disconnected at EOF.
        let (tx, listening) = mpsc::channel();
        let stderr = child.stderr.take().unwrap();
        let lines = Arc::clone(&log);
        let (pid, signal_when_listening) = (child.id(), self.signal_when_listening);
        std::thread::spawn(move || {
            for line in BufReader::new(stderr).split(b'\n').map_while(Result::ok) {
                let text = String::from_utf8_lossy(&line).into_owned();
                let mut all = lines.lock().unwrap();
                all.extend_from_slice(&line);
                all.push(b'\n');
                let at = all.len();
                drop(all);
                if let Some(addr) = listening_address(&text) {
                    if let Some(signal) = signal_when_listening {
                        let pid = libc::pid_t::try_from(pid).unwrap();
                        // SAFETY: kill has no memory-safety preconditions; the pid is still the
                        // child's: nothing reaps it before the start has this line's message.
                        unsafe { libc::kill(pid, signal) };
                    }
                    let scheme = if text.contains("(https)") { "https" } else { "http" };
                    let _ = tx.send((format!("{scheme}://{addr}"), at));
                }
            }
        });
        let deadline = began + self.bound;
        let text = |log: &Log| String::from_utf8_lossy(&log.lock().unwrap()).into_owned();
        match listening.recv_timeout(deadline.saturating_duration_since(Instant::now())) {
            Ok((base, listening_at)) => {
                // Built on a thread of its own: a blocking client may not be built inside an
                // async runtime (the tokio tests start servers too).
                let client = std::thread::spawn(|| {
                    Client::builder().timeout(Duration::from_secs(120)).build().unwrap()
                });
                let client = client.join().unwrap();
                Ok(Server { child, base, data_dir: self.data_dir, client, log, listening_at })
            }
            // Standard error closed: the process is exiting.
            Err(mpsc::RecvTimeoutError::Disconnected) => loop {
                if let Some(status) = child.try_wait().unwrap() {
                    return Err(Exited { status, log: text(&log), after: began.elapsed() });
                }
                if Instant::now() > deadline {
                    let _ = child.kill();
                    let _ = child.wait();
                    panic!(
                        "the service closed its stderr but did not exit within {:?}:\n{}",
                        self.bound,
                        text(&log)
                    );
                }
                std::thread::sleep(Duration::from_millis(20));
            },
            Err(mpsc::RecvTimeoutError::Timeout) => {
                let _ = child.kill();
                let _ = child.wait();
                panic!("the service neither listened nor exited within {:?}:\n{}", self.bound, text(&log));
            }
        }
    }

    /// Starts the service and waits (bounded) for its `listening on ADDR` log line.
    pub fn start(self) -> Server {
        match self.try_start() {
            Ok(server) => server,
            Err(Exited { status, log, .. }) => {
                panic!("the service exited ({status}) instead of listening:\n{log}")
            }
        }
    }

    /// Starts the service expecting it to exit by itself (bounded) without listening: a refused
    /// start. Panics when it listens.
    pub fn start_expecting_failure(self) -> Exited {
        match self.try_start() {
            Ok(server) => panic!("the start should have been refused:\n{}", server.log()),
            Err(exited) => exited,
        }
    }
}

fn keep_bytes(mut from: impl Read, into: &Mutex<Vec<u8>>) {
    let mut chunk = [0u8; 4096];
    while let Ok(n) = from.read(&mut chunk) {
        if n == 0 {
            break;
        }
        into.lock().unwrap().extend_from_slice(&chunk[..n]);
    }
}

impl Server {
    /// `pdc-gains serve --listen 127.0.0.1:0 --data-dir DATA_DIR`, configured before it starts.
    pub fn builder(data_dir: &Path) -> Builder {
        Builder {
            program: PathBuf::from(env!("CARGO_BIN_EXE_pdc-gains")),
            data_dir: data_dir.to_path_buf(),
            listen: "127.0.0.1:0".to_string(),
            args: Vec::new(),
            env: Vec::new(),
            fd_limit: None,
            log_stdout: false,
            user: None,
            current_dir: None,
            bound: START_BOUND,
            signal_when_listening: None,
        }
    }

    /// Starts the binary with these extra flags and waits for its `listening on ADDR` log line.
    pub fn start(data_dir: &Path, extra: &[&str]) -> Server {
        Self::builder(data_dir).args(extra).start()
    }

    /// `ADDR` of [`Self::base`]: host and port.
    pub fn addr(&self) -> &str {
        self.base.split_once("://").map_or(&self.base, |(_, addr)| addr)
    }

    pub fn token(&self) -> String {
        std::fs::read_to_string(self.data_dir.join("api-token")).unwrap().trim().to_string()
    }

    pub fn url(&self, path: &str) -> String {
        format!("{}{path}", self.base)
    }

    pub fn get(&self, path: &str) -> Response {
        self.client.get(self.url(path)).send().unwrap()
    }

    /// An authorized JSON request.
    pub fn send_json(&self, method: reqwest::Method, path: &str, body: &str) -> Response {
        self.authorized(self.client.request(method, self.url(path)))
            .header("content-type", "application/json")
            .body(body.to_string())
            .send()
            .unwrap()
    }

    pub fn post(&self, path: &str, body: &str) -> Response {
        self.send_json(reqwest::Method::POST, path, body)
    }

    pub fn authorized(&self, request: RequestBuilder) -> RequestBuilder {
        request.bearer_auth(self.token())
    }

    /// Everything logged so far (standard error; standard output too with
    /// [`Builder::log_stdout`]).
    pub fn log(&self) -> String {
        String::from_utf8_lossy(&self.log.lock().unwrap()).into_owned()
    }

    /// How many bytes have been logged so far.
    pub fn log_bytes(&self) -> usize {
        self.log.lock().unwrap().len()
    }

    /// What was logged up to and including the `listening on` line.
    pub fn startup_log(&self) -> String {
        String::from_utf8_lossy(&self.log.lock().unwrap()[..self.listening_at]).into_owned()
    }

    /// The first line logged so far that contains `needle`.
    pub fn logged(&self, needle: &str) -> Option<String> {
        self.log().lines().find(|l| l.contains(needle)).map(str::to_string)
    }

    /// The first line logged after the `listening on` line that contains `needle`, waiting for
    /// it at most `within`.
    pub fn wait_for_log(&self, needle: &str, within: Duration) -> Option<String> {
        let deadline = Instant::now() + within;
        loop {
            let after = String::from_utf8_lossy(&self.log.lock().unwrap()[self.listening_at..]).into_owned();
            if let Some(line) = after.lines().find(|l| l.contains(needle)) {
                return Some(line.to_string());
            }
            if Instant::now() > deadline {
                return None;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// The process id (to signal a server shared between threads).
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Sends `signal` (`libc::SIGTERM`, ...) to the service.
    pub fn signal(&self, signal: libc::c_int) {
        let pid = libc::pid_t::try_from(self.child.id()).unwrap();
        // SAFETY: kill has no memory-safety preconditions; the pid is our child's, not yet waited.
        assert_eq!(unsafe { libc::kill(pid, signal) }, 0, "kill -{signal} {pid}");
    }

    /// SIGKILL: no chance to flush anything.
    pub fn kill9(mut self) {
        self.child.kill().unwrap();
        self.child.wait().unwrap();
    }

    /// SIGHUP: the service reads its token file and TLS pair again.
    pub fn hangup(&self) {
        self.signal(libc::SIGHUP);
    }

    /// SIGTERM, without waiting (see [`Self::wait_for_exit`], [`Self::exited_within`]).
    pub fn terminate(&self) {
        self.signal(libc::SIGTERM);
    }

    /// SIGTERM and wait (at most [`STOP_BOUND`]) for the graceful exit.
    pub fn stop(mut self) -> ExitStatus {
        self.signal(libc::SIGTERM);
        let exited = self.wait_for_exit(STOP_BOUND);
        exited.unwrap_or_else(|| panic!("no exit within {STOP_BOUND:?} of SIGTERM:\n{}", self.log()))
    }

    /// Waits at most `within` for the process to exit.
    pub fn wait_for_exit(&mut self, within: Duration) -> Option<ExitStatus> {
        let started = Instant::now();
        loop {
            if let Some(status) = self.child.try_wait().unwrap() {
                return Some(status);
            }
            if started.elapsed() >= within {
                return None;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// [`Self::wait_for_exit`] for async tests: polls without blocking the runtime's thread.
    pub async fn exited_within(&mut self, within: Duration) -> Option<ExitStatus> {
        let started = Instant::now();
        while started.elapsed() < within {
            if let Some(status) = self.child.try_wait().unwrap() {
                return Some(status);
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        None
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Asserts an RFC 9457 problem with this status, returning its body.
pub fn problem(response: Response, status: u16) -> serde_json::Value {
    assert_eq!(response.status().as_u16(), status, "status");
    let ct = response.headers()["content-type"].to_str().unwrap().to_string();
    assert_eq!(ct, "application/problem+json");
    let body: serde_json::Value = response.json().unwrap();
    assert_eq!(body["status"], status);
    for key in ["type", "title", "detail"] {
        assert!(body[key].is_string(), "{key} in {body}");
    }
    body
}
