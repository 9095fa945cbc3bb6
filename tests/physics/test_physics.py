#!/usr/bin/env python3
"""Physics in the loop: a signed gain table driving a differential-drive robot in MuJoCo.

Starts `pdc-gains serve` on 127.0.0.1:0 (temporary data dir and token, stopped at the end), asks
it for the paper-feasible table (fixtures/paper-feasible/request.json) with the default robot
part (`"simulation": {"robot": {}}`: 10 ms control period, 30 ms wheel servos). Fetches the table
(the JWS and the document) and its C header, compiles the C runtime (examples/c/pdc_controller.c)
with that header and tests/physics/pdc_shim.c into a shared library, loads it with ctypes and
checks that the numbers it was compiled with are the signed payload's, bit for bit (the JWS
signature itself is checked elsewhere: tests/python/verify_jws.py, `pdc-gains verify`).

The robot is tests/physics/diff_drive.xml: a box chassis on a free joint, two wheels on velocity
servos, a frictionless caster, 1 ms physics steps. Its wheel-speed servo's time constant is
measured with steps of v and of w and its kv calibrated so that their mean is the robot part's
actuator_time_constant (0.03 s when the table has no robot part). Every control period (the
table's) the runtime gets the chassis pose of tau = 0.132 s earlier with the verification's
noise (seeded), and its (v, w) becomes the wheel speeds (v -/+ w track/2) / r.

The reference is the one the table was verified on, replayed: `verification.reference` names its
source and slow-down; its request (or the paper's, fixtures/trajectory/paper-1.73m.json, for the
source `paper`) is planned by POST /v1/trajectories with samples every control period x slow_down
(in planned time), which slowed are exactly the control instants (speeds times slow_down).

Per case (ideal, raw_delayed, ts_observer, predictor: the verification's four loops, the TS
observer and the direct feedback set up in the shim), the MuJoCo run's tracking-phase RMS position
error (the run's second half, sampled at the control instants, as the verification's
rms_position_error_tracking) is printed beside the verification's (its nominal scenario, and p50
/ p95 over its scenarios), and the TS observer / predictor ratio for both. The same table then
drives a heavier, slower robot (1.3 x the mass and inertia, the servo's time constant doubled)
and the margin it keeps is reported: tracking RMS, time outside the error box, max |u_B| against
sqrt(sigma^2).

The same loop also runs on the verification's own plant, the unicycle (exactly integrated by the
C runtime's pdc_unicycle_step) at the delay the verification simulated, and on that unicycle
behind a first-order lag of the robot part's time constant on v and w (what the robot part
models). The first checks this harness: without a robot part, its ideal case must be the
verification's to 1e-6 and its predictor case within the factor (another noise draw).

Asserted: the library's numbers are the signed table's; the runtime accepts the table's period
(pdc_runtime_init, in every loop); the reference replays the verification's; the servo's time
constants are 25 to 35 ms (the heavy robot's twice the default's); the harness checks above (for
a table without a robot part); the predictor's MuJoCo run tracks (reaches the tracking phase
inside the divergence bound); the table records its robot part; and its predictor tracking RMS
and the verification's agree within a factor of 1.5. The whole run must take at most 120 s.

Usage: test_physics.py --bin target/debug/pdc-gains [--keep DIR]. Prints "physics: N passed, N
failed" last; exit 0 only when nothing failed.
"""
import argparse
import base64
import ctypes
import json
import math
import os
import shutil
import struct
import subprocess
import sys
import tempfile
import threading
import time
import urllib.error
import urllib.request

import mujoco
import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
HERE = os.path.join(ROOT, "tests", "physics")
MJCF = os.path.join(HERE, "diff_drive.xml")
REQUEST = os.path.join(ROOT, "fixtures", "paper-feasible", "request.json")
PAPER_TRAJECTORY = os.path.join(ROOT, "fixtures", "trajectory", "paper-1.73m.json")

