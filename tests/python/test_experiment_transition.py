"""The whole-run figures of the experiment's analysis (bridge/python/preimpact_nodes/experiment.py: `analyse`,
`run_checks`, the transition after t_m, the reports) on synthetic FMU records and physics logs, no simulator: a
smooth reconfiguration passes every check, an abrupt stop fails the acceleration and jerk checks, the periods near a
contact are left out of the motion figures but not of the "all periods" ones, the transition ends at the first
approach after t_m, the quasi-static bound's arithmetic; and where the acceleration and jerk limits are read from
(the run file's parameters, else the FMU's modelDescription.xml, else a clear error).
"""

from __future__ import annotations

import json
import math
import struct
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from preimpact_nodes import experiment

Array = np.ndarray[Any, np.dtype[np.float64]]
DT = 1e-3
T_M = 3.0
END = 4.0  # the approach after t_m starts here
# libfranka's Panda table, as the FMU's start values would give it (here only the tests' fixture).
ACCELERATION = [15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0]
JERK = [7500.0, 3750.0, 5000.0, 6250.0, 7500.0, 10000.0, 10000.0]
LIMITS = experiment.MotionLimits(ACCELERATION, JERK, "test")
EFFORT = [87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0]
# Rectangular contacts off the 1 ms grid (t_on, t_off, peak force [N]): one per phase.
CONTACTS = ((1.5004, 1.5084, 20.2), (4.5004, 4.5084, 30.3))


def smoothstep(x: Array) -> Array:
    """0 → 1 with zero slope and curvature at both ends (the quintic 10x³ − 15x⁴ + 6x⁵)."""
    x = np.clip(x, 0.0, 1.0)
    return x**3 * (10.0 - 15.0 * x + 6.0 * x**2)


def record(duration: float = 6.0) -> dict[str, Array]:
    """A run's FMU record: hold, approach and retreat before t_m; after it a smooth 0.8 s null-space move of joint 2
    (q̇*₂ = 0.2 sin² rad/s) while τ2 goes −30 → −20 N·m and τ3 2 → 10 N·m and w 0.001 → 0.004; the next pre-impact
    move, and the approach from `END`. Each contact adds a smooth 20 ms, 2 N·m bump to |τ2|."""
    t = np.round(np.arange(int(round(duration / DT)) + 1) * DT, 9)
    s = (t - T_M) / 0.8
    blend = smoothstep(s)
    rec: dict[str, Array] = {"t": t}
    tau = np.full((len(t), 7), 5.0)
    tau[:, 1] = -30.0 + 10.0 * blend
    tau[:, 2] = 2.0 + 8.0 * blend
    for t_on, t_off, _ in CONTACTS:
        u = (t - round(0.5 * (t_on + t_off), 3)) / 0.02 + 0.5  # centred on a period: its peak is sampled
        tau[:, 1] -= np.where((u > 0) & (u < 1), 2.0 * np.sin(np.pi * np.clip(u, 0, 1)) ** 2, 0.0)
    for i in range(7):
        rec[f"tau[{i + 1}]"] = tau[:, i]
        rec[f"dq_star[{i + 1}]"] = np.zeros(len(t))
        rec[f"q_star[{i + 1}]"] = np.zeros(len(t))
    rec["dq_star[2]"] = np.where((s > 0) & (s < 1), 0.2 * np.sin(np.pi * np.clip(s, 0, 1)) ** 2, 0.0)
    phase = np.zeros(len(t))
    phase[(t >= 0.2) & (t < 1.0)] = 1
    phase[(t >= 1.0) & (t < 1.51)] = 3
    phase[(t >= 1.51) & (t < 2.5)] = 5
    phase[(t >= 3.1) & (t < 3.9)] = 1
    phase[(t >= 3.9) & (t < END)] = 2
    phase[(t >= END) & (t < 4.51)] = 3
    phase[t >= 4.51] = 5
    rec["phase"] = phase
    rec["w"] = 0.001 + 0.003 * blend
    reference = np.array([0.5, 0.0, 0.2])
    for i in range(3):
        rec[f"reference.position[{i + 1}]"] = np.full(len(t), reference[i])
        rec[f"reference.velocity[{i + 1}]"] = np.zeros(len(t))
        rec[f"tool.velocity[{i + 1}]"] = np.zeros(len(t))
        rec[f"tool.position[{i + 1}]"] = np.full(len(t), reference[i])
    rec["tool.position[1]"] = rec["tool.position[1]"] + 1e-4 * np.sin(np.pi * np.clip(s, 0, 1))  # 0.1 mm off
    rec["tool.velocity[3]"] = np.where(phase == 3, -0.01, 0.0)
    rec["reference.velocity[3]"] = np.where(phase == 3, -0.01, 0.0)
    rec["in.impact.force"] = np.where(t < T_M, 20.0, 30.0)
    rec["effective_mass"] = np.full(len(t), 8.0)
    rec["predicted_impulse"] = np.full(len(t), 0.1)
    return rec


