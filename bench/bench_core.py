#!/usr/bin/env python3
"""Pure-core speed without ROS (issue 8): the closed loop, and the cost of each component.

1. Closed loop plant + observer + controller at ``--rate`` (default 1 kHz) following the 2 cm
   circle (joint references precomputed by IK), for each observer x controller pair:
   simulated seconds per wall second. Also the "driver-side" variant that adds what the driver
   does each tick besides the plant (safety layer with the workspace guard) and the IK of the
   reference each tick (what the ik node does), so the pure-core ceiling of the whole pipeline
   is known.
2. Per-call cost (median / p99 / max, microseconds) of: plant step and measure, each observer
   update, each controller compute, scalar IK / FK, workspace checks (point and joints), the
   driver's safety output, and the MPC solve (``pantograph_control.mpc.MpcController``, if it
   imports).

Since issue 15 the plant, the observers and the linear laws have a compiled kernel (C extensions
``pantograph_sim._cplant`` and ``pantograph_control._ccore``, bit-for-bit equal to the Python
reference): the closed-loop table and the per-call costs give each with the compiled kernel and
with the Python reference (``use_reference()``), in the same run; ``--core`` picks one.

No rclpy import. Run:

    .venv/bin/python bench/bench_core.py                 # ~30 s
    .venv/bin/python bench/bench_core.py --duration 10   # longer closed-loop runs
    .venv/bin/python bench/bench_core.py --profile       # + cProfile of the default pair
"""
from __future__ import annotations

import argparse
import math
import os
import pathlib
import sys
import time

# One BLAS thread (unless the caller sets it): the core works on 2-vectors and 3x3 matrices in one
# thread, and OpenBLAS's idle worker threads spin after each call, which doubled the process CPU
# time per tick (26.9 -> 13.8 us measured, Kalman + LQ) without changing the wall time (~73x).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[1]
# The install space (source scripts/env.sh: it holds the compiled kernels, built by colcon) unless
# --source is given or the packages are not importable from it; the source tree has no compiled
# kernels unless built in place (python setup.py build_ext --inplace), so it measures the
# reference.
_SOURCE = "--source" in sys.argv
try:
    import importlib.util as _ilu

    _installed = (_ilu.find_spec("pantograph_sim") is not None
                  and _ilu.find_spec("pantograph_control") is not None)
except (ImportError, ValueError):
    _installed = False
if _SOURCE or not _installed:
    for _pkg in ("pantograph_control", "pantograph_sim", "pantograph_kinematics",
                 "pantograph_driver"):
        _p = str(ROOT / _pkg)
        if _p not in sys.path:
            sys.path.insert(0, _p)
sys.path.insert(0, str(ROOT / "bench"))

import _common as C  # noqa: E402

TARGET_CORE_SPEED = 200.0  # x real time at 1 kHz (issue 8)


# ----------------------------------------------------------------------------- helpers
def circle_joint_reference(rate: float, seconds: float, radius: float = 0.02, omega: float = 1.25):
    """Joint position / velocity / acceleration references of a circle about the home pose."""
    from pantograph_kinematics.kinematics import DEFAULT_LINKAGE, inverse_kinematics

    cx, cy = DEFAULT_LINKAGE.home
    t = np.arange(int(round(seconds * rate)) + 3) / rate
    x, y = cx + radius * np.cos(omega * t) - radius, cy + radius * np.sin(omega * t)
    a, b = inverse_kinematics(x, y)
    q = np.column_stack([a, b])
    dt = 1.0 / rate
    qd = np.gradient(q, dt, axis=0)
    qdd = np.gradient(qd, dt, axis=0)
    return t, (x, y), q, qd, qdd


def make_pair(observer: str, controller: str, rate: float, observer_params: dict | None = None,
              compiled: bool = True):
    """Build the observer and controller exactly as the nodes build them.

    configuration.LoopSettings with the node defaults: feed-forward on, reference_mode 'error', no
    dead-zone compensation; with ``compiled`` False both run the Python reference.
    """
    from pantograph_control.configuration import (LoopSettings, build_linear_controller,
                                                  build_observer)

    settings = LoopSettings(controller=controller, observer=observer, rate=rate,
                            observer_params=dict(observer_params or {}))
    obs, ctrl = build_observer(settings), build_linear_controller(settings)
    if not compiled:
        reference(obs, ctrl)
    return obs, ctrl


