"""Test support for the bridge tests: processes, run files, and an independent codec and fake peers.

The codec here is written from bridge/PROTOCOL.md alone, not imported from `preimpact_nodes`, so the tests
check both implementations (the Rust bridge and the Python nodes) against the document, not against each other.
The fake peers speak the protocol over a real zenoh session on 127.0.0.1 and can inject any bytes.

Every process a test starts goes through `Procs`, which kills (by PID) and reaps whatever is still running
when the test ends; every wait is bounded.
"""

from __future__ import annotations

import csv
import json
import math
import os
import queue
import signal
import socket
import struct
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest
import zenoh

ROOT = Path(__file__).resolve().parents[2]
ZENOH_CONFIG = ROOT / "bridge" / "config" / "zenoh-loopback.json5"
RECORDING = ROOT / "data" / "recording.csv"
FMU2 = ROOT / "target" / "fmu" / "PreImpact.fmu"
FMU3 = ROOT / "target" / "fmu" / "PreImpact-fmi3.fmu"
PYTHON = sys.executable
# The Panda's joint torque limits (Franka datasheet; models/panda.urdf efforts), N·m.
EFFORT = (87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0)
READY_Q = (0.0, -0.785398, 0.0, -2.356194, 0.0, 1.570796, 0.785398)
N = 7


def bridge_bin() -> Path:
    """The bridge binary scripts/test.sh builds (or $PREIMPACT_BRIDGE_BIN); a missing one fails the test."""
    env = os.environ.get("PREIMPACT_BRIDGE_BIN")
    path = Path(env) if env else ROOT / "target" / "debug" / "preimpact-bridge"
    if not path.is_file():
        pytest.fail(f"{path} does not exist: build it with `cargo build -p preimpact-bridge` (scripts/test.sh does)")
    return path


def fmu_path(version: int) -> Path:
    path = FMU2 if version == 2 else FMU3
    if not path.is_file():
        pytest.fail(f"{path} does not exist: run `cargo xtask fmu` first (scripts/test.sh does)")
    return path


def free_port() -> int:
    """A tcp port on 127.0.0.1 that nothing listens on right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def endpoint(port: int) -> str:
    return f"tcp/127.0.0.1:{port}"


# ------------------------------------------------------------------------------------------------
# Processes.
# ------------------------------------------------------------------------------------------------


@dataclass
class Proc:
    """One child process with its output in files (so a full pipe can never block it)."""

    name: str
    popen: subprocess.Popen[bytes]
    stdout: Path
    stderr: Path

    @property
    def pid(self) -> int:
        return self.popen.pid

    def wait(self, timeout: float) -> int:
        """Exit status, or a test failure naming the process if it is still running after `timeout` s."""
        try:
            return self.popen.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            pytest.fail(f"{self.name} still running after {timeout} s\n{self.output()}")

    def running(self) -> bool:
        return self.popen.poll() is None

    def signal(self, sig: int) -> None:
        if self.running():
            os.kill(self.pid, sig)

    def out(self) -> str:
        return self.stdout.read_text(errors="replace")

    def err(self) -> str:
        return self.stderr.read_text(errors="replace")

    def output(self) -> str:
        return f"--- {self.name} stdout ---\n{self.out()[-4000:]}\n--- {self.name} stderr ---\n{self.err()[-6000:]}"

    def stats(self) -> dict[str, Any]:
        """The bridge's statistics: the JSON object it prints last on stdout."""
        lines = [line for line in self.out().splitlines() if line.strip().startswith("{")]
        assert lines, f"{self.name} printed no statistics JSON\n{self.output()}"
        result: dict[str, Any] = json.loads(lines[-1])
        return result


