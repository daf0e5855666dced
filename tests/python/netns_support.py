"""Two network hosts on this machine for the deployment tests: network namespaces joined by a veth pair.

`two_hosts()` creates namespaces `<tag>c` (the control host: router and bridge, CTL_ADDR) and `<tag>s` (the
simulator host, SIM_ADDR), a veth pair between them and loopback up in each, and deletes both namespaces (with
the veth pair and every address) on the way out. It needs root and iproute2 (`ip`; scripts/setup.sh installs
it). Where namespaces cannot be created, the test fails and says why, unless PREIMPACT_ALLOW_NO_NETNS=1 lets
it skip (a skip that says the same reason).
"""

from __future__ import annotations

import itertools
import os
import shutil
import subprocess
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass

import pytest

ALLOW_SKIP = "PREIMPACT_ALLOW_NO_NETNS"
CTL_ADDR = "10.77.0.1"
SIM_ADDR = "10.77.0.2"
_counter = itertools.count()


@dataclass(frozen=True)
class Hosts:
    """The two namespaces: command prefixes that run a program on each, and their addresses."""

    ctl: str
    sim: str

    @property
    def on_ctl(self) -> tuple[str, ...]:
        return ("ip", "netns", "exec", self.ctl)

    @property
    def on_sim(self) -> tuple[str, ...]:
        return ("ip", "netns", "exec", self.sim)


def _ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True, text=True, timeout=10)


def _unavailable(reason: str) -> None:
    text = f"network namespaces unavailable: {reason}"
    if os.environ.get(ALLOW_SKIP) == "1":
        pytest.skip(f"{text} ({ALLOW_SKIP}=1 allows the skip)")
    pytest.fail(f"{text}; run as root with iproute2, or set {ALLOW_SKIP}=1 to skip explicitly", pytrace=False)


@contextmanager
def two_hosts() -> Iterator[Hosts]:
    if shutil.which("ip") is None:
        _unavailable("no `ip` command (iproute2)")
    tag = f"pi{os.getpid() % 100000}x{next(_counter)}"
    hosts = Hosts(ctl=f"{tag}c", sim=f"{tag}s")
    made: list[str] = []
    try:
        try:
            for ns in (hosts.ctl, hosts.sim):
                _ip("netns", "add", ns)
                made.append(ns)
            # veth names are ≤ 15 characters; created inside the control namespace, one end moved over.
            _ip("-n", hosts.ctl, "link", "add", "veth-c", "type", "veth", "peer", "name", "veth-s")
            _ip("-n", hosts.ctl, "link", "set", "veth-s", "netns", hosts.sim)
            for ns, dev, addr in ((hosts.ctl, "veth-c", CTL_ADDR), (hosts.sim, "veth-s", SIM_ADDR)):
                _ip("-n", ns, "addr", "add", f"{addr}/24", "dev", dev)
                _ip("-n", ns, "link", "set", dev, "up")
                _ip("-n", ns, "link", "set", "lo", "up")
        except (subprocess.CalledProcessError, OSError, subprocess.TimeoutExpired) as e:
            detail = e.stderr.strip() if isinstance(e, subprocess.CalledProcessError) and e.stderr else str(e)
            _unavailable(f"`ip` failed: {detail}")
        yield hosts
    finally:
        for ns in made:
            subprocess.run(["ip", "netns", "del", ns], capture_output=True, timeout=10, check=False)
