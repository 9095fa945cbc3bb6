#!/usr/bin/env python3
"""Reference robot-side client of pdc-gains: fetch, verify, and run a signed gain table.

At start-up a robot fetches its profile's table as a compact JWS
(GET /v1/profiles/{name}/gain-table, Accept: application/jose), verifies it against the JWKS file
shipped with the robot (pinned keys, looked up by the header's kid; the service's JWKS is never
trusted at run time), re-checks the predictor observer (0 < l tau < pi/2 from the published gain
and delay, the rightmost root of s + l e^(-s tau) = 0, and that both are the specification's; see
check_predictor), proves the certificate again from the table's own numbers in exact rational
arithmetic (every LMI of Lemmas 1-3 with its margin), refuses an expired table, and only then
evaluates the PDC law, or runs the robot's runtime over a file of control periods (--run). With
--require-covered it also refuses a table whose proof does not cover the requested initial error
(see below). Only PyPI packages: requests and cryptography. POSIX only: the deadline
is a SIGALRM timer (the attempt runs in the main thread).

Usage:
  client.py --base URL --profile NAME --jwks JWKS.json [--cache FILE] [--token-file FILE]
            [--deadline SECONDS] [--allow-expired] [--require-covered] CASES
  client.py --table TABLE.jws --jwks JWKS.json [--allow-expired] [--require-covered] CASES
  client.py (--base URL --profile NAME | --table TABLE.jws) --jwks JWKS.json [...] --run FILE
  client.py --base URL --create SPEC.json --token-file FILE
  client.py --check-refutation ANSWER.json
CASES is either --v-r V --w-r W --e EX EY ETHETA, or --cases FILE (a JSON list of
{"v_r": .., "w_r": .., "e": [ex, ey, etheta]}): one evaluation of the law each.

--run FILE runs the robot's runtime instead (class Runtime: core/src/control/runtime.rs operation for
operation, as the C runtime follows it), over the control periods in FILE, a JSON object
  {"control_period": T,
   "steps": [{"reference": {"pose": [x, y, theta], "v_r": V, "w_r": W},
              "measurement": {"pose": [x, y, theta], "age": SECONDS} or null}, ...]}
T is the robot's control period (s). Each step is one period: the reference at that instant and
the measurement that arrived since the last step (the pose and how long ago it was taken), or
null for none (the last one is reused, a period older). The first step's measurement (required)
starts the runtime, at that step's reference, and is that step's measurement too. It prints
{"accepted": true, "table_id", "kid", "source", "steps": [{"u": [v, w], "u_b": [..], "error":
[ex, ey, etheta], "grades": [h_1, .., h_16], "flags": {"outside", "over_input_limit", "stale",
"rejected"}}, ...]}. The runtime refuses a table verified for another control period (1e-9
relative), l tau >= pi/2, tau > 0 without a gain l > 0, a tau beyond the 1024-period history and a
first measurement not finite or with a negative age: {"accepted": false, "reason": "runtime: ..."},
exit 1. A malformed FILE exits 2.

One fetch is one attempt with a total deadline (--deadline, default 30 s, at most 35 s: connect,
TLS, head and body together, however slowly the bytes come) and a size cap (4 MiB: the answer is
read in 64 KiB chunks and abandoned past the cap, so it never holds more). --token-file FILE sends
the token in it (one line, as DATA_DIR/api-token) as `Authorization: Bearer`, for a service run
with --require-token-for-reads.

With --cache FILE a robot starts without the service: a table fetched and verified replaces the
cache (written atomically, and only after it verifies). The cached table is verified again
(signature, certificate, expiry) and used when the attempt fails for a reason that says nothing
about the table: the service is unreachable, misses the deadline, sends more than the cap, or
answers 5xx, 408 (a proxy's timeout), 429 (rate limited) or 401 (no token, or one the service no
longer takes: the cache is still checked in full, so it is never less safe than an outage; the
warning names the 401). A table the service serves that does not verify is refused, cache or not:
that is not an outage. Any other answer (404 an unknown profile, a 3xx, which is not followed)
is the service's answer, not an outage: no fallback either.

A table's `guarantee.claim` says what its proof covers; the client prints it on stderr
("claim: ...") for every table it accepts. A robot that needs its start proven, not only
simulated, passes --require-covered: a table is then refused unless its `verdict` is "covered"
(a table without a guarantee, made before guarantees were stated, is refused too) and the
coverage is proven again exactly here: X_kk e0' X^-1 e0 <= b_k^2 on every axis k, with e0 the
table's requested initial error and b the error box. The refusal is like any other: a served
table refused is not replaced by the cache, and a cached table is checked the same way.

Prints JSON {"table_id", "kid", "source": "service" | "cache" | "file", "u": [v, w]} (a list of
them for --cases) and exits 0; a rejected table (a malformed JWS, header, kid or payload
included) prints {"accepted": false, "reason": ...} and exits 1; bad usage exits 2.

A refusal is believed only when it is proven. --create POSTs a specification to /v1/gain-tables;
a 422 `infeasible` answer carries a refutation (a dual point of the certificate's LMIs), which is
re-checked here exactly with Python's fractions alone (see recheck_refutation) and must be about
the request (its decay rate, e(0), box and premise bounds, and a sigma^2 below the proven bound):
"proven infeasible: <statement>" on stderr, {"infeasible": "proven", "kind", "bound", ...} on
stdout; otherwise "refused: ..." and {"infeasible": "not_proven", "reason"}. A 422 `undecided`
(nothing was proven either way) is said to be undecided, not infeasible. A table made (201) or
found (200) is reported by id, not verified: a robot fetches and verifies it through a profile.
Each exits 1 except a table (0). --check-refutation FILE re-checks a saved 422 body (or `pdc-gains
synth`'s {"status": "infeasible", ...}): {"refutation": "proven", ...} and exit 0, or
{"refutation": "not_proven", "reason"} and exit 1; 2 when the file is not JSON. Neither needs
--jwks.

The memberships and the law are exactly those of core/src/control/controller.rs:
  premises n = (w_r, v_r*sinc(e_theta), e_y, e_x), grades g_p = clamp((n_p - lo_p)/(hi_p - lo_p), 0, 1),
  h_i = prod_p (b_p ? g_p : 1 - g_p) with k = i - 1 = b1 b2 b3 b4 (b1 the most significant bit),
  u = (v_r cos(e_theta), w_r) - sum_i h_i F_i e.
"""
import argparse
import base64
import calendar
import cmath
import datetime
import json
import math
import os
import re
import signal
import sys
from fractions import Fraction

import requests
from cryptography.exceptions import InvalidSignature
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PublicKey

RULES = 16
MARGIN = Fraction(1, 1000000)  # the certificate's margin, exactly (core/src/certificate/exact.rs)
MU_MIN_ROUNDING = Fraction(1, 2 ** 40)  # mu_min is lowered by this relative amount before proving
DEFAULT_DEADLINE_S = 30  # one fetch attempt, all of it; a robot's start-up must not wait longer
MAX_DEADLINE_S = 35
# The largest answer read: a table is well under 1 MiB (the service takes 1 MiB requests, and a
# table is its specification plus fixed-size gains and metrics, base64url in the JWS).
MAX_ANSWER_BYTES = 4 * 1024 * 1024
CHUNK_BYTES = 64 * 1024


class Rejected(Exception):
    """The table must not be used; the message says why."""


def b64url_decode(s):
    return base64.urlsafe_b64decode(s + "=" * (-len(s) % 4))


# --- keys and signature ----------------------------------------------------------------------

def load_jwks(path):
    with open(path) as f:
        jwks = json.load(f)
    keys = {}
    for jwk in jwks["keys"]:
        if jwk.get("kty") != "OKP" or jwk.get("crv") != "Ed25519":
            continue
        keys[jwk["kid"]] = Ed25519PublicKey.from_public_bytes(b64url_decode(jwk["x"]))
    return keys


def verify_signature(token, keys):
    """Returns (kid, payload bytes) when the compact JWS is signed by a pinned key."""
    parts = token.strip().split(".")
    if len(parts) != 3:
        raise Rejected(f"format: a compact JWS has 3 parts, this has {len(parts)}")
    try:
        header = json.loads(b64url_decode(parts[0]))
    except (ValueError, RecursionError) as e:
        raise Rejected(f"format: the header is not base64url JSON ({e})")
    if not isinstance(header, dict):
        raise Rejected(f"format: the header is a JSON {type(header).__name__}, not an object")
    alg = header.get("alg")
    if not isinstance(alg, str) or alg not in ("EdDSA", "Ed25519"):
        raise Rejected(f"algorithm: {alg!r} (accepted: EdDSA, Ed25519)")
    kid = header.get("kid")
    if not isinstance(kid, str):
        raise Rejected(f"key: the header's kid is {kid!r}, not a string")
    if kid not in keys:
        raise Rejected(f"key: signed by an unknown key {kid} (pinned: {', '.join(keys)})")
    try:
        keys[kid].verify(b64url_decode(parts[2]), f"{parts[0]}.{parts[1]}".encode())
        payload = b64url_decode(parts[1])
    except (InvalidSignature, ValueError):
        raise Rejected("signature: the Ed25519 signature does not verify: altered or forged")
    return kid, payload


# --- expiry ----------------------------------------------------------------------------------

RFC3339 = re.compile(r"(\d{4})-(\d{2})-(\d{2}).(\d{2}):(\d{2}):(\d{2})(?:\.(\d+))?"
                     r"(?:[Zz]|([+-])(\d{2}):(\d{2}))", re.ASCII | re.DOTALL)


