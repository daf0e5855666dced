"""PreImpact.fmu (FMI 2.0 CS) under a third importer: libcosim, the Open Simulation Platform's C++
co-simulation library over FMI Library, through libcosimpy (pinned in requirements.txt).

One slave runs in a libcosim execution at a 1 ms step for 2 s. Its inputs go through libcosim's own
machinery: initial values (`cosim_execution_set_*_initial_value`, applied in Initialization Mode) and
the override manipulator (applied before every step; it does not reach Initialization Mode, so without
the initial values the FMU would initialise at its start q and see the held q only from the first
step). The outputs are read by a last-value observer after every step.

What the tests hold:

- Holding a pose q away from the FMU's start pose, with q̇ = 0 and the default parameters (gains = 1,
  Franka's "precise" K_p, K_d; payload.mass = 0), every τ is eq. 5 with Pinocchio's g(q) on
  models/panda.urdf: τ = g(q) + K_p (q* − q) + K_d (q̇* − q̇), rate limited to 1 N·m per 1 ms period
  around the previous τ (the first period starts from g(q)) and saturated at the URDF effort limits,
  within 1e-9 N·m. τ is *not* g(q) itself: in Hold the HQP's level 2 still runs the mid-range task
  (eq. 17, α = 1), which moves q* in the null space of level 1 while the measured q stays where the
  test holds it, so K_p (q* − q) grows (to ~84 N·m on one joint after 1 s here). With α = 0 (set as a
  parameter through libcosim's initial values) q* stays at q and τ = g(q) within 1e-9 N·m for 2 s.
- Incrementing the `impact.request` counter input after 1 s moves `phase` from Hold to "to pre-impact"
  at the next step; every phase transition is one the planner may make, τ stays within the limits and
  the rate limit, and the `time` output is the communication point.
- libcosim unpacks the FMU under $TMPDIR (here a directory of the test's own) and removes it when the
  slave is freed.

FMI 3: libcosim (0.11.2 in libcosimpy 0.0.6) imports FMI 1.0 and 2.0 only: PreImpact-fmi3.fmu is
refused with "Unsupported FMI version" (a test holds this, so it fails once libcosim learns FMI 3 and
the run above should be repeated for it).

FMI Library's error about `time`. Loading PreImpact.fmu, FMI Library logs, for line 27 of
modelDescription.xml (the `<Real unit="s"/>` of `time`)::

    [error] [FMI Library: FMI2XML] Start attribute is required for this causality, variability and
    initial combination

The standard says the opposite, so the modelDescription stays as it is. FMI 2.0 (2.0.2, §2.2.7
"Definition of Model Variables", causality): "If one variable is defined as "independent", it must be
defined as "Real" without a "start" attribute." and, for `initial`: "If initial = calculated, or
causality = ″independent″, it is not allowed to provide a start value." FMI 3.0 (§2.4.7.4 "Variable
Attributes", causality = independent): "The independent variable must be defined as a floating point
type without a start attribute." FMI Library had this check wrong (modelon-community/fmi-library issue
#21, fixed by pull request #129; its 3.0a4 release notes: "Fixed an incorrect error check that required
a start attribute for variables with causality='independent'"); the older FMI Library built into
libcosimpy 0.0.6's libcosimc still has it. The message is only logged: `time` stays in the variable
list and libcosim loads and runs the FMU. A test holds that this is the only error logged, that it
points at `time`, that our `time` carries no start, and that the run succeeds.
"""

from __future__ import annotations

import ctypes
import re
import tempfile
import zipfile
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any
from xml.etree import ElementTree

import numpy as np
import numpy.typing as npt
import pinocchio as pin
import pytest
from libcosimpy.__about__ import __version__ as LIBCOSIMPY_VERSION

# libcosimpy's public classes report failure as False or a null pointer; the reason is only in
# libcosimc's last error message, which libcosimpy exposes in this module alone.
from libcosimpy._internal import get_last_error_message, libcosimc
from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
from libcosimpy.CosimManipulator import CosimManipulator
from libcosimpy.CosimObserver import CosimObserver
from libcosimpy.CosimSlave import CosimLocalSlave