class Procs:
    """Starts processes and, at the end of the test, kills (by PID) and reaps every one still running."""

    def __init__(self, tmp: Path) -> None:
        self.tmp = tmp
        self.procs: list[Proc] = []

    def start(self, name: str, args: Sequence[str | Path], env: dict[str, str] | None = None) -> Proc:
        stdout = self.tmp / f"{name}.out"
        stderr = self.tmp / f"{name}.err"
        full_env = dict(os.environ)
        full_env.update(env or {})
        with stdout.open("wb") as o, stderr.open("wb") as e:
            popen = subprocess.Popen([str(a) for a in args], stdout=o, stderr=e, cwd=ROOT, env=full_env)
        proc = Proc(name, popen, stdout, stderr)
        self.procs.append(proc)
        return proc

    def close(self) -> None:
        for p in self.procs:
            if p.running():
                p.popen.kill()
        for p in self.procs:
            try:
                p.popen.wait(timeout=10)
            except subprocess.TimeoutExpired:  # pragma: no cover - a kill that did not take
                pass


def node_args(
    node: str,
    robot: str,
    port: int,
    log: Path | None = None,
    stats: Path | None = None,
    runs: int = 1,
    max_wall_s: float = 120.0,
    extra: Sequence[str] = (),
) -> list[str]:
    args = [PYTHON, "-m", f"preimpact_nodes.{node}", "--robot", robot, "--connect", endpoint(port)]
    args += ["--zenoh-config", str(ZENOH_CONFIG), "--runs", str(runs), "--max-wall-s", str(max_wall_s)]
    if log is not None:
        args += ["--log", str(log)]
    if stats is not None:
        args += ["--stats-json", str(stats)]
    return args + list(extra)


def bridge_args(run_file: Path, port: int, extra: Sequence[str] = (), zenoh_config: Path = ZENOH_CONFIG) -> list[str]:
    args = [str(bridge_bin()), "run", "--run-file", str(run_file), "--listen", endpoint(port)]
    return args + ["--zenoh-config", str(zenoh_config), "--progress-ms", "500"] + list(extra)


def write_run_file(
    tmp: Path,
    robots: Sequence[dict[str, Any]],
    steps: int,
    fmu_version: int = 2,
    name: str = "run.json",
    **fields: Any,
) -> Path:
    run: dict[str, Any] = {
        "fmu": str(fmu_path(fmu_version)),
        "step_ns": 1_000_000,
        "steps": steps,
        "robots": list(robots),
    }
    run.update(fields)
    path = tmp / name
    path.write_text(json.dumps(run, indent=1))
    return path


def read_log(path: Path) -> list[dict[str, str]]:
    assert path.is_file(), f"no run log at {path}"
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def floats(row: dict[str, str], prefix: str, n: int = N) -> list[float]:
    return [float(row[f"{prefix}{i}"]) for i in range(1, n + 1)]


def wait_for(pred: Any, timeout: float, what: str, step: float = 0.01) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return
        time.sleep(step)
    pytest.fail(f"timed out after {timeout} s waiting for {what}")


# ------------------------------------------------------------------------------------------------
# The wire format, from PROTOCOL.md.
# ------------------------------------------------------------------------------------------------

HEADER = struct.Struct("<4sHHQQq")
MAGIC = b"PIMP"
STATE, COMMAND = 1, 2
CONTACT, HELD, GAP = 1, 2, 4


def layout(n: int) -> str:
    return (
        f"preimpact/1;state{{k:u64,t_ns:i64,q:f64[{n}],dq:f64[{n}],f:f64[3],flags:u32,pad:u32}};"
        f"command{{k:u64,t_ns:i64,tau:f64[{n}],status:u32,pad:u32}}"
    )


def fnv1a64(text: str) -> int:
    h = 0xCBF29CE484222325
    for byte in text.encode():
        h ^= byte
        h = (h * 0x100000001B3) & 0xFFFFFFFFFFFFFFFF
    return h


SCHEMA = fnv1a64(layout(N))
STATE_BODY = struct.Struct(f"<{2 * N + 3}dII")
COMMAND_BODY = struct.Struct(f"<{N}dII")


