//! Runs the real `pdc-gains serve` on an ephemeral port and talks HTTP to it.

use reqwest::blocking::{Client, RequestBuilder, Response};
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::Duration;

/// The address in the service's `listening on ADDR` log line, if `line` is that line.
pub fn listening_address(line: &str) -> Option<String> {
    let rest = line.split("listening on ").nth(1)?;
    Some(rest.chars().take_while(|c| c.is_ascii_digit() || *c == '.' || *c == ':').collect())
}

pub struct Server {
    child: Child,
    pub base: String,
    pub data_dir: PathBuf,
    pub client: Client,
}

impl Server {
    /// Starts the binary and waits for its `listening on ADDR` log line.
    pub fn start(data_dir: &Path, extra: &[&str]) -> Server {
        let mut child = Command::new(env!("CARGO_BIN_EXE_pdc-gains"))
            .args(["serve", "--listen", "127.0.0.1:0", "--data-dir"])
            .arg(data_dir)
            .args(extra)
            .env("NO_COLOR", "1")
            .env("RUST_LOG", "info")
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("the binary starts");
        let stderr = child.stderr.take().unwrap();
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stderr).lines().map_while(Result::ok) {
                if let Some(addr) = listening_address(&line) {
                    let scheme = if line.contains("(https)") { "https" } else { "http" };
                    let _ = tx.send(format!("{scheme}://{addr}"));
                }
            }
        });
        let base = rx.recv_timeout(Duration::from_secs(30)).expect("the server logs its address");
        let client = Client::builder().timeout(Duration::from_secs(120)).build().unwrap();
        Server { child, base, data_dir: data_dir.to_path_buf(), client }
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

    /// The process id (to signal a server shared between threads).
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// SIGKILL: no chance to flush anything.
    pub fn kill9(mut self) {
        self.child.kill().unwrap();
        self.child.wait().unwrap();
    }

    /// SIGHUP: the service reads its token file and TLS pair again.
    pub fn hangup(&self) {
        Command::new("kill").arg("-HUP").arg(self.child.id().to_string()).status().unwrap();
    }

    /// SIGTERM and wait for the graceful exit.
    pub fn stop(mut self) -> std::process::ExitStatus {
        Command::new("kill").arg("-TERM").arg(self.child.id().to_string()).status().unwrap();
        self.child.wait().unwrap()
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
