"""The wire contract of bridge/PROTOCOL.md (version 1), simulator and bridge side alike.

Binary per-step messages are one precompiled `struct.Struct` each (little-endian, fixed layout); control
messages are JSON objects. Nothing here touches zenoh or the physics, so both a node and a test's fake
bridge use the same codecs.
"""

from __future__ import annotations

import enum
import json
import math
import struct
from dataclasses import dataclass
from typing import Any, Final

import numpy as np
from numpy.typing import NDArray

VERSION: Final = 1
MAGIC: Final = b"PIMP"
KIND_STATE: Final = 1
KIND_COMMAND: Final = 2
HEADER: Final = struct.Struct("<4sHHQQq")  # magic, version, kind, schema, k, t_ns: 32 bytes

# State flags (PROTOCOL.md, "Per-step messages").
FLAG_CONTACT: Final = 1 << 0
FLAG_HELD: Final = 1 << 1
FLAG_GAP: Final = 1 << 2

# Command status: the FMU's status for the step.
STATUS_OK: Final = 0
STATUS_WARNING: Final = 1
STATUS_DISCARD: Final = 2
STATUS_ERROR: Final = 3

FNV_OFFSET: Final = 0xCBF29CE484222325
FNV_PRIME: Final = 0x100000001B3


class SimState(enum.StrEnum):
    """The simulator's state machine (PROTOCOL.md, "Simulator state machine"); the value is the wire name."""

    ALIVE = "alive"
    CONFIGURED = "configured"
    INITIALIZED = "initialized"
    RUNNING = "running"
    STOPPED = "stopped"
    ERROR = "error"


OPS: Final = ("configure", "initialize", "start", "stop", "reset")

# op → (states it is allowed from, state after an ACK). `stop` and `reset` are the only ops a running
# simulator handles; reset is not allowed from RUNNING (the diagram's reset arrows start elsewhere).
TRANSITIONS: Final[dict[str, tuple[frozenset[SimState], SimState]]] = {
    "configure": (frozenset({SimState.ALIVE}), SimState.CONFIGURED),
    "initialize": (frozenset({SimState.CONFIGURED}), SimState.INITIALIZED),
    "start": (frozenset({SimState.INITIALIZED}), SimState.RUNNING),
    "stop": (frozenset({SimState.RUNNING}), SimState.STOPPED),
    "reset": (
        frozenset({SimState.CONFIGURED, SimState.INITIALIZED, SimState.STOPPED, SimState.ERROR}),
        SimState.ALIVE,
    ),
}


def layout(joints: int) -> str:
    """The canonical layout string for `joints` joints, e.g. for 7:
    ``preimpact/1;state{k:u64,t_ns:i64,q:f64[7],dq:f64[7],f:f64[3],flags:u32,pad:u32};command{...}``."""
    if joints < 1:
        raise ValueError(f"joints must be >= 1, got {joints}")
    n = joints
    return (
        f"preimpact/{VERSION};"
        f"state{{k:u64,t_ns:i64,q:f64[{n}],dq:f64[{n}],f:f64[3],flags:u32,pad:u32}};"
        f"command{{k:u64,t_ns:i64,tau:f64[{n}],status:u32,pad:u32}}"
    )


def fnv1a64(data: bytes) -> int:
    """FNV-1a, 64 bit."""
    h = FNV_OFFSET
    for byte in data:
        h = ((h ^ byte) * FNV_PRIME) & 0xFFFFFFFFFFFFFFFF
    return h


def schema_hash(joints: int) -> int:
    """The schema hash of `joints` joints: FNV-1a 64 of the UTF-8 layout string."""
    return fnv1a64(layout(joints).encode("utf-8"))


def schema_text(schema: int) -> str:
    """`0x` + 16 lower-case hex digits, as `configure` carries it."""
    return f"0x{schema:016x}"


class Check(enum.Enum):
    """Outcome of validating a received binary message."""

    OK = 0
    MALFORMED = 1  # length, magic, version or a non-finite number
    SCHEMA = 2  # another schema hash
    KIND = 3  # a well-formed message of the other kind (counted as malformed: PROTOCOL.md)


