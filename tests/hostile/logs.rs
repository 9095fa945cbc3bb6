//! Hostile clients: logs. Every refused request (4xx) was once logged at info, one line each:
//! eight connections of 404s or 401s wrote about 1.8 MB/s, enough to fill a disk in hours; and
//! the log carried ANSI colour codes into files. Here the real binary runs with its default log
//! settings (no `RUST_LOG`, no `NO_COLOR`), its stdout and stderr pipes (not terminals), and every
//! byte it writes to them is counted.

use crate::common::server::Server;
use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::time::{Duration, Instant};

/// The binary as an operator starts it: default log level and format, output to pipes, every
/// byte written to stdout and stderr kept.
fn start(data_dir: &std::path::Path) -> Server {
    Server::builder(data_dir)
        .without_env("RUST_LOG")
        .without_env("NO_COLOR")
        .without_env("PDC_GAINS_LOG_FORMAT")
        .log_stdout()
        .start()
}

/// Sends `request` `count` times on one keep-alive connection, reading each reply; the statuses.
fn send_many(addr: &str, request: &[u8], count: usize) -> Vec<u16> {
    let stream = TcpStream::connect(addr).unwrap();
    stream.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    let mut writer = stream.try_clone().unwrap();
    let mut reader = BufReader::new(stream);
    let mut statuses = Vec::with_capacity(count);
    for _ in 0..count {
        writer.write_all(request).unwrap();
        let mut length = 0;
        let mut status = 0;
        loop {
            let mut line = String::new();
            assert!(reader.read_line(&mut line).unwrap() > 0, "the server closed the connection");
            if status == 0 {
                status = line.split(' ').nth(1).and_then(|s| s.parse().ok()).unwrap_or(0);
            }
            if let Some((name, value)) = line.split_once(':') {
                if name.eq_ignore_ascii_case("content-length") {
                    length = value.trim().parse().unwrap();
                }
            }
            if line == "\r\n" {
                break;
            }
        }
        let mut body = vec![0u8; length];
        reader.read_exact(&mut body).unwrap();
        statuses.push(status);
    }
    statuses
}

/// The sum of the `refused=N` fields of the summary lines logged so far.
fn refused_in_summaries(log: &str) -> u64 {
    log.lines()
        .filter(|l| l.contains("requests refused (4xx)"))
        .filter_map(|l| {
            l.split("refused=").nth(1)?.split(|c: char| !c.is_ascii_digit()).next()?.parse::<u64>().ok()
        })
        .sum()
}

#[test]
fn ten_thousand_404s_write_at_most_100_kb_of_log_and_are_counted_in_summary_lines() {
    let data = tempfile::tempdir().unwrap();
    let service = start(data.path());
    let started = Instant::now();
    let flood: Vec<_> = (0..4)
        .map(|_| {
            let addr = service.addr().to_string();
            std::thread::spawn(move || {
                send_many(&addr, b"GET /no-such-page HTTP/1.1\r\nHost: t\r\n\r\n", 2500)
            })
        })
        .collect();
    for connection in flood {
        assert!(connection.join().unwrap().iter().all(|s| *s == 404));
    }
    let flood_took = started.elapsed();
    assert!(flood_took < Duration::from_secs(60), "10,000 404s took {flood_took:?}");
    // 401s: someone trying tokens, which the operator is shown (at warn).
    let post = b"POST /v1/gain-tables HTTP/1.1\r\nHost: t\r\nAuthorization: Bearer guessguessguessguess\r\n\
                 Content-Type: application/json\r\nContent-Length: 2\r\n\r\n{}";
    assert!(send_many(service.addr(), post, 20).iter().all(|s| *s == 401));
    // Every refused request is counted in a summary line within two periods (10 s each).
    let deadline = Instant::now() + Duration::from_secs(25);
    while refused_in_summaries(&service.log()) < 10_020 && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(200));
    }
    let log = service.log();
    let written = service.log_bytes();
    eprintln!("10,000 404s and 20 401s in {flood_took:?}: {written} bytes of log");
    assert!(
        written <= 100_000,
        "10,000 404s wrote {written} bytes of log (bound 100 KB):\n{}",
        &log[..2000.min(log.len())]
    );
    assert_eq!(refused_in_summaries(&log), 10_020, "each refused request counted once:\n{log}");
    let warned = log.lines().any(|l| l.contains("WARN") && l.contains("unauthorized=20"));
    assert!(warned, "the 401s are summarized at warn:\n{log}");
    let lines = log.lines().count();
    assert!(lines < 40, "{lines} lines for 10,020 refused requests:\n{log}");
}

#[test]
fn a_log_written_to_a_pipe_carries_no_colour_codes_without_no_color() {
    let data = tempfile::tempdir().unwrap();
    let service = start(data.path());
    // The start-up lines are logged at info (coloured on a terminal: levels, field names).
    assert_eq!(send_many(service.addr(), b"GET /nothing HTTP/1.1\r\nHost: t\r\n\r\n", 1), [404]);
    let log = service.log();
    assert!(log.contains("listening on"), "{log}");
    assert!(!log.as_bytes().contains(&0x1b), "no ESC byte in:\n{log:?}");
}