def encode_state(
    k: int,
    t_ns: int,
    q: Sequence[float],
    dq: Sequence[float],
    f: Sequence[float] = (0.0, 0.0, 0.0),
    flags: int = 0,
    schema: int = SCHEMA,
) -> bytes:
    return HEADER.pack(MAGIC, 1, STATE, schema, k, t_ns) + STATE_BODY.pack(*q, *dq, *f, flags, 0)


def encode_command(k: int, t_ns: int, tau: Sequence[float], status: int = 0, schema: int = SCHEMA) -> bytes:
    return HEADER.pack(MAGIC, 1, COMMAND, schema, k, t_ns) + COMMAND_BODY.pack(*tau, status, 0)


@dataclass
class Command:
    k: int
    t_ns: int
    tau: list[float]
    status: int


def decode_command(data: bytes) -> Command:
    assert len(data) == HEADER.size + COMMAND_BODY.size, f"command of {len(data)} bytes"
    magic, version, kind, schema, k, t_ns = HEADER.unpack_from(data)
    assert (magic, version, kind, schema) == (MAGIC, 1, COMMAND, SCHEMA)
    body = COMMAND_BODY.unpack_from(data, HEADER.size)
    return Command(k, t_ns, list(body[:N]), body[N])


@dataclass
class State:
    k: int
    t_ns: int
    q: list[float]
    dq: list[float]
    f: list[float]
    flags: int


def decode_state(data: bytes) -> State:
    assert len(data) == HEADER.size + STATE_BODY.size, f"state of {len(data)} bytes"
    magic, version, kind, schema, k, t_ns = HEADER.unpack_from(data)
    assert (magic, version, kind, schema) == (MAGIC, 1, STATE, SCHEMA)
    body = STATE_BODY.unpack_from(data, HEADER.size)
    return State(k, t_ns, list(body[:N]), list(body[N : 2 * N]), list(body[2 * N : 2 * N + 3]), body[2 * N + 3])


# ------------------------------------------------------------------------------------------------
# Fake peers.
# ------------------------------------------------------------------------------------------------


def open_session(listen: int | None = None, connect: int | None = None) -> zenoh.Session:
    config = zenoh.Config.from_file(str(ZENOH_CONFIG))
    if listen is not None:
        config.insert_json5("listen/endpoints", json.dumps([endpoint(listen)]))
    if connect is not None:
        config.insert_json5("connect/endpoints", json.dumps([endpoint(connect)]))
    return zenoh.open(config)


class Inbox:
    """A subscriber whose callback only hands the sample to a queue; `get` is a bounded blocking receive."""

    def __init__(self, session: zenoh.Session, key: str) -> None:
        self.queue: queue.SimpleQueue[tuple[str, bytes]] = queue.SimpleQueue()
        self.sub = session.declare_subscriber(key, self._put)

    def _put(self, sample: zenoh.Sample) -> None:
        self.queue.put((str(sample.key_expr), sample.payload.to_bytes()))

    def get(self, timeout: float) -> tuple[str, bytes] | None:
        try:
            return self.queue.get(timeout=timeout)
        except queue.Empty:
            return None


