"""The simulator-side protocol engine (preimpact_nodes.node) against a fake bridge, over real zenoh sessions on
127.0.0.1 (a free port), with a fake plant: every path of bridge/PROTOCOL.md that a node owns."""

from __future__ import annotations

import csv
import socket
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
import zenoh

from preimpact_nodes import node as nd
from preimpact_nodes import protocol as p
from preimpact_nodes import zconfig
from preimpact_nodes.fake_bridge import FakeBridge
from preimpact_nodes.node import ConfigError, FloatArray, HoldFn, Node, RunConfig, RunRecord
from preimpact_nodes.protocol import SimState, State

from conftest import assert_absolute_schedule

N = 3
STEP_NS = 1_000_000
LIMITS = np.array([5.0, 5.0, 5.0])
GRAVITY = np.array([1.0, -2.0, 0.5])
DAMPING = [2.0, 2.0, 2.0]


@dataclass
class FakePlant:
    """q̈ = τ − g per period (unit inertia); records what it was asked to apply."""

    q: FloatArray = field(default_factory=lambda: np.array([0.1, 0.2, 0.3]))
    dq: FloatArray = field(default_factory=lambda: np.zeros(N))
    applied: list[tuple[int, list[float] | None]] = field(default_factory=list)
    hold_torques: list[list[float]] = field(default_factory=list)
    step_ns: int = STEP_NS
    fail_at: int | None = None
    logs: list[int] = field(default_factory=list)

    joints = N

    @property
    def effort_limits(self) -> FloatArray:
        return LIMITS

    @property
    def default_damping(self) -> list[float]:
        return DAMPING

    def configure(self, config: RunConfig) -> None:
        if set(config.scene) - {"ok"}:
            raise ConfigError(f"unknown scene keys {sorted(config.scene)}")
        self.step_ns = config.step_ns

    def reset(self) -> tuple[FloatArray, FloatArray]:
        self.q = np.array([0.1, 0.2, 0.3])
        self.dq = np.zeros(N)
        return self.q.copy(), self.dq.copy()

    def t_ns(self, k: int) -> int | None:
        return k * self.step_ns

    def observe(self, k: int) -> tuple[list[float], int]:
        return self.q.tolist() + self.dq.tolist() + [0.0, 0.0, 1.5], 0

    def step(self, k: int, tau: FloatArray | None, hold: HoldFn) -> None:
        if self.fail_at == k:
            raise nd.PhysicsError("injected")
        if tau is None:
            t = hold(self.q, self.dq).copy()
            self.hold_torques.append(t.tolist())
        else:
            t = tau
        self.applied.append((k, None if tau is None else tau.tolist()))
        dt = self.step_ns * 1e-9
        self.dq = self.dq + (t - GRAVITY) * dt
        self.q = self.q + self.dq * dt

    def gravity(self, q: FloatArray) -> FloatArray:
        return GRAVITY.copy()

    def write_log(self, path: Path, record: RunRecord) -> None:
        self.logs.append(record.rows)
        nd.write_run_log(path, record)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


@dataclass
class Harness:
    bridge: FakeBridge
    node: Node
    plant: FakePlant
    thread: threading.Thread
    status: list[int]
    bridge_session: zenoh.Session


@contextmanager
def harness(
    plant: FakePlant | None = None,
    runs: int = 0,
    declare_token: bool = True,
    log: Path | None = None,
    stats: Path | None = None,
    max_wall_s: float = 30.0,
) -> Iterator[Harness]:
    plant = plant or FakePlant()
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    bridge_session = zenoh.open(zconfig.load(listen=[endpoint]))
    node_session = zenoh.open(zconfig.load(connect=[endpoint]))
    bridge = FakeBridge(bridge_session, "r0", N, declare_token=declare_token)
    node = Node(node_session, "r0", plant, log, stats, runs=runs, max_wall_s=max_wall_s, quiet=True)
    status: list[int] = []
    thread = threading.Thread(target=lambda: status.append(node.serve()), daemon=True)
    thread.start()
    h = Harness(bridge, node, plant, thread, status, bridge_session)
    try:
        assert bridge.wait_sim(10.0), "the node's liveliness token never arrived"
        yield h
    finally:
        node.request_quit()
        thread.join(10.0)
        assert not thread.is_alive(), "the node did not leave serve()"
        node.close()
        node_session.close()
        h.bridge.close()
        bridge.close()
        if not bridge_session.is_closed():
            bridge_session.close()


