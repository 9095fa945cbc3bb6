//! A throwaway PostgreSQL for the tests: Debian's `postgresql` package (installed when missing,
//! within a bounded time), `initdb` and `pg_ctl` on a temporary directory as the `postgres` user
//! (initdb refuses root), listening on 127.0.0.1 at a free port and a socket in that directory
//! only, stopped on drop.
//!
//! When PostgreSQL cannot be installed or started, the tests fail under CI (`CI` set) and are a
//! named skip elsewhere: the one tool policy of `tools.rs`.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

pub struct Postgres {
    dir: tempfile::TempDir,
    bin: PathBuf,
    pub port: u16,
    /// Run the server's tools as `postgres` (we are root).
    as_postgres: bool,
}

/// The tool policy of `tools.rs`, which this file includes itself: tests/store includes this
/// file alone (tests/replicas has `common::tools` too: a second copy of a few functions).
#[path = "tools.rs"]
#[allow(clippy::duplicate_mod)]
mod tools;

/// Fails the test under CI, else says why it is skipped (the one tool policy, `tools.rs`).
fn unavailable(reason: &str) -> Option<Postgres> {
    tools::unavailable("PostgreSQL", "this test", reason);
    None
}

/// The newest `/usr/lib/postgresql/N/bin` holding `pg_ctl`.
fn find_bin() -> Option<PathBuf> {
    let mut found: Vec<(u32, PathBuf)> = std::fs::read_dir("/usr/lib/postgresql")
        .ok()?
        .flatten()
        .filter_map(|e| {
            let version = e.file_name().to_string_lossy().parse::<u32>().ok()?;
            let bin = e.path().join("bin");
            bin.join("pg_ctl").is_file().then_some((version, bin))
        })
        .collect();
    found.sort();
    found.pop().map(|(_, bin)| bin)
}

fn is_root() -> bool {
    // SAFETY: geteuid has no preconditions.
    unsafe { libc::geteuid() == 0 }
}

