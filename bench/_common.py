"""Shared plumbing of the bench/ scripts (issue 8): environment, machine, statistics, tables.

Every bench script imports this module first. It

- keeps DDS on this machine and on the script's own domain (DESIGN section 7):
  ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` always, ``ROS_DOMAIN_ID`` from ``--domain`` (each
  script has its own default in 181-189), set in ``os.environ`` before rclpy is imported, so
  child processes inherit both;
- with ``--source`` puts the repository's package directories first on ``sys.path`` (and on the
  children's ``PYTHONPATH``), so the source tree is measured instead of ``install/``;
- gives the machine description, percentile summaries and markdown tables.

Run the scripts after ``source scripts/env.sh`` (the message packages and their C libraries come
from ``install/``).
"""
from __future__ import annotations

import argparse
import json
import os
import pathlib
import platform
import shlex
import sys
import time
from typing import Iterable, Sequence

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
PACKAGES = ("pantograph_kinematics", "pantograph_sim", "pantograph_driver", "pantograph_control")
PARAMS_FILE = ROOT / "pantograph_control" / "config" / "pantograph.yaml"


def add_common_arguments(parser: argparse.ArgumentParser, default_domain: int) -> None:
    parser.add_argument("--domain", type=int, default=default_domain,
                        help=f"ROS_DOMAIN_ID of this benchmark (default {default_domain}; use "
                             "181-189)")
    parser.add_argument("--source", action="store_true",
                        help="measure the source tree (package dirs first on sys.path / "
                             "PYTHONPATH) instead of install/")


def setup_environment(args: argparse.Namespace) -> None:
    """Localhost discovery, own domain, optional source tree first; before any rclpy import."""
    if "rclpy" in sys.modules:
        raise RuntimeError("setup_environment must run before rclpy is imported")
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    os.environ["ROS_DOMAIN_ID"] = str(int(args.domain))
    os.environ.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    if getattr(args, "source", False):
        dirs = [str(ROOT / p) for p in PACKAGES]
        for d in reversed(dirs):
            if d not in sys.path:
                sys.path.insert(0, d)
        inherited = os.environ.get("PYTHONPATH", "").split(os.pathsep)
        os.environ["PYTHONPATH"] = os.pathsep.join(dirs + [p for p in inherited if p])
    try:
        import pantograph_msgs.msg  # noqa: F401
    except ImportError as exc:
        raise SystemExit(
            f"cannot import pantograph_msgs ({exc}): run `source scripts/env.sh` first (and "
            "scripts/bootstrap once)") from None


def stale_install_files() -> list[str]:
    """Node/core modules whose installed copy differs from the source tree (empty: up to date)."""
    stale = []
    for pkg in PACKAGES:
        src = ROOT / pkg / pkg
        python = f"python{sys.version_info.major}.{sys.version_info.minor}"
        inst = ROOT / "install" / pkg / "lib" / python / "site-packages" / pkg
        for f in sorted(src.glob("*.py")):
            other = inst / f.name
            if not other.is_file() or other.read_bytes() != f.read_bytes():
                stale.append(f"{pkg}/{f.name}")
    return stale


def node_command(role: str, ros_args: Sequence[str], use_source: bool) -> list[str]:
    """Argv of one node in its own process.

    The installed executable, or ``python -m`` with --source (the stack assembly's role table:
    after :func:`setup_environment`).
    """
    from pantograph_control.stack_assembly import executable_path, node_spec

    spec = node_spec(role)
    if use_source:
        head = [sys.executable, "-m", spec.module]
    else:
        head = [str(executable_path(spec, ROOT / "install"))]
    return head + ["--ros-args", *ros_args]


def machine() -> dict[str, str]:
    model = "?"
    try:
        for line in pathlib.Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        from importlib.metadata import version

        rclpy_version = version("ros-jazzy-rclpy")
    except Exception:  # noqa: BLE001
        rclpy_version = "?"
    return {
        "nproc": str(os.cpu_count()),
        "cpu": model,
        "python": platform.python_version(),
        "rclpy": rclpy_version,
        "rmw": os.environ.get("RMW_IMPLEMENTATION", "?"),
        "kernel": platform.release(),
    }


def load() -> str:
    return "/".join(f"{v:.2f}" for v in os.getloadavg())


