"""Runs one lock-step loop with nothing started by hand: `preimpact-bridge run` and one node per robot.

    python -m preimpact_nodes.launch --run-file RUN.json --node mujoco_node [--node-arg=--payload-mass=1.5] \
        [--out DIR] [--bridge PATH] [--timeout-s S]

Picks a free tcp port on 127.0.0.1, starts the bridge listening there and, for every robot of the run file,
the node connecting to it (`--runs 1`, its run log and statistics in `--out`), waits for all of them (bounded
by `--timeout-s`), and prints the bridge's statistics table (its stderr) followed by a one-line summary per
robot. Every process it started is stopped by its PID on the way out, also on an error or Ctrl-C. Exit status:
the bridge's, or 5 when a node failed or the time ran out.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

from . import zconfig

ROOT: Final = Path(__file__).resolve().parents[3]
EXIT_NODE_FAILED: Final = 5
NODES: Final = ("mujoco_node", "drake_node", "replay_node")


def free_port() -> int:
    """A tcp port on 127.0.0.1 that nothing listens on now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def default_bridge() -> Path:
    """$PREIMPACT_BRIDGE_BIN, else the newer of the source tree's debug and release builds (a stale release
    build left by a benchmark must not shadow the dev build both commands make)."""
    env = os.environ.get("PREIMPACT_BRIDGE_BIN")
    if env:
        return Path(env)
    built = [p for p in (ROOT / "target" / prof / "preimpact-bridge" for prof in ("debug", "release")) if p.is_file()]
    if built:
        return max(built, key=lambda p: p.stat().st_mtime)
    return ROOT / "target" / "debug" / "preimpact-bridge"


@dataclass
class LoopResult:
    """What one loop left: the bridge's exit status and statistics, and each node's statistics and log."""

    bridge_status: int
    bridge_stats: dict[str, Any]
    node_status: dict[str, int]
    node_stats: dict[str, dict[str, Any]] = field(default_factory=dict)
    node_logs: dict[str, Path] = field(default_factory=dict)
    wall_s: float = 0.0

    @property
    def ok(self) -> bool:
        return self.bridge_status == 0 and all(s == 0 for s in self.node_status.values())


def _stop(popen: subprocess.Popen[bytes]) -> None:
    if popen.poll() is None:
        popen.send_signal(signal.SIGTERM)
        try:
            popen.wait(10)
        except subprocess.TimeoutExpired:
            popen.kill()
            popen.wait(10)


@dataclass(frozen=True)
class Topology:
    """Where the loop's processes meet. The default (`endpoint` None): the bridge listens on a free tcp port of
    127.0.0.1 and the nodes connect to it, all with `zenoh_config`. With a router (preimpact_nodes.deploy),
    `bridge_listens` is False and both sides connect to `endpoint` with their own configurations; the
    prefixes run a side elsewhere (e.g. `ip netns exec NAME`)."""

    endpoint: str | None = None
    bridge_listens: bool = True
    bridge_config: Path | None = None
    node_config: Path | None = None
    bridge_prefix: tuple[str, ...] = ()
    node_prefix: tuple[str, ...] = ()