def parse_rfc3339(text):
    """An RFC 3339 date-time as the service and `pdc-gains verify` read it (the `time` crate):
    fractions past microseconds are dropped, and a leap second (`23:59:60`, which RFC 3339 allows
    at the end of a UTC month) is the instant just before the next second, 23:59:59.999999."""
    m = RFC3339.fullmatch(text)
    if not m:
        raise ValueError("expected YYYY-MM-DDTHH:MM:SS[.fraction](Z|+HH:MM|-HH:MM)")
    year, month, day, hour, minute, second = (int(g) for g in m.group(1, 2, 3, 4, 5, 6))
    micro = int((m.group(7) or "0")[:6].ljust(6, "0"))
    sign, off_h, off_m = m.group(8, 9, 10)
    if off_h is not None and (int(off_h) > 23 or int(off_m) > 59):
        raise ValueError("the UTC offset is out of range")
    offset = datetime.timedelta(hours=int(off_h or 0), minutes=int(off_m or 0)) * (-1 if sign == "-" else 1)
    zone = datetime.timezone(offset)
    if second != 60:
        return datetime.datetime(year, month, day, hour, minute, second, micro, tzinfo=zone)
    try:
        t = datetime.datetime(year, month, day, hour, minute, 59, 999999, tzinfo=zone).astimezone(datetime.timezone.utc)
    except OverflowError as e:
        raise ValueError(f"out of range ({e})")
    if t.day != calendar.monthrange(t.year, t.month)[1] or (t.hour, t.minute) != (23, 59):
        raise ValueError("second 60 (a leap second) is only the last second of a UTC month")
    return t


def check_expiry(table, allow_expired, now=None):
    not_after = table.get("not_after")
    if not_after is None:
        return
    if not isinstance(not_after, str):
        raise Rejected(f"expiry: not_after {not_after!r} is not a string")
    now = now or datetime.datetime.now(datetime.timezone.utc)
    try:
        limit = parse_rfc3339(not_after)
    except ValueError as e:
        raise Rejected(f"expiry: not_after {not_after!r} is not RFC 3339 ({e})")
    if now > limit and not allow_expired:
        raise Rejected(f"expiry: expired at {not_after} (now {now.isoformat()})")


# --- the predictor observer's delay condition ------------------------------------------------
#
# Each axis' estimation error obeys phi' = -l phi(t - tau), which decays exactly when
# 0 < l tau < pi/2 (with no delay: when l > 0), decided on the published f64 l and tau. The
# analysis the table publishes must be that of its gain and delay, and its rightmost root must
# solve s + l e^(-s tau) = 0, relative to its terms' size within ROOT_RESIDUAL (the service solves
# it to ~1e-15 relative and publishes it round-trip, so the residual is rounding; at the double
# root of the default gain, l tau = 1/e, the root is only accurate to ~1e-8, but the residual is
# quadratic in that error), lie on the principal branch (|Im s tau| < pi, Re s tau >= -1: the
# rightmost of all roots; BRANCH_SLACK below -1 at that double root, where two branches meet) and
# have Re s < 0. The gain and delay run must be the specification's: delay.predictor_gain, else
# 1/(e tau), none at tau = 0 (as core/src/deploy/offline_verify/verify.rs's `predictor` check does it).

ROOT_RESIDUAL = 1e-9
BRANCH_SLACK = 1e-6


def real_or_none(v, what):
    """A JSON number as a float, or None for null; anything else is refused."""
    if v is None:
        return None
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise Rejected(f"predictor: {what} = {v!r} is not a finite number or null")
    return float(v)


def shown(v):
    return "null" if v is None else repr(v)


def check_predictor(table):
    p = table["predictor"]
    a = p.get("analysis") if isinstance(p, dict) else None
    if not isinstance(a, dict):
        raise Rejected("predictor: the table's predictor and its analysis must be JSON objects")
    tau = real_or_none(p["tau"], "predictor.tau")
    l = real_or_none(p["gain"], "predictor.gain")
    failed = []
    if tau is None or tau < 0:
        failed.append(f"tau = {shown(tau)} s is not a finite delay >= 0")
        tau = math.nan
    stable_now = None
    product = real_or_none(a.get("gain_delay_product"), "gain_delay_product")
    tolerated = real_or_none(a.get("largest_tolerated_delay"), "largest_tolerated_delay")
    decay = real_or_none(a.get("decay_rate"), "decay_rate")
    root = a.get("rightmost_root")
    if root is not None:
        parts = [real_or_none(root.get(k), f"rightmost_root.{k}") for k in ("re", "im")] \
            if isinstance(root, dict) else [None]
        if None in parts:
            raise Rejected(f"predictor: rightmost_root = {json.dumps(root)} is not {{\"re\", \"im\"}} numbers")
        root = complex(*parts)
    if l is None and tau > 0:
        failed.append(f"no gain for the delay tau = {tau!r} s > 0: no predictor would compensate the "
                      f"delayed measurements")
    elif l is None:
        stable_now = True
        if any(v is not None for v in (product, tolerated, decay, root)):
            failed.append("no gain, yet an analysis of one (l tau, root, decay, tolerated delay) is published")
    else:
        lt = l * tau
        stable = (0 < lt < math.pi / 2) if tau > 0 else (tau == 0 and l > 0)
        stable_now = stable
        if tau == 0 and not stable:
            failed.append(f"l = {l!r} is not above 0: with no delay phi' = -l phi does not decay")
        elif tau >= 0 and not lt < math.pi / 2:
            failed.append(f"l tau = {lt!r} >= pi/2 (l = {l!r} 1/s, tau = {tau!r} s): the delayed loop "
                          f"phi' = -l phi(t - tau) is unstable (stable gains are below pi/(2 tau) = "
                          f"{math.pi / 2 / tau!r})")
        elif tau >= 0 and not stable:
            failed.append(f"l tau = {lt!r} is not above 0 (l = {l!r} 1/s, tau = {tau!r} s): the loop "
                          f"phi' = -l phi(t - tau) does not decay")
        if product != lt:
            failed.append(f"gain_delay_product {shown(product)} is not l tau = {lt!r}")
        expected = math.pi / 2 / l if l > 0 else None
        if tolerated != expected:
            failed.append(f"largest_tolerated_delay {shown(tolerated)} is not pi/(2 l) = {shown(expected)}")
        if root is None:
            failed.append(f"no rightmost root is published for the gain l = {l!r}")
        else:
            delayed = l * cmath.exp(-root * tau) if math.isfinite(tau) else complex(math.nan)
            residual, size = abs(root + delayed), abs(root) + abs(delayed)
            if not residual <= ROOT_RESIDUAL * size:
                failed.append(f"the rightmost root {root.real!r} {root.imag:+}i does not solve "
                              f"s + l e^(-s tau) = 0: residual {residual / size:.2e} of its terms' size, "
                              f"above {ROOT_RESIDUAL:g}")
            w = root * tau
            if not (abs(w.imag) < math.pi and w.real >= -1 - BRANCH_SLACK):
                failed.append(f"the published root is not the rightmost: s tau = {w.real!r} {w.imag:+}i is off "
                              f"the principal branch (|Im| < pi, Re >= -1)")
            if not root.real < 0:
                failed.append(f"the rightmost root has Re(s) = {root.real!r} >= 0: the estimation error does "
                              f"not decay")
            if decay != -root.real:
                failed.append(f"decay_rate {shown(decay)} is not -Re(rightmost root) = {-root.real!r}")
    if stable_now is not None and a.get("stable") is not stable_now:
        failed.append(f"the table says stable = {json.dumps(a.get('stable'))}, the published l and tau give "
                      f"{json.dumps(stable_now)}")
    a_tau = real_or_none(a.get("tau"), "analysis.tau")
    a_gain = real_or_none(a.get("gain"), "analysis.gain")
    if a_tau != p["tau"] or a_gain != l:
        failed.append(f"the analysis is of tau = {shown(a_tau)} s and gain {shown(a_gain)}, the predictor "
                      f"runs tau = {shown(p['tau'])} s and gain {shown(l)}")
    delay = table["specification"]["delay"]
    spec_tau = real_or_none(delay["tau"], "specification.delay.tau")
    given = real_or_none(delay.get("predictor_gain"), "specification.delay.predictor_gain")
    if given is not None:
        gain, source = given, "given"
    elif spec_tau is not None and spec_tau > 0:
        gain, source = 1 / (math.e * spec_tau), "fastest_decay"
    else:
        gain, source = None, "no_delay"
    if p["tau"] != spec_tau or l != gain:
        failed.append(f"the predictor runs tau = {shown(p['tau'])} s and gain {shown(l)}, the specification "
                      f"prescribes tau = {shown(spec_tau)} s and gain {shown(gain)} (delay.predictor_gain, "
                      f"else 1/(e tau), none at tau = 0)")
    if a.get("gain_source") != source:
        failed.append(f"gain_source {json.dumps(a.get('gain_source'))} is not the specification's "
                      f"{json.dumps(source)}")
    if failed:
        raise Rejected("predictor: " + "; ".join(failed))


# --- the certificate, proven again in exact arithmetic --------------------------------------
#
# The table's decimals are written in shortest round-trip form, so json.loads gives back exactly
# the f64 values that were published, the numbers this robot computes with. Fraction(float) is
# exact (every f64 is a dyadic rational), so what follows proves every LMI of Lemmas 1-3 for those
# very numbers, with the margin 1/1000000 as an exact fraction, by LDL^T without square roots in
# rational arithmetic: no rounding anywhere, as core/src/certificate/exact.rs does it. The
# polytope is the table's premise bounds, widened to the client's own where they differ, with
# mu_min = v_min sinc(theta bound) lowered by a relative 2^-40: its f64 carries sin's rounding
# (a few ulps of 2^-52), so the proven box contains the true premise range.

def sinc(x):
    return 1.0 - x * x / 6.0 if abs(x) < 1e-8 else math.sin(x) / x


def exact(v, what):
    """The number as an exact Fraction (floats convert exactly; NaN and infinities are refused)."""
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise Rejected(f"matrices: {what} = {v!r} is not a finite number")
    return Fraction(v)


def exact_matrix(m, rows, cols, what):
    if not isinstance(m, list) or len(m) != rows or any(not isinstance(r, list) or len(r) != cols for r in m):
        raise Rejected(f"matrices: {what} is not a {rows}x{cols} matrix")
    return [[exact(v, f"{what}[{i}][{j}]") for j, v in enumerate(r)] for i, r in enumerate(m)]


def matmul(a, b):
    return [[sum((a[i][k] * b[k][j] for k in range(len(b))), Fraction(0)) for j in range(len(b[0]))]
            for i in range(len(a))]


def transpose(a):
    return [list(r) for r in zip(*a)]


def add(*ms):
    return [[sum((m[i][j] for m in ms), Fraction(0)) for j in range(len(ms[0][0]))] for i in range(len(ms[0]))]


