"""Misuse of the FMU's two C ABIs through ctypes (fmu_ctypes), FMI 2.0 and FMI 3.0.

1. Every call the state machine forbids, in every state an instance can reach, returns Error and
   logs "Illegal call sequence"; every allowed call does not (the tables are `FMI2_ALLOWED` and
   `FMI3_ALLOWED` in fmu_ctypes, after the standards' call tables).
2. Bad arguments (NULL or stale instances, NULL arrays, NULL out-parameters, unknown value
   references, wrong types, bad step sizes and communication points, bad FMU states and bytes,
   bad instantiation arguments) return the documented status and log why; afterwards the
   instance can still be freed, and reset where the standard allows it.
3. Non-finite or out-of-range inputs discard the step: τ (read back) stays finite and within
   the URDF effort limits.
4. The fuzz driver (fmu_fuzz.py) runs 10⁵ random call sequences per FMI version in two child
   processes, so that a crash fails this test with the seed and the last call instead of
   killing pytest.

The FMUs are those of `cargo xtask fmu`; a missing one fails the test.
"""

from __future__ import annotations

import ctypes
import json
import math
import os
import random
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from ctypes import byref, c_bool, c_char_p, c_double, c_int, c_int32, c_size_t, c_uint, c_uint8
from ctypes import c_void_p as c_ptr
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

import fmu_ctypes as fc
from conftest import fmu_path
from fmu_ctypes import DISCARD, ERROR, ILLEGAL, OK, Binding, Fmi2, Fmi3

STEP = 0.001
FUZZ = Path(__file__).resolve().parent / "fmu_fuzz.py"


@pytest.fixture(scope="module")
def opened(tmp_path_factory: pytest.TempPathFactory) -> Callable[[int], Binding]:
    """Loads the FMU of a version once per module (each from its own extracted copy)."""
    cache: dict[int, Binding] = {}

    def get(version: int) -> Binding:
        if version not in cache:
            cache[version] = fc.open_fmu(fmu_path(version), tmp_path_factory.mktemp(f"fmi{version}"))
        return cache[version]

    return get


@pytest.fixture(scope="module")
def fmu(fmi_version: int, opened: Callable[[int], Binding]) -> Binding:
    return opened(fmi_version)


def fmi2(b: Binding) -> Fmi2:
    assert isinstance(b, Fmi2), f"an FMI 2.0 call on the FMI {b.fmi_version} binding"
    return b


def fmi3(b: Binding) -> Fmi3:
    assert isinstance(b, Fmi3), f"an FMI 3.0 call on the FMI {b.fmi_version} binding"
    return b


def expect(b: Binding, mark: int, status: int | None, expected: int | None, *needles: str) -> None:
    """`status` is `expected`, and messages logged since `mark` contain every needle."""
    text = b.log.text(mark)
    if expected is not None:
        got = fc.STATUS_NAMES[status] if status is not None and 0 <= status < 6 else status
        assert status == expected, f"status {got}, expected {fc.STATUS_NAMES[expected]}; log:\n{text}"
    for n in needles:
        assert n in text, f"no message containing {n!r}; log:\n{text or '(nothing)'}"
    assert all(r.format_ok for r in b.log.since(mark)), "an FMI 2 message came with a format other than %s"


def call(b: Binding, f: Callable[[], int | None], expected: int | None, *needles: str) -> None:
    mark = b.log.mark()
    expect(b, mark, f(), expected, *needles)


def freed(b: Binding, c: int) -> bool:
    """Frees `c`; True if the FMU did (it refuses, logging why, only in a state the table forbids)."""
    mark = b.log.mark()
    b.free(c)
    return ILLEGAL not in b.log.text(mark)


def check_tau(b: Binding, c: int, where: str) -> list[float]:
    status, tau = b.tau(c)
    assert status == OK, f"{where}: reading tau: {fc.STATUS_NAMES[status]}\n{b.log.text()}"
    for j, (t, limit) in enumerate(zip(tau, b.efforts, strict=True)):
        assert math.isfinite(t) and abs(t) <= limit + 1e-9, f"{where}: tau[{j + 1}] = {t}, limit {limit}"
    return tau


def steps(b: Binding, c: int, n: int, t0: float = 0.0) -> float:
    t = t0
    for _ in range(n):
        b.require(b.do_step(c, t, STEP), f"step at {t}")
        t += STEP
    return t


# ------------------------------------------------------------------------------------------
# Instances in every reachable state, and one valid call of every function.
# ------------------------------------------------------------------------------------------


@dataclass
class Ctx:
    """Arguments prepared while the calls that make them were still legal."""

    state: int | None  # an FMU state of the instance
    blob: bytes  # a serialized FMU state of the instance


def prepared(b: Binding, state: str) -> tuple[int, Ctx]:
    """A new instance in `state` (a name of FMI2_STATES / FMI3_STATES) at time 0."""
    c = b.instantiate(f"in-{state}")
    assert c is not None, b.log.text()
    status, s = b.get_state(c)
    b.require(status, "get state")
    assert s is not None
    ctx = Ctx(s, b.serialized(c, s))
    if state == "Instantiated":
        return c, ctx
    if state == "ConfigurationMode":
        b.require(fmi3(b).lib.fmi3EnterConfigurationMode(c), "enter configuration mode")
        return c, ctx
    b.require(b.start(c), "start")
    if state == "InitializationMode":
        return c, ctx
    b.require(b.exit_init(c), "exit initialization")
    if state == "StepComplete":
        return c, ctx
    if state == "StepFailed":
        b.require(b.set_real(c, [b.info.vr("q[1]")], [math.nan]), "set q[1] = NaN")
        assert b.do_step(c, 0.0, STEP) == DISCARD, b.log.text()
        return c, ctx
    if state == "ReconfigurationMode":
        b.require(fmi3(b).lib.fmi3EnterConfigurationMode(c), "enter reconfiguration mode")
        return c, ctx
    assert state == "Terminated"
    b.require(b.terminate(c), "terminate")
    return c, ctx


def _zeroed(argtype: Any) -> Any:
    """A zeroed buffer this test owns, big enough for a few values, as `argtype`."""
    return ctypes.cast((c_uint8 * 256)(), argtype)


def fmi2_calls(b: Fmi2) -> dict[str, Callable[[int | None, Ctx], int | None]]:
    """One call with valid arguments of every fmi2 function that takes an instance."""
    lib = b.lib
    t, q1 = fc.vr_array([b.info.vr("time")]), fc.vr_array([b.info.vr("q[1]")])
    request, pre = fc.vr_array([b.info.vr("impact.request")]), fc.vr_array([b.info.vr("preconfigure")])
    urdf = fc.vr_array([b.info.vr("urdf")])
    tau1 = fc.vr_array([b.info.vr("tau[1]")])
    d1, i1 = (c_double * 1)(), (c_int * 1)(1)

    calls: dict[str, Callable[[int | None, Ctx], int | None]] = {
        "fmi2SetDebugLogging": lambda c, x: lib.fmi2SetDebugLogging(c, 0, 0, None),
        "fmi2SetupExperiment": lambda c, x: lib.fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0),
        "fmi2EnterInitializationMode": lambda c, x: lib.fmi2EnterInitializationMode(c),
        "fmi2ExitInitializationMode": lambda c, x: lib.fmi2ExitInitializationMode(c),
        "fmi2Terminate": lambda c, x: lib.fmi2Terminate(c),
        "fmi2Reset": lambda c, x: lib.fmi2Reset(c),
        "fmi2GetReal": lambda c, x: lib.fmi2GetReal(c, t, 1, (c_double * 1)()),
        "fmi2GetInteger": lambda c, x: lib.fmi2GetInteger(c, request, 1, (c_int * 1)()),
        "fmi2GetBoolean": lambda c, x: lib.fmi2GetBoolean(c, pre, 1, (c_int * 1)()),
        "fmi2GetString": lambda c, x: lib.fmi2GetString(c, urdf, 1, (c_char_p * 1)()),
        "fmi2SetReal": lambda c, x: lib.fmi2SetReal(c, q1, 1, fc.real_array([0.0])),
        "fmi2SetInteger": lambda c, x: lib.fmi2SetInteger(c, request, 1, fc.int_array([0])),
        "fmi2SetBoolean": lambda c, x: lib.fmi2SetBoolean(c, pre, 1, fc.int_array([0])),
        "fmi2SetString": lambda c, x: lib.fmi2SetString(c, urdf, 1, fc.string_array([b"panda.urdf"])),
        **state_calls(b),
        "fmi2GetDirectionalDerivative": lambda c, x: lib.fmi2GetDirectionalDerivative(c, tau1, 1, q1, 1, d1, d1),
        "fmi2SetRealInputDerivatives": lambda c, x: lib.fmi2SetRealInputDerivatives(c, q1, 1, i1, d1),
        "fmi2GetRealOutputDerivatives": lambda c, x: lib.fmi2GetRealOutputDerivatives(c, tau1, 1, i1, d1),
        "fmi2DoStep": lambda c, x: lib.fmi2DoStep(c, 0.0, STEP, 1),
        "fmi2CancelStep": lambda c, x: lib.fmi2CancelStep(c),
        "fmi2GetStatus": lambda c, x: lib.fmi2GetStatus(c, fc.FMI2_DO_STEP_STATUS, byref(c_int())),
        "fmi2GetRealStatus": lambda c, x: lib.fmi2GetRealStatus(c, fc.FMI2_LAST_SUCCESSFUL_TIME, byref(c_double())),
        "fmi2GetIntegerStatus": lambda c, x: lib.fmi2GetIntegerStatus(c, fc.FMI2_DO_STEP_STATUS, byref(c_int())),
        "fmi2GetBooleanStatus": lambda c, x: lib.fmi2GetBooleanStatus(c, fc.FMI2_TERMINATED, byref(c_int())),
        "fmi2GetStringStatus": lambda c, x: lib.fmi2GetStringStatus(c, fc.FMI2_DO_STEP_STATUS, byref(c_char_p())),
        "fmi2FreeInstance": lambda c, x: lib.fmi2FreeInstance(c),
    }
    for name in fc.FMI2_MODEL_EXCHANGE_FUNCTIONS:
        calls[name] = with_zeroed_args(lib, name, fc.FMI2_SIGNATURES[name][1][1:])
    return calls


