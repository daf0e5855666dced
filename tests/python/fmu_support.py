"""Typed helpers shared by the FMU tests (test_fmu_fmpy.py, test_fmu_mujoco.py, test_fmu_misuse.py).

The API below is stable; other test modules import it:

- ``FMI_VERSIONS``: ``(2, 3)``, the parametrization of every FMU test (with ``conftest.fmu_path``).
- ``URDF``: ``models/panda.urdf``; ``effort_limits(urdf)``: its seven joint effort limits [N·m].
- ``Description`` / ``read_description(path)``: the model description with name → value reference
  maps and typed start values (``Variable.kind`` is ``"real" | "integer" | "boolean" | "string"`` for
  both FMI 2 and FMI 3 type names).
- ``extracted(path)``: a context manager that unzips an FMU into a temporary directory and removes it.
- ``Slave``: an fmpy ``FMU2Slave`` / ``FMU3Slave`` behind one FMI-version-independent interface
  (``initialize``, ``set``, ``get``, ``do_step`` returning the status instead of raising, FMU states,
  ``output_bits``) whose logger records every message in ``Slave.log``; ``open_slave(unzipdir)`` is a
  context manager that frees it. ``Slave.fmu`` is the raw fmpy object for ctypes-level calls.
- ``call_status(f, *args)``: the FMI status of an fmpy call (fmpy raises ``FMICallException`` on any
  status worse than Warning).
- Names: ``Q``, ``DQ``, ``TAU``, ``IMPACT_POSITION``, ``IMPACT_NORMAL``, ``TOOL_POSITION``,
  ``NOT_REPRODUCIBLE``; status codes ``OK`` .. ``FATAL``; phase codes ``HOLD`` .. ``RETREAT`` and
  ``PHASE_TRANSITIONS``.
- Controller helpers: ``ready_inputs(d)``, ``impact_inputs(position, normal, force)``,
  ``check_torque(tau, limits, where)``, ``phase_runs(phases)``, ``check_phase_transitions(runs)``.

FMI 2 loggers are variadic (printf), which ctypes cannot receive; fmpy formats the message in a
native proxy (``fmpy.logging.addLoggerProxy``) that forwards to ONE process-wide Python callback. This
module installs a long-lived dispatcher as that callback whenever it instantiates an FMI 2 FMU (and on
``install_fmi2_logger()``) and routes each message by instance name to its ``Slave``, so several
instances can live at once. Code that registers its own proxy target must keep it alive for as long
as any FMI 2 instance may log, or call ``install_fmi2_logger()`` afterwards.
"""

from __future__ import annotations

import ctypes
import itertools
import struct
import tempfile
import xml.etree.ElementTree as ET
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import fmpy
import numpy as np
import numpy.typing as npt
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
)
from fmpy.fmi3 import FMU3Slave

from conftest import ROOT

FMI_VERSIONS: tuple[int, ...] = (2, 3)
URDF: Path = ROOT / "models" / "panda.urdf"

Q: tuple[str, ...] = tuple(f"q[{i}]" for i in range(1, 8))
DQ: tuple[str, ...] = tuple(f"dq[{i}]" for i in range(1, 8))
TAU: tuple[str, ...] = tuple(f"tau[{i}]" for i in range(1, 8))
IMPACT_POSITION: tuple[str, ...] = tuple(f"impact.position[{i}]" for i in range(1, 4))
IMPACT_NORMAL: tuple[str, ...] = tuple(f"impact.normal[{i}]" for i in range(1, 4))
TOOL_POSITION: tuple[str, ...] = tuple(f"tool.position[{i}]" for i in range(1, 4))
# Outputs that no FMU state determines (wall-clock diagnostics): excluded from bit comparisons.
NOT_REPRODUCIBLE: tuple[str, ...] = ("compute_time",)