def physics(contacts: tuple[tuple[float, float, float], ...] = CONTACTS) -> dict[str, Array]:
    """The node's physics log: 0.1 ms substeps within 30 ms of each contact, a rectangular normal force, tool v_z
    −10 mm/s before and +2.2 mm/s after, the contact's joint torques 0.4 N·m/N on joint 2."""
    ts = [np.round(c[0] - 0.03 + np.arange(int(round((c[1] - c[0] + 0.06) / 1e-4)) + 1) * 1e-4, 7) for c in contacts]
    t = np.concatenate(ts)
    fn = np.zeros(len(t))
    vz = np.full(len(t), -0.01)
    for t_on, t_off, peak in contacts:
        fn[(t >= t_on - 1e-9) & (t <= t_off + 1e-9)] = peak
        vz[(t > t_off) & (t < t_off + 0.03)] = 0.0022
    out = {"t": t, "fn": fn, "tool_vz": vz}
    for i in range(1, 8):
        out[f"tau_c{i}"] = (0.4 if i == 2 else 0.05) * fn
    return out


def loop(rec: dict[str, Array], phys: dict[str, Array] | None = None) -> experiment.Loop:
    return experiment.Loop(Path("."), rec, physics() if phys is None else phys, 1.0, {"steps": 0})


def schedule(t_m: float | None = T_M) -> experiment.Schedule:
    return experiment.Schedule([], [], 6.0, t_m)


def analysed(rec: dict[str, Array], phys: dict[str, Array] | None = None) -> dict[str, Any]:
    return experiment.analyse(loop(rec, phys), schedule(), EFFORT, LIMITS)


