"""Typed ctypes bindings of the FMU's two C ABIs (FMI 2.0 and FMI 3.0 Co-Simulation), for tests.

These are deliberately not fmpy: tests must be able to pass NULL pointers, wrong sizes, stale
instances and garbage values, and read every status and log message. `open_fmu` extracts an FMU
and loads its binary; every function of `fmi2Functions.h` / `fmi3Functions.h` gets its argtypes
and restype from `FMI2_SIGNATURES` / `FMI3_SIGNATURES` (functions the binary lacks are listed in
`Binding.missing`), and the raw functions are `binding.lib.fmi2DoStep`, .... The wrappers
(`instantiate`, `get_real`, `do_step`, ...) give both versions one face for tests that do not
care which version they drive; Reals are FMI 3 Float64s, Integers Int32s.

Loggers record `LogRecord(instance, status, category, message)` in `binding.log`.

The FMI 2 logger is variadic (`logger(env, name, status, category, format, ...)`). ctypes cannot
define a variadic callback, so it is declared with one pointer after the format. On x86-64
System V a variadic call passes its first variadic pointer exactly like a sixth fixed argument,
and the FMU always calls it as `logger(..., "%s", message)`. The argument is read only when the
format is exactly "%s"; any other format is recorded as the message with `format_ok=False` and
its arguments are never touched (a test asserts `format_ok`). Elsewhere the FMI 2 binding
installs no logger rather than guess at a calling convention.
"""

from __future__ import annotations

import ctypes
import platform
import xml.etree.ElementTree as ET
import zipfile
from abc import ABC, abstractmethod
from collections.abc import Sequence
from ctypes import (
    CFUNCTYPE,
    POINTER,
    Structure,
    c_bool,
    c_char,
    c_char_p,
    c_double,
    c_float,
    c_int,
    c_int8,
    c_int16,
    c_int32,
    c_int64,
    c_size_t,
    c_uint,
    c_uint8,
    c_uint16,
    c_uint32,
    c_uint64,
    c_void_p,
)
from dataclasses import dataclass
from pathlib import Path
from typing import Any

OK, WARNING, DISCARD, ERROR, FATAL, PENDING = range(6)
STATUS_NAMES = ("OK", "Warning", "Discard", "Error", "Fatal", "Pending")

# fmi2StatusKind
FMI2_DO_STEP_STATUS, FMI2_PENDING_STATUS, FMI2_LAST_SUCCESSFUL_TIME, FMI2_TERMINATED = range(4)
FMI2_MODEL_EXCHANGE, FMI2_CO_SIMULATION = 0, 1


class Valid:
    """The default of an instantiation argument: the valid value (None passes NULL)."""

    def __repr__(self) -> str:
        return "VALID"


VALID = Valid()

# The joint effort limits of models/panda.urdf (N·m), joint 1 to 7.
PANDA_EFFORTS = (87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0)


# ------------------------------------------------------------------------------------------
# The unzipped FMU: model description and shipped URDF.
# ------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Variable:
    """One variable of modelDescription.xml."""

    name: str
    vr: int
    type_name: str  # FMI 2: Real/Integer/Boolean/String; FMI 3: Float64/Int32/Boolean/String
    causality: str
    variability: str


@dataclass(frozen=True)
class ModelInfo:
    """What the bindings need from modelDescription.xml."""

    fmi_version: int
    token: str  # FMI 2 guid, FMI 3 instantiationToken
    model_identifier: str
    variables: dict[str, Variable]

    def vr(self, name: str) -> int:
        return self.variables[name].vr

    def vrs(self, *names: str) -> list[int]:
        return [self.variables[n].vr for n in names]

    @property
    def count(self) -> int:
        """One past the largest value reference."""
        return max(v.vr for v in self.variables.values()) + 1

    def of_type(self, type_name: str, causality: str | None = None) -> list[int]:
        return [
            v.vr
            for v in self.variables.values()
            if v.type_name == type_name and (causality is None or v.causality == causality)
        ]


def extract(fmu: Path, dest: Path) -> Path:
    """Unzips `fmu` into `dest` (created) and returns `dest`."""
    dest.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(fmu) as z:
        z.extractall(dest)
    return dest


_FMI2_TYPES = ("Real", "Integer", "Boolean", "String", "Enumeration")
_FMI3_TYPES = (
    "Float32",
    "Float64",
    "Int8",
    "UInt8",
    "Int16",
    "UInt16",
    "Int32",
    "UInt32",
    "Int64",
    "UInt64",
    "Boolean",
    "String",
    "Binary",
    "Enumeration",
    "Clock",
)


def read_model_info(unzipped: Path) -> ModelInfo:
    root = ET.parse(unzipped / "modelDescription.xml").getroot()
    version = int(root.attrib["fmiVersion"].split(".")[0])
    cs = root.find("CoSimulation")
    if cs is None:
        raise ValueError(f"{unzipped}: no CoSimulation element")
    variables: dict[str, Variable] = {}
    mv = root.find("ModelVariables")
    for el in mv if mv is not None else []:
        if version == 2:
            type_el = next((c for c in el if c.tag in _FMI2_TYPES), None)
            type_name = type_el.tag if type_el is not None else "?"
        else:
            type_name = el.tag if el.tag in _FMI3_TYPES else "?"
        v = Variable(
            name=el.attrib["name"],
            vr=int(el.attrib["valueReference"]),
            type_name=type_name,
            causality=el.attrib.get("causality", "local"),
            variability=el.attrib.get("variability", "continuous"),
        )
        variables[v.name] = v
    token = root.attrib["guid"] if version == 2 else root.attrib["instantiationToken"]
    return ModelInfo(version, token, cs.attrib["modelIdentifier"], variables)


