"""`preimpact-bridge` with PreImpact.fmu in lock-step against the MuJoCo node, end to end (bridge/PROTOCOL.md).

Each test starts the bridge and the node(s) as processes on 127.0.0.1 (a free port each), and reads the
bridge's statistics JSON and the node's run log and statistics. Covered: a closed loop with one impact on the
table, two robots served by one bridge, the simulator killed mid-run, the bridge killed mid-run (safe hold,
error, then a restarted bridge runs again against the same node), Ctrl-C, and real-time pacing.
"""

from __future__ import annotations

import json
import math
import re
import signal
import time
from pathlib import Path
from typing import Any

from preimpact_nodes.mujoco_node import ROTOR_OVERHANG, TABLE_TOP

from bridge_support import (
    CONTACT,
    Proc,
    Procs,
    bridge_args,
    finite_within_limits,
    floats,
    free_port,
    node_args,
    read_log,
    wait_for,
    write_run_file,
)
from conftest import assert_absolute_schedule, cli_json

# The node's rotor: COM at the tool frame, its face (the contact point) ROTOR_OVERHANG beyond it.
PAYLOAD = {
    "payload.mass": 0.75,
    "payload.com[1]": 0.0,
    "payload.com[2]": 0.0,
    "payload.com[3]": 0.0,
    "contact.offset[3]": ROTOR_OVERHANG,
}
# A progress line of the bridge: `<robot> <k>/<steps> t=<s> s rtf=<x>` (bridge/README.md).
PROGRESS = re.compile(r"^\S+ [1-9]\d*/\d+ t=", re.M)
# The impact target: where the rotor's face meets the table.
TARGET = [0.5, 0.0, TABLE_TOP]


def tool_position(q: list[float]) -> list[float]:
    position: list[float] = cli_json("model", "--q=" + ",".join(repr(x) for x in q))["position"]
    return position


def robot(rid: str, **fields: Any) -> dict[str, Any]:
    return {"id": rid, "parameters": dict(PAYLOAD), **fields}


def started(bridge: Proc, timeout: float = 60.0) -> None:
    """Waits until the bridge reports progress of a running loop (its first progress line)."""
    wait_for(
        lambda: PROGRESS.search(bridge.err()) is not None or not bridge.running(),
        timeout,
        f"the bridge's progress\n{bridge.output()}",
    )
    assert bridge.running(), bridge.output()


def test_closed_loop_impact_through_the_bridge(procs: Procs, tmp_path: Path) -> None:
    port = free_port()
    steps = 8000
    impacts = [{"t": 1.0, "position": TARGET, "normal": [0, 0, 1], "force": 20.0, "repetitions": 1}]
    run = write_run_file(tmp_path, [robot("panda0", impacts=impacts)], steps)
    log, stats_path = tmp_path / "node.csv", tmp_path / "node.json"
    bridge = procs.start("bridge", bridge_args(run, port))
    t0 = time.monotonic()
    node = procs.start("mujoco", node_args("mujoco_node", "panda0", port, log, stats_path))
    assert node.wait(120) == 0, node.output()
    assert bridge.wait(30) == 0, bridge.output()
    wall = time.monotonic() - t0

    stats = bridge.stats()["robots"][0]
    assert stats["result"] == "completed" and stats["steps"] == steps, stats
    assert stats["statuses"]["ok"] == steps and stats["fmu_steps"] == steps - 1, stats  # a status per command
    sim = json.loads(stats_path.read_text())
    assert sim["applied"] == steps and sim["missed"] == 0, sim
    assert sum(sim["discarded"].values()) == 0, sim
    rows = read_log(log)
    assert [int(r["k"]) for r in rows] == list(range(steps))
    assert all(r["source"] == "command" for r in rows)
    assert all(math.isclose(float(r["t"]), int(r["k"]) * 1e-3, abs_tol=1e-12) for r in rows), "t = k · step"
    assert all(finite_within_limits(floats(r, "tau")) for r in rows)
    contact = [int(r["k"]) for r in rows if int(r["flags"]) & CONTACT]
    assert contact, "the rotor never touched the table"
    assert contact[0] > 1000, "no contact before the request"
    peak = max(abs(float(r["fz"])) for r in rows)
    # 20 N requested; the force map is not identified for MuJoCo's contact yet (the experiments issue), so only
    # the order of magnitude is checked here: it touched, and it did not push through the table.
    assert 2.0 < peak < 150.0, peak
    assert contact[-1] < steps - 500, "the planner retreats after the impact"
    print(
        f"closed loop: {steps} steps, {wall:.2f} s wall with start-up; contact at k = {contact[0]}, peak {peak:.1f} N"
    )


def test_two_robots_served_at_once(procs: Procs, tmp_path: Path) -> None:
    port = free_port()
    steps = 1500
    run = write_run_file(tmp_path, [robot("left"), robot("right")], steps, fmu_version=3)
    bridge = procs.start("bridge", bridge_args(run, port))
    nodes = {
        rid: procs.start(rid, node_args("mujoco_node", rid, port, tmp_path / f"{rid}.csv", tmp_path / f"{rid}.json"))
        for rid in ("left", "right")
    }
    for node in nodes.values():
        assert node.wait(120) == 0, node.output()
    assert bridge.wait(30) == 0, bridge.output()
    stats = bridge.stats()
    assert stats["result"] == "completed"
    assert sorted(r["id"] for r in stats["robots"]) == ["left", "right"]
    for r in stats["robots"]:
        assert r["result"] == "completed" and r["steps"] == steps, r
    for rid in nodes:
        rows = read_log(tmp_path / f"{rid}.csv")
        assert len(rows) == steps and all(row["source"] == "command" for row in rows)
        # Holding: the tool stays where it started (level 2's joint mid-range task may move the elbow in the
        # null space, so the check is the tool's position by the core's forward kinematics, not q).
        start, end = (tool_position(floats(rows[i], "q")) for i in (0, -1))
        assert max(abs(a - b) for a, b in zip(start, end, strict=True)) < 2e-3, (start, end)


