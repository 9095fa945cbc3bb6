-- wrk script for scripts/bench-http: one machine-readable line after the usual report,
-- "SUMMARY <requests per second> <p50 ms> <p99 ms> <non-2xx/3xx> <socket errors>".
function done(summary, latency, requests)
  local e = summary.errors
  io.write(string.format("SUMMARY %.1f %.3f %.3f %d %d\n",
    summary.requests / (summary.duration / 1e6),
    latency:percentile(50) / 1000, latency:percentile(99) / 1000,
    e.status, e.connect + e.read + e.write + e.timeout))
end