def scale(a, s):
    return [[x * s for x in r] for r in a]


def sub(a, b):
    return add(a, scale(b, -1))


def positive_definite(s):
    """LDL^T without square roots, exact: d_j = s_jj - sum_k l_jk^2 d_k must be > 0 for every j."""
    n = len(s)
    l = [[Fraction(0)] * n for _ in range(n)]
    d = [Fraction(0)] * n
    for j in range(n):
        d[j] = s[j][j] - sum((l[j][k] * l[j][k] * d[k] for k in range(j)), Fraction(0))
        if d[j] <= 0:
            return False
        for i in range(j + 1, n):
            l[i][j] = (s[i][j] - sum((l[i][k] * l[j][k] * d[k] for k in range(j)), Fraction(0))) / d[j]
    return True


def at_least(m, margin=MARGIN):
    """Whether sym(m) - margin I is positive definite (so sym(m) >= margin I), exactly."""
    n = len(m)
    half = Fraction(1, 2)
    return positive_definite([[(m[i][j] + m[j][i]) * half - (margin if i == j else 0) for j in range(n)]
                              for i in range(n)])


def at_most_minus(m, margin=MARGIN):
    return at_least(scale(m, -1), margin)


def polytope(spec):
    vb, eb = spec["velocity_bounds"], spec["error_box"]
    return [
        ("w_r", -vb["w_max"], vb["w_max"]),
        ("v_r_sinc_e_theta", vb["v_min"] * sinc(eb["theta"]), vb["v_max"]),
        ("e_y", -eb["y"], eb["y"]),
        ("e_x", -eb["x"], eb["x"]),
    ]


def proof_box(spec, published):
    """The box the LMIs are proven on: the table's bounds and the client's own, outer-most of the two,
    with mu_min lowered by |mu_min| 2^-40 (exact Fractions)."""
    own = polytope(spec)
    if len(published) != 4:
        raise Rejected("premise_bounds: the table must publish 4 premises")
    box = []
    for (name, lo, hi), p in zip(own, published):
        if p.get("name") != name or abs(p["lo"] - lo) > 1e-12 * max(1.0, abs(lo)) \
                or abs(p["hi"] - hi) > 1e-12 * max(1.0, abs(hi)):
            raise Rejected(f"premise_bounds: {p} is not the polytope's ({name}, {lo}, {hi})")
        box.append([min(exact(p["lo"], name), exact(lo, name)), max(exact(p["hi"], name), exact(hi, name))])
    box[1][0] -= abs(box[1][0]) * MU_MIN_ROUNDING
    return box


def vertices(box):
    out = []
    for k in range(RULES):
        upper = [bool(k & 8), bool(k & 4), bool(k & 2), bool(k & 1)]
        w, mu, e_y, e_x = (b[1] if up else b[0] for b, up in zip(box, upper))
        a = [[0, w, 0], [-w, 0, mu], [0, 0, 0]]
        b = [[-1, e_y], [0, -e_x], [0, -1]]
        out.append(([[Fraction(v) for v in r] for r in a], [[Fraction(v) for v in r] for r in b]))
    return out


def tuan(ys, what):
    """Tuan's relaxation on ys[i][j] = Y_ij: Y_ii <= -m I and (2/(r-1)) Y_ii + Y_ij + Y_ji <= -m I
    for i != j, exactly."""
    w = Fraction(2, RULES - 1)
    for i in range(RULES):
        if not at_most_minus(ys[i][i]):
            raise Rejected(f"certificate: {what} fails at Y_{i + 1},{i + 1} (exact)")
    for i in range(RULES):
        wy = scale(ys[i][i], w)
        for j in range(RULES):
            if i != j and not at_most_minus(add(wy, ys[i][j], ys[j][i])):
                raise Rejected(f"certificate: {what} fails at pair Y_{i + 1},{j + 1} (exact)")


def check_certificate(table):
    spec = table["specification"]
    vs = vertices(proof_box(spec, table["membership"]["premises"]))
    if len(table["controller"]["gains"]) != RULES or len(table["observer"]["gains"]) != RULES:
        raise Rejected("matrices: 16 controller and 16 observer gains are required")
    f = [exact_matrix(m, 2, 3, f"controller.gains[{i}]") for i, m in enumerate(table["controller"]["gains"])]
    x = exact_matrix(table["controller"]["lyapunov_x"], 3, 3, "controller.lyapunov_x")
    k = [exact_matrix(m, 3, 3, f"observer.gains[{i}]") for i, m in enumerate(table["observer"]["gains"])]
    p = exact_matrix(table["observer"]["lyapunov_p"], 3, 3, "observer.lyapunov_p")
    gamma = exact(spec["decay_rate"], "decay_rate")
    sigma2 = exact(spec["input_limit"]["sigma_squared"], "sigma_squared")
    e0 = [exact(v, "initial_error") for v in spec["input_limit"]["initial_error"]]
    alpha = exact(spec["observer"]["decay_rate"], "observer.decay_rate")
    # Lemma 1: Y_ij = (A_i - B_i F_j) X + X (A_i - B_i F_j)' + gamma X, with X exactly symmetric.
    if x != transpose(x):
        raise Rejected("certificate: X is not symmetric")
    if not at_least(x):
        raise Rejected("certificate: X > 0 fails (exact)")
    # Y_ij = S(A_i X) - S(B_i F_j X) + gamma X with S(M) = M + M'; B_i depends on i's last two bits.
    fx = [matmul(fj, x) for fj in f]
    ax = [add(m, transpose(m), scale(x, gamma)) for m in (matmul(a, x) for a, _ in vs)]
    bfx = [[add(m, transpose(m)) for m in (matmul(vs[bits][1], fxj) for fxj in fx)] for bits in range(4)]
    tuan([[sub(ax[i], bfx[i & 3][j]) for j in range(RULES)] for i in range(RULES)], "Lemma 1")
    # Lemma 2: [1 e0'; e0 X] >= m I and [X X F_i'; F_i X sigma^2 I] >= m I.
    init = [[Fraction(1)] + list(e0)] + [[e0[r]] + list(x[r]) for r in range(3)]
    if not at_least(init):
        raise Rejected("certificate: Lemma 2 initial error fails (exact)")
    for i in range(RULES):
        xf = transpose(fx[i])
        block = [list(x[r]) + list(xf[r]) for r in range(3)]
        block += [list(fx[i][r]) + [sigma2 if c == r else Fraction(0) for c in range(2)] for r in range(2)]
        if not at_least(block):
            raise Rejected(f"certificate: Lemma 2 input fails at rule {i + 1} (exact)")
    if spec.get("require_ellipsoid_in_box", False):
        b = [exact(spec["error_box"][axis], axis) for axis in ("x", "y", "theta")]
        if any(x[i][i] > b[i] * b[i] for i in range(3)):
            raise Rejected("certificate: the invariant ellipsoid is not inside the error box")
    # Lemma 3: P (A_i - K_j) + (A_i - K_j)' P + 2 alpha P <= -m I, with P exactly symmetric.
    if p != transpose(p):
        raise Rejected("certificate: P is not symmetric")
    if not at_least(p):
        raise Rejected("certificate: P > 0 fails (exact)")
    # Y_ij = S(P A_i) - S(P K_j) + 2 alpha P.
    pa = [add(m, transpose(m), scale(p, 2 * alpha)) for m in (matmul(p, a) for a, _ in vs)]
    pk = [add(m, transpose(m)) for m in (matmul(p, kj) for kj in k)]
    tuan([[sub(pa[i], pk[j]) for j in range(RULES)] for i in range(RULES)], "Lemma 3")
    if table.get("certificate", {}).get("holds") is not True:
        raise Rejected("certificate: the table itself says it is not certified")


def inverse_quadratic(x, e):
    """e' X^-1 e exactly: X y = e solved by Gaussian elimination in Fractions (X > 0 is proven
    by check_certificate, so every pivot is positive)."""
    n = len(e)
    a = [list(x[r]) + [e[r]] for r in range(n)]
    for c in range(n):
        for r in range(c + 1, n):
            f = a[r][c] / a[c][c]
            a[r] = [v - f * w for v, w in zip(a[r], a[c])]
    y = [Fraction(0)] * n
    for r in reversed(range(n)):
        y[r] = (a[r][n] - sum((a[r][c] * y[c] for c in range(r + 1, n)), Fraction(0))) / a[r][r]
    return sum((ei * yi for ei, yi in zip(e, y)), Fraction(0))


def check_coverage(table):
    """--require-covered: the verdict must be "covered", and proven here: the ellipsoid through
    e(0), {e' X^-1 e <= V(e0)}, reaches sqrt(V(e0) X_kk) along axis k, which must be within b_k.
    Then every run from e(0) stays in the box where the model holds (see the table's claim)."""
    verdict, guarantee = table.get("verdict"), table.get("guarantee")
    if verdict is None or not isinstance(guarantee, dict):
        raise Rejected("coverage: the table states no guarantee (made before guarantees were stated), "
                       "and --require-covered needs the verdict \"covered\"")
    if verdict != "covered":
        raise Rejected(f"coverage: the verdict is {verdict!r}, not 'covered' (--require-covered): the proof "
                       f"does not reach the requested initial error, whose run is simulated only")
    spec = table["specification"]
    x = exact_matrix(table["controller"]["lyapunov_x"], 3, 3, "controller.lyapunov_x")
    e0 = [exact(v, "initial_error") for v in spec["input_limit"]["initial_error"]]
    b = [exact(spec["error_box"][axis], axis) for axis in ("x", "y", "theta")]
    level = inverse_quadratic(x, e0)
    outside = [axis for k, axis in enumerate(("x", "y", "theta")) if level * x[k][k] > b[k] * b[k]]
    if outside:
        raise Rejected(f"coverage: the table says covered, but e(0)' X^-1 e(0) = {float(level):.6g} puts the "
                       f"ellipsoid through e(0) outside the error box along {', '.join(outside)} (exact)")