def urdf_efforts(unzipped: Path, urdf: str = "panda.urdf") -> list[float]:
    """The effort limits of the revolute joints of the shipped URDF, in file order."""
    root = ET.parse(unzipped / "resources" / urdf).getroot()
    efforts = []
    for joint in root.iter("joint"):
        limit = joint.find("limit")
        if joint.attrib.get("type") in ("revolute", "continuous") and limit is not None:
            efforts.append(float(limit.attrib["effort"]))
    return efforts


# ------------------------------------------------------------------------------------------
# Log records.
# ------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class LogRecord:
    instance: str
    status: int
    category: str
    message: str
    format_ok: bool = True  # FMI 2 only: the format was exactly "%s"


class Log:
    """The messages the FMU logged, in order."""

    def __init__(self) -> None:
        self.records: list[LogRecord] = []
        self.callback_errors: list[str] = []

    def mark(self) -> int:
        return len(self.records)

    def since(self, mark: int) -> list[LogRecord]:
        return self.records[mark:]

    def text(self, mark: int = 0) -> str:
        return "\n".join(f"[{STATUS_NAMES[r.status]}] {r.message}" for r in self.records[mark:])

    def clear(self) -> None:
        self.records.clear()


# ------------------------------------------------------------------------------------------
# C types and signatures.
# ------------------------------------------------------------------------------------------

_P = c_void_p  # an instance, an FMU state, an environment
_VR = POINTER(c_uint)
_S = c_size_t
_I = c_int
_D = c_double
_STR = c_char_p

FMI2_LOGGER = CFUNCTYPE(None, c_void_p, c_char_p, c_int, c_char_p, c_char_p, c_void_p)


class Fmi2CallbackFunctions(Structure):
    # allocateMemory, freeMemory and stepFinished are plain pointers: the FMU declares
    # canNotUseMemoryManagementFunctions and steps synchronously, the tests pass NULL.
    _fields_ = [
        ("logger", FMI2_LOGGER),
        ("allocateMemory", c_void_p),
        ("freeMemory", c_void_p),
        ("stepFinished", c_void_p),
        ("componentEnvironment", c_void_p),
    ]


class Fmi2EventInfo(Structure):
    _fields_ = [
        ("newDiscreteStatesNeeded", c_int),
        ("terminateSimulation", c_int),
        ("nominalsOfContinuousStatesChanged", c_int),
        ("valuesOfContinuousStatesChanged", c_int),
        ("nextEventTimeDefined", c_int),
        ("nextEventTime", c_double),
    ]


Signature = tuple[Any, list[Any]]


def _fmi2_signatures() -> dict[str, Signature]:
    pd, pi, ps = POINTER(_D), POINTER(_I), POINTER(_STR)
    s: dict[str, Signature] = {
        "fmi2GetTypesPlatform": (_STR, []),
        "fmi2GetVersion": (_STR, []),
        "fmi2SetDebugLogging": (_I, [_P, _I, _S, ps]),
        "fmi2Instantiate": (_P, [_STR, _I, _STR, _STR, POINTER(Fmi2CallbackFunctions), _I, _I]),
        "fmi2FreeInstance": (None, [_P]),
        "fmi2SetupExperiment": (_I, [_P, _I, _D, _D, _I, _D]),
        "fmi2GetReal": (_I, [_P, _VR, _S, pd]),
        "fmi2GetInteger": (_I, [_P, _VR, _S, pi]),
        "fmi2GetBoolean": (_I, [_P, _VR, _S, pi]),
        "fmi2GetString": (_I, [_P, _VR, _S, ps]),
        "fmi2SetReal": (_I, [_P, _VR, _S, pd]),
        "fmi2SetInteger": (_I, [_P, _VR, _S, pi]),
        "fmi2SetBoolean": (_I, [_P, _VR, _S, pi]),
        "fmi2SetString": (_I, [_P, _VR, _S, ps]),
        "fmi2GetFMUstate": (_I, [_P, POINTER(c_void_p)]),
        "fmi2SetFMUstate": (_I, [_P, c_void_p]),
        "fmi2FreeFMUstate": (_I, [_P, POINTER(c_void_p)]),
        "fmi2SerializedFMUstateSize": (_I, [_P, c_void_p, POINTER(_S)]),
        "fmi2SerializeFMUstate": (_I, [_P, c_void_p, POINTER(c_char), _S]),
        "fmi2DeSerializeFMUstate": (_I, [_P, POINTER(c_char), _S, POINTER(c_void_p)]),
        "fmi2GetDirectionalDerivative": (_I, [_P, _VR, _S, _VR, _S, pd, pd]),
        "fmi2SetRealInputDerivatives": (_I, [_P, _VR, _S, pi, pd]),
        "fmi2GetRealOutputDerivatives": (_I, [_P, _VR, _S, pi, pd]),
        "fmi2DoStep": (_I, [_P, _D, _D, _I]),
        "fmi2CancelStep": (_I, [_P]),
        "fmi2GetStatus": (_I, [_P, _I, pi]),
        "fmi2GetRealStatus": (_I, [_P, _I, pd]),
        "fmi2GetIntegerStatus": (_I, [_P, _I, pi]),
        "fmi2GetBooleanStatus": (_I, [_P, _I, pi]),
        "fmi2GetStringStatus": (_I, [_P, _I, ps]),
        # Model Exchange (not supported by this FMU, exported all the same).
        "fmi2EnterEventMode": (_I, [_P]),
        "fmi2NewDiscreteStates": (_I, [_P, POINTER(Fmi2EventInfo)]),
        "fmi2EnterContinuousTimeMode": (_I, [_P]),
        "fmi2CompletedIntegratorStep": (_I, [_P, _I, pi, pi]),
        "fmi2SetTime": (_I, [_P, _D]),
        "fmi2SetContinuousStates": (_I, [_P, pd, _S]),
        "fmi2GetDerivatives": (_I, [_P, pd, _S]),
        "fmi2GetEventIndicators": (_I, [_P, pd, _S]),
        "fmi2GetContinuousStates": (_I, [_P, pd, _S]),
        "fmi2GetNominalsOfContinuousStates": (_I, [_P, pd, _S]),
    }
    for name in ("EnterInitializationMode", "ExitInitializationMode", "Terminate", "Reset"):
        s["fmi2" + name] = (_I, [_P])
    return s


