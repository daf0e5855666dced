"""A minimal bridge side of the protocol, in Python, for tests and measurements without the Rust bridge.

    python -m preimpact_nodes.fake_bridge --robot panda0 --steps 5000 [--listen tcp/127.0.0.1:7447]

It answers every state with τ = g(q) of its own MuJoCo Panda (`--torque gravity`, the default) or zero
(`--torque zero`), and prints the simulator's stats (the stop ACK) as JSON. It is not the bridge: no FMU,
no run file; it exists to drive a node through every path of PROTOCOL.md.
"""

from __future__ import annotations

import argparse
import json
import queue
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import zenoh

from . import protocol as p
from . import zconfig
from .protocol import Check, SimState, State


class BridgeError(RuntimeError):
    """A NACK, a missing reply or a lost simulator."""


@dataclass
class Inbox:
    states: list[State] = field(default_factory=list)
    replies: dict[int | None, dict[str, Any]] = field(default_factory=dict)
    events: list[dict[str, Any]] = field(default_factory=list)
    bad_states: int = 0


class FakeBridge:
    """The bridge's side of one robot over `session` (subscriber and publishers first, then the token)."""

    def __init__(self, session: zenoh.Session, robot: str, joints: int, declare_token: bool = True) -> None:
        self.session = session
        self.keys = p.Keys(robot)
        self.codec = p.Codec(joints)
        self.joints = joints
        self.seq = 0
        self.sim_alive = False
        self.inbox = Inbox()
        self._q: queue.SimpleQueue[Any] = queue.SimpleQueue()
        q = self._q
        self._sub = session.declare_subscriber(self.keys.sim_all, (q.put, q))
        self._live = session.liveliness().declare_subscriber(
            self.keys.sim_alive, (lambda s: q.put(s.kind == zenoh.SampleKind.PUT), q), history=True
        )
        self._command = session.declare_publisher(
            self.keys.bridge_command,
            express=True,
            priority=zenoh.Priority.REAL_TIME,
            congestion_control=zenoh.CongestionControl.BLOCK,
        )
        self._control = session.declare_publisher(
            self.keys.bridge_control, congestion_control=zenoh.CongestionControl.BLOCK
        )
        self._token: zenoh.LivelinessToken | None = None
        if declare_token:
            self.declare_token()

    def declare_token(self) -> None:
        self._token = self.session.liveliness().declare_token(self.keys.bridge_alive)

    def close(self) -> None:
        """Undeclares everything (the token first: the node sees the bridge go); idempotent."""
        for e in (self._token, self._sub, self._live, self._command, self._control):
            if e is not None:
                e.undeclare()
        self._token = None
        self._sub = self._live = self._command = self._control = None  # type: ignore[assignment]

    # -- receiving ------------------------------------------------------------------------------------
    def pump(self, timeout: float) -> bool:
        """Routes one received item; False on timeout."""
        try:
            item = self._q.get(timeout=max(timeout, 0.0))
        except queue.Empty:
            return False
        if isinstance(item, bool):
            self.sim_alive = item
            return True
        leaf = str(item.key_expr).rsplit("/", 1)[-1]
        payload = item.payload.to_bytes()
        if leaf == "state":
            if self.codec.check_state(payload) is Check.OK:
                self.inbox.states.append(self.codec.decode_state(payload))
            else:
                self.inbox.bad_states += 1
        elif leaf == "reply":
            obj = json.loads(payload)
            self.inbox.replies[obj.get("seq")] = obj
        elif leaf == "event":
            self.inbox.events.append(json.loads(payload))
        return True

    def wait(self, cond: Callable[[], bool], timeout: float) -> bool:
        end = time.monotonic() + timeout
        while not cond():
            left = end - time.monotonic()
            if left <= 0:
                return cond()
            self.pump(left)
        return True

    def wait_sim(self, timeout: float = 10.0) -> bool:
        return self.wait(lambda: self.sim_alive, timeout)

    def next_state(self, timeout: float = 2.0) -> State | None:
        if not self.wait(lambda: bool(self.inbox.states), timeout):
            return None
        return self.inbox.states.pop(0)

    # -- sending --------------------------------------------------------------------------------------
    def send_raw_request(self, payload: bytes) -> None:
        self._control.put(payload)

    def request(self, op: str, expect: str, timeout: float = 5.0, **fields: Any) -> dict[str, Any]:
        """Sends a request and returns its reply (ACK or NACK); raises BridgeError if none comes."""
        self.seq += 1
        seq = self.seq
        self._control.put(p.request(seq, op, expect, **fields))
        if not self.wait(lambda: seq in self.inbox.replies, timeout):
            raise BridgeError(f"no reply to {op} (seq {seq}) within {timeout} s")
        return self.inbox.replies.pop(seq)

    def configure(self, step_ns: int, steps: int, **kw: Any) -> dict[str, Any]:
        self.seq += 1
        seq = self.seq
        self._control.put(p.configure_request(seq, self.joints, step_ns, steps, **kw))
        if not self.wait(lambda: seq in self.inbox.replies, 5.0):
            raise BridgeError("no reply to configure")
        return self.inbox.replies.pop(seq)

    def command(self, k: int, t_ns: int, tau: Sequence[float], status: int = 0, schema: int | None = None) -> None:
        self._command.put(self.codec.pack_command(k, t_ns, list(tau), status, schema))

    def command_raw(self, payload: bytes) -> None:
        self._command.put(payload)

    # -- a whole run ----------------------------------------------------------------------------------
    def run(
        self,
        step_ns: int,
        steps: int,
        torque: Callable[[State], Sequence[float]],
        state_timeout: float = 2.0,
        **configure: Any,
    ) -> dict[str, Any]:
        """configure → initialize → start → one command per state → stop; returns the stop ACK (or the
        `stopped` event if the simulator ended first)."""
        for op, expect in (("configure", "alive"), ("initialize", "configured"), ("start", "initialized")):
            r = self.configure(step_ns, steps, **configure) if op == "configure" else self.request(op, expect)
            if not r["ack"]:
                raise BridgeError(f"{op} NACKed: {r['reason']}")
        for _ in range(steps):
            s = self.next_state(state_timeout)
            if s is None:
                if self.inbox.events:
                    return self.inbox.events[-1]
                raise BridgeError("state timeout")
            self.command(s.k, s.t_ns, torque(s))
        if self.inbox.events and self.inbox.events[-1]["state"] == "stopped":
            return self.inbox.events[-1]
        r = self.request("stop", SimState.RUNNING.value)
        if not r["ack"]:
            if self.wait(lambda: bool(self.inbox.events), 1.0):
                return self.inbox.events[-1]
            raise BridgeError(f"stop NACKed: {r['reason']}")
        return r


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--robot", default="panda0")
    ap.add_argument("--zenoh-config", type=Path, default=None)
    ap.add_argument("--listen", action="append", default=[])
    ap.add_argument("--connect", action="append", default=[])
    ap.add_argument("--steps", type=int, default=5000)
    ap.add_argument("--step-ns", type=int, default=1_000_000)
    ap.add_argument("--pacing", choices=("afap", "realtime"), default="afap")
    ap.add_argument("--torque", choices=("gravity", "zero"), default="gravity")
    ap.add_argument("--scene", type=json.loads, default={}, help="configure's scene object (JSON)")
    ap.add_argument("--joints", type=int, default=7)
    ap.add_argument("--connect-timeout", type=float, default=20.0)
    args = ap.parse_args(argv)
    listen = args.listen or ([] if args.connect else [zconfig.DEFAULT_CONNECT])
    conf = zconfig.load(args.zenoh_config, args.connect, listen)
    n = args.joints
    if args.torque == "gravity":
        from .mujoco_node import MujocoPlant  # the same model as the node: τ = g(q) holds it still

        model = MujocoPlant(payload_mass=float(args.scene.get("payload_mass", 0.75)))

        def torque(s: State) -> Sequence[float]:
            return model.gravity(s.q).tolist()
    else:

        def torque(s: State) -> Sequence[float]:
            return [0.0] * n

    with zenoh.open(conf) as session:
        bridge = FakeBridge(session, args.robot, n)
        try:
            if not bridge.wait_sim(args.connect_timeout):
                print(f"error: no simulator {args.robot} within {args.connect_timeout} s", file=sys.stderr)
                return 3
            wall = time.perf_counter()
            result = bridge.run(args.step_ns, args.steps, torque, pacing=args.pacing, scene=args.scene)
            wall = time.perf_counter() - wall
            sim_s = args.steps * args.step_ns / 1e9
            print(json.dumps({"wall_s": wall, "rtf_bridge": sim_s / wall, "sim": result.get("stats"), "reply": result}))
            bridge.pump(0.05)
            if bridge.sim_alive:  # a node started with --runs 1 has left already
                bridge.request("reset", result["state"])
        except BridgeError as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
        finally:
            bridge.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