def state_calls(b: Binding) -> dict[str, Callable[[int | None, Ctx], int | None]]:
    """One valid call of each FMU-state function, through the binding's own wrappers."""
    fn = b.state_fn
    return {
        fn["Get"]: lambda c, x: b.get_state(c)[0],
        fn["Set"]: lambda c, x: b.set_state(c, x.state),
        fn["Free"]: lambda c, x: b.free_state(c, x.state)[0],
        fn["Size"]: lambda c, x: b.state_size(c, x.state)[0],
        fn["Serialize"]: lambda c, x: b.serialize(c, x.state, 65536)[0],
        fn["Deserialize"]: lambda c, x: b.deserialize(c, x.blob)[0],
    }


def with_zeroed_args(lib: ctypes.CDLL, name: str, argtypes: list[Any]) -> Callable[[int | None, Ctx], int | None]:
    """A call of `name` with zero scalars and zeroed buffers this test owns as arguments."""
    f = getattr(lib, name)

    def run(c: int | None, x: Ctx) -> int | None:
        args = [
            1
            if a is c_int
            else 0
            if a in (c_size_t, c_uint)
            else 0.0
            if a is c_double
            else False
            if a is c_bool
            else _zeroed(a)
            for a in argtypes
        ]
        result: int | None = f(c, *args)
        return result

    return run


def typed_call(lib: ctypes.CDLL, name: str, r: Any, values: Any) -> Callable[[int | None, Ctx], int | None]:
    """fmi3Get/Set<Type>(c, r, 1, values, 1)."""
    f = getattr(lib, name)

    def run(c: int | None, x: Ctx) -> int | None:
        result: int | None = f(c, r, 1, values, 1)
        return result

    return run


def fmi3_calls(b: Fmi3) -> dict[str, Callable[[int | None, Ctx], int | None]]:
    """One call with valid arguments of every fmi3 function that takes an instance."""
    lib = b.lib
    vr = {
        "Float64": b.info.vr("time"),
        "Int32": b.info.vr("impact.request"),
        "Boolean": b.info.vr("preconfigure"),
        "String": b.info.vr("urdf"),
    }
    set_values: dict[str, Any] = {
        "Float64": fc.real_array([0.0]),
        "Int32": (c_int32 * 1)(0),
        "Boolean": fc.bool_array([False]),
        "String": fc.string_array([b"panda.urdf"]),
    }
    q1, tau1 = fc.vr_array([b.info.vr("q[1]")]), fc.vr_array([b.info.vr("tau[1]")])
    d1 = (c_double * 1)()
    flags = [c_bool() for _ in range(3)]

    def step(c: int | None, x: Ctx) -> int:
        return lib.fmi3DoStep(c, 0.0, STEP, True, *[byref(f) for f in flags], byref(c_double()))

    calls: dict[str, Callable[[int | None, Ctx], int | None]] = {
        "fmi3SetDebugLogging": lambda c, x: lib.fmi3SetDebugLogging(c, False, 0, None),
        "fmi3EnterInitializationMode": lambda c, x: lib.fmi3EnterInitializationMode(c, False, 0.0, 0.0, False, 0.0),
        "fmi3ExitInitializationMode": lambda c, x: lib.fmi3ExitInitializationMode(c),
        "fmi3Terminate": lambda c, x: lib.fmi3Terminate(c),
        "fmi3Reset": lambda c, x: lib.fmi3Reset(c),
        "fmi3GetBinary": lambda c, x: lib.fmi3GetBinary(
            c, fc.vr_array([vr["Float64"]]), 1, (c_size_t * 1)(), (fc.FMI3_BINARY * 1)(), 1
        ),
        "fmi3SetBinary": lambda c, x: lib.fmi3SetBinary(
            c, fc.vr_array([vr["Float64"]]), 1, (c_size_t * 1)(0), (fc.FMI3_BINARY * 1)(), 1
        ),
        "fmi3GetClock": lambda c, x: lib.fmi3GetClock(c, fc.vr_array([vr["Float64"]]), 1, (c_bool * 1)()),
        "fmi3SetClock": lambda c, x: lib.fmi3SetClock(c, fc.vr_array([vr["Float64"]]), 1, (c_bool * 1)()),
        "fmi3GetNumberOfVariableDependencies": lambda c, x: lib.fmi3GetNumberOfVariableDependencies(
            c, tau1[0], byref(c_size_t())
        ),
        "fmi3GetVariableDependencies": lambda c, x: lib.fmi3GetVariableDependencies(
            c, tau1[0], (c_size_t * 1)(), (c_uint * 1)(), (c_size_t * 1)(), (c_int * 1)(), 0
        ),
        **state_calls(b),
        "fmi3GetDirectionalDerivative": lambda c, x: lib.fmi3GetDirectionalDerivative(c, tau1, 1, q1, 1, d1, 1, d1, 1),
        "fmi3GetAdjointDerivative": lambda c, x: lib.fmi3GetAdjointDerivative(c, tau1, 1, q1, 1, d1, 1, d1, 1),
        "fmi3EnterConfigurationMode": lambda c, x: lib.fmi3EnterConfigurationMode(c),
        "fmi3ExitConfigurationMode": lambda c, x: lib.fmi3ExitConfigurationMode(c),
        "fmi3GetOutputDerivatives": lambda c, x: lib.fmi3GetOutputDerivatives(c, tau1, 1, (c_int32 * 1)(1), d1, 1),
        "fmi3DoStep": step,
        "fmi3FreeInstance": lambda c, x: lib.fmi3FreeInstance(c),
    }
    for t, ctype in fc.FMI3_VALUE_TYPES.items():
        r = fc.vr_array([vr.get(t, vr["Float64"])])
        calls[f"fmi3Get{t}"] = typed_call(lib, f"fmi3Get{t}", r, (ctype * 1)())
        calls[f"fmi3Set{t}"] = typed_call(lib, f"fmi3Set{t}", r, set_values.get(t, (ctype * 1)()))
    for name in fc.FMI3_UNSUPPORTED_FUNCTIONS:
        calls[name] = with_zeroed_args(lib, name, fc.FMI3_SIGNATURES[name][1][1:])
    return calls


def calls_of(b: Binding) -> dict[str, Callable[[int | None, Ctx], int | None]]:
    return fmi2_calls(b) if isinstance(b, Fmi2) else fmi3_calls(fmi3(b))


def allowed_of(b: Binding) -> dict[str, frozenset[str]]:
    return fc.FMI2_ALLOWED if isinstance(b, Fmi2) else fc.FMI3_ALLOWED