FMI2_SIGNATURES = _fmi2_signatures()

FMI3_LOG_MESSAGE = CFUNCTYPE(None, c_void_p, c_int, c_char_p, c_char_p)
FMI3_INTERMEDIATE_UPDATE = CFUNCTYPE(
    None, c_void_p, c_double, c_bool, c_bool, c_bool, c_bool, POINTER(c_bool), POINTER(c_double)
)

# FMI 3 value types by the name in fmi3Get<Name>/fmi3Set<Name>.
FMI3_VALUE_TYPES: dict[str, Any] = {
    "Float32": c_float,
    "Float64": c_double,
    "Int8": c_int8,
    "UInt8": c_uint8,
    "Int16": c_int16,
    "UInt16": c_uint16,
    "Int32": c_int32,
    "UInt32": c_uint32,
    "Int64": c_int64,
    "UInt64": c_uint64,
    "Boolean": c_bool,
    "String": c_char_p,
}
FMI3_BINARY = POINTER(c_uint8)


def _fmi3_signatures() -> dict[str, Signature]:
    pd, pb, pu64 = POINTER(_D), POINTER(c_bool), POINTER(c_uint64)
    s: dict[str, Signature] = {
        "fmi3GetVersion": (_STR, []),
        "fmi3SetDebugLogging": (_I, [_P, c_bool, _S, POINTER(_STR)]),
        "fmi3InstantiateModelExchange": (_P, [_STR, _STR, _STR, c_bool, c_bool, c_void_p, FMI3_LOG_MESSAGE]),
        "fmi3InstantiateCoSimulation": (
            _P,
            [
                _STR,
                _STR,
                _STR,
                c_bool,
                c_bool,
                c_bool,
                c_bool,
                _VR,
                _S,
                c_void_p,
                FMI3_LOG_MESSAGE,
                FMI3_INTERMEDIATE_UPDATE,
            ],
        ),
        # clockUpdate, lockPreemption, unlockPreemption: plain pointers (the tests pass NULL).
        "fmi3InstantiateScheduledExecution": (
            _P,
            [_STR, _STR, _STR, c_bool, c_bool, c_void_p, FMI3_LOG_MESSAGE, c_void_p, c_void_p, c_void_p],
        ),
        "fmi3FreeInstance": (None, [_P]),
        "fmi3EnterInitializationMode": (_I, [_P, c_bool, _D, _D, c_bool, _D]),
        "fmi3GetBinary": (_I, [_P, _VR, _S, POINTER(_S), POINTER(FMI3_BINARY), _S]),
        "fmi3SetBinary": (_I, [_P, _VR, _S, POINTER(_S), POINTER(FMI3_BINARY), _S]),
        "fmi3GetClock": (_I, [_P, _VR, _S, pb]),
        "fmi3SetClock": (_I, [_P, _VR, _S, pb]),
        "fmi3GetNumberOfVariableDependencies": (_I, [_P, c_uint, POINTER(_S)]),
        "fmi3GetVariableDependencies": (_I, [_P, c_uint, POINTER(_S), _VR, POINTER(_S), POINTER(_I), _S]),
        "fmi3GetFMUState": (_I, [_P, POINTER(c_void_p)]),
        "fmi3SetFMUState": (_I, [_P, c_void_p]),
        "fmi3FreeFMUState": (_I, [_P, POINTER(c_void_p)]),
        "fmi3SerializedFMUStateSize": (_I, [_P, c_void_p, POINTER(_S)]),
        "fmi3SerializeFMUState": (_I, [_P, c_void_p, POINTER(c_uint8), _S]),
        "fmi3DeserializeFMUState": (_I, [_P, POINTER(c_uint8), _S, POINTER(c_void_p)]),
        "fmi3GetDirectionalDerivative": (_I, [_P, _VR, _S, _VR, _S, pd, _S, pd, _S]),
        "fmi3GetAdjointDerivative": (_I, [_P, _VR, _S, _VR, _S, pd, _S, pd, _S]),
        "fmi3GetIntervalDecimal": (_I, [_P, _VR, _S, pd, POINTER(_I)]),
        "fmi3GetIntervalFraction": (_I, [_P, _VR, _S, pu64, pu64, POINTER(_I)]),
        "fmi3GetShiftDecimal": (_I, [_P, _VR, _S, pd]),
        "fmi3GetShiftFraction": (_I, [_P, _VR, _S, pu64, pu64]),
        "fmi3SetIntervalDecimal": (_I, [_P, _VR, _S, pd]),
        "fmi3SetIntervalFraction": (_I, [_P, _VR, _S, pu64, pu64]),
        "fmi3SetShiftDecimal": (_I, [_P, _VR, _S, pd]),
        "fmi3SetShiftFraction": (_I, [_P, _VR, _S, pu64, pu64]),
        "fmi3UpdateDiscreteStates": (_I, [_P, pb, pb, pb, pb, pb, pd]),
        # Model Exchange.
        "fmi3CompletedIntegratorStep": (_I, [_P, c_bool, pb, pb]),
        "fmi3SetTime": (_I, [_P, _D]),
        "fmi3SetContinuousStates": (_I, [_P, pd, _S]),
        "fmi3GetContinuousStateDerivatives": (_I, [_P, pd, _S]),
        "fmi3GetEventIndicators": (_I, [_P, pd, _S]),
        "fmi3GetContinuousStates": (_I, [_P, pd, _S]),
        "fmi3GetNominalsOfContinuousStates": (_I, [_P, pd, _S]),
        "fmi3GetNumberOfEventIndicators": (_I, [_P, POINTER(_S)]),
        "fmi3GetNumberOfContinuousStates": (_I, [_P, POINTER(_S)]),
        # Co-Simulation.
        "fmi3GetOutputDerivatives": (_I, [_P, _VR, _S, POINTER(c_int32), pd, _S]),
        "fmi3DoStep": (_I, [_P, _D, _D, c_bool, pb, pb, pb, pd]),
        # Scheduled Execution.
        "fmi3ActivateModelPartition": (_I, [_P, c_uint, _D]),
    }
    for name in (
        "ExitInitializationMode",
        "EnterEventMode",
        "Terminate",
        "Reset",
        "EnterConfigurationMode",
        "ExitConfigurationMode",
        "EvaluateDiscreteStates",
        "EnterContinuousTimeMode",
        "EnterStepMode",
    ):
        s["fmi3" + name] = (_I, [_P])
    for type_name, ctype in FMI3_VALUE_TYPES.items():
        s["fmi3Get" + type_name] = (_I, [_P, _VR, _S, POINTER(ctype), _S])
        s["fmi3Set" + type_name] = (_I, [_P, _VR, _S, POINTER(ctype), _S])
    return s


