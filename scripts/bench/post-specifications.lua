-- wrk script for scripts/bench-http: posts a new specification on every request (a distinct
-- noise seed changes the specification hash), so every request is a synthesis, a certification
-- and a verification by simulation. One keep-alive connection per concurrent synthesis keeps the
-- load generator itself nearly free of CPU, unlike a shell loop that starts curl per request.
-- Arguments (after --): TOKEN SPEC_FILE RUN (RUN keeps seeds of different runs apart).
local token, prefix, run
local n = 0
local statuses = {}

function init(args)
  token, run = args[1], args[3]
  local f = assert(io.open(args[2], "r"))
  local spec = f:read("*a")
  f:close()
  -- The fixture is one JSON object: reopen it to append a simulation part.
  prefix = spec:gsub("%s*}%s*$", "")
end

function request()
  n = n + 1
  local body = prefix .. ', "simulation": {"noise": {"position_std": 0.0, "heading_std": 0.0, "seed": '
    .. run .. string.format("%06d", n) .. '}}}'
  return wrk.format("POST", "/v1/gain-tables", {
    ["Authorization"] = "Bearer " .. token,
    ["Content-Type"] = "application/json",
  }, body)
end

-- The summary line of scripts/bench/summary.lua (run from the repository root).
dofile("scripts/bench/summary.lua")