def reference(*parts) -> None:
    """Switch each part (plant, observer, controller) to its Python reference."""
    for part in parts:
        if hasattr(part, "use_reference"):
            part.use_reference()


def is_compiled(*parts) -> bool:
    return all(getattr(p, "compiled", False) for p in parts)


def make_safety(rate: float):
    from pantograph_driver.driver_node import workspace_guard
    from pantograph_driver.safety import SafetyConfig, SafetyLayer

    layer = SafetyLayer(SafetyConfig(period=1.0 / rate, workspace_guard=workspace_guard(0.1524)))
    return layer


# ----------------------------------------------------------------------------- closed loop
def closed_loop(observer: str, controller: str, rate: float, seconds: float,
                driver_side: bool = False,
                observer_params: dict | None = None, profiler=None, compiled: bool = True) -> dict:
    """Simulate ``seconds`` of the loop; returns sim/wall speed and the tracking error.

    The loop records the measurement of each tick (``ys[k] = y``) and computes the tracking error
    after it (it computed it per tick in numpy scalars before issue 15: ~1 us of harness per tick,
    as much as the compiled loop itself).
    """
    from pantograph_kinematics.kinematics import inverse_kinematics_nan
    from pantograph_sim.plant import PantographPlant, PlantConfig

    t, (xr, yr), q, qd, qdd = circle_joint_reference(rate, seconds)
    plant = PantographPlant(PlantConfig(), 1.0 / rate)
    plant.reset((float(q[0, 0]), float(q[0, 1])))
    obs, ctrl = make_pair(observer, controller, rate, observer_params, compiled)
    if not compiled:
        reference(plant)
    y = plant.measure()
    est = obs.reset(y)
    ctrl.reset(est.position, est.velocity, np.zeros(2))
    safety = None
    if driver_side:
        safety = make_safety(rate)
        safety.output(0.0, y)
        if not safety.enable(True):
            raise RuntimeError(f"safety layer refused to enable: {safety.last_refusal}")
    u = np.zeros(2)
    n = len(t) - 3
    ys = np.empty((n, 2))
    us = np.empty((n, 2))
    period = 1.0 / rate
    if profiler is not None:
        profiler.enable()
    c0 = time.process_time()
    t0 = time.perf_counter()
    for k in range(n):
        if safety is not None:
            # driver tick: the safety layer decides what is applied; ik solves the reference. The
            # command answers the previous tick, so it carries that tick's stamp (a command stamped
            # after the newest tick is refused as from the future: the 8.8 deg of earlier runs)
            if k and not safety.submit_command(u, (k - 1) * period):
                raise RuntimeError(f"safety layer refused the command: {safety.last_rejection}")
            applied = safety.output(k * period, y)
            plant.step(applied)
            ra, rb = inverse_kinematics_nan(float(xr[k]), float(yr[k]))
            ref = np.array((ra, rb))
        else:
            plant.step(u)
            ref = q[k]
        y = plant.measure()
        est = obs.update(y, u)
        u = ctrl.compute(ref, qd[k], qdd[k], est.position, est.velocity)
        ys[k] = y
        us[k] = u
    wall = time.perf_counter() - t0
    cpu = time.process_time() - c0
    if profiler is not None:
        profiler.disable()
    err = np.abs(ys - q[:n]).sum(axis=1)
    return {"speed": seconds / wall, "wall": wall, "us_per_tick": 1e6 * wall / n,
            "cpu_speed": seconds / cpu, "cpu_us_per_tick": 1e6 * cpu / n,
            "final_err_deg": math.degrees(float(np.mean(err[-int(rate):]))) / 2,
            "compiled": is_compiled(plant, obs, ctrl), "ys": ys, "us": us}