def verified_table(token, keys, allow_expired, require_covered=False):
    kid, payload = verify_signature(token, keys)
    try:
        table = json.loads(payload)
    except (ValueError, RecursionError) as e:
        raise Rejected(f"payload: not JSON ({e})")
    if not isinstance(table, dict) or not isinstance(table.get("id"), str):
        raise Rejected("payload: not a gain table (a JSON object with a string id)")
    try:
        check_predictor(table)
        check_certificate(table)
        if require_covered:
            check_coverage(table)
    except (KeyError, TypeError, IndexError, AttributeError, ValueError) as e:
        raise Rejected(f"payload: not a gain table ({e.__class__.__name__}: {e})")
    check_expiry(table, allow_expired)
    return kid, table


# --- a 422 infeasible answer, re-checked exactly ----------------------------------------------------
# A 422 `infeasible` (and `pdc-gains synth`'s {"status": "infeasible", ...}) carries `refutation`: a
# dual point of the LMIs the certificate checks, which proves that no gains certifiable at margin
# m = 1/1000000 exist (below a sigma^2, or at all). It is re-checked here from its own numbers,
# in Fractions, written from the conditions of core/src/certificate/refutation/mod.rs's module doc and
# not from the Rust code (a second implementation is the point):
#
#   block               condition G_k(x) >= 0                                 size
#   x_floor             X - f I (f = m; f = 1 for Lemma 1 alone, homogeneous)   3
#   lemma1[16 i + j]    -N_ij - m I, N_ii = Y_ii, N_ij = w Y_ii + Y_ij + Y_ji     3
#   initial_error       [1 e0'; e0 X] - m I              (with Lemma 2)         4
#   input[i]            [X M_i'; M_i sigma^2 I] - m I    (with Lemma 2)         5
#   ellipsoid_box[k]    b_k^2 - X_kk                     (with the box)         1
#
# with Y_ij = A_i X + X A_i' - B_i M_j - M_j' B_i' + gamma X, w = 2/15, A_i and B_i at vertex i of
# the premise box (mu_min lowered by a relative 2^-40, as the exact proof of a table does), and the
# variables X (symmetric 3x3), M_1..M_16 (2x3) and sigma^2 (with Lemma 2).
#
# Weak duality: write G_k(x) = C_k + sum_v x_v F_kv. Rational Z_k >= 0 with sum_k <F_kv, Z_k> = q_v
# for every variable v give, for every x meeting every condition,
#   0 <= sum_k <G_k(x), Z_k> = sum_k <C_k, Z_k> + q'x,  i.e.  q'x >= -sum_k <C_k, Z_k> =: bound.
# q = e_(sigma^2) ("sigma_squared_bound": sigma^2 >= bound for every certifiable point), or q = 0
# with bound > 0 ("infeasible": 0 >= bound > 0, so no point exists).
#
# The adjoint, derived here (<A, B> = trace(A'B), Z symmetric): as functions of X and M,
#   <A X + X A', Z> = <X, A'Z + Z A>       <gamma X, Z> = <X, gamma Z>
#   <B M + M'B', Z> = <M, 2 B'Z>           <[X M'; M s I], Z> = <X, Z11> + <M, 2 Z21> + s tr Z22
# so sum_k <G_k(x) - C_k, Z_k> = <X, GX> + sum_j <M_j, GM_j> + sigma^2 GS, and the equations are
# GX = 0 (GX is symmetric, so this is the equation of every entry of the symmetric X), GM_j = 0,
# and GS = q_(sigma^2): sum_i tr Z22_i = 1 for a bound, 0 for "infeasible".

TUAN_WEIGHT = Fraction(2, RULES - 1)  # 2/15
PREMISE_NAMES = ("w_r", "v_r_sinc_e_theta", "e_y", "e_x")
RATIONAL_TEXT = re.compile(r"-?[0-9]+(/[0-9]+)?\Z")


class NotProven(Exception):
    """A refutation that does not re-check: it proves nothing."""


def rational(text, what):
    """An exact rational written as text ("-12345/1048576", or an integer), strictly."""
    if not isinstance(text, str) or not RATIONAL_TEXT.match(text):
        raise NotProven(f"{what} = {text!r} is not an exact rational (\"n/d\" or an integer)")
    value = Fraction(text)  # a zero denominator raises ZeroDivisionError, caught by the caller
    return value


def number(v, what):
    """A JSON number of the conditions as the exact Fraction of its f64."""
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise NotProven(f"{what} = {v!r} is not a finite number")
    return Fraction(v)


def dual_block(rows, n, what):
    """An n x n block of the dual point, exactly symmetric."""
    if not isinstance(rows, list) or len(rows) != n or any(not isinstance(r, list) or len(r) != n for r in rows):
        raise NotProven(f"{what} is not a {n}x{n} matrix")
    z = [[rational(v, f"{what}[{i}][{j}]") for j, v in enumerate(r)] for i, r in enumerate(rows)]
    for i in range(n):
        for j in range(i):
            if z[i][j] != z[j][i]:
                raise NotProven(f"{what} is not symmetric ([{i}][{j}] != [{j}][{i}])")
    return z


def positive_semidefinite(s):
    """Exact LDL^T of a symmetric matrix without pivoting: every pivot d_j >= 0, and a zero pivot
    only with a zero column below it (the Schur complement of a PSD matrix has a zero row where its
    diagonal is zero); then the matrix is L D L' with D >= 0."""
    n = len(s)
    l = [[Fraction(0)] * n for _ in range(n)]
    d = [Fraction(0)] * n
    for j in range(n):
        d[j] = s[j][j] - sum((l[j][k] * l[j][k] * d[k] for k in range(j)), Fraction(0))
        if d[j] < 0:
            return False
        for i in range(j + 1, n):
            r = s[i][j] - sum((l[i][k] * l[j][k] * d[k] for k in range(j)), Fraction(0))
            if d[j] == 0:
                if r != 0:
                    return False
            else:
                l[i][j] = r / d[j]
    return True


def trace(a):
    return sum((a[i][i] for i in range(len(a))), Fraction(0))


def refuted_box(premises):
    """The premise box of the refuted conditions, exactly, mu_min lowered by |mu_min| 2^-40."""
    if not isinstance(premises, list) or len(premises) != len(PREMISE_NAMES):
        raise NotProven("conditions.premises: 4 premises are required")
    box = []
    for p, name in zip(premises, PREMISE_NAMES):
        if not isinstance(p, dict) or p.get("name") != name:
            raise NotProven(f"conditions.premises: expected {name}, found {p!r}")
        lo, hi = number(p.get("lo"), f"{name}.lo"), number(p.get("hi"), f"{name}.hi")
        if lo > hi:
            raise NotProven(f"conditions.premises: {name} has lo > hi")
        box.append([lo, hi])
    box[1][0] -= abs(box[1][0]) * MU_MIN_ROUNDING
    return box


def h_of(a, z, gamma):
    """The X part of <A X + X A' + gamma X, Z>: A'Z + Z A + gamma Z."""
    return add(matmul(transpose(a), z), matmul(z, a), scale(z, gamma))


def recheck_refutation(body):
    """Re-checks the refutation of a 422 infeasible body (or of `pdc-gains synth`'s output)
    exactly; returns the proven bound (sigma^2 >= bound for "sigma_squared_bound", the positive
    bound for "infeasible"), or raises NotProven saying which condition fails."""
    if not isinstance(body, dict):
        raise NotProven("the answer is not a JSON object")
    if body.get("type") == "urn:pdc-gains:problem:undecided" or body.get("status") == "undecided":
        raise NotProven(f"the answer is undecided, not infeasible: nothing is proven ({body.get('reason')})")
    ref = body.get("refutation")
    if ref is None:
        raise NotProven("the answer carries no refutation: it proves nothing (an older service's answer?)")
    try:
        return _recheck(ref)
    except (KeyError, TypeError, IndexError, AttributeError, ValueError, ZeroDivisionError) as e:
        raise NotProven(f"the refutation is malformed ({e.__class__.__name__}: {e})")


def dual_sums(vs, gamma, e0, bbox, f, zx, zl, zi, zin, zb):
    """The adjoint of the conditions at the dual point: (GX, [GM_j], GS, -sum_k <C_k, Z_k>), such that
    sum_k <G_k(x), Z_k> = sum_k <C_k, Z_k> + <X, GX> + sum_j <M_j, GM_j> + sigma^2 GS for every x
    (e0 None: Lemma 1 alone; bbox None: no box)."""
    m = MARGIN
    gx = [[Fraction(0)] * 3 for _ in range(3)]
    gm = [[[Fraction(0)] * 3 for _ in range(2)] for _ in range(RULES)]
    gs = Fraction(0)
    bound = Fraction(0)  # -sum_k <C_k, Z_k>

    # x_floor: C = -f I, F_X = identity.
    gx = add(gx, zx)
    bound += f * trace(zx)
    # lemma1: C = -m I; <-N_ij, Z> with N_ii = Y_ii, N_ij = w Y_ii + Y_ij + Y_ji (i != j).
    w = TUAN_WEIGHT
    for i in range(RULES):
        a_i, b_i = vs[i]
        for j in range(RULES):
            z = zl[RULES * i + j]
            bound += m * trace(z)
            bt_i = scale(matmul(transpose(b_i), z), 2)  # 2 B_i' Z
            if i == j:
                gx = sub(gx, h_of(a_i, z, gamma))
                gm[i] = add(gm[i], bt_i)
            else:
                a_j, b_j = vs[j]
                gx = sub(gx, add(scale(h_of(a_i, z, gamma), w + 1), h_of(a_j, z, gamma)))
                gm[i] = add(gm[i], scale(bt_i, w), scale(matmul(transpose(b_j), z), 2))
                gm[j] = add(gm[j], bt_i)
    if e0 is not None:
        # initial_error: C = [1 e0'; e0 0] - m I, F_X in the lower-right 3x3.
        bound -= zi[0][0] + 2 * sum((e0[a] * zi[0][a + 1] for a in range(3)), Fraction(0))
        bound += m * trace(zi)
        gx = add(gx, [row[1:] for row in zi[1:]])
        # input[i]: C = -m I; X in Z11, M_i in Z21 (twice: Z12 = Z21'), sigma^2 in tr Z22.
        for i, z in enumerate(zin):
            bound += m * trace(z)
            gx = add(gx, [row[:3] for row in z[:3]])
            gm[i] = add(gm[i], scale([row[:3] for row in z[3:]], 2))
            gs += z[3][3] + z[4][4]
    for k, z in enumerate(zb):
        # ellipsoid_box[k]: C = b_k^2 (no margin: a table's exact proof accepts X_kk <= b_k^2),
        # F = -1 on X_kk.
        bound -= bbox[k] * bbox[k] * z
        gx[k][k] -= z
    return gx, gm, gs, bound