FMI3_SIGNATURES = _fmi3_signatures()


# ------------------------------------------------------------------------------------------
# Arrays.
# ------------------------------------------------------------------------------------------


def vr_array(vrs: Sequence[int]) -> ctypes.Array[c_uint]:
    return (c_uint * len(vrs))(*vrs)


def real_array(values: Sequence[float]) -> ctypes.Array[c_double]:
    return (c_double * len(values))(*values)


def int_array(values: Sequence[int]) -> ctypes.Array[c_int]:
    return (c_int * len(values))(*values)


def bool_array(values: Sequence[bool]) -> ctypes.Array[c_bool]:
    return (c_bool * len(values))(*values)


def string_array(values: Sequence[bytes | None]) -> ctypes.Array[c_char_p]:
    return (c_char_p * len(values))(*values)


def byte_buffer(data: bytes) -> ctypes.Array[c_char]:
    """A writable copy of `data` (at least one byte, so the pointer is never NULL)."""
    buf = (c_char * max(len(data), 1))()
    ctypes.memmove(buf, data, len(data))
    return buf


# ------------------------------------------------------------------------------------------
# The common face of both versions.
# ------------------------------------------------------------------------------------------


class FmuFailure(RuntimeError):
    """A call that had to succeed did not."""


class Binding(ABC):
    """A loaded FMU binary of one FMI version. Instances and FMU states are plain ints."""

    fmi_version: int
    prefix: str

    def __init__(self, unzipped: Path, info: ModelInfo, signatures: dict[str, Signature]) -> None:
        self.unzipped = unzipped
        self.info = info
        platform_dir = "linux64" if info.fmi_version == 2 else "x86_64-linux"
        self.library_path = unzipped / "binaries" / platform_dir / f"{info.model_identifier}.so"
        self.lib = ctypes.CDLL(str(self.library_path))
        self.log = Log()
        self.missing: list[str] = []
        for name, (restype, argtypes) in signatures.items():
            try:
                f = getattr(self.lib, name)
            except AttributeError:
                self.missing.append(name)
                continue
            f.restype = restype
            f.argtypes = argtypes
        self.resource_dir = unzipped / "resources"
        self.efforts = urdf_efforts(unzipped)
        self.tau_vrs = info.vrs(*(f"tau[{i}]" for i in range(1, 8)))

    def require(self, status: int, what: str) -> None:
        if status != OK:
            raise FmuFailure(f"{what}: {STATUS_NAMES[status]}\n{self.log.text()}")

    # Lifecycle.
    @abstractmethod
    def instantiate(self, name: str = "test", *, logging_on: bool = False) -> int | None: ...

    @abstractmethod
    def start(self, c: int, start: float = 0.0, stop: float | None = None) -> int:
        """FMI 2 SetupExperiment + EnterInitializationMode; FMI 3 EnterInitializationMode."""

    @abstractmethod
    def exit_init(self, c: int) -> int: ...

    @abstractmethod
    def do_step(self, c: int | None, t: float, h: float) -> int: ...

    @abstractmethod
    def terminate(self, c: int | None) -> int: ...

    @abstractmethod
    def reset(self, c: int | None) -> int: ...

    @abstractmethod
    def free(self, c: int | None) -> None: ...

    # Values.
    @abstractmethod
    def get_real(self, c: int | None, vrs: Sequence[int]) -> tuple[int, list[float]]: ...

    @abstractmethod
    def set_real(self, c: int | None, vrs: Sequence[int], values: Sequence[float]) -> int: ...

    @abstractmethod
    def get_int(self, c: int | None, vrs: Sequence[int]) -> tuple[int, list[int]]: ...

    @abstractmethod
    def set_int(self, c: int | None, vrs: Sequence[int], values: Sequence[int]) -> int: ...

    @abstractmethod
    def get_bool(self, c: int | None, vrs: Sequence[int]) -> tuple[int, list[bool]]: ...

    @abstractmethod
    def set_bool(self, c: int | None, vrs: Sequence[int], values: Sequence[bool]) -> int: ...

    @abstractmethod
    def get_string(self, c: int | None, vrs: Sequence[int]) -> tuple[int, list[bytes | None]]: ...

    @abstractmethod
    def set_string(self, c: int | None, vrs: Sequence[int], values: Sequence[bytes | None]) -> int: ...

    # FMU states, through the functions named in `state_fn` (the spellings differ by version).
    state_fn: dict[str, str]
    byte_type: Any

    def get_state(self, c: int | None, into: int | None = None) -> tuple[int, int | None]:
        slot = _out_ptr(into)
        return int(getattr(self.lib, self.state_fn["Get"])(c, ctypes.byref(slot))), slot.value

    def set_state(self, c: int | None, s: int | None) -> int:
        return int(getattr(self.lib, self.state_fn["Set"])(c, s))

    def free_state(self, c: int | None, s: int | None) -> tuple[int, int | None]:
        slot = _out_ptr(s)
        return int(getattr(self.lib, self.state_fn["Free"])(c, ctypes.byref(slot))), slot.value

    def state_size(self, c: int | None, s: int | None) -> tuple[int, int]:
        n = c_size_t(0)
        return int(getattr(self.lib, self.state_fn["Size"])(c, s, ctypes.byref(n))), n.value

    def serialize(self, c: int | None, s: int | None, size: int) -> tuple[int, bytes]:
        buf = (self.byte_type * max(size, 1))()
        status = int(getattr(self.lib, self.state_fn["Serialize"])(c, s, buf, size))
        return status, bytes(buf)[:size]

    def deserialize(self, c: int | None, data: bytes, into: int | None = None) -> tuple[int, int | None]:
        slot = _out_ptr(into)
        buf = (self.byte_type * max(len(data), 1)).from_buffer_copy(data.ljust(1, b"\0"))
        status = int(getattr(self.lib, self.state_fn["Deserialize"])(c, buf, len(data), ctypes.byref(slot)))
        return status, slot.value

    # Shared helpers.
    def initialized(self, name: str = "test", start: float = 0.0, stop: float | None = None) -> int:
        """A new instance after initialization (FMI 2 StepComplete, FMI 3 Step Mode)."""
        c = self.instantiate(name)
        if c is None:
            raise FmuFailure(f"instantiate failed\n{self.log.text()}")
        self.require(self.start(c, start, stop), "start")
        self.require(self.exit_init(c), "exit initialization")
        return c

    def time(self, c: int) -> float:
        status, [t] = self.get_real(c, [self.info.vr("time")])
        self.require(status, "get time")
        return t

    def tau(self, c: int) -> tuple[int, list[float]]:
        return self.get_real(c, self.tau_vrs)

    def serialized(self, c: int, s: int | None) -> bytes:
        status, n = self.state_size(c, s)
        self.require(status, "serialized state size")
        status, data = self.serialize(c, s, n)
        self.require(status, "serialize")
        return data