# ----------------------------------------------------------------------------- components
def core_costs(rate: float, n: int, cores: tuple[bool, ...]) -> list[tuple]:
    """Time the parts with a compiled kernel per call, for each of ``cores`` (True = compiled)."""
    from pantograph_control.controllers import CONTROLLER_NAMES, OBSERVER_NAMES, make_observer
    from pantograph_sim.plant import PantographPlant, PlantConfig

    rows = []
    volts = np.array([1.5, -1.2])
    y = np.array([0.1, -0.1])
    for compiled in cores:
        tag = "compiled" if compiled else "Python reference"
        plant = PantographPlant(PlantConfig(), 1.0 / rate, compiled=compiled)
        plant.reset((0.1, -0.1))
        rows.append(("plant", f"step (2 motors, delay, dead zone) [{tag}]",
                     *C.time_calls(lambda: plant.step(volts), n)))
        rows.append(("plant", f"measure (encoder quantisation) [{tag}]",
                     *C.time_calls(plant.measure, n)))
        for name in OBSERVER_NAMES:
            obs = make_observer(name, None, None, rate)
            if not compiled:
                reference(obs)
            obs.reset(y)
            state = {"k": 0}

            def upd(obs=obs, state=state):
                state["k"] += 1
                obs.update((0.1 + 1e-4 * (state["k"] % 7), -0.1), volts)

            rows.append(("observer", f"{name}.update [{tag}]", *C.time_calls(upd, n)))
        for name in CONTROLLER_NAMES:
            # as the controller node builds it
            _o, ctrl = make_pair("kalman", name, rate, compiled=compiled)
            ctrl.reset(y, (0.0, 0.0), np.zeros(2))
            ref, rv, ra = np.array([0.12, -0.08]), np.array([0.1, 0.1]), np.zeros(2)
            vel = np.array([0.05, -0.02])
            rows.append(("controller", f"{name}.compute [{tag}]",
                         *C.time_calls(lambda c=ctrl: c.compute(ref, rv, ra, y, vel), n)))
    return rows


