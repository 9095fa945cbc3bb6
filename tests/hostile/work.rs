//! Hostile clients: work beyond what the contract allows, work before admission, abandoned and
//! repeated work (issue 10, parts 2 to 4).

use crate::common::read_fixture;
use crate::common::server::{problem, Server};
use serde_json::{json, Value};
use std::io::Write;
use std::net::TcpStream;
use std::time::{Duration, Instant};

/// The paper-feasible specification.
fn feasible() -> Value {
    read_fixture("paper-feasible/request.json")
}

/// A closed reference of `n` segments around a circle of radius 1 m, at 0.2 m/s where segments
/// join: planning it costs time in proportion to `n`.
fn circle(n: usize) -> Value {
    round_trip(n, 1.0, 0.2)
}

/// A closed reference of `n` segments around a circle of `radius`, at `cruise` m/s where
/// segments join and 0.02 m/s at both ends.
fn round_trip(n: usize, radius: f64, cruise: f64) -> Value {
    let waypoint = |k: usize, v: f64| {
        let a = std::f64::consts::TAU * k as f64 / n as f64;
        json!({"x": radius * a.cos(), "y": radius * a.sin(), "theta": a + std::f64::consts::FRAC_PI_2,
               "v": v})
    };
    let speed = |k: usize| if k == 0 || k == n { 0.02 } else { cruise };
    let segments: Vec<Value> = (0..n)
        .map(|k| json!({"start": waypoint(k, speed(k)), "end": waypoint(k + 1, speed(k + 1))}))
        .collect();
    json!({"segments": segments, "max_tangential_acceleration": 0.5, "max_radial_acceleration": 1.0,
           "sample_period": 0.01})
}

/// The feasible specification whose velocity bounds come from a 64-segment trajectory; `variant`
/// makes each request a different specification (a different `not_after`).
fn planned_request(variant: usize) -> String {
    let mut body = feasible();
    body.as_object_mut().unwrap().remove("velocity_bounds");
    body["trajectory"] = circle(64);
    body["not_after"] = json!(format!("2030-01-{:02}T{:02}:00:00Z", 1 + variant / 24 % 28, variant % 24));
    body.to_string()
}

/// `pdc_syntheses_total` from `/metrics`: jobs admitted since start.
fn syntheses(server: &Server) -> u64 {
    let metrics = server.get("/metrics").text().unwrap();
    metrics.lines().find_map(|l| l.strip_prefix("pdc_syntheses_total ")).unwrap().trim().parse().unwrap()
}

#[test]
fn repeated_simulation_cases_are_refused_at_once() {
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(dir.path(), &[]);
    let mut body = feasible();
    body["simulation"] = json!({"cases": vec!["predictor"; 1000]});
    let started = Instant::now();
    let response = server.post("/v1/gain-tables", &body.to_string());
    let elapsed = started.elapsed();
    let p = problem(response, 422);
    assert_eq!(p["field"], "simulation.cases[1]", "{p}");
    assert!(p["detail"].as_str().unwrap().contains("predictor"), "{p}");
    assert!(elapsed < Duration::from_secs(1), "answered in {elapsed:?}");
    assert_eq!(syntheses(&server), 0, "refused before admission");
    // The same on the simulation route.
    let sim = json!({"specification": feasible(), "trajectory": circle(2),
                     "simulation": {"cases": ["ideal", "predictor", "ideal"]}});
    let p = problem(server.post("/v1/simulations", &sim.to_string()), 422);
    assert_eq!(p["field"], "simulation.cases[2]", "{p}");
}

#[test]
fn a_bad_field_beside_a_trajectory_is_refused_before_planning() {
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(dir.path(), &[]);
    let mut body: Value = serde_json::from_str(&planned_request(0)).unwrap();
    body["decay_rate"] = json!(-1.0);
    let p = problem(server.post("/v1/gain-tables", &body.to_string()), 422);
    assert_eq!(p["field"], "decay_rate", "{p}");
    body["decay_rate"] = json!(0.05);
    body["trajectory"]["segments"][3]["start"]["v"] = json!(0.3);
    let p = problem(server.post("/v1/gain-tables", &body.to_string()), 422);
    assert_eq!(p["field"], "trajectory.segments[3].start", "{p}");
    assert_eq!(syntheses(&server), 0, "nothing was admitted");
}