def _out_ptr(value: int | None) -> c_void_p:
    return c_void_p(value)


class Fmi2(Binding):
    """The FMI 2.0 Co-Simulation ABI."""

    fmi_version = 2
    prefix = "fmi2"
    state_fn = {
        "Get": "fmi2GetFMUstate",
        "Set": "fmi2SetFMUstate",
        "Free": "fmi2FreeFMUstate",
        "Size": "fmi2SerializedFMUstateSize",
        "Serialize": "fmi2SerializeFMUstate",
        "Deserialize": "fmi2DeSerializeFMUstate",
    }
    byte_type = c_char

    def __init__(self, unzipped: Path, info: ModelInfo | None = None) -> None:
        super().__init__(unzipped, info or read_model_info(unzipped), FMI2_SIGNATURES)
        self.logger_installed = platform.machine() in ("x86_64", "AMD64") and platform.system() == "Linux"
        # Kept alive as long as the binding: the FMU may call it until its last instance is freed.
        self._logger = FMI2_LOGGER(self._on_log)
        self.callbacks = Fmi2CallbackFunctions()
        if self.logger_installed:
            self.callbacks.logger = self._logger
        self.no_logger_callbacks = Fmi2CallbackFunctions()
        self.resource_uri = self.resource_dir.as_uri() + "/"

    def _on_log(
        self,
        env: int | None,
        name: bytes | None,
        status: int,
        category: bytes | None,
        fmt: bytes | None,
        arg: int | None,
    ) -> None:
        try:
            instance = (name or b"").decode("utf-8", "replace")
            cat = (category or b"").decode("utf-8", "replace")
            if fmt == b"%s" and arg:
                message = ctypes.string_at(arg).decode("utf-8", "replace")
                ok = True
            else:
                message = (fmt or b"").decode("utf-8", "replace")
                ok = False
            self.log.records.append(LogRecord(instance, status, cat, message, ok))
        except Exception as e:  # noqa: BLE001 - an exception must never unwind into the FMU
            self.log.callback_errors.append(repr(e))

    def instantiate(
        self,
        name: str = "test",
        *,
        logging_on: bool = False,
        guid: bytes | None | Valid = VALID,
        fmu_type: int = FMI2_CO_SIMULATION,
        resource_uri: bytes | None | Valid = VALID,
        callbacks: Fmi2CallbackFunctions | None = None,
        raw_name: bytes | None | Valid = VALID,
    ) -> int | None:
        """`fmi2Instantiate`; None (NULL) on failure. Arguments left VALID are valid, None is NULL."""
        cb = self.callbacks if callbacks is None else callbacks
        result: int | None = self.lib.fmi2Instantiate(
            name.encode() if isinstance(raw_name, Valid) else raw_name,
            fmu_type,
            self.info.token.encode() if isinstance(guid, Valid) else guid,
            self.resource_uri.encode() if isinstance(resource_uri, Valid) else resource_uri,
            ctypes.byref(cb),
            0,
            int(logging_on),
        )
        return result

    def start(self, c: int, start: float = 0.0, stop: float | None = None) -> int:
        status = self.setup(c, start, stop)
        if status != OK:
            return int(status)
        return int(self.lib.fmi2EnterInitializationMode(c))

    def setup(self, c: int | None, start: float = 0.0, stop: float | None = None) -> int:
        return int(self.lib.fmi2SetupExperiment(c, 0, 0.0, start, int(stop is not None), stop or 0.0))

    def exit_init(self, c: int) -> int:
        return int(self.lib.fmi2ExitInitializationMode(c))

    def do_step(self, c: int | None, t: float, h: float) -> int:
        return int(self.lib.fmi2DoStep(c, t, h, 1))

    def terminate(self, c: int | None) -> int:
        return int(self.lib.fmi2Terminate(c))

    def reset(self, c: int | None) -> int:
        return int(self.lib.fmi2Reset(c))

    def free(self, c: int | None) -> None:
        self.lib.fmi2FreeInstance(c)

    def get_real(self, c: int | None, vrs: Sequence[int]) -> tuple[int, list[float]]:
        out = (c_double * len(vrs))()
        return int(self.lib.fmi2GetReal(c, vr_array(vrs), len(vrs), out)), list(out)

    def set_real(self, c: int | None, vrs: Sequence[int], values: Sequence[float]) -> int:
        return int(self.lib.fmi2SetReal(c, vr_array(vrs), len(vrs), real_array(values)))

    def get_int(self, c: int | None, vrs: Sequence[int]) -> tuple[int, list[int]]:
        out = (c_int * len(vrs))()
        return int(self.lib.fmi2GetInteger(c, vr_array(vrs), len(vrs), out)), list(out)

    def set_int(self, c: int | None, vrs: Sequence[int], values: Sequence[int]) -> int:
        return int(self.lib.fmi2SetInteger(c, vr_array(vrs), len(vrs), int_array(values)))

    def get_bool(self, c: int | None, vrs: Sequence[int]) -> tuple[int, list[bool]]:
        out = (c_int * len(vrs))()
        return int(self.lib.fmi2GetBoolean(c, vr_array(vrs), len(vrs), out)), [v != 0 for v in out]

    def set_bool(self, c: int | None, vrs: Sequence[int], values: Sequence[bool]) -> int:
        return int(self.lib.fmi2SetBoolean(c, vr_array(vrs), len(vrs), int_array([int(v) for v in values])))

    def get_string(self, c: int | None, vrs: Sequence[int]) -> tuple[int, list[bytes | None]]:
        out = (c_char_p * len(vrs))()
        return int(self.lib.fmi2GetString(c, vr_array(vrs), len(vrs), out)), list(out)

    def set_string(self, c: int | None, vrs: Sequence[int], values: Sequence[bytes | None]) -> int:
        return int(self.lib.fmi2SetString(c, vr_array(vrs), len(vrs), string_array(values)))

    def last_successful_time(self, c: int | None) -> tuple[int, float]:
        t = c_double(float("nan"))
        return int(self.lib.fmi2GetRealStatus(c, FMI2_LAST_SUCCESSFUL_TIME, ctypes.byref(t))), t.value


