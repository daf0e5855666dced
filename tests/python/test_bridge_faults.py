"""The bridge against a fake simulator that misbehaves (bridge/PROTOCOL.md, "Faults").

The fake simulator (bridge_support.FakeSim, written from PROTOCOL.md) runs the real `preimpact-bridge` with
PreImpact.fmu and injects malformed, wrong-schema, duplicated, stale, reordered and dropped states; the bridge
must count each in its statistics, answer every accepted state with exactly one command of the same k, and
never answer a discarded one. Then: a simulator that vanishes, one that stops sending states, one that NACKs,
and bad command lines.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

from bridge_support import (
    HEADER,
    MAGIC,
    STATE,
    FakeSim,
    Proc,
    Procs,
    bridge_args,
    bridge_bin,
    encode_state,
    finite_within_limits,
    fnv1a64,
    free_port,
    layout,
    open_session,
    write_run_file,
)

ROBOT = "fake0"


def start(procs: Procs, tmp: Path, steps: int, **fields: Any) -> tuple[FakeSim, Proc]:
    port = free_port()
    run = write_run_file(tmp, [{"id": ROBOT}], steps, **fields)
    bridge = procs.start("bridge", bridge_args(run, port))
    sim = FakeSim(open_session(connect=port), ROBOT)
    sim.watch = bridge
    return sim, bridge


def test_injected_states_are_counted_and_never_answered(procs: Procs, tmp_path: Path) -> None:
    steps = 50
    sim, bridge = start(procs, tmp_path, steps)
    try:
        sim.handshake()
        sent_valid: list[int] = []

        def step(k: int) -> None:
            sim.send_state(k)
            sent_valid.append(k)
            cmd = sim.wait_command(10.0)
            assert cmd is not None, f"no command for state {k}"
            assert cmd.k == k and cmd.t_ns == k * 1_000_000, (cmd.k, cmd.t_ns, k)
            assert finite_within_limits(cmd.tau), cmd.tau

        def nothing_comes() -> None:
            assert sim.wait_command(0.3) is None, "a command answered a discarded state"

        for k in range(steps):
            if k == 10:  # malformed (cut short), then wrong schema, then the real one
                sim.put("state", encode_state(k, k * 1_000_000, sim.q0, [0.0] * 7)[:-9])
                sim.put("state", encode_state(k, k * 1_000_000, sim.q0, [0.0] * 7, schema=fnv1a64(layout(6))))
                nothing_comes()
            if k == 12:  # a header with a bad magic and a NaN in q: both malformed
                bad = bytearray(encode_state(k, k * 1_000_000, sim.q0, [0.0] * 7))
                bad[0:4] = b"XXXX"
                sim.put("state", bytes(bad))
                sim.put("state", encode_state(k, k * 1_000_000, [float("nan")] * 7, [0.0] * 7))
                nothing_comes()
            if k == 30:  # stale: an old state before the current one
                sim.send_state(25)
                nothing_comes()
            if k == 40:  # reordered: 41 arrives before 40 (accepted, a gap), then 40 is stale
                step(41)
                sim.send_state(40)
                nothing_comes()
                continue
            if k == 41:
                continue
            if k == 45:  # dropped: 45 never sent, 46 follows (a gap)
                continue
            step(k)
            if k == 20:  # duplicated: the same state again
                sim.send_state(20)
                nothing_comes()
        assert sim.wait_stop(10.0) is not None, "the bridge sent no stop after its last command"
        code = bridge.wait(20)
        assert code == 0, bridge.output()
    finally:
        sim.close()

    stats = bridge.stats()["robots"][0]
    assert stats["result"] == "completed", stats
    assert [c.k for c in sim.commands] == sent_valid, "exactly one command per accepted state, in order"
    assert stats["fmu_steps"] == len(sent_valid) - 1, "the first state initializes, every later one steps once"
    discarded = stats["discarded"]
    assert discarded["malformed"] == 3, discarded
    assert discarded["schema"] == 1, discarded
    assert discarded["duplicate"] == 1, discarded
    assert discarded["stale"] == 2, discarded
    assert stats["gaps"] == 2, stats


def test_a_vanished_simulator_ends_the_run_cleanly(procs: Procs, tmp_path: Path) -> None:
    sim, bridge = start(procs, tmp_path, 10_000, timeouts={"state_ns": 2_000_000_000, "max_state_timeouts": 3})
    sim.handshake()
    for k in range(20):
        sim.send_state(k)
        assert sim.wait_command(10.0) is not None
    t0 = time.monotonic()
    sim.close()  # the token disappears with the session
    code = bridge.wait(15)
    elapsed = time.monotonic() - t0
    assert code == 3, bridge.output()
    stats = bridge.stats()["robots"][0]
    assert stats["result"] == "lost", stats
    # The token's loss is seen at once; the state timeouts (3 × 2 s) are only the fallback.
    assert elapsed < 6.0, f"the bridge took {elapsed:.1f} s to notice"
    assert "panicked" not in bridge.err()


def test_a_silent_simulator_is_lost_after_bounded_waits(procs: Procs, tmp_path: Path) -> None:
    sim, bridge = start(procs, tmp_path, 1000, timeouts={"state_ns": 200_000_000, "max_state_timeouts": 3})
    try:
        sim.handshake()
        sim.send_state(0)
        assert sim.wait_command(10.0) is not None
        t0 = time.monotonic()
        code = bridge.wait(15)  # the token stays; no more states
        elapsed = time.monotonic() - t0
    finally:
        sim.close()
    assert code == 3, bridge.output()
    stats = bridge.stats()["robots"][0]
    assert stats["result"] == "lost" and stats["state_timeouts"] == 3, stats
    assert 0.5 < elapsed < 5.0, elapsed


def test_a_nack_fails_the_run_with_the_reason(procs: Procs, tmp_path: Path) -> None:
    sim, bridge = start(procs, tmp_path, 100)
    try:
        msg = sim.inbox.get(20.0)
        assert msg is not None and msg[0].endswith("/control"), msg
        req = json.loads(msg[1])
        assert req["op"] == "configure" and req["expect"] == "alive" and req["seq"] >= 1, req
        sim.put_json(
            "reply", {"seq": req["seq"], "ack": False, "state": "alive", "reason": "scene key 'gravity' unknown"}
        )
        code = bridge.wait(15)
    finally:
        sim.close()
    assert code == 2, bridge.output()
    assert "scene key 'gravity' unknown" in bridge.err(), bridge.err()
    assert bridge.stats()["robots"][0]["result"] == "failed"


def test_layout_and_schema_hash_follow_the_protocol(procs: Procs, tmp_path: Path) -> None:
    for n in (7, 6):
        p = procs.start(f"layout{n}", [bridge_bin(), "layout", "--joints", str(n)])
        assert p.wait(10) == 0, p.output()
        out = json.loads(p.out())
        assert out["layout"] == layout(n)
        assert out["schema"] == f"0x{fnv1a64(layout(n)):016x}"
    # The header is the documented 32 bytes.
    assert HEADER.size == 32 and MAGIC == b"PIMP" and STATE == 1
    # FNV-1a 64 known answers (the reference vectors of the algorithm).
    assert fnv1a64("") == 0xCBF29CE484222325 and fnv1a64("a") == 0xAF63DC4C8601EC8C


def test_bad_command_lines_and_run_files_are_errors(procs: Procs, tmp_path: Path) -> None:
    port = free_port()
    cases: dict[str, tuple[list[str], str]] = {}
    unknown = write_run_file(tmp_path, [{"id": ROBOT}], 10, name="unknown.json", colour="red")
    cases["unknown field"] = (bridge_args(unknown, port), "colour")
    missing = tmp_path / "missing.json"
    missing.write_text(
        json.dumps({"fmu": str(tmp_path / "nope.fmu"), "step_ns": 10**6, "steps": 10, "robots": [{"id": ROBOT}]})
    )
    cases["missing FMU"] = (bridge_args(missing, port), "nope.fmu")
    both = write_run_file(tmp_path, [{"id": ROBOT}], 10, name="both.json", duration_s=1.0)
    cases["steps and duration"] = (bridge_args(both, port), "duration_s")
    badid = write_run_file(tmp_path, [{"id": "a/b"}], 10, name="badid.json")
    cases["robot id with a slash"] = (bridge_args(badid, port), "a/b")
    badparam = write_run_file(tmp_path, [{"id": ROBOT, "parameters": {"no.such.parameter": 1}}], 10, name="p.json")
    cases["unknown FMU parameter"] = (bridge_args(badparam, port), "no.such.parameter")
    notjson = tmp_path / "notjson.json"
    notjson.write_text("{ steps: ")
    cases["not JSON"] = (bridge_args(notjson, port), "notjson.json")
    badconf = tmp_path / "bad.json5"
    badconf.write_text("{ mode: 'nonsense' }")
    good = write_run_file(tmp_path, [{"id": ROBOT}], 10, name="good.json")
    cases["bad zenoh config"] = (bridge_args(good, port, zenoh_config=badconf), "bad.json5")
    for name, (args, needle) in cases.items():
        p = procs.start(name.replace(" ", "_"), args)
        code = p.wait(20)
        assert code == 1, f"{name}: exit {code}\n{p.output()}"
        err = p.err()
        assert "error:" in err and needle in err, f"{name}: {err}"
        assert "panicked" not in err, f"{name}: {err}"