/// Issue 10's acceptance: 120 concurrent POSTs whose 64-segment trajectory supplies the velocity
/// bounds each get their answer (201, 200 or 503) within 5 s, and `/healthz` keeps a p99 under
/// 50 ms meanwhile. Before, planning ran before admission: 503s took up to 39 s. Since issue 11
/// a job verifies 16 scenarios on the 25 s reference (about 1.3 s on the test profile), so the
/// bound on the tables made is in jobs: the last admitted waits for the 4 queued before it and
/// its own; every 503 still comes at once.
#[test]
fn planning_waits_for_admission() {
    let _alone = crate::LOADED.blocking_lock();
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(dir.path(), &["--synthesis-workers", "1", "--synthesis-queue", "4"]);
    let bodies: Vec<String> = (0..120).map(planned_request).collect();
    // One job alone: what each admitted request costs on this machine now.
    let started = Instant::now();
    let alone = server.post("/v1/gain-tables", &planned_request(1000));
    assert_eq!(alone.status().as_u16(), 201);
    let job = started.elapsed();
    let (answers, health) = burst(&server, &bodies);
    let slowest = answers.iter().map(|a| a.1).max().unwrap();
    let created = answers.iter().filter(|a| a.0 == 201).count();
    let refused = answers.iter().filter(|a| a.0 == 503).count();
    assert!(answers.iter().all(|a| [201, 200, 503].contains(&a.0)), "{answers:?}");
    assert!(created >= 1, "at least one table was made: {answers:?}");
    assert!(refused >= 80, "the queue holds 5, most of the rest are refused: {refused} refused");
    let slowest_refusal = answers.iter().filter(|a| a.0 == 503).map(|a| a.1).max().unwrap();
    assert!(slowest_refusal < Duration::from_secs(1), "slowest 503 {slowest_refusal:?}");
    let bound = (job * 5 + Duration::from_secs(2)).max(Duration::from_secs(5));
    assert!(slowest < bound, "slowest answer {slowest:?}, one job {job:?}");
    let (median, p99) = median_and_p99(health.clone());
    eprintln!(
        "120 planned POSTs: {created} created, {refused} refused, slowest answer {slowest:?} \
         (one job {job:?}), slowest 503 {slowest_refusal:?}; \
         /healthz median {median:?}, p99 {p99:?} over {} probes",
        health.len()
    );
    assert!(health.len() >= 20, "{} probes", health.len());
    assert!(p99 < Duration::from_millis(50), "healthz p99 {p99:?} over {} probes", health.len());
}

/// Posts every body at once (authorized), probing `/healthz` every 10 ms meanwhile: each
/// answer's status and time, and each probe's time.
fn burst(server: &Server, bodies: &[String]) -> (Vec<(u16, Duration)>, Vec<Duration>) {
    let token = server.token();
    let url = server.url("/v1/gain-tables");
    let stop = std::sync::atomic::AtomicBool::new(false);
    // One client (one runtime thread) for all: 120 clients would be 120 more threads competing
    // with the service for the two cores.
    let client = reqwest::blocking::Client::builder().timeout(Duration::from_secs(30)).build().unwrap();
    std::thread::scope(|s| {
        let probe = s.spawn(|| {
            let client =
                reqwest::blocking::Client::builder().timeout(Duration::from_secs(10)).build().unwrap();
            let mut times = Vec::new();
            while !stop.load(std::sync::atomic::Ordering::Relaxed) && times.len() < 2000 {
                let t = Instant::now();
                assert_eq!(client.get(server.url("/healthz")).send().unwrap().status(), 200);
                times.push(t.elapsed());
                std::thread::sleep(Duration::from_millis(10));
            }
            times
        });
        let posts: Vec<_> = bodies
            .iter()
            .map(|body| {
                let (url, token, client) = (&url, &token, &client);
                s.spawn(move || {
                    let t = Instant::now();
                    let response = client
                        .post(url)
                        .bearer_auth(token)
                        .header("content-type", "application/json")
                        .body(body.clone())
                        .send()
                        .unwrap();
                    (response.status().as_u16(), t.elapsed())
                })
            })
            .collect();
        let answers: Vec<(u16, Duration)> = posts.into_iter().map(|p| p.join().unwrap()).collect();
        stop.store(true, std::sync::atomic::Ordering::Relaxed);
        (answers, probe.join().unwrap())
    })
}

/// The median and the 99th percentile (nearest rank) of `times`.
fn median_and_p99(mut times: Vec<Duration>) -> (Duration, Duration) {
    times.sort();
    (times[times.len() / 2], times[(times.len() * 99 / 100).min(times.len() - 1)])
}