from conftest import fmu_path
from fmu_support import (
    DQ,
    HOLD,
    IMPACT_NORMAL,
    IMPACT_POSITION,
    TAU,
    TO_PRE_IMPACT,
    TOOL_POSITION,
    URDF,
    Description,
    Q,
    Value,
    check_phase_transitions,
    check_torque,
    effort_limits,
    phase_runs,
    read_description,
)

H = 0.001  # communication step = control period [s]
STEP_NS = 1_000_000  # the same, in libcosim's time unit [ns]
STEPS = 2000  # 2 s
REQUEST_STEP = 1000  # the request counter steps after 1 s of holding
RATE_LIMIT = 1.0  # |Δτ| per 1 ms control period [N·m] (torque.rate_limit = 1000 N·m/s)
ATOL = 1e-9  # [N·m]: τ and the oracle are the same f64 formula on two implementations of g(q)
TABLE_Z = 0.1  # height of the impact surface [m]
# A pose inside the joint limits, away from the FMU's start (ready) pose, so that τ tells whether the
# importer's q reached the FMU.
Q_HELD = np.array([0.3, 0.4, -0.2, -1.8, 0.1, 1.7, 0.5])
LIMITS = effort_limits(URDF)
Q_STAR = tuple(f"q_star[{i}]" for i in range(1, 8))
DQ_STAR = tuple(f"dq_star[{i}]" for i in range(1, 8))
FMIL_TIME_ERROR = "Start attribute is required for this causality, variability and initial combination"


class _Version(ctypes.Structure):
    _fields_ = [("major", ctypes.c_int), ("minor", ctypes.c_int), ("patch", ctypes.c_int)]


@pytest.fixture(scope="module")
def libcosim() -> str:
    """Loads libcosimc (libcosimpy loads it lazily, at the first call) and returns libcosim's version.

    A library that does not load fails the test with the loader's reason instead of a later crash.
    """
    try:
        lib = libcosimc()
    except OSError as e:
        pytest.fail(f"libcosimpy {LIBCOSIMPY_VERSION} is installed but libcosimc does not load here: {e}")
    version = lib.cosim_libcosim_version
    version.restype = _Version
    v = version()
    log_output_level(CosimLogLevel.WARNING)
    return f"libcosim {v.major}.{v.minor}.{v.patch} (libcosimpy {LIBCOSIMPY_VERSION})"


@pytest.fixture
def extraction_dir(monkeypatch: pytest.MonkeyPatch) -> Iterator[Path]:
    """The directory libcosim unpacks FMUs into ($TMPDIR/libcosim_<uuid>), removed when the test ends."""
    with tempfile.TemporaryDirectory(prefix="preimpact-libcosim-") as tmp:
        monkeypatch.setenv("TMPDIR", tmp)
        yield Path(tmp)


@pytest.fixture(scope="module")
def description() -> Description:
    return read_description(fmu_path(2))


