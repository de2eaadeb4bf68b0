"""Two "hosts" on one machine: two network namespaces joined by a veth pair (issue 18).

Each namespace has its own address on a private /30 (``10.213.<octet>.1`` and ``.2``), its
loopback up, and the processes run in it with ``ip netns exec`` under
``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET`` (the one exception to LOCALHOST the tests allow: the
only peers reachable from these namespaces are the test's own). Faults are injected by taking
the link down and up (the kernel here has no netem and there is no iptables/nft).

Names carry a prefix and the creating process's pid (``pgnet<pid>a``/``b``, the veth ends
``pgn<pid>a``/``b``), so :func:`remove_leftovers` can remove what a crashed run left without
touching another run's. Needs root and ``ip``; :func:`unavailable` says why not otherwise.
Used by tests/test_network.py and bench/bench_hosts.py.
"""
from __future__ import annotations

import os
import shutil
import signal
import subprocess
import time

PREFIX = "pgnet"
VETH_PREFIX = "pgn"


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *args], capture_output=True, text=True, timeout=20, check=check)


def unavailable() -> str | None:
    """Why two namespaces cannot be made here (None when they can)."""
    if shutil.which("ip") is None:
        return "no `ip` command (iproute2): network namespaces cannot be made"
    if os.geteuid() != 0:
        return "not root: `ip netns add` needs CAP_SYS_ADMIN"
    probe = f"{PREFIX}probe{os.getpid()}"
    made = _ip("netns", "add", probe, check=False)
    if made.returncode != 0:
        return f"`ip netns add` failed: {made.stderr.strip()}"
    _ip("netns", "del", probe, check=False)
    return None


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _delete_namespace(name: str) -> None:
    """SIGKILL every process in the network namespace ``name``, then delete it."""
    for pid in _ip("netns", "pids", name, check=False).stdout.split():
        try:
            os.kill(int(pid), signal.SIGKILL)
        except (ProcessLookupError, ValueError):
            pass
    _ip("netns", "del", name, check=False)


def remove_leftovers() -> list[str]:
    """Delete the namespaces (and so their veth ends) of earlier runs whose process is gone."""
    removed = []
    listing = _ip("netns", "list", check=False).stdout.split("\n")
    for line in listing:
        name = line.split(" ")[0].strip()
        if not name.startswith(PREFIX):
            continue
        digits = "".join(ch for ch in name[len(PREFIX):] if ch.isdigit())
        if digits and not _alive(int(digits)):
            _delete_namespace(name)
            removed.append(name)
    for line in _ip("-o", "link", "show", check=False).stdout.splitlines():
        parts = line.split(":")
        if len(parts) > 1:
            dev = parts[1].strip().split("@")[0]
            digits = "".join(ch for ch in dev[len(VETH_PREFIX):] if ch.isdigit())
            if dev.startswith(VETH_PREFIX) and digits and not _alive(int(digits)):
                _ip("link", "del", dev, check=False)
                removed.append(dev)
    return removed


class TwoHosts:
    """Namespaces ``a`` (the card's host) and ``b`` joined by a veth pair.

    See the module docstring.

    ``octet`` picks the /30 (``10.213.<octet>.0/30``); ``domain_id`` is every process's
    ROS_DOMAIN_ID.
    """

    def __init__(self, domain_id: int, octet: int | None = None) -> None:
        self.domain_id = int(domain_id)
        self.octet = self.domain_id % 250 if octet is None else int(octet)
        pid = os.getpid()
        self.ns = {"a": f"{PREFIX}{pid}a", "b": f"{PREFIX}{pid}b"}
        self.dev = {"a": f"{VETH_PREFIX}{pid}a", "b": f"{VETH_PREFIX}{pid}b"}
        self.address = {"a": f"10.213.{self.octet}.1", "b": f"10.213.{self.octet}.2"}
        self.processes: list[subprocess.Popen] = []
        self._made: list[str] = []
        try:
            for host in ("a", "b"):
                _ip("netns", "add", self.ns[host])
                self._made.append(self.ns[host])
            _ip("link", "add", self.dev["a"], "type", "veth", "peer", "name", self.dev["b"])
            for host in ("a", "b"):
                _ip("link", "set", self.dev[host], "netns", self.ns[host])
                _ip("-n", self.ns[host], "addr", "add", f"{self.address[host]}/30", "dev",
                    self.dev[host])
                _ip("-n", self.ns[host], "link", "set", "lo", "up")
                _ip("-n", self.ns[host], "link", "set", self.dev[host], "up")
        except Exception:
            self.close()
            raise

    def env(self) -> dict[str, str]:
        """Return the environment of a process on either host."""
        env = os.environ.copy()
        env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "SUBNET"
        env["ROS_DOMAIN_ID"] = str(self.domain_id)
        env.pop("ROS_STATIC_PEERS", None)
        return env

    def command(self, host: str, argv: list[str]) -> list[str]:
        return ["ip", "netns", "exec", self.ns[host], *argv]

    def start(self, host: str, argv: list[str], log, **kwargs) -> subprocess.Popen:
        """Run ``argv`` on ``host`` (``ip netns exec`` execs it: the pid is the program's)."""
        proc = subprocess.Popen(self.command(host, argv), stdout=log, stderr=subprocess.STDOUT,
                                env=self.env(),
                                start_new_session=True, **kwargs)
        self.processes.append(proc)
        return proc

    def link(self, up: bool) -> None:
        """Take the link between the hosts down (both ends lose carrier) or up again."""
        _ip("-n", self.ns["a"], "link", "set", self.dev["a"], "up" if up else "down")

    def close(self) -> None:
        """Stop what runs in the namespaces (SIGINT, then SIGKILL) and delete them."""
        for proc in self.processes:
            if proc.poll() is None:
                try:
                    os.killpg(proc.pid, signal.SIGINT)
                except ProcessLookupError:
                    pass
        deadline = time.monotonic() + 10
        for proc in self.processes:
            try:
                proc.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(timeout=5)
        for name in self._made:
            _delete_namespace(name)
        self._made = []
        _ip("link", "del", self.dev["a"], check=False)  # if it never moved into a namespace