class Fmi3(Binding):
    """The FMI 3.0 Co-Simulation ABI (fmi3Boolean is C `bool`)."""

    fmi_version = 3
    prefix = "fmi3"
    state_fn = {
        "Get": "fmi3GetFMUState",
        "Set": "fmi3SetFMUState",
        "Free": "fmi3FreeFMUState",
        "Size": "fmi3SerializedFMUStateSize",
        "Serialize": "fmi3SerializeFMUState",
        "Deserialize": "fmi3DeserializeFMUState",
    }
    byte_type = c_uint8

    def __init__(self, unzipped: Path, info: ModelInfo | None = None) -> None:
        super().__init__(unzipped, info or read_model_info(unzipped), FMI3_SIGNATURES)
        self._log_message = FMI3_LOG_MESSAGE(self._on_log)
        self._no_intermediate = FMI3_INTERMEDIATE_UPDATE()  # NULL
        # instanceEnvironment: the address of a buffer this binding owns, mapped to the name.
        self._environments: dict[int, tuple[str, ctypes.Array[c_char]]] = {}
        self._env_by_name: dict[str, int] = {}
        self.resource_path = str(self.resource_dir) + "/"

    def _env(self, name: str) -> int:
        address = self._env_by_name.get(name)
        if address is None:
            buf = ctypes.create_string_buffer(name.encode())
            address = ctypes.addressof(buf)
            self._environments[address] = (name, buf)
            self._env_by_name[name] = address
        return address

    def _on_log(self, env: int | None, status: int, category: bytes | None, message: bytes | None) -> None:
        try:
            name = self._environments.get(env or 0, ("?", None))[0]
            self.log.records.append(
                LogRecord(
                    name,
                    status,
                    (category or b"").decode("utf-8", "replace"),
                    (message or b"").decode("utf-8", "replace"),
                )
            )
        except Exception as e:  # noqa: BLE001 - an exception must never unwind into the FMU
            self.log.callback_errors.append(repr(e))

    def instantiate(
        self,
        name: str = "test",
        *,
        logging_on: bool = True,  # FMI 3: with logging off the FMU calls no logger at all
        token: bytes | None | Valid = VALID,
        resource_path: bytes | None | Valid = VALID,
        event_mode_used: bool = False,
        early_return_allowed: bool = False,
        required_intermediate: Sequence[int] = (),
        logger: bool = True,
        raw_name: bytes | None | Valid = VALID,
    ) -> int | None:
        """`fmi3InstantiateCoSimulation`; None (NULL) on failure. Arguments left VALID are valid, None is NULL."""
        result: int | None = self.lib.fmi3InstantiateCoSimulation(
            name.encode() if isinstance(raw_name, Valid) else raw_name,
            self.info.token.encode() if isinstance(token, Valid) else token,
            self.resource_path.encode() if isinstance(resource_path, Valid) else resource_path,
            False,
            logging_on,
            event_mode_used,
            early_return_allowed,
            vr_array(required_intermediate) if required_intermediate else None,
            len(required_intermediate),
            self._env(name),
            self._log_message if logger else FMI3_LOG_MESSAGE(),
            self._no_intermediate,
        )
        return result

    def start(self, c: int, start: float = 0.0, stop: float | None = None) -> int:
        return self.enter_init(c, start, stop)

    def enter_init(self, c: int | None, start: float = 0.0, stop: float | None = None) -> int:
        return int(self.lib.fmi3EnterInitializationMode(c, False, 0.0, start, stop is not None, stop or 0.0))

    def exit_init(self, c: int) -> int:
        return int(self.lib.fmi3ExitInitializationMode(c))

    def step(self, c: int | None, t: float, h: float) -> tuple[int, bool, bool, bool, float]:
        """fmi3DoStep: status, eventHandlingNeeded, terminateSimulation, earlyReturn, lastSuccessfulTime."""
        event, term, early, last = c_bool(), c_bool(), c_bool(), c_double(float("nan"))
        status = int(
            self.lib.fmi3DoStep(
                c, t, h, True, ctypes.byref(event), ctypes.byref(term), ctypes.byref(early), ctypes.byref(last)
            )
        )
        return status, event.value, term.value, early.value, last.value

    def do_step(self, c: int | None, t: float, h: float) -> int:
        return self.step(c, t, h)[0]

    def terminate(self, c: int | None) -> int:
        return int(self.lib.fmi3Terminate(c))

    def reset(self, c: int | None) -> int:
        return int(self.lib.fmi3Reset(c))

    def free(self, c: int | None) -> None:
        self.lib.fmi3FreeInstance(c)

    def get_values(
        self, type_name: str, c: int | None, vrs: Sequence[int], n: int | None = None
    ) -> tuple[int, list[Any]]:
        n = len(vrs) if n is None else n
        out = (FMI3_VALUE_TYPES[type_name] * n)()
        f = getattr(self.lib, "fmi3Get" + type_name)
        return int(f(c, vr_array(vrs), len(vrs), out, n)), list(out)

    def set_values(self, type_name: str, c: int | None, vrs: Sequence[int], values: Sequence[Any]) -> int:
        arr = (FMI3_VALUE_TYPES[type_name] * len(values))(*values)
        f = getattr(self.lib, "fmi3Set" + type_name)
        return int(f(c, vr_array(vrs), len(vrs), arr, len(values)))

    def get_real(self, c: int | None, vrs: Sequence[int]) -> tuple[int, list[float]]:
        return self.get_values("Float64", c, vrs)

    def set_real(self, c: int | None, vrs: Sequence[int], values: Sequence[float]) -> int:
        return self.set_values("Float64", c, vrs, values)

    def get_int(self, c: int | None, vrs: Sequence[int]) -> tuple[int, list[int]]:
        return self.get_values("Int32", c, vrs)

    def set_int(self, c: int | None, vrs: Sequence[int], values: Sequence[int]) -> int:
        return self.set_values("Int32", c, vrs, values)

    def get_bool(self, c: int | None, vrs: Sequence[int]) -> tuple[int, list[bool]]:
        return self.get_values("Boolean", c, vrs)

    def set_bool(self, c: int | None, vrs: Sequence[int], values: Sequence[bool]) -> int:
        return self.set_values("Boolean", c, vrs, [bool(v) for v in values])

    def get_string(self, c: int | None, vrs: Sequence[int]) -> tuple[int, list[bytes | None]]:
        return self.get_values("String", c, vrs)

    def set_string(self, c: int | None, vrs: Sequence[int], values: Sequence[bytes | None]) -> int:
        return self.set_values("String", c, vrs, values)