def _recheck(ref):
    m = MARGIN
    kind = ref["kind"]
    if kind not in ("sigma_squared_bound", "infeasible"):
        raise NotProven(f"kind {kind!r} is neither sigma_squared_bound nor infeasible")
    if rational(ref["margin"], "margin") != m:
        raise NotProven(f"margin {ref['margin']} is not the certificate's 1/1000000")
    cond, dual = ref["conditions"], ref["dual"]
    gamma = number(cond["decay_rate"], "decay_rate")
    e0 = cond.get("initial_error")
    lemma2 = e0 is not None
    if lemma2:
        if not isinstance(e0, list) or len(e0) != 3:
            raise NotProven("conditions.initial_error: 3 numbers are required")
        e0 = [number(v, "initial_error") for v in e0]
    bbox = cond.get("ellipsoid_box")
    if bbox is not None:
        if not isinstance(bbox, list) or len(bbox) != 3:
            raise NotProven("conditions.ellipsoid_box: 3 numbers are required")
        bbox = [number(v, "ellipsoid_box") for v in bbox]
    f = rational(cond["x_floor"], "x_floor")
    # X >= f I: with Lemma 2 or the box the conditions are not homogeneous, and a floor above the
    # certificate's X >= m I would refute more than it claims; Lemma 1 alone is homogeneous (scale
    # X and the M_j up), so any f > 0 is equivalent to X >= m I.
    if f <= 0 or ((lemma2 or bbox is not None) and f > m):
        raise NotProven(f"x_floor {cond['x_floor']}: not a floor the certificate's X >= m I implies")
    if kind == "sigma_squared_bound" and not lemma2:
        raise NotProven("a sigma^2 bound needs Lemma 2 (conditions.initial_error)")
    vs = vertices(refuted_box(cond["premises"]))

    zx = dual_block(dual["x_floor"], 3, "dual.x_floor")
    lemma1 = dual["lemma1"]
    if not isinstance(lemma1, list) or len(lemma1) != RULES * RULES:
        raise NotProven("dual.lemma1: 256 blocks are required")
    zl = [dual_block(z, 3, f"dual.lemma1[{k}]") for k, z in enumerate(lemma1)]
    zi, zin = dual.get("initial_error"), dual.get("input") or []
    if lemma2:
        if zi is None or len(zin) != RULES:
            raise NotProven("dual: Lemma 2 needs initial_error (4x4) and 16 input blocks (5x5)")
        zi = dual_block(zi, 4, "dual.initial_error")
        zin = [dual_block(z, 5, f"dual.input[{i}]") for i, z in enumerate(zin)]
    elif zi is not None or zin:
        raise NotProven("dual: Lemma 2 blocks given, but the conditions are Lemma 1 alone")
    zb = dual.get("ellipsoid_box") or []
    if bbox is not None:
        if not isinstance(zb, list) or len(zb) != 3:
            raise NotProven("dual.ellipsoid_box: 3 scalars are required")
        zb = [rational(v, f"dual.ellipsoid_box[{k}]") for k, v in enumerate(zb)]
    elif zb:
        raise NotProven("dual.ellipsoid_box given, but the conditions impose no box")

    # Every Z_k >= 0.
    blocks = [("x_floor", zx)] + [(f"lemma1[{k}]", z) for k, z in enumerate(zl)]
    if lemma2:
        blocks += [("initial_error", zi)] + [(f"input[{i}]", z) for i, z in enumerate(zin)]
    blocks += [(f"ellipsoid_box[{k}]", [[z]]) for k, z in enumerate(zb)]
    for name, z in blocks:
        if not positive_semidefinite(z):
            raise NotProven(f"dual block {name} is not positive semidefinite (exact LDL^T)")

    gx, gm, gs, bound = dual_sums(vs, gamma, e0, bbox, f, zx, zl, zi, zin, zb)

    for r in range(3):
        for c in range(3):
            if gx[r][c] != 0:
                raise NotProven(f"the dual equation of X[{r}][{c}] fails: {gx[r][c]} != 0 (exact)")
    for j in range(RULES):
        for r in range(2):
            for c in range(3):
                if gm[j][r][c] != 0:
                    raise NotProven(f"the dual equation of M_{j + 1}[{r}][{c}] fails: {gm[j][r][c]} != 0 (exact)")
    q = Fraction(1) if kind == "sigma_squared_bound" else Fraction(0)
    if lemma2 and gs != q:
        raise NotProven(f"the dual equation of sigma^2 fails: sum_i tr Z22_i = {gs} != {q} (exact)")
    if rational(ref["bound"], "bound") != bound:
        raise NotProven(f"the stated bound {ref['bound']} is not the recomputed {bound}")
    if kind == "infeasible":
        if bound <= 0:
            raise NotProven(f"the bound {bound} is not positive: no contradiction")
    else:
        stated = ref.get("sigma_squared_lower_bound")
        if number(stated, "sigma_squared_lower_bound") > bound:
            raise NotProven(f"sigma_squared_lower_bound {stated!r} is above the proven bound "
                            f"{float(bound)!r} ({bound})")
    return bound


def refutation_applies(ref, spec):
    """Whether a re-checked refutation is about this request: the same decay rate, e(0) and box,
    the premise box of its bounds, and (for a bound) a sigma^2 below it. Raises NotProven."""
    cond = ref["conditions"]
    if number(cond["decay_rate"], "decay_rate") != Fraction(spec["decay_rate"]):
        raise NotProven("the refutation is about another decay rate")
    limit = spec["input_limit"]
    if cond.get("initial_error") is not None:
        if [Fraction(v) for v in cond["initial_error"]] != [Fraction(v) for v in limit["initial_error"]]:
            raise NotProven("the refutation is about another initial error")
    if cond.get("ellipsoid_box") is not None:
        if not spec.get("require_ellipsoid_in_box", False):
            raise NotProven("the refutation imposes the ellipsoid in the box, which the request does not")
        box = [spec["error_box"][axis] for axis in ("x", "y", "theta")]
        if [Fraction(v) for v in cond["ellipsoid_box"]] != [Fraction(v) for v in box]:
            raise NotProven("the refutation is about another error box")
    if "velocity_bounds" in spec:
        for (name, lo, hi), p in zip(polytope(spec), cond["premises"]):
            if abs(p["lo"] - lo) > 1e-12 * max(1.0, abs(lo)) or abs(p["hi"] - hi) > 1e-12 * max(1.0, abs(hi)):
                raise NotProven(f"the refutation's premise {name} [{p['lo']}, {p['hi']}] is not the request's "
                                f"[{lo}, {hi}]")
    if ref["kind"] == "sigma_squared_bound" and Fraction(limit["sigma_squared"]) >= rational(ref["bound"], "bound"):
        raise NotProven(f"the request's sigma^2 = {limit['sigma_squared']} is not below the proven bound")


def proven_report(body, bound):
    ref = body["refutation"]
    return {"refutation": "proven", "kind": ref["kind"], "bound": str(bound), "bound_approx": float(bound),
            "statement": ref.get("statement")}


# --- the controller, exactly as core/src/control/controller.rs -----------------------------------------------
#
# Operation for operation as the Rust code (and examples/c/pdc_controller.c), in the same order, so
# that the results agree to rounding: sin, cos and fmod are the C library's in both.

def law_sinc(x):
    """sin(x)/x as the law computes it (core/src/model/polytope.rs's sinc): below |x| = 0.05 the series
    to x^6, whose remainder is under half an ulp of 1."""
    if abs(x) < 0.05:
        x2 = x * x
        return 1.0 - x2 / 6.0 * (1.0 - x2 / 20.0 * (1.0 - x2 / 42.0))
    return math.sin(x) / x


def wrap(a):
    """The representative of `a` in (-pi, pi] (core/src/model/angle.rs)."""
    if -math.pi < a <= math.pi:
        return a
    if not math.isfinite(a):
        return math.nan  # Rust's rem_euclid gives NaN where math.fmod raises
    r = math.fmod(a, math.tau)
    if r < 0.0:
        r = r + math.tau
    return r - math.tau if r > math.pi else r


def tracking_error(reference, q):
    """The tracking error in the robot frame (Eq. 2), heading error wrapped."""
    dx, dy = reference[0] - q[0], reference[1] - q[1]
    s, c = math.sin(q[2]), math.cos(q[2])
    return [c * dx + s * dy, -s * dx + c * dy, wrap(reference[2] - q[2])]


def schedule(bounds, v_r, w_r, e):
    """(h, z, outside): the memberships for the measured error e, the premises clipped to their
    bounds, and whether one lay outside them (its grade clamped to [0, 1])."""
    n = [w_r, v_r * law_sinc(e[2]), e[1], e[0]]
    g, z, outside = [], [], False
    for p, (lo, hi) in enumerate(bounds):
        outside = outside or not (lo <= n[p] <= hi)
        x = (n[p] - lo) / (hi - lo)
        gp = 0.0 if x < 0.0 else (1.0 if x > 1.0 else x)
        g.append(gp)
        z.append(lo + gp * (hi - lo))
    h = [0.0] * RULES
    h[0] = 1.0
    length = 1
    for gp in g:  # b1 the most significant bit: premise by premise, doubling the list
        for k in reversed(range(length)):
            h[2 * k + 1] = h[k] * gp
            h[2 * k] = h[k] * (1.0 - gp)
        length *= 2
    return h, z, outside


def memberships(bounds, v_r, w_r, e):
    return schedule(bounds, v_r, w_r, e)[0]


def blend(ms, h):
    """sum h_i M_i in four partial sums, added (0 + 1) + (2 + 3), as the Rust runtime's blend."""
    rows, cols = len(ms[0]), len(ms[0][0])
    partial = [[[0.0] * cols for _ in range(rows)] for _ in range(4)]
    for i, (m, hi) in enumerate(zip(ms, h)):
        p = partial[i % 4]
        for r in range(rows):
            for c in range(cols):
                p[r][c] = p[r][c] + m[r][c] * hi
    return [[(partial[0][r][c] + partial[1][r][c]) + (partial[2][r][c] + partial[3][r][c]) for c in range(cols)]
            for r in range(rows)]