# The shim's loops (pdc_shim.c).
SHIM_TABLE, SHIM_TS_OBSERVER, SHIM_DIRECT = 0, 1, 2
# pdc_controller.h's flags.
FLAG_OUTSIDE = 1
# The robot part's defaults, as the lead specified them (used when the table has none).
DEFAULT_ROBOT = {
    "control_period": 0.01,
    "actuator_time_constant": 0.03,
    "track_width": 0.3,
    "wheel_radius": 0.05,
    "wheel_speed_limit": None,
}
# The heavier, slower robot: masses and inertias times this, the servo's time constant times
# SLOWER (kv times HEAVIER / SLOWER: the time constant is the inertia at the wheel over kv).
HEAVIER, SLOWER = 1.3, 2.0
# The verification's divergence bound (core/src/simulation/metrics.rs): 10 x the error box.
DIVERGENCE_BOX_MULTIPLE = 10.0
# The acceptance's factor between the MuJoCo run's and the verification's predictor tracking RMS.
AGREEMENT_FACTOR = 1.5
WALL_LIMIT = 120.0
HTTP_TIMEOUT = 120

checks = []


def check(name, ok, detail=""):
    checks.append((name, bool(ok)))
    print(f"physics: {'ok  ' if ok else 'FAIL'} {name}{': ' + detail if detail else ''}", flush=True)


# ---------------------------------------------------------------- the service