@dataclass
class Peer:
    """One side of one robot's loop: a session, one inbox on the other side's keys, and publishers."""

    session: zenoh.Session
    robot: str
    side: str  # "sim" or "bridge": the keys this peer publishes under
    inbox: Inbox = field(init=False)
    token: Any = field(init=False, default=None)
    seq: int = field(init=False, default=0)
    # The process on the other side, if the test started it: a wait fails at once, with its output, when it died.
    watch: Proc | None = field(init=False, default=None)

    def __post_init__(self) -> None:
        other = "bridge" if self.side == "sim" else "sim"
        self.inbox = Inbox(self.session, f"preimpact/{self.robot}/{other}/*")
        self.live = self.session.liveliness().declare_subscriber(f"preimpact/{self.robot}/{other}/alive", history=True)
        self.token = self.session.liveliness().declare_token(f"preimpact/{self.robot}/{self.side}/alive")

    def key(self, leaf: str) -> str:
        return f"preimpact/{self.robot}/{self.side}/{leaf}"

    def put(self, leaf: str, payload: bytes) -> None:
        # Every message at priority RealTime, as PROTOCOL.md asks (order is kept only within a priority).
        self.session.put(
            self.key(leaf),
            payload,
            priority=zenoh.Priority.REAL_TIME,
            congestion_control=zenoh.CongestionControl.BLOCK,
            express=leaf in ("state", "command"),
        )

    def put_json(self, leaf: str, obj: dict[str, Any]) -> None:
        self.put(leaf, json.dumps(obj).encode())

    def other_alive(self, timeout: float) -> bool:
        """Whether the other side's token has been seen (put) and not dropped (delete) within `timeout` s."""
        deadline = time.monotonic() + timeout
        alive = False
        while time.monotonic() < deadline:
            sample = self.live.try_recv()
            if sample is None:
                if alive:
                    return True
                time.sleep(0.005)
                continue
            alive = sample.kind == zenoh.SampleKind.PUT
        return alive

    def check_watch(self) -> None:
        if self.watch is not None and not self.watch.running():
            pytest.fail(f"{self.watch.name} exited with {self.watch.popen.returncode}\n{self.watch.output()}")

    def close(self) -> None:
        self.token.undeclare()
        self.session.close()


class FakeBridge(Peer):
    """A bridge stand-in that drives a real simulator node and injects commands."""

    def __init__(self, session: zenoh.Session, robot: str) -> None:
        super().__init__(session, robot, "bridge")
        self.states: list[State] = []

    def request(self, op: str, expect: str, timeout: float = 10.0, **fields: Any) -> dict[str, Any]:
        """Sends a control request, returns the reply with its seq; other traffic meanwhile is kept."""
        self.seq += 1
        self.put_json("control", {"seq": self.seq, "op": op, "expect": expect, **fields})
        deadline = time.monotonic() + timeout
        while (left := deadline - time.monotonic()) > 0:
            msg = self.inbox.get(left)
            if msg is None:
                break
            key, payload = msg
            if key.endswith("/reply"):
                reply: dict[str, Any] = json.loads(payload)
                if reply.get("seq") == self.seq:
                    return reply
            elif key.endswith("/state"):
                self.states.append(decode_state(payload))
        pytest.fail(f"no reply to {op} within {timeout} s")

    def configure(self, steps: int, **fields: Any) -> dict[str, Any]:
        msg: dict[str, Any] = {
            "protocol": 1,
            "joints": N,
            "layout": layout(N),
            "schema": f"0x{SCHEMA:016x}",
            "step_ns": 1_000_000,
            "steps": steps,
            "pacing": "afap",
            "timeouts": {"command_ns": 200_000_000, "max_misses": 10},
            "safe_hold": {"damping": [10.0, 10.0, 10.0, 10.0, 3.0, 3.0, 3.0]},
            "scene": {},
        }
        msg.update(fields)
        return self.request("configure", "alive", **msg)

    def next_state(self, timeout: float = 5.0) -> State | None:
        deadline = time.monotonic() + timeout
        while (left := deadline - time.monotonic()) > 0:
            msg = self.inbox.get(left)
            if msg is None:
                return None
            key, payload = msg
            if key.endswith("/state"):
                state = decode_state(payload)
                self.states.append(state)
                return state
        return None