def states_of(b: Binding) -> tuple[str, ...]:
    return fc.FMI2_STATES if isinstance(b, Fmi2) else fc.FMI3_STATES


# ------------------------------------------------------------------------------------------
# 1. The state machine.
# ------------------------------------------------------------------------------------------


def test_every_function_of_the_header_is_exported(fmu: Binding) -> None:
    assert fmu.missing == []
    names = calls_of(fmu)
    assert set(names) | {f"{fmu.prefix}{n}" for n in ("GetVersion", "GetTypesPlatform")} >= set(allowed_of(fmu))


def test_shipped_urdf_and_variables(fmu: Binding) -> None:
    """The limits τ is checked against are the shipped URDF's, the Panda's (87, ..., 12 N·m)."""
    assert fmu.efforts == list(fc.PANDA_EFFORTS)
    assert fmu.info.variables["tau[1]"].causality == "output"
    assert fmu.info.vrs("time", "q[1]") == [0, 1]


def test_version_and_platform(fmu: Binding) -> None:
    if isinstance(fmu, Fmi2):
        assert fmu.lib.fmi2GetVersion() == b"2.0"
        assert fmu.lib.fmi2GetTypesPlatform() == b"default"
    else:
        assert fmu.lib.fmi3GetVersion() == b"3.0"


STATE_CASES = [(2, s) for s in fc.FMI2_STATES] + [(3, s) for s in fc.FMI3_STATES]


@pytest.mark.parametrize("version,state", STATE_CASES, ids=[f"fmi{v}-{s}" for v, s in STATE_CASES])
def test_state_machine(opened: Callable[[int], Binding], version: int, state: str) -> None:
    """Every function in `state`: Error + "Illegal call sequence (in state ...)" exactly where
    the table forbids it. The instance can be freed afterwards."""
    fmu = opened(version)
    allowed = allowed_of(fmu)
    shown = "StepMode" if isinstance(fmu, Fmi3) and state == "StepComplete" else state
    wrong = []
    for name, f in calls_of(fmu).items():
        c, ctx = prepared(fmu, state)
        mark = fmu.log.mark()
        status = f(c, ctx)
        text = fmu.log.text(mark)
        if state not in allowed[name]:
            if (status is not None and status != ERROR) or f"{name}: {ILLEGAL} (in state {shown})" not in text:
                wrong.append(f"{name}: forbidden, got {status} {text!r}")
        elif ILLEGAL in text:
            wrong.append(f"{name}: allowed, got {text!r}")
        if name != f"{fmu.prefix}FreeInstance":
            assert freed(fmu, c), f"{name} in {state}: the instance could not be freed afterwards"
    assert not wrong, f"in {state}:\n" + "\n".join(wrong)


def test_do_step_and_get_before_initialization(fmu: Binding) -> None:
    c = fmu.instantiate()
    assert c is not None
    call(fmu, lambda: fmu.do_step(c, 0.0, STEP), ERROR, f"{fmu.prefix}DoStep: {ILLEGAL} (in state Instantiated)")
    c = fmu.instantiate()
    assert c is not None
    call(fmu, lambda: fmu.get_real(c, [0])[0], ERROR, ILLEGAL, "in state Instantiated")
    assert freed(fmu, c)


def test_parameter_after_initialization(fmu: Binding) -> None:
    c = fmu.initialized()
    alpha = fmu.info.vr("alpha")
    call(fmu, lambda: fmu.set_real(c, [alpha], [0.5]), ERROR, "variable alpha cannot be set", "fixed parameter")
    status, [value] = fmu.get_real(c, [alpha])
    assert (status, value) == (OK, 1.0), "the parameter kept its value"
    call(fmu, lambda: fmu.set_string(c, [fmu.info.vr("urdf")], [b"other.urdf"]), ERROR, ILLEGAL)
    assert freed(fmu, c)


def test_exit_initialization_twice_and_terminate_twice(fmu: Binding) -> None:
    c = fmu.initialized()
    call(fmu, lambda: fmu.exit_init(c), ERROR, f"{fmu.prefix}ExitInitializationMode: {ILLEGAL}")
    assert freed(fmu, c)
    c = fmu.initialized()
    call(fmu, lambda: fmu.terminate(c), OK)
    call(fmu, lambda: fmu.terminate(c), ERROR, f"{fmu.prefix}Terminate: {ILLEGAL} (in state Terminated)")
    assert freed(fmu, c)


# ------------------------------------------------------------------------------------------
# 2. Bad instances.
# ------------------------------------------------------------------------------------------


def test_double_free_and_calls_after_free(fmu: Binding) -> None:
    c = fmu.initialized()
    steps(fmu, c, 3)
    fmu.free(c)
    mark = fmu.log.mark()
    fmu.free(c)
    fmu.free(None)
    calls = calls_of(fmu)
    ctx = Ctx(None, b"")
    for name, f in calls.items():
        status = f(c, ctx)
        assert status in (None, ERROR), f"{name} on a freed instance: {status}"
    assert fmu.log.since(mark) == [], "a freed instance has no logger any more"


def test_null_and_foreign_instances(fmu: Binding) -> None:
    """NULL, a buffer that is no instance, and an instance of the other FMI version (the binary
    exports both) are all Error, without touching them."""
    other = fmu.initialized("other")
    ctx = Ctx(None, b"")
    garbage = (c_uint8 * 4096)(*range(256), *range(256))
    foreign = foreign_instance(fmu)
    assert foreign is not None
    mark = fmu.log.mark()
    for name, f in calls_of(fmu).items():
        for label, c in (("NULL", None), ("garbage", ctypes.addressof(garbage)), ("other version", foreign)):
            status = f(c, ctx)
            assert status in (None, ERROR), f"{name} with a {label} instance: {status}"
    assert fmu.log.since(mark) == []
    assert list(garbage) == [*range(256), *range(256), *[0] * (4096 - 512)], "the FMU wrote into the buffer"
    check_tau(fmu, other, "the live instance after the bad calls")
    assert freed(fmu, other)
    free_foreign(fmu, foreign)


def foreign_instance(b: Binding) -> int | None:
    """An instance made through the other FMI version's functions of the same binary."""
    lib = b.lib
    if isinstance(b, Fmi2):
        f = lib.fmi3InstantiateCoSimulation
        f.restype, f.argtypes = fc.FMI3_SIGNATURES["fmi3InstantiateCoSimulation"]
        p: int | None = f(
            b"x",
            b.info.token.encode(),
            None,
            0,
            0,
            0,
            0,
            None,
            0,
            None,
            fc.FMI3_LOG_MESSAGE(),
            fc.FMI3_INTERMEDIATE_UPDATE(),
        )
        return p
    f = lib.fmi2Instantiate
    f.restype, f.argtypes = fc.FMI2_SIGNATURES["fmi2Instantiate"]
    cb = fc.Fmi2CallbackFunctions()
    p = f(b"x", fc.FMI2_CO_SIMULATION, b.info.token.encode(), None, byref(cb), 0, 0)
    return p


def free_foreign(b: Binding, p: int) -> None:
    name = "fmi3FreeInstance" if isinstance(b, Fmi2) else "fmi2FreeInstance"
    f = getattr(b.lib, name)
    f.restype, f.argtypes = None, [c_ptr]
    f(p)


# ------------------------------------------------------------------------------------------
# 3. Bad arrays, out-parameters, value references and types.
# ------------------------------------------------------------------------------------------


def getters_setters(b: Binding) -> list[tuple[str, str, Any, int]]:
    """(function, direction, value ctype, a value reference of that type) of the four types."""
    if isinstance(b, Fmi2):
        types = [("Real", c_double, "q[1]"), ("Integer", c_int, "impact.request"), ("Boolean", c_int, "preconfigure")]
        types.append(("String", c_char_p, "urdf"))
        return [(f"fmi2{d}{t}", d, ct, b.info.vr(v)) for t, ct, v in types for d in ("Get", "Set")]
    types3 = [("Float64", c_double, "q[1]"), ("Int32", c_int32, "impact.request"), ("Boolean", c_bool, "preconfigure")]
    types3.append(("String", c_char_p, "urdf"))
    return [(f"fmi3{d}{t}", d, ct, b.info.vr(v)) for t, ct, v in types3 for d in ("Get", "Set")]


def value_call(b: Binding, name: str, c: int, vrs: Any, n: int, values: Any, n_values: int | None = None) -> int:
    f = getattr(b.lib, name)
    if isinstance(b, Fmi2):
        return int(f(c, vrs, n, values))
    return int(f(c, vrs, n, values, n if n_values is None else n_values))