def gravity(q: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """g(q) by Pinocchio on models/panda.urdf (no payload, as payload.mass = 0 by default)."""
    model = pin.buildModelFromUrdf(str(URDF))
    data = model.createData()
    g: npt.NDArray[np.float64] = np.array(pin.computeGeneralizedGravity(model, data, q))
    return g


class LibcosimSlave:
    """PreImpact.fmu as the one slave of a libcosim execution with a 1 ms fixed step, an override
    manipulator (inputs) and a last-value observer (outputs). Variables are addressed by name."""

    def __init__(self, fmu: Path, d: Description, versions: str) -> None:
        self.d = d
        self.versions = versions
        self.execution: Any = CosimExecution.from_step_size(STEP_NS)
        self.slave: Any = CosimLocalSlave(fmu_path=str(fmu), instance_name="preimpact")
        assert self.slave.ptr(), f"{versions} cannot load {fmu.name}: {get_last_error_message()}"
        self.index: int = self.execution.add_local_slave(self.slave)
        assert self.index >= 0, f"{versions} refused {fmu.name}: {get_last_error_message()}"
        self.observer: Any = CosimObserver.create_last_value()
        self.manipulator: Any = CosimManipulator.create_override()
        assert self.execution.add_observer(self.observer), get_last_error_message()
        assert self.execution.add_manipulator(self.manipulator), get_last_error_message()
        self.steps = 0

    def _by_kind(self, values: Mapping[str, Value]) -> dict[str, tuple[list[int], list[Value]]]:
        groups: dict[str, tuple[list[int], list[Value]]] = {}
        for name, value in values.items():
            v = self.d.variables[name]
            vrs, vals = groups.setdefault(v.kind, ([], []))
            vrs.append(v.vr)
            vals.append(value)
        return groups

    def set_initial(self, values: Mapping[str, Value]) -> None:
        """Values libcosim sets in Initialization Mode (inputs and parameters)."""
        setters = {
            "real": self.execution.real_initial_value,
            "integer": self.execution.integer_initial_value,
            "boolean": self.execution.boolean_initial_value,
        }
        for kind, (vrs, vals) in self._by_kind(values).items():
            for vr, value in zip(vrs, vals, strict=True):
                assert setters[kind](self.index, vr, value), f"initial value vr {vr}: {get_last_error_message()}"

    def override(self, values: Mapping[str, Value]) -> None:
        """Values the override manipulator sets before every following step."""
        setters = {
            "real": self.manipulator.slave_real_values,
            "integer": self.manipulator.slave_integer_values,
            "boolean": self.manipulator.slave_boolean_values,
        }
        for kind, (vrs, vals) in self._by_kind(values).items():
            assert setters[kind](self.index, vrs, vals), f"override {vrs}: {get_last_error_message()}"

    def step(self) -> None:
        """One 1 ms step (the first one also initializes the slave)."""
        ok = self.execution.step(1)
        assert ok, f"step {self.steps + 1} failed: {get_last_error_message()}; {self.execution.status()}"
        self.steps += 1

    def reals(self, names: Sequence[str]) -> npt.NDArray[np.float64]:
        values = self.observer.last_real_values(self.index, self.d.vrs(names))
        return np.array(values, dtype=np.float64)

    def integer(self, name: str) -> int:
        return int(self.observer.last_integer_values(self.index, [self.d.vr(name)])[0])

    def variables(self) -> dict[str, int]:
        """name → value reference, as libcosim (FMI Library) read them from the FMU."""
        return {v.name.decode(): int(v.reference) for v in self.execution.slave_variables(self.index)}

    def close(self) -> None:
        """Frees the execution, observer, manipulator and slave (libcosimpy frees in `__del__`)."""
        for attribute in ("execution", "observer", "manipulator", "slave"):
            setattr(self, attribute, None)


@contextmanager
def libcosim_slave(fmu: Path, d: Description, versions: str) -> Iterator[LibcosimSlave]:
    s = LibcosimSlave(fmu, d, versions)
    try:
        yield s
    finally:
        s.close()


def held_inputs() -> dict[str, Value]:
    values: dict[str, Value] = dict(zip(Q, Q_HELD.tolist(), strict=True))
    values.update({n: 0.0 for n in DQ})
    return values


def expected_torque(
    g: npt.NDArray[np.float64],
    kp: npt.NDArray[np.float64],
    kd: npt.NDArray[np.float64],
    q_star: npt.NDArray[np.float64],
    dq_star: npt.NDArray[np.float64],
    last: npt.NDArray[np.float64],
) -> npt.NDArray[np.float64]:
    """Eq. 5 at the held q (q̇ = 0), rate limited around `last` and saturated at the effort limits."""
    tau = g + kp * (q_star - Q_HELD) + kd * dq_star
    limited: npt.NDArray[np.float64] = np.clip(np.clip(tau, last - RATE_LIMIT, last + RATE_LIMIT), -LIMITS, LIMITS)
    return limited


def test_libcosim_runs_the_fmu_tau_is_eq5_with_pinocchio_gravity_and_a_request_leaves_hold(
    libcosim: str, description: Description, extraction_dir: Path
) -> None:
    d = description
    # The oracle's assumptions are the FMU's defaults: precise gains, no payload.
    assert d.start("gains") == 1 and d.start("payload.mass") == 0.0
    kp = np.array([float(d.start(f"gains.stiffness[{i}]")) for i in range(1, 8)])
    kd = np.array([float(d.start(f"gains.damping[{i}]")) for i in range(1, 8)])
    g = gravity(Q_HELD)
    g_start = gravity(d.start_reals(Q))
    assert np.max(np.abs(g - g_start)) > 10.0, "the held pose must change g(q) for the check to tell"

    phases: list[int] = []
    with libcosim_slave(fmu_path(2), d, libcosim) as s:
        assert list(extraction_dir.iterdir()), f"{libcosim} did not unpack the FMU under $TMPDIR"
        s.set_initial(held_inputs())
        s.override(held_inputs())
        last = g  # the first control period starts from g(q)
        for k in range(1, STEPS + 1):
            if k == REQUEST_STEP + 1:
                tool = s.reals(TOOL_POSITION)
                target: dict[str, Value] = dict(zip(IMPACT_POSITION, [tool[0], tool[1], TABLE_Z], strict=True))
                target.update(dict(zip(IMPACT_NORMAL, [0.0, 0.0, 1.0], strict=True)))
                s.override(target | {"impact.force": 20.0})
                s.override({"impact.request": 1})
            s.step()
            t = float(s.reals(["time"])[0])
            assert abs(t - k * H) < 1e-12, f"step {k}: the FMU's time is {t}, the communication point {k * H}"
            tau = s.reals(TAU)
            check_torque(tau, LIMITS, f"t = {t:.3f} s")
            assert np.all(np.abs(tau - last) <= RATE_LIMIT + 1e-9), f"t = {t:.3f} s: τ {last} → {tau}"
            if k <= REQUEST_STEP:
                want = expected_torque(g, kp, kd, s.reals(Q_STAR), s.reals(DQ_STAR), last)
                err = float(np.max(np.abs(tau - want)))
                assert err <= ATOL, f"t = {t:.3f} s: τ = {tau}, eq. 5 with Pinocchio's g(q) gives {want}"
            phases.append(s.integer("phase"))
            last = tau
        status = s.execution.status()
        assert status.current_time == STEPS * STEP_NS and status.error_code == 0, f"{status}"
    assert not list(extraction_dir.iterdir()), f"{libcosim} left {list(extraction_dir.iterdir())} behind"

    assert all(p == HOLD for p in phases[:REQUEST_STEP]), f"phase left hold before the request: {set(phases)}"
    assert phases[REQUEST_STEP] == TO_PRE_IMPACT, f"phase {phases[REQUEST_STEP]} one step after the request"
    runs = phase_runs(phases)
    check_phase_transitions(runs)


def test_with_alpha_zero_tau_is_pinocchio_gravity_for_2_s(
    libcosim: str, description: Description, extraction_dir: Path
) -> None:
    """α = 0 (a parameter, set through libcosim's initial values) leaves level 2 nothing to do in Hold:
    q* stays at the held q, q̇* = 0, and τ = g(q)."""
    d = description
    g = gravity(Q_HELD)
    with libcosim_slave(fmu_path(2), d, libcosim) as s:
        s.set_initial(held_inputs() | {"alpha": 0.0})
        s.override(held_inputs())
        for k in range(1, STEPS + 1):
            s.step()
            tau = s.reals(TAU)
            err = float(np.max(np.abs(tau - g)))
            assert err <= ATOL, f"t = {k * H:.3f} s: τ = {tau} but Pinocchio's g(q) = {g} (error {err:.3e})"
            assert s.integer("phase") == HOLD, f"t = {k * H:.3f} s: phase left hold without a request"
        q_star = s.reals(Q_STAR)
    assert np.max(np.abs(q_star - Q_HELD)) <= 1e-12, f"q* = {q_star} drifted from q = {Q_HELD}"
    assert not list(extraction_dir.iterdir()), f"{libcosim} left {list(extraction_dir.iterdir())} behind"


def _time_variable_lines(xml: str) -> range:
    """The lines of modelDescription.xml that hold the `time` ScalarVariable (1-based)."""
    lines = xml.splitlines()
    first = next(i for i, line in enumerate(lines, 1) if 'name="time"' in line)
    last = next(i for i, line in enumerate(lines, 1) if i > first and "</ScalarVariable>" in line)
    return range(first, last + 1)


def test_fmi_library_flags_the_start_less_time_and_libcosim_runs_anyway(
    libcosim: str, description: Description, extraction_dir: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    """The one error FMI Library logs is its wrong check on `time` (see the module docstring): our `time`
    is what FMI 2.0 §2.2.7 demands (causality independent, Real, no start), and the FMU still runs."""
    with zipfile.ZipFile(fmu_path(2)) as z:
        xml = z.read("modelDescription.xml").decode()
    variable = next(v for v in ElementTree.fromstring(xml).iter("ScalarVariable") if v.get("name") == "time")
    real = variable.find("Real")
    assert variable.get("causality") == "independent" and real is not None and real.get("start") is None

    log_output_level(CosimLogLevel.INFO)  # FMI Library names the line in an info message
    try:
        with libcosim_slave(fmu_path(2), description, libcosim) as s:
            seen = s.variables()
            s.set_initial(held_inputs())
            for _ in range(10):
                s.step()
            t = float(s.reals(["time"])[0])
    finally:
        log_output_level(CosimLogLevel.WARNING)
    out, err = capfd.readouterr()
    log = out + err

    expected = {name: v.vr for name, v in description.variables.items()}
    assert seen == expected, f"{libcosim} reads other variables than the description lists"
    assert abs(t - 10 * H) < 1e-12, f"time = {t} after 10 steps"
    # libcosim's console lines: "[date time] [thread] [level]   message".
    records = re.findall(r"^\[[^]]*\] \[0x[0-9a-f]+\] \[(\w+)\]\s+(.*)$", log, flags=re.MULTILINE)
    errors = [m.strip() for level, m in records if level in ("error", "fatal")]
    assert errors, f"FMI Library no longer flags `time` ({libcosim}): update the module docstring\n{log}"
    known = f"[FMI Library: FMI2XML] {FMIL_TIME_ERROR}"
    assert all(m == known for m in errors), f"errors other than the known one:\n{log}"
    lines = [int(n) for n in re.findall(r"\[Line:(\d+)\] Detected during parsing", log)]
    time_lines = _time_variable_lines(xml)
    assert len(lines) == len(errors) and all(n in time_lines for n in lines), (
        f"FMI Library's error is not about `time` (lines {list(time_lines)}): {lines}\n{log}"
    )


def test_libcosim_refuses_the_fmi3_fmu(libcosim: str, extraction_dir: Path) -> None:
    """libcosim imports FMI 1.0 and 2.0 only; when this fails, run the test above for FMI 3 too."""
    slave = CosimLocalSlave(fmu_path=str(fmu_path(3)), instance_name="preimpact-fmi3")
    message = get_last_error_message()
    assert not slave.ptr(), f"{libcosim} now loads {fmu_path(3).name}: add FMI 3 to this module"
    assert "Unsupported FMI version" in message, f"{libcosim} refused the FMI 3 FMU for another reason: {message}"
    del slave
    assert not list(extraction_dir.iterdir()), f"{libcosim} left {list(extraction_dir.iterdir())} behind"