class Service:
    """`pdc-gains serve` on 127.0.0.1:0 with a temporary data dir and an owner-only token file."""

    def __init__(self, binary, work):
        self.token = os.urandom(16).hex()
        token_file = os.path.join(work, "token")
        fd = os.open(token_file, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        with os.fdopen(fd, "w") as f:
            f.write(f"physics {self.token}\n")
        self.log_path = os.path.join(work, "server.log")
        self.log = open(self.log_path, "w")
        env = dict(os.environ, NO_COLOR="1")
        self.proc = subprocess.Popen(
            [binary, "serve", "--listen", "127.0.0.1:0", "--data-dir", os.path.join(work, "data"),
             "--api-token-file", token_file],
            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env, text=True)
        found = threading.Event()
        self.base = None

        def pump():
            for line in self.proc.stderr:
                self.log.write(line)
                self.log.flush()
                if self.base is None and "listening on " in line:
                    addr = line.split("listening on ")[1].split()[0]
                    self.base = f"http://{addr}"
                    found.set()

        threading.Thread(target=pump, daemon=True).start()
        if not found.wait(30):
            self.stop()
            raise RuntimeError(f"the service did not start (log: {self.log_path})")

    def stop(self):
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(20)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(10)

    def request(self, method, path, body=None, accept="application/json"):
        data = None if body is None else json.dumps(body).encode()
        req = urllib.request.Request(self.base + path, data=data, method=method, headers={
            "Authorization": f"Bearer {self.token}", "Content-Type": "application/json", "Accept": accept})
        try:
            with urllib.request.urlopen(req, timeout=HTTP_TIMEOUT) as r:
                return r.status, r.read()
        except urllib.error.HTTPError as e:
            return e.code, e.read()


def get_table(service):
    """The paper-feasible table with the default robot part (`simulation.robot`)."""
    with open(REQUEST) as f:
        request = json.load(f)
    started = time.monotonic()
    status, body = service.request("POST", "/v1/gain-tables", dict(request, simulation={"robot": {}}))
    how = 'fixtures/paper-feasible/request.json with "simulation": {"robot": {}}'
    if status not in (200, 201):
        raise RuntimeError(f"POST /v1/gain-tables answered {status}: {body[:2000]!r}")
    made = json.loads(body)
    print(f"physics: table {made['id']} ({how}) made in {time.monotonic() - started:.1f} s", flush=True)
    status, body = service.request("GET", f"/v1/gain-tables/{made['id']}")
    assert status == 200, (status, body[:500])
    document = json.loads(body)
    status, header = service.request("GET", f"/v1/gain-tables/{made['id']}?format=c-header", accept="text/x-c")
    assert status == 200, (status, header[:500])
    return document, header, how


def signed_payload(document):
    """The JWS payload (the signed bytes) as JSON; the document's table must be it."""
    payload = document["jws"].split(".")[1]
    signed = json.loads(base64.urlsafe_b64decode(payload + "=" * (-len(payload) % 4)))
    table = document["table"]
    if isinstance(table, str):
        table = json.loads(table)
    return signed, table == signed


def robot_part(table):
    for where in (table.get("specification", {}), table.get("verification", {})):
        if isinstance(where, dict) and isinstance(where.get("robot"), dict):
            return where["robot"]
    return None


# ---------------------------------------------------------------- the C runtime


def build_shim(header, table_id, work):
    name = f"pdc_gains_{table_id}.h"
    with open(os.path.join(work, name), "wb") as f:
        f.write(header)
    lib = os.path.join(work, "libpdc_shim.so")
    cc = os.environ.get("CC", "cc")
    cmd = [cc, "-std=c99", "-O2", "-shared", "-fPIC", f'-DPDC_TABLE_HEADER="{name}"', "-I", work,
           "-I", os.path.join(ROOT, "examples", "c"), os.path.join(HERE, "pdc_shim.c"),
           os.path.join(ROOT, "examples", "c", "pdc_controller.c"), "-lm", "-o", lib]
    subprocess.run(cmd, check=True)
    so = ctypes.CDLL(lib)
    d3 = ctypes.POINTER(ctypes.c_double)
    so.shim_rules.restype = ctypes.c_int
    so.shim_numbers.argtypes = [d3, d3, d3, d3, d3]
    so.shim_init.argtypes = [ctypes.c_int, ctypes.c_double, d3, ctypes.c_double, d3]
    so.shim_init.restype = ctypes.c_int
    so.shim_step.argtypes = [d3, ctypes.c_double, d3, ctypes.c_double, ctypes.c_double, d3]
    so.shim_step.restype = ctypes.c_int
    so.pdc_tracking_error.argtypes = [d3, d3, d3]
    so.pdc_unicycle_step.argtypes = [d3, d3, d3, ctypes.c_double, d3]
    so.pdc_runtime_error.argtypes = [ctypes.c_int]
    so.pdc_runtime_error.restype = ctypes.c_char_p
    return so


def bits(x):
    return struct.pack("<d", float(x))


def same_bits(a, b):
    a, b = np.asarray(a, dtype=float).ravel(), np.asarray(b, dtype=float).ravel()
    return a.shape == b.shape and all(bits(x) == bits(y) for x, y in zip(a, b))


def check_numbers(so, table, period):
    """The numbers the library was compiled with against the signed payload, bit for bit (the
    control period against the robot part's, else the verification's step)."""
    rules = so.shim_rules()
    scalars = (ctypes.c_double * 4)()
    f = (ctypes.c_double * (rules * 6))()
    k = (ctypes.c_double * (rules * 9))()
    lo, hi = (ctypes.c_double * 4)(), (ctypes.c_double * 4)()
    so.shim_numbers(scalars, f, k, lo, hi)
    premises = table["membership"]["premises"]
    wanted = {
        "F": (list(f), table["controller"]["gains"]),
        "K": (list(k), table["observer"]["gains"]),
        "premise lo": (list(lo), [p["lo"] for p in premises]),
        "premise hi": (list(hi), [p["hi"] for p in premises]),
        "control period": (scalars[0], period),
        "tau": (scalars[1], table["predictor"]["tau"]),
        "sigma^2": (scalars[2], table["specification"]["input_limit"]["sigma_squared"]),
        "predictor gain": (scalars[3], table["predictor"]["gain"] or 0.0),
    }
    wrong = [name for name, (a, b) in wanted.items() if not same_bits(a, b)]
    check("the C library's numbers are the signed table's, bit for bit", not wrong,
          f"{rules} rules of F and K, premise bounds, period, tau, sigma^2, l" if not wrong
          else "differ: " + ", ".join(wrong))
    return {"control_period": scalars[0], "tau": scalars[1], "sigma_squared": scalars[2],
            "predictor_gain": scalars[3]}


# ---------------------------------------------------------------- the reference


def reference_samples(service, table, period):
    """The verification's reference at every control instant: (t, x, y, theta, v, w) rows."""
    choice = table["verification"]["reference"]
    slow = choice["slow_down"]
    if choice.get("request"):
        request, source = choice["request"], "verification.reference.request"
    elif choice["source"] == "given":
        request, source = table["specification"]["trajectory"], "the specification's trajectory"
    elif choice["source"] == "paper":
        with open(PAPER_TRAJECTORY) as f:
            request, source = json.load(f), "fixtures/trajectory/paper-1.73m.json (source paper)"
    else:
        raise RuntimeError(f"no way to replay a reference of source {choice['source']!r}")
    request = dict(request, sample_period=period * slow)
    status, body = service.request("POST", "/v1/trajectories", request)
    if status != 200:
        raise RuntimeError(f"POST /v1/trajectories answered {status}: {body[:1000]!r}")
    samples = json.loads(body)["samples"]
    rows = np.array([[k * period, s["x"], s["y"], s["theta"], s["v"] * slow, s["w"] * slow]
                     for k, s in enumerate(samples)])
    duration = table["verification"]["duration"]
    expected = math.ceil(duration / period - 1e-9) + 1
    ok = len(rows) == expected and abs((len(rows) - 1) * period - duration) < period
    check("the reference replays the verification's", ok,
          f"{source} planned by POST /v1/trajectories, slowed by {slow:.6f} here (speeds x k, times / k): "
          f"{len(rows)} samples every {period} s over {duration:.3f} s (the verification's: {expected})")
    return rows, source


# ---------------------------------------------------------------- the robot


class Robot:
    """diff_drive.xml with its geometry from the robot part, masses scaled, kv set."""

    def __init__(self, robot, mass_scale=1.0, kv=None):
        self.m = mujoco.MjModel.from_xml_path(MJCF)
        m = self.m
        self.r, self.track = robot["wheel_radius"], robot["track_width"]
        self.limit = robot.get("wheel_speed_limit")
        body = lambda n: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, n)
        geom = lambda n: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, n)
        # The geometry the table's robot part names (the file's is the default robot's).
        for side, sign in (("left_wheel", 1.0), ("right_wheel", -1.0)):
            m.body_pos[body(side)][1] = sign * self.track / 2
            m.geom_size[geom(side)][0] = self.r
        caster = geom("caster")
        m.geom_pos[caster][2] = -(self.r - m.geom_size[caster][0])
        m.body_pos[body("chassis")][2] = self.r
        m.body_mass[:] *= mass_scale
        m.body_inertia[:] *= mass_scale
        self.kv = float(m.actuator_gainprm[0, 0]) if kv is None else kv
        m.actuator_gainprm[:, 0] = self.kv
        m.actuator_biasprm[:, 2] = -self.kv
        self.mass = float(sum(m.body_mass))
        self.d = mujoco.MjData(m)
        self.dt = m.opt.timestep
        self.torque_limit = float(m.actuator_forcerange[0, 1])
        self.max_torque = 0.0

    def place(self, x, y, theta):
        """At rest at (x, y, theta), settled on its wheels for 0.3 s; the clock at 0."""
        d = self.d
        mujoco.mj_resetData(self.m, d)
        d.qpos[0:3] = [x, y, self.r]
        d.qpos[3:7] = [math.cos(theta / 2), 0.0, 0.0, math.sin(theta / 2)]
        d.ctrl[:] = 0.0
        for _ in range(300):
            mujoco.mj_step(self.m, d)
        d.time = 0.0
        self.max_torque = 0.0

    def pose(self):
        q = self.d.qpos
        w, x, y, z = q[3], q[4], q[5], q[6]
        return (q[0], q[1], math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)))

    def command(self, v, w):
        half = w * self.track / 2
        left, right = (v - half) / self.r, (v + half) / self.r
        if self.limit is not None:
            left, right = (max(-self.limit, min(self.limit, s)) for s in (left, right))
        self.d.ctrl[0], self.d.ctrl[1] = left, right

    def step(self):
        mujoco.mj_step(self.m, self.d)
        self.max_torque = max(self.max_torque, abs(self.d.actuator_force[0]), abs(self.d.actuator_force[1]))

    def time_constants(self):
        """63.2 % rise times of the forward speed (a 0.1 m/s step) and the yaw rate (0.5 rad/s)."""
        out = []
        for v, w in ((0.1, 0.0), (0.0, 0.5)):
            self.place(0.0, 0.0, 0.0)
            self.command(v, w)
            target = v or w
            previous = 0.0
            for _ in range(1000):
                self.step()
                d = self.d
                heading = self.pose()[2]
                x = d.qvel[0] * math.cos(heading) + d.qvel[1] * math.sin(heading) if v else d.qvel[5]
                if x >= (1 - math.exp(-1)) * target:
                    # Linear between the two steps around the crossing.
                    level = (1 - math.exp(-1)) * target
                    dt = self.m.opt.timestep
                    out.append(d.time - dt + dt * (level - previous) / (x - previous))
                    break
                previous = x
            else:
                out.append(float("inf"))
        return out


