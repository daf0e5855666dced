"""The lock-step loop across two network hosts through a zenoh router (bridge/README.md, "Deployments").

Two network namespaces joined by a veth pair (netns_support): the control host runs the router
(preimpact_nodes.router, tcp on its veth address) and the bridge, the simulator host runs the MuJoCo node;
bridge and node are zenoh clients (bridge/config/zenoh-client.json5) and reach each other only through the
router. The closed loop with one impact must run as on one host: every state answered, every command applied,
bit for bit the τ the FMU computed (the bridge's --record), the rotor on the table and off again.
"""

from __future__ import annotations

import csv
import math
import socket
import subprocess
import sys
from pathlib import Path

from preimpact_nodes import deploy
from preimpact_nodes.mujoco_node import ROTOR_OVERHANG, TABLE_TOP

from bridge_support import CONTACT, bridge_bin, bridge_cannot_open, floats, read_log, write_run_file
from netns_support import CTL_ADDR, two_hosts

PAYLOAD = {"payload.mass": 0.75, "contact.offset[3]": ROTOR_OVERHANG}
PORT = 7447


def recorded_tau(path: Path) -> dict[int, list[float]]:
    """τ per answered state k from the bridge's `--record` CSV (bridge/README.md, "Recording")."""
    with path.open(newline="") as f:
        return {int(r["k"]): [float(r[f"tau[{i}]"]) for i in range(1, 8)] for r in csv.DictReader(f)}


def test_closed_loop_across_two_hosts_through_a_router(tmp_path: Path) -> None:
    steps = 8000
    impacts = [{"t": 1.0, "position": [0.5, 0.0, TABLE_TOP], "normal": [0, 0, 1], "force": 20.0}]
    run = write_run_file(tmp_path, [{"id": "panda0", "parameters": PAYLOAD, "impacts": impacts}], steps)
    record = tmp_path / "record"
    with two_hosts() as hosts:
        # The simulator host reaches the control host only over the veth pair: nothing of the control host
        # is on its loopback.
        probe = (
            f"import socket,sys\ntry: socket.create_connection(('127.0.0.1', {PORT}), 2)\nexcept OSError: sys.exit(3)"
        )
        isolated = subprocess.run([*hosts.on_sim, sys.executable, "-c", probe], timeout=20, check=False)
        dep = deploy.Deployment(
            endpoint=f"tcp/{CTL_ADDR}:{PORT}",
            router_host=hosts.on_ctl,
            bridge_host=hosts.on_ctl,
            node_host=hosts.on_sim,
        )
        result = deploy.run(
            dep,
            run,
            "mujoco_node",
            tmp_path / "out",
            bridge=bridge_bin(),
            timeout_s=240.0,
            bridge_args=["--record", str(record)],
        )
        during = subprocess.run([*hosts.on_sim, sys.executable, "-c", probe], timeout=20, check=False)
    log = (tmp_path / "out" / "bridge.log").read_text(errors="replace")
    assert result.ok, f"{result.bridge_status} {result.node_status}\n{log[-3000:]}"
    assert isolated.returncode == 3 and during.returncode == 3, "the simulator host must not see the router locally"
    stats = result.bridge_stats["robots"][0]
    assert stats["result"] == "completed" and stats["steps"] == steps, stats
    sim = result.node_stats["panda0"]
    assert sim["applied"] == steps and sim["missed"] == 0, sim
    assert sum(sim["discarded"].values()) == 0, sim
    rows = read_log(result.node_logs["panda0"])
    tau = recorded_tau(record / "panda0.fmu.csv")
    assert [int(r["k"]) for r in rows] == list(range(steps)) == sorted(tau)
    assert all(r["source"] == "command" for r in rows)
    mismatched = [int(r["k"]) for r in rows if floats(r, "tau") != tau[int(r["k"])]]
    assert not mismatched, f"applied τ differs from the FMU's at k = {mismatched[:10]}"
    contact = [int(r["k"]) for r in rows if int(r["flags"]) & CONTACT]
    assert contact and contact[0] > 1000, "the rotor touches the table only after the request"
    peak = max(abs(float(r["fz"])) for r in rows)
    assert 2.0 < peak < 150.0, peak
    assert contact[-1] < steps - 500, "the planner retreats after the impact"
    assert all(math.isfinite(x) for r in rows for x in floats(r, "q"))
    rtt = sim["rtt_us"]
    print(
        f"two hosts through a router: {steps} steps in {result.wall_s:.1f} s, round trip p50 {rtt['p50']:.0f} µs "
        f"p99 {rtt['p99']:.0f} µs, contact k = {contact[0]}..{contact[-1]}, peak {peak:.1f} N"
    )


def test_an_unreachable_router_is_a_clear_error_at_once(tmp_path: Path) -> None:
    """A client-mode bridge whose router is not there exits 1 with one `error:` line (no hanging, no panic)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    done = bridge_cannot_open(tmp_path, deploy.CLIENT_CONFIG, f"tcp/127.0.0.1:{port}")
    assert "zenoh" in done.stderr, done.stderr