def component_costs(rate: float, n: int, cores: tuple[bool, ...] = (True, False)) -> list[tuple]:
    from pantograph_kinematics.kinematics import (forward_kinematics, inverse_kinematics,
                                                  inverse_kinematics_nan)
    from pantograph_kinematics.workspace import Workspace

    rows = core_costs(rate, n, cores)
    y = np.array([0.1, -0.1])
    volts = np.array([1.5, -1.2])
    rows.append(("kinematics", "inverse_kinematics (scalar)",
                 *C.time_calls(lambda: inverse_kinematics(0.16, 0.15), n)))
    rows.append(("kinematics", "inverse_kinematics_nan (scalar, ik node)",
                 *C.time_calls(lambda: inverse_kinematics_nan(0.16, 0.15), n)))
    rows.append(("kinematics", "forward_kinematics (scalar)",
                 *C.time_calls(lambda: forward_kinematics(0.1, -0.1), n)))
    xs = np.linspace(0.14, 0.17, 20)
    rows.append(("kinematics", "inverse_kinematics_nan (20-point preview)",
                 *C.time_calls(lambda: inverse_kinematics_nan(xs, xs * 0 + 0.15), n)))
    ws = Workspace()
    rows.append(("workspace", "check_point (ik node, inside)",
                 *C.time_calls(lambda: ws.check_point(0.16, 0.15), n)))
    rows.append(("workspace", "check_joints (driver guard, inside)",
                 *C.time_calls(lambda: ws.check_joints(0.1, -0.1), n)))
    safety = make_safety(rate)
    safety.output(0.0, y)
    safety.enable(True)
    clock = {"t": 0.0}

    def safe_tick():
        clock["t"] += 1.0 / rate
        safety.submit_command(volts, clock["t"])
        safety.output(clock["t"], y)

    rows.append(("driver", "safety submit_command + output (with workspace guard)",
                 *C.time_calls(safe_tick, n)))
    rows += mpc_costs(max(200, n // 10))
    return rows


def mpc_costs(n: int) -> list[tuple]:
    try:
        from pantograph_control.mpc import MpcConfig, MpcController
    except Exception as exc:  # noqa: BLE001 - optional
        return [("mpc", f"not importable: {exc}", math.nan, math.nan, math.nan, math.nan)]
    rows = []
    for horizon in (10, 20):
        try:
            mpc = MpcController(MpcConfig(N=horizon))
        except Exception as exc:  # noqa: BLE001
            rows.append(("mpc", f"N={horizon}: {exc}", math.nan, math.nan, math.nan, math.nan))
            continue
        mpc.reset((0.0, 0.0))
        state = {"u": np.zeros(2), "k": 0}
        x0 = np.array([[0.1, 0.0], [-0.1, 0.0]])

        def solve(mpc=mpc, state=state, horizon=horizon):
            state["k"] += 1
            k = state["k"]
            phase = 0.005 * (np.arange(horizon)[:, None] + k) * 1.25
            preview = np.column_stack([0.1 + 0.05 * np.sin(phase[:, 0]), -0.1 + 0.05
                                       * np.cos(phase[:, 0])])
            res = mpc.solve(x0, state["u"], preview)
            state["u"] = np.asarray(res.u, dtype=float)

        rows.append(("mpc",
                     f"MpcController.solve N={horizon} ({mpc.config.solver}, "
                     f"Ts={mpc.config.Ts * 1e3:g} ms)",
                     *C.time_calls(solve, n, warmup=50)))
    return rows


# ----------------------------------------------------------------------------- prototypes
class ProtoStateFeedbackLQ:
    """Prototype of ``StateFeedbackController.compute`` in Python floats per joint.

    reference_mode 'error', feed-forward, dead-zone compensation, conditional anti-windup (the
    node's default), in Python floats per joint instead of numpy ufuncs on 2-vectors; same
    arithmetic, checked against the real one.
    """

    def __init__(self, ctrl) -> None:
        self.c = ctrl
        self.k1 = [float(v) for v in ctrl._k1]
        self.k2 = [float(v) for v in ctrl._k2]
        self.ki = [float(v) for v in ctrl.ki]
        self.tau = [float(v) for v in ctrl.tau]
        self.k = [float(v) for v in ctrl.gain_k]
        self.xi = [float(v) for v in ctrl.integrator]
        self.u = [0.0, 0.0]

    def compute(self, r, rv, ra, y, v):
        c = self.c
        lim, dz, thr = c.voltage_limit, c.dead_zone, c.dead_zone_threshold
        db, ts = c.integrator_deadband, c.ts
        out = self.u
        for j in (0, 1):
            e = float(r[j]) - float(y[j])
            if not math.isfinite(e):
                raise ValueError("non-finite input")
            u = self.k1[j] * e + self.k2[j] * (float(rv[j])
                                               - float(v[j])) - self.ki[j] * self.xi[j]
            u += (self.tau[j] * float(ra[j]) + float(rv[j])) / self.k[j]
            if dz > 0.0 and abs(e) > thr:
                u += math.copysign(dz, u) if u != 0.0 else 0.0
            sat = u > lim or u < -lim
            us = lim if u > lim else (-lim if u < -lim else u)
            ei = 0.0 if abs(e) < db else e
            if not (sat and -self.ki[j] * ei * u > 0):
                self.xi[j] += ts * ei
            out[j] = us
        return out


class ProtoKalmanSteady:
    """Prototype of ``KalmanObserver.update`` with ``steady_state=True`` in Python floats.

    Per joint: 2x2 model, fixed gain, the dead-zone input rule, a deque as the delay line.
    """

    def __init__(self, obs) -> None:
        from collections import deque

        if not obs.steady_state:
            raise ValueError("needs a KalmanObserver with steady_state=True")
        self.phi = [d.phi.tolist() for d in obs.discrete]
        self.g0 = [d.gamma0.ravel().tolist() for d in obs.discrete]
        self.g1 = [d.gamma1.ravel().tolist() for d in obs.discrete]
        self.m = [obs.m4[j::2, j].tolist() for j in (0, 1)]
        self.n = obs.delay_line.n
        self.dz, self.vs = obs.dead_zone, obs.stiction_velocity
        self.th = [float(v) for v in obs._x[:2]]
        self.om = [float(v) for v in obs._x[2:]]
        self.hist = deque([tuple(float(v) for v in obs.delay_line.buf[0])] * (self.n + 2),
                          maxlen=self.n + 2)
        self.innovation = [0.0, 0.0]

    def update(self, y, u):
        hist, n, dz, vs = self.hist, self.n, self.dz, self.vs
        u0, u1 = hist[-1 - n], hist[-2 - n]
        for j in (0, 1):
            a, b = u0[j], u1[j]
            th, om = self.th[j], self.om[j]
            if dz > 0.0 and abs(om) <= vs:
                a = 0.0 if abs(a) <= dz else a
                b = 0.0 if abs(b) <= dz else b
            (p00, p01), (p10, p11) = self.phi[j]
            g0, g1 = self.g0[j], self.g1[j]
            pth = p00 * th + p01 * om + g0[0] * a + g1[0] * b
            pom = p10 * th + p11 * om + g0[1] * a + g1[1] * b
            inn = float(y[j]) - pth
            m0, m1 = self.m[j]
            self.th[j] = pth + m0 * inn
            self.om[j] = pom + m1 * inn
            self.innovation[j] = inn
        hist.append((float(u[0]), float(u[1])))
        return self.th, self.om


def proto_closed_loop(rate: float, seconds: float) -> dict:
    """Plant + ProtoKalmanSteady + ProtoStateFeedbackLQ.

    The pure-core speed the float rewrites give.
    """
    from pantograph_sim.plant import PantographPlant, PlantConfig

    t, _xy, q, qd, qdd = circle_joint_reference(rate, seconds)
    plant = PantographPlant(PlantConfig(), 1.0 / rate)
    plant.reset((float(q[0, 0]), float(q[0, 1])))
    obs, ctrl = make_pair("kalman", "state_feedback_lq", rate, {"steady_state": True})
    y = plant.measure()
    obs.reset(y)
    ctrl.reset(y, (0.0, 0.0), np.zeros(2))
    pk, pc = ProtoKalmanSteady(obs), ProtoStateFeedbackLQ(ctrl)
    u = [0.0, 0.0]
    ql, qdl, qddl = q.tolist(), qd.tolist(), qdd.tolist()
    n = len(t) - 3
    c0, t0 = time.process_time(), time.perf_counter()
    for k in range(n):
        plant.step(u)
        y = plant.measure()
        th, om = pk.update(y, u)
        u = pc.compute(ql[k], qdl[k], qddl[k], th, om)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return {"speed": seconds / wall, "cpu_speed": seconds / cpu, "cpu_us_per_tick": 1e6 * cpu / n,
            "plant": "compiled plant, Python prototypes" if plant.compiled else "Python"}


def kalman_proto_difference(rate: float, seconds: float = 2.0) -> float:
    """Max state difference of ProtoKalmanSteady against KalmanObserver(steady_state=True)."""
    from pantograph_control.controllers import make_controller, make_observer
    from pantograph_sim.plant import PantographPlant, PlantConfig

    t, _xy, q, qd, qdd = circle_joint_reference(rate, seconds)
    plant = PantographPlant(PlantConfig(), 1.0 / rate)
    plant.reset((float(q[0, 0]), float(q[0, 1])))
    obs = make_observer("kalman", {"steady_state": True}, None, rate)
    ctrl = make_controller("state_feedback_lq", None, None, rate, observer="kalman")
    y = plant.measure()
    obs.reset(y)
    ctrl.reset(y, (0.0, 0.0), np.zeros(2))
    pk = ProtoKalmanSteady(obs)
    u = np.zeros(2)
    worst = 0.0
    for k in range(len(t) - 3):
        plant.step(u)
        y = plant.measure()
        th, om = pk.update(y, u)
        est = obs.update(y, u)
        worst = max(worst, *(abs(a - b) for a, b in zip(th + om, [*est.position, *est.velocity])))
        u = ctrl.compute(q[k], qd[k], qdd[k], est.position, est.velocity)
    return worst


def prototype_rows(rate: float, n: int) -> list[tuple]:
    """Time the prototypes next to the code they would replace."""
    from pantograph_control.controllers import make_observer
    rows = []
    obs = make_observer("kalman", {"steady_state": True}, None, rate)
    obs.reset((0.1, -0.1))
    volts = np.array([1.5, -1.2])
    rows.append(("prototype", "kalman.update with steady_state=True (existing option)",
                 *C.time_calls(lambda: obs.update((0.1, -0.1), volts), n)))
    _obs, ctrl = make_pair("kalman", "state_feedback_lq", rate)
    ctrl.reset((0.1, -0.1), (0.0, 0.0), np.zeros(2))
    proto = ProtoStateFeedbackLQ(ctrl)
    ref, rv, ra, y, vel = (0.12, -0.08), (0.1, 0.1), (0.0, 0.0), (0.1, -0.1), (0.05, -0.02)
    rows.append(("prototype",
                 "state_feedback_lq.compute in Python floats (bench: ProtoStateFeedbackLQ)",
                 *C.time_calls(lambda: proto.compute(ref, rv, ra, y, vel), n)))
    pk = ProtoKalmanSteady(obs)
    rows.append(("prototype",
                 "kalman steady-state update in Python floats (bench: ProtoKalmanSteady)",
                 *C.time_calls(lambda: pk.update(y, (1.5, -1.2)), n)))
    return rows


def kalman_steady_state_difference(rate: float, seconds: float = 2.0) -> float:
    """Max |x_filterpy - x_steady_state| [rad or rad/s] over a closed-loop circle run."""
    from pantograph_control.controllers import make_controller, make_observer
    from pantograph_sim.plant import PantographPlant, PlantConfig

    t, _xy, q, qd, qdd = circle_joint_reference(rate, seconds)
    plant = PantographPlant(PlantConfig(), 1.0 / rate)
    plant.reset((float(q[0, 0]), float(q[0, 1])))
    full = make_observer("kalman", None, None, rate)
    fixed = make_observer("kalman", {"steady_state": True}, None, rate)
    ctrl = make_controller("state_feedback_lq", None, None, rate, observer="kalman")
    y = plant.measure()
    full.reset(y)
    fixed.reset(y)
    ctrl.reset(y, (0.0, 0.0), np.zeros(2))
    u = np.zeros(2)
    worst = 0.0
    for k in range(len(t) - 3):
        plant.step(u)
        y = plant.measure()
        a = full.update(y, u)
        b = fixed.update(y, u)
        worst = max(worst, float(np.max(np.abs(np.concatenate([a.position - b.position,
                                                               a.velocity - b.velocity])))))
        u = ctrl.compute(q[k], qd[k], qdd[k], a.position, a.velocity)
    return worst


def controller_proto_difference(rate: float, seconds: float = 2.0) -> float:
    """Max |u_numpy - u_floats| [V] of the LQ prototype against the real controller (circle)."""
    from pantograph_sim.plant import PantographPlant, PlantConfig

    t, _xy, q, qd, qdd = circle_joint_reference(rate, seconds)
    plant = PantographPlant(PlantConfig(), 1.0 / rate)
    plant.reset((float(q[0, 0]), float(q[0, 1])))
    obs, ctrl = make_pair("kalman", "state_feedback_lq", rate)
    y = plant.measure()
    est = obs.reset(y)
    ctrl.reset(y, (0.0, 0.0), np.zeros(2))
    u = ctrl.compute(q[0], qd[0], qdd[0], est.position, est.velocity).copy()  # bumpless first call
    proto = ProtoStateFeedbackLQ(ctrl)
    worst = 0.0
    for k in range(1, len(t) - 3):
        plant.step(u)
        y = plant.measure()
        est = obs.update(y, u)
        up = list(proto.compute(q[k], qd[k], qdd[k], est.position, est.velocity))
        u = ctrl.compute(q[k], qd[k], qdd[k], est.position, est.velocity).copy()
        worst = max(worst, abs(up[0] - u[0]), abs(up[1] - u[1]))
    return worst


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rate", type=float, default=1000.0, help="loop rate [Hz]")
    parser.add_argument("--duration", type=float, default=3.0,
                        help="simulated seconds per closed-loop run")
    parser.add_argument("--calls", type=int, default=5000, help="calls per component timing")
    parser.add_argument("--profile", action="store_true",
                        help="cProfile the kalman + LQ (+ driver side) loop")
    parser.add_argument("--core", choices=("both", "compiled", "python"), default="both",
                        help="the compiled kernels, the Python reference, or both (default) in "
                             "this run")
    parser.add_argument("--source", action="store_true",
                        help="measure the source tree instead of install/")
    args = parser.parse_args(argv)
    cores = {"both": (True, False), "compiled": (True,), "python": (False,)}[args.core]
    from pantograph_control.observers import compiled_core_available
    from pantograph_sim import plant as _plant

    note = ""
    if True in cores and not (compiled_core_available() and _plant.compiled_core_available()):
        note = (
            "- the compiled kernels are not built here (or PANTOGRAPH_PURE_PYTHON_CORE is set): "
            "Python reference only\n")
        cores = (False,)
    _snap = C.cpu_snapshot()
    print(C.header("Pure core (no ROS)", ros=False))
    print(
        f"- OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS')} (the loop is "
        "single-threaded)")
    import pantograph_sim

    print(f"- code measured: {pathlib.Path(pantograph_sim.__file__).parents[1]}\n{note}")
    rows = []
    runs = [("kalman", "state_feedback_lq", False, None, "plant + observer + controller"),
            ("kalman", "state_feedback_lq", False, {"steady_state": True},
             "same, Kalman steady_state=True"),
            ("luenberger", "state_feedback_place", False, None, "plant + observer + controller"),
            ("derivative", "pv", False, None, "plant + observer + controller"),
            ("derivative", "p", False, None, "plant + observer + controller"),
            ("kalman", "state_feedback_lq", True, None,
             "+ driver safety layer (workspace guard) + IK per tick")]
    agreement = []
    for observer, controller, driver_side, oparams, what in runs:
        results = {}
        for compiled in cores:
            r = closed_loop(observer, controller, args.rate, args.duration, driver_side, oparams,
                            compiled=compiled)
            results[compiled] = r
            rows.append((f"{observer} + {controller}", what, "compiled" if r["compiled"]
                         else "Python",
                         f"{r['cpu_us_per_tick']:.1f}", f"{r['cpu_speed']:.1f}x",
                         f"{r['speed']:.1f}x", f"{r['cpu_speed'] / TARGET_CORE_SPEED:.3f}",
                         f"{r['final_err_deg']:.3f}"))
        if len(results) == 2:
            a, b = results[True], results[False]
            agreement.append((f"{observer} + {controller}" + (" (driver side)" if driver_side
                                                              else ""),
                              float(max(np.abs(a["ys"] - b["ys"]).max(),
                                        np.abs(a["us"] - b["us"]).max()))))
    r = proto_closed_loop(args.rate, args.duration)
    rows.append(("prototype kalman + LQ",
                 "plant + float Kalman (steady state) + float LQ (bench prototypes)",
                 r["plant"], f"{r['cpu_us_per_tick']:.1f}", f"{r['cpu_speed']:.1f}x",
                 f"{r['speed']:.1f}x",
                 f"{r['cpu_speed'] / TARGET_CORE_SPEED:.3f}", "-"))
    print(
        f"### Closed loop at {args.rate:g} Hz, {args.duration:g} simulated s per run (2 cm "
        "circle)\n")
    print(
        "CPU = process CPU time (what an idle core would give); wall = elapsed, includes time the "
        "scheduler gave to other processes on this shared machine.\n")
    print(C.table(("pair", "what runs per tick", "core", "CPU us per tick", "sim s / CPU s",
                   "sim s / wall s",
                   "CPU speed / target 200x", "mean joint |e| last 1 s [deg]"), rows))
    if agreement:
        print(
            "\ncompiled vs Python reference, same run, max |difference| of every tick's "
            "measurement and command: "
              + "; ".join(f"{name} {d:.1e}" for name, d in agreement))
    print()
    print(f"### Per-call cost ({args.calls} calls each; MPC fewer), microseconds\n")
    comp = component_costs(args.rate, args.calls, cores) + prototype_rows(args.rate, args.calls)
    print(C.table(("part", "call", "CPU per call [us]", "wall median [us]", "wall p99 [us]",
                   "wall max [us]"),
                  [(a, b, C.fmt(c), C.fmt(m), C.fmt(p), C.fmt(x)) for a, b, m, p, x, c in comp]))
    print(
        "\nprototype checks: Kalman steady_state=True vs filterpy propagation: max state "
        f"difference {kalman_steady_state_difference(args.rate):.2e} over a 2 s closed-loop "
        "circle; float LQ prototype vs StateFeedbackController: max command difference "
        f"{controller_proto_difference(args.rate):.2e} V; float Kalman prototype vs "
        "KalmanObserver(steady_state=True): max state difference "
        f"{kalman_proto_difference(args.rate):.2e}")
    print(f"\n{C.machine_state(_snap)}")
    if args.profile:
        import cProfile

        prof = cProfile.Profile()
        closed_loop("kalman", "state_feedback_lq", args.rate, args.duration, True, None,
                    profiler=prof)
        print(
            "\n### cProfile: kalman + LQ + driver safety + IK loop (construction excluded), top "
            "by cumulative time\n")
        print(C.profile_table(prof, 22))
        print("\n### cProfile: top by own time\n")
        print(C.profile_table_by_own(prof, 15))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