class Unicycle:
    """The verification's plant in this loop's place: the unicycle integrated exactly over each
    1 ms step (pdc_unicycle_step), the command taken at once or, with `lag`, through a first-order
    lag of that time constant on v and w (what a table's robot part models)."""

    def __init__(self, so, lag=0.0):
        self.so, self.lag, self.dt = so, lag, 0.001
        self.q, self.u, self.cmd = (ctypes.c_double * 3)(), [0.0, 0.0], [0.0, 0.0]
        self.zero, self.next = (ctypes.c_double * 3)(), (ctypes.c_double * 3)()
        self.max_torque, self.torque_limit = 0.0, float("nan")

    def place(self, x, y, theta):
        self.q[:] = [x, y, theta]
        self.u, self.cmd = [0.0, 0.0], [0.0, 0.0]

    def pose(self):
        return (self.q[0], self.q[1], self.q[2])

    def command(self, v, w):
        self.cmd = [v, w]
        if self.lag == 0.0:
            self.u = [v, w]

    def step(self):
        if self.lag > 0.0:
            a = 1.0 - math.exp(-self.dt / self.lag)
            self.u = [u + a * (c - u) for u, c in zip(self.u, self.cmd)]
        self.so.pdc_unicycle_step(self.q, (ctypes.c_double * 2)(*self.u), self.zero, self.dt, self.next)
        self.q[:] = list(self.next)