def test_null_arrays(fmu: Binding) -> None:
    vr_name, value_name = ("vr", "value") if isinstance(fmu, Fmi2) else ("valueReferences", "values")
    for name, _, ctype, vr in getters_setters(fmu):
        for vrs, values, missing in ((None, (ctype * 1)(), vr_name), (fc.vr_array([vr]), None, value_name)):
            c = fmu.initialized()
            mark = fmu.log.mark()
            expect(fmu, mark, value_call(fmu, name, c, vrs, 1, values), ERROR, f"{missing} is NULL (for 1 values)")
            assert freed(fmu, c)
        c = fmu.initialized()
        expect(fmu, fmu.log.mark(), value_call(fmu, name, c, None, 0, None), OK)
        assert freed(fmu, c)
    c = fmu.initialized()
    call(
        fmu,
        lambda: getattr(fmu.lib, f"{fmu.prefix}SetDebugLogging")(c, 1, 1, None),
        ERROR,
        "categories is NULL (for 1 values)",
    )
    assert freed(fmu, c)


def test_null_out_parameters(fmu: Binding) -> None:
    lib, p = fmu.lib, fmu.prefix
    word = "FMUstate" if isinstance(fmu, Fmi2) else "FMUState"
    cases: list[tuple[str, Callable[[int, int], int], str]] = [
        ("get state", lambda c, s: getattr(lib, f"{p}Get{word}")(c, None), f"{word} is NULL"),
        ("free state", lambda c, s: getattr(lib, f"{p}Free{word}")(c, None), f"{word} is NULL"),
        ("state size", lambda c, s: getattr(lib, f"{p}Serialized{word}Size")(c, s, None), "size is NULL"),
        ("set NULL state", lambda c, s: getattr(lib, f"{p}Set{word}")(c, None), f"{word} is NULL"),
        ("serialize NULL state", lambda c, s: getattr(lib, f"{p}Serialize{word}")(c, None, None, 0), f"{word} is NULL"),
        (
            "serialize into NULL",
            lambda c, s: getattr(lib, f"{p}Serialize{word}")(c, s, None, 100000),
            "serializedState is NULL",
        ),
    ]
    if isinstance(fmu, Fmi2):
        blob = fc.byte_buffer(b"{}")
        cases += [
            ("deserialize into NULL", lambda c, s: lib.fmi2DeSerializeFMUstate(c, blob, 2, None), "FMU state"),
            (
                "deserialize from NULL",
                lambda c, s: lib.fmi2DeSerializeFMUstate(c, None, 9, byref(c_ptr())),
                "serializedState is NULL (for 9 values)",
            ),
        ]
        for kind in ("", "Real", "Integer", "Boolean", "String"):
            cases.append((f"Get{kind}Status", status_with_null(lib, f"fmi2Get{kind}Status"), "value is NULL"))
    else:
        b3 = fmi3(fmu)
        for i, what in enumerate(("eventHandlingNeeded", "terminateSimulation", "earlyReturn", "lastSuccessfulTime")):
            cases.append((f"DoStep {what}", do_step_with_null(b3, i), f"{what} is NULL"))
        cases.append(
            ("dependencies", lambda c, s: lib.fmi3GetNumberOfVariableDependencies(c, 25, None), "nDependencies is NULL")
        )
    for what, f, needle in cases:
        c = fmu.initialized()
        status, s = fmu.get_state(c)
        assert status == OK and s is not None
        mark = fmu.log.mark()
        expect(fmu, mark, f(c, s), ERROR, needle)
        assert freed(fmu, c), what


def do_step_with_null(b: Fmi3, which: int) -> Callable[[int, int], int]:
    """fmi3DoStep with its out-parameter `which` NULL."""

    def run(c: int, s: int) -> int:
        outs: list[Any] = [byref(c_bool()) for _ in range(3)] + [byref(c_double())]
        outs[which] = None
        return int(b.lib.fmi3DoStep(c, 0.0, STEP, True, *outs))

    return run


def status_with_null(lib: ctypes.CDLL, name: str) -> Callable[[int, int], int]:
    """fmi2Get<Kind>Status(c, fmi2LastSuccessfulTime, NULL)."""
    f = getattr(lib, name)

    def run(c: int, s: int) -> int:
        return int(f(c, fc.FMI2_LAST_SUCCESSFUL_TIME, None))

    return run


def test_unknown_value_references(fmu: Binding) -> None:
    count = fmu.info.count
    for name, _, ctype, _ in getters_setters(fmu):
        for vr in (count, 2**32 - 1):
            c = fmu.initialized()
            values = (ctype * 1)(b"panda.urdf") if ctype is c_char_p and "Set" in name else (ctype * 1)()
            mark = fmu.log.mark()
            status = value_call(fmu, name, c, fc.vr_array([vr]), 1, values)
            expect(fmu, mark, status, ERROR, f"unknown value reference {vr} (expected 0..={count - 1})")
            assert freed(fmu, c)


def test_wrong_types_and_causalities(fmu: Binding) -> None:
    real, integer = ("Real", "Integer") if isinstance(fmu, Fmi2) else ("Float64", "Int32")
    p = fmu.prefix
    cases: list[tuple[str, str, Any, str]] = [
        (f"{p}Get{integer}", "q[1]", c_int, f"variable q[1] is {real}, not {integer}"),
        (f"{p}Set{real}", "impact.request", c_double, f"variable impact.request is {integer}, not {real}"),
        (f"{p}GetBoolean", "tau[1]", c_int if p == "fmi2" else c_bool, f"variable tau[1] is {real}, not Boolean"),
        (f"{p}GetString", "alpha", c_char_p, f"variable alpha is {real}, not String"),
        (f"{p}Get{real}", "urdf", c_double, f"variable urdf is String, not {real}"),
        (f"{p}Set{real}", "tau[1]", c_double, "variable tau[1] cannot be set: an output"),
        (f"{p}Set{real}", "time", c_double, "variable time cannot be set: the independent variable"),
    ]
    if isinstance(fmu, Fmi3):
        for t, ctype in fc.FMI3_VALUE_TYPES.items():
            if t not in ("Float64", "Int32", "Boolean", "String"):
                cases.append((f"fmi3Get{t}", "q[1]", ctype, f"variable q[1] is Float64, not {t}"))
                cases.append((f"fmi3Set{t}", "impact.request", ctype, f"variable impact.request is Int32, not {t}"))
    for name, var, ctype, needle in cases:
        c = fmu.initialized()
        values = (ctype * 1)(b"x") if ctype is c_char_p and "Set" in name else (ctype * 1)()
        mark = fmu.log.mark()
        expect(fmu, mark, value_call(fmu, name, c, fc.vr_array([fmu.info.vr(var)]), 1, values), ERROR, needle)
        assert freed(fmu, c)
    if isinstance(fmu, Fmi3):
        c = fmu.initialized()
        q = fmu.info.vr("time")
        call(
            fmu,
            lambda: fmu.lib.fmi3GetBinary(c, fc.vr_array([q]), 1, (c_size_t * 1)(), (fc.FMI3_BINARY * 1)(), 1),
            ERROR,
            "variable time is Float64, not Binary",
        )
        assert freed(fmu, c)
        c = fmu.initialized()
        call(fmu, lambda: fmu.lib.fmi3GetClock(c, fc.vr_array([q]), 1, (c_bool * 1)()), ERROR, "not Clock")
        assert freed(fmu, c)
        c = fmu.initialized()
        call(
            fmu,
            lambda: value_call(fmu, "fmi3GetFloat64", c, fc.vr_array([q]), 1, (c_double * 2)(), 2),
            ERROR,
            "nValues: expected nValueReferences = 1",
            "received 2",
        )
        assert freed(fmu, c)


def test_debug_logging_categories(fmu: Binding) -> None:
    c = fmu.instantiate()
    assert c is not None
    f = getattr(fmu.lib, f"{fmu.prefix}SetDebugLogging")
    call(fmu, lambda: f(c, 1, 2, fc.string_array([b"logEvents", b"logStatusError"])), OK)
    call(
        fmu,
        lambda: f(c, 1, 1, fc.string_array([b"bogus"])),
        ERROR,
        'categories[0]: expected logStatusWarning, logStatusDiscard, logStatusError or logEvents, received "bogus"',
    )
    assert freed(fmu, c)


