#!/usr/bin/env python3
"""Reference robot-side client of pdc-gains: fetch, verify, and run a signed gain table.

At start-up a robot fetches its profile's table as a compact JWS
(GET /v1/profiles/{name}/gain-table, Accept: application/jose), verifies it against the JWKS file
shipped with the robot (pinned keys, looked up by the header's kid; the service's JWKS is never
trusted at run time), re-checks the certificate from the table's own matrices, refuses an expired
table, and only then evaluates the PDC law. Only PyPI packages: requests and cryptography.

Usage:
  client.py --base URL --profile NAME --jwks JWKS.json [--allow-expired] CASES
  client.py --table TABLE.jws --jwks JWKS.json [--allow-expired] CASES
CASES is either --v-r V --w-r W --e EX EY ETHETA, or --cases FILE (a JSON list of
{"v_r": .., "w_r": .., "e": [ex, ey, etheta]}).

Prints JSON {"table_id", "kid", "u": [v, w]} (a list of them for --cases) and exits 0; a rejected
table prints {"accepted": false, "reason": ...} and exits 1; bad usage exits 2.

The memberships and the law are exactly those of core/src/controller.rs:
  premises n = (w_r, v_r*sinc(e_theta), e_y, e_x), grades g_p = clamp((n_p - lo_p)/(hi_p - lo_p), 0, 1),
  h_i = prod_p (b_p ? g_p : 1 - g_p) with k = i - 1 = b1 b2 b3 b4 (b1 the most significant bit),
  u = (v_r cos(e_theta), w_r) - sum_i h_i F_i e.
"""
import argparse
import base64
import datetime
import json
import math
import sys

import requests
from cryptography.exceptions import InvalidSignature
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PublicKey

RULES = 16
MARGIN = 1e-6  # the certificate's claimed margin (src/certificate.rs CERTIFIED_MARGIN)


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
    except ValueError as e:
        raise Rejected(f"format: the header is not base64url JSON ({e})")
    if header.get("alg") not in ("EdDSA", "Ed25519"):
        raise Rejected(f"algorithm: {header.get('alg')!r} (accepted: EdDSA, Ed25519)")
    kid = header.get("kid")
    if kid not in keys:
        raise Rejected(f"key: signed by an unknown key {kid} (pinned: {', '.join(keys)})")
    try:
        keys[kid].verify(b64url_decode(parts[2]), f"{parts[0]}.{parts[1]}".encode())
    except (InvalidSignature, ValueError):
        raise Rejected("signature: the Ed25519 signature does not verify: altered or forged")
    return kid, b64url_decode(parts[1])


# --- expiry ----------------------------------------------------------------------------------

def parse_rfc3339(text):
    t = datetime.datetime.fromisoformat(text.replace("Z", "+00:00").replace("z", "+00:00"))
    if t.tzinfo is None:
        raise ValueError("no UTC offset")
    return t


def check_expiry(table, allow_expired, now=None):
    not_after = table.get("not_after")
    if not_after is None:
        return
    now = now or datetime.datetime.now(datetime.timezone.utc)
    try:
        limit = parse_rfc3339(not_after)
    except ValueError as e:
        raise Rejected(f"expiry: not_after {not_after!r} is not RFC 3339 ({e})")
    if now > limit and not allow_expired:
        raise Rejected(f"expiry: expired at {not_after} (now {now.isoformat()})")


# --- the certificate, re-checked in plain Python ---------------------------------------------

def sinc(x):
    return 1.0 - x * x / 6.0 if abs(x) < 1e-8 else math.sin(x) / x


def matmul(a, b):
    return [[sum(a[i][k] * b[k][j] for k in range(len(b))) for j in range(len(b[0]))] for i in range(len(a))]


def transpose(a):
    return [list(r) for r in zip(*a)]


def add(*ms):
    return [[sum(m[i][j] for m in ms) for j in range(len(ms[0][0]))] for i in range(len(ms[0]))]


def scale(a, s):
    return [[x * s for x in r] for r in a]


def sub(a, b):
    return add(a, scale(b, -1.0))


def at_least(m, margin):
    """Whether the symmetric part of m is >= margin * I (Cholesky of sym(m) - margin I)."""
    n = len(m)
    s = [[0.5 * (m[i][j] + m[j][i]) - (margin if i == j else 0.0) for j in range(n)] for i in range(n)]
    l = [[0.0] * n for _ in range(n)]
    for j in range(n):
        d = s[j][j] - sum(l[j][k] ** 2 for k in range(j))
        if not d > 0.0:
            return False
        l[j][j] = math.sqrt(d)
        for i in range(j + 1, n):
            l[i][j] = (s[i][j] - sum(l[i][k] * l[j][k] for k in range(j))) / l[j][j]
    return True