def test_a_smooth_transition_passes_every_check() -> None:
    phases = analysed(record())
    assert set(phases) == {"without", "with"}
    wo, wi = phases["without"], phases["with"]
    assert wo["peak_abs_tau_phase"][1] == pytest.approx(32.0, abs=1e-3)  # the contact's bump on the −30 hold
    assert wi["peak_abs_tau_phase"][1] == pytest.approx(30.0, abs=1e-9)  # at t_m, before the transition lowers it
    assert wi["peak_abs_tau"][1] == pytest.approx(22.0, abs=1e-3)  # the impact window sees the new posture only
    tr = wi["transition"]
    assert tr["start_s"] == T_M and tr["end_s"] == pytest.approx(END) and tr["duration_s"] == pytest.approx(1.0)
    assert tr["joint_moving_most"] == 2
    # q̇*₂ = A sin²(πs): max q̈* = Aπ/T, max q⃛* = 2Aπ²/T², sampled at 1 ms.
    assert tr["acceleration_ratio"][1] == pytest.approx(0.2 * math.pi / 0.8 / 7.5, rel=1e-3)
    assert tr["jerk_ratio"][1] == pytest.approx(2 * 0.2 * math.pi**2 / 0.8**2 / 3750.0, rel=1e-2)
    assert tr["max_tool_deviation_m"] == pytest.approx(1e-4, rel=1e-4)
    assert tr["hold_before"][1] == pytest.approx(30.0) and tr["hold_after"][1] == pytest.approx(20.0)
    assert all(tr["quasi_static"])
    # w reaches 0.004 at s = 1 (t = 3.8 s); within 1 % from where the quintic passes 1 − 0.04 / 3.
    assert 0.6 < tr["settle_s"] < 0.8, tr["settle_s"]
    # The bump's steepest slope, 2π/0.02 N·m/s, seen as a 1 ms secant (a little lower).
    assert 0.98 * 2.0 * math.pi / 0.02 < wo["max_torque_rate"]["max"] <= 2.0 * math.pi / 0.02
    checks = experiment.run_checks(phases)
    failed = {k: c for k, c in checks.items() if c["ok"] is False}
    assert not failed, failed
    assert all(c["ok"] is True for k, c in checks.items() if k != "impact_window_tau2_reduction"), checks
    assert checks["impact_window_tau2_reduction"]["value"] == pytest.approx(1 - 22.0 / 32.0, abs=1e-4)
    assert checks["whole_phase_tau2_lower_with"]["value"] == pytest.approx(30.0)
    assert checks["force_errors_within_3pct"]["value"] == pytest.approx(0.01, rel=1e-6)
    json.dumps(checks, allow_nan=False)  # plain JSON: no NaN reaches the summary's checks


def test_an_abrupt_stop_fails_the_acceleration_and_jerk_checks() -> None:
    """q̇*₂ rises smoothly to 1 rad/s, then stops within 10 ms: 100 rad/s² (13× joint 2's 7.5) and a jerk step of
    1e5 rad/s³ (27× its 3750). The torque rate, unchanged, still passes."""
    rec = record()
    t = rec["t"]
    rise = np.clip((t - T_M) / 0.5, 0.0, 1.0)
    dq = np.sin(0.5 * np.pi * rise) ** 2
    dq[t >= 3.6] = np.clip(1.0 - (t[t >= 3.6] - 3.6) / 0.01, 0.0, 1.0)
    rec["dq_star[2]"] = dq
    phases = analysed(rec)
    tr = phases["with"]["transition"]
    assert tr["acceleration_ratio"][1] == pytest.approx(100.0 / 7.5, rel=1e-6)
    assert tr["jerk_ratio"][1] == pytest.approx(1e5 / 3750.0, rel=1e-6)
    checks = experiment.run_checks(phases)
    assert checks["acceleration_within_limits"]["ok"] is False
    assert checks["acceleration_within_limits"]["value"] == pytest.approx(100.0 / 7.5, rel=1e-6)
    assert checks["jerk_within_limits"]["ok"] is False
    assert checks["torque_rate_within_limit"]["ok"] is True
    assert phases["without"]["motion"]["max_acceleration_ratio"] == 0.0  # the stop is after t_m: not without's


@pytest.mark.parametrize(("at", "counted"), [(1.502, False), (1.515, True)])
def test_the_periods_near_a_contact_are_left_out_but_the_all_periods_figure_keeps_them(
    at: float, counted: bool
) -> None:
    """A 0.05 rad/s pulse of q̇*₁ three periods long, inside the contact's [t_on − 3Δt, t_off + 3Δt] (1.4974–1.5114 s:
    the rows 1.498–1.511 s, 14 of them) or four periods after it."""
    rec = record()
    t = rec["t"]
    rec["dq_star[1]"] = np.where((t >= at - 1e-9) & (t < at + 0.003 - 1e-9), 0.05, 0.0)
    motion = analysed(rec)["without"]["motion"]
    assert motion["excluded_periods"] == 14
    assert motion["acceleration_ratio_all"][0] == pytest.approx(0.05 / DT / 15.0, rel=1e-6)
    assert motion["jerk_ratio_all"][0] == pytest.approx(0.05 / DT**2 / 7500.0, rel=1e-6)
    expected = 0.05 / DT / 15.0 if counted else 0.0
    assert motion["acceleration_ratio"][0] == pytest.approx(expected, rel=1e-6, abs=1e-12)
    checks = experiment.run_checks(analysed(rec))
    assert checks["acceleration_within_limits"]["ok"] is (not counted)