class FakeSim(Peer):
    """A simulator stand-in with a trivial plant (q held) that the real bridge drives."""

    def __init__(self, session: zenoh.Session, robot: str, q0: Sequence[float] = READY_Q) -> None:
        super().__init__(session, robot, "sim")
        self.q0 = list(q0)
        self.commands: list[Command] = []
        self.config: dict[str, Any] = {}
        self.state = "alive"

    def reply(self, req: dict[str, Any], ack: bool, state: str, **fields: Any) -> None:
        self.state = state
        self.put_json("reply", {"seq": req["seq"], "ack": ack, "state": state, "reason": None, **fields})

    def handshake(self, timeout: float = 20.0) -> None:
        """Answers configure, initialize and start with ACKs (checking what the bridge sent)."""
        deadline = time.monotonic() + timeout
        while self.state != "running":
            left = deadline - time.monotonic()
            assert left > 0, f"handshake not done within {timeout} s (state {self.state})"
            self.check_watch()
            msg = self.inbox.get(min(left, 0.2))
            if msg is None or not msg[0].endswith("/control"):
                continue
            req = json.loads(msg[1])
            op, expect = req["op"], req["expect"]
            assert expect == self.state, f"{op} expects {expect} while the fake simulator is {self.state}"
            if op == "configure":
                assert req["schema"] == f"0x{SCHEMA:016x}" and req["layout"] == layout(N), req
                self.config = req
                self.reply(req, True, "configured")
            elif op == "initialize":
                self.reply(req, True, "initialized", q=self.q0, dq=[0.0] * N, t_ns=0)
            elif op == "start":
                self.reply(req, True, "running")
            else:
                pytest.fail(f"unexpected {op} during the handshake")

    def send_state(self, k: int, t_ns: int | None = None, **kw: Any) -> None:
        step = int(self.config.get("step_ns", 1_000_000))
        self.put("state", encode_state(k, k * step if t_ns is None else t_ns, self.q0, [0.0] * N, **kw))

    def _receive(self, timeout: float, until: str) -> Command | dict[str, Any] | None:
        """Receives for at most `timeout` s: commands are kept, a `stop` is ACKed with stats. Returns the
        first command (`until="command"`) or the stop request (`until="stop"`), or None."""
        deadline = time.monotonic() + timeout
        while (left := deadline - time.monotonic()) > 0:
            msg = self.inbox.get(left)
            if msg is None:
                return None
            key, payload = msg
            if key.endswith("/command"):
                cmd = decode_command(payload)
                self.commands.append(cmd)
                if until == "command":
                    return cmd
                continue
            req: dict[str, Any] = json.loads(payload)
            if req["op"] == "stop":
                self.reply(req, True, "stopped", stats={"steps": len(self.commands)})
                if until == "stop":
                    return req
        return None

    def wait_command(self, timeout: float = 5.0) -> Command | None:
        """The next command (a `stop` meanwhile gets an ACK with stats)."""
        got = self._receive(timeout, "command")
        assert got is None or isinstance(got, Command)
        return got

    def wait_stop(self, timeout: float = 10.0) -> dict[str, Any] | None:
        """The bridge's `stop` request, ACKed (commands meanwhile are kept)."""
        got = self._receive(timeout, "stop")
        assert got is None or isinstance(got, dict)
        return got


def finite_within_limits(tau: Sequence[float]) -> bool:
    return all(math.isfinite(t) and abs(t) <= e + 1e-9 for t, e in zip(tau, EFFORT, strict=True))


def interrupt(proc: Proc) -> None:
    proc.signal(signal.SIGINT)


def bridge_cannot_open(tmp: Path, zenoh_config: Path, connect: str) -> subprocess.CompletedProcess[str]:
    """Runs `preimpact-bridge run` (a 10-step run file) that must fail to open its zenoh session: exit status 1,
    one `error:` line, no panic, at once (bounded by 60 s). Returns the finished process."""
    run = write_run_file(tmp, [{"id": "panda0", "parameters": {"payload.mass": 0.75}}], 10, name="unopened.json")
    args = [str(bridge_bin()), "run", "--run-file", str(run), "--zenoh-config", str(zenoh_config), "--connect", connect]
    done = subprocess.run(args, capture_output=True, text=True, timeout=60, check=False)
    assert done.returncode == 1 and "error:" in done.stderr and "panicked" not in done.stderr, done
    return done
