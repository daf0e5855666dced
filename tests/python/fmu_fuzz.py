"""Fuzz driver for the FMU's C ABIs: seeded random call sequences through ctypes (fmu_ctypes).

    python tests/python/fmu_fuzz.py --fmi 2 --sequences N --seed S [--first K] [--fmu PATH]

prints one JSON summary line and exits 0 if no check failed, 1 otherwise (the first failures are
in the summary and, with their call traces, on stderr). Sequence i uses its own generator seeded
by (S, i), so `--first K --sequences N` runs sequences K..K+N-1 exactly as a longer run would,
and `--replay i` re-runs sequence i alone printing every call before it is made (for a crash:
`--progress FILE` keeps the index of the running sequence in FILE, so the parent knows which one).

Each sequence instantiates (sometimes with bad arguments), makes 5-40 calls drawn from every
exported function with random arguments (valid and invalid value references, NaN/inf/huge values,
NULL or valid pointers, valid and invalid step sizes, FMU states got, set, freed, serialized and
deserialized from valid and mutated bytes), then frees (sometimes twice). In "guided" sequences
(three in four) half or more of the calls are the next legal one, so that initialization ends
and real steps happen; the driver keeps a shadow of each instance's lifecycle state for that and
for the call-table check below.

Checks:
- every status is 0..4 (fmi2Pending is only for asynchronous steps, which this FMU never runs);
- a call on a NULL or freed instance returns Error;
- on a live instance whose state the driver knows, a call the standard's call table forbids
  returns Error and logs "Illegal call sequence", and an allowed call never logs that;
- every Discard/Error/Fatal of a live instance with a logger logs a message; FMI 2 messages come
  with the format "%s"; Fatal never happens (it means a panic inside the FMU);
- instantiation with bad arguments returns NULL and logs why, with good ones an instance;
- every τ read back with status OK is finite and within the URDF effort limits.

Pointers are NULL, buffers this driver owns, or pointers the FMU handed out (live or freed:
the FMU's registries make stale instances and FMU states safe); never any other address.
fmi3SetBoolean gets arbitrary bytes (the FMU documents that it reads fmi3Boolean values as
bytes); every other fmi3Boolean is 0 or 1, since any other byte is not a valid C `bool`.
Valid step sizes stay at or below 0.01 s and valid control periods at or above 0.5 ms: a step
runs h / control_period control ticks, and the FMU bounds neither (test_fmu_misuse.py's
test_step_work_is_bounded shows the hang), so those are left to that test.
"""

from __future__ import annotations

import argparse
import ctypes
import faulthandler
import json
import math
import os
import random
import resource
import sys
import tempfile
import time
from collections import Counter
from collections.abc import Callable, Sequence
from ctypes import POINTER, byref, c_bool, c_char_p, c_double, c_int, c_size_t, c_uint, c_uint8, c_void_p
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

import fmu_ctypes as fc  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
DEFAULT_FMU = {2: ROOT / "target" / "fmu" / "PreImpact.fmu", 3: ROOT / "target" / "fmu" / "PreImpact-fmi3.fmu"}

NAN, INF = math.nan, math.inf
SPECIAL_REALS = (NAN, INF, -INF, 1e300, -1e300, 1e6, -1e6, 0.0, -0.0, 5e-324, -5e-324, 3.3, -3.3)
SPECIAL_INTS = (0, 1, 2, 3, -1, 7, 2**31 - 1, -(2**31), 1000)
CORRECT_STEPS = (0.001, 0.001, 0.001, 0.002, 0.0005, 0.0015, 0.003, 0.01)
BAD_STEPS = (0.0, -0.0, -0.001, NAN, INF, -INF, 5e-324, 1e-9, -1e300)
READY = (0.0, -math.pi / 4, 0.0, -3 * math.pi / 4, 0.0, math.pi / 2, math.pi / 4)


@dataclass
class Shadow:
    """What the driver knows of one live instance: its lifecycle state (None: unknown)."""

    state: str | None
    logger: bool  # messages are expected (a logger is there and, in FMI 3, logging is on)
    callback: bool = True  # a logger was passed (FMI 3: fmi3SetDebugLogging switches `logger`)


@dataclass
class StateRec:
    owner: int
    lifecycle: str | None


@dataclass
class Seq:
    index: int
    rng: random.Random
    guide: float
    live: dict[int, Shadow] = field(default_factory=dict)
    stale: list[int] = field(default_factory=list)
    states: dict[int, StateRec] = field(default_factory=dict)
    stale_states: list[int] = field(default_factory=list)
    blobs: list[tuple[bytes, str | None]] = field(default_factory=list)
    trace: list[tuple[str, tuple[Any, ...]]] = field(default_factory=list)
    request: int = 0
    inits: int = 0  # successful ends of initialization (each builds a controller: ~1 ms)

    @property
    def main(self) -> int | None:
        return next(iter(self.live), None)


@dataclass
class Target:
    ptr: int | None
    shadow: Shadow | None  # None: NULL or freed