# ------------------------------------------------------------------------------------------
# 4. Steps: step sizes, communication points, stop time.
# ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("h", [0.0, -0.0, -STEP, math.nan, math.inf, -math.inf], ids=str)
def test_bad_step_sizes(fmu: Binding, h: float) -> None:
    c = fmu.initialized()
    steps(fmu, c, 2)
    call(fmu, lambda: fmu.do_step(c, 2 * STEP, h), ERROR, "communicationStepSize must be finite and > 0, received")
    recover(fmu, c)


def recover(b: Binding, c: int) -> None:
    """After an Error: reset, initialize and step again, then free."""
    call(b, lambda: b.reset(c), OK)
    b.require(b.start(c), "start after reset")
    b.require(b.exit_init(c), "exit initialization after reset")
    steps(b, c, 2)
    check_tau(b, c, "after reset")
    assert freed(b, c)


def test_wrong_communication_point(fmu: Binding) -> None:
    c = fmu.initialized()
    call(fmu, lambda: fmu.do_step(c, 0.5, STEP), ERROR, "currentCommunicationPoint: expected 0, received 0.5")
    recover(fmu, c)
    c = fmu.initialized()
    steps(fmu, c, 1)
    call(fmu, lambda: fmu.do_step(c, 0.0, STEP), ERROR, "currentCommunicationPoint: expected 0.001, received 0")
    recover(fmu, c)
    c = fmu.initialized()
    call(fmu, lambda: fmu.do_step(c, math.nan, STEP), ERROR, "currentCommunicationPoint: expected 0, received NaN")
    assert freed(fmu, c)


def test_stop_time_and_start_time(fmu: Binding) -> None:
    c = fmu.initialized(stop=2 * STEP)
    steps(fmu, c, 2)
    call(fmu, lambda: fmu.do_step(c, 2 * STEP, STEP), ERROR, "passes stopTime = 0.002")
    recover(fmu, c)
    c = fmu.initialized(stop=1.0)
    call(fmu, lambda: fmu.do_step(c, 0.0, 1e300), ERROR, "passes stopTime = 1")
    assert freed(fmu, c)
    for start, stop, needle in (
        (math.nan, None, "startTime must be finite"),
        (1.0, 0.5, "stopTime must be >= startTime"),
    ):
        fresh = fmu.instantiate()
        assert fresh is not None
        expect(fmu, fmu.log.mark(), fmu.start(fresh, start, stop), ERROR, needle)
        assert freed(fmu, fresh)


def test_time_reads_back_and_last_successful_time(fmu: Binding) -> None:
    c = fmu.initialized(start=0.25)
    assert fmu.time(c) == 0.25
    t = steps(fmu, c, 5, 0.25)
    assert math.isclose(fmu.time(c), t, rel_tol=1e-12)
    if isinstance(fmu, Fmi2):
        assert fmu.last_successful_time(c) == (OK, fmu.time(c))
    else:
        status, event, term, early, last = fmi3(fmu).step(c, fmu.time(c), STEP)
        assert (status, event, term, early) == (OK, False, False, False)
        assert math.isclose(last, t + STEP, rel_tol=1e-12)
    assert freed(fmu, c)


# ------------------------------------------------------------------------------------------
# 5. FMU states.
# ------------------------------------------------------------------------------------------


def test_bad_fmu_state_pointers(fmu: Binding) -> None:
    word = "FMUstate" if isinstance(fmu, Fmi2) else "FMUState"
    not_live = f"{word} is not a live state of this instance"
    c = fmu.initialized("a")
    other = fmu.initialized("b")
    _, theirs = fmu.get_state(other)
    _, mine = fmu.get_state(c)
    _, gone = fmu.get_state(c)
    assert fmu.free_state(c, gone) == (OK, None), "freeing sets the pointer to NULL"
    garbage = (c_uint8 * 4096)(*([0xAB] * 4096))
    for label, s in (("another instance's", theirs), ("a freed", gone), ("a garbage", ctypes.addressof(garbage))):
        for what, f in (
            ("set", lambda s=s: fmu.set_state(c, s)),
            ("free", lambda s=s: fmu.free_state(c, s)[0]),
            ("size", lambda s=s: fmu.state_size(c, s)[0]),
            ("serialize", lambda s=s: fmu.serialize(c, s, 65536)[0]),
            ("get into", lambda s=s: fmu.get_state(c, s)[0]),
        ):
            mark = fmu.log.mark()
            expect(fmu, mark, f(), ERROR, not_live)
            call(fmu, lambda: fmu.set_state(c, mine), OK)  # back to StepComplete from Terminated
            assert bytes(garbage) == b"\xab" * 4096, f"{what} with {label} state wrote into it"
    call(fmu, lambda: fmu.free_state(c, None)[0], OK)  # a NULL *FMUstate is ignored
    call(fmu, lambda: fmu.set_state(c, None), ERROR, f"{word} is NULL")
    assert fmu.set_state(c, mine) == OK
    check_tau(fmu, c, "after restoring")
    assert freed(fmu, c) and freed(fmu, other)


def test_serialize_buffer_sizes(fmu: Binding) -> None:
    c = fmu.initialized()
    steps(fmu, c, 10)
    _, s = fmu.get_state(c)
    status, n = fmu.state_size(c, s)
    assert status == OK and n > 100
    call(fmu, lambda: fmu.serialize(c, s, n - 1)[0], ERROR, f"size: expected at least {n} bytes, received {n - 1}")
    assert fmu.set_state(c, s) == OK
    call(fmu, lambda: fmu.serialize(c, s, 0)[0], ERROR, f"size: expected at least {n} bytes, received 0")
    assert fmu.set_state(c, s) == OK
    status, exact = fmu.serialize(c, s, n)
    assert status == OK and len(exact) == n
    status, larger = fmu.serialize(c, s, n + 100)
    assert status == OK and larger == exact + b"\0" * 100
    status, s2 = fmu.deserialize(c, larger)
    assert status == OK, "trailing NULs of a larger buffer are not part of the state"
    assert fmu.set_state(c, s2) == OK
    assert fmu.serialized(c, s2) == exact
    assert freed(fmu, c)