def matvec(m, x):
    """M x, each row summed left to right (nalgebra's column by column order)."""
    out = []
    for row in m:
        acc = row[0] * x[0]
        for j in range(1, len(x)):
            acc = acc + row[j] * x[j]
        out.append(acc)
    return out


def feedback(gains, h, e_hat):
    """u_B = -sum h_i F_i e_hat."""
    return [-v for v in matvec(blend(gains, h), e_hat)]


def law(v_r, w_r, e_hat, u_b):
    """u = (v_r cos e_theta, w_r) + u_B."""
    return [v_r * math.cos(e_hat[2]) + u_b[0], w_r + u_b[1]]


def command(table, v_r, w_r, e):
    bounds = [(p["lo"], p["hi"]) for p in table["membership"]["premises"]]
    h = memberships(bounds, v_r, w_r, e)
    return law(v_r, w_r, e, feedback(table["controller"]["gains"], h, e))


def observer_rate(z, k, x, u_b, e):
    """Eq. 17: A_z x + B_z u_B + K_z (e - x), A_z and B_z at the clipped premises z."""
    a = [[0.0, z[0], 0.0], [-z[0], 0.0, z[1]], [0.0, 0.0, 0.0]]
    b = [[-1.0, z[2]], [0.0, -z[3]], [0.0, -1.0]]
    ax, bu = matvec(a, x), matvec(b, u_b)
    kd = matvec(k, [e[r] - x[r] for r in range(3)])
    return [(ax[r] + bu[r]) + kd[r] for r in range(3)]


def rk4(q, dt, f):
    """One RK4 step of q' = f(q) over dt."""
    k1 = f(q)
    k2 = f([q[r] + k1[r] * (0.5 * dt) for r in range(3)])
    k3 = f([q[r] + k2[r] * (0.5 * dt) for r in range(3)])
    k4 = f([q[r] + k3[r] * dt for r in range(3)])
    return [q[r] + (((k1[r] + k2[r] * 2.0) + k3[r] * 2.0) + k4[r]) * (dt / 6.0) for r in range(3)]


def unicycle_step(q, u, c, dt):
    """The unicycle over dt with u and a drift c held, integrated exactly (a circular arc)."""
    rate = u[1] + c[2]
    half = 0.5 * dt * rate
    s, co = math.sin(q[2] + half), math.cos(q[2] + half)
    chord = u[0] * dt * law_sinc(half)
    return [q[0] + chord * co + c[0] * dt, q[1] + chord * s + c[1] * dt, q[2] + dt * rate]


# --- the robot's runtime, exactly as core/src/control/runtime.rs ---------------------------------------------
#
# Everything a controller does in one control period (see runtime.rs's module doc): the predictor
# when tau > 0 (the law on the predicted pose's error, corrected by l (measured - estimate at the
# instant the measurement was taken), that estimate interpolated in a history of q_hat kept
# *before* each step, an age within 1e-9 periods of a whole number taken as whole), the TS
# observer when tau = 0 (the law scheduled on the measured error, fed back the estimate, one RK4
# step per period); started from the first measurement; a step without a measurement reuses the
# last one, a period older; one beyond the predictor's reach (min(pi / (2 l), 1022 periods)) is not
# used (stale), one not finite or with a negative age is refused (rejected).

HISTORY_CAPACITY = 1024  # control periods the history holds (the C runtime's PDC_RUNTIME_HISTORY)
WHOLE_PERIODS = 1e-9  # an age within this many periods of a whole number of them is taken as whole
HALF_PI = math.pi / 2  # FRAC_PI_2: halving is exact


class RuntimeRefused(Exception):
    """The runtime does not run this table here (runtime.rs's RuntimeError); the message says why."""


def runtime_config(table):
    """RuntimeConfig::from_table: a table's numbers, the control period it was verified for (its
    robot's, else the simulation step), tau, the predictor gain (None at tau = 0), sigma^2."""
    premises = table["membership"]["premises"]
    ver = table["verification"]
    robot = ver.get("robot")
    gain = table["predictor"]["gain"]
    return {
        "bounds": [(float(premises[p]["lo"]), float(premises[p]["hi"])) if p < len(premises) else (math.nan, math.nan)
                   for p in range(4)],
        "f": [[[float(v) for v in row] for row in m] for m in table["controller"]["gains"]],
        "k": [[[float(v) for v in row] for row in m] for m in table["observer"]["gains"]],
        "control_period": float(robot["control_period"] if isinstance(robot, dict) else ver["step"]),
        "tau": float(table["predictor"]["tau"]),
        "predictor_gain": None if gain is None else float(gain),
        "sigma_squared": float(table["specification"]["input_limit"]["sigma_squared"]),
    }


def usable(pose, age):
    return all(math.isfinite(v) for v in pose) and math.isfinite(age) and age >= 0.0


class Runtime:
    """A robot's runtime: Runtime(config, robot_period, first_pose, first_age, reference) once,
    then step(measurement, reference) every control period. `reference` is (pose, v_r, w_r), a
    measurement (pose, age in s) or None. Refuses (RuntimeRefused) what runtime.rs refuses."""

    def __init__(self, config, robot_period, first_pose, first_age, reference):
        t = config["control_period"]
        tau, l, sigma2 = config["tau"], config["predictor_gain"], config["sigma_squared"]
        if not (math.isfinite(t) and t > 0.0):
            raise RuntimeRefused(f"the control period {t!r} s is not a positive number")
        if not abs(robot_period - t) <= 1e-9 * t:  # so that a NaN robot period is refused too
            raise RuntimeRefused(f"the robot runs at a control period of {robot_period!r} s, the table was "
                                 f"verified for {t!r} s")
        if not (math.isfinite(tau) and tau >= 0.0):
            raise RuntimeRefused(f"tau = {tau!r} s is not a non-negative number")
        if not (math.isfinite(sigma2) and sigma2 > 0.0):
            raise RuntimeRefused(f"sigma^2 = {sigma2!r} is not a positive number")
        self.predictor = tau > 0.0  # the estimator the table prescribes; else the TS observer
        self.reach = 0.0
        if self.predictor:
            if not (l is not None and math.isfinite(l) and l > 0.0):
                raise RuntimeRefused(f"the predictor needs a gain l > 0 for tau = {tau!r} s (got {shown(l)})")
            if l * tau >= HALF_PI:
                raise RuntimeRefused(f"l tau = {l * tau!r} is not below pi/2: the predictor's delayed loop is unstable")
            periods = tau / t
            if periods + 2.0 > HISTORY_CAPACITY:
                raise RuntimeRefused(f"tau = {tau!r} s is {periods!r} control periods, more than the history's "
                                     f"{HISTORY_CAPACITY}")
            self.reach = min(HALF_PI / l, (HISTORY_CAPACITY - 2) * t)
        if not usable(first_pose, first_age):
            raise RuntimeRefused("the first measurement is not finite or has a negative age")
        self.config = config
        self.reset(first_pose, first_age, reference)

    def reset(self, first_pose, first_age, reference):
        """Starts again from the first measurement, as the constructor does."""
        self.q_hat = list(first_pose)
        self.history = [list(first_pose) for _ in range(HISTORY_CAPACITY)]
        self.head = 0
        self.e_hat = tracking_error(reference[0], first_pose)
        self.last_pose, self.last_age = list(first_pose), first_age

    def estimate(self):
        """(q_hat, e_hat): the predictor's pose estimate and the TS observer's error estimate."""
        return list(self.q_hat), list(self.e_hat)

    def entry(self, i):
        """History entry i (0 = now); entries never written hold the start."""
        return self.history[(self.head + HISTORY_CAPACITY - i) % HISTORY_CAPACITY]

    def estimate_at(self, age):
        """q_hat `age` seconds ago: linear between the entries around it, heading difference wrapped."""
        periods = age / self.config["control_period"]
        whole = math.floor(periods)
        if periods - whole >= 0.5:  # f64::round, half away from zero (ages are >= 0)
            whole += 1
        if abs(periods - whole) <= WHOLE_PERIODS:
            return list(self.entry(int(whole)))
        i = math.floor(periods)
        f = periods - i
        newer, older = self.entry(int(i)), self.entry(int(i) + 1)
        d = [older[r] - newer[r] for r in range(3)]
        return [newer[0] + f * d[0], newer[1] + f * d[1], newer[2] + f * wrap(d[2])]

    def step(self, measurement, reference):
        """One control period: the command and what the step reports, as runtime.rs's Command."""
        cfg = self.config
        t = cfg["control_period"]
        pose, v_r, w_r = reference
        flags = {"outside": False, "over_input_limit": False, "stale": False, "rejected": False}
        if measurement is not None and usable(*measurement):
            self.last_pose, self.last_age = list(measurement[0]), measurement[1]
        else:
            flags["rejected"] = measurement is not None
            self.last_age = self.last_age + t
        if self.predictor:
            self.head = (self.head + 1) % HISTORY_CAPACITY
            self.history[self.head] = list(self.q_hat)
            e = tracking_error(pose, self.q_hat)
            h, z, outside = schedule(cfg["bounds"], v_r, w_r, e)
            u_b = feedback(cfg["f"], h, e)
            u = law(v_r, w_r, e, u_b)
            if self.last_age <= self.reach:
                then = self.estimate_at(self.last_age)
                d = [self.last_pose[r] - then[r] for r in range(3)]
                c = [d[0] * cfg["predictor_gain"], d[1] * cfg["predictor_gain"], wrap(d[2]) * cfg["predictor_gain"]]
            else:
                flags["stale"] = True
                c = [0.0, 0.0, 0.0]
            self.q_hat = unicycle_step(self.q_hat, u, c, t)
            error = e
        else:
            e = tracking_error(pose, self.last_pose)
            h, z, outside = schedule(cfg["bounds"], v_r, w_r, e)
            u_b = feedback(cfg["f"], h, self.e_hat)
            u = law(v_r, w_r, self.e_hat, u_b)
            k = blend(cfg["k"], h)
            error = self.e_hat
            self.e_hat = rk4(self.e_hat, t, lambda x: observer_rate(z, k, x, u_b, e))
        flags["outside"] = outside
        flags["over_input_limit"] = u_b[0] * u_b[0] + u_b[1] * u_b[1] > cfg["sigma_squared"]
        return {"u": u, "u_b": u_b, "error": list(error), "grades": h, "flags": flags}