/// Issue 22, item 13: 120 simultaneous POSTs of a 64-segment reference lasting about 630 s
/// (radius 2 m at 0.02 m/s; velocity bounds from it, `slow_down_to_fit`). Its default
/// verification, 16 scenarios x 4 cases x 630,000 steps, is twenty times the work cap (even one
/// scenario exceeds it): refused (422 naming `simulation.step`) once the trajectory is planned, before any synthesis, so
/// every one of the 120 is answered within the 5 s of the first round, and `/healthz` keeps a
/// p99 under 50 ms. Before, the 5 admitted jobs ran 2.7 s or more each, one after the other.
#[test]
fn a_verification_beyond_the_work_cap_is_refused_before_synthesis() {
    let _alone = crate::LOADED.blocking_lock();
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(dir.path(), &["--synthesis-workers", "1", "--synthesis-queue", "4"]);
    let long = |variant: usize| {
        let mut body: Value = serde_json::from_str(&planned_request(variant)).unwrap();
        body["trajectory"] = round_trip(64, 2.0, 0.02);
        // Gentle enough that the speed stays near 0.02 m/s between the joins.
        body["trajectory"]["max_tangential_acceleration"] = json!(1e-4);
        body["simulation"] = json!({"slow_down_to_fit": true});
        body.to_string()
    };
    let p = problem(server.post("/v1/gain-tables", &long(1000)), 422);
    assert_eq!(p["field"], "simulation.step", "{p}");
    assert!(p["detail"].as_str().unwrap().contains("integration steps, more than"), "{p}");
    let bodies: Vec<String> = (0..120).map(long).collect();
    let (answers, health) = burst(&server, &bodies);
    let slowest = answers.iter().map(|a| a.1).max().unwrap();
    let (median, p99) = median_and_p99(health.clone());
    eprintln!(
        "120 POSTs of a 630 s reference: {} refused with 422, {} with 503, slowest answer {slowest:?}; \
         /healthz median {median:?}, p99 {p99:?} over {} probes",
        answers.iter().filter(|a| a.0 == 422).count(),
        answers.iter().filter(|a| a.0 == 503).count(),
        health.len()
    );
    assert!(answers.iter().all(|a| [201, 200, 422, 503].contains(&a.0)), "{answers:?}");
    assert!(slowest < Duration::from_secs(5), "slowest answer {slowest:?}: {answers:?}");
    assert!(p99 < Duration::from_millis(50), "healthz p99 {p99:?} over {} probes", health.len());
}

/// 20 identical POSTs at once make one synthesis; one answer is 201, the others 200 with the
/// same table.
#[test]
fn identical_requests_in_flight_share_one_synthesis() {
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(dir.path(), &[]);
    let body = planned_request(1);
    let answers: Vec<(u16, String)> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..20)
            .map(|_| {
                s.spawn(|| {
                    let r = server.post("/v1/gain-tables", &body);
                    let status = r.status().as_u16();
                    let doc: Value = r.json().unwrap();
                    (status, doc["id"].as_str().unwrap_or_default().to_string())
                })
            })
            .collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    assert_eq!(answers.iter().filter(|a| a.0 == 201).count(), 1, "{answers:?}");
    assert_eq!(answers.iter().filter(|a| a.0 == 200).count(), 19, "{answers:?}");
    assert!(answers.iter().all(|a| a.1 == answers[0].1), "one table: {answers:?}");
    assert_eq!(syntheses(&server), 1, "one synthesis for 20 identical requests");
    // A repeat after the fact finds the table without planning or synthesizing again.
    assert_eq!(server.post("/v1/gain-tables", &body).status(), 200);
    assert_eq!(syntheses(&server), 1);
}

/// A client that sends its POST and goes away: the synthesis is not cancelled but finishes, and
/// its table is kept for the next identical request, which gets it without a new synthesis.
#[test]
fn an_abandoned_synthesis_is_kept_for_the_next_identical_request() {
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(dir.path(), &[]);
    let body = serde_json::to_string(&feasible()).unwrap();
    let addr = server.base.trim_start_matches("http://").to_string();
    let mut stream = TcpStream::connect(&addr).unwrap();
    write!(
        stream,
        "POST /v1/gain-tables HTTP/1.1\r\nHost: {addr}\r\nAuthorization: Bearer {}\r\n\
         Content-Type: application/json\r\nContent-Length: {}\r\n\r\n{body}",
        server.token(),
        body.len()
    )
    .unwrap();
    stream.flush().unwrap();
    let deadline = Instant::now() + Duration::from_secs(10);
    while syntheses(&server) == 0 && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(5));
    }
    drop(stream);
    assert_eq!(syntheses(&server), 1, "the synthesis started");
    let listed = || -> usize {
        let page: Value = server.get("/v1/gain-tables").json().unwrap();
        page["items"].as_array().unwrap().len()
    };
    let deadline = Instant::now() + Duration::from_secs(60);
    while listed() == 0 && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(50));
    }
    assert_eq!(listed(), 1, "the abandoned synthesis stored its table");
    let response = server.post("/v1/gain-tables", &body);
    assert_eq!(response.status(), 200, "the next identical request finds it");
    assert_eq!(syntheses(&server), 1, "without a new synthesis");
}
