"""The simulator side of the lock-step protocol (bridge/PROTOCOL.md), independent of the physics.

A `Node` owns one zenoh session, one `Plant` (MuJoCo, a recording, ...) and the state machine
ALIVE → CONFIGURED → INITIALIZED → RUNNING → STOPPED | ERROR. Everything the bridge sends (commands,
control requests) and the bridge's liveliness changes arrive on ONE `queue.SimpleQueue`: the zenoh
callbacks only `put` the sample, and the step loop does a time-bounded `get`. Measured on this 2-core
machine (Python ping ↔ Python pong, 176 B, express): SimpleQueue p50 200–230 µs, p99 ~280 µs at 0.55 CPU;
a `try_recv` spin-then-sleep poll p50 170–300 µs but p99 ~500 µs at a full core; a blocking FIFO `recv()`
(no timeout possible) p50 185–200 µs. The queue costs ≤ 20 µs over `recv()` and bounds every wait.
"""

from __future__ import annotations

import argparse
import json
import math
import queue
import signal
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType
from typing import Any, Final, Protocol

import numpy as np
import zenoh
from numpy.typing import NDArray

from . import protocol as p
from . import zconfig
from .protocol import Check, SimState

FloatArray = NDArray[np.float64]
HoldFn = Callable[[FloatArray, FloatArray], FloatArray]
"""Safe hold: (q, dq) → τ = g_sim(q) − D q̇, clipped to the effort limits; a plant calls it every substep."""

EXIT_OK: Final = 0
EXIT_WALL: Final = 4  # --max-wall-s reached
LIVELINESS_QUERY_S: Final = 1.0  # bound of the query for the bridge's token (answered in ~1 ms)
IDLE_POLL_S: Final = 0.1  # bound of one idle wait (signals and --max-wall-s are checked in between)
LINGER_S: Final = 2.0  # s: how long a node that served its last run waits for its bridge to let go
DEFAULT_COMMAND_NS: Final = 200_000_000
DEFAULT_MAX_MISSES: Final = 10
CONFIGURE_KEYS: Final = frozenset(
    {"seq", "op", "expect", "protocol", "joints", "layout", "schema", "step_ns", "steps", "pacing"}
    | {"timeouts", "safe_hold", "scene"}
)


class ConfigError(ValueError):
    """A `configure` the plant or the node cannot accept: the message is the NACK's reason."""


class PhysicsError(RuntimeError):
    """The plant's state became invalid (non-finite, diverged): the node goes to ERROR."""


@dataclass(frozen=True)
class RunConfig:
    """What `configure` fixed for one run."""

    step_ns: int
    steps: int
    pacing: str  # "afap" | "realtime"
    command_ns: int
    max_misses: int
    damping: FloatArray
    scene: Mapping[str, Any]


class Plant(Protocol):
    """A simulated (or recorded) robot the node steps. Arrays it returns may be views it overwrites later."""

    @property
    def joints(self) -> int: ...

    @property
    def effort_limits(self) -> FloatArray:
        """|τ| bound per joint, N·m; commands are clipped to it."""

    @property
    def default_damping(self) -> list[float]:
        """Safe-hold D when `configure` has no `safe_hold`."""

    def configure(self, config: RunConfig) -> None:
        """Accepts `step_ns`, `steps`, `scene`... or raises `ConfigError` (→ NACK, nothing changed)."""

    def reset(self) -> tuple[FloatArray, FloatArray]:
        """The world back to its initial state; returns (q, dq) at t_ns(0)."""

    def t_ns(self, k: int) -> int | None:
        """Simulated time of step k (strictly increasing), or None if the world ends before k."""

    def observe(self, k: int) -> tuple[list[float], int]:
        """State k: (q + dq + f, 2n + 3 floats) and its plant flags (CONTACT, GAP)."""

    def step(self, k: int, tau: FloatArray | None, hold: HoldFn) -> None:
        """Advances over period k with `tau` held (validated, clipped), or with `hold` evaluated every
        substep when `tau` is None. Raises `PhysicsError` on bad physics."""

    def gravity(self, q: FloatArray) -> FloatArray:
        """g_sim(q), the plant's own gravity torque, N·m."""

    def write_log(self, path: Path, record: RunRecord) -> None:
        """Writes the run log of `record` (bridge/README.md gives the columns)."""


