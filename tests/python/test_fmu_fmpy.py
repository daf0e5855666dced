"""PreImpact.fmu (FMI 2.0 CS) and PreImpact-fmi3.fmu (FMI 3.0 CS) imported with fmpy: static validation,
an open-loop simulate_fmu run with an impact request, discarded steps on bad inputs, and FMU states that
reproduce the outputs bit for bit (in the same instance and, serialized, in a fresh one)."""

from __future__ import annotations

import zipfile
from pathlib import Path
from typing import Any
from xml.etree import ElementTree

import fmpy
import numpy as np
import numpy.typing as npt
import pinocchio as pin
import pytest
from fmpy.fmi2 import fmi2LastSuccessfulTime, fmi2Terminated
from fmpy.validation import validate_fmu

from conftest import fmu_path
from fmu_support import (
    APPROACH,
    DISCARD,
    DQ,
    HOLD,
    IMPACT_NORMAL,
    IMPACT_POSITION,
    OK,
    TAU,
    TO_PRE_IMPACT,
    TOOL_POSITION,
    URDF,
    Description,
    Q,
    Slave,
    Value,
    check_phase_transitions,
    check_torque,
    effort_limits,
    impact_inputs,
    install_fmi2_logger,
    log_text,
    open_slave,
    phase_runs,
    read_description,
    ready_inputs,
)

H = 0.001  # communication step = control period [s]
RATE_LIMIT = 1.0  # |Δτ| per 1 ms control period [N·m] (torque.rate_limit = 1000 N·m/s)
TABLE_Z = 0.1  # height of the impact surface [m]
LIMITS = effort_limits(URDF)


@pytest.fixture(scope="module")
def description(unzipdir: Path, fmi_version: int) -> Description:
    d = read_description(unzipdir)
    assert d.fmi_version == fmi_version, f"{fmu_path(fmi_version).name} declares FMI {d.fmi_version}"
    return d


def ready_tool_position(unzipdir: Path, d: Description) -> npt.NDArray[np.float64]:
    """The tool position the FMU reports at the ready pose at the end of initialization."""
    with open_slave(unzipdir, d) as s:
        s.initialize(values=ready_inputs(d))
        return s.get_reals(TOOL_POSITION)