def test_deserialize_garbage(fmu: Binding) -> None:
    c = fmu.initialized()
    steps(fmu, c, 5)
    _, s = fmu.get_state(c)
    good = fmu.serialized(c, s)
    text = good.decode()
    guid = fmu.info.token
    cases = [
        (bytes(range(256)) * 4, "FMU state:"),
        (b"", "FMU state:"),
        (good[: len(good) // 2], "FMU state:"),
        (good[:-1] + b"!", "FMU state:"),
        (text.replace(guid, "{00000000-0000-0000-0000-000000000000}").encode(), "FMU state: expected GUID"),
        (text.replace("preimpact-fmu-state/2", "other/9").encode(), "FMU state: expected format preimpact-fmu-state/2"),
        (text.replace('"clock"', '"clock2"').encode(), "FMU state:"),
        (b"\xff\xfe" + good, "FMU state:"),
    ]
    for data, needle in cases:
        expect(fmu, fmu.log.mark(), fmu.deserialize(c, data)[0], ERROR, needle)
        call(fmu, lambda: fmu.set_state(c, s), OK)
    check_tau(fmu, c, "after the garbage")
    assert freed(fmu, c)


def test_tampered_lifecycle_state(fmu: Binding) -> None:
    """A well-formed serialized state whose lifecycle state this interface cannot resume (or
    that no instance can save) is refused when set; the instance ends in Terminated and can be
    reset and freed."""
    c = fmu.initialized()
    _, s = fmu.get_state(c)
    good = fmu.serialized(c, s).decode()
    assert '"state":"StepComplete"' in good
    resumable = {"Instantiated", "InitializationMode", "StepComplete", "StepFailed", "Terminated"}
    if isinstance(fmu, Fmi2):
        resumable.add("StepCanceled")
    every = (
        "StartAndEnd",
        "Instantiated",
        "InitializationMode",
        "StepComplete",
        "StepInProgress",
        "StepFailed",
        "StepCanceled",
        "Terminated",
        "ConfigurationMode",
        "ReconfigurationMode",
        "EventMode",
    )
    for state in every:
        data = good.replace('"state":"StepComplete"', f'"state":"{state}"').encode()
        mark = fmu.log.mark()
        status, t = fmu.deserialize(c, data)
        expect(fmu, mark, status, OK)
        if state in resumable:
            expect(fmu, fmu.log.mark(), fmu.set_state(c, t), OK)
        else:
            expect(fmu, fmu.log.mark(), fmu.set_state(c, t), ERROR, f"holds the lifecycle state {state}")
            call(fmu, lambda: fmu.do_step(c, 0.0, STEP), ERROR, ILLEGAL, "in state Terminated")
        assert fmu.set_state(c, s) == OK
    steps(fmu, c, 2)
    assert freed(fmu, c)


def _number_paths(o: Any, path: tuple[str | int, ...] = ()) -> Iterator[tuple[str | int, ...]]:
    """The paths of every float in a JSON document."""
    if isinstance(o, dict):
        for k, v in o.items():
            yield from _number_paths(v, (*path, k))
    elif isinstance(o, list):
        for i, v in enumerate(o):
            yield from _number_paths(v, (*path, i))
    elif isinstance(o, float):
        yield path


TAMPER_VALUES = (1e308, -1e308, 1e300, 5e15, -1.0, 0.0, 1e-320, 87.5, -12.5, 3.0)


def test_tampered_numbers_in_serialized_states_never_break_the_limits(fmu: Binding) -> None:
    """1000 serialized states of a running instance with 1-4 of their numbers replaced by
    extreme values: each is refused with a message (Error) or accepted, never Fatal; after
    it, two steps from the restored time give Ok, Discard or Error, and τ (whenever it can be
    read) is finite and within the efforts. The good state then restores the instance."""
    rng = random.Random(20261215)
    c = fmu.initialized()
    assert fmu.set_int(c, [fmu.info.vr("impact.request")], [1]) == OK
    steps(fmu, c, 30)
    _, s = fmu.get_state(c)
    assert s is not None
    good = fmu.serialized(c, s)
    doc = json.loads(good)
    paths = list(_number_paths(doc))
    assert len(paths) > 100, "the state holds the controller's numbers"
    statuses: dict[str, int] = {}
    for trial in range(1000):
        d = json.loads(good)
        for _ in range(rng.randint(1, 4)):
            *head, last = rng.choice(paths)
            o = d
            for k in head:
                o = o[k]
            o[last] = rng.choice(TAMPER_VALUES)
        data = json.dumps(d).encode()
        mark = fmu.log.mark()
        status, t = fmu.deserialize(c, data)
        results = [status]
        if status == OK:
            results.append(fmu.set_state(c, t))
            fmu.free_state(c, t)
            if results[-1] == OK:
                now = fmu.time(c)
                results += [fmu.do_step(c, now, STEP), fmu.do_step(c, fmu.time(c), STEP)]
                status, tau = fmu.tau(c)
                if status == OK:
                    for j, (x, limit) in enumerate(zip(tau, fmu.efforts, strict=True)):
                        assert math.isfinite(x) and abs(x) <= limit, (
                            f"trial {trial}: tau[{j + 1}] = {x} after\n{fmu.log.text(mark)}"
                        )
        assert all(r in (OK, DISCARD, ERROR) for r in results), f"trial {trial}: {results}\n{fmu.log.text(mark)}"
        if ERROR in results:
            assert fmu.log.text(mark), f"trial {trial}: Error without a message"
        key = "/".join(fc.STATUS_NAMES[r] for r in results)
        statuses[key] = statuses.get(key, 0) + 1
        assert fmu.set_state(c, s) == OK, fmu.log.text(mark)
    refused = sum(n for k, n in statuses.items() if "Error" in k)
    assert refused > 100 and statuses.get("OK/OK/OK/OK", 0) > 100, statuses
    steps(fmu, c, 2, fmu.time(c))
    assert freed(fmu, c)


def test_fmu_state_restores_outputs_bit_for_bit(fmu: Binding) -> None:
    c = fmu.initialized()
    assert fmu.set_int(c, [fmu.info.vr("impact.request")], [1]) == OK
    steps(fmu, c, 20)
    _, s = fmu.get_state(c)
    blob = fmu.serialized(c, s)
    t = steps(fmu, c, 20, 0.02)
    _, ref = fmu.tau(c)
    assert fmu.set_state(c, s) == OK
    steps(fmu, c, 20, 0.02)
    assert fmu.tau(c)[1] == ref
    fresh = fmu.instantiate("fresh")
    assert fresh is not None
    status, s2 = fmu.deserialize(fresh, blob)
    assert status == OK and fmu.set_state(fresh, s2) == OK, fmu.log.text()
    assert math.isclose(fmu.time(fresh), 0.02)
    steps(fmu, fresh, 20, 0.02)
    assert fmu.tau(fresh)[1] == ref
    assert math.isclose(fmu.time(fresh), t)
    assert freed(fmu, c) and freed(fmu, fresh)


# ------------------------------------------------------------------------------------------
# 6. Instantiation with bad arguments; functions the FMU does not provide.
# ------------------------------------------------------------------------------------------


def bad_instantiations(b: Binding) -> list[tuple[str, dict[str, Any], str]]:
    if isinstance(b, Fmi2):
        return [
            ("wrong GUID", {"guid": b"{0}"}, "fmuGUID: expected"),
            ("NULL GUID", {"guid": None}, "fmuGUID: expected"),
            (
                "Model Exchange",
                {"fmu_type": fc.FMI2_MODEL_EXCHANGE},
                "fmuType: expected fmi2CoSimulation (1), received 0",
            ),
            ("empty name", {"raw_name": b""}, "instanceName must be a non-empty"),
            ("blank name", {"raw_name": b"  "}, "instanceName must be a non-empty"),
            ("NULL name", {"raw_name": None}, "instanceName must be a non-empty"),
        ]
    return [
        ("wrong token", {"token": b"{0}"}, "instantiationToken: expected"),
        ("NULL token", {"token": None}, "instantiationToken: expected"),
        ("empty name", {"raw_name": b""}, "instanceName must be a non-empty"),
        ("NULL name", {"raw_name": None}, "instanceName must be a non-empty"),
        ("relative path", {"resource_path": b"resources/"}, "resourcePath: expected NULL or an absolute directory"),
        ("a URI as path", {"resource_path": b"file:///tmp/"}, "resourcePath: expected NULL or an absolute directory"),
        ("event mode", {"event_mode_used": True}, "eventModeUsed: expected false"),
    ]


def test_bad_instantiation_arguments(fmu: Binding) -> None:
    for what, kwargs, needle in bad_instantiations(fmu):
        mark = fmu.log.mark()
        c = fmu.instantiate("bad", **kwargs)
        assert c is None, f"{what}: an instance"
        expect(fmu, mark, None, None, needle)
        assert fmu.log.since(mark)[0].status == ERROR
    if isinstance(fmu, Fmi2):
        assert fmu.lib.fmi2Instantiate(b"x", 1, fmu.info.token.encode(), None, None, 0, 0) is None
    else:
        b3 = fmi3(fmu)
        lib, tok, path = b3.lib, b3.info.token.encode(), b3.resource_path.encode()
        for name, extra in (("fmi3InstantiateModelExchange", []), ("fmi3InstantiateScheduledExecution", [None] * 3)):
            mark = fmu.log.mark()
            assert getattr(lib, name)(b"x", tok, path, False, False, b3._env("x"), b3._log_message, *extra) is None
            expect(fmu, mark, None, None, f"{name}: not supported")


def test_missing_resources_fall_back_to_the_built_in_urdf(fmu: Binding) -> None:
    """Without a (usable) resources location the default urdf is the copy built into the binary
    (issue 9, item 10); another relative urdf cannot be found: Error when initialization ends,
    with the reason; an absolute urdf works."""
    nowhere: list[dict[str, Any]] = (
        [{"resource_uri": None}, {"resource_uri": b"http://example.com/r"}, {"resource_uri": b"resources"}]
        if isinstance(fmu, Fmi2)
        else [{"resource_path": None}, {"resource_path": b"/nonexistent/resources/"}]
    )
    for kwargs in nowhere:
        for urdf in (None, b"other.urdf", str(fmu.resource_dir / "panda.urdf").encode()):
            c = fmu.instantiate("no-resources", **kwargs)
            assert c is not None, f"{kwargs}"
            if urdf is not None:
                assert fmu.set_string(c, [fmu.info.vr("urdf")], [urdf]) == OK
            assert fmu.start(c) == OK
            if urdf == b"other.urdf":
                expect(fmu, fmu.log.mark(), fmu.exit_init(c), ERROR, "other.urdf")
            else:
                expect(fmu, fmu.log.mark(), fmu.exit_init(c), OK)
                steps(fmu, c, 2)
            assert freed(fmu, c)
    c = fmu.instantiate()
    assert c is not None
    for urdf, needle in ((b"missing.urdf", "missing.urdf"), (b"", "urdf: expected a path")):
        assert fmu.set_string(c, [fmu.info.vr("urdf")], [urdf]) == OK
        assert fmu.start(c) == OK
        call(fmu, lambda: fmu.exit_init(c), ERROR, needle)
        assert fmu.reset(c) == OK
    call(fmu, lambda: fmu.set_string(c, [fmu.info.vr("urdf")], [None]), ERROR, "received NULL or invalid UTF-8")
    assert freed(fmu, c)


def test_unsupported_functions(fmu: Binding) -> None:
    names = fc.FMI2_MODEL_EXCHANGE_FUNCTIONS if isinstance(fmu, Fmi2) else fc.FMI3_UNSUPPORTED_FUNCTIONS
    extra = (
        ["fmi2GetDirectionalDerivative", "fmi2GetRealOutputDerivatives", "fmi2SetRealInputDerivatives"]
        if isinstance(fmu, Fmi2)
        else ["fmi3GetDirectionalDerivative", "fmi3GetAdjointDerivative", "fmi3GetOutputDerivatives"]
    )
    calls = calls_of(fmu)
    for name in (*names, *extra):
        c, ctx = prepared(fmu, "StepComplete")
        expect(fmu, fmu.log.mark(), calls[name](c, ctx), ERROR, f"{name}: not supported")
        assert freed(fmu, c)


def test_fmi2_status_functions(opened: Callable[[int], Binding]) -> None:
    b = fmi2(opened(2))
    c = b.initialized()
    steps(b, c, 3)
    lib = b.lib
    for kind, f, ctype in (
        (fc.FMI2_DO_STEP_STATUS, lib.fmi2GetStatus, c_int),
        (fc.FMI2_DO_STEP_STATUS, lib.fmi2GetIntegerStatus, c_int),
        (fc.FMI2_DO_STEP_STATUS, lib.fmi2GetStringStatus, c_char_p),
        (fc.FMI2_DO_STEP_STATUS, lib.fmi2GetRealStatus, c_double),
        (fc.FMI2_LAST_SUCCESSFUL_TIME, lib.fmi2GetBooleanStatus, c_int),
    ):
        expect(b, b.log.mark(), f(c, kind, byref(ctype())), DISCARD, f"status kind {kind} is not available")
    value = c_int(7)
    call(b, lambda: lib.fmi2GetBooleanStatus(c, fc.FMI2_TERMINATED, byref(value)), OK)
    assert value.value == 0, "the FMU never asks to terminate"
    status, last = b.last_successful_time(c)
    assert status == OK and math.isclose(last, 0.003)
    assert freed(b, c)


def test_fmi3_configuration_mode_round_trips(opened: Callable[[int], Binding]) -> None:
    b = fmi3(opened(3))
    c = b.instantiate()
    assert c is not None
    call(b, lambda: b.lib.fmi3EnterConfigurationMode(c), OK)
    call(b, lambda: b.lib.fmi3ExitConfigurationMode(c), OK)
    b.require(b.start(c), "start")
    b.require(b.exit_init(c), "exit")
    t = steps(b, c, 2)
    call(b, lambda: b.lib.fmi3EnterConfigurationMode(c), OK)
    call(b, lambda: b.do_step(c, t, STEP), ERROR, ILLEGAL, "in state ReconfigurationMode")
    assert freed(b, c)


def test_logged_messages_are_plain(fmu: Binding) -> None:
    """Every FMI 2 message so far came as logger(..., "%s", message); none came with a
    callback failure."""
    c = fmu.instantiate("percent %s %n %d")
    assert c is not None
    call(fmu, lambda: fmu.do_step(c, 0.0, STEP), ERROR, ILLEGAL)
    assert freed(fmu, c)
    assert all(r.format_ok for r in fmu.log.records)
    assert fmu.log.callback_errors == []


# ------------------------------------------------------------------------------------------
# 7. Non-finite and out-of-range inputs.
# ------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def running(fmu: Binding) -> Iterator[tuple[Binding, int, int, float]]:
    """An instance 50 steps into an impact request with pre-configuration, and its FMU state."""
    c = fmu.initialized("running")
    fmu.require(fmu.set_bool(c, [fmu.info.vr("preconfigure")], [True]), "preconfigure")
    fmu.require(fmu.set_int(c, [fmu.info.vr("impact.request")], [1]), "request")
    t = steps(fmu, c, 50)
    status, s = fmu.get_state(c)
    assert status == OK and s is not None
    yield fmu, c, s, t
    fmu.free(c)


REAL_INPUTS = [f"q[{i}]" for i in range(1, 8)] + [f"dq[{i}]" for i in range(1, 8)]
REAL_INPUTS += [f"impact.position[{i}]" for i in range(1, 4)] + [f"impact.normal[{i}]" for i in range(1, 4)]
REAL_INPUTS += ["impact.force"]


def discarded_step(b: Binding, c: int, t: float, where: str, *needles: str) -> None:
    """The step at `t` is discarded with a message; τ stays finite, within the limits and near
    the last τ (the hold torque moves at most torque.rate_limit · Δt = 1000 N·m/s · 1 ms per
    tick); time stays."""
    _, before = b.tau(c)
    mark = b.log.mark()
    if isinstance(b, Fmi3):
        status, _, _, _, last = b.step(c, t, STEP)
        assert math.isclose(last, t, rel_tol=1e-9), f"{where}: lastSuccessfulTime {last}, expected {t}"
    else:
        status = b.do_step(c, t, STEP)
    expect(b, mark, status, DISCARD, *needles, "step discarded, tau holds")
    after = check_tau(b, c, where)
    assert max(abs(x - y) for x, y in zip(after, before, strict=True)) <= 1.0 + 1e-9, f"{where}: {before} -> {after}"
    assert math.isclose(b.time(c), t, rel_tol=1e-9), f"{where}: time moved"


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf], ids=str)
def test_non_finite_inputs_discard(running: tuple[Binding, int, int, float], value: float) -> None:
    b, c, s, t = running
    for name in REAL_INPUTS:
        assert b.set_state(c, s) == OK
        assert b.set_real(c, [b.info.vr(name)], [value]) == OK
        discarded_step(b, c, t, f"{name} = {value}", f"input {name} is not finite")
    assert b.set_state(c, s) == OK
    steps(b, c, 2, t)