def test_the_transition_ends_at_the_first_approach_that_starts_after_t_m() -> None:
    """An approach under way at t_m (2.8–3.2 s) is not the end; the next start of phase 3 (4.0 s) is. w steps to its
    final value at 3.5 s: settled 0.5 s after t_m, though it came within 1 % once before, at 3.2 s."""
    rec = record()
    t = rec["t"]
    phase = rec["phase"]
    phase[(t >= 2.8) & (t < 3.2)] = 3
    phase[(t >= 3.2) & (t < 3.4)] = 5
    rec["w"] = np.where(t >= 3.5, 2.0, 1.0) + np.where((t >= 3.2) & (t < 3.25), 1.0, 0.0)
    assert experiment.approach_start_after(rec, T_M) == int(round(END / DT))
    assert experiment.approach_start_after(rec, 2.7) == int(round(2.8 / DT))
    assert experiment.approach_start_after(rec, 5.0) is None
    tr = analysed(rec)["with"]["transition"]
    assert tr["end_s"] == pytest.approx(END) and tr["duration_s"] == pytest.approx(END - T_M)
    assert tr["settle_s"] == pytest.approx(0.5)
    assert tr["w_end"] == 2.0
    rec["phase"] = np.where(t >= T_M, 1.0, phase)  # no approach after t_m: no transition to measure
    assert analysed(rec)["with"]["transition"] is None
    checks = experiment.run_checks(analysed(rec))
    assert checks["tool_deviation_within_0p5mm"]["ok"] is None and checks["quasi_static_all_joints"]["ok"] is None


def test_the_quasi_static_bound_is_one_point_one_times_the_larger_hold_plus_two() -> None:
    assert experiment.quasi_static_bound([10.0, 3.0], [12.0, 1.0]) == pytest.approx([15.2, 5.3])
    # In a run: τ4 holds 5 N·m on both sides (bound 7.5) but peaks at 8 in the transition; τ1 holds 10 then 12 (bound
    # 15.2) and peaks at 15.
    rec = record()
    t = rec["t"]
    bump = np.sin(np.pi * np.clip((t - 3.2) / 0.4, 0.0, 1.0)) ** 2
    rec["tau[1]"] = (
        np.where(t < 3.5, 10.0, 12.0) + 3.0 * np.where(t >= 3.5, bump, 0.0) + 5.0 * np.where(t < 3.5, bump, 0.0)
    )
    rec["tau[4]"] = 5.0 + 3.0 * bump
    tr = analysed(rec)["with"]["transition"]
    assert tr["hold_before"][0] == pytest.approx(10.0) and tr["hold_after"][0] == pytest.approx(12.0)
    assert tr["quasi_static_bound"][0] == pytest.approx(15.2) and tr["quasi_static_bound"][3] == pytest.approx(7.5)
    assert tr["peak_abs_tau"][0] == pytest.approx(15.0, abs=1e-4) and tr["peak_abs_tau"][3] == pytest.approx(8.0)
    assert tr["quasi_static"][0] is True and tr["quasi_static"][3] is False
    check = experiment.run_checks(analysed(rec))["quasi_static_all_joints"]
    assert check["ok"] is False and check["value"] == pytest.approx(8.0 / 7.5)