# --- start-up --------------------------------------------------------------------------------

def read_token(path):
    """The compact JWS of a file holding it, or the GET document {"id", "table", "jws"}. Only the
    JWS is used; a document whose unsigned `table` (or `id`) differs from the JWS payload has
    been edited, and is refused."""
    with open(path) as fh:
        token = fh.read().strip()
    if not token.startswith("{"):
        return token
    try:
        doc = json.loads(token)
    except (ValueError, RecursionError) as e:
        raise Rejected(f"format: {path} is not a JSON document ({e})")
    if not isinstance(doc, dict) or not isinstance(doc.get("jws"), str):
        raise Rejected(f"format: the document {path} has no \"jws\" string")
    check_unsigned_copies(doc)
    return doc["jws"]


def check_unsigned_copies(doc):
    """The document's `table` and `id` must be the JWS payload's, so that nobody reads edited
    numbers beside a valid signature (the signature itself is checked afterwards)."""
    parts = doc["jws"].strip().split(".")
    try:
        signed = json.loads(b64url_decode(parts[1])) if len(parts) == 3 else None
    except (ValueError, RecursionError):
        signed = None
    if not isinstance(signed, dict):
        return  # verify_signature refuses it
    if "table" in doc and doc["table"] != signed:
        raise Rejected(f"document: the unsigned table differs from the signed JWS payload at "
                       f"{first_difference(doc['table'], signed)}: edited")
    if "id" in doc and doc["id"] != signed.get("id"):
        raise Rejected(f"document: the id {doc['id']!r} is not the signed table's {signed.get('id')!r}: edited")


def first_difference(unsigned, signed, path="table"):
    if isinstance(unsigned, dict) and isinstance(signed, dict):
        for key in sorted(set(unsigned) | set(signed)):
            if unsigned.get(key, ...) != signed.get(key, ...):
                return first_difference(unsigned.get(key), signed.get(key), f"{path}.{key}")
    if isinstance(unsigned, list) and isinstance(signed, list) and len(unsigned) == len(signed):
        for i, (a, b) in enumerate(zip(unsigned, signed)):
            if a != b:
                return first_difference(a, b, f"{path}[{i}]")
    return f"{path} ({json.dumps(unsigned)[:80]} unsigned, {json.dumps(signed)[:80]} signed)"


def write_cache(path, token):
    """Atomically: a robot that loses power while writing keeps the previous cached table."""
    tmp = f"{path}.tmp"
    with open(tmp, "w") as fh:
        fh.write(token + "\n")
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def start_up(args, keys, token):
    """The table to run, its kid and where it came from."""
    if not args.base:
        return verified_table(read_token(args.table), keys, args.allow_expired, args.require_covered) + ("file",)
    try:
        jws = fetch(args.base, args.profile, args.ca_file, token, args.deadline)
    except Unavailable as e:
        if not args.cache:
            raise Rejected(f"the service is {e}, and there is no --cache")
        try:
            jws = read_token(args.cache)
        except OSError as read_error:
            raise Rejected(f"the service is {e}, and the cache cannot be read: {read_error}")
        try:
            kid, table = verified_table(jws, keys, args.allow_expired, args.require_covered)
        except Rejected as bad:
            raise Rejected(f"the service is {e}, and the cached table is refused: {bad}")
        print(f"warning: the service is {e}: running the cached table {table.get('id')}", file=sys.stderr)
        return kid, table, "cache"
    kid, table = verified_table(jws, keys, args.allow_expired, args.require_covered)
    if args.cache:
        try:
            write_cache(args.cache, jws)
        except OSError as e:  # the verified table still runs; the next start may lack a cache
            print(f"warning: cannot write the cache {args.cache}: {e}", file=sys.stderr)
    return kid, table, "service"


class Unavailable(Exception):
    """The attempt failed for a reason that says nothing about the table: a cached table may
    stand in."""


class DeadlineExceeded(BaseException):
    """The attempt's deadline passed. A BaseException, like KeyboardInterrupt, so that no
    library's `except Exception` swallows it on its way out of a blocking read."""


class attempt_deadline:
    """A hard deadline on everything inside: a SIGALRM timer whose handler raises, which ends a
    blocking connect, handshake or read however slowly the bytes arrive (a per-read timeout
    does not: a byte every 2 s keeps it waiting forever). Main thread only."""

    def __init__(self, seconds):
        self.seconds = seconds

    def __enter__(self):
        def expire(signum, frame):
            raise DeadlineExceeded()
        self.previous = signal.signal(signal.SIGALRM, expire)
        signal.setitimer(signal.ITIMER_REAL, self.seconds)

    def __exit__(self, *exc):
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, self.previous)
        return False


# Answers after which a cached table may run, and why: 5xx the service fails; 408 a proxy's
# timeout; 429 rate limited; 401 no token, or one the service no longer takes (the cached table is
# verified in full either way, so running it is never less safe than an outage).
FALLBACK_STATUSES = {401: "refuses the token", 408: "timed out", 429: "rate-limited"}


def fetch(base, profile, ca_file=None, token=None, deadline=DEFAULT_DEADLINE_S):
    """One attempt: the profile's compact JWS, or Unavailable / Rejected."""
    headers = {"Accept": "application/jose", "Accept-Encoding": "identity"}
    if token is not None:
        headers["Authorization"] = f"Bearer {token}"
    url = f"{base.rstrip('/')}/v1/profiles/{profile}/gain-table"
    try:
        with attempt_deadline(deadline), requests.Session() as session:
            # An https:// service is checked against the system's CAs, or against the lab's CA file.
            with session.get(url, headers=headers, timeout=deadline, stream=True, allow_redirects=False,
                             verify=ca_file if ca_file else True) as r:
                check_status(r, token)
                return read_capped(r, MAX_ANSWER_BYTES).decode("ascii")
    except DeadlineExceeded:
        raise Unavailable(f"too slow: no whole answer within the {deadline:g} s deadline")
    except requests.RequestException as e:
        raise Unavailable(f"unreachable ({e.__class__.__name__}: {e})")
    except UnicodeDecodeError:
        raise Rejected("format: the answer is not a compact JWS (not ASCII)")


def check_status(r, token):
    status = r.status_code
    if status >= 500:
        raise Unavailable(f"answered {status}")
    if status in FALLBACK_STATUSES:
        hint = " (no --token-file given)" if status == 401 and token is None else ""
        raise Unavailable(f"answered {status}: it {FALLBACK_STATUSES[status]}{hint}")
    if status != 200:
        where = f" to {r.headers.get('Location')} (not followed)" if 300 <= status < 400 else ""
        raise Rejected(f"the service answered {status}{where}")
    if not r.headers.get("Content-Type", "").startswith("application/jose"):
        raise Rejected(f"format: expected application/jose, got {r.headers.get('Content-Type')}")
    if r.headers.get("Content-Encoding", "identity").lower() != "identity":
        raise Rejected(f"format: a {r.headers['Content-Encoding']} answer, identity was asked for")


def read_capped(r, cap):
    """The body, read in chunks and abandoned once past `cap` bytes: memory stays within the cap."""
    length = r.headers.get("Content-Length", "")
    if length.isdigit() and int(length) > cap:
        raise Unavailable(f"sending {length} bytes, above the {cap} byte cap")
    body = bytearray()
    for chunk in r.raw.stream(CHUNK_BYTES, decode_content=False):
        body += chunk
        if len(body) > cap:
            raise Unavailable(f"sending more than the {cap} byte cap: abandoned")
    return bytes(body)


def read_bearer_token(path):
    """The one token in `path` (DATA_DIR/api-token's form); errors never show it."""
    with open(path, encoding="utf-8-sig") as fh:
        token = fh.read().strip()
    if not token or any(not ("!" <= c <= "~") for c in token):
        raise ValueError("it must hold one token of visible ASCII characters, nothing else")
    return token


# --- asking for a table, and believing a refusal only when it is proven ------------------------------

def create_table(args, token):
    """--create SPEC.json: POST /v1/gain-tables. A table made (201) or found (200) is reported by
    id (fetch and verify it through a profile, as a robot does); a 422 `infeasible` is believed
    only once its refutation re-checks here exactly and is about this request; an `undecided` is
    said to be undecided. Returns (exit code, report)."""
    with open(args.create, encoding="utf-8") as fh:
        text = fh.read()
    spec = json.loads(text)
    headers = {"Content-Type": "application/json", "Accept-Encoding": "identity"}
    if token is not None:
        headers["Authorization"] = f"Bearer {token}"
    url = f"{args.base.rstrip('/')}/v1/gain-tables"
    try:
        with attempt_deadline(args.deadline), requests.Session() as session:
            with session.post(url, data=text.encode("utf-8"), headers=headers, timeout=args.deadline,
                              stream=True, allow_redirects=False,
                              verify=args.ca_file if args.ca_file else True) as r:
                status, raw = r.status_code, read_capped(r, MAX_ANSWER_BYTES)
    except DeadlineExceeded:
        raise Unavailable(f"too slow: no whole answer within the {args.deadline:g} s deadline")
    except requests.RequestException as e:
        raise Unavailable(f"unreachable ({e.__class__.__name__}: {e})")
    try:
        body = json.loads(raw)
    except (ValueError, RecursionError):
        raise Rejected(f"the service answered {status} with a body that is not JSON")
    if status in (200, 201) and isinstance(body, dict) and isinstance(body.get("id"), str):
        return 0, {"created": status == 201, "table_id": body["id"]}
    kind = body.get("type") if isinstance(body, dict) else None
    if status == 422 and kind == "urn:pdc-gains:problem:infeasible":
        return 1, believed_infeasible(body, spec)
    if status == 422 and kind == "urn:pdc-gains:problem:undecided":
        print(f"undecided (not infeasible): {body.get('reason') or body.get('detail')}", file=sys.stderr)
        return 1, {"undecided": True, "reason": body.get("reason"), "tried": body.get("tried")}
    detail = body.get("detail") if isinstance(body, dict) else None
    raise Rejected(f"the service answered {status} ({kind}): {detail}")