# Planner phase codes (the `phase` output) and the transitions the planner may make (plan/sequence.rs).
HOLD, TO_PRE_IMPACT, DWELL, APPROACH, PRESS, RETREAT = range(6)
PHASE_TRANSITIONS: frozenset[tuple[int, int]] = frozenset(
    {
        (HOLD, TO_PRE_IMPACT),
        (TO_PRE_IMPACT, DWELL),
        (TO_PRE_IMPACT, APPROACH),
        (TO_PRE_IMPACT, HOLD),
        (DWELL, APPROACH),
        (APPROACH, PRESS),
        (APPROACH, RETREAT),
        (PRESS, RETREAT),
        (RETREAT, DWELL),
        (RETREAT, APPROACH),
        (RETREAT, HOLD),
    }
)

# Status codes, equal in FMI 2 and FMI 3.
OK, WARNING, DISCARD, ERROR, FATAL = 0, 1, 2, 3, 4
STATUS_NAMES: tuple[str, ...] = ("OK", "Warning", "Discard", "Error", "Fatal", "Pending")

Kind = Literal["real", "integer", "boolean", "string"]
Value = float | int | bool | str

_KINDS: dict[str, Kind] = {
    "Real": "real",
    "Float64": "real",
    "Integer": "integer",
    "Int32": "integer",
    "Boolean": "boolean",
    "String": "string",
}


def effort_limits(urdf: Path = URDF) -> npt.NDArray[np.float64]:
    """The effort limits of the actuated (revolute or prismatic) joints of `urdf`, in file order [N·m]."""
    limits: list[float] = []
    for joint in ET.parse(urdf).getroot().iter("joint"):
        if joint.get("type") in ("revolute", "prismatic", "continuous"):
            limit = joint.find("limit")
            if limit is None or limit.get("effort") is None:
                raise AssertionError(f"{urdf}: joint {joint.get('name')} has no effort limit")
            limits.append(float(limit.get("effort", "nan")))
    return np.array(limits)


@dataclass(frozen=True)
class Variable:
    """One model variable: its name, value reference, FMI-version-independent kind, and attributes."""

    name: str
    vr: int
    kind: Kind
    causality: str
    variability: str
    start: Value | None


def _parse_start(kind: Kind, text: str | None) -> Value | None:
    if text is None:
        return None
    if kind == "real":
        return float(text)
    if kind == "integer":
        return int(text)
    if kind == "boolean":
        return text.strip().lower() in ("true", "1")
    return text


@dataclass(frozen=True)
class Description:
    """The parts of a modelDescription.xml the tests use, from `fmpy.read_model_description`."""

    fmi_version: int
    guid: str
    model_identifier: str
    variables: dict[str, Variable]
    raw: Any = field(repr=False)

    def vr(self, name: str) -> int:
        """The value reference of `name` (KeyError naming the variable if there is none)."""
        return self.variables[name].vr

    def vrs(self, names: Sequence[str]) -> list[int]:
        """The value references of `names`, in order."""
        return [self.vr(n) for n in names]

    def names(self, causality: str) -> list[str]:
        """The names of every variable of `causality` (e.g. "output"), in value-reference order."""
        found = [v for v in self.variables.values() if v.causality == causality]
        return [v.name for v in sorted(found, key=lambda v: v.vr)]

    def start(self, name: str) -> Value:
        """The start value of `name` (AssertionError if it has none)."""
        s = self.variables[name].start
        if s is None:
            raise AssertionError(f"{name} has no start value")
        return s

    def start_reals(self, names: Sequence[str]) -> npt.NDArray[np.float64]:
        """The start values of the Real variables `names` as an array."""
        return np.array([float(self.start(n)) for n in names])


def read_description(path: Path) -> Description:
    """Reads the model description of the FMU (file or extracted directory) at `path`."""
    md = fmpy.read_model_description(str(path))
    version = 3 if md.fmiVersion.startswith("3") else 2
    variables: dict[str, Variable] = {}
    for v in md.modelVariables:
        kind = _KINDS.get(v.type)
        if kind is None:
            raise AssertionError(f"{v.name}: unexpected variable type {v.type}")
        variables[v.name] = Variable(
            name=v.name,
            vr=int(v.valueReference),
            kind=kind,
            causality=str(v.causality),
            variability=str(v.variability),
            start=_parse_start(kind, v.start),
        )
    if md.coSimulation is None:
        raise AssertionError(f"{path} is not a Co-Simulation FMU")
    return Description(
        fmi_version=version,
        guid=str(md.guid),
        model_identifier=str(md.coSimulation.modelIdentifier),
        variables=variables,
        raw=md,
    )