def current_rss_kb() -> int:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * (os.sysconf("SC_PAGE_SIZE") // 1024)


class Fuzzer:
    """The version-independent machinery: targets, values, checks, counters."""

    allowed: dict[str, frozenset[str]] = {}
    signatures: dict[str, fc.Signature] = {}
    calls_table: list[tuple[Callable[[Seq], None], float]]  # each version's calls and weights
    weights: list[float]

    def __init__(self, b: fc.Binding, seed: int, trace: bool = False) -> None:
        self.b = b
        self.info = b.info
        self.seed = seed
        self.trace = trace
        self.f: dict[str, Any] = {n: getattr(b.lib, n) for n in self.signatures if n not in b.missing}
        self.log = b.log
        self.state_fn = b.state_fn
        self.byte_type = b.byte_type
        self.calls = 0
        self.statuses: Counter[int] = Counter()
        self.by_function: dict[str, Counter[int]] = {}
        self.steps_ok = 0
        self.steps_discarded = 0
        self.reached_step = 0
        self.tau_checks = 0
        self.instantiate_null = 0
        self.violations: list[dict[str, Any]] = []
        self.violation_count = 0
        self.slowest = (0.0, "")
        self.count = self.info.count
        self.tau = set(b.tau_vrs)
        self.efforts = b.efforts
        self.real_vrs = self.info.of_type(self.real_type)
        self.int_vrs = self.info.of_type(self.int_type)
        self.bool_vrs = self.info.of_type("Boolean")
        self.string_vrs = self.info.of_type("String")
        self.inputs = [v.vr for v in self.info.variables.values() if v.causality == "input"]
        self.params = [v.vr for v in self.info.variables.values() if v.causality == "parameter"]
        self.by_vr = {v.vr: v for v in self.info.variables.values()}
        self.time_vr = self.info.vr("time")
        urdf = str(b.resource_dir / "panda.urdf").encode()
        self.strings: tuple[bytes | None, ...] = (
            b"panda.urdf",
            urdf,
            b"",
            b"missing.urdf",
            b"\xff\xfe",
            b"x" * 5000,
            None,
            b"../resources/panda.urdf",
            b"/nonexistent/robot.urdf",
            b"/",
            str(b.library_path).encode(),  # exists, not a URDF
        )

    real_type = "Real"
    int_type = "Integer"

    # -- Values --------------------------------------------------------------------------------

    def real_for(self, rng: random.Random, vr: int) -> float:
        v = self.by_vr.get(vr)
        name = v.name if v else ""
        if name == "control_period":
            # Not the tiny positive SPECIAL_REALS: a step runs h / control_period ticks, and the
            # FMU accepts any period > 0 (5e-324 makes fmi2DoStep loop forever: reported).
            return rng.choice((0.001, 0.001, 0.002, 0.0005, 0.004, -0.001, 0.0, 1e300, NAN, INF, -INF))
        if rng.random() < 0.25:
            return rng.choice(SPECIAL_REALS)
        if name.startswith("q["):
            return READY[int(name[2]) - 1] + rng.gauss(0.0, 0.4)
        if name.startswith("dq["):
            return rng.gauss(0.0, 0.5)
        if name.startswith("impact.position"):
            return (0.5, 0.0, 0.05)[int(name[-2]) - 1] + rng.gauss(0.0, 0.2)
        if name.startswith("impact.normal"):
            return rng.choice((0.0, 0.0, 1.0, -1.0, rng.gauss(0.0, 1.0)))
        if name == "impact.force":
            return rng.choice((20.0, 25.0, 30.0, 0.0, -1.0, rng.uniform(0.0, 100.0)))
        if name.startswith("payload.mass"):
            return rng.choice((0.0, 0.75, 1.5, -1.0, 50.0))
        start = 1.0
        return start * rng.choice((1.0, 0.5, 2.0, 0.0, -1.0, rng.uniform(0.0, 3.0)))

    def int_for(self, seq: Seq, vr: int) -> int:
        rng = seq.rng
        name = self.by_vr[vr].name if vr in self.by_vr else ""
        if rng.random() < 0.2:
            return rng.choice(SPECIAL_INTS)
        if name == "impact.request":
            seq.request += 1
            return seq.request
        if name == "impact.repetitions":
            return rng.choice((1, 1, 2, 3, 0))
        if name == "gains":
            return rng.choice((0, 1, 2, 3))
        return rng.randint(-3, 3)

    def vr_list(self, rng: random.Random, pool: Sequence[int], n: int) -> list[int]:
        out = []
        for _ in range(n):
            r = rng.random()
            if r < 0.7:
                out.append(rng.choice(pool))
            elif r < 0.85:
                out.append(rng.randrange(self.count))
            else:
                out.append(rng.choice((self.count, self.count + 1, 2**32 - 1, 2**31, 1000)))
        return out

    def length(self, rng: random.Random) -> int:
        return rng.choice((0, 1, 1, 1, 1, 2, 3, 7, 14))

    def default_real(self, vr: int) -> float:
        name = self.by_vr[vr].name
        return {
            "impact.position[1]": 0.5,
            "impact.normal[3]": 1.0,
            "impact.force": 20.0,
            "control_period": 0.001,
            "alpha": 1.0,
            "beta": 0.7,
            "ramp_time": 1.0,
            "restitution": 0.22,
            "effective_duration": 0.01,
        }.get(name, 0.0)

    def valid_real(self, vr: int) -> float:
        """A value the FMU accepts for a real variable: the ready pose for q, rest for q̇."""
        name = self.by_vr[vr].name
        if name.startswith("q["):
            return READY[int(name[2]) - 1]
        if name.startswith("dq["):
            return 0.0
        return self.default_real(vr)

    def valid_int(self, seq: Seq, vr: int) -> int:
        """A value the FMU accepts for an integer variable: a new request for impact.request."""
        value = seq.request + 1 if self.by_vr[vr].name == "impact.request" else 1
        seq.request = max(seq.request, value)
        return value

    def set_bad_input(self, seq: Seq, tgt: Target) -> None:
        vr = seq.rng.choice([v for v in self.inputs if self.by_vr[v].type_name == self.real_type])
        self.set_real(seq, tgt, vr, seq.rng.choice((NAN, INF, -INF, 1e300, -1e300)))

    # -- Targets -------------------------------------------------------------------------------

    def target(self, seq: Seq) -> Target:
        r = seq.rng.random()
        if r < 0.04:
            return Target(None, None)
        if r < 0.08 and seq.stale:
            return Target(seq.rng.choice(seq.stale), None)
        if r < 0.12 and len(seq.live) > 1:
            ptr = seq.rng.choice(list(seq.live))
            return Target(ptr, seq.live[ptr])
        main = seq.main
        if main is None:
            return Target(seq.stale[-1] if seq.stale else None, None)
        return Target(main, seq.live[main])

    def state_ptr(self, seq: Seq) -> int | None:
        r = seq.rng.random()
        if r < 0.7 and seq.states:
            return seq.rng.choice(list(seq.states))
        if r < 0.85 and seq.stale_states:
            return seq.rng.choice(seq.stale_states)
        return None

    # -- Calls and checks ----------------------------------------------------------------------

    def violation(self, seq: Seq, what: str) -> None:
        self.violation_count += 1
        if len(self.violations) < 5:
            self.violations.append(
                {
                    "seed": self.seed,
                    "sequence": seq.index,
                    "what": what,
                    "trace": [f"{n}{_short(a)}" for n, a in seq.trace[-40:]],
                }
            )

    def invoke(self, seq: Seq, name: str, tgt: Target | None, *args: Any) -> int:
        """Calls `name`; `tgt` is the instance passed (None for calls without one)."""
        f = self.f.get(name)
        if f is None:
            return fc.ERROR
        seq.trace.append((name, args))
        if self.trace:
            print(f"[{seq.index}] {name}{_short(args)}", file=sys.stderr, flush=True)
        mark = len(self.log.records)
        t0 = time.perf_counter()
        result = f(*args)
        dt = time.perf_counter() - t0
        if dt > self.slowest[0]:
            self.slowest = (dt, f"{name}{_short(args)}")
        self.calls += 1
        status = fc.OK if result is None else int(result)
        self.statuses[status] += 1
        self.by_function.setdefault(name, Counter())[status] += 1
        if tgt is not None:
            self.check(seq, name, tgt, status, mark)
        if self.trace:
            print(f"    -> {fc.STATUS_NAMES[status] if 0 <= status < 6 else status}", file=sys.stderr, flush=True)
        return status

    def check(self, seq: Seq, name: str, tgt: Target, status: int, mark: int) -> None:
        if not 0 <= status <= 4:
            self.violation(seq, f"{name}: status {status} outside 0..4")
            return
        new = self.log.records[mark:]
        if any(not r.format_ok for r in new):
            self.violation(seq, f"{name}: logged with a format other than %s: {new}")
        illegal = any(fc.ILLEGAL in r.message for r in new)
        void = self.signatures[name][0] is None
        sh = tgt.shadow
        if sh is None:
            if not void and status != fc.ERROR:
                self.violation(seq, f"{name} on a NULL or freed instance: {fc.STATUS_NAMES[status]}, expected Error")
            return
        if status == fc.FATAL:
            self.violation(seq, f"{name}: Fatal ({[r.message for r in new]})")
        if sh.state is not None and sh.logger and name in self.allowed:
            if sh.state not in self.allowed[name]:
                if not illegal or (not void and status != fc.ERROR):
                    self.violation(
                        seq,
                        f"{name} in {sh.state}: expected Error + '{fc.ILLEGAL}', got "
                        f"{fc.STATUS_NAMES[status]} {[r.message for r in new]}",
                    )
            elif illegal:
                self.violation(seq, f"{name} in {sh.state} is allowed, but the FMU said {new[-1].message!r}")
        if status >= fc.DISCARD and sh.logger and not new:
            self.violation(seq, f"{name}: {fc.STATUS_NAMES[status]} without a log message")
        if status == fc.ERROR and sh.state != "StartAndEnd":
            sh.state = "Terminated"
        elif status == fc.FATAL:
            sh.state = "StartAndEnd"

    def check_tau(self, seq: Seq, vrs: Sequence[int], values: Sequence[float]) -> None:
        for vr, v in zip(vrs, values, strict=False):
            if vr in self.tau:
                self.tau_checks += 1
                j = self.b.tau_vrs.index(vr)
                if not (math.isfinite(v) and abs(v) <= self.efforts[j] + 1e-9):
                    self.violation(seq, f"tau[{j + 1}] = {v} read with status OK (limit {self.efforts[j]})")

    # -- The run -------------------------------------------------------------------------------

    def sequence(self, index: int) -> None:
        rng = random.Random(self.seed * 1_000_003 + index)
        seq = Seq(index, rng, guide=rng.choice((0.0, 0.5, 0.5, 0.7)))
        self.log.clear()
        self.instantiate(seq, first=True)
        reached = False
        for _ in range(rng.randint(5, 40)):
            main = seq.main
            sh = seq.live.get(main) if main is not None else None
            if sh is not None and main is not None and rng.random() < seq.guide:
                self.progress(seq, main, sh)
            else:
                self.random_call(seq)
            reached = reached or any(s.state == "StepComplete" for s in seq.live.values())
        self.reached_step += reached
        if rng.random() < 0.5:
            for s in list(seq.states):
                rec = seq.states.get(s)
                if rec is not None and rec.owner in seq.live:
                    self.free_state(seq, Target(rec.owner, seq.live[rec.owner]), s)
        for ptr in list(seq.live):
            self.free_instance(seq, Target(ptr, seq.live[ptr]))
        if rng.random() < 0.2 and seq.stale:
            self.free_instance(seq, Target(rng.choice(seq.stale), None))
        if rng.random() < 0.1 and seq.stale:
            for _ in range(rng.randint(1, 3)):
                self.random_call(seq)

    def run(self, first: int, n: int, progress: int | None) -> None:
        for i in range(first, first + n):
            if progress is not None:
                os.pwrite(progress, f"{i:012d}\n".encode(), 0)
            self.sequence(i)

    def summary(self, first: int, n: int, elapsed: float, rss: tuple[int, int]) -> dict[str, Any]:
        total = [name for name in self.signatures if name not in self.b.missing]
        return {
            "fmi": self.b.fmi_version,
            "seed": self.seed,
            "first": first,
            "sequences": n,
            "calls": self.calls,
            "statuses": {fc.STATUS_NAMES[k] if 0 <= k < 6 else str(k): v for k, v in sorted(self.statuses.items())},
            "functions_called": len(self.by_function),
            "functions_exported": len(total),
            "missing_exports": self.b.missing,
            "never_called": sorted(set(total) - set(self.by_function)),
            "steps_ok": self.steps_ok,
            "steps_discarded": self.steps_discarded,
            "sequences_reaching_step_mode": self.reached_step,
            "tau_checks": self.tau_checks,
            "instantiate_null": self.instantiate_null,
            "violations": self.violation_count,
            "first_violations": self.violations,
            "elapsed_s": round(elapsed, 3),
            "ms_per_sequence": round(1e3 * elapsed / max(n, 1), 4),
            "slowest_call_ms": round(1e3 * self.slowest[0], 3),
            "slowest_call": self.slowest[1][:200],
            "rss_kb_start": rss[0],
            "rss_kb_end": rss[1],
            "callback_errors": self.log.callback_errors[:5],
        }

    # -- Hooks of each FMI version -------------------------------------------------------------

    def instantiate(self, seq: Seq, first: bool) -> None:
        raise NotImplementedError

    def progress(self, seq: Seq, ptr: int, sh: Shadow) -> None:
        raise NotImplementedError

    def random_call(self, seq: Seq) -> None:
        fn = seq.rng.choices(self.calls_table, self.weights)[0][0]
        fn(seq)

    def free_instance(self, seq: Seq, tgt: Target) -> None:
        raise NotImplementedError

    def set_real(self, seq: Seq, tgt: Target, vr: int, value: float) -> None:
        raise NotImplementedError

    # -- FMU states ----------------------------------------------------------------------------

    def c_get_state(self, seq: Seq) -> None:
        tgt = self.target(seq)
        r = seq.rng.random()
        if r < 0.05:
            self.invoke(seq, self.state_fn["Get"], tgt, tgt.ptr, None)
            return
        slot = c_void_p(self.state_ptr(seq) if r < 0.3 else None)
        before = slot.value
        status = self.invoke(seq, self.state_fn["Get"], tgt, tgt.ptr, byref(slot))
        if status == fc.OK and tgt.ptr is not None and tgt.shadow is not None:
            if before is not None and slot.value != before:
                self.violation(seq, f"{self.state_fn['Get']} into an existing state changed the pointer")
            self.got_state(seq, tgt.ptr, slot.value, tgt.shadow.state)

    def set_state(self, seq: Seq, tgt: Target, s: int | None) -> None:
        status = self.invoke(seq, self.state_fn["Set"], tgt, tgt.ptr, s)
        if status == fc.OK and tgt.shadow is not None and s is not None:
            rec = seq.states.get(s)
            tgt.shadow.state = rec.lifecycle if rec is not None else None

    def c_set_state(self, seq: Seq) -> None:
        self.set_state(seq, self.target(seq), self.state_ptr(seq))

    def free_state(self, seq: Seq, tgt: Target, s: int | None) -> None:
        if seq.rng.random() < 0.05:
            self.invoke(seq, self.state_fn["Free"], tgt, tgt.ptr, None)
            return
        slot = c_void_p(s)
        status = self.invoke(seq, self.state_fn["Free"], tgt, tgt.ptr, byref(slot))
        if status == fc.OK and s is not None:
            if slot.value is not None:
                self.violation(seq, f"{self.state_fn['Free']} OK but did not set the pointer to NULL")
            self.freed_state(seq, s)

    def c_state_size(self, seq: Seq) -> None:
        tgt = self.target(seq)
        n = c_size_t(0)
        arg: Any = None if seq.rng.random() < 0.1 else byref(n)
        self.invoke(seq, self.state_fn["Size"], tgt, tgt.ptr, self.state_ptr(seq), arg)

    def c_serialize(self, seq: Seq) -> None:
        rng = seq.rng
        tgt = self.target(seq)
        s = self.state_ptr(seq)
        n = c_size_t(0)
        size = 0
        if tgt.shadow is not None and s is not None:
            mark = len(self.log.records)
            status = self.invoke(seq, self.state_fn["Size"], tgt, tgt.ptr, s, byref(n))
            if status == fc.OK:
                size = n.value
            elif fc.ILLEGAL in self.log.text(mark):
                return
        size = rng.choice((size, size, size, max(size - 1, 0), size + 64, 0, 10))
        buf: Any = None if rng.random() < 0.05 else (self.byte_type * max(size, 1))()
        status = self.invoke(seq, self.state_fn["Serialize"], tgt, tgt.ptr, s, buf, size)
        if status == fc.OK and buf is not None and s is not None:
            data = bytes(buf)[: n.value] if n.value else bytes(buf)[:size].rstrip(b"\0")
            rec = seq.states.get(s)
            seq.blobs.append((data, rec.lifecycle if rec is not None else None))
            if len(seq.blobs) > 6:
                seq.blobs.pop(0)

    def c_deserialize(self, seq: Seq) -> None:
        rng = seq.rng
        tgt = self.target(seq)
        data, lifecycle = self.blob(seq)
        slot = c_void_p(self.state_ptr(seq) if rng.random() < 0.3 else None)
        buf = (self.byte_type * max(len(data), 1)).from_buffer_copy(data.ljust(1, b"\0"))
        ptr_arg: Any = None if rng.random() < 0.05 else byref(slot)
        buf_arg: Any = None if rng.random() < 0.05 else buf
        status = self.invoke(seq, self.state_fn["Deserialize"], tgt, tgt.ptr, buf_arg, len(data), ptr_arg)
        if status == fc.OK and tgt.ptr is not None and tgt.shadow is not None and ptr_arg is not None:
            self.got_state(seq, tgt.ptr, slot.value, lifecycle)

    # -- Shared bookkeeping --------------------------------------------------------------------

    def born(self, seq: Seq, ptr: int, logger: bool) -> None:
        if ptr in seq.stale:
            seq.stale.remove(ptr)
        seq.live[ptr] = Shadow("Instantiated", logger)

    def died(self, seq: Seq, ptr: int) -> None:
        seq.live.pop(ptr, None)
        seq.stale.append(ptr)
        for s, rec in list(seq.states.items()):
            if rec.owner == ptr:
                del seq.states[s]
                seq.stale_states.append(s)

    def got_state(self, seq: Seq, owner: int, s: int | None, lifecycle: str | None) -> None:
        if s is None:
            return
        if s in seq.stale_states:
            seq.stale_states.remove(s)
        seq.states[s] = StateRec(owner, lifecycle)

    def freed_state(self, seq: Seq, s: int) -> None:
        seq.states.pop(s, None)
        seq.stale_states.append(s)

    def blob(self, seq: Seq) -> tuple[bytes, str | None]:
        rng = seq.rng
        r = rng.random()
        if seq.blobs and r < 0.45:
            return seq.blobs[rng.randrange(len(seq.blobs))]
        if seq.blobs and r < 0.85:
            data = bytearray(seq.blobs[rng.randrange(len(seq.blobs))][0])
            kind = rng.random()
            if kind < 0.3 and data:
                data = data[: rng.randrange(len(data))]
            elif kind < 0.5:
                data += bytes(rng.randrange(256) for _ in range(rng.randint(1, 8)))
            else:
                for _ in range(rng.randint(1, 4)):
                    if data:
                        data[rng.randrange(len(data))] = rng.randrange(256)
            return bytes(data), None
        return bytes(rng.randrange(256) for _ in range(rng.choice((0, 1, 16, 300)))), None


def _short(args: Sequence[Any]) -> str:
    parts = []
    for a in args:
        if isinstance(a, ctypes.Array):
            try:
                parts.append(repr(list(a)[:8]))
            except Exception:  # noqa: BLE001
                parts.append("<array>")
        elif isinstance(a, int) and a > 1 << 32:
            parts.append(hex(a))
        elif isinstance(a, float):
            parts.append(repr(a))
        elif a is None:
            parts.append("NULL")
        else:
            parts.append(type(a).__name__ if isinstance(a, ctypes._SimpleCData | ctypes.Structure) else repr(a)[:60])
    return "(" + ", ".join(parts) + ")"


# ------------------------------------------------------------------------------------------
# FMI 2.
# ------------------------------------------------------------------------------------------


class Fuzz2(Fuzzer):
    allowed = fc.FMI2_ALLOWED
    signatures = fc.FMI2_SIGNATURES

    def __init__(self, b: fc.Fmi2, seed: int, trace: bool = False) -> None:
        super().__init__(b, seed, trace)
        self.b2 = b
        self.null_logger = fc.Fmi2CallbackFunctions()
        self.calls_table = [
            (self.c_platform, 1),
            (self.c_debug_logging, 2),
            (self.c_instantiate, 2),
            (lambda s: self.free_instance(s, self.target(s)), 1.5),
            (self.c_setup, 3),
            (lambda s: self.lifecycle(s, "fmi2EnterInitializationMode"), 2.5),
            (lambda s: self.lifecycle(s, "fmi2ExitInitializationMode"), 1.5),
            (lambda s: self.lifecycle(s, "fmi2Terminate"), 2),
            (lambda s: self.lifecycle(s, "fmi2Reset"), 2),
            (self.c_get_real, 6),
            (self.c_get_int, 3),
            (self.c_get_bool, 2),
            (self.c_get_string, 2),
            (self.c_set_real, 8),
            (self.c_set_int, 4),
            (self.c_set_bool, 2),
            (self.c_set_string, 2),
            (self.c_get_state, 4),
            (self.c_set_state, 4),
            (lambda s: self.free_state(s, self.target(s), self.state_ptr(s)), 2),
            (self.c_state_size, 2),
            (self.c_serialize, 3),
            (self.c_deserialize, 4),
            (self.c_derivatives, 1.5),
            (self.c_do_step, 12),
            (lambda s: self.lifecycle(s, "fmi2CancelStep"), 1),
            (self.c_status, 3),
            (self.c_model_exchange, 2),
        ]
        self.weights = [w for _, w in self.calls_table]

    # -- Lifecycle -----------------------------------------------------------------------------

    def instantiate(self, seq: Seq, first: bool) -> None:
        rng = seq.rng
        b = self.b2
        kind = rng.choice(
            ("good",) * 14
            + (
                "guid",
                "guid-null",
                "type",
                "name",
                "name-null",
                "uri",
                "uri-null",
                "uri-missing",
                "functions-null",
                "no-logger",
                "logging-on",
            )
        )
        guid = b.info.token.encode()
        name: bytes | None = f"fuzz{seq.index}".encode()
        fmu_type = fc.FMI2_CO_SIMULATION
        uri: bytes | None = b.resource_uri.encode()
        cb: Any = byref(b.callbacks)
        logging_on = 0
        expect_null = True
        logger = True
        if kind == "guid":
            guid = rng.choice((b"{00000000-0000-0000-0000-000000000000}", b"", guid[:-1], b"\xff"))
        elif kind == "guid-null":
            guid = None  # type: ignore[assignment]
        elif kind == "type":
            fmu_type = rng.choice((fc.FMI2_MODEL_EXCHANGE, 2, -1))
        elif kind == "name":
            name = rng.choice((b"", b"\xff\xfe"))
        elif kind == "name-null":
            name = None
        elif kind == "uri":
            # Unusable: the built-in URDF is used (issue 9, item 10).
            uri, expect_null = (
                rng.choice((b"http://example.com/resources", b"not a uri", b"\xff", b"file://host/")),
                False,
            )
        elif kind == "uri-null":
            uri, expect_null = None, False
        elif kind == "uri-missing":
            uri, expect_null = b"file:///nonexistent/resources/", False
        elif kind == "functions-null":
            cb, logger = None, False
        elif kind == "no-logger":
            cb, logger, expect_null = byref(self.null_logger), False, False
        else:
            logging_on = int(kind == "logging-on")
            expect_null = False
        mark = len(self.log.records)
        seq.trace.append((f"fmi2Instantiate[{kind}]", ()))
        if self.trace:
            print(f"[{seq.index}] fmi2Instantiate[{kind}]", file=sys.stderr, flush=True)
        ptr = self.f["fmi2Instantiate"](name, fmu_type, guid, uri, cb, rng.randint(0, 1), logging_on)
        self.calls += 1
        self.by_function.setdefault("fmi2Instantiate", Counter())[0 if ptr else 3] += 1
        if ptr is None:
            self.instantiate_null += 1
            if not expect_null:
                self.violation(seq, f"fmi2Instantiate[{kind}] returned NULL: {self.log.text(mark)}")
            elif logger and not self.log.records[mark:]:
                self.violation(seq, f"fmi2Instantiate[{kind}] returned NULL without a log message")
            return
        if expect_null:
            self.violation(seq, f"fmi2Instantiate[{kind}] returned an instance")
        self.born(seq, ptr, logger)

    def c_instantiate(self, seq: Seq) -> None:
        if len(seq.live) < 3:
            self.instantiate(seq, first=False)

    def free_instance(self, seq: Seq, tgt: Target) -> None:
        mark = len(self.log.records)
        self.invoke(seq, "fmi2FreeInstance", tgt, tgt.ptr)
        refused = any(fc.ILLEGAL in r.message for r in self.log.records[mark:])
        if tgt.ptr is not None and tgt.shadow is not None and not refused:
            self.died(seq, tgt.ptr)

    def lifecycle(self, seq: Seq, name: str) -> None:
        tgt = self.target(seq)
        status = self.invoke(seq, name, tgt, tgt.ptr)
        sh = tgt.shadow
        if sh is None or status != fc.OK:
            return
        seq.inits += name == "fmi2ExitInitializationMode"
        sh.state = {
            "fmi2EnterInitializationMode": "InitializationMode",
            "fmi2ExitInitializationMode": "StepComplete",
            "fmi2Terminate": "Terminated",
            "fmi2Reset": "Instantiated",
        }.get(name, sh.state)

    def c_setup(self, seq: Seq) -> None:
        rng = seq.rng
        tgt = self.target(seq)
        start = rng.choice((0.0, 0.0, 0.0, 0.5, -1.0, NAN, INF, 1e300, 1e9))
        stop_defined = rng.randint(0, 1)
        stop = rng.choice((start + 0.01, start + 1.0, start + 0.002, start - 1.0, NAN, INF, -INF))
        self.invoke(
            seq,
            "fmi2SetupExperiment",
            tgt,
            tgt.ptr,
            rng.randint(0, 1),
            rng.choice((1e-6, NAN, -1.0)),
            start,
            stop_defined,
            stop,
        )

    def progress(self, seq: Seq, ptr: int, sh: Shadow) -> None:
        rng = seq.rng
        tgt = Target(ptr, sh)
        state = sh.state
        if seq.inits and state in ("Instantiated", "InitializationMode") and rng.random() < 0.6:
            self.random_call(seq)
        elif state == "Instantiated":
            if rng.random() < 0.3:
                self.invoke(seq, "fmi2SetupExperiment", tgt, ptr, 0, 0.0, 0.0, rng.randint(0, 1), 10.0)
            elif rng.random() < 0.2:
                self.set_valid(seq, tgt, rng.choice(self.params + self.inputs))
            else:
                if self.invoke(seq, "fmi2EnterInitializationMode", tgt, ptr) == fc.OK:
                    sh.state = "InitializationMode"
        elif state == "InitializationMode":
            if rng.random() < 0.2:
                self.set_valid(seq, tgt, rng.choice(self.inputs))
            elif self.invoke(seq, "fmi2ExitInitializationMode", tgt, ptr) == fc.OK:
                sh.state = "StepComplete"
                seq.inits += 1
        elif state == "StepComplete":
            r = rng.random()
            if r < 0.2:
                self.set_valid(seq, tgt, rng.choice(self.inputs))
            elif r < 0.25:
                self.set_bad_input(seq, tgt)
            else:
                self.step(seq, tgt, self.now(seq, tgt), rng.choice(CORRECT_STEPS[:4]))
        elif state == "StepFailed" and seq.states and rng.random() < 0.5:
            s = rng.choice(list(seq.states))
            self.set_state(seq, tgt, s)
        elif seq.inits and rng.random() < 0.75:
            self.random_call(seq)
        else:
            self._reset(seq, tgt)

    def _reset(self, seq: Seq, tgt: Target) -> None:
        if self.invoke(seq, "fmi2Reset", tgt, tgt.ptr) == fc.OK and tgt.shadow is not None:
            tgt.shadow.state = "Instantiated"

    def set_real(self, seq: Seq, tgt: Target, vr: int, value: float) -> None:
        self.invoke(seq, "fmi2SetReal", tgt, tgt.ptr, fc.vr_array([vr]), 1, fc.real_array([value]))

    def set_valid(self, seq: Seq, tgt: Target, vr: int) -> None:
        v = self.by_vr[vr]
        vrs = fc.vr_array([vr])
        if v.type_name == "Real":
            self.set_real(seq, tgt, vr, self.valid_real(vr))
        elif v.type_name == "Integer":
            self.invoke(seq, "fmi2SetInteger", tgt, tgt.ptr, vrs, 1, fc.int_array([self.valid_int(seq, vr)]))
        elif v.type_name == "Boolean":
            self.invoke(seq, "fmi2SetBoolean", tgt, tgt.ptr, vrs, 1, fc.int_array([seq.rng.randint(0, 1)]))

    # -- Values --------------------------------------------------------------------------------

    def now(self, seq: Seq, tgt: Target) -> float:
        sh = tgt.shadow
        if sh is None or sh.state not in fc.FMI2_ALLOWED["fmi2GetReal"]:
            return 0.0
        out = (c_double * 1)()
        if seq.rng.random() < 0.5 and sh.state in fc.FMI2_ALLOWED["fmi2GetRealStatus"]:
            t = c_double(0.0)
            if self.invoke(seq, "fmi2GetRealStatus", tgt, tgt.ptr, fc.FMI2_LAST_SUCCESSFUL_TIME, byref(t)) == fc.OK:
                return t.value
            return 0.0
        if self.invoke(seq, "fmi2GetReal", tgt, tgt.ptr, fc.vr_array([self.time_vr]), 1, out) == fc.OK:
            return out[0]
        return 0.0

    def arrays(self, seq: Seq, n: int, ctype: Any) -> tuple[Any, Any]:
        """A vr array and a value array for n values, each sometimes NULL."""
        rng = seq.rng
        vrs = None if rng.random() < 0.05 else fc.vr_array(self.vr_list(rng, self.pool(ctype), n))
        values = None if rng.random() < 0.05 else (ctype * n)()
        return vrs, values

    def pool(self, ctype: Any) -> list[int]:
        return {c_double: self.real_vrs, c_int: self.int_vrs, c_char_p: self.string_vrs}.get(ctype, self.bool_vrs)

    def c_get_real(self, seq: Seq) -> None:
        tgt = self.target(seq)
        n = self.length(seq.rng)
        if seq.rng.random() < 0.3:
            vrs: Any = fc.vr_array(self.b.tau_vrs)
            values: Any = (c_double * 7)()
            n = 7
        else:
            vrs, values = self.arrays(seq, n, c_double)
        status = self.invoke(seq, "fmi2GetReal", tgt, tgt.ptr, vrs, n, values)
        if status == fc.OK and vrs is not None and values is not None:
            self.check_tau(seq, list(vrs), list(values))

    def c_get_int(self, seq: Seq) -> None:
        tgt = self.target(seq)
        n = self.length(seq.rng)
        vrs, values = self.arrays(seq, n, c_int)
        self.invoke(seq, "fmi2GetInteger", tgt, tgt.ptr, vrs, n, values)

    def c_get_bool(self, seq: Seq) -> None:
        tgt = self.target(seq)
        n = self.length(seq.rng)
        vrs = None if seq.rng.random() < 0.05 else fc.vr_array(self.vr_list(seq.rng, self.bool_vrs, n))
        values = None if seq.rng.random() < 0.05 else (c_int * n)()
        self.invoke(seq, "fmi2GetBoolean", tgt, tgt.ptr, vrs, n, values)

    def c_get_string(self, seq: Seq) -> None:
        tgt = self.target(seq)
        n = self.length(seq.rng)
        vrs, values = self.arrays(seq, n, c_char_p)
        status = self.invoke(seq, "fmi2GetString", tgt, tgt.ptr, vrs, n, values)
        if status == fc.OK and values is not None:
            for v in values:
                if not isinstance(v, bytes):
                    self.violation(seq, f"fmi2GetString OK but returned {v!r}")

    def c_set_real(self, seq: Seq) -> None:
        rng = seq.rng
        tgt = self.target(seq)
        n = self.length(rng)
        pool = self.inputs if rng.random() < 0.6 else self.real_vrs
        vr_l = self.vr_list(rng, [v for v in pool if self.by_vr[v].type_name == self.real_type] or pool, n)
        vrs = None if rng.random() < 0.05 else fc.vr_array(vr_l)
        values = None if rng.random() < 0.05 else fc.real_array([self.real_for(rng, v) for v in vr_l])
        self.invoke(seq, "fmi2SetReal", tgt, tgt.ptr, vrs, n, values)

    def c_set_int(self, seq: Seq) -> None:
        rng = seq.rng
        tgt = self.target(seq)
        n = self.length(rng)
        vr_l = self.vr_list(rng, self.int_vrs, n)
        vrs = None if rng.random() < 0.05 else fc.vr_array(vr_l)
        values = None if rng.random() < 0.05 else fc.int_array([self.int_for(seq, v) for v in vr_l])
        self.invoke(seq, "fmi2SetInteger", tgt, tgt.ptr, vrs, n, values)

    def c_set_bool(self, seq: Seq) -> None:
        rng = seq.rng
        tgt = self.target(seq)
        n = self.length(rng)
        vrs = None if rng.random() < 0.05 else fc.vr_array(self.vr_list(rng, self.bool_vrs, n))
        values = None if rng.random() < 0.05 else fc.int_array([rng.choice((0, 1, 2, -1, 255)) for _ in range(n)])
        self.invoke(seq, "fmi2SetBoolean", tgt, tgt.ptr, vrs, n, values)

    def c_set_string(self, seq: Seq) -> None:
        rng = seq.rng
        tgt = self.target(seq)
        n = rng.choice((0, 1, 1, 1, 2))
        vrs = None if rng.random() < 0.05 else fc.vr_array(self.vr_list(rng, self.string_vrs, n))
        values = None if rng.random() < 0.05 else fc.string_array([rng.choice(self.strings) for _ in range(n)])
        self.invoke(seq, "fmi2SetString", tgt, tgt.ptr, vrs, n, values)

    def c_debug_logging(self, seq: Seq) -> None:
        rng = seq.rng
        tgt = self.target(seq)
        cats = rng.choice(([b"logEvents"], [b"logStatusError", b"logEvents"], [b"bogus"], [None], []))
        arr = None if rng.random() < 0.1 else fc.string_array(cats)
        self.invoke(seq, "fmi2SetDebugLogging", tgt, tgt.ptr, rng.randint(0, 1), len(cats), arr)

    def c_platform(self, seq: Seq) -> None:
        name = seq.rng.choice(("fmi2GetTypesPlatform", "fmi2GetVersion"))
        f = self.f[name]
        self.calls += 1
        self.by_function.setdefault(name, Counter())[0] += 1
        expected = b"default" if name == "fmi2GetTypesPlatform" else b"2.0"
        if f() != expected:
            self.violation(seq, f"{name} did not return {expected!r}")

    # -- Steps ---------------------------------------------------------------------------------

    def step(self, seq: Seq, tgt: Target, t: float, h: float) -> None:
        status = self.invoke(seq, "fmi2DoStep", tgt, tgt.ptr, t, h, seq.rng.randint(0, 1))
        sh = tgt.shadow
        if sh is None:
            return
        if status == fc.OK:
            sh.state = "StepComplete"
            self.steps_ok += 1
        elif status == fc.DISCARD:
            sh.state = "StepFailed"
            self.steps_discarded += 1
        if status in (fc.OK, fc.DISCARD):
            out = (c_double * 7)()
            if self.invoke(seq, "fmi2GetReal", tgt, tgt.ptr, fc.vr_array(self.b.tau_vrs), 7, out) == fc.OK:
                self.check_tau(seq, self.b.tau_vrs, list(out))

    def c_do_step(self, seq: Seq) -> None:
        rng = seq.rng
        tgt = self.target(seq)
        r = rng.random()
        t = self.now(seq, tgt)
        if r < 0.15:
            t = rng.choice((t + 0.5, t - 0.001, NAN, INF, -INF, t + 1e-12, 1e300))
        h = rng.choice(BAD_STEPS) if rng.random() < 0.2 else rng.choice(CORRECT_STEPS)
        self.step(seq, tgt, t, h)

    # -- The rest ------------------------------------------------------------------------------

    def c_derivatives(self, seq: Seq) -> None:
        rng = seq.rng
        tgt = self.target(seq)
        n = rng.choice((0, 1, 2))
        vrs = fc.vr_array(self.vr_list(rng, self.real_vrs, n))
        order = fc.int_array([rng.choice((1, 2, 0, -1)) for _ in range(n)])
        values = (c_double * max(n, 1))()
        which = rng.randrange(3)
        if which == 0:
            m = rng.choice((0, 1, 2))
            known = fc.vr_array(self.vr_list(rng, self.inputs, m))
            self.invoke(
                seq, "fmi2GetDirectionalDerivative", tgt, tgt.ptr, vrs, n, known, m, (c_double * max(m, 1))(), values
            )
        elif which == 1:
            self.invoke(seq, "fmi2SetRealInputDerivatives", tgt, tgt.ptr, vrs, n, order, values)
        else:
            self.invoke(seq, "fmi2GetRealOutputDerivatives", tgt, tgt.ptr, vrs, n, order, values)

    def c_status(self, seq: Seq) -> None:
        rng = seq.rng
        tgt = self.target(seq)
        kind = rng.choice((0, 1, 2, 3, -1, 99))
        which = rng.choice(("", "Real", "Integer", "Boolean", "String"))
        ctype: Any = {"": c_int, "Real": c_double, "Integer": c_int, "Boolean": c_int, "String": c_char_p}[which]
        value = ctype()
        arg: Any = None if rng.random() < 0.1 else byref(value)
        self.invoke(seq, f"fmi2Get{which}Status", tgt, tgt.ptr, kind, arg)

    def c_model_exchange(self, seq: Seq) -> None:
        rng = seq.rng
        tgt = self.target(seq)
        name = rng.choice(fc.FMI2_MODEL_EXCHANGE_FUNCTIONS)
        n = rng.choice((0, 1, 3))
        buf = None if rng.random() < 0.3 else (c_double * max(n, 1))()
        flag = c_int(0)
        args: tuple[Any, ...]
        if name in ("fmi2EnterEventMode", "fmi2EnterContinuousTimeMode"):
            args = ()
        elif name == "fmi2NewDiscreteStates":
            args = (None if rng.random() < 0.5 else byref(fc.Fmi2EventInfo()),)
        elif name == "fmi2CompletedIntegratorStep":
            args = (1, byref(flag), byref(c_int(0)))
        elif name == "fmi2SetTime":
            args = (rng.choice((0.0, NAN, 1.0)),)
        else:
            args = (buf, n if buf is not None else rng.choice((0, 2)))
        self.invoke(seq, name, tgt, tgt.ptr, *args)


# ------------------------------------------------------------------------------------------
# Entry point.
# ------------------------------------------------------------------------------------------


class Fuzz3(Fuzzer):
    allowed = fc.FMI3_ALLOWED
    signatures = fc.FMI3_SIGNATURES
    real_type = "Float64"
    int_type = "Int32"

    def __init__(self, b: fc.Fmi3, seed: int, trace: bool = False) -> None:
        super().__init__(b, seed, trace)
        self.b3 = b
        self.no_logger = fc.FMI3_LOG_MESSAGE()
        self.no_update = fc.FMI3_INTERMEDIATE_UPDATE()
        self.calls_table = [
            (self.c_version, 1),
            (self.c_debug_logging, 2),
            (self.c_instantiate, 2),
            (self.c_instantiate_other, 1),
            (lambda s: self.free_instance(s, self.target(s)), 1.5),
            (self.c_enter_init, 2.5),
            (lambda s: self.lifecycle(s, "fmi3ExitInitializationMode"), 1.5),
            (lambda s: self.lifecycle(s, "fmi3Terminate"), 2),
            (lambda s: self.lifecycle(s, "fmi3Reset"), 2),
            (lambda s: self.lifecycle(s, "fmi3EnterConfigurationMode"), 1.5),
            (lambda s: self.lifecycle(s, "fmi3ExitConfigurationMode"), 1.5),
            (self.c_get_real, 6),
            (self.c_get_typed, 5),
            (self.c_set_real, 8),
            (self.c_set_typed, 6),
            (self.c_binary_clock, 2),
            (self.c_dependencies, 2),
            (self.c_get_state, 4),
            (self.c_set_state, 4),
            (lambda s: self.free_state(s, self.target(s), self.state_ptr(s)), 2),
            (self.c_state_size, 2),
            (self.c_serialize, 3),
            (self.c_deserialize, 4),
            (self.c_derivatives, 1.5),
            (self.c_do_step, 12),
            (self.c_unsupported, 3),
        ]
        self.weights = [w for _, w in self.calls_table]

    # -- Lifecycle -----------------------------------------------------------------------------

    def instantiate(self, seq: Seq, first: bool) -> None:
        rng = seq.rng
        b = self.b3
        kind = rng.choice(
            ("good",) * 14
            + (
                "token",
                "token-null",
                "name",
                "name-null",
                "path-relative",
                "path-null",
                "path-missing",
                "event-mode",
                "no-logger",
                "logging-off",
                "early-return",
                "intermediate",
            )
        )
        token: bytes | None = b.info.token.encode()
        name: bytes | None = f"fuzz{seq.index}".encode()
        path: bytes | None = b.resource_path.encode()
        event_mode = early = False
        logging_on = True  # FMI 3 calls no logger with logging off: most instances keep it on
        required: Any = None
        n_required = 0
        logger: Any = b._log_message
        has_logger = True
        expect_null = kind in ("token", "token-null", "name", "name-null", "path-relative", "event-mode")
        if kind == "token":
            token = rng.choice((b"{00000000-0000-0000-0000-000000000000}", b"", token[:-1], b"\xff"))  # type: ignore[index]
        elif kind == "token-null":
            token = None
        elif kind == "name":
            name = rng.choice((b"", b"   ", b"\xff\xfe"))
        elif kind == "name-null":
            name = None
        elif kind == "path-relative":
            path = rng.choice((b"resources/", b"", b"file:///tmp/", b"\xff"))
        elif kind == "path-null":
            path = None
        elif kind == "path-missing":
            path = b"/nonexistent/resources/"
        elif kind == "event-mode":
            event_mode = True
        elif kind == "no-logger":
            logger, has_logger = self.no_logger, False
        elif kind == "logging-off":
            logging_on = False
        elif kind == "early-return":
            early = True
        elif kind == "intermediate":
            n_required = rng.choice((1, 3))
            required = fc.vr_array(self.vr_list(rng, self.real_vrs, n_required))
        mark = len(self.log.records)
        seq.trace.append((f"fmi3InstantiateCoSimulation[{kind}]", ()))
        if self.trace:
            print(f"[{seq.index}] fmi3InstantiateCoSimulation[{kind}]", file=sys.stderr, flush=True)
        env = b._env("fuzz")
        ptr = self.f["fmi3InstantiateCoSimulation"](
            name,
            token,
            path,
            rng.random() < 0.5,
            logging_on,
            event_mode,
            early,
            required,
            n_required,
            env,
            logger,
            self.no_update,
        )
        self.calls += 1
        self.by_function.setdefault("fmi3InstantiateCoSimulation", Counter())[0 if ptr else 3] += 1
        if ptr is None:
            self.instantiate_null += 1
            if not expect_null:
                self.violation(seq, f"fmi3InstantiateCoSimulation[{kind}] returned NULL: {self.log.text(mark)}")
            elif has_logger and not self.log.records[mark:]:
                self.violation(seq, f"fmi3InstantiateCoSimulation[{kind}] returned NULL without a log message")
            return
        if expect_null:
            self.violation(seq, f"fmi3InstantiateCoSimulation[{kind}] returned an instance")
        # With logging off an FMI 3 instance calls no logger (issue 9, item 9).
        self.born(seq, ptr, has_logger and logging_on)
        seq.live[ptr].callback = has_logger

    def c_instantiate(self, seq: Seq) -> None:
        if len(seq.live) < 3:
            self.instantiate(seq, first=False)

    def c_instantiate_other(self, seq: Seq) -> None:
        """The interfaces this FMU does not provide: always NULL, with the reason logged."""
        rng = seq.rng
        b = self.b3
        name = rng.choice(("fmi3InstantiateModelExchange", "fmi3InstantiateScheduledExecution"))
        logger = b._log_message if rng.random() < 0.8 else self.no_logger
        args: list[Any] = [b"x", b.info.token.encode(), b.resource_path.encode(), False, False, None, logger]
        if name.endswith("ScheduledExecution"):
            args += [None, None, None]
        mark = len(self.log.records)
        ptr = self.invoke(seq, name, None, *args)
        if ptr != fc.OK:  # invoke maps a NULL pointer result to OK
            self.violation(seq, f"{name} returned an instance")
        if logger is b._log_message and not self.log.records[mark:]:
            self.violation(seq, f"{name} returned NULL without a log message")

    def free_instance(self, seq: Seq, tgt: Target) -> None:
        mark = len(self.log.records)
        self.invoke(seq, "fmi3FreeInstance", tgt, tgt.ptr)
        refused = any(fc.ILLEGAL in r.message for r in self.log.records[mark:])
        if tgt.ptr is not None and tgt.shadow is not None and not refused:
            self.died(seq, tgt.ptr)

    def lifecycle(self, seq: Seq, name: str) -> None:
        self.lifecycle_on(seq, self.target(seq), name)

    def lifecycle_on(self, seq: Seq, tgt: Target, name: str) -> int:
        sh = tgt.shadow
        before = sh.state if sh is not None else None
        status = self.invoke(seq, name, tgt, tgt.ptr)
        if sh is None or status != fc.OK:
            return status
        seq.inits += name == "fmi3ExitInitializationMode"
        if name == "fmi3EnterConfigurationMode":
            sh.state = "ConfigurationMode" if before == "Instantiated" else "ReconfigurationMode"
        elif name == "fmi3ExitConfigurationMode":
            sh.state = "Instantiated" if before == "ConfigurationMode" else "StepComplete"
        else:
            sh.state = {
                "fmi3ExitInitializationMode": "StepComplete",
                "fmi3Terminate": "Terminated",
                "fmi3Reset": "Instantiated",
            }.get(name, sh.state)
        return status

    def enter_init(self, seq: Seq, tgt: Target, start: float, stop_defined: bool, stop: float) -> None:
        rng = seq.rng
        status = self.invoke(
            seq,
            "fmi3EnterInitializationMode",
            tgt,
            tgt.ptr,
            rng.random() < 0.5,
            rng.choice((1e-6, NAN, -1.0)),
            start,
            stop_defined,
            stop,
        )
        if status == fc.OK and tgt.shadow is not None:
            tgt.shadow.state = "InitializationMode"

    def c_enter_init(self, seq: Seq) -> None:
        rng = seq.rng
        start = rng.choice((0.0, 0.0, 0.0, 0.5, -1.0, NAN, INF, 1e300, 1e9))
        stop = rng.choice((start + 0.01, start + 1.0, start + 0.002, start - 1.0, NAN, INF, -INF))
        self.enter_init(seq, self.target(seq), start, rng.random() < 0.5, stop)

    def progress(self, seq: Seq, ptr: int, sh: Shadow) -> None:
        rng = seq.rng
        tgt = Target(ptr, sh)
        state = sh.state
        if seq.inits and state in ("Instantiated", "InitializationMode") and rng.random() < 0.6:
            self.random_call(seq)
        elif state == "Instantiated":
            if rng.random() < 0.2:
                self.set_valid(seq, tgt, rng.choice(self.params + self.inputs))
            else:
                self.enter_init(seq, tgt, 0.0, rng.random() < 0.5, 10.0)
        elif state == "InitializationMode":
            if rng.random() < 0.2:
                self.set_valid(seq, tgt, rng.choice(self.inputs))
            else:
                self.lifecycle_on(seq, tgt, "fmi3ExitInitializationMode")
        elif state == "StepComplete":
            r = rng.random()
            if r < 0.2:
                self.set_valid(seq, tgt, rng.choice(self.inputs))
            elif r < 0.25:
                self.set_bad_input(seq, tgt)
            else:
                self.step(seq, tgt, self.now(seq, tgt), rng.choice(CORRECT_STEPS[:4]))
        elif state in ("ConfigurationMode", "ReconfigurationMode"):
            self.lifecycle_on(seq, tgt, "fmi3ExitConfigurationMode")
        elif seq.inits and rng.random() < 0.75:
            self.random_call(seq)
        else:
            self.lifecycle_on(seq, tgt, "fmi3Reset")

    def set_real(self, seq: Seq, tgt: Target, vr: int, value: float) -> None:
        self.invoke(seq, "fmi3SetFloat64", tgt, tgt.ptr, fc.vr_array([vr]), 1, fc.real_array([value]), 1)

    def set_valid(self, seq: Seq, tgt: Target, vr: int) -> None:
        v = self.by_vr[vr]
        vrs = fc.vr_array([vr])
        if v.type_name == "Float64":
            self.set_real(seq, tgt, vr, self.valid_real(vr))
        elif v.type_name == "Int32":
            value = self.valid_int(seq, vr)
            self.invoke(seq, "fmi3SetInt32", tgt, tgt.ptr, vrs, 1, (ctypes.c_int32 * 1)(value), 1)
        elif v.type_name == "Boolean":
            self.invoke(seq, "fmi3SetBoolean", tgt, tgt.ptr, vrs, 1, fc.bool_array([seq.rng.random() < 0.5]), 1)

    # -- Values --------------------------------------------------------------------------------

    def now(self, seq: Seq, tgt: Target) -> float:
        sh = tgt.shadow
        if sh is None or sh.state not in fc.FMI3_ALLOWED["fmi3GetFloat64"]:
            return 0.0
        out = (c_double * 1)()
        if self.invoke(seq, "fmi3GetFloat64", tgt, tgt.ptr, fc.vr_array([self.time_vr]), 1, out, 1) == fc.OK:
            return out[0]
        return 0.0

    def n_values(self, rng: random.Random, n: int) -> int:
        return n if rng.random() < 0.9 else rng.choice((n + 1, max(n - 1, 0), 0))

    def c_get_real(self, seq: Seq) -> None:
        rng = seq.rng
        tgt = self.target(seq)
        if rng.random() < 0.3:
            vr_l = list(self.b.tau_vrs)
        else:
            vr_l = self.vr_list(rng, self.real_vrs, self.length(rng))
        n = len(vr_l)
        m = self.n_values(rng, n)
        vrs = None if rng.random() < 0.05 else fc.vr_array(vr_l)
        values = None if rng.random() < 0.05 else (c_double * max(n, m, 1))()
        status = self.invoke(seq, "fmi3GetFloat64", tgt, tgt.ptr, vrs, n, values, m)
        if status == fc.OK and vrs is not None and values is not None:
            self.check_tau(seq, vr_l, list(values)[:n])

    def typed_vrs(self, seq: Seq, type_name: str) -> list[int]:
        pool = {
            "Float64": self.real_vrs,
            "Int32": self.int_vrs,
            "Boolean": self.bool_vrs,
            "String": self.string_vrs,
        }.get(type_name, self.real_vrs + self.int_vrs)
        return self.vr_list(seq.rng, pool, self.length(seq.rng))

    def c_get_typed(self, seq: Seq) -> None:
        rng = seq.rng
        tgt = self.target(seq)
        t = rng.choice(("Int32", "Int32", "Boolean", "Boolean", "String", "String", *fc.FMI3_VALUE_TYPES))
        vr_l = self.typed_vrs(seq, t)
        n = len(vr_l)
        m = self.n_values(rng, n)
        vrs = None if rng.random() < 0.05 else fc.vr_array(vr_l)
        values = None if rng.random() < 0.05 else (fc.FMI3_VALUE_TYPES[t] * max(n, m, 1))()
        status = self.invoke(seq, f"fmi3Get{t}", tgt, tgt.ptr, vrs, n, values, m)
        if status == fc.OK and t == "String" and values is not None:
            for v in list(values)[:n]:
                if not isinstance(v, bytes):
                    self.violation(seq, f"fmi3GetString OK but returned {v!r}")

    def c_set_real(self, seq: Seq) -> None:
        rng = seq.rng
        tgt = self.target(seq)
        pool = [v for v in self.inputs if self.by_vr[v].type_name == "Float64"] if rng.random() < 0.6 else self.real_vrs
        vr_l = self.vr_list(rng, pool, self.length(rng))
        n = len(vr_l)
        m = self.n_values(rng, n)
        vrs = None if rng.random() < 0.05 else fc.vr_array(vr_l)
        vals = [self.real_for(rng, v) for v in vr_l] + [0.0] * max(m - n, 0)
        values = None if rng.random() < 0.05 else fc.real_array(vals or [0.0])
        self.invoke(seq, "fmi3SetFloat64", tgt, tgt.ptr, vrs, n, values, m)

    def c_set_typed(self, seq: Seq) -> None:
        rng = seq.rng
        tgt = self.target(seq)
        t = rng.choice(("Int32", "Int32", "Int32", "Boolean", "Boolean", "String", "String", *fc.FMI3_VALUE_TYPES))
        vr_l = self.typed_vrs(seq, t)
        n = len(vr_l)
        m = self.n_values(rng, n)
        size = max(n, m, 1)
        values: Any
        if t == "Int32":
            values = (ctypes.c_int32 * size)(*([self.int_for(seq, v) for v in vr_l] + [0] * (size - n)))
        elif t == "Boolean":
            # The FMU reads fmi3Boolean values as bytes, so any byte is a value it must survive.
            raw = (c_uint8 * size)(*[rng.choice((0, 1, 1, 2, 255)) for _ in range(size)])
            values = ctypes.cast(raw, POINTER(c_bool))
            seq.trace.append(("(bool bytes)", (raw,)))
        elif t == "String":
            values = fc.string_array([rng.choice(self.strings) for _ in range(size)])
        else:
            values = (fc.FMI3_VALUE_TYPES[t] * size)()
        if rng.random() < 0.05:
            values = None
        vrs = None if rng.random() < 0.05 else fc.vr_array(vr_l)
        self.invoke(seq, f"fmi3Set{t}", tgt, tgt.ptr, vrs, n, values, m)

    def c_binary_clock(self, seq: Seq) -> None:
        rng = seq.rng
        tgt = self.target(seq)
        vr_l = self.vr_list(rng, self.real_vrs, rng.choice((0, 1, 2)))
        n = len(vr_l)
        vrs = fc.vr_array(vr_l)
        which = rng.randrange(4)
        if which == 0:
            self.invoke(
                seq, "fmi3GetBinary", tgt, tgt.ptr, vrs, n, (c_size_t * max(n, 1))(), (fc.FMI3_BINARY * max(n, 1))(), n
            )
        elif which == 1:
            data = (c_uint8 * 4)(1, 2, 3, 4)
            ptrs = (fc.FMI3_BINARY * max(n, 1))(*[ctypes.cast(data, fc.FMI3_BINARY)] * max(n, 1))
            self.invoke(seq, "fmi3SetBinary", tgt, tgt.ptr, vrs, n, (c_size_t * max(n, 1))(*[4] * max(n, 1)), ptrs, n)
        elif which == 2:
            self.invoke(seq, "fmi3GetClock", tgt, tgt.ptr, vrs, n, (c_bool * max(n, 1))())
        else:
            self.invoke(seq, "fmi3SetClock", tgt, tgt.ptr, vrs, n, (c_bool * max(n, 1))())

    def c_dependencies(self, seq: Seq) -> None:
        rng = seq.rng
        tgt = self.target(seq)
        vr = self.vr_list(rng, self.real_vrs, 1)[0]
        if rng.random() < 0.5:
            n = c_size_t(99)
            arg: Any = None if rng.random() < 0.1 else byref(n)
            status = self.invoke(seq, "fmi3GetNumberOfVariableDependencies", tgt, tgt.ptr, vr, arg)
            if status == fc.OK and arg is not None and n.value != 0:
                self.violation(seq, f"output {vr} has {n.value} dependencies, the model description says none")
        else:
            k = rng.choice((0, 0, 1, 3))
            self.invoke(
                seq,
                "fmi3GetVariableDependencies",
                tgt,
                tgt.ptr,
                vr,
                (c_size_t * max(k, 1))(),
                (c_uint * max(k, 1))(),
                (c_size_t * max(k, 1))(),
                (c_int * max(k, 1))(),
                k,
            )

    def c_debug_logging(self, seq: Seq) -> None:
        rng = seq.rng
        tgt = self.target(seq)
        cats = rng.choice(([b"logEvents"], [b"logStatusError", b"logEvents"], [b"bogus"], [None], []))
        arr = None if rng.random() < 0.1 else fc.string_array(cats)
        on = rng.random() < 0.5
        status = self.invoke(seq, "fmi3SetDebugLogging", tgt, tgt.ptr, on, len(cats), arr)
        if status == fc.OK and tgt.shadow is not None:
            tgt.shadow.logger = tgt.shadow.callback and on

    def c_version(self, seq: Seq) -> None:
        self.calls += 1
        self.by_function.setdefault("fmi3GetVersion", Counter())[0] += 1
        if self.f["fmi3GetVersion"]() != b"3.0":
            self.violation(seq, "fmi3GetVersion did not return 3.0")

    # -- Steps ---------------------------------------------------------------------------------

    def step(self, seq: Seq, tgt: Target, t: float, h: float) -> None:
        rng = seq.rng
        flags = [c_bool(True), c_bool(True), c_bool(True)]
        last = c_double(NAN)
        ptrs: list[Any] = [None if rng.random() < 0.03 else byref(f) for f in flags]
        last_arg: Any = None if rng.random() < 0.03 else byref(last)
        status = self.invoke(seq, "fmi3DoStep", tgt, tgt.ptr, t, h, rng.random() < 0.5, *ptrs, last_arg)
        sh = tgt.shadow
        if sh is None:
            return
        if status in (fc.OK, fc.DISCARD):
            if any(f.value for f in flags):
                self.violation(seq, f"fmi3DoStep {fc.STATUS_NAMES[status]}: a flag is true {[f.value for f in flags]}")
            expected = t + h if status == fc.OK else t
            if not abs(last.value - expected) <= 1e-9 * max(1.0, abs(expected)):
                self.violation(
                    seq, f"fmi3DoStep {fc.STATUS_NAMES[status]}: lastSuccessfulTime {last.value}, expected {expected}"
                )
        if status == fc.OK:
            self.steps_ok += 1
        elif status == fc.DISCARD:
            self.steps_discarded += 1
        if status in (fc.OK, fc.DISCARD):
            out = (c_double * 7)()
            if self.invoke(seq, "fmi3GetFloat64", tgt, tgt.ptr, fc.vr_array(self.b.tau_vrs), 7, out, 7) == fc.OK:
                self.check_tau(seq, self.b.tau_vrs, list(out))

    def c_do_step(self, seq: Seq) -> None:
        rng = seq.rng
        tgt = self.target(seq)
        t = self.now(seq, tgt)
        if rng.random() < 0.15:
            t = rng.choice((t + 0.5, t - 0.001, NAN, INF, -INF, t + 1e-12, 1e300))
        h = rng.choice(BAD_STEPS) if rng.random() < 0.2 else rng.choice(CORRECT_STEPS)
        self.step(seq, tgt, t, h)

    # -- The rest ------------------------------------------------------------------------------

    def c_derivatives(self, seq: Seq) -> None:
        rng = seq.rng
        tgt = self.target(seq)
        n = rng.choice((0, 1, 2))
        vrs = fc.vr_array(self.vr_list(rng, self.real_vrs, n))
        values = (c_double * max(n, 1))()
        which = rng.randrange(3)
        if which < 2:
            m = rng.choice((0, 1, 2))
            known = fc.vr_array(self.vr_list(rng, self.inputs, m))
            name = ("fmi3GetDirectionalDerivative", "fmi3GetAdjointDerivative")[which]
            self.invoke(seq, name, tgt, tgt.ptr, vrs, n, known, m, (c_double * max(m, 1))(), m, values, n)
        else:
            orders = (ctypes.c_int32 * max(n, 1))(*[rng.choice((1, 2, 0, -1)) for _ in range(max(n, 1))])
            self.invoke(seq, "fmi3GetOutputDerivatives", tgt, tgt.ptr, vrs, n, orders, values, n)

    def c_unsupported(self, seq: Seq) -> None:
        rng = seq.rng
        tgt = self.target(seq)
        name = rng.choice(fc.FMI3_UNSUPPORTED_FUNCTIONS)
        argtypes = self.signatures[name][1][1:]
        args: list[Any] = []
        for t in argtypes:
            if t is c_double:
                args.append(rng.choice((0.0, NAN, 1.0)))
            elif t is c_bool:
                args.append(rng.random() < 0.5)
            elif t is c_size_t:
                args.append(rng.choice((0, 1, 2)))
            elif t is c_uint:
                args.append(rng.randrange(self.count + 2))
            elif rng.random() < 0.3:
                args.append(None)
            else:
                # A pointer argument: a zeroed buffer this driver owns, large enough for 2 values.
                args.append(ctypes.cast((c_uint8 * 64)(), t))
        self.invoke(seq, name, tgt, tgt.ptr, *args)


def make_fuzzer(b: fc.Fmi2 | fc.Fmi3, seed: int, trace: bool) -> Fuzzer:
    if isinstance(b, fc.Fmi2):
        return Fuzz2(b, seed, trace)
    return Fuzz3(b, seed, trace)


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--fmi", type=int, choices=(2, 3), required=True)
    p.add_argument("--sequences", type=int, default=1000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--first", type=int, default=0, help="index of the first sequence")
    p.add_argument("--fmu", type=Path, help="the FMU (default: target/fmu/...)")
    p.add_argument("--progress", type=Path, help="keep the running sequence's index in this file")
    p.add_argument("--replay", type=int, help="run only this sequence, printing every call")
    p.add_argument("--trace", action="store_true", help="print every call before it is made")
    a = p.parse_args(argv)
    faulthandler.enable()
    fmu = a.fmu or DEFAULT_FMU[a.fmi]
    if not fmu.is_file():
        print(json.dumps({"error": f"{fmu} not found"}))
        return 2
    first, n, trace = a.first, a.sequences, a.trace
    if a.replay is not None:
        first, n, trace = a.replay, 1, True
    with tempfile.TemporaryDirectory(prefix="fmu-fuzz-") as tmp:
        b = fc.open_fmu(fmu, Path(tmp))
        if b.fmi_version != a.fmi:
            print(json.dumps({"error": f"{fmu} is FMI {b.fmi_version}, not {a.fmi}"}))
            return 2
        fuzzer = make_fuzzer(b, a.seed, trace)
        progress = os.open(a.progress, os.O_WRONLY | os.O_CREAT | os.O_TRUNC) if a.progress else None
        rss0 = current_rss_kb()
        t0 = time.perf_counter()
        try:
            fuzzer.run(first, n, progress)
        finally:
            if progress is not None:
                os.close(progress)
        elapsed = time.perf_counter() - t0
        summary = fuzzer.summary(first, n, elapsed, (rss0, current_rss_kb()))
        summary["max_rss_kb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    for v in fuzzer.violations:
        print(f"VIOLATION seed={v['seed']} sequence={v['sequence']}: {v['what']}", file=sys.stderr)
        for line in v["trace"]:
            print(f"    {line}", file=sys.stderr)
    print(json.dumps(summary), flush=True)
    return 1 if fuzzer.violation_count else 0


if __name__ == "__main__":
    sys.exit(main())