@pytest.mark.parametrize(
    "name,value,needle",
    [
        ("impact.force", -1.0, "input impact.force must be >= 0, received -1"),
        ("impact.repetitions", 0, "input impact.repetitions must be >= 1, received 0"),
        ("impact.repetitions", -(2**31), "input impact.repetitions must be >= 1"),
        ("impact.request", -1, "input impact.request must be >= 0, received -1"),
    ],
)
def test_out_of_range_inputs_discard(
    running: tuple[Binding, int, int, float], name: str, value: float, needle: str
) -> None:
    b, c, s, t = running
    assert b.set_state(c, s) == OK
    vr = b.info.vr(name)
    status = b.set_real(c, [vr], [value]) if isinstance(value, float) else b.set_int(c, [vr], [int(value)])
    assert status == OK
    discarded_step(b, c, t, f"{name} = {value}", needle)
    if isinstance(b, Fmi3):
        # FMI 3 stays in Step Mode after a discarded step: valid inputs continue from there.
        if name == "impact.force":
            assert b.set_real(c, [vr], [20.0]) == OK
        else:
            assert b.set_int(c, [vr], [1]) == OK
        steps(b, c, 2, t)
    else:
        call(b, lambda: b.do_step(c, t, STEP), ERROR, ILLEGAL, "in state StepFailed")


@pytest.mark.parametrize("value", [1e300, -1e300, 1e6, 5e-324], ids=str)
def test_huge_inputs_keep_tau_within_limits(running: tuple[Binding, int, int, float], value: float) -> None:
    """Huge but finite inputs may be accepted or discarded; τ stays finite and within limits."""
    b, c, s, t = running
    for name in REAL_INPUTS:
        assert b.set_state(c, s) == OK
        assert b.set_real(c, [b.info.vr(name)], [value]) == OK
        mark = b.log.mark()
        status = b.do_step(c, t, STEP)
        expect(b, mark, status, None)
        assert status in (OK, DISCARD), f"{name} = {value}: {fc.STATUS_NAMES[status]}\n{b.log.text(mark)}"
        if status == DISCARD:
            assert b.log.since(mark), f"{name} = {value}: Discard without a message"
        check_tau(b, c, f"{name} = {value} ({fc.STATUS_NAMES[status]})")


