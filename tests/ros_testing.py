"""Helpers for the cross-package and end-to-end tests (imported by conftest and tests).

Every ROS process these tests start runs with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST and the test
run's own ROS_DOMAIN_ID (set by scripts/run-tests; DESIGN section 7). Tests wait for graph
conditions, never for fixed sleeps.
"""
from __future__ import annotations

import os
import pathlib
import signal
import subprocess
import sys
import time
from typing import Callable

ROOT = pathlib.Path(__file__).resolve().parents[1]
INSTALL = ROOT / "install"
PACKAGES = ("pantograph_common", "pantograph_kinematics", "pantograph_sim", "pantograph_driver", "pantograph_control")

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_DOMAIN_ID", str(110 + os.getpid() % 90))


def clean_stale_fastdds_shm(domain_id: int | None = None) -> list[str]:
    """Remove the shared-memory files that SIGKILLed Fast DDS participants of this ROS domain
    left in /dev/shm; return their names.

    A participant killed while it held a shared-memory port leaves the port's files behind, and a
    participant created later that opens one of them may wait forever in Fast DDS (seen: a node
    hanging in ``SharedMemGlobal::open_port_internal`` before its first log line;
    eProsima/Fast-DDS#1144, #5053). ``fastdds shm clean`` (Fast DDS's own tool) removes the ports
    and segments whose lock files no live process holds; a port file without a lock file (opened by a
    writer) is removed here when no live process has it mapped or open. Only this domain's ports
    (7400 + 250 * domain + ...) are touched, so other users' participants are left alone."""
    domain = int(os.environ.get("ROS_DOMAIN_ID", "0") if domain_id is None else domain_id)
    shm = pathlib.Path("/dev/shm")
    if not shm.is_dir():
        return []
    tool = pathlib.Path(sys.executable).parent / "fastdds"
    if tool.exists():
        subprocess.run([str(tool), "shm", "clean"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, timeout=60,
                       check=False)
    in_use: set[str] = set()
    for proc in pathlib.Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            in_use.update(line.split()[-1] for line in (proc / "maps").read_text().splitlines() if "/dev/shm/" in line)
            in_use.update(os.readlink(fd) for fd in (proc / "fd").iterdir())
        except OSError:  # gone, or not ours to read
            continue
    low, high = 7400 + 250 * domain, 7400 + 250 * (domain + 1)
    removed = []
    for path in shm.glob("fastrtps_port*"):
        digits = path.name[len("fastrtps_port"):].split("_")[0]
        if not digits.isdigit() or not low <= int(digits) < high or path.name.endswith(("_el", "_sl")):
            continue
        group = [path, shm / f"{path.name}_el", shm / f"{path.name}_sl", shm / f"sem.{path.name}_mutex"]
        if any(str(f) in in_use for f in group):
            continue
        for f in group:
            try:
                f.unlink()
                removed.append(f.name)
            except FileNotFoundError:
                pass
    return removed


def wait_for(condition: Callable[[], bool], timeout: float, what: str, spin: Callable[[], None] | None = None) -> None:
    """Poll ``condition`` (spinning ``spin`` between polls) until true; fail naming ``what``."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if condition():
            return
        if spin is not None:
            spin()
        else:
            time.sleep(0.02)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")



class Process:
    """A node executable run as a child process, stopped with SIGINT at teardown."""

    def __init__(self, argv: list[str], log_path: pathlib.Path) -> None:
        self.argv = argv
        self.log_path = log_path
        self._log = open(log_path, "wb")
        self.popen = subprocess.Popen(argv, stdout=self._log, stderr=subprocess.STDOUT, env=os.environ.copy(), start_new_session=True)

    def output(self) -> str:
        if not self._log.closed:
            self._log.flush()
        return self.log_path.read_text(errors="replace")

    def interrupt(self, timeout: float = 30.0) -> int:
        if self.popen.poll() is None:
            self.popen.send_signal(signal.SIGINT)
        try:
            return self.popen.wait(timeout=timeout)
        finally:
            self._log.close()

    def kill(self) -> None:
        if self.popen.poll() is None:
            os.killpg(self.popen.pid, signal.SIGKILL)
            self.popen.wait(timeout=5)
        self._log.close()


def executable(package: str, name: str) -> pathlib.Path:
    """Path of an installed executable, as ``ros2 run package name`` would find it."""
    return INSTALL / package / "lib" / package / name