def at_most_minus(m, margin):
    return at_least(scale(m, -1.0), margin)


def polytope(spec):
    vb, eb = spec["velocity_bounds"], spec["error_box"]
    premises = [
        ("w_r", -vb["w_max"], vb["w_max"]),
        ("v_r_sinc_e_theta", vb["v_min"] * sinc(eb["theta"]), vb["v_max"]),
        ("e_y", -eb["y"], eb["y"]),
        ("e_x", -eb["x"], eb["x"]),
    ]
    vertices = []
    for k in range(RULES):
        upper = [bool(k & 8), bool(k & 4), bool(k & 2), bool(k & 1)]
        w, mu, e_y, e_x = (p[2] if up else p[1] for p, up in zip(premises, upper))
        a = [[0.0, w, 0.0], [-w, 0.0, mu], [0.0, 0.0, 0.0]]
        b = [[-1.0, e_y], [0.0, -e_x], [0.0, -1.0]]
        vertices.append((a, b))
    return premises, vertices


def tuan(y, what):
    """Tuan's relaxation: Y_ii <= -m I and 2/(r-1) Y_ii + Y_ij + Y_ji <= -m I for i != j."""
    w = 2.0 / (RULES - 1)
    for i in range(RULES):
        if not at_most_minus(y(i, i), MARGIN):
            raise Rejected(f"certificate: {what} fails at Y_{i + 1},{i + 1}")
    for i in range(RULES):
        for j in range(RULES):
            if i != j and not at_most_minus(add(scale(y(i, i), w), y(i, j), y(j, i)), MARGIN):
                raise Rejected(f"certificate: {what} fails at pair Y_{i + 1},{j + 1}")


def check_certificate(table):
    spec = table["specification"]
    premises, vertices = polytope(spec)
    for (name, lo, hi), p in zip(premises, table["membership"]["premises"]):
        if p["name"] != name or abs(p["lo"] - lo) > 1e-12 * max(1.0, abs(lo)) or abs(p["hi"] - hi) > 1e-12 * max(1.0, abs(hi)):
            raise Rejected(f"premise_bounds: {p} is not the polytope's ({name}, {lo}, {hi})")
    f = table["controller"]["gains"]
    x = table["controller"]["lyapunov_x"]
    k = table["observer"]["gains"]
    p = table["observer"]["lyapunov_p"]
    if len(f) != RULES or len(k) != RULES:
        raise Rejected("matrices: 16 controller and 16 observer gains are required")
    gamma = spec["decay_rate"]
    sigma2 = spec["input_limit"]["sigma_squared"]
    e0 = spec["input_limit"]["initial_error"]
    alpha = spec["observer"]["decay_rate"]
    # Lemma 1: Y_ij = (A_i - B_i F_j) X + X (A_i - B_i F_j)' + gamma X.
    if not at_least(x, MARGIN):
        raise Rejected("certificate: X > 0 fails")

    def y1(i, j):
        a, b = vertices[i]
        g = matmul(sub(a, matmul(b, f[j])), x)
        return add(g, transpose(g), scale(x, gamma))

    tuan(y1, "Lemma 1")
    # Lemma 2: [1 e0'; e0 X] >= 0 and [X X F_i'; F_i X sigma^2 I] >= 0.
    init = [[1.0] + list(e0)] + [[e0[r]] + list(x[r]) for r in range(3)]
    if not at_least(init, MARGIN):
        raise Rejected("certificate: Lemma 2 initial error fails")
    for i in range(RULES):
        fx = matmul(f[i], x)
        xf = transpose(fx)
        block = [list(x[r]) + list(xf[r]) for r in range(3)]
        block += [list(fx[r]) + [sigma2 if c == r else 0.0 for c in range(2)] for r in range(2)]
        if not at_least(block, MARGIN):
            raise Rejected(f"certificate: Lemma 2 input fails at rule {i + 1}")
    # Lemma 3: P (A_i - K_j) + (A_i - K_j)' P + 2 alpha P < 0.
    if not at_least(p, MARGIN):
        raise Rejected("certificate: P > 0 fails")

    def y3(i, j):
        g = matmul(p, sub(vertices[i][0], k[j]))
        return add(g, transpose(g), scale(p, 2.0 * alpha))

    tuan(y3, "Lemma 3")
    if table.get("certificate", {}).get("holds") is not True:
        raise Rejected("certificate: the table itself says it is not certified")