def gravity_oracle(q: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """g(q) by Pinocchio on models/panda.urdf (an implementation independent of the Rust core)."""
    model = pin.buildModelFromUrdf(str(URDF))
    assert model.nq == 7, f"Pinocchio sees {model.nq} joints in {URDF}"
    data = model.createData()
    g: npt.NDArray[np.float64] = np.array(pin.computeGeneralizedGravity(model, data, q))
    return g


# ------------------------------------------------------------------------------------------------
# 1. Static validation
# ------------------------------------------------------------------------------------------------


def test_validate_fmu_reports_no_problems(fmi_version: int) -> None:
    problems = validate_fmu(str(fmu_path(fmi_version)))
    assert problems == [], "fmpy.validate_fmu found:\n" + "\n".join(problems)


def test_description_has_the_expected_interface(description: Description) -> None:
    d = description
    inputs = set(d.names("input"))
    for name in (*Q, *DQ, *IMPACT_POSITION, *IMPACT_NORMAL, "impact.force", "impact.request"):
        assert name in inputs, f"input {name} missing (inputs: {sorted(inputs)})"
    outputs = set(d.names("output"))
    for name in (*TAU, *TOOL_POSITION, "phase", "compute_time"):
        assert name in outputs, f"output {name} missing"
    assert d.variables["impact.request"].kind == "integer"
    assert d.variables["phase"].kind == "integer"
    assert d.start("urdf") == "panda.urdf"
    assert len(LIMITS) == 7, f"{URDF} has {len(LIMITS)} actuated joints"


def test_description_names_author_version_copyright_and_licence(fmi_version: int) -> None:
    """Issue 9, item 11: the root element's metadata, and `documentation/licenses/` with its
    entry point `license.txt` naming every licence file in the folder."""
    with zipfile.ZipFile(fmu_path(fmi_version)) as z:
        root = ElementTree.fromstring(z.read("modelDescription.xml"))
        for attribute in ("author", "version", "copyright", "license"):
            assert root.get(attribute), f"modelDescription.xml has no {attribute}"
        licences = sorted(n for n in z.namelist() if n.startswith("documentation/licenses/"))
        entry = z.read("documentation/licenses/license.txt").decode()
    assert "documentation/licenses/license.txt" in licences
    for name in licences:
        file = name.rsplit("/", 1)[1]
        if file != "license.txt":
            assert f"{file}: " in entry, f"license.txt does not name {file}:\n{entry}"


def test_outputs_in_initialization_mode_are_gravity_at_the_inputs(unzipdir: Path, description: Description) -> None:
    """Issue 9, item 6: read in Initialization Mode, τ is g(q) (Pinocchio) for the q set there."""
    d = description
    q = np.array([0.3, 0.4, -0.2, -1.8, 0.1, 1.7, 0.5])
    with open_slave(unzipdir, d) as s:
        s.enter_initialization()
        s.set(dict(zip(Q, q.tolist(), strict=True)))
        np.testing.assert_allclose(s.get_reals(TAU), gravity_oracle(q), rtol=0, atol=1e-9)
        s.exit_initialization()
        np.testing.assert_allclose(s.get_reals(TAU), gravity_oracle(q), rtol=0, atol=1e-9)


# ------------------------------------------------------------------------------------------------
# 2. simulate_fmu: hold 1 s, then one impact request
# ------------------------------------------------------------------------------------------------


def test_simulate_fmu_holds_then_starts_the_impact_sequence(
    fmi_version: int, unzipdir: Path, description: Description
) -> None:
    d = description
    q0 = d.start_reals(Q)
    tool0 = ready_tool_position(unzipdir, d)
    target = np.array([tool0[0], tool0[1], TABLE_Z])
    const = ready_inputs(d) | impact_inputs(target)
    names = list(const)
    dtype: list[tuple[str, type[Any]]] = [("time", np.float64), *((n, np.float64) for n in names)]
    dtype += [("impact.repetitions", np.int32), ("preconfigure", np.bool_), ("impact.request", np.int32)]
    schedule = ((0.0, 0), (1.0, 0), (1.0, 1), (5.0, 1))  # the request counter steps at t = 1 s
    rows = [(t, *(const[n] for n in names), 1, False, req) for t, req in schedule]
    signals = np.array(rows, dtype=dtype)

    install_fmi2_logger()
    result = fmpy.simulate_fmu(
        str(fmu_path(fmi_version)),
        start_time=0.0,
        stop_time=5.0,
        output_interval=H,
        input=signals,
        # Open loop: q is held, so the momentum observer rightly sees a robot held against its
        # torques (an external force) and would end the approach at once; the band test instead.
        start_values={"contact.detection": 1},
    )
    t = result["time"]
    assert len(t) == 5001 and t[0] == 0.0 and abs(t[-1] - 5.0) < 1e-9, f"{len(t)} samples, {t[0]} .. {t[-1]}"
    tau = np.stack([result[n] for n in TAU], axis=1)
    for k in range(len(t)):
        check_torque(tau[k], LIMITS, f"t = {t[k]:.3f} s")
    jumps = np.abs(np.diff(tau, axis=0))
    worst, joint = (int(i) for i in np.unravel_index(int(np.argmax(jumps)), jumps.shape))
    assert jumps[worst, joint] <= RATE_LIMIT + 1e-9, (
        f"τ[{joint + 1}] jumps by {jumps[worst, joint]:.4f} N·m at t = {t[worst + 1]:.3f} s"
    )

    # Outputs at the end of initialization: gravity compensation at the start q (Pinocchio oracle).
    g = gravity_oracle(q0)
    err = float(np.max(np.abs(tau[0] - g)))
    assert err <= 1e-9 * max(1.0, float(np.max(np.abs(g)))), f"τ(0) = {tau[0]} but g(q0) = {g} (error {err:.3e})"

    phase = result["phase"].astype(np.int64)
    before = t < 1.0 + 1e-9
    assert np.all(phase[before] == HOLD), f"phase left hold before the request: {np.unique(phase[before])}"
    assert phase[np.searchsorted(t, 1.0 + H / 2)] == TO_PRE_IMPACT, "the request at t = 1 s did not start the move"
    runs = phase_runs(phase)
    check_phase_transitions(runs)
    assert TO_PRE_IMPACT in runs and APPROACH in runs, f"phases visited by t = 5 s: {runs}"
    # The measured q is held at the ready pose, so the tool stays where it started.
    tool = np.stack([result[n] for n in TOOL_POSITION], axis=1)
    assert np.allclose(tool, tool0, atol=1e-12), "tool.position moved although q is constant"


# ------------------------------------------------------------------------------------------------
# 3. Bad inputs: the step is discarded and changes nothing (τ keeps its bits), a valid input steps again
# ------------------------------------------------------------------------------------------------

BAD_INPUTS: dict[str, tuple[dict[str, Value], str]] = {
    "q3_nan": ({"q[3]": float("nan")}, "q[3]"),
    "dq_inf": ({"dq[5]": float("inf")}, "dq[5]"),
    "negative_force": ({"impact.force": -1.0}, "impact.force"),
    "zero_repetitions": ({"impact.repetitions": 0}, "impact.repetitions"),
}


@pytest.mark.parametrize("case", list(BAD_INPUTS))
def test_bad_input_discards_the_step_and_tau_holds(case: str, unzipdir: Path, description: Description) -> None:
    d = description
    bad, culprit = BAD_INPUTS[case]
    good = ready_inputs(d)
    restore = {n: good.get(n, d.start(n)) for n in bad}
    with open_slave(unzipdir, d) as s:
        s.initialize(values=good)
        # Joint 1 measured 0.02 rad off the reference q* (= the first measured q): the impedance
        # law pulls τ₁ away from gravity compensation, so holding τ is distinguishable from g(q*).
        t = 0.0
        assert s.do_step(t, H) == OK, log_text(s.log)
        t += H
        s.set({"q[1]": float(good["q[1]"]) + 0.02})
        for _ in range(49):
            assert s.do_step(t, H) == OK, log_text(s.log)
            t += H
        tau_before = s.get_reals(TAU)
        check_torque(tau_before, LIMITS, "before the bad input")
        g1 = gravity_oracle(d.start_reals(Q))[0]
        assert abs(tau_before[0] - g1) > 5.0, f"τ₁ = {tau_before[0]} is too close to g₁ = {g1} for the test to tell"
        state = s.get_state()  # FMI 2 leaves StepFailed only by a rollback (see fmi2.rs, fmi2DoStep)
        n_logged = len(s.log)

        s.set(bad)
        status = s.do_step(t, H)
        assert status == DISCARD, f"{case}: doStep returned {status}, expected Discard; log:\n{log_text(s.log)}"
        new = s.log[n_logged:]
        assert any(culprit in r.message for r in new), f"no message names {culprit}:\n{log_text(new)}"
        tau_held = s.get_reals(TAU)
        check_torque(tau_held, LIMITS, f"{case}: after the discarded step")
        # A discarded step leaves the instance as it was (issue 9, item 7): τ bit for bit.
        assert tau_held.tobytes() == tau_before.tobytes(), f"{case}: τ {tau_before} → {tau_held}"
        assert float(s.get("time")) == pytest.approx(t, abs=1e-12), "a discarded step must not advance time"

        if s.version == 2:
            # StepFailed: the status queries an FMI 2 master makes after a Discard answer...
            last_ok = s.fmu.getRealStatus(fmi2LastSuccessfulTime)
            assert last_ok == pytest.approx(t, abs=1e-12), f"fmi2LastSuccessfulTime = {last_ok}, expected {t}"
            assert not s.fmu.getBooleanStatus(fmi2Terminated), "a discarded step must not ask to terminate"
            # ...and a rollback continues: back to the state before the bad input (StepComplete).
            s.set_state(state)
            assert float(s.get("time")) == pytest.approx(t, abs=1e-12)
        s.set(restore)
        s.free_state(state)
        last = s.get_reals(TAU)
        for _ in range(3):
            status = s.do_step(t, H)
            assert status == OK, f"{case}: a valid input after the discard returned {status}:\n{log_text(s.log)}"
            t += H
            tau = s.get_reals(TAU)
            check_torque(tau, LIMITS, f"{case}: after recovery")
            assert np.all(np.abs(tau - last) <= RATE_LIMIT + 1e-9), f"{case}: τ {last} → {tau} after recovery"
            last = tau
        assert float(s.get("time")) == pytest.approx(t, abs=1e-12)


# ------------------------------------------------------------------------------------------------
# 4. FMU states reproduce the outputs bit for bit
# ------------------------------------------------------------------------------------------------

N_STATE = 300


def step_inputs(d: Description, k: int, target: npt.NDArray[np.float64]) -> dict[str, Value]:
    """Inputs of step k: the ready pose with a small deterministic joint motion, one impact request."""
    values = ready_inputs(d) | impact_inputs(target)
    phase = 2.0 * np.pi * k * H
    for i, n in enumerate(Q):
        values[n] = float(values[n]) + 0.01 * np.sin(phase * (i + 1))
        values[DQ[i]] = 0.01 * 2.0 * np.pi * (i + 1) * np.cos(phase * (i + 1))
    values["impact.request"] = 1 if k >= 50 else 0
    return values


def run_steps(s: Slave, first: int, n: int, target: npt.NDArray[np.float64]) -> list[tuple[int, ...]]:
    out: list[tuple[int, ...]] = []
    for k in range(first, first + n):
        s.set(step_inputs(s.description, k, target))
        status = s.do_step(k * H, H)
        assert status == OK, f"step {k} returned {status}:\n{log_text(s.log)}"
        out.append(s.output_bits())
    return out


def first_difference(a: list[tuple[int, ...]], b: list[tuple[int, ...]], names: list[str]) -> str:
    for k, (x, y) in enumerate(zip(a, b, strict=True)):
        if x != y:
            diff = [names[i] for i in range(len(x)) if x[i] != y[i]]
            return f"first difference at step {k}: {diff}"
    return "no difference"


def test_fmu_state_reproduces_outputs_bit_for_bit(unzipdir: Path, description: Description) -> None:
    d = description
    target = np.array([0.45, 0.05, TABLE_Z])
    with open_slave(unzipdir, d) as s:
        s.initialize(values=step_inputs(d, 0, target))
        names = s.output_names()
        assert "compute_time" not in names and "tau[1]" in names
        run_steps(s, 0, N_STATE, target)
        state = s.get_state()
        blob = s.serialize(state)
        assert len(blob) > 0
        at_snapshot = s.output_bits()
        reference = run_steps(s, N_STATE, N_STATE, target)
        assert len(set(reference)) == N_STATE, "the outputs must change every step for the comparison to mean much"
        phases = {bits[names.index("phase")] for bits in reference}
        assert TO_PRE_IMPACT in phases, f"the request did not start the move (phases {phases})"

        # (a) the same instance, restored in memory
        s.set_state(state)
        assert s.output_bits() == at_snapshot, "outputs right after setFMUState differ from the snapshot's"
        again = run_steps(s, N_STATE, N_STATE, target)
        assert again == reference, "setFMUState: " + first_difference(reference, again, names)
        s.free_state(state)

        # (b) a fresh instance, restored from the serialized bytes
        with open_slave(unzipdir, d) as fresh:
            fresh.initialize(values=ready_inputs(d))
            restored = fresh.deserialize(blob)
            fresh.set_state(restored)
            fresh.free_state(restored)
            assert fresh.output_bits() == at_snapshot, "outputs after deserializing differ from the snapshot's"
            assert float(fresh.get("time")) == pytest.approx(N_STATE * H, abs=1e-12)
            replay = run_steps(fresh, N_STATE, N_STATE, target)
            assert replay == reference, "deserialized state: " + first_difference(reference, replay, names)