def believed_infeasible(body, spec):
    """The report of a 422 infeasible: proven (re-checked, and about this request) or refused."""
    try:
        bound = recheck_refutation(body)
        refutation_applies(body["refutation"], spec)
    except NotProven as e:
        print(f"refused: the service says infeasible, but that is not proven: {e}", file=sys.stderr)
        return {"infeasible": "not_proven", "reason": str(e)}
    except (KeyError, TypeError, IndexError, AttributeError, ValueError) as e:
        reason = f"the request or the refutation is malformed ({e.__class__.__name__}: {e})"
        print(f"refused: the service says infeasible, but that is not proven: {reason}", file=sys.stderr)
        return {"infeasible": "not_proven", "reason": reason}
    report = proven_report(body, bound)
    print(f"proven infeasible: {report['statement']} (re-checked exactly: bound {float(bound):.9g})",
          file=sys.stderr)
    return dict(report, infeasible="proven")


def check_refutation_file(path):
    """--check-refutation FILE: 0 proven, 1 not proven, 2 unreadable."""
    try:
        with open(path, encoding="utf-8") as fh:
            body = json.load(fh)
    except (OSError, ValueError, RecursionError) as e:
        print(f"error: --check-refutation {path}: {e}", file=sys.stderr)
        return 2
    try:
        bound = recheck_refutation(body)
    except NotProven as e:
        print(json.dumps({"refutation": "not_proven", "reason": str(e)}))
        print(f"not proven: {e}", file=sys.stderr)
        return 1
    report = proven_report(body, bound)
    print(json.dumps(report))
    print(f"proven: {report['statement']} (re-checked exactly: bound {float(bound):.9g})", file=sys.stderr)
    return 0


def deadline_seconds(text):
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number of seconds")
    if not 0 < value <= MAX_DEADLINE_S:
        raise argparse.ArgumentTypeError(f"{text} s: the deadline is above 0 and at most {MAX_DEADLINE_S} s")
    return value


def run_cases(args, table):
    if not args.cases:
        return command(table, args.v_r, args.w_r, args.e)
    with open(args.cases) as fh:
        cases = json.load(fh)
    return [command(table, c["v_r"], c["w_r"], c["e"]) for c in cases]


def finite(v, what):
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ValueError(f"{what} = {v!r} is not a finite number")
    return float(v)


def pose_of(v, what, check=finite):
    if not isinstance(v, list) or len(v) != 3:
        raise ValueError(f"{what} = {json.dumps(v)} is not [x, y, theta]")
    return [check(x, f"{what}[{i}]") for i, x in enumerate(v)]


def measured_number(v, what):
    """A measurement's number: any JSON number (NaN and infinities included: the runtime rejects them)."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ValueError(f"{what} = {v!r} is not a number")
    return float(v)


def run_file(path, table):
    """--run FILE: the runtime's output for every step (see the usage), or Rejected when the
    runtime refuses the table at this control period."""
    with open(path) as fh:
        run = json.load(fh)
    if not isinstance(run, dict) or not isinstance(run.get("steps"), list) or not run["steps"]:
        raise ValueError('a run is a JSON object {"control_period": T, "steps": [a step, ...]}')
    period = finite(run.get("control_period"), "control_period")
    steps = []
    for k, s in enumerate(run["steps"]):
        r, m = s["reference"], s["measurement"]
        reference = (pose_of(r["pose"], f"steps[{k}].reference.pose"),
                     finite(r["v_r"], f"steps[{k}].reference.v_r"), finite(r["w_r"], f"steps[{k}].reference.w_r"))
        if m is not None:
            m = (pose_of(m["pose"], f"steps[{k}].measurement.pose", measured_number),
                 measured_number(m["age"], f"steps[{k}].measurement.age"))
        steps.append((reference, m))
    if steps[0][1] is None:
        raise ValueError("the first step's measurement starts the runtime: it cannot be null")
    try:
        runtime = Runtime(runtime_config(table), period, steps[0][1][0], steps[0][1][1], steps[0][0])
    except RuntimeRefused as e:
        raise Rejected(f"runtime: {e}")
    return [runtime.step(m, r) for r, m in steps]


def claim_of(table):
    guarantee = table.get("guarantee")
    claim = guarantee.get("claim") if isinstance(guarantee, dict) else None
    if not isinstance(claim, str):
        return "none: the table was made before guarantees were stated (it does not say what its proof covers)"
    return f"[{table.get('verdict')}] {claim}"


def main(argv):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument("--base", help="service URL (with --profile)")
    src.add_argument("--table", help="a file with the compact JWS (or the GET JSON document)")
    src.add_argument("--check-refutation", metavar="FILE",
                     help="re-check a 422 infeasible body (or `pdc-gains synth`'s infeasible output) "
                          "exactly; exit 0 proven, 1 not proven, 2 unreadable")
    ap.add_argument("--profile")
    ap.add_argument("--create", metavar="SPEC.json",
                    help="with --base: POST the specification to /v1/gain-tables (a write token in "
                         "--token-file); a 422 infeasible is re-checked exactly before it is believed")
    ap.add_argument("--ca-file", help="PEM CA certificates that sign an https:// service's certificate "
                                      "(default: the system's)")
    ap.add_argument("--jwks", help="the pinned JWKS file shipped with the robot (required to run a table)")
    ap.add_argument("--cache", help="the last verified table (with --base): written after each "
                                    "verified fetch, run when the service is unreachable, too slow, "
                                    "too large, or answers 5xx, 408, 429 or 401")
    ap.add_argument("--token-file", help="a file with one bearer token, sent with the fetch (for a "
                                         "service run with --require-token-for-reads)")
    ap.add_argument("--deadline", type=deadline_seconds, default=DEFAULT_DEADLINE_S, metavar="SECONDS",
                    help=f"total time of one fetch attempt: connect, TLS, head and body (default "
                         f"{DEFAULT_DEADLINE_S} s, at most {MAX_DEADLINE_S} s); answers above "
                         f"{MAX_ANSWER_BYTES // (1024 * 1024)} MiB are abandoned")
    ap.add_argument("--allow-expired", action="store_true")
    ap.add_argument("--require-covered", action="store_true",
                    help="refuse a table whose verdict is not \"covered\" (its proof does not reach the "
                         "requested initial error) or that states no guarantee; coverage is re-proven exactly")
    ap.add_argument("--v-r", type=float)
    ap.add_argument("--w-r", type=float)
    ap.add_argument("--e", type=float, nargs=3, metavar=("EX", "EY", "ETHETA"))
    ap.add_argument("--cases", help="JSON list of {v_r, w_r, e}")
    ap.add_argument("--run", metavar="FILE",
                    help="run the robot's runtime over FILE's control periods: {control_period, steps: "
                         "[{reference: {pose, v_r, w_r}, measurement: {pose, age} or null}, ...]}")
    args = ap.parse_args(argv)
    if args.check_refutation:
        return check_refutation_file(args.check_refutation)
    if args.create:
        if not args.base or args.profile:
            ap.error("--create goes with --base, without --profile")
        return create_main(args)
    if args.jwks is None:
        ap.error("the following arguments are required: --jwks")
    if args.base and not args.profile:
        ap.error("--base needs --profile")
    if args.cache and not args.base:
        ap.error("--cache goes with --base")
    if args.token_file and not args.base:
        ap.error("--token-file goes with --base")
    if args.run is not None and (args.cases is not None or args.v_r is not None or args.w_r is not None
                                 or args.e is not None):
        ap.error("--run goes without --cases, --v-r, --w-r and --e")
    if args.run is None and args.cases is None and (args.v_r is None or args.w_r is None or args.e is None):
        ap.error("give --v-r, --w-r and --e, or --cases, or --run")
    try:
        keys = load_jwks(args.jwks)
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as e:
        print(f"error: --jwks {args.jwks}: {e}", file=sys.stderr)
        return 2
    try:
        token = read_bearer_token(args.token_file) if args.token_file else None
    except (OSError, ValueError) as e:
        print(f"error: --token-file {args.token_file}: {e}", file=sys.stderr)
        return 2
    try:
        kid, table, source = start_up(args, keys, token)
    except (requests.RequestException, OSError, ValueError) as e:
        print(json.dumps({"accepted": False, "reason": f"input: cannot get or read the table: {e}"}))
        print(f"rejected: cannot get or read the table: {e}", file=sys.stderr)
        return 1
    except Rejected as e:
        print(json.dumps({"accepted": False, "reason": str(e)}))
        print(f"rejected: {e}", file=sys.stderr)
        return 1
    print(f"claim: {claim_of(table)}", file=sys.stderr)
    if args.run is not None:
        try:
            steps = run_file(args.run, table)
        except Rejected as e:
            print(json.dumps({"accepted": False, "reason": str(e)}))
            print(f"rejected: {e}", file=sys.stderr)
            return 1
        except (OSError, ValueError, KeyError, TypeError, IndexError, AttributeError) as e:
            print(f"error: --run {args.run}: {e.__class__.__name__}: {e}", file=sys.stderr)
            return 2
        print(json.dumps({"accepted": True, "table_id": table["id"], "kid": kid, "source": source, "steps": steps}))
        return 0
    try:
        u = run_cases(args, table)
    except (OSError, ValueError, KeyError, TypeError, IndexError) as e:
        print(f"error: --cases {args.cases}: {e}", file=sys.stderr)
        return 2
    print(json.dumps({"accepted": True, "table_id": table["id"], "kid": kid, "source": source, "u": u}))
    return 0


def create_main(args):
    try:
        token = read_bearer_token(args.token_file) if args.token_file else None
    except (OSError, ValueError) as e:
        print(f"error: --token-file {args.token_file}: {e}", file=sys.stderr)
        return 2
    try:
        code, report = create_table(args, token)
    except (OSError, ValueError) as e:
        print(f"error: --create {args.create}: {e}", file=sys.stderr)
        return 2
    except (Unavailable, Rejected) as e:
        print(json.dumps({"accepted": False, "reason": str(e)}))
        print(f"rejected: {e}", file=sys.stderr)
        return 1
    print(json.dumps(report))
    return code


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