@contextmanager
def extracted(path: Path) -> Iterator[Path]:
    """Unzips the FMU at `path` into a temporary directory, yields it, and removes it afterwards."""
    with tempfile.TemporaryDirectory(prefix="preimpact-fmu-") as tmp:
        fmpy.extract(str(path), unzipdir=tmp)
        yield Path(tmp)


@dataclass(frozen=True)
class LogRecord:
    """One message the FMU logged."""

    status: int
    category: str
    message: str

    def __str__(self) -> str:
        label = STATUS_NAMES[self.status] if 0 <= self.status < len(STATUS_NAMES) else str(self.status)
        return f"[{label}] {self.category}: {self.message}"


def _text(b: bytes | None) -> str:
    return "" if b is None else b.decode("utf-8", errors="replace")


# FMI 2: instance name -> that instance's log. Messages of instances this module did not create
# (e.g. fmpy.simulate_fmu's, named after the model identifier) are kept under their name too.
_FMI2_LOGS: dict[str, list[LogRecord]] = {}


def _fmi2_dispatch(
    env: Any, instance_name: bytes | None, status: int, category: bytes | None, message: bytes | None
) -> None:
    _FMI2_LOGS.setdefault(_text(instance_name), []).append(LogRecord(int(status), _text(category), _text(message)))


# Module-level so that the native proxy's target lives as long as the process.
_FMI2_LOGGER = fmi2CallbackLoggerTYPE(_fmi2_dispatch)
_FMI2_CALLBACKS: Any = None  # the struct of the last install_fmi2_logger()


def _fmi2_callbacks() -> Any:
    """A fresh callbacks struct whose logger is the native proxy forwarding to the dispatcher."""
    from fmpy import calloc, free
    from fmpy.logging import addLoggerProxy

    cb = fmi2CallbackFunctions()
    cb.logger = _FMI2_LOGGER
    cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    addLoggerProxy(ctypes.byref(cb))
    return cb


def install_fmi2_logger() -> None:
    """Points fmpy's process-wide FMI 2 logger proxy at this module's dispatcher again."""
    global _FMI2_CALLBACKS
    _FMI2_CALLBACKS = _fmi2_callbacks()


def fmi2_log(instance_name: str) -> list[LogRecord]:
    """The FMI 2 messages logged under `instance_name` so far (also for instances made elsewhere)."""
    return _FMI2_LOGS.setdefault(instance_name, [])


_instance_numbers = itertools.count(1)


def call_status(f: Callable[..., Any], *args: Any) -> int:
    """Calls an fmpy function and returns the FMI status: OK unless fmpy raised FMICallException."""
    try:
        f(*args)
    except FMICallException as e:
        return int(e.status)
    return OK


def float_bits(x: float) -> int:
    """The IEEE 754 bit pattern of `x` as an unsigned 64-bit integer."""
    bits: int = struct.unpack("<Q", struct.pack("<d", x))[0]
    return bits


