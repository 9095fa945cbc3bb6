//! The one policy for a tool a test needs but cargo does not build (python3 and its packages, a C
//! compiler, PostgreSQL): **under CI (`CI` set) a missing tool fails the test**, because
//! scripts/setup installs every one of them there; **elsewhere the test is a named skip**: it says
//! which test, which tool and why, and returns before asserting anything.
//!
//! The skip is written to the process's standard error directly, not through `eprintln!`, which
//! libtest captures and shows only for a failing test: a skip must be seen in a passing run too,
//! or the test would pass silently without the tool.
//!
//! pdc-core's test binary includes this file by path (`#[path]`), so both crates share it.
#![allow(dead_code)]

use std::io::Write;
use std::process::{Command, Stdio};

/// Whether `probe` runs and exits 0. When it does not, fails under CI and is a named skip
/// elsewhere (see the module doc); the caller returns when this is false.
pub fn require_tool(tool: &str, probe: &mut Command, needed_for: &str) -> bool {
    let ok = probe.stdout(Stdio::null()).stderr(Stdio::null()).status().is_ok_and(|s| s.success());
    if !ok {
        missing(tool, needed_for);
    }
    ok
}

/// `python3` itself.
pub fn python3(needed_for: &str) -> bool {
    require_tool("python3", Command::new("python3").arg("--version"), needed_for)
}

/// `python3` with every one of `modules` importable.
pub fn python_modules(modules: &[&str], needed_for: &str) -> bool {
    let tool = format!("python3 with {}", modules.join(", "));
    let import = format!("import {}", modules.join(", "));
    require_tool(&tool, Command::new("python3").args(["-c", &import]), needed_for)
}

/// A C compiler as `cc`.
pub fn cc(needed_for: &str) -> bool {
    require_tool("a C compiler (cc)", Command::new("cc").arg("--version"), needed_for)
}

/// Reports `tool` missing: panics under CI, else writes the named skip past libtest's capture.
pub fn missing(tool: &str, needed_for: &str) {
    unavailable(tool, needed_for, "is not here");
}

/// [`missing`] with the reason the tool cannot be used (`why`, e.g. "could not be installed: ...").
pub fn unavailable(tool: &str, needed_for: &str, why: &str) {
    let test = test_name();
    if std::env::var_os("CI").is_some() {
        panic!("{test}: {tool} is needed for {needed_for} and {why}; under CI a missing tool fails (scripts/setup installs it)");
    }
    say_skipped(&format!("{test}: {tool} is needed for {needed_for} and {why} (under CI this fails)"));
}

/// A named skip for what no setup can provide (a privilege the machine does not grant, not a
/// tool): skipped under CI too, but said past libtest's capture as every skip is.
pub fn skip(what: &str, why: &str) {
    say_skipped(&format!(
        "{}: {what}: {why} (not a tool scripts/setup installs: skipped under CI too)",
        test_name()
    ));
}

fn test_name() -> String {
    std::thread::current().name().unwrap_or("a test").to_string()
}

fn say_skipped(text: &str) {
    let _ = writeln!(std::io::stderr(), "\n*** SKIPPED {text} ***\n");
}