def test_a_killed_simulator_ends_the_run_within_the_timeout(procs: Procs, tmp_path: Path) -> None:
    port = free_port()
    run = write_run_file(
        tmp_path, [robot("panda0")], 600_000, timeouts={"state_ns": 1_000_000_000, "max_state_timeouts": 3}
    )
    bridge = procs.start("bridge", bridge_args(run, port))
    node = procs.start("mujoco", node_args("mujoco_node", "panda0", port, max_wall_s=300))
    started(bridge)
    node.signal(signal.SIGKILL)
    t0 = time.monotonic()
    code = bridge.wait(20)
    elapsed = time.monotonic() - t0
    assert code == 3, bridge.output()
    stats = bridge.stats()["robots"][0]
    assert stats["result"] == "lost" and 0 < stats["steps"] < 600_000, stats
    assert elapsed < 3.5, f"noticed after {elapsed:.2f} s (timeouts: 3 × 1 s)"
    assert "panicked" not in bridge.err()


def test_a_killed_bridge_leaves_the_node_in_safe_hold_and_a_new_bridge_runs(procs: Procs, tmp_path: Path) -> None:
    port = free_port()
    max_misses = 8
    timeouts = {"command_ns": 100_000_000, "max_misses": max_misses}
    run = write_run_file(tmp_path, [robot("panda0")], 600_000, timeouts=timeouts)
    log, stats_path = tmp_path / "node.csv", tmp_path / "node.json"
    node = procs.start("mujoco", node_args("mujoco_node", "panda0", port, log, stats_path, runs=2))
    first = procs.start("bridge1", bridge_args(run, port))
    started(first)
    first.signal(signal.SIGKILL)
    first.wait(10)
    wait_for(lambda: stats_path.is_file(), 30, f"the node's first run to end\n{node.output()}")
    stats = json.loads(stats_path.read_text())
    assert stats["missed"] == max_misses and stats["max_consecutive_missed"] == max_misses, stats
    rows = read_log(log)
    sources = [r["source"] for r in rows]
    last_command = max(i for i, s in enumerate(sources) if s == "command")
    # Safe hold from the first period without a command, for exactly max_misses periods; then time stops.
    assert sources[last_command + 1 :] == ["hold"] * max_misses, sources[last_command - 3 :]
    assert all(s == "command" for s in sources[: last_command + 1])
    held = [floats(r, "q") for r in rows[last_command:]]
    assert max(abs(a - b) for a, b in zip(held[-1], held[0], strict=True)) < 0.01, "the hold keeps the arm up"
    stats_path.unlink()

    second = procs.start("bridge2", bridge_args(write_run_file(tmp_path, [robot("panda0")], 500, name="r2.json"), port))
    assert second.wait(60) == 0, second.output() + node.output()
    assert node.wait(30) == 0, node.output()
    assert second.stats()["robots"][0]["result"] == "completed"
    assert json.loads(stats_path.read_text())["applied"] == 500


def test_ctrl_c_stops_the_run_cleanly(procs: Procs, tmp_path: Path) -> None:
    port = free_port()
    run = write_run_file(tmp_path, [robot("panda0")], 600_000)
    log, stats_path = tmp_path / "node.csv", tmp_path / "node.json"
    bridge = procs.start("bridge", bridge_args(run, port))
    node = procs.start("mujoco", node_args("mujoco_node", "panda0", port, log, stats_path, max_wall_s=300))
    started(bridge)
    bridge.signal(signal.SIGINT)
    assert bridge.wait(15) == 130, bridge.output()
    assert node.wait(30) == 0, node.output()  # it got `stop`: its one run is over
    stats = bridge.stats()["robots"][0]
    assert stats["result"] == "interrupted", stats
    sim = json.loads(stats_path.read_text())
    assert sim["missed"] == 0 and sim["applied"] == stats["steps"], (sim, stats)
    assert all(r["source"] == "command" for r in read_log(log))


def test_realtime_pacing_keeps_an_absolute_schedule(procs: Procs, tmp_path: Path) -> None:
    port = free_port()
    steps = 1500
    # A command later than its period is a miss (held), legitimately so on a loaded machine: max_misses is
    # large so that load cannot end the run; the schedule is what is checked.
    run = write_run_file(tmp_path, [robot("panda0")], steps, pacing="realtime", timeouts={"max_misses": steps})
    stats_path = tmp_path / "node.json"
    bridge = procs.start("bridge", bridge_args(run, port))
    node = procs.start("mujoco", node_args("mujoco_node", "panda0", port, stats=stats_path))
    assert node.wait(60) == 0, node.output()
    assert bridge.wait(30) == 0, bridge.output()
    sim = json.loads(stats_path.read_text())
    # On an absolute schedule the run cannot be faster than real time, and late periods do not accumulate.
    assert_absolute_schedule(sim, steps, 1_000_000)  # write_run_file's period
    assert sim["applied"] + sim["missed"] == steps and sim["missed"] < steps // 2, sim
