//! Logs (tracing) and Prometheus metrics, hand-rolled from atomics: a handful of series does not
//! justify a metrics stack.

use crate::configuration::LogFormat;
use std::collections::BTreeMap;
use std::fmt::Write;
use std::io::IsTerminal;
use std::sync::atomic::{AtomicI64, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tracing_subscriber::EnvFilter;

/// How often the count of refused requests (4xx) is logged; each one is logged at debug only.
pub(crate) const CLIENT_ERROR_PERIOD: Duration = Duration::from_secs(10);

/// Installs the global subscriber (`RUST_LOG` overrides the default `info`); logs go to stderr,
/// coloured only when stderr is a terminal and `NO_COLOR` is unset or empty: escape codes in a
/// log file or a journal are noise to every reader but a terminal.
pub(crate) fn init(format: LogFormat) {
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info"));
    let builder = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(colour(std::io::stderr().is_terminal(), std::env::var_os("NO_COLOR")));
    let _ = match format {
        LogFormat::Compact => builder.compact().try_init(),
        LogFormat::Json => builder.json().try_init(),
    };
}

/// Colour for a terminal, unless `NO_COLOR` is set to a non-empty value (<https://no-color.org>).
fn colour(terminal: bool, no_color: Option<std::ffi::OsString>) -> bool {
    terminal && no_color.is_none_or(|v| v.is_empty())
}

/// Upper bounds (seconds) of the latency histogram buckets.
const BUCKETS: [f64; 12] = [0.0005, 0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.5, 1.0, 5.0, 30.0];

#[derive(Default)]
struct Histogram {
    counts: [u64; BUCKETS.len()],
    sum: f64,
    count: u64,
}

/// Request counters by (method, route, status), one latency histogram, synthesis gauges.
#[derive(Default)]
pub(crate) struct Metrics {
    requests: Mutex<BTreeMap<(String, String, u16), u64>>,
    latency: Mutex<Histogram>,
    syntheses_in_flight: AtomicI64,
    syntheses_total: AtomicU64,
    syntheses_rejected: AtomicU64,
    /// Reports drawn from their tables (`http::reports`): a cached or revalidated report draws
    /// none, which is how a test tells a 304 "without work" from a fast render.
    reports_drawn: AtomicU64,
    connections: Connections,
    client_errors: ClientErrors,
}

/// Refused requests (4xx) since the last summary line: logged as one count per period, not one
/// line each, since anyone can send them by the thousand a second (a log filling the disk).
/// 401s are counted apart: repeated ones are someone trying tokens, which an operator should see.
#[derive(Default)]
struct ClientErrors {
    refused: AtomicU64,
    unauthorized: AtomicU64,
}

/// Connection counts of the accept loop (`http::connections`).
#[derive(Default)]
struct Connections {
    open: AtomicI64,
    opened: AtomicU64,
    evicted: AtomicU64,
    refused: AtomicU64,
    accept_errors: AtomicU64,
    tls_handshakes_failed: AtomicU64,
}

impl Metrics {
    pub(crate) fn record_request(&self, method: &str, route: &str, status: u16, elapsed: Duration) {
        let key = (method.to_string(), route.to_string(), status);
        *self.requests.lock().unwrap_or_else(|e| e.into_inner()).entry(key).or_default() += 1;
        let secs = elapsed.as_secs_f64();
        let mut h = self.latency.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(i) = BUCKETS.iter().position(|&b| secs <= b) {
            h.counts[i] += 1;
        }
        h.sum += secs;
        h.count += 1;
    }

    /// Counts a refused request (a 4xx) for the next [`Metrics::log_client_errors`] line.
    pub(crate) fn client_error(&self, status: u16) {
        self.client_errors.refused.fetch_add(1, Ordering::Relaxed);
        if status == 401 {
            self.client_errors.unauthorized.fetch_add(1, Ordering::Relaxed);
        }
    }

    /// Logs the refused requests counted since the last call, if any: at warn when some were
    /// 401s (someone without a valid token kept trying), else at info. One line per call.
    pub(crate) fn log_client_errors(&self, period: Duration) {
        let refused = self.client_errors.refused.swap(0, Ordering::Relaxed);
        let unauthorized = self.client_errors.unauthorized.swap(0, Ordering::Relaxed);
        let secs = period.as_secs();
        if unauthorized > 0 {
            tracing::warn!(refused, unauthorized, "{refused} requests refused (4xx) in the last {secs} s, {unauthorized} of them 401 (no valid token)");
        } else if refused > 0 {
            tracing::info!(refused, "{refused} requests refused (4xx) in the last {secs} s");
        }
    }

    /// Counts a synthesis for as long as the guard lives.
    pub(crate) fn synthesis_started(self: &Arc<Self>) -> InFlight {
        self.syntheses_in_flight.fetch_add(1, Ordering::Relaxed);
        self.syntheses_total.fetch_add(1, Ordering::Relaxed);
        InFlight(Arc::clone(self))
    }

    pub(crate) fn report_drawn(&self) {
        self.reports_drawn.fetch_add(1, Ordering::Relaxed);
    }

    pub(crate) fn synthesis_rejected(&self) {
        self.syntheses_rejected.fetch_add(1, Ordering::Relaxed);
    }

    pub(crate) fn connection_opened(&self) {
        self.connections.open.fetch_add(1, Ordering::Relaxed);
        self.connections.opened.fetch_add(1, Ordering::Relaxed);
    }

    pub(crate) fn connection_closed(&self) {
        self.connections.open.fetch_sub(1, Ordering::Relaxed);
    }

    /// An idle connection closed to make room for a new one.
    pub(crate) fn connection_evicted(&self) {
        self.connections.evicted.fetch_add(1, Ordering::Relaxed);
    }

    /// A TLS handshake that failed or did not finish within the header read timeout (a client
    /// that does not trust the certificate, or speaks plain HTTP to the TLS port).
    pub(crate) fn tls_handshake_failed(&self) {
        self.connections.tls_handshakes_failed.fetch_add(1, Ordering::Relaxed);
    }

    /// A new connection refused with 503: every open one had a request in flight.
    pub(crate) fn connection_refused(&self) {
        self.connections.refused.fetch_add(1, Ordering::Relaxed);
    }

    /// An accept that failed for want of resources (EMFILE and the like).
    pub(crate) fn accept_failed(&self) {
        self.connections.accept_errors.fetch_add(1, Ordering::Relaxed);
    }

    /// The Prometheus text exposition format.
    pub(crate) fn render(&self) -> String {
        let mut out = String::new();
        out.push_str("# HELP pdc_http_requests_total HTTP requests by method, route and status.\n");
        out.push_str("# TYPE pdc_http_requests_total counter\n");
        for ((m, r, s), n) in self.requests.lock().unwrap_or_else(|e| e.into_inner()).iter() {
            let _ =
                writeln!(out, "pdc_http_requests_total{{method=\"{m}\",route=\"{r}\",status=\"{s}\"}} {n}");
        }
        out.push_str("# HELP pdc_http_request_duration_seconds HTTP request latency.\n");
        out.push_str("# TYPE pdc_http_request_duration_seconds histogram\n");
        let h = self.latency.lock().unwrap_or_else(|e| e.into_inner());
        let mut cumulative = 0;
        for (b, c) in BUCKETS.iter().zip(h.counts) {
            cumulative += c;
            let _ = writeln!(out, "pdc_http_request_duration_seconds_bucket{{le=\"{b}\"}} {cumulative}");
        }
        let _ = writeln!(out, "pdc_http_request_duration_seconds_bucket{{le=\"+Inf\"}} {}", h.count);
        let _ = writeln!(out, "pdc_http_request_duration_seconds_sum {}", h.sum);
        let _ = writeln!(out, "pdc_http_request_duration_seconds_count {}", h.count);
        let gauge = |out: &mut String, name: &str, kind: &str, help: &str, v: String| {
            let _ = write!(out, "# HELP {name} {help}\n# TYPE {name} {kind}\n{name} {v}\n");
        };
        let load = |a: &AtomicU64| a.load(Ordering::Relaxed).to_string();
        gauge(
            &mut out,
            "pdc_syntheses_in_flight",
            "gauge",
            "Syntheses running or queued.",
            self.syntheses_in_flight.load(Ordering::Relaxed).to_string(),
        );
        gauge(&mut out, "pdc_syntheses_total", "counter", "Syntheses started.", load(&self.syntheses_total));
        gauge(
            &mut out,
            "pdc_syntheses_rejected_total",
            "counter",
            "Syntheses refused with 503.",
            load(&self.syntheses_rejected),
        );
        gauge(
            &mut out,
            "pdc_reports_drawn_total",
            "counter",
            "Reports drawn from their tables (cached and revalidated ones draw none).",
            load(&self.reports_drawn),
        );
        self.render_connections(&mut out);
        out
    }

    fn render_connections(&self, out: &mut String) {
        let c = &self.connections;
        let series: [(&str, &str, &str, String); 6] = [
            (
                "pdc_http_connections_open",
                "gauge",
                "Connections open.",
                c.open.load(Ordering::Relaxed).to_string(),
            ),
            ("pdc_http_connections_total", "counter", "Connections accepted.", load(&c.opened)),
            (
                "pdc_http_connections_evicted_total",
                "counter",
                "Idle connections closed to make room at the connection cap.",
                load(&c.evicted),
            ),
            (
                "pdc_http_connections_refused_total",
                "counter",
                "Connections refused at the cap (with a 503 when not TLS).",
                load(&c.refused),
            ),
            (
                "pdc_tls_handshakes_failed_total",
                "counter",
                "TLS handshakes that failed or did not finish within the header read timeout.",
                load(&c.tls_handshakes_failed),
            ),
            (
                "pdc_http_accept_errors_total",
                "counter",
                "Accepts failed for want of resources (such as file descriptors).",
                load(&c.accept_errors),
            ),
        ];
        for (name, kind, help, value) in series {
            let _ = write!(out, "# HELP {name} {help}\n# TYPE {name} {kind}\n{name} {value}\n");
        }
    }
}

/// Logs the count of refused requests every [`CLIENT_ERROR_PERIOD`] (a task for the service's
/// lifetime): at most one line per period, whatever clients send.
pub(crate) async fn log_client_errors_periodically(metrics: Arc<Metrics>) {
    let mut ticks = tokio::time::interval(CLIENT_ERROR_PERIOD);
    ticks.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    ticks.tick().await; // The first tick is at once.
    loop {
        ticks.tick().await;
        metrics.log_client_errors(CLIENT_ERROR_PERIOD);
    }
}

fn load(a: &AtomicU64) -> String {
    a.load(Ordering::Relaxed).to_string()
}

/// Decrements the in-flight gauge on drop (also when the synthesis panics).
pub(crate) struct InFlight(Arc<Metrics>);

impl Drop for InFlight {
    fn drop(&mut self) {
        self.0.syntheses_in_flight.fetch_sub(1, Ordering::Relaxed);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn colour_only_on_a_terminal_and_never_under_no_color() {
        assert!(colour(true, None));
        assert!(colour(true, Some("".into())), "an empty NO_COLOR does not count");
        assert!(!colour(true, Some("1".into())));
        assert!(!colour(false, None), "a file or a pipe gets no escape codes");
    }
}