def calibrate(robot_spec, target, mass_scale=1.0, kv_scale=1.0):
    """A robot whose mean v and w time constants are `target` (kv scaled once, then measured)."""
    probe = Robot(robot_spec, mass_scale)
    mean = sum(probe.time_constants()) / 2
    kv = probe.kv * mean / target
    robot = Robot(robot_spec, mass_scale, kv * kv_scale)
    return robot, robot.time_constants()


# ---------------------------------------------------------------- the loop


def run_loop(so, robot, refs, period, mode, delay, age, noise, seed, box, sigma_squared, start):
    """One closed loop: MuJoCo at 1 ms, the C runtime every control period."""
    dt = robot.dt
    per = round(period / dt)
    assert abs(per * dt - period) < 1e-12, "the control period is a whole number of physics steps"
    lag = round(delay / dt)
    rng = np.random.default_rng(seed)
    noisy = noise is not None

    def measure(q):
        if not noisy:
            return q
        p, h = noise["position_std"], noise["heading_std"]
        return (q[0] + rng.normal(0.0, p), q[1] + rng.normal(0.0, p), q[2] + rng.normal(0.0, h))

    robot.place(*start)
    history = [robot.pose()]
    arr = ctypes.c_double * 3
    first = measure(history[0])
    ref0 = arr(*refs[0][1:4])
    code = so.shim_init(mode, period, arr(*first), age, ref0)
    if code != 0:
        raise RuntimeError(f"pdc_runtime_init refused: {so.pdc_runtime_error(code).decode()}")
    out = (ctypes.c_double * 7)()
    e = arr()
    duration = (len(refs) - 1) * period
    tracking_from = 0.5 * duration
    n = 0
    sums = {"all": 0.0, "tracking": 0.0, "n": 0, "nt": 0}
    m = {"max_position_error": 0.0, "max_feedback_input": 0.0, "time_outside_error_box": 0.0,
         "time_over_input_limit": 0.0, "time_outside_premise_bounds": 0.0, "diverged_at": None}
    for k, (t, xr, yr, thr, vr, wr) in enumerate(refs):
        q = history[n]
        seen = first if n < lag else measure(history[n - lag])
        ref = arr(xr, yr, thr)
        flags = so.shim_step(arr(*seen), age, ref, vr, wr, out)
        so.pdc_tracking_error(ref, arr(*q), e)
        ex, ey, eth = e[0], e[1], e[2]
        if not all(map(math.isfinite, (ex, ey, eth))) or \
                abs(ex) > DIVERGENCE_BOX_MULTIPLE * box[0] or abs(ey) > DIVERGENCE_BOX_MULTIPLE * box[1]:
            m["diverged_at"] = t
            break
        pos2 = ex * ex + ey * ey
        sums["all"] += pos2
        sums["n"] += 1
        if t >= tracking_from:
            sums["tracking"] += pos2
            sums["nt"] += 1
        m["max_position_error"] = max(m["max_position_error"], math.sqrt(pos2))
        ub2 = out[2] ** 2 + out[3] ** 2
        m["max_feedback_input"] = max(m["max_feedback_input"], math.sqrt(ub2))
        if ub2 > sigma_squared:
            m["time_over_input_limit"] += period
        if abs(ex) > box[0] or abs(ey) > box[1] or abs(eth) > box[2]:
            m["time_outside_error_box"] += period
        if flags & FLAG_OUTSIDE:
            m["time_outside_premise_bounds"] += period
        robot.command(out[0], out[1])
        for _ in range(per):
            robot.step()
            history.append(robot.pose())
        n += per
    m["max_torque_share"] = robot.max_torque / robot.torque_limit
    m["rms_position_error"] = math.sqrt(sums["all"] / max(sums["n"], 1))
    m["rms_position_error_tracking"] = (
        math.sqrt(sums["tracking"] / sums["nt"]) if sums["nt"] and m["diverged_at"] is None else None)
    return m


