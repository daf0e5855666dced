"""The lock-step loop through a zenoh router: router, bridge and simulator nodes, each where it is told to run.

    python -m preimpact_nodes.deploy --run-file RUN.json --node mujoco_node [--router-config FILE]
        [--bridge-config FILE] [--node-config FILE] [--endpoint tcp/127.0.0.1:PORT] [--out DIR] [--timeout-s S]

`launch.run_loop` is the one-host loop (the bridge listens, nodes connect, peer mode). This module is the
deployment of bridge/README.md, "Deployments": one router, one bridge (any number of robots) and one node per
robot, the bridge and the nodes in client mode connecting to the router's endpoint. Each role can be given a
command prefix (`Deployment.router_host` etc., e.g. `("ip", "netns", "exec", "sim")`), which is how the tests
put the simulator on another network host; the defaults run everything here with the shipped
`bridge/config/zenoh-router.json5` and `zenoh-client.json5` on a free port of 127.0.0.1.

Every process it starts is stopped by its PID on the way out (SIGTERM, then SIGKILL after 10 s), also on an
error. Exit status of the command: the bridge's, 5 when a node failed or the time ran out, 6 when the router
did not come up.
"""

from __future__ import annotations

import argparse
import json
import os
import selectors
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Final

from . import launch

CONFIG_DIR: Final = Path(__file__).resolve().parents[2] / "config"
ROUTER_CONFIG: Final = CONFIG_DIR / "zenoh-router.json5"
CLIENT_CONFIG: Final = CONFIG_DIR / "zenoh-client.json5"
EXIT_ROUTER: Final = 6
ROUTER_READY_S: Final = 20.0


class RouterError(RuntimeError):
    """The router did not print its ready line in time (its stderr says why)."""


@dataclass(frozen=True)
class Deployment:
    """Who runs where, with which zenoh configuration, meeting at `endpoint` (the router's listen endpoint)."""

    endpoint: str
    router_config: Path = ROUTER_CONFIG
    bridge_config: Path = CLIENT_CONFIG
    node_config: Path = CLIENT_CONFIG
    router_host: tuple[str, ...] = ()
    bridge_host: tuple[str, ...] = ()
    node_host: tuple[str, ...] = ()
    router_set: tuple[str, ...] = ()  # `--set KEY=JSON5` overrides of the router's configuration

    def topology(self) -> launch.Topology:
        """The bridge's and the nodes' side of it, for `launch.run_loop`: both connect to the router."""
        return launch.Topology(
            endpoint=self.endpoint,
            bridge_listens=False,
            bridge_config=self.bridge_config,
            node_config=self.node_config,
            bridge_prefix=self.bridge_host,
            node_prefix=self.node_host,
        )


def local(scheme: str = "tcp") -> Deployment:
    """Everything on this host, the router on a free port of 127.0.0.1."""
    return Deployment(endpoint=f"{scheme}/127.0.0.1:{launch.free_port()}")


def start_router(
    dep: Deployment, log: Path, env: dict[str, str] | None = None, max_wall_s: float = 600.0
) -> subprocess.Popen[bytes]:
    """Starts the router of `dep` and returns once it is listening; raises RouterError (after stopping it) if
    it exits or stays silent for ROUTER_READY_S."""
    args = [*dep.router_host, sys.executable, "-m", "preimpact_nodes.router", "--zenoh-config"]
    args += [str(dep.router_config), "--listen", dep.endpoint, "--max-wall-s", str(max_wall_s)]
    for item in dep.router_set:
        args += ["--set", item]
    with log.open("wb") as err:
        popen = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=err, env={**os.environ, **(env or {})})
    assert popen.stdout is not None
    os.set_blocking(popen.stdout.fileno(), False)
    sel = selectors.DefaultSelector()
    sel.register(popen.stdout, selectors.EVENT_READ)
    deadline = time.monotonic() + ROUTER_READY_S
    seen = b""
    try:
        while b"\n" not in seen:
            left = deadline - time.monotonic()
            if left <= 0 or popen.poll() is not None:
                launch._stop(popen)
                detail = log.read_text(errors="replace").strip()[-2000:]
                raise RouterError(
                    f"router on {dep.endpoint} did not come up: {detail or seen.decode(errors='replace')}"
                )
            if sel.select(min(left, 0.1)):
                seen += popen.stdout.read() or b""
    finally:
        sel.close()
    if not seen.startswith(b"router ready"):
        launch._stop(popen)
        raise RouterError(f"router on {dep.endpoint}: unexpected output {seen!r}")
    return popen


def run(
    dep: Deployment,
    run_file: Path,
    node: str,
    out: Path,
    node_args: Sequence[str] = (),
    bridge: Path | None = None,
    timeout_s: float = 600.0,
    env: dict[str, str] | None = None,
    bridge_args: Sequence[str] = (),
) -> launch.LoopResult:
    """Runs the loop of `run_file` through the router of `dep` and returns what it left (router stopped)."""
    out.mkdir(parents=True, exist_ok=True)
    router = start_router(dep, out / "router.log", env, max_wall_s=timeout_s + 60.0)
    try:
        return launch.run_loop(
            run_file,
            node,
            out,
            node_args=node_args,
            bridge=bridge,
            timeout_s=timeout_s,
            env=env,
            bridge_args=bridge_args,
            topology=dep.topology(),
        )
    finally:
        launch._stop(router)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--run-file", type=Path, required=True)
    ap.add_argument("--node", default="mujoco_node", help="node module: mujoco_node | drake_node | replay_node")
    ap.add_argument("--node-arg", action="append", default=[], help="an argument for every node (repeatable)")
    ap.add_argument("--router-config", type=Path, default=ROUTER_CONFIG)
    ap.add_argument("--bridge-config", type=Path, default=CLIENT_CONFIG)
    ap.add_argument("--node-config", type=Path, default=CLIENT_CONFIG)
    ap.add_argument("--endpoint", default=None, help="the router's endpoint (default: a free tcp port of 127.0.0.1)")
    ap.add_argument("--out", type=Path, default=Path("bridge-run"))
    ap.add_argument("--bridge", type=Path, default=None, help="preimpact-bridge binary")
    ap.add_argument("--timeout-s", type=float, default=600.0)
    a = ap.parse_args(argv)
    if a.node not in launch.NODES:
        ap.error(f"--node {a.node}: not a node of this package ({', '.join(launch.NODES)})")
    if not (a.timeout_s > 0):
        ap.error("--timeout-s must be > 0")
    dep = Deployment(
        endpoint=a.endpoint or local().endpoint,
        router_config=a.router_config,
        bridge_config=a.bridge_config,
        node_config=a.node_config,
    )
    try:
        result = run(dep, a.run_file, a.node, a.out, a.node_arg, a.bridge, a.timeout_s)
    except RouterError as e:
        print(f"error: {e}", file=sys.stderr)
        return EXIT_ROUTER
    except (OSError, ValueError, KeyError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    print(launch.bridge_table(a.out / "bridge.log"))
    print(launch.summary(result))
    print(json.dumps({"bridge": result.bridge_status, "nodes": result.node_status}))
    if result.bridge_status != 0:
        return result.bridge_status
    return 0 if result.ok else launch.EXIT_NODE_FAILED


if __name__ == "__main__":
    sys.exit(main())