def verified_table(token, keys, allow_expired):
    kid, payload = verify_signature(token, keys)
    try:
        table = json.loads(payload)
    except ValueError as e:
        raise Rejected(f"payload: not JSON ({e})")
    check_certificate(table)
    check_expiry(table, allow_expired)
    return kid, table


# --- the controller, exactly as core/src/controller.rs -----------------------------------------------

def memberships(bounds, v_r, w_r, e):
    n = [w_r, v_r * sinc(e[2]), e[1], e[0]]
    g = [min(max((n[p] - lo) / (hi - lo), 0.0), 1.0) for p, (lo, hi) in enumerate(bounds)]
    h = [0.0] * RULES
    h[0] = 1.0
    length = 1
    for gp in g:  # b1 the most significant bit: premise by premise, doubling the list
        for k in reversed(range(length)):
            h[2 * k + 1] = h[k] * gp
            h[2 * k] = h[k] * (1.0 - gp)
        length *= 2
    return h


def command(table, v_r, w_r, e):
    bounds = [(p["lo"], p["hi"]) for p in table["membership"]["premises"]]
    h = memberships(bounds, v_r, w_r, e)
    blended = [[0.0] * 3 for _ in range(2)]
    for fi, hi in zip(table["controller"]["gains"], h):
        for r in range(2):
            for c in range(3):
                blended[r][c] = blended[r][c] + fi[r][c] * hi
    u_b = [-(blended[r][0] * e[0] + blended[r][1] * e[1] + blended[r][2] * e[2]) for r in range(2)]
    return [v_r * math.cos(e[2]) + u_b[0], w_r + u_b[1]]


# --- start-up --------------------------------------------------------------------------------

def fetch(base, profile):
    r = requests.get(f"{base.rstrip('/')}/v1/profiles/{profile}/gain-table",
                     headers={"Accept": "application/jose"}, timeout=30)
    r.raise_for_status()
    if not r.headers.get("Content-Type", "").startswith("application/jose"):
        raise Rejected(f"format: expected application/jose, got {r.headers.get('Content-Type')}")
    return r.text


def main(argv):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument("--base", help="service URL (with --profile)")
    src.add_argument("--table", help="a file with the compact JWS (or the GET JSON document)")
    ap.add_argument("--profile")
    ap.add_argument("--jwks", required=True, help="the pinned JWKS file shipped with the robot")
    ap.add_argument("--allow-expired", action="store_true")
    ap.add_argument("--v-r", type=float)
    ap.add_argument("--w-r", type=float)
    ap.add_argument("--e", type=float, nargs=3, metavar=("EX", "EY", "ETHETA"))
    ap.add_argument("--cases", help="JSON list of {v_r, w_r, e}")
    args = ap.parse_args(argv)
    if args.base and not args.profile:
        ap.error("--base needs --profile")
    if args.cases is None and (args.v_r is None or args.w_r is None or args.e is None):
        ap.error("give --v-r, --w-r and --e, or --cases")
    try:
        keys = load_jwks(args.jwks)
    except (OSError, ValueError, KeyError, TypeError) as e:
        print(f"error: --jwks {args.jwks}: {e}", file=sys.stderr)
        return 2
    try:
        if args.base:
            token = fetch(args.base, args.profile)
        else:
            with open(args.table) as fh:
                token = fh.read().strip()
            if token.startswith("{"):
                token = json.loads(token)["jws"]
        kid, table = verified_table(token, keys, args.allow_expired)
    except (requests.RequestException, OSError, ValueError, KeyError) as e:
        print(json.dumps({"accepted": False, "reason": f"input: cannot get or read the table: {e}"}))
        print(f"rejected: cannot get or read the table: {e}", file=sys.stderr)
        return 1
    except Rejected as e:
        print(json.dumps({"accepted": False, "reason": str(e)}))
        print(f"rejected: {e}", file=sys.stderr)
        return 1
    out = {"accepted": True, "table_id": table["id"], "kid": kid}
    if args.cases:
        with open(args.cases) as fh:
            cases = json.load(fh)
        out["u"] = [command(table, c["v_r"], c["w_r"], c["e"]) for c in cases]
    else:
        out["u"] = command(table, args.v_r, args.w_r, args.e)
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