def fake_fmu(path: Path, starts: dict[str, float]) -> Path:
    """An FMU zip whose modelDescription.xml (FMI 2.0) declares the Real parameters `starts`, plus one other."""
    rows = [
        f'<ScalarVariable name="{n}" valueReference="{k}" causality="parameter"><Real start="{v!r}"/></ScalarVariable>'
        for k, (n, v) in enumerate({"alpha": 1.0, **starts}.items())
    ]
    xml = (
        '<?xml version="1.0" encoding="UTF-8"?><fmiModelDescription fmiVersion="2.0" modelName="PreImpact">'
        f"<ModelVariables>{''.join(rows)}</ModelVariables></fmiModelDescription>"
    )
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("modelDescription.xml", xml)
    return path


def bounds(scale: float = 1.0) -> dict[str, float]:
    table = {f"bounds.acceleration[{i + 1}]": scale * a for i, a in enumerate(ACCELERATION)}
    return table | {f"bounds.jerk[{i + 1}]": scale * j for i, j in enumerate(JERK)}


def run_json(path: Path, fmu: Path, parameters: dict[str, float]) -> Path:
    path.write_text(json.dumps({"fmu": str(fmu), "robots": [{"id": "panda0", "parameters": parameters}]}))
    return path


def test_the_limits_come_from_the_fmu_s_start_values(tmp_path: Path) -> None:
    fmu = fake_fmu(tmp_path / "PreImpact.fmu", bounds(2.0))
    limits = experiment.motion_limits(run_json(tmp_path / "run.json", fmu, {"alpha": 1.0}))
    assert limits.acceleration == [2.0 * a for a in ACCELERATION] and limits.jerk == [2.0 * j for j in JERK]
    assert "modelDescription.xml" in limits.source
    # A parameter the run file sets wins over the start value; the others still come from the FMU.
    limits = experiment.motion_limits(run_json(tmp_path / "run.json", fmu, {"bounds.acceleration[2]": 3.0}))
    assert limits.acceleration[1] == 3.0 and limits.acceleration[0] == 30.0 and limits.jerk[6] == 20000.0
    assert "run file" in limits.source and "modelDescription.xml" in limits.source
    with_inf = fake_fmu(tmp_path / "inf.fmu", bounds() | {"bounds.jerk[7]": math.inf})
    assert experiment.motion_limits(run_json(tmp_path / "run.json", with_inf, {})).jerk[6] == math.inf


def test_the_limits_come_from_the_run_file_s_parameters(tmp_path: Path) -> None:
    """`run_file`'s own output, every bound given as a parameter: the FMU it names is not needed (nor read)."""
    material = experiment.Material()
    plant = experiment.Plant(0.75)
    run = experiment.run_file(
        tmp_path / "run.json", 0.75, plant, material, "precise", experiment.experiment_schedule(True), bounds(0.5)
    )
    doc = json.loads(run.read_text())
    doc["fmu"] = str(tmp_path / "absent.fmu")
    run.write_text(json.dumps(doc))
    limits = experiment.motion_limits(run)
    assert limits.acceleration == [0.5 * a for a in ACCELERATION] and limits.jerk == [0.5 * j for j in JERK]
    assert limits.source == f"run file {run}"


def test_no_limits_in_either_place_is_a_clear_error(tmp_path: Path) -> None:
    old = fake_fmu(tmp_path / "old.fmu", {})  # an FMU built before the bounds
    with pytest.raises(experiment.ExperimentError, match=r"bounds\.acceleration\[1\].*has no start value.*xtask fmu"):
        experiment.motion_limits(run_json(tmp_path / "run.json", old, {}))
    with pytest.raises(experiment.ExperimentError, match=r"bounds\.jerk\[1\].*does not set it"):
        accelerations = {k: v for k, v in bounds().items() if k.startswith("bounds.acceleration")}
        experiment.motion_limits(run_json(tmp_path / "run.json", old, accelerations))