def start(b: FakeBridge, steps: int, **kw: object) -> dict[str, object]:
    r = b.configure(STEP_NS, steps, damping=DAMPING, **kw)
    assert r["ack"], r
    r = b.request("initialize", "configured")
    assert r["ack"] and r["state"] == "initialized", r
    r2 = b.request("start", "initialized")
    assert r2["ack"] and r2["state"] == "running", r2
    return r


def gravity_torque(s: State) -> list[float]:
    return GRAVITY.tolist()


def test_a_whole_run_lock_step(tmp_path: Path) -> None:
    log, stats_path = tmp_path / "run.csv", tmp_path / "stats.json"
    with harness(log=log, stats=stats_path) as h:
        b = h.bridge
        init = start(b, 20)
        assert init["q"] == [0.1, 0.2, 0.3] and init["dq"] == [0.0] * N and init["t_ns"] == 0
        ks, ts = [], []
        for i in range(20):
            s = b.next_state()
            assert s is not None, f"no state {i}"
            ks.append(s.k)
            ts.append(s.t_ns)
            assert s.flags == 0
            b.command(s.k, s.t_ns, [0.5 * s.k, 9.0, -9.0])
        assert b.next_state(0.05) is None, "a state beyond `steps`"
        r = b.request("stop", "running")
        assert r["ack"] and r["state"] == "stopped", r
        st = r["stats"]
        assert ks == list(range(20)) and ts == [k * STEP_NS for k in range(20)]
        assert (st["steps"], st["applied"], st["missed"]) == (20, 20, 0)
        assert st["discarded"] == {"stale": 0, "future": 0, "duplicate": 0, "malformed": 0, "schema": 0}
        assert st["rtt_us"]["p50"] > 0 and st["rtt_us"]["max"] >= st["rtt_us"]["p99"] >= st["rtt_us"]["p50"]
        assert st["real_time_factor"] > 0
        # τ clipped to the effort limits, never altered otherwise.
        assert h.plant.applied[3] == (3, [1.5, 5.0, -5.0])
        assert [k for k, _ in h.plant.applied] == list(range(20))
        # A stopped run can be reset and run again by the same bridge.
        assert b.request("reset", "stopped")["state"] == "alive"
        start(b, 3)
        for _ in range(3):
            s = b.next_state()
            assert s is not None
            b.command(s.k, s.t_ns, [0.0] * N)
        assert b.request("stop", "running")["stats"]["applied"] == 3
    rows = list(csv.DictReader(log.open()))
    assert len(rows) == 3, "the log is overwritten by each run"
    assert list(rows[0])[:3] == ["k", "t", "q1"] and list(rows[0])[-5:] == ["fx", "fy", "fz", "flags", "source"]
    assert rows[0]["source"] == "command" and float(rows[0]["fz"]) == 1.5
    assert '"applied": 3' in stats_path.read_text()


def test_requests_are_checked() -> None:
    with harness() as h:
        b = h.bridge
        nack = b.request("initialize", "configured")
        assert not nack["ack"] and nack["state"] == "alive" and "expected" in nack["reason"]
        nack = b.request("start", "alive")
        assert not nack["ack"] and "not allowed" in nack["reason"]
        for kw, word in (
            ({"scene": {"bogus": 1}}, "bogus"),
            ({"pacing": "fast"}, "pacing"),
            ({"command_ns": 0}, "command_ns"),
            ({"damping": [1.0, 2.0]}, "damping"),
        ):
            r = b.configure(STEP_NS, 10, **kw)
            assert not r["ack"] and r["state"] == "alive" and word in r["reason"], (kw, r)
        b.send_raw_request(p.request(90, "configure", "alive", protocol=1, joints=4, layout=p.layout(4)))
        assert b.wait(lambda: 90 in b.inbox.replies, 5)
        r = b.inbox.replies.pop(90)
        assert not r["ack"] and "joints" in r["reason"]
        good = p.configure_request(91, N, STEP_NS, 10)
        b.send_raw_request(good.replace(p.schema_text(p.schema_hash(N)).encode(), b"0x0000000000000000"))
        assert b.wait(lambda: 91 in b.inbox.replies, 5)
        assert "schema" in b.inbox.replies.pop(91)["reason"]
        b.send_raw_request(good.replace(b'"steps": 10', b'"steps": 10, "extra": 1'))
        assert b.wait(lambda: 91 in b.inbox.replies, 5)
        assert "extra" in b.inbox.replies.pop(91)["reason"]
        b.send_raw_request(b"not json")
        assert b.wait(lambda: None in b.inbox.replies, 5)
        assert not b.inbox.replies.pop(None)["ack"]
        assert b.configure(STEP_NS, 10, scene={"ok": 1})["ack"]
        assert b.request("reset", "configured")["state"] == "alive"