def test_non_finite_input_at_the_end_of_initialization(fmu: Binding) -> None:
    c = fmu.instantiate()
    assert c is not None
    assert fmu.start(c) == OK
    assert fmu.set_real(c, [fmu.info.vr("dq[3]")], [math.nan]) == OK
    call(fmu, lambda: fmu.exit_init(c), ERROR, "inputs at the end of initialization")
    recover(fmu, c)


def test_bad_parameters_fail_initialization(fmu: Binding) -> None:
    cases: list[tuple[str, float | int, str]] = [
        ("control_period", 0.0, "control_period"),
        ("control_period", math.nan, "control_period"),
        ("gains", 7, "gains: expected 0 (paper), 1 (precise) or 2 (custom), received 7"),
        ("alpha", -1.0, "alpha"),
        ("ramp_time", math.inf, "ramp_time"),
        ("payload.mass", -1.0, "payload"),
        ("payload.mass", math.nan, "payload"),
    ]
    for name, value, needle in cases:
        c = fmu.instantiate()
        assert c is not None
        vr = fmu.info.vr(name)
        assert (fmu.set_int(c, [vr], [value]) if isinstance(value, int) else fmu.set_real(c, [vr], [value])) == OK
        assert fmu.start(c) == OK
        expect(fmu, fmu.log.mark(), fmu.exit_init(c), ERROR, needle)
        recover(fmu, c)


# ------------------------------------------------------------------------------------------
# 8. The fuzz driver, in child processes.
# ------------------------------------------------------------------------------------------

FUZZ_SEQUENCES = int(os.environ.get("PREIMPACT_FUZZ_SEQUENCES", "100000"))
FUZZ_WORKERS = 2
FUZZ_SEED = 20260101
FUZZ_TIMEOUT_S = float(os.environ.get("PREIMPACT_FUZZ_TIMEOUT", "240"))


def replay(version: int, fmu: Path, seed: int, index: int) -> str:
    """The last calls of sequence `index`, re-run alone in a child that prints every call."""
    cmd = [sys.executable, str(FUZZ), "--fmi", str(version), "--fmu", str(fmu), "--seed", str(seed)]
    try:
        p = subprocess.run([*cmd, "--replay", str(index)], capture_output=True, text=True, timeout=60)
        tail, rc = p.stderr.splitlines()[-30:], str(p.returncode)
    except subprocess.TimeoutExpired as e:
        err = e.stderr.decode() if isinstance(e.stderr, bytes) else (e.stderr or "")
        tail, rc = err.splitlines()[-30:], "timeout"
    return f"replay of sequence {index} (exit {rc}), last lines:\n" + "\n".join(tail)


def test_fuzz(fmi_version: int, tmp_path: Path) -> None:
    version = fmi_version
    fmu = fmu_path(version)
    per = -(-FUZZ_SEQUENCES // FUZZ_WORKERS)
    procs = []
    t0 = time.perf_counter()
    for w in range(FUZZ_WORKERS):
        progress = tmp_path / f"progress{w}"
        cmd = [sys.executable, str(FUZZ), "--fmi", str(version), "--fmu", str(fmu), "--seed", str(FUZZ_SEED)]
        cmd += ["--first", str(w * per), "--sequences", str(per), "--progress", str(progress)]
        procs.append((w, progress, subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)))
    summaries = []
    failures = []
    for w, progress, p in procs:
        try:
            out, err = p.communicate(timeout=max(1.0, FUZZ_TIMEOUT_S - (time.perf_counter() - t0)))
        except subprocess.TimeoutExpired:
            p.kill()
            out, err = p.communicate()
            index = int(progress.read_text().strip() or -1)
            failures.append(
                f"worker {w} timed out in sequence {index} (seed {FUZZ_SEED})\n"
                + replay(version, fmu, FUZZ_SEED, index)
            )
            continue
        if p.returncode < 0 or p.returncode > 1:
            index = int(progress.read_text().strip() or -1)
            failures.append(
                f"worker {w} died (exit {p.returncode}) in sequence {index} (seed {FUZZ_SEED}):\n"
                f"{err[-3000:]}\n" + replay(version, fmu, FUZZ_SEED, index)
            )
            continue
        summary = json.loads(out.strip().splitlines()[-1])
        summaries.append(summary)
        if p.returncode != 0:
            failures.append(f"worker {w}: {summary['violations']} violations:\n{err[-6000:]}")
    elapsed = time.perf_counter() - t0
    assert not failures, "\n\n".join(failures)
    total = {
        k: sum(s[k] for s in summaries)
        for k in (
            "sequences",
            "calls",
            "steps_ok",
            "steps_discarded",
            "sequences_reaching_step_mode",
            "tau_checks",
            "violations",
        )
    }
    statuses: dict[str, int] = {}
    for s in summaries:
        for k, v in s["statuses"].items():
            statuses[k] = statuses.get(k, 0) + v
    print(
        json.dumps(
            {
                "fmi": version,
                "elapsed_s": round(elapsed, 1),
                **total,
                "statuses": statuses,
                "ms_per_sequence": [s["ms_per_sequence"] for s in summaries],
                "rss_kb": [(s["rss_kb_start"], s["rss_kb_end"]) for s in summaries],
                "slowest_call_ms": max(s["slowest_call_ms"] for s in summaries),
            }
        )
    )
    n = total["sequences"]
    assert n >= FUZZ_SEQUENCES
    assert total["violations"] == 0
    assert total["calls"] >= 15 * n, "5 to 40 calls per sequence"
    assert set(statuses) <= {"OK", "Warning", "Discard", "Error"}, f"statuses outside OK..Error: {statuses}"
    assert statuses.get("OK", 0) > 5 * n and statuses.get("Error", 0) > 5 * n and statuses.get("Discard", 0) > 0
    assert total["sequences_reaching_step_mode"] > 0.25 * n, "the fuzz must get past initialization"
    assert total["steps_ok"] > 0.5 * n and total["steps_discarded"] > 0.0005 * n
    assert total["tau_checks"] > 3 * n
    for s in summaries:
        assert s["never_called"] == [] and s["missing_exports"] == []
        assert s["callback_errors"] == []
        assert s["rss_kb_end"] - s["rss_kb_start"] < 100_000, (
            f"memory grew: {s['rss_kb_start']} -> {s['rss_kb_end']} kB"
        )


# ------------------------------------------------------------------------------------------
# 9. Work per step is bounded: a step either runs or is refused, it never hangs.
# ------------------------------------------------------------------------------------------

_CHILD = """
import math, sys
sys.path.insert(0, {here!r})
from pathlib import Path
import fmu_ctypes as fc
b = fc.open_fmu(Path({fmu!r}), Path({dest!r}))
c = b.instantiate("bounded")
assert b.start(c) == 0
if {period!r} is not None:
    assert b.set_real(c, [b.info.vr("control_period")], [{period!r}]) == 0
status = b.exit_init(c)
if status == 0:
    status = b.do_step(c, 0.0, {h!r})
print(status, b.log.text().replace(chr(10), " | "))
b.free(c)
"""


@pytest.mark.parametrize(
    "period,h",
    [(5e-324, STEP), (None, 1e300), (None, 1e20)],
    ids=["control_period=5e-324", "h=1e300", "h=1e20"],
)
def test_step_work_is_bounded(fmi_version: int, period: float | None, h: float, tmp_path: Path) -> None:
    """A tiny control period or a huge step (no stop time) is refused (Error or Discard) or run,
    but the call returns: a step runs h / control_period control ticks, so an FMU that accepts
    these loops (practically) forever. Run in a child process with a time limit."""
    version = fmi_version
    code = _CHILD.format(
        here=str(Path(__file__).resolve().parent),
        fmu=str(fmu_path(version)),
        dest=str(tmp_path / "fmu"),
        period=period,
        h=h,
    )
    repro = (
        f"FMI {version}: instantiate, start, "
        + (f"set control_period = {period}, " if period is not None else "")
        + f"exit initialization, DoStep(0, {h})"
    )
    try:
        p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=10)
    except subprocess.TimeoutExpired:
        pytest.fail(f"{repro}: the call did not return within 10 s")
    assert p.returncode == 0, f"{repro}: child exit {p.returncode}\n{p.stderr[-2000:]}"
    status = int(p.stdout.split()[0])
    assert status in (OK, DISCARD, ERROR), f"{repro}: {p.stdout}"