@dataclass
class RunRecord:
    """Everything the run log needs, preallocated for `steps` rows; rows [0, rows) are filled."""

    joints: int
    t: FloatArray  # s, of state k
    x: FloatArray  # q, dq, f of state k (2n + 3)
    tau: FloatArray  # applied over period k
    flags: NDArray[np.uint32]
    held: NDArray[np.bool_]
    rows: int = 0

    @classmethod
    def allocate(cls, joints: int, steps: int) -> RunRecord:
        return cls(
            joints,
            np.zeros(steps),
            np.zeros((steps, 2 * joints + 3)),
            np.zeros((steps, joints)),
            np.zeros(steps, dtype=np.uint32),
            np.zeros(steps, dtype=np.bool_),
        )


def write_run_log(path: Path, record: RunRecord, extra: Mapping[str, FloatArray] | None = None) -> None:
    """`k,t,q1..qn,dq1..dqn,tau1..taun,fx,fy,fz,flags,source[,extra...]` (bridge/README.md)."""
    n, rows = record.joints, record.rows
    extra = extra or {}
    head = ["k", "t", *(f"q{i}" for i in range(1, n + 1)), *(f"dq{i}" for i in range(1, n + 1))]
    head += [*(f"tau{i}" for i in range(1, n + 1)), "fx", "fy", "fz", "flags", "source", *extra]
    x, tau = record.x[:rows], record.tau[:rows]
    numbers = np.hstack([x[:, : 2 * n], tau, x[:, 2 * n :]])
    extra_cols = [np.asarray(v)[:rows] for v in extra.values()]
    with path.open("w") as out:
        out.write(",".join(head) + "\n")
        for i in range(rows):
            fields = [str(i), repr(float(record.t[i])), *map(repr, numbers[i].tolist())]
            fields += [str(int(record.flags[i])), "hold" if record.held[i] else "command"]
            fields += [repr(float(c[i])) for c in extra_cols]
            out.write(",".join(fields) + "\n")


@dataclass
class Counters:
    """Per-run statistics (the stop ACK's `stats`)."""

    steps: int = 0
    applied: int = 0
    missed: int = 0
    consecutive_missed: int = 0
    max_consecutive_missed: int = 0
    stale: int = 0
    future: int = 0
    duplicate: int = 0
    malformed: int = 0
    schema: int = 0
    overruns: int = 0
    rtt_ns: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    rtt_count: int = 0
    t_start_ns: int = 0
    t_end_ns: int = 0
    sim_ns: int = 0
    physics_ns: int = 0
    wait_ns: int = 0
    pacing_ns: int = 0
    loop_ns: int = 0

    def as_stats(self) -> dict[str, Any]:
        rtt = self.rtt_ns[: self.rtt_count] / 1e3
        pct = (
            {"p50": float(np.percentile(rtt, 50)), "p99": float(np.percentile(rtt, 99)), "max": float(rtt.max())}
            if rtt.size
            else {"p50": None, "p99": None, "max": None}
        )
        elapsed = self.t_end_ns - self.t_start_ns
        n = max(self.steps, 1)
        return {
            "steps": self.steps,
            "applied": self.applied,
            "missed": self.missed,
            "max_consecutive_missed": self.max_consecutive_missed,
            "discarded": {
                "stale": self.stale,
                "future": self.future,
                "duplicate": self.duplicate,
                "malformed": self.malformed,
                "schema": self.schema,
            },
            "overruns": self.overruns,
            "rtt_us": pct,
            "real_time_factor": self.sim_ns / elapsed if elapsed > 0 and self.sim_ns > 0 else None,
            # The node's own cost per period, µs: physics (plant.step), waiting for the command (state
            # published → command accepted: the bridge and two hops), sleeping for the period's slot
            # (realtime pacing only), and the rest (codec, zenoh put, log).
            "step_cost_us": {
                "physics": self.physics_ns / n / 1e3,
                "wait": self.wait_ns / n / 1e3,
                "pacing": self.pacing_ns / n / 1e3,
                "node": max(self.loop_ns - self.physics_ns - self.wait_ns - self.pacing_ns, 0) / n / 1e3,
            },
        }