def header(title: str, ros: bool = True) -> str:
    m = machine()
    cmd = " ".join(shlex.quote(a) for a in [os.path.relpath(sys.argv[0], os.getcwd())]
                   + sys.argv[1:])
    return (f"## {title}\n\n- command: `.venv/bin/python {cmd}`\n- machine: {m['nproc']} CPUs, "
            f"{m['cpu']}, Python {m['python']}, rclpy {m['rclpy']} ({m['rmw']}), kernel "
            f"{m['kernel']}\n- load average at start (1/5/15 min): {load()}"
            + (f"; ROS_DOMAIN_ID {os.environ.get('ROS_DOMAIN_ID')}, ROS_AUTOMATIC_DISCOVERY_RANGE "
               f"{os.environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE')}" if ros else "; no ROS") + "\n"
            f"- started {time.strftime('%Y-%m-%d %H:%M:%S')}\n")


def summary(values: Iterable[float]) -> tuple[float, float, float]:
    """(median, p99, max) of ``values`` (nan for none)."""
    a = np.asarray(list(values), dtype=float)
    if a.size == 0:
        return (float("nan"),) * 3
    return float(np.median(a)), float(np.percentile(a, 99)), float(a.max())


def fmt(value: float, digits: int = 3) -> str:
    if value is None or (isinstance(value, float) and not np.isfinite(value)):
        return "n/a"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    return f"{value:.{digits}g}" if abs(value) < 10 ** digits else f"{value:.0f}"


def table(headers: Sequence[str], rows: Sequence[Sequence[object]]) -> str:
    cells = [[str(c) for c in r] for r in rows]
    out = ["| " + " | ".join(headers) + " |", "|" + "|".join("---" for _ in headers) + "|"]
    out += ["| " + " | ".join(r) + " |" for r in cells]
    return "\n".join(out)


def proc_status(pid: int | str = "self") -> dict[str, float]:
    """VmRSS / VmHWM (MB) of a process from /proc/<pid>/status."""
    out = {}
    try:
        for line in pathlib.Path(f"/proc/{pid}/status").read_text().splitlines():
            key, _, rest = line.partition(":")
            if key in ("VmRSS", "VmHWM"):
                out[key] = int(rest.split()[0]) / 1024.0
    except OSError:
        pass
    return out


def proc_cpu_seconds(pid: int | str = "self") -> float:
    """Utime + stime of a process [s] from /proc/<pid>/stat."""
    try:
        fields = pathlib.Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return float("nan")


def _where(filename: str, line: int, name: str) -> str:
    """Return ``file:line(function)`` of a profile entry, from site-packages/ or the repo."""
    short = filename
    for marker in ("site-packages/", "/work/main/"):
        if marker in short:
            short = short.split(marker, 1)[1]
    return f"`{short}:{line}({name})`"


def profile_table(profiler, top: int = 20) -> str:
    """Top functions of a cProfile run by cumulative time, as a markdown table."""
    import pstats

    stats = pstats.Stats(profiler)
    rows = []
    entries = []
    for func, (cc, nc, tt, ct, _callers) in stats.stats.items():
        entries.append((ct, tt, nc, func))
    entries.sort(reverse=True)
    for ct, tt, nc, where in entries[:top]:
        rows.append((_where(*where), nc, f"{ct:.3f}", f"{tt:.3f}", f"{1e6 * ct / max(nc, 1):.1f}"))
    return table(("function", "calls", "cumulative [s]", "own [s]", "per call [us]"), rows)


def profile_table_by_own(profiler, top: int = 15) -> str:
    import pstats

    stats = pstats.Stats(profiler)
    entries = sorted(((tt, ct, nc, func) for func, (cc, nc, tt, ct, _c) in stats.stats.items()),
                     reverse=True)
    rows = []
    for tt, ct, nc, where in entries[:top]:
        rows.append((_where(*where), nc, f"{tt:.3f}", f"{ct:.3f}", f"{1e6 * tt / max(nc, 1):.1f}"))
    return table(("function", "calls", "own [s]", "cumulative [s]", "own per call [us]"), rows)