@dataclass(frozen=True)
class State:
    """A decoded `state` message (fake bridges and tests use it)."""

    k: int
    t_ns: int
    q: NDArray[np.float64]
    dq: NDArray[np.float64]
    f: NDArray[np.float64]
    flags: int


@dataclass(frozen=True)
class Command:
    """A decoded `command` message."""

    k: int
    t_ns: int
    tau: NDArray[np.float64]
    status: int


class Codec:
    """The binary codecs of one configured layout (`joints` joints, one schema hash).

    `pack_state` writes into one preallocated buffer and returns it; decoders take a `bytes` payload.
    """

    def __init__(self, joints: int) -> None:
        self.joints = joints
        self.schema = schema_hash(joints)
        n = joints
        self.state_struct = struct.Struct(f"<4sHHQQq{2 * n + 3}dII")
        self.command_struct = struct.Struct(f"<4sHHQQq{n}dII")
        self.state_size = self.state_struct.size
        self.command_size = self.command_struct.size
        self._state_buf = bytearray(self.state_size)
        self._command_buf = bytearray(self.command_size)

    # -- simulator side ---------------------------------------------------------------------------------
    def pack_state(self, k: int, t_ns: int, values: list[float], flags: int) -> bytearray:
        """`values` = q + dq + f (2n + 3 floats). Returns the codec's own buffer: publish it before the
        next call."""
        self.state_struct.pack_into(
            self._state_buf, 0, MAGIC, VERSION, KIND_STATE, self.schema, k, t_ns, *values, flags, 0
        )
        return self._state_buf

    def check_command(self, payload: bytes) -> Check:
        """Validates a `command` payload without building objects (the step loop's fast path)."""
        if len(payload) != self.command_size:
            return Check.MALFORMED
        magic, version, kind, schema, _k, _t = HEADER.unpack_from(payload)
        if magic != MAGIC or version != VERSION:
            return Check.MALFORMED
        if kind != KIND_COMMAND:
            return Check.KIND
        if schema != self.schema:
            return Check.SCHEMA
        tau = np.frombuffer(payload, dtype="<f8", count=self.joints, offset=HEADER.size)
        if not np.isfinite(tau).all():
            return Check.MALFORMED
        return Check.OK

    def command_k(self, payload: bytes) -> int:
        """The step index of a command that passed `check_command`."""
        k: int = HEADER.unpack_from(payload)[4]
        return k

    def command_tau(self, payload: bytes) -> NDArray[np.float64]:
        """τ of a command that passed `check_command` (a copy)."""
        return np.frombuffer(payload, dtype="<f8", count=self.joints, offset=HEADER.size).copy()

    def decode_command(self, payload: bytes) -> Command:
        """Full decode of a valid command (tests, diagnostics)."""
        v = self.command_struct.unpack(payload)
        n = self.joints
        return Command(v[4], v[5], np.array(v[6 : 6 + n]), v[6 + n])

    # -- bridge side (fake bridges in tests, tools) -----------------------------------------------------
    def pack_command(
        self, k: int, t_ns: int, tau: list[float], status: int = STATUS_OK, schema: int | None = None
    ) -> bytes:
        """A `command` message (a fresh `bytes`)."""
        self.command_struct.pack_into(
            self._command_buf,
            0,
            MAGIC,
            VERSION,
            KIND_COMMAND,
            self.schema if schema is None else schema,
            k,
            t_ns,
            *tau,
            status,
            0,
        )
        return bytes(self._command_buf)

    def check_state(self, payload: bytes) -> Check:
        if len(payload) != self.state_size:
            return Check.MALFORMED
        magic, version, kind, schema, _k, _t = HEADER.unpack_from(payload)
        if magic != MAGIC or version != VERSION:
            return Check.MALFORMED
        if kind != KIND_STATE:
            return Check.KIND
        if schema != self.schema:
            return Check.SCHEMA
        values = np.frombuffer(payload, dtype="<f8", count=2 * self.joints + 3, offset=HEADER.size)
        if not np.isfinite(values).all():
            return Check.MALFORMED
        return Check.OK

    def decode_state(self, payload: bytes) -> State:
        v = self.state_struct.unpack(payload)
        n = self.joints
        x = np.array(v[6 : 6 + 2 * n + 3])
        return State(v[4], v[5], x[:n], x[n : 2 * n], x[2 * n :], v[6 + 2 * n + 3])