def open_fmu(fmu: Path, dest: Path) -> Fmi2 | Fmi3:
    """Extracts `fmu` into `dest` and loads its binary with the bindings of its FMI version."""
    unzipped = extract(fmu, dest)
    info = read_model_info(unzipped)
    return Fmi2(unzipped, info) if info.fmi_version == 2 else Fmi3(unzipped, info)


# ------------------------------------------------------------------------------------------
# The FMI 2.0 Co-Simulation call table (FMI 2.0.4, section 4.2.4), as the tests expect it.
# The FMU's "error" state is `Terminated` (an Error escalates to it); StepInProgress and
# StepCanceled never occur (steps are synchronous), StartAndEnd only after Fatal.
# ------------------------------------------------------------------------------------------

FMI2_STATES = ("Instantiated", "InitializationMode", "StepComplete", "StepFailed", "Terminated")
_F2_LIVE = frozenset({"Instantiated", "InitializationMode", "StepComplete", "StepFailed", "StepCanceled", "Terminated"})
_F2_READABLE = frozenset({"InitializationMode", "StepComplete", "StepFailed", "StepCanceled", "Terminated"})
_F2_SETTABLE = frozenset({"Instantiated", "InitializationMode", "StepComplete"})
_F2_STATUS = frozenset({"StepComplete", "StepInProgress", "StepFailed", "Terminated"})


