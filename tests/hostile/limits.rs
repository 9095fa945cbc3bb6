//! Buffers and delays sized by a request (issue 22, items 1 and 2): the simulated camera's delay
//! line held `tau / step + 1` poses with no bound but the horizon's, so one 3 KB request could
//! abort the process on allocation; and a delay beyond the horizon let a table be signed as
//! verified although no measurement ever reached its controller.

use crate::common::read_fixture;
use crate::common::server::{problem, Server};
use serde_json::{json, Value};
use std::time::Duration;

/// The paper-feasible table request.
fn feasible() -> Value {
    read_fixture("paper-feasible/request.json")
}

/// A simulation of the paper's 1.73 m reference with the feasible specification.
fn simulation(tau: f64, step: f64) -> Value {
    let mut specification = feasible();
    specification["delay"]["tau"] = json!(tau);
    json!({"specification": specification, "trajectory": read_fixture("trajectory/paper-1.73m.json"),
           "simulation": {"step": step}})
}

/// A field of the process's `/proc/PID/status` in bytes (`VmPeak`, `VmSize`).
fn status_bytes(pid: u32, field: &str) -> u64 {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap();
    let line = status.lines().find(|l| l.starts_with(field)).unwrap_or_else(|| panic!("{field} in {status}"));
    let kib: u64 = line.split_whitespace().nth(1).unwrap().parse().unwrap();
    kib * 1024
}

/// Limits the running process's address space (RLIMIT_AS, soft and hard) with util-linux's
/// `prlimit`: allocations beyond fail from then on, as they would on a robot's small computer.
fn limit_address_space(pid: u32, bytes: u64) {
    let status = std::process::Command::new("prlimit")
        .args(["--pid", &pid.to_string(), &format!("--as={bytes}:{bytes}")])
        .status()
        .expect("prlimit runs");
    assert!(status.success(), "prlimit --as={bytes}");
}

/// Issue 22's acceptance for item 1: the real binary, its address space capped 256 MiB above
/// what it reached serving a table and a simulation (warm, every thread's allocator arena
/// mapped), gets the hostile requests: a simulation with tau 100 s at a 10 us step (before:
/// two delay lines of 10 million poses, 480 MB, so the allocation failed and the process
/// aborted) and tau 1000 s at 0.1 us, and a table whose verification would do the same. Each is
/// refused with a 422 naming `delay.tau`, before any synthesis, and the service goes on
/// serving: the health check and a new table.
#[test]
fn a_delay_line_beyond_the_horizon_is_refused_within_an_address_space_limit() {
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(dir.path(), &[]);
    let pid = server.pid();
    // Warm: a table and a simulation, so the limit is measured on what serving really takes.
    assert_eq!(server.post("/v1/gain-tables", &feasible().to_string()).status(), 201);
    assert_eq!(server.post("/v1/simulations", &simulation(0.132, 1e-3).to_string()).status(), 200);
    let peak = status_bytes(pid, "VmPeak");
    let limit = peak + 256 * 1024 * 1024;
    limit_address_space(pid, limit);
    eprintln!("VmPeak {} MiB warm; RLIMIT_AS {} MiB", peak >> 20, limit >> 20);
    // A short reference, so that even 0.1 us steps fit the horizon's 2 million.
    let mut tiny = simulation(1000.0, 1e-7);
    tiny["trajectory"] = json!({"segments": [{"start": {"x": 0.0, "y": 0.0, "theta": 0.0, "v": 0.2},
                                              "end": {"x": 0.03, "y": 0.0, "theta": 0.0, "v": 0.2}}],
                                "max_tangential_acceleration": 0.5, "max_radial_acceleration": 1.0,
                                "sample_period": 0.01});
    for body in [simulation(100.0, 1e-5), tiny] {
        let p = problem(server.post("/v1/simulations", &body.to_string()), 422);
        assert_eq!(p["field"], "specification.delay.tau", "{p}");
        assert!(p["detail"].as_str().unwrap().contains("horizon"), "{p}");
        assert_eq!(server.get("/healthz").status(), 200, "still up after {p}");
    }
    let mut table = feasible();
    table["delay"]["tau"] = json!(100.0);
    table["simulation"] = json!({"step": 1e-5});
    let p = problem(server.post("/v1/gain-tables", &table.to_string()), 422);
    assert_eq!(p["field"], "delay.tau", "{p}");
    // Still up, and still making tables within the limit.
    assert_eq!(server.get("/healthz").status(), 200);
    let mut other = feasible();
    other["not_after"] = json!("2031-01-01T00:00:00Z");
    assert_eq!(server.post("/v1/gain-tables", &other.to_string()).status(), 201);
}

/// Item 2: a delay at or beyond the horizon (20 s and 1000 s against the default reference's
/// 11.7 s), or just above a quarter of it, leaves the verification without measured feedback:
/// refused with a 422 naming `delay.tau`, before any synthesis; the simulation route names its
/// nested field. Before, the table was signed (201) as if verified.
#[test]
fn a_delay_that_leaves_the_verification_without_measurements_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(dir.path(), &[]);
    for tau in [1000.0, 20.0, 3.0] {
        let mut table = feasible();
        table["delay"]["tau"] = json!(tau);
        let p = problem(server.post("/v1/gain-tables", &table.to_string()), 422);
        assert_eq!(p["field"], "delay.tau", "tau {tau}: {p}");
        assert!(p["detail"].as_str().unwrap().contains("0.25 of the"), "{p}");
    }
    let listed: Value = server.get("/v1/gain-tables").json().unwrap();
    assert_eq!(listed["items"].as_array().unwrap().len(), 0, "no table signed: {listed}");
    // The paper's 1.73 m reference lasts 8.72 s: tau 2.5 s is more than a quarter of it.
    let p = problem(server.post("/v1/simulations", &simulation(2.5, 1e-3).to_string()), 422);
    assert_eq!(p["field"], "specification.delay.tau", "{p}");
    let client = reqwest::blocking::Client::builder().timeout(Duration::from_secs(60)).build().unwrap();
    let ok = server
        .authorized(client.post(server.url("/v1/simulations")))
        .header("content-type", "application/json")
        .body(simulation(0.5, 1e-3).to_string())
        .send()
        .unwrap();
    assert_eq!(ok.status(), 200, "a delay within a quarter of the horizon is simulated");
}