/// Runs a command with a deadline, returning whether it succeeded and what it printed.
fn run_bounded(command: &mut Command, limit: Duration) -> (bool, String) {
    let out = tempfile::NamedTempFile::new().expect("a temporary file");
    let mut child = match command
        .stdin(Stdio::null())
        .stdout(out.reopen().unwrap())
        .stderr(out.reopen().unwrap())
        .spawn()
    {
        Ok(c) => c,
        Err(e) => return (false, format!("cannot run {command:?}: {e}")),
    };
    let deadline = Instant::now() + limit;
    let status = loop {
        if let Some(status) = child.try_wait().unwrap() {
            break Some(status);
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            let _ = child.wait();
            break None;
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    let text = std::fs::read_to_string(out.path()).unwrap_or_default();
    match status {
        Some(s) => (s.success(), text),
        None => (false, format!("{command:?} did not finish within {limit:?}\n{text}")),
    }
}

/// Installs Debian's `postgresql` (once per test binary) unless it is there.
fn installed_bin() -> Result<PathBuf, String> {
    static BIN: OnceLock<Result<PathBuf, String>> = OnceLock::new();
    BIN.get_or_init(|| {
        if let Some(bin) = find_bin() {
            return Ok(bin);
        }
        if !is_root() {
            return Err("is not installed (apt-get install postgresql)".into());
        }
        // No `main` cluster listening on 5432: the tests make their own.
        let conf = Path::new("/etc/postgresql-common/createcluster.conf");
        if !conf.exists() {
            let _ = std::fs::create_dir_all(conf.parent().unwrap());
            let _ = std::fs::write(conf, "create_main_cluster = false\n");
        }
        let apt = |args: &[&str]| {
            run_bounded(
                Command::new("apt-get").args(args).env("DEBIAN_FRONTEND", "noninteractive"),
                Duration::from_secs(600),
            )
        };
        eprintln!("installing Debian's postgresql package for the tests (bounded to 20 minutes)");
        let (mut ok, mut log) = apt(&["install", "-y", "-q", "postgresql"]);
        if !ok {
            let _ = apt(&["update", "-q"]);
            (ok, log) = apt(&["install", "-y", "-q", "postgresql"]);
        }
        match find_bin() {
            Some(bin) if ok => Ok(bin),
            _ => Err(format!("could not be installed:\n{log}")),
        }
    })
    .clone()
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

impl Postgres {
    /// A fresh server, or `None` (skipped locally; under CI this panics instead).
    pub fn start() -> Option<Postgres> {
        let bin = match installed_bin() {
            Ok(bin) => bin,
            Err(reason) => return unavailable(&reason),
        };
        let as_postgres = is_root();
        let dir = tempfile::Builder::new().prefix("pdc-gains-pg").tempdir().unwrap();
        if as_postgres {
            let (ok, log) = run_bounded(
                Command::new("chown").args(["-R", "postgres:postgres"]).arg(dir.path()),
                Duration::from_secs(10),
            );
            if !ok {
                return unavailable(&format!("its directory could not be given to the postgres user: {log}"));
            }
        }
        let mut pg = Postgres { dir, bin, port: 0, as_postgres };
        let (ok, log) = pg.tool(
            "initdb",
            &["-D", &pg.data(), "-U", "postgres", "-A", "trust", "-E", "UTF8", "--locale=C"],
            Duration::from_secs(120),
        );
        if !ok {
            return unavailable(&format!("initdb failed:\n{log}"));
        }
        // A free port may be taken between the probe and the bind: a few tries.
        let mut last = String::new();
        for _ in 0..3 {
            pg.port = free_port();
            match pg.try_start() {
                Ok(()) => return Some(pg),
                Err(log) => last = log,
            }
        }
        unavailable(&format!("did not start:\n{last}"))
    }

    fn data(&self) -> String {
        self.dir.path().join("data").display().to_string()
    }

    /// Runs a server tool (as `postgres` when we are root), bounded.
    fn tool(&self, name: &str, args: &[&str], limit: Duration) -> (bool, String) {
        let path = self.bin.join(name);
        let mut command = if self.as_postgres {
            let mut c = Command::new("runuser");
            c.args(["-u", "postgres", "--"]).arg(&path);
            c
        } else {
            Command::new(&path)
        };
        // The tools refuse a working directory the user cannot read (root's home).
        command.args(args).current_dir(self.dir.path());
        run_bounded(&mut command, limit)
    }

    fn try_start(&self) -> Result<(), String> {
        let options = format!(
            "-c listen_addresses=127.0.0.1 -p {} -k {} -c max_connections=100",
            self.port,
            self.dir.path().display()
        );
        let log = self.dir.path().join("server.log").display().to_string();
        let (ok, out) = self.tool(
            "pg_ctl",
            &["start", "-w", "-t", "60", "-D", &self.data(), "-l", &log, "-o", &options],
            Duration::from_secs(90),
        );
        if ok {
            Ok(())
        } else {
            Err(format!("{out}\n{}", std::fs::read_to_string(&log).unwrap_or_default()))
        }
    }

    /// Stops the server (`pg_ctl stop -m fast`: open connections are cut).
    pub fn stop(&self) {
        let (ok, out) =
            self.tool("pg_ctl", &["stop", "-w", "-m", "fast", "-D", &self.data()], Duration::from_secs(60));
        assert!(ok, "pg_ctl stop failed: {out}");
    }

    /// Starts the stopped server again, on the same port and data.
    pub fn restart(&self) {
        self.try_start().unwrap_or_else(|log| panic!("PostgreSQL did not start again:\n{log}"));
    }

    /// The postmaster and its children (backends, background workers).
    fn pids(&self) -> Vec<String> {
        let pid_file = std::fs::read_to_string(self.dir.path().join("data/postmaster.pid")).unwrap();
        let postmaster = pid_file.lines().next().unwrap().trim().to_string();
        let children = Command::new("pgrep").args(["-P", &postmaster]).output().unwrap();
        let mut pids = vec![postmaster];
        pids.extend(String::from_utf8_lossy(&children.stdout).split_whitespace().map(str::to_string));
        pids
    }

    fn signal(&self, signal: &str) {
        let status = Command::new("kill").arg(signal).args(self.pids()).status().unwrap();
        assert!(status.success(), "kill {signal} failed");
    }

    /// SIGSTOP to the whole server: connections stay open and nothing answers (a hung server).
    pub fn freeze(&self) {
        self.signal("-STOP");
    }

    /// SIGCONT after [`Self::freeze`].
    pub fn thaw(&self) {
        self.signal("-CONT");
    }

    /// `postgres://postgres@127.0.0.1:PORT/DATABASE`.
    pub fn url(&self, database: &str) -> String {
        format!("postgres://postgres@127.0.0.1:{}/{database}", self.port)
    }

    /// Runs SQL with psql, returning the unaligned, tuples-only output.
    pub fn sql(&self, database: &str, sql: &str) -> String {
        let port = self.port.to_string();
        let (ok, out) = self.tool(
            "psql",
            &[
                "-X",
                "-q",
                "-t",
                "-A",
                "-h",
                "127.0.0.1",
                "-p",
                &port,
                "-U",
                "postgres",
                "-d",
                database,
                "-c",
                sql,
            ],
            Duration::from_secs(30),
        );
        assert!(ok, "psql failed on {sql}: {out}");
        out.trim().to_string()
    }

    /// A new empty database; returns its URL.
    pub fn create_database(&self, name: &str) -> String {
        self.sql("postgres", &format!("CREATE DATABASE {name}"));
        self.url(name)
    }

    /// Stops the server and removes its directory (for a server kept in a static).
    pub fn stop_and_remove(&self) {
        let _ = self.tool(
            "pg_ctl",
            &["stop", "-w", "-m", "immediate", "-D", &self.data()],
            Duration::from_secs(60),
        );
        let _ = std::fs::remove_dir_all(self.dir.path());
    }
}

impl Drop for Postgres {
    fn drop(&mut self) {
        // A frozen server (a test that failed between freeze and thaw) would not stop.
        if self.dir.path().join("data/postmaster.pid").exists() {
            let _ = Command::new("kill").arg("-CONT").args(self.pids()).status();
        }
        let _ = self.tool(
            "pg_ctl",
            &["stop", "-w", "-m", "immediate", "-D", &self.data()],
            Duration::from_secs(60),
        );
    }
}