def test_requests_refused_until_the_bridge_is_alive() -> None:
    with harness(declare_token=False) as h:
        b = h.bridge
        r = b.configure(STEP_NS, 10)
        assert not r["ack"] and r["reason"] == "bridge not alive"
        b.declare_token()
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline:
            r = b.configure(STEP_NS, 10)
            if r["ack"]:
                break
            time.sleep(0.02)
        assert r["ack"], r


def test_bad_commands_are_discarded_and_counted() -> None:
    with harness() as h:
        b = h.bridge
        start(b, 3)
        s = b.next_state()
        assert s is not None and s.k == 0
        c = b.codec
        b.command(5, 5, [1.0] * N)  # future
        b.command_raw(c.pack_command(0, 0, [1.0] * N)[:-1])  # malformed
        b.command_raw(c.pack_command(0, 0, [1.0, float("nan"), 1.0]))  # malformed (NaN)
        b.command(0, 0, [1.0] * N, schema=p.schema_hash(7))  # wrong schema
        b.command(0, 0, [0.25] * N)  # the one
        s = b.next_state()
        assert s is not None and s.k == 1
        b.command(0, 0, [3.0] * N)  # duplicate of the applied command 0
        b.command(1, s.t_ns, [0.5] * N)
        s = b.next_state()
        assert s is not None and s.k == 2
        b.command(2, s.t_ns, [0.75] * N)
        r = b.request("stop", "running")
        st = r["stats"]
        assert st["discarded"] == {"stale": 0, "future": 1, "duplicate": 1, "malformed": 2, "schema": 1}, st
        assert st["applied"] == 3
        assert h.plant.applied == [(0, [0.25] * N), (1, [0.5] * N), (2, [0.75] * N)]


def test_missed_command_safe_hold_then_error_after_max_misses() -> None:
    with harness() as h:
        b = h.bridge
        start(b, 100, command_ns=30_000_000, max_misses=3)
        s = b.next_state()
        assert s is not None
        b.command(0, 0, GRAVITY.tolist())
        s = b.next_state()
        assert s is not None and s.k == 1 and not s.flags & p.FLAG_HELD
        # no command 1: safe hold, HELD on state 2
        s = b.next_state(2.0)
        assert s is not None and s.k == 2 and s.flags & p.FLAG_HELD
        b.command(1, 1, [4.0] * N)  # late: stale, never applied
        b.command(2, s.t_ns, GRAVITY.tolist())
        s = b.next_state()
        assert s is not None and s.k == 3 and not s.flags & p.FLAG_HELD
        # three misses in a row → ERROR with an event, no more states
        assert b.wait(lambda: bool(b.inbox.events), 3.0)
        ev = b.inbox.events[-1]
        assert ev["state"] == "error" and "3 consecutive" in ev["reason"] and ev["k"] == 6, ev
        assert ev["stats"]["missed"] == 4 and ev["stats"]["max_consecutive_missed"] == 3
        assert ev["stats"]["discarded"]["stale"] == 1
        b.inbox.states.clear()
        assert b.next_state(0.2) is None, "afap: no stepping in ERROR"
        assert [k for k, t in h.plant.applied if t is None] == [1, 3, 4, 5]
        # the hold is g(q) − D q̇ (clipped), evaluated by the plant
        first_hold = h.plant.hold_torques[0]
        assert all(abs(a - g) < 0.05 for a, g in zip(first_hold, GRAVITY, strict=True))
        assert b.request("reset", "error")["state"] == "alive"


def test_bad_physics_goes_to_error() -> None:
    with harness(FakePlant(fail_at=1)) as h:
        b = h.bridge
        start(b, 10)
        for _ in range(2):
            s = b.next_state()
            assert s is not None
            b.command(s.k, s.t_ns, [0.0] * N)
        assert b.wait(lambda: bool(b.inbox.events), 3.0)
        assert b.inbox.events[-1]["state"] == "error" and "bad physics" in b.inbox.events[-1]["reason"]