@dataclass(frozen=True)
class _Liveliness:
    alive: bool


_QUIT: Final = object()  # queue sentinel: a signal arrived


class Node:
    """The protocol engine of one robot. `serve()` runs until `runs` runs are over, a signal, or the wall
    limit; call it inside `with zenoh.open(conf) as session`."""

    def __init__(
        self,
        session: zenoh.Session,
        robot: str,
        plant: Plant,
        log_path: Path | None = None,
        stats_path: Path | None = None,
        runs: int = 0,
        max_wall_s: float | None = None,
        quiet: bool = False,
    ) -> None:
        self.session = session
        self.keys = p.Keys(robot)
        self.plant = plant
        self.codec = p.Codec(plant.joints)
        self.log_path = log_path
        self.stats_path = stats_path
        self.runs = runs
        self.quiet = quiet
        self.wall_deadline_ns = time.perf_counter_ns() + int(max_wall_s * 1e9) if max_wall_s is not None else None
        self.state = SimState.ALIVE
        self.bridge_alive = False
        self.config: RunConfig | None = None
        self.counters = Counters()
        self.record: RunRecord | None = None
        self.runs_done = 0
        self.quit = False
        self.wall_exceeded = False
        self.last_stats: dict[str, Any] | None = None
        self.inbox: queue.SimpleQueue[Any] = queue.SimpleQueue()
        self._limits = np.asarray(plant.effort_limits, dtype=float)
        self._damping = np.zeros(plant.joints)
        self._zero_f = [0.0, 0.0, 0.0]
        self._declare()

    # -- zenoh ----------------------------------------------------------------------------------------
    def _declare(self) -> None:
        """Subscribers and publishers first, the liveliness token last (PROTOCOL.md, start barrier)."""
        s, keys, inbox = self.session, self.keys, self.inbox
        # The callbacks only hand the sample over: no decoding, no physics on zenoh's threads.
        self._sub = s.declare_subscriber(keys.bridge_all, (inbox.put, inbox))
        self._live_sub = s.liveliness().declare_subscriber(
            keys.bridge_alive,
            (lambda sample: inbox.put(_Liveliness(sample.kind == zenoh.SampleKind.PUT)), inbox),
            history=True,
        )
        self._state_pub = s.declare_publisher(
            keys.sim_state,
            express=True,
            priority=zenoh.Priority.REAL_TIME,
            congestion_control=zenoh.CongestionControl.BLOCK,
        )
        # Replies and events at the states' priority: zenoh keeps order only within a priority (PROTOCOL.md).
        self._reply_pub = s.declare_publisher(
            keys.sim_reply, priority=zenoh.Priority.REAL_TIME, congestion_control=zenoh.CongestionControl.BLOCK
        )
        self._event_pub = s.declare_publisher(
            keys.sim_event, priority=zenoh.Priority.REAL_TIME, congestion_control=zenoh.CongestionControl.BLOCK
        )
        self._token = s.liveliness().declare_token(keys.sim_alive)

    def close(self) -> None:
        for entity in (self._token, self._sub, self._live_sub, self._state_pub, self._reply_pub, self._event_pub):
            entity.undeclare()

    def request_quit(self) -> None:
        """Thread- and signal-safe: the loops see it at their next wait."""
        self.quit = True
        self.inbox.put(_QUIT)

    def _say(self, text: str) -> None:
        if not self.quiet:
            print(f"[{self.keys.robot}] {text}", file=sys.stderr, flush=True)

    # -- the outer loop -------------------------------------------------------------------------------
    def serve(self) -> int:
        """Serves runs; returns the exit status (0, or EXIT_WALL)."""
        self._say(f"alive on {self.keys.sim_alive}, waiting for {self.keys.bridge_alive}")
        while not self._done():
            if self.state == SimState.RUNNING:
                self._run()
            else:
                self._idle_once()
        if not self.quit and not self.wall_exceeded:
            self._linger()
        return EXIT_WALL if self.wall_exceeded else EXIT_OK

    def _linger(self) -> None:
        """After the last run: keep the session (and our token) until the bridge lets go, at most `LINGER_S`.

        Zenoh may deliver a token's undeclaration ahead of data sent just before it on another priority, so a
        node that closed at once after its stop ACK could look *lost* to the bridge instead of *stopped*."""
        deadline = time.monotonic() + LINGER_S
        while self.bridge_alive and not self.quit and (left := deadline - time.monotonic()) > 0:
            try:
                item = self.inbox.get(timeout=left)
            except queue.Empty:
                break
            if isinstance(item, _Liveliness):
                self._on_liveliness(item.alive)

    def _done(self) -> bool:
        if self.quit:
            return True
        if self.wall_deadline_ns is not None and time.perf_counter_ns() >= self.wall_deadline_ns:
            self.wall_exceeded = True
            self._say("--max-wall-s reached")
            return True
        return self.runs > 0 and self.runs_done >= self.runs

    def _idle_once(self) -> None:
        timeout = IDLE_POLL_S
        if self.wall_deadline_ns is not None:
            timeout = max(min(timeout, (self.wall_deadline_ns - time.perf_counter_ns()) / 1e9), 0.0)
        try:
            item = self.inbox.get(timeout=timeout)
        except queue.Empty:
            return
        self._dispatch_idle(item)

    def _dispatch_idle(self, item: Any) -> None:
        if item is _QUIT:
            return
        if isinstance(item, _Liveliness):
            self._on_liveliness(item.alive)
            return
        leaf = str(item.key_expr).rsplit("/", 1)[-1]
        if leaf == "control":
            self._on_control(item.payload.to_bytes())
        # Commands outside RUNNING belong to no run: dropped.

    def _on_liveliness(self, alive: bool) -> None:
        if alive == self.bridge_alive:
            return
        self.bridge_alive = alive
        self._say("bridge alive" if alive else "bridge lost")
        if not alive and self.state in (
            SimState.CONFIGURED,
            SimState.INITIALIZED,
            SimState.STOPPED,
            SimState.ERROR,
        ):
            # The run is over (or never started) and its bridge is gone: be ready for a new one.
            self._reset()

    def _bridge_token_exists(self) -> bool:
        """Asks zenoh whether the bridge's token exists now (one liveliness query, ~1 ms).

        A bridge that has seen our token sends `configure` at once, and its request can reach us before our
        liveliness subscriber has reported its token (the history reply, and the liveliness and data
        callbacks run on different threads): without asking, the first request would be NACKed."""
        replies = self.session.liveliness().get(self.keys.bridge_alive, timeout=LIVELINESS_QUERY_S)
        found = any(r.ok is not None for r in replies)
        if found:
            self._on_liveliness(True)
        return found

    # -- control requests -----------------------------------------------------------------------------
    def _reply(self, seq: int | None, ack: bool, reason: str | None = None, **data: Any) -> None:
        self._reply_pub.put(p.reply(seq, ack, self.state, reason, **data))

    def _on_control(self, payload: bytes) -> None:
        try:
            req = p.parse_request(payload)
        except p.RequestError as e:
            seq = None
            try:
                obj = json.loads(payload)
                seq = obj.get("seq") if isinstance(obj, dict) and isinstance(obj.get("seq"), int) else None
            except (UnicodeDecodeError, json.JSONDecodeError):
                pass
            self._reply(seq, False, str(e))
            return
        if not self.bridge_alive and not self._bridge_token_exists():
            self._reply(req.seq, False, "bridge not alive")
            return
        if req.expect != self.state.value:
            self._reply(req.seq, False, f"expected state {req.expect!r} but the simulator is {self.state.value!r}")
            return
        allowed, _ = p.TRANSITIONS[req.op]
        if self.state not in allowed:
            self._reply(req.seq, False, f"{req.op} is not allowed in state {self.state.value!r}")
            return
        if req.op == "configure":
            try:
                config = self._parse_configure(req.body)
                self.plant.configure(config)
            except ConfigError as e:
                self._reply(req.seq, False, str(e))
                return
            self.config = config
            self._damping = config.damping
            self.state = SimState.CONFIGURED
            self._reply(req.seq, True)
        elif req.op == "initialize":
            assert self.config is not None
            q, dq = self.plant.reset()
            t0 = self.plant.t_ns(0)
            if t0 is None:
                self._reply(req.seq, False, "the plant has no step 0")
                return
            self.state = SimState.INITIALIZED
            self._reply(req.seq, True, q=q.tolist(), dq=dq.tolist(), t_ns=t0)
        elif req.op == "start":
            assert self.config is not None
            self.counters = Counters(rtt_ns=np.zeros(self.config.steps, dtype=np.int64))
            self.record = RunRecord.allocate(self.plant.joints, self.config.steps)
            self.state = SimState.RUNNING
            self._reply(req.seq, True)
            self._say(f"running {self.config.steps} steps ({self.config.pacing})")
        elif req.op == "stop":
            self._finish(SimState.STOPPED)
            self._reply(req.seq, True, stats=self.last_stats)
            self._after_run()
        elif req.op == "reset":
            self._reset()
            self._reply(req.seq, True)

    def _reset(self) -> None:
        self.state = SimState.ALIVE
        self.config = None

    def _parse_configure(self, body: Mapping[str, Any]) -> RunConfig:
        unknown = sorted(set(body) - CONFIGURE_KEYS)
        if unknown:
            raise ConfigError(f"unknown configure field(s): {', '.join(unknown)}")
        n = self.plant.joints
        if body.get("protocol") != p.VERSION:
            raise ConfigError(f"protocol must be {p.VERSION}, got {body.get('protocol')!r}")
        if body.get("joints") != n:
            raise ConfigError(f"joints: the simulator has {n}, configure says {body.get('joints')!r}")
        if body.get("layout") != p.layout(n):
            raise ConfigError(f"layout differs from the simulator's {p.layout(n)!r}")
        if body.get("schema") != p.schema_text(self.codec.schema):
            raise ConfigError(
                f"schema {body.get('schema')!r} differs from the simulator's {p.schema_text(self.codec.schema)}"
            )
        step_ns = _positive_int(body, "step_ns")
        steps = _positive_int(body, "steps")
        pacing = body.get("pacing", "afap")
        if pacing not in ("afap", "realtime"):
            raise ConfigError(f"pacing must be 'afap' or 'realtime', got {pacing!r}")
        timeouts = body.get("timeouts", {})
        if not isinstance(timeouts, dict) or set(timeouts) - {"command_ns", "max_misses"}:
            raise ConfigError(f"timeouts must be an object with command_ns, max_misses: got {timeouts!r}")
        command_ns = _positive_int(timeouts, "command_ns", DEFAULT_COMMAND_NS)
        max_misses = _positive_int(timeouts, "max_misses", DEFAULT_MAX_MISSES)
        hold = body.get("safe_hold", {"damping": self.plant.default_damping})
        if not isinstance(hold, dict) or set(hold) != {"damping"}:
            raise ConfigError(f"safe_hold must be an object with damping: got {hold!r}")
        d = hold["damping"]
        if (
            not isinstance(d, list)
            or len(d) != n
            or not all(
                isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) and v >= 0 for v in d
            )
        ):
            raise ConfigError(f"safe_hold.damping must be {n} finite numbers >= 0, got {d!r}")
        scene = body.get("scene", {})
        if not isinstance(scene, dict):
            raise ConfigError(f"scene must be an object, got {scene!r}")
        return RunConfig(step_ns, steps, pacing, command_ns, max_misses, np.array(d, dtype=float), scene)

    # -- the step loop --------------------------------------------------------------------------------
    def _hold(self, q: FloatArray, dq: FloatArray) -> FloatArray:
        tau = self.plant.gravity(q) - self._damping * dq
        return np.clip(tau, -self._limits, self._limits)

    def _run(self) -> None:
        """RUNNING: one state, at most one command, one period, per k (PROTOCOL.md, "Exactly one command")."""
        cfg, c, rec = self.config, self.counters, self.record
        assert cfg is not None and rec is not None
        realtime = cfg.pacing == "realtime"
        t_first = self.plant.t_ns(0)
        assert t_first is not None
        clock = time.perf_counter_ns
        pack, put = self.codec.pack_state, self._state_pub.put
        held_prev = False
        k = 0
        c.t_start_ns = t0 = clock()
        t_k = t_first
        while True:
            if k >= cfg.steps:
                self._await_stop(k)
                return
            t_next = self.plant.t_ns(k + 1)
            if self._done():
                # Leave the run (SIGTERM/SIGINT or --max-wall-s): tell the bridge why before the token goes.
                why = "simulator interrupted" if self.quit else "simulator reached --max-wall-s"
                self._fail(k, why)
                return
            loop0 = clock()
            # 1. realtime: wait for this period's slot on the absolute schedule.
            period_end: int | None = None
            if realtime:
                slot = t0 + (t_k - t_first)
                now = clock()
                if slot > now:
                    time.sleep((slot - now) / 1e9)
                    c.pacing_ns += clock() - now
                period_end = t0 + ((t_next if t_next is not None else t_k + cfg.step_ns) - t_first)
                if clock() > period_end:
                    c.overruns += 1
            # 2. publish state k.
            values, flags = self.plant.observe(k)
            if held_prev:
                flags |= p.FLAG_HELD
            sent = clock()
            put(pack(k, t_k, values, flags))
            # 3. bounded wait for command k (control requests are handled meanwhile).
            deadline = sent + cfg.command_ns
            if period_end is not None:
                # The end of the period, but a full step for a period that started late (an overrun):
                # else one late period would make every following one miss until the schedule caught up.
                deadline = min(deadline, max(period_end, sent + cfg.step_ns))
            tau = self._await_command(k, deadline)
            got = clock()
            c.wait_ns += got - sent
            if self.state != SimState.RUNNING:
                return  # stopped (stop ACKed) meanwhile
            if self.quit:
                continue
            if tau is not None:
                c.rtt_ns[c.rtt_count] = got - sent
                c.rtt_count += 1
                np.clip(tau, -self._limits, self._limits, out=tau)
            # 4. apply over the period (or the safe hold).
            row = rec.rows
            rec.t[row] = t_k * 1e-9
            rec.x[row] = values
            rec.flags[row] = flags
            if tau is None:
                # The log shows the hold torque at the period's start (the plant re-evaluates it every substep).
                n = self.plant.joints
                rec.tau[row] = self._hold(rec.x[row, :n], rec.x[row, n : 2 * n])
            else:
                rec.tau[row] = tau
            try:
                self.plant.step(k, tau, self._hold)
            except PhysicsError as e:
                self._fail(k, f"bad physics at step {k}: {e}")
                return
            finally:
                c.physics_ns += clock() - got
            rec.held[row] = tau is None
            if tau is None:
                c.missed += 1
                c.consecutive_missed += 1
                c.max_consecutive_missed = max(c.max_consecutive_missed, c.consecutive_missed)
            else:
                c.applied += 1
                c.consecutive_missed = 0
            held_prev = tau is None
            rec.rows = row + 1
            c.steps += 1
            k += 1
            c.sim_ns = (t_next if t_next is not None else t_k + cfg.step_ns) - t_first
            c.t_end_ns = clock()
            c.loop_ns += c.t_end_ns - loop0
            if c.consecutive_missed >= cfg.max_misses:
                self._fail(k, f"{c.consecutive_missed} consecutive commands missed (max_misses {cfg.max_misses})")
                return
            if t_next is None:
                # The world ended (end of a recording): STOPPED after the last applied command.
                self._finish(SimState.STOPPED)
                self._event_pub.put(p.event(SimState.STOPPED, k, stats=self.last_stats))
                self._after_run()
                return
            t_k = t_next

    def _await_command(self, k: int, deadline: int) -> FloatArray | None:
        """Receives until a valid command k or the deadline; everything else is counted or handled."""
        c, codec, inbox = self.counters, self.codec, self.inbox
        clock = time.perf_counter_ns
        while not self.quit:
            try:
                if self.bridge_alive:
                    left = deadline - clock()
                    if left <= 0:
                        return None
                    item = inbox.get(timeout=left / 1e9)
                else:
                    # Bridge gone: what it sent before is still used (the liveliness and data callbacks run
                    # on different threads, so its token's end can overtake its last command), no waiting.
                    item = inbox.get_nowait()
            except queue.Empty:
                return None
            if item is _QUIT:
                return None
            if isinstance(item, _Liveliness):
                self._on_liveliness(item.alive)
                continue
            leaf = str(item.key_expr).rsplit("/", 1)[-1]
            if leaf == "command":
                payload = item.payload.to_bytes()
                check = codec.check_command(payload)
                if check is Check.OK:
                    kc = codec.command_k(payload)
                    if kc == k:
                        return codec.command_tau(payload)
                    if kc > k:
                        c.future += 1
                    elif kc == k - 1 and self.record is not None and k > 0 and not self.record.held[k - 1]:
                        c.duplicate += 1  # command k−1 was applied already
                    else:
                        c.stale += 1
                elif check is Check.SCHEMA:
                    c.schema += 1
                else:
                    c.malformed += 1
            elif leaf == "control":
                self._on_control(item.payload.to_bytes())
                if self.state != SimState.RUNNING:
                    return None
        return None

    def _await_stop(self, k: int) -> None:
        """After the last state: wait (bounded by command_ns) for `stop`, else stop by itself."""
        cfg = self.config
        assert cfg is not None
        deadline = time.perf_counter_ns() + cfg.command_ns
        while self.state == SimState.RUNNING and self.bridge_alive and not self.quit:
            left = deadline - time.perf_counter_ns()
            if left <= 0:
                break
            try:
                item = self.inbox.get(timeout=left / 1e9)
            except queue.Empty:
                break
            if isinstance(item, _Liveliness):
                self._on_liveliness(item.alive)
            elif item is not _QUIT and str(item.key_expr).endswith("/command"):
                self._count_late_command(item.payload.to_bytes(), k)
            elif item is not _QUIT:
                self._dispatch_idle(item)
        if self.state == SimState.RUNNING:
            self._finish(SimState.STOPPED)
            self._event_pub.put(p.event(SimState.STOPPED, k, stats=self.last_stats))
            self._after_run()

    def _count_late_command(self, payload: bytes, k: int) -> None:
        check = self.codec.check_command(payload)
        c = self.counters
        if check is Check.OK:
            kc = self.codec.command_k(payload)
            if kc >= k:
                c.future += 1
            elif kc == k - 1 and self.record is not None and not self.record.held[k - 1]:
                c.duplicate += 1
            else:
                c.stale += 1
        elif check is Check.SCHEMA:
            c.schema += 1
        else:
            c.malformed += 1

    def _fail(self, k: int, reason: str) -> None:
        self._say(f"ERROR: {reason}")
        self._finish(SimState.ERROR)
        self._event_pub.put(p.event(SimState.ERROR, k, reason, stats=self.last_stats))
        self._after_run()

    def _finish(self, state: SimState) -> None:
        """Leaves RUNNING: the run's statistics are fixed here."""
        self.state = state
        if self.counters.t_end_ns == 0:
            self.counters.t_end_ns = time.perf_counter_ns()
        self.last_stats = self.counters.as_stats()

    def _after_run(self) -> None:
        """The run is over (its ACK or event is sent): logs, and a lost bridge resets us."""
        self.runs_done += 1
        stats = self.last_stats
        if stats is not None:
            self._say(
                f"run over ({self.state.value}): {stats['steps']} steps, {stats['applied']} applied, "
                f"{stats['missed']} missed, rtt p50 {_fmt(stats['rtt_us']['p50'])} µs, "
                f"p99 {_fmt(stats['rtt_us']['p99'])} µs, rtf {_fmt(stats['real_time_factor'])}"
            )
        if self.log_path is not None and self.record is not None:
            self.plant.write_log(self.log_path, self.record)
        if self.stats_path is not None and stats is not None:  # last: its presence means the logs are complete
            tmp = self.stats_path.with_name(self.stats_path.name + ".tmp")
            tmp.write_text(json.dumps(stats, indent=2) + "\n")
            tmp.replace(self.stats_path)
        if not self.bridge_alive:
            self._reset()