def _fmi2_allowed() -> dict[str, frozenset[str]]:
    a: dict[str, frozenset[str]] = {
        "fmi2SetDebugLogging": _F2_LIVE | {"StepInProgress"},
        "fmi2FreeInstance": _F2_LIVE,
        "fmi2Reset": _F2_LIVE,
        "fmi2SetupExperiment": frozenset({"Instantiated"}),
        "fmi2EnterInitializationMode": frozenset({"Instantiated"}),
        "fmi2ExitInitializationMode": frozenset({"InitializationMode"}),
        "fmi2Terminate": frozenset({"StepComplete", "StepFailed"}),
        "fmi2GetDirectionalDerivative": _F2_READABLE,
        "fmi2SetRealInputDerivatives": _F2_SETTABLE,
        "fmi2GetRealOutputDerivatives": frozenset({"StepComplete", "StepFailed", "StepCanceled", "Terminated"}),
        "fmi2DoStep": frozenset({"StepComplete"}),
        "fmi2CancelStep": frozenset({"StepInProgress"}),
    }
    for t in ("Real", "Integer", "Boolean", "String"):
        a[f"fmi2Get{t}"] = _F2_READABLE
        a[f"fmi2Set{t}"] = _F2_SETTABLE
    for f in ("Get", "Set", "Free"):
        a[f"fmi2{f}FMUstate"] = _F2_LIVE
    for f in ("SerializedFMUstateSize", "SerializeFMUstate", "DeSerializeFMUstate"):
        a["fmi2" + f] = _F2_LIVE
    for k in ("", "Real", "Integer", "Boolean", "String"):
        a[f"fmi2Get{k}Status"] = _F2_STATUS
    # Model Exchange functions of a CS-only FMU: callable in every live state, always "not supported".
    for name in FMI2_MODEL_EXCHANGE_FUNCTIONS:
        a[name] = _F2_LIVE | {"StepInProgress"}
    return a


FMI2_MODEL_EXCHANGE_FUNCTIONS = (
    "fmi2EnterEventMode",
    "fmi2NewDiscreteStates",
    "fmi2EnterContinuousTimeMode",
    "fmi2CompletedIntegratorStep",
    "fmi2SetTime",
    "fmi2SetContinuousStates",
    "fmi2GetDerivatives",
    "fmi2GetEventIndicators",
    "fmi2GetContinuousStates",
    "fmi2GetNominalsOfContinuousStates",
)
FMI2_ALLOWED = _fmi2_allowed()
ILLEGAL = "Illegal call sequence"


# ------------------------------------------------------------------------------------------
# The FMI 3.0 Co-Simulation state machine (FMI 3.0.1, sections 2.3 and 4.2) with
# eventModeUsed = false, as the tests expect it: Event Mode, Intermediate Update Mode and Step
# Discarded never occur; Step Mode is `StepComplete` (the FMU's messages say "StepMode"); the
# "error" state is `Terminated`. The FMU has no structural parameters, so nothing is read or
# written in (Re)Configuration Mode.
# ------------------------------------------------------------------------------------------

FMI3_STATES = (
    "Instantiated",
    "ConfigurationMode",
    "InitializationMode",
    "StepComplete",
    "ReconfigurationMode",
    "Terminated",
)
_F3_LIVE = frozenset(FMI3_STATES)
_F3_SETABLE = frozenset({"Instantiated", "InitializationMode", "StepComplete", "Terminated"})
_F3_READABLE = frozenset({"InitializationMode", "StepComplete", "Terminated"})
_F3_WRITABLE = frozenset({"Instantiated", "InitializationMode", "StepComplete"})
FMI3_ALL_TYPES = (*FMI3_VALUE_TYPES, "Binary", "Clock")
FMI3_UNSUPPORTED_FUNCTIONS = (
    "fmi3EnterEventMode",
    "fmi3GetIntervalDecimal",
    "fmi3GetIntervalFraction",
    "fmi3GetShiftDecimal",
    "fmi3GetShiftFraction",
    "fmi3SetIntervalDecimal",
    "fmi3SetIntervalFraction",
    "fmi3SetShiftDecimal",
    "fmi3SetShiftFraction",
    "fmi3EvaluateDiscreteStates",
    "fmi3UpdateDiscreteStates",
    "fmi3EnterContinuousTimeMode",
    "fmi3CompletedIntegratorStep",
    "fmi3SetTime",
    "fmi3SetContinuousStates",
    "fmi3GetContinuousStateDerivatives",
    "fmi3GetEventIndicators",
    "fmi3GetContinuousStates",
    "fmi3GetNominalsOfContinuousStates",
    "fmi3GetNumberOfEventIndicators",
    "fmi3GetNumberOfContinuousStates",
    "fmi3EnterStepMode",
    "fmi3ActivateModelPartition",
)


def _fmi3_allowed() -> dict[str, frozenset[str]]:
    a: dict[str, frozenset[str]] = {
        "fmi3SetDebugLogging": _F3_LIVE,
        "fmi3FreeInstance": _F3_LIVE,
        "fmi3Reset": _F3_LIVE,
        "fmi3EnterInitializationMode": frozenset({"Instantiated"}),
        "fmi3ExitInitializationMode": frozenset({"InitializationMode"}),
        "fmi3Terminate": frozenset({"StepComplete", "ReconfigurationMode"}),
        "fmi3GetDirectionalDerivative": _F3_READABLE,
        "fmi3GetAdjointDerivative": _F3_READABLE,
        "fmi3GetOutputDerivatives": frozenset({"StepComplete", "Terminated"}),
        "fmi3EnterConfigurationMode": frozenset({"Instantiated", "StepComplete"}),
        "fmi3ExitConfigurationMode": frozenset({"ConfigurationMode", "ReconfigurationMode"}),
        "fmi3DoStep": frozenset({"StepComplete"}),
        "fmi3GetNumberOfVariableDependencies": _F3_SETABLE,
        "fmi3GetVariableDependencies": _F3_SETABLE,
    }
    for t in FMI3_ALL_TYPES:
        a[f"fmi3Get{t}"] = _F3_READABLE
        a[f"fmi3Set{t}"] = _F3_WRITABLE
    for f in ("GetFMUState", "SetFMUState", "FreeFMUState", "SerializedFMUStateSize", "SerializeFMUState"):
        a["fmi3" + f] = _F3_SETABLE
    a["fmi3DeserializeFMUState"] = _F3_SETABLE
    for name in FMI3_UNSUPPORTED_FUNCTIONS:
        a[name] = _F3_LIVE
    return a


FMI3_ALLOWED = _fmi3_allowed()