def test_a_bad_fmu_or_a_non_positive_limit_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(experiment.ExperimentError, match="does not exist"):
        experiment.motion_limits(run_json(tmp_path / "run.json", tmp_path / "absent.fmu", {}))
    (tmp_path / "broken.fmu").write_bytes(b"not a zip")
    with pytest.raises(experiment.ExperimentError, match="cannot read its modelDescription.xml"):
        experiment.motion_limits(run_json(tmp_path / "run.json", tmp_path / "broken.fmu", {}))
    with pytest.raises(experiment.ExperimentError, match=r"bounds\.jerk\[3\] = 0\.0"):
        experiment.motion_limits(
            run_json(tmp_path / "run.json", tmp_path / "x.fmu", bounds() | {"bounds.jerk[3]": 0.0})
        )


def png_height(path: Path) -> int:
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    return int(struct.unpack(">I", data[20:24])[0])


def summary_of(phases: dict[str, Any]) -> dict[str, Any]:
    return {
        "experiment": "experiment_1",
        "payload_kg": 0.75,
        "simulator": "MuJoCo x.y (synthetic)",
        "gains": "precise",
        "gains_note": "",
        "restitution_identified": 0.25,
        "map": experiment.Material().parameters(),
        "calibration": {"impacts": 6, "restitution_spread": 0.01, "duration_fit_rms": 0.04},
        "limits": {"motion": LIMITS.as_dict(), "torque_rate_Nm_per_s": experiment.TORQUE_RATE_LIMIT},
        "phases": phases,
        "checks": experiment.run_checks(phases),
    }


def test_the_reports_show_the_whole_phase_the_transition_and_the_checks(tmp_path: Path) -> None:
    rec = record()
    phases = analysed(rec)
    md = experiment.summary_md(summary_of(phases))
    assert "| peak abs τ2 over the whole phase [N·m] | 29.05 → 22.09 | 32.00 | 30.00 |" in md, md
    assert "| peak abs τ2 over the impact windows [N·m] | — | 32.00 | 22.00 |" in md, md
    assert "| peak abs τ3 over the whole phase [N·m] | 2.53 → 10.48 | 2.00 | 10.00 |" in md, md
    assert "## The reconfiguration after t_m" in md and "From t_m = 3.000 s" in md and "1.000 s" in md, md
    assert "| 2 | 30.00 | 20.00 | 30.00 | 35.00 | yes |" in md, md  # hold before, after, peak, 1.1 × 30 + 2, ok
    assert "## Checks" in md and "- `acceleration_within_limits`: pass" in md, md
    assert "- `impact_window_tau2_reduction_at_least_24pct`: pass (value 0.3125, limit 0.24)" in md, md
    found = experiment.findings(phases["without"], phases["with"])
    assert "Over the whole phase, transition included, peak abs τ2 falls from 32.00 to 30.00 N·m" in found[0]
    assert "Over the impact windows alone, peak abs τ2 falls from 32.00 to 22.00 N·m" in found[0]
    # An abrupt stop: the checks section says so.
    rec["dq_star[2]"] = np.where((rec["t"] >= T_M) & (rec["t"] < 3.5), 1.0, 0.0)
    md = experiment.summary_md(summary_of(analysed(rec)))
    assert "- `acceleration_within_limits`: FAIL" in md and "- `jerk_within_limits`: FAIL" in md, md


def test_the_figure_shades_the_transition_and_works_without_t_m(tmp_path: Path) -> None:
    """With a transition the figure gets the q̇* panel (taller); a run without t_m (the gains check) still draws."""
    rec = record()
    tr = analysed(rec)["with"]["transition"]
    experiment.figure(tmp_path / "with.png", loop(rec), schedule(), "synthetic", "MuJoCo", tr)
    experiment.figure(tmp_path / "without.png", loop(rec), schedule(None), "synthetic")
    assert png_height(tmp_path / "with.png") > png_height(tmp_path / "without.png") > 0
    phases = experiment.analyse(loop(rec), schedule(None), EFFORT, LIMITS)
    assert set(phases) == {"without"} and "transition" not in phases["without"]
    checks = experiment.run_checks(phases)
    assert checks["whole_phase_tau2_lower_with"]["ok"] is None and checks["force_errors_within_3pct"]["ok"] is True