def _fmt(v: float | None) -> str:
    return "-" if v is None else f"{v:.1f}" if v >= 10 else f"{v:.2f}"


def _positive_int(obj: Mapping[str, Any], key: str, default: int | None = None) -> int:
    v = obj.get(key, default)
    if not isinstance(v, int) or isinstance(v, bool) or v <= 0:
        raise ConfigError(f"{key} must be an integer > 0, got {v!r}")
    return v


# -- the common command line ------------------------------------------------------------------------------


def common_parser(description: str) -> argparse.ArgumentParser:
    """The options every node has (bridge/README.md, "The simulator nodes")."""
    ap = argparse.ArgumentParser(description=description)
    ap.add_argument("--robot", required=True, help="robot id: the <robot> chunk of preimpact/<robot>/...")
    ap.add_argument("--zenoh-config", type=Path, default=None, help=f"zenoh JSON5 (default {zconfig.DEFAULT_CONFIG})")
    ap.add_argument("--connect", action="append", default=[], metavar="ENDPOINT", help="zenoh endpoint to connect to")
    ap.add_argument("--listen", action="append", default=[], metavar="ENDPOINT", help="zenoh endpoint to listen on")
    ap.add_argument("--log", type=Path, default=None, metavar="RUN.csv", help="run log, one row per step")
    ap.add_argument("--stats-json", type=Path, default=None, metavar="PATH", help="statistics of the last run")
    ap.add_argument("--runs", type=int, default=0, help="serve N runs, then exit 0 (0: until SIGTERM/SIGINT)")
    ap.add_argument("--max-wall-s", type=float, default=None, help="exit with status 4 after this many seconds")
    ap.add_argument("--quiet", action="store_true", help="no lifecycle lines on stderr")
    return ap


def main(args: argparse.Namespace, plant: Plant) -> int:
    """Opens the session, serves, closes everything; SIGTERM/SIGINT leave the run and exit 0."""
    conf = zconfig.load(args.zenoh_config, args.connect, args.listen)
    with zenoh.open(conf) as session:
        node = Node(session, args.robot, plant, args.log, args.stats_json, args.runs, args.max_wall_s, args.quiet)

        def on_signal(signum: int, frame: FrameType | None) -> None:
            node.request_quit()

        previous = {s: signal.signal(s, on_signal) for s in (signal.SIGTERM, signal.SIGINT)}
        try:
            status = node.serve()
        finally:
            for s, h in previous.items():
                signal.signal(s, h)
            node.close()
    return status


def run_cli(
    argv: Sequence[str] | None, build: Callable[[argparse.Namespace], Plant], parser: argparse.ArgumentParser
) -> int:
    args = parser.parse_args(argv)
    if args.runs < 0:
        parser.error("--runs must be >= 0")
    try:
        plant = build(args)
    except (OSError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    return main(args, plant)