class Slave:
    """One Co-Simulation instance of an extracted FMU through fmpy, for FMI 2 and FMI 3 alike.

    `log` holds every message the instance logged (FMI 2 and FMI 3). `fmu` is the raw
    `FMU2Slave`/`FMU3Slave` for calls this class does not wrap. Call `free()` (or use `open_slave`).
    """

    def __init__(
        self,
        unzipdir: Path,
        description: Description | None = None,
        instance_name: str | None = None,
        logging_on: bool | None = None,
    ) -> None:
        # None: FMI 2 with logging off (errors are still logged), FMI 3 with logging on (with it
        # off an FMI 3 FMU calls no logger, and the tests read the messages).
        self.unzipdir = unzipdir
        self.description = description if description is not None else read_description(unzipdir)
        d = self.description
        self.version = d.fmi_version
        self.instance_name = instance_name or f"preimpact-test-{next(_instance_numbers)}"
        self.freed = False
        kwargs: dict[str, Any] = {
            "guid": d.guid,
            "unzipDirectory": str(unzipdir),
            "modelIdentifier": d.model_identifier,
            "instanceName": self.instance_name,
        }
        if self.version == 2:
            self.log: list[LogRecord] = fmi2_log(self.instance_name)
            self.log.clear()
            self.fmu: Any = FMU2Slave(**kwargs)
            self._callbacks = _fmi2_callbacks()
            self.fmu.instantiate(callbacks=self._callbacks, loggingOn=bool(logging_on))
        else:
            self.log = []
            log = self.log

            def log_message(env: Any, status: int, category: bytes | None, message: bytes | None) -> None:
                log.append(LogRecord(int(status), _text(category), _text(message)))

            self.fmu = FMU3Slave(**kwargs)
            self.fmu.instantiate(loggingOn=logging_on is not False, logMessage=log_message)

    # -- lifecycle ------------------------------------------------------------------------------

    def enter_initialization(self, start_time: float = 0.0, stop_time: float | None = None) -> None:
        """FMI 2: setupExperiment + enterInitializationMode; FMI 3: enterInitializationMode."""
        if self.version == 2:
            self.fmu.setupExperiment(startTime=start_time, stopTime=stop_time)
            self.fmu.enterInitializationMode()
        else:
            self.fmu.enterInitializationMode(startTime=start_time, stopTime=stop_time)

    def exit_initialization(self) -> None:
        """exitInitializationMode (FMI 3: into Step Mode)."""
        self.fmu.exitInitializationMode()

    def initialize(
        self,
        start_time: float = 0.0,
        stop_time: float | None = None,
        values: Mapping[str, Value] | None = None,
    ) -> None:
        """Enters initialization, sets `values` (inputs or parameters), and exits initialization."""
        self.enter_initialization(start_time, stop_time)
        if values:
            self.set(values)
        self.exit_initialization()

    def terminate(self) -> None:
        self.fmu.terminate()

    def free(self) -> None:
        """Frees the instance and unloads the library (once)."""
        if not self.freed:
            self.freed = True
            self.fmu.freeInstance()

    # -- values ---------------------------------------------------------------------------------

    def set(self, values: Mapping[str, Value]) -> None:
        """Sets variables by name, grouped by kind (raises FMICallException on a refused set)."""
        groups: dict[Kind, tuple[list[int], list[Value]]] = {}
        for name, value in values.items():
            v = self.description.variables[name]
            vrs, vals = groups.setdefault(v.kind, ([], []))
            vrs.append(v.vr)
            vals.append(value)
        for kind, (vrs, vals) in groups.items():
            self._setter(kind)(vrs, vals)

    def _setter(self, kind: Kind) -> Callable[[list[int], list[Value]], None]:
        f = self.fmu
        if self.version == 2:
            table = {"real": f.setReal, "integer": f.setInteger, "boolean": f.setBoolean, "string": f.setString}
        else:
            table = {"real": f.setFloat64, "integer": f.setInt32, "boolean": f.setBoolean, "string": f.setString}
        setter: Callable[[list[int], list[Value]], None] = table[kind]
        return setter

    def _getter(self, kind: Kind) -> Callable[[list[int]], list[Value]]:
        f = self.fmu
        if self.version == 2:
            table = {"real": f.getReal, "integer": f.getInteger, "boolean": f.getBoolean, "string": f.getString}
        else:
            table = {"real": f.getFloat64, "integer": f.getInt32, "boolean": f.getBoolean, "string": f.getString}
        getter: Callable[[list[int]], list[Value]] = table[kind]
        return getter

    def get(self, name: str) -> Value:
        """The value of one variable."""
        v = self.description.variables[name]
        return self._getter(v.kind)([v.vr])[0]

    def get_reals(self, names: Sequence[str]) -> npt.NDArray[np.float64]:
        """The values of the Real variables `names` as an array (one call)."""
        values = self._getter("real")(self.description.vrs(names))
        return np.array(values, dtype=np.float64)

    def output_names(self, reproducible_only: bool = True) -> list[str]:
        """Every output (without `NOT_REPRODUCIBLE` unless `reproducible_only` is false)."""
        names = self.description.names("output")
        return [n for n in names if not (reproducible_only and n in NOT_REPRODUCIBLE)]

    def output_bits(self, names: Sequence[str] | None = None) -> tuple[int, ...]:
        """Every reproducible output: Reals as their IEEE 754 bits, Integers and Booleans as ints."""
        out: list[int] = []
        for name in self.output_names() if names is None else names:
            value = self.get(name)
            if self.description.variables[name].kind == "real":
                out.append(float_bits(float(value)))
            else:
                out.append(int(value))
        return tuple(out)

    # -- stepping -------------------------------------------------------------------------------

    def do_step(self, t: float, h: float) -> int:
        """One communication step; returns the FMI status (fmpy's FMICallException is caught)."""
        return call_status(self.fmu.doStep, t, h)

    def messages(self, min_status: int = WARNING) -> list[LogRecord]:
        """The logged messages with status >= `min_status`."""
        return [r for r in self.log if r.status >= min_status]

    # -- FMU states -----------------------------------------------------------------------------

    def get_state(self) -> Any:
        return self.fmu.getFMUState()

    def set_state(self, state: Any) -> None:
        self.fmu.setFMUState(state)

    def free_state(self, state: Any) -> None:
        self.fmu.freeFMUState(state)

    def serialize(self, state: Any) -> bytes:
        data: bytes = self.fmu.serializeFMUState(state)
        return data

    def deserialize(self, data: bytes) -> Any:
        return self.fmu.deserializeFMUState(data)


