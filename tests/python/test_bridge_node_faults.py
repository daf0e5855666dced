"""A simulator node against a fake bridge that misbehaves (bridge/PROTOCOL.md, "Exactly one command per state").

The fake bridge (bridge_support.FakeBridge, written from PROTOCOL.md) drives the real MuJoCo node and sends,
around the valid commands, malformed, wrong-schema, stale, future and duplicated ones whose torques are
recognisable (5 N·m): the node's run log must show that none of them was ever applied, its statistics must
count each, a dropped command must give the safe hold for exactly that period, and control requests with a
wrong `expect` must be NACKed without changing anything.
"""

from __future__ import annotations

import json
from pathlib import Path

from bridge_support import (
    HELD,
    FakeBridge,
    N,
    Procs,
    encode_command,
    floats,
    fnv1a64,
    free_port,
    layout,
    node_args,
    open_session,
    read_log,
)

ROBOT = "node0"
BAD = [5.0] * N  # never a valid command's torque here


def valid_tau(k: int) -> list[float]:
    return [1e-3 * k + 1e-4 * i for i in range(N)]


def test_bad_commands_are_counted_and_never_applied(procs: Procs, tmp_path: Path) -> None:
    port = free_port()
    log, stats_path = tmp_path / "node.csv", tmp_path / "node.json"
    bridge = FakeBridge(open_session(listen=port), ROBOT)
    node = procs.start("mujoco", node_args("mujoco_node", ROBOT, port, log, stats_path))
    try:
        assert bridge.other_alive(30.0), f"the node's token never appeared\n{node.output()}"
        # Requests with the wrong expectation change nothing.
        nack = bridge.request("start", "initialized")
        assert nack["ack"] is False and nack["state"] == "alive" and nack["reason"], nack
        wrong = bridge.configure(40, schema=f"0x{fnv1a64(layout(6)):016x}")
        assert wrong["ack"] is False and wrong["state"] == "alive", wrong
        unknown = bridge.configure(40, scene={"gravity": 0})
        assert unknown["ack"] is False and "gravity" in str(unknown["reason"]), unknown
        assert bridge.configure(40)["ack"] is True
        init = bridge.request("initialize", "configured")
        assert init["ack"] is True and init["state"] == "initialized" and len(init["q"]) == N, init
        assert bridge.request("start", "initialized")["ack"] is True

        for k in range(40):
            state = bridge.next_state(10.0)
            assert state is not None, f"no state {k}\n{node.output()}"
            assert state.k == k and state.t_ns == k * 1_000_000, (state.k, state.t_ns)
            assert bool(state.flags & HELD) == (k == 21), f"HELD flag at {k}: {state.flags}"
            t = state.t_ns
            if k == 5:
                bridge.put("command", encode_command(k, t, BAD)[:40])
            if k == 8:
                bridge.put("command", encode_command(k, t, BAD, schema=fnv1a64(layout(6))))
            if k == 11:
                bridge.put("command", encode_command(k - 3, t, BAD))
            if k == 14:
                bridge.put("command", encode_command(k + 1, t, BAD))
            if k == 16:
                bad = bytearray(encode_command(k, t, valid_tau(k)))
                bad[32:40] = bytes.fromhex("000000000000f87f")  # tau[0] = NaN
                bridge.put("command", bytes(bad))
            if k == 20:
                continue  # dropped: the node must hold for this period
            bridge.put("command", encode_command(k, t, valid_tau(k)))
            if k == 17:
                bridge.put("command", encode_command(k, t, BAD))  # sent twice, the second differs
        stop = bridge.request("stop", "running", timeout=10.0)
        assert stop["ack"] is True and stop["state"] == "stopped", stop
        assert node.wait(30) == 0, node.output()
    finally:
        bridge.close()

    stats = stop["stats"]
    assert stats == json.loads(stats_path.read_text()), "the stop ACK and --stats-json agree"
    discarded = stats["discarded"]
    assert discarded == {"stale": 1, "future": 1, "duplicate": 1, "malformed": 2, "schema": 1}, discarded
    assert stats["missed"] == 1 and stats["max_consecutive_missed"] == 1, stats
    assert stats["applied"] == 39 and stats["steps"] == 40, stats

    rows = read_log(log)
    assert [int(r["k"]) for r in rows] == list(range(40))
    for r in rows:
        k = int(r["k"])
        tau = floats(r, "tau")
        assert tau != BAD, f"a bad command was applied at {k}"
        if k == 20:
            assert r["source"] == "hold", r
        else:
            assert r["source"] == "command", r
            assert tau == valid_tau(k), (k, tau)


def test_missed_commands_hold_then_error_then_reset(procs: Procs, tmp_path: Path) -> None:
    port = free_port()
    log, stats_path = tmp_path / "node.csv", tmp_path / "node.json"
    bridge = FakeBridge(open_session(listen=port), ROBOT)
    node = procs.start("mujoco", node_args("mujoco_node", ROBOT, port, log, stats_path, runs=2))
    try:
        assert bridge.other_alive(30.0), node.output()
        assert bridge.configure(1000, timeouts={"command_ns": 50_000_000, "max_misses": 5})["ack"] is True
        q0 = bridge.request("initialize", "configured")["q"]
        assert bridge.request("start", "initialized")["ack"] is True
        for k in range(10):
            state = bridge.next_state(10.0)
            assert state is not None and state.k == k
            bridge.put("command", encode_command(k, state.t_ns, valid_tau(0)))
        # Silence: 5 misses of 50 ms each, then ERROR.
        event = None
        for _ in range(50):
            msg = bridge.inbox.get(5.0)
            assert msg is not None, "no error event"
            if msg[0].endswith("/event"):
                event = json.loads(msg[1])
                break
        assert event is not None and event["state"] == "error", event
        # In ERROR the node refuses everything but reset; reset brings it back for a second run.
        assert bridge.request("configure", "error")["ack"] is False
        reset = bridge.request("reset", "error")
        assert reset["ack"] is True and reset["state"] == "alive", reset
        assert bridge.configure(5)["ack"] is True
        assert bridge.request("initialize", "configured")["q"] == q0, "the world is reset for the new run"
        assert bridge.request("start", "initialized")["ack"] is True
        for k in range(5):
            state = bridge.next_state(10.0)
            assert state is not None and state.k == k
            bridge.put("command", encode_command(k, state.t_ns, valid_tau(0)))
        assert bridge.request("stop", "running")["ack"] is True
        assert node.wait(30) == 0, node.output()
    finally:
        bridge.close()
    # The first run's states after the silence were held: 10 commands, then 5 holds, then the stop.
    assert json.loads(stats_path.read_text())["applied"] == 5, "the second run's stats"