def fmt(x, unit="mm", scale=1000.0):
    return "   -   " if x is None else f"{x * scale:7.3f} {unit}"


def ratio(a, b):
    return None if a is None or b in (None, 0.0) else a / b


def main():
    wall = time.monotonic()
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--bin", required=True, help="the pdc-gains binary")
    parser.add_argument("--keep", help="keep the header, the library, the table and the log here")
    args = parser.parse_args()
    work = tempfile.mkdtemp(prefix="pdc-physics-")
    try:
        return physics(args, work, wall)
    finally:
        if args.keep:
            os.makedirs(args.keep, exist_ok=True)
            for f in os.listdir(work):
                if f != "token" and os.path.isfile(os.path.join(work, f)):
                    shutil.copy(os.path.join(work, f), args.keep)
        shutil.rmtree(work, ignore_errors=True)


def physics(args, work, wall):
    service = None
    try:
        service = Service(os.path.abspath(args.bin), work)
        print(f"physics: service on {service.base}", flush=True)
        document, header, how = get_table(service)
        table, same = signed_payload(document)
        check("the served document's table is its JWS payload", same)
        with open(os.path.join(work, "table.json"), "w") as f:
            json.dump(document, f, indent=1)
        part = robot_part(table)
        robot_spec = dict(DEFAULT_ROBOT, **(part or {}))
        so = build_shim(header, document["id"], work)
        numbers = check_numbers(so, table, robot_spec["control_period"] if part is not None
                                else table["verification"]["step"])
        period = numbers["control_period"]
        verification = table["verification"]
        refs, source = reference_samples(service, table, period)
    finally:
        if service is not None:
            service.stop()
    print(f"physics: robot part: {json.dumps(part) if part is not None else 'none (the table has none)'}; "
          f"the MuJoCo robot: {json.dumps(robot_spec)}", flush=True)
    # The robots: the default one calibrated to the part's time constant, the heavier one slower.
    target = robot_spec["actuator_time_constant"]
    default, tc = calibrate(robot_spec, target)
    heavy, tc_heavy = calibrate(robot_spec, target, HEAVIER, 1.0 / SLOWER)
    print(f"physics: default robot {default.mass:.2f} kg, kv {default.kv:.4f} N m s/rad: servo time constant "
          f"{tc[0] * 1e3:.1f} ms on v, {tc[1] * 1e3:.1f} ms on w (mean calibrated to {target * 1e3:.0f} ms)")
    print(f"physics: heavier robot {heavy.mass:.2f} kg, kv {heavy.kv:.4f}: {tc_heavy[0] * 1e3:.1f} ms on v, "
          f"{tc_heavy[1] * 1e3:.1f} ms on w")
    check("the default robot's wheel-speed servo is first order at 25 to 35 ms", all(0.025 <= x <= 0.035 for x in tc),
          f"{tc[0] * 1e3:.1f} / {tc[1] * 1e3:.1f} ms")
    slower = [a / b for a, b in zip(tc_heavy, tc)]
    check("the heavier robot's servo is twice as slow", all(1.8 <= s <= 2.2 for s in slower),
          f"x {slower[0]:.2f} on v, x {slower[1]:.2f} on w")

    tau = numbers["tau"]
    noise = verification.get("noise")
    seed = int(noise["seed"]) if noise and noise.get("seed") is not None else 0
    ip = verification["initial_pose"]
    start = (ip["x"], ip["y"], ip["theta"])
    eb = table["specification"]["error_box"]
    box = (eb["x"], eb["y"], eb["theta"])
    sigma2 = numbers["sigma_squared"]
    own = SHIM_TABLE if tau > 0 else SHIM_TS_OBSERVER
    cases = {
        "ideal": (SHIM_DIRECT, 0.0, 0.0, None),
        "raw_delayed": (SHIM_DIRECT, tau, tau, noise),
        "ts_observer": (SHIM_TS_OBSERVER, tau, tau, noise),
        "predictor": (own, tau, tau, noise),
    }
    print(f"physics: poses delayed {tau} s (the verification simulated {verification['simulated_delay']} s), "
          f"noise {noise['position_std'] * 1e3:.1f} mm / {noise['heading_std']} rad (seed {seed}), control "
          f"period {period} s, {len(refs)} periods from ({start[0]:.4f}, {start[1]:.4f}, {start[2]:.4f})"
          if noise else f"physics: poses delayed {tau} s, no noise")
    runs = {}
    for name, (mode, delay, age, nz) in cases.items():
        began = time.monotonic()
        runs[name] = run_loop(so, default, refs, period, mode, delay, age, nz, seed, box, sigma2, start)
        runs[name]["seconds"] = time.monotonic() - began
    heavy_runs = {}
    for name in ("ts_observer", "predictor"):
        mode, delay, age, nz = cases[name]
        heavy_runs[name] = run_loop(so, heavy, refs, period, mode, delay, age, nz, seed, box, sigma2, start)
    # The same loop with the verification's own plant: the unicycle at the delay it simulated
    # (which checks this harness: its ideal case must be the verification's), and with the
    # robot part's first-order lag at tau (the model the robot part brings).
    simulated = verification["simulated_delay"]
    plain, lagged = {}, {}
    for name, (mode, delay, age, nz) in cases.items():
        d = simulated if delay else 0.0
        plain[name] = run_loop(so, Unicycle(so), refs, period, mode, d, d, nz, seed, box, sigma2, start)
        lagged[name] = run_loop(so, Unicycle(so, target), refs, period, mode, delay, age, nz, seed, box, sigma2,
                                start)

    spreads = (verification.get("scenarios") or {}).get("cases", {})
    print("physics: tracking-phase RMS position error (the run's second half, mm), per case: the verification's "
          "(nominal scenario, p50 and p95 over its scenarios); this loop on the unicycle (the verification's "
          f"plant, delay {simulated} s) and on the unicycle with a {target * 1e3:.0f} ms lag; the MuJoCo robots")
    print("physics:   case           verif.   p50      p95   | unicycle  +lag   | MuJoCo  MuJoCo/verif.  heavier")
    num = lambda x: "    -  " if x is None else f"{x * 1e3:7.3f}"
    for name in cases:
        vm = verification.get(name) or {}
        sp = (spreads.get(name) or {}).get("rms_position_error_tracking") or {}
        mj = runs[name]
        hv = heavy_runs.get(name)
        r = ratio(mj["rms_position_error_tracking"], vm.get("rms_position_error_tracking"))
        print(f"physics:   {name:<12} {num(vm.get('rms_position_error_tracking'))} {num(sp.get('p50'))} "
              f"{num(sp.get('p95'))} | {num(plain[name]['rms_position_error_tracking'])} "
              f"{num(lagged[name]['rms_position_error_tracking'])} | {num(mj['rms_position_error_tracking'])}   "
              f"{'    -  ' if r is None else f'{r:7.2f}'}    {num(hv and hv['rms_position_error_tracking'])}"
              + (f"   (MuJoCo diverged at {mj['diverged_at']:.2f} s)" if mj["diverged_at"] is not None else ""))
    if part is None:
        # Without a robot part the verification simulated exactly this unicycle: the ideal case
        # (no noise) must agree to rounding, the noisy predictor within the factor (another draw).
        vi = (verification.get("ideal") or {}).get("rms_position_error_tracking")
        hi = plain["ideal"]["rms_position_error_tracking"]
        same = vi is not None and hi is not None and abs(hi - vi) <= 1e-6 * vi
        check("this loop on the verification's unicycle reproduces its ideal case", same,
              f"{hi * 1e3:.9f} mm against {vi * 1e3:.9f} mm" if vi and hi else "no tracking phase")
        vp = (verification.get("predictor") or {}).get("rms_position_error_tracking")
        hp = ratio(plain["predictor"]["rms_position_error_tracking"], vp)
        check(f"this loop on the verification's unicycle reproduces its predictor case within x{AGREEMENT_FACTOR}",
              hp is not None and 1 / AGREEMENT_FACTOR <= hp <= AGREEMENT_FACTOR, f"ratio {hp:.2f} (another noise draw)"
              if hp is not None else "no tracking phase")
    vr = ratio((verification.get("ts_observer") or {}).get("rms_position_error_tracking"),
               (verification.get("predictor") or {}).get("rms_position_error_tracking"))
    vs = (verification.get("scenarios") or {}).get("ts_observer_over_predictor_tracking_rms") or {}
    mr = ratio(runs["ts_observer"]["rms_position_error_tracking"], runs["predictor"]["rms_position_error_tracking"])
    hr = ratio(heavy_runs["ts_observer"]["rms_position_error_tracking"],
               heavy_runs["predictor"]["rms_position_error_tracking"])
    show = lambda x: "-" if x is None else f"{x:.2f}"
    print(f"physics: TS observer / predictor tracking RMS: verification {show(vr)} nominal (p50 "
          f"{show(vs.get('p50'))}, p95 {show(vs.get('p95'))} over its scenarios); MuJoCo {show(mr)} default "
          f"robot, {show(hr)} heavier robot")

    p = runs["predictor"]
    check("the predictor's MuJoCo run tracks (reaches the tracking phase within 10 x the error box)",
          p["rms_position_error_tracking"] is not None,
          f"tracking RMS {fmt(p['rms_position_error_tracking']).strip()}, max {fmt(p['max_position_error']).strip()}")
    v = (verification.get("predictor") or {}).get("rms_position_error_tracking")
    r = ratio(p["rms_position_error_tracking"], v)
    statement = (f"MuJoCo {fmt(p['rms_position_error_tracking']).strip()} against the verification's "
                 f"{fmt(v).strip()} (ratio {show(r)}, within x{AGREEMENT_FACTOR}: "
                 f"{'yes' if r is not None and 1 / AGREEMENT_FACTOR <= r <= AGREEMENT_FACTOR else 'no'})")
    check("the table records the robot it was verified for (verification.robot)", part is not None,
          json.dumps(part) if part is not None else "no robot part in the table")
    check(f"predictor tracking RMS agrees with the verification's within a factor of {AGREEMENT_FACTOR}",
          r is not None and 1 / AGREEMENT_FACTOR <= r <= AGREEMENT_FACTOR, statement)

    h = heavy_runs["predictor"]
    stays = h["diverged_at"] is None and h["time_outside_error_box"] == 0.0
    heavier = show(ratio(h["rms_position_error_tracking"], p["rms_position_error_tracking"]))
    print(f"physics: heavier, slower robot ({HEAVIER} x mass, {SLOWER} x time constant), predictor: tracking RMS "
          f"{fmt(h['rms_position_error_tracking']).strip()} ({heavier} x the default robot's), "
          f"max error {fmt(h['max_position_error']).strip()}, "
          f"{h['time_outside_error_box']:.2f} s outside the error box ({'stays in it' if stays else 'leaves it'}), "
          f"max |u_B| {h['max_feedback_input']:.3f} against sqrt(sigma^2) {math.sqrt(sigma2):.3f} "
          f"(margin x{math.sqrt(sigma2) / max(h['max_feedback_input'], 1e-300):.2f}), "
          f"{h['time_over_input_limit']:.2f} s over the input limit, {h['time_outside_premise_bounds']:.2f} s "
          f"outside the premise bounds, wheel torque up to {h['max_torque_share']:.0%} of its limit"
          + (f", diverged at {h['diverged_at']:.2f} s" if h["diverged_at"] is not None else ""))
    print(f"physics: default robot, predictor: max error {fmt(p['max_position_error']).strip()}, "
          f"{p['time_outside_error_box']:.2f} s outside the error box, max |u_B| {p['max_feedback_input']:.3f} "
          f"(verification: {(verification.get('predictor') or {}).get('max_feedback_input', float('nan')):.3f}), "
          f"{p['time_over_input_limit']:.2f} s over the input limit, wheel torque up to "
          f"{p['max_torque_share']:.0%} of its limit; each run {runs['predictor']['seconds']:.1f} s")
    elapsed = time.monotonic() - wall
    check(f"the physics test takes at most {WALL_LIMIT:.0f} s", elapsed <= WALL_LIMIT, f"{elapsed:.1f} s")
    failed = sum(1 for _, ok in checks if not ok)
    print(f"physics: {len(checks) - failed} passed, {failed} failed")
    return 1 if failed else 0


if __name__ == "__main__":
    try:
        code = main()
    except Exception as error:  # every failure ends with the count line, the cause above it
        import traceback

        traceback.print_exc()
        check("the physics test ran to its end", False, f"{type(error).__name__}: {error}")
        failed = sum(1 for _, ok in checks if not ok)
        print(f"physics: {len(checks) - failed} passed, {failed} failed")
        code = 1
    sys.exit(code)