# -- control messages -----------------------------------------------------------------------------------


class RequestError(ValueError):
    """A control request that is not valid JSON or lacks `seq`/`op`/`expect`."""


@dataclass(frozen=True)
class Request:
    seq: int
    op: str
    expect: str
    body: dict[str, Any]  # the whole object


def parse_request(payload: bytes) -> Request:
    """Parses a control request; raises `RequestError` naming what is wrong."""
    try:
        obj = json.loads(payload)
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise RequestError(f"request is not JSON: {e}") from e
    if not isinstance(obj, dict):
        raise RequestError("request is not a JSON object")
    seq, op, expect = obj.get("seq"), obj.get("op"), obj.get("expect")
    if not isinstance(seq, int) or isinstance(seq, bool) or seq < 0:
        raise RequestError(f"request seq must be a u64, got {seq!r}")
    if not isinstance(op, str) or op not in OPS:
        raise RequestError(f"request op must be one of {', '.join(OPS)}, got {op!r}")
    if not isinstance(expect, str):
        raise RequestError(f"request expect must be a state name, got {expect!r}")
    return Request(seq, op, expect, obj)


def request(seq: int, op: str, expect: str, **fields: Any) -> bytes:
    """A control request (fake bridges in tests)."""
    return json.dumps({"seq": seq, "op": op, "expect": expect, **fields}).encode()


def reply(seq: int | None, ack: bool, state: SimState, reason: str | None = None, **data: Any) -> bytes:
    """A reply: `{"seq", "ack", "state", "reason", ...data}`."""
    return json.dumps({"seq": seq, "ack": ack, "state": state.value, "reason": reason, **data}).encode()


def event(state: SimState, k: int, reason: str | None = None, **data: Any) -> bytes:
    """An unsolicited event: `{"state": "error", "reason", "k"}` or `{"state": "stopped", "k", "stats"}`."""
    obj: dict[str, Any] = {"state": state.value, "k": k}
    if reason is not None:
        obj["reason"] = reason
    obj.update(data)
    return json.dumps(obj).encode()


def configure_request(
    seq: int,
    joints: int,
    step_ns: int,
    steps: int,
    pacing: str = "afap",
    command_ns: int = 200_000_000,
    max_misses: int = 10,
    damping: list[float] | None = None,
    scene: dict[str, Any] | None = None,
) -> bytes:
    """A complete `configure` request as the bridge sends it (fake bridges in tests, tools)."""
    return request(
        seq,
        "configure",
        SimState.ALIVE.value,
        protocol=VERSION,
        joints=joints,
        layout=layout(joints),
        schema=schema_text(schema_hash(joints)),
        step_ns=step_ns,
        steps=steps,
        pacing=pacing,
        timeouts={"command_ns": command_ns, "max_misses": max_misses},
        safe_hold={"damping": damping if damping is not None else [1.0] * joints},
        scene=scene if scene is not None else {},
    )


def finite(values: list[float]) -> bool:
    return all(math.isfinite(v) for v in values)


# -- key expressions ------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Keys:
    """The key expressions of one robot (PROTOCOL.md, "Key expressions")."""

    robot: str

    def __post_init__(self) -> None:
        if not self.robot or not all(c.isalnum() or c in "_-" for c in self.robot) or not self.robot.isascii():
            raise ValueError(f"robot id must match [A-Za-z0-9_-]+, got {self.robot!r}")

    def _k(self, side: str, leaf: str) -> str:
        return f"preimpact/{self.robot}/{side}/{leaf}"

    @property
    def sim_alive(self) -> str:
        return self._k("sim", "alive")

    @property
    def sim_state(self) -> str:
        return self._k("sim", "state")

    @property
    def sim_reply(self) -> str:
        return self._k("sim", "reply")

    @property
    def sim_event(self) -> str:
        return self._k("sim", "event")

    @property
    def sim_all(self) -> str:
        return self._k("sim", "*")

    @property
    def bridge_alive(self) -> str:
        return self._k("bridge", "alive")

    @property
    def bridge_command(self) -> str:
        return self._k("bridge", "command")

    @property
    def bridge_control(self) -> str:
        return self._k("bridge", "control")

    @property
    def bridge_all(self) -> str:
        return self._k("bridge", "*")