@contextmanager
def open_slave(
    unzipdir: Path,
    description: Description | None = None,
    instance_name: str | None = None,
    logging_on: bool | None = None,
) -> Iterator[Slave]:
    """A `Slave` that is freed when the block ends."""
    slave = Slave(unzipdir, description, instance_name, logging_on)
    try:
        yield slave
    finally:
        slave.free()


def log_text(records: Sequence[LogRecord]) -> str:
    """The messages one per line, for assertion messages."""
    return "\n".join(str(r) for r in records) or "(no messages)"


# -- controller-level helpers ----------------------------------------------------------------------


def ready_inputs(d: Description) -> dict[str, Value]:
    """The start values of q (the FMU's ready pose) and q̇ = 0."""
    values: dict[str, Value] = {n: float(d.start(n)) for n in Q}
    values.update({n: 0.0 for n in DQ})
    return values


def impact_inputs(
    position: Sequence[float] | npt.NDArray[np.float64],
    normal: Sequence[float] | npt.NDArray[np.float64] = (0.0, 0.0, 1.0),
    force: float = 20.0,
) -> dict[str, Value]:
    """The impact target inputs (without `impact.request`)."""
    values: dict[str, Value] = dict(zip(IMPACT_POSITION, map(float, position), strict=True))
    values.update(dict(zip(IMPACT_NORMAL, map(float, normal), strict=True)))
    values["impact.force"] = float(force)
    return values


def check_torque(tau: npt.NDArray[np.float64], limits: npt.NDArray[np.float64], where: str) -> None:
    """Asserts that τ is finite and within `limits` (|τ_i| <= limit_i)."""
    assert np.all(np.isfinite(tau)), f"{where}: τ not finite: {tau}"
    over = np.abs(tau) > limits
    assert not over.any(), f"{where}: τ {tau} exceeds the effort limits {limits} at joints {np.flatnonzero(over) + 1}"


def phase_runs(phases: Sequence[int] | npt.NDArray[np.int64]) -> list[int]:
    """The phases in the order visited, consecutive repeats merged."""
    runs: list[int] = []
    for p in np.asarray(phases).tolist():
        if not runs or runs[-1] != p:
            runs.append(int(p))
    return runs


def check_phase_transitions(runs: Sequence[int]) -> None:
    """Asserts that every transition of `phase_runs` output is one the planner may make."""
    illegal = [(a, b) for a, b in zip(runs, runs[1:], strict=False) if (a, b) not in PHASE_TRANSITIONS]
    assert not illegal, f"illegal phase transitions {illegal} in the visited phases {list(runs)}"