def run_child(argv: Sequence[str], timeout: float) -> tuple[int | None, str, str]:
    """Run a child in its own process group.

    On timeout kill that group (the child and any node processes it started). Returns (returncode
    or None on timeout, stdout, stderr).
    """
    import signal
    import subprocess

    proc = subprocess.Popen(list(argv), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        out, err = proc.communicate(timeout=timeout)
        return proc.returncode, out, err
    except subprocess.TimeoutExpired:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        out, err = proc.communicate()
        return None, out, err


def make_profiler(enabled: bool):
    """Return a cProfile.Profile when ``enabled`` (the --profile option), else None."""
    if not enabled:
        return None
    import cProfile

    return cProfile.Profile()


def spin_until(spin, t_end: float, profiler=None) -> None:
    """Call ``spin()`` until time.monotonic() reaches ``t_end``, under ``profiler`` if given."""
    if profiler is not None:
        profiler.enable()
    while time.monotonic() < t_end:
        spin()
    if profiler is not None:
        profiler.disable()


def parse_arguments(parser: argparse.ArgumentParser, argv: list[str] | None) -> argparse.Namespace:
    """Parse ``argv`` and set the environment up from it (see setup_environment)."""
    args = parser.parse_args(argv)
    setup_environment(args)
    return args


def print_child_result(result: object) -> int:
    """Print a child run's result as the ``RESULT <json>`` line the parent reads; return 0."""
    print("RESULT " + json.dumps(result), flush=True)
    return 0


def write_json(path: pathlib.Path | None, results: object) -> int:
    """Write ``results`` as JSON to ``path`` (the --json option) when one is given; return 0."""
    if path:
        path.write_text(json.dumps(results, indent=1))
    return 0


def cpu_snapshot() -> list[int]:
    """Return the aggregate ``cpu`` line of /proc/stat.

    In jiffies: user nice system idle iowait irq softirq steal.
    """
    try:
        for line in pathlib.Path("/proc/stat").read_text().splitlines():
            if line.startswith("cpu "):
                return [int(v) for v in line.split()[1:9]]
    except OSError:
        pass
    return [0] * 8


def machine_state(start: list[int], end: list[int] | None = None) -> str:
    """How busy the whole machine was between two snapshots.

    Busy / steal / idle shares of all CPUs.
    """
    end = end or cpu_snapshot()
    d = [b - a for a, b in zip(start, end)]
    total = sum(d) or 1
    busy = d[0] + d[1] + d[2] + d[5] + d[6]
    return (
        f"whole machine during the run: {100 * busy / total:.0f} % busy, {100 * d[7] / total:.0f} "
        f"% stolen by the hypervisor, {100 * (d[3] + d[4]) / total:.0f} % idle (all "
        f"{os.cpu_count()} CPUs); load {load()}")


def machine_shares(start: list[int], end: list[int] | None = None) -> str:
    """'busy/steal' percent of all CPUs between two snapshots (short form for table cells)."""
    end = end or cpu_snapshot()
    d = [b - a for a, b in zip(start, end)]
    total = sum(d) or 1
    return f"{100 * (d[0] + d[1] + d[2] + d[5] + d[6]) / total:.0f} / {100 * d[7] / total:.0f}"


def ask_until_it_knows_the_end_effector(ask, spin, timeout: float = 20.0) -> tuple[bool, str]:
    """Call ``ask()`` -> (accepted, message) until the generator knows the ik's end effector.

    Asked again while the generator refuses for want of the ik's end_effector (discovery takes a
    moment), spinning ``spin()`` in between; return the last answer.
    """
    deadline = time.monotonic() + timeout
    while True:
        accepted, message = ask()
        if accepted or "end_effector" not in message or time.monotonic() > deadline:
            return accepted, message
        spin()


def start_circle(generator, spin, revolutions: float, timeout: float = 20.0) -> tuple[bool, str]:
    """Start a circle on an in-process TrajectoryGeneratorNode.

    Asked again until it knows the end effector.
    """
    from pantograph_kinematics.path_spec import PathRequest

    request = PathRequest(shape="circle", revolutions=revolutions)
    return ask_until_it_knows_the_end_effector(lambda: generator.start(request)[:2], spin, timeout)


def time_calls(fn, n: int, warmup: int = 200) -> tuple[float, float, float, float]:
    """(median, p99, max) wall time of ``fn()`` in microseconds over ``n`` calls.

    And the mean CPU time per call (thread CPU clock over all ``n`` calls: time the scheduler gave
    to other processes is not in it, so it is the stable figure on a shared machine).
    """
    import numpy as np

    for _ in range(warmup):
        fn()
    samples = np.empty(n)
    clock = time.perf_counter_ns
    cpu0 = time.thread_time_ns()
    for i in range(n):
        t0 = clock()
        fn()
        samples[i] = clock() - t0
    cpu = (time.thread_time_ns() - cpu0) * 1e-3 / n
    samples *= 1e-3
    return float(np.median(samples)), float(np.percentile(samples, 99)), float(samples.max()), cpu