def test_no_stop_after_the_last_command_stops_by_itself() -> None:
    with harness(runs=1) as h:
        b = h.bridge
        start(b, 2, command_ns=50_000_000)
        for _ in range(2):
            s = b.next_state()
            assert s is not None
            b.command(s.k, s.t_ns, [0.0] * N)
        assert b.wait(lambda: bool(b.inbox.events), 3.0)
        ev = b.inbox.events[-1]
        assert ev["state"] == "stopped" and ev["k"] == 2 and ev["stats"]["applied"] == 2
        h.thread.join(5.0)
        assert h.status == [0], "--runs 1: serve() returns after the run"


def test_stop_while_waiting_for_a_command() -> None:
    with harness() as h:
        b = h.bridge
        start(b, 1000)
        s = b.next_state()
        assert s is not None
        r = b.request("stop", "running")
        assert r["ack"] and r["stats"]["steps"] == 0 and r["stats"]["missed"] == 0
        assert b.request("reset", "running")["ack"] is False  # the state machine is the table
        assert b.request("reset", "stopped")["ack"]


def test_bridge_lost_then_a_new_bridge_runs_again() -> None:
    plant = FakePlant()
    with harness(plant) as h:
        b = h.bridge
        start(b, 1000, max_misses=5)
        for _ in range(3):
            s = b.next_state()
            assert s is not None
            b.command(s.k, s.t_ns, gravity_torque(s))
        b.close()  # the bridge's token disappears
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline and h.node.state != SimState.ALIVE:
            time.sleep(0.01)
        assert h.node.state == SimState.ALIVE, h.node.state
        assert h.node.last_stats is not None
        # Command 2 was sent just before the token ended: it may or may not arrive first (two zenoh threads).
        assert h.node.last_stats["missed"] == 5 and h.node.last_stats["applied"] in (2, 3), h.node.last_stats
        b2 = FakeBridge(h.bridge_session, "r0", N)
        h.bridge = b2
        assert b2.wait_sim(5.0)
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline and not h.node.bridge_alive:
            time.sleep(0.01)
        stats = b2.run(STEP_NS, 5, gravity_torque)["stats"]
        assert stats["applied"] == 5 and stats["missed"] == 0


def test_realtime_pacing_on_an_absolute_schedule() -> None:
    with harness() as h:
        b = h.bridge
        steps = 200
        start_wall = time.perf_counter()
        # In realtime a command later than the period's end is a miss (held), legitimately so on a loaded
        # machine: max_misses is large so that load cannot end the run.
        stats = b.run(STEP_NS, steps, gravity_torque, pacing="realtime", max_misses=steps)["stats"]
        wall = time.perf_counter() - start_wall
        assert stats["applied"] + stats["missed"] == steps
        assert wall >= steps * STEP_NS * 1e-9 * 0.98, f"ran faster than real time: {wall:.3f} s"
        # Overruns are load-dependent (counted, not prevented); what the absolute schedule guarantees is that
        # late periods catch up instead of pushing the rest back.
        assert_absolute_schedule(stats, steps, STEP_NS)
        assert 0 <= stats["overruns"] <= steps // 2, stats


def test_max_wall_exits_with_status_4() -> None:
    with harness(max_wall_s=0.5) as h:
        h.thread.join(5.0)
        assert h.status == [nd.EXIT_WALL]


@pytest.mark.parametrize("pacing", ["afap"])
def test_hold_log_rows_say_hold(tmp_path: Path, pacing: str) -> None:
    log = tmp_path / "run.csv"
    with harness(log=log) as h:
        b = h.bridge
        start(b, 3, command_ns=20_000_000, pacing=pacing)
        s = b.next_state()
        assert s is not None
        b.command(0, 0, [1.0] * N)
        assert b.next_state() is not None  # state 1: no command
        s = b.next_state()
        assert s is not None and s.k == 2
        b.command(2, s.t_ns, [1.0] * N)
        assert b.request("stop", "running")["ack"]
    rows = list(csv.DictReader(log.open()))
    assert [r["source"] for r in rows] == ["command", "hold", "command"]
    assert int(rows[2]["flags"]) & p.FLAG_HELD
    assert abs(float(rows[1]["tau2"]) - GRAVITY[1]) < 0.05  # the hold torque, not the last command