def run_loop(
    run_file: Path,
    node: str,
    out: Path,
    node_args: Sequence[str] = (),
    bridge: Path | None = None,
    zenoh_config: Path = zconfig.DEFAULT_CONFIG,
    timeout_s: float = 600.0,
    env: dict[str, str] | None = None,
    bridge_args: Sequence[str] = (),
    topology: Topology = Topology(),
) -> LoopResult:
    """Runs the loop of `run_file` against `node` (a module of this package) and returns what it left."""
    bridge = bridge or default_bridge()
    if not bridge.is_file():
        raise FileNotFoundError(f"{bridge}: build it with `cargo build -p preimpact-bridge`")
    run = json.loads(run_file.read_text())
    robots = [str(r["id"]) for r in run.get("robots", [])]
    out.mkdir(parents=True, exist_ok=True)
    endpoint = topology.endpoint or f"tcp/127.0.0.1:{free_port()}"
    bridge_config = topology.bridge_config or zenoh_config
    full_env = {**os.environ, **(env or {})}
    stats_json = out / "bridge-stats.json"
    started: list[subprocess.Popen[bytes]] = []
    t0 = time.monotonic()
    try:
        with (out / "bridge.log").open("wb") as err:
            side = "--listen" if topology.bridge_listens else "--connect"
            b = subprocess.Popen(
                [*topology.bridge_prefix, str(bridge), "run", "--run-file", str(run_file)]
                + ["--zenoh-config", str(bridge_config), side, endpoint, "--stats-json", str(stats_json)]
                + list(bridge_args),
                stdout=subprocess.DEVNULL,
                stderr=err,
                env=full_env,
            )
        started.append(b)
        nodes: dict[str, subprocess.Popen[bytes]] = {}
        for rid in robots:
            args = [*topology.node_prefix, sys.executable, "-m", f"preimpact_nodes.{node}", "--robot", rid]
            args += ["--connect", endpoint, "--zenoh-config", str(topology.node_config or zenoh_config)]
            args += ["--runs", "1", "--max-wall-s", str(timeout_s)]
            args += ["--log", str(out / f"{rid}.csv"), "--stats-json", str(out / f"{rid}-stats.json"), "--quiet"]
            with (out / f"{rid}.log").open("wb") as err:
                nodes[rid] = subprocess.Popen([*args, *node_args], stderr=err, env=full_env)
            started.append(nodes[rid])
        deadline = t0 + timeout_s
        status: dict[str, int] = {}
        # Wait for the nodes, but not for a bridge that already failed (they would wait for it until their
        # own time limit): its exit ends the loop.
        while time.monotonic() < deadline and any(p.poll() is None for p in nodes.values()):
            if b.poll() not in (None, 0):
                break
            time.sleep(0.05)
        for rid, popen in nodes.items():
            code = popen.poll()
            status[rid] = EXIT_NODE_FAILED if code is None else code
        try:
            bridge_status = b.wait(max(deadline - time.monotonic(), 30.0))
        except subprocess.TimeoutExpired:
            bridge_status = EXIT_NODE_FAILED
    finally:
        for popen in started:
            _stop(popen)
    result = LoopResult(bridge_status, {}, status, wall_s=time.monotonic() - t0)
    if stats_json.is_file():
        result.bridge_stats = json.loads(stats_json.read_text())
    for rid in robots:
        path = out / f"{rid}-stats.json"
        if path.is_file():
            result.node_stats[rid] = json.loads(path.read_text())
        result.node_logs[rid] = out / f"{rid}.csv"
    return result


def bridge_table(log: Path) -> str:
    """The statistics table the bridge prints at the end of its stderr (after its progress lines)."""
    lines = log.read_text(errors="replace").splitlines() if log.is_file() else []
    start = next((i for i, line in enumerate(lines) if line.startswith("robot ")), len(lines))
    return "\n".join(lines[start:])


def summary(result: LoopResult) -> str:
    lines = []
    for rid, s in result.node_stats.items():
        rtt = s.get("rtt_us", {})
        lines.append(
            f"{rid}: {s.get('steps')} steps, {s.get('applied')} applied, {s.get('missed')} missed, "
            f"round trip p50 {rtt.get('p50', float('nan')):.0f} µs p99 {rtt.get('p99', float('nan')):.0f} µs, "
            f"real-time factor {s.get('real_time_factor', float('nan')):.2f}"
        )
    lines.append(f"wall {result.wall_s:.1f} s; bridge exit {result.bridge_status}; nodes {result.node_status}")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--run-file", type=Path, required=True)
    ap.add_argument("--node", default="mujoco_node", help="node module: mujoco_node | drake_node | replay_node")
    ap.add_argument("--node-arg", action="append", default=[], help="an argument for every node (repeatable)")
    ap.add_argument("--out", type=Path, default=Path("bridge-run"), help="logs and statistics go here")
    ap.add_argument("--bridge", type=Path, default=None, help="preimpact-bridge binary")
    ap.add_argument("--zenoh-config", type=Path, default=zconfig.DEFAULT_CONFIG)
    ap.add_argument("--timeout-s", type=float, default=600.0, help="bound of the whole loop")
    a = ap.parse_args(argv)
    if a.node not in NODES:
        ap.error(f"--node {a.node}: not a node of this package ({', '.join(NODES)})")
    if not (a.timeout_s > 0):
        ap.error("--timeout-s must be > 0")
    try:
        result = run_loop(a.run_file, a.node, a.out, a.node_arg, a.bridge, a.zenoh_config, a.timeout_s)
    except (OSError, ValueError, KeyError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    print(bridge_table(a.out / "bridge.log"))
    print(summary(result))
    if result.bridge_status != 0:
        return result.bridge_status
    return 0 if result.ok else EXIT_NODE_FAILED


if __name__ == "__main__":
    sys.exit(main())
