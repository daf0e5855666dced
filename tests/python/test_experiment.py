"""The main job's pipeline end to end, shortened: calibration in MuJoCo, `preimpact identify`, experiment 1 with
one impact per phase through preimpact-bridge and PreImpact.fmu, and the reports (bridge/python/preimpact_nodes/
experiment.py). Checks the outputs, not the process: every key of summary.json present, values finite, each impact's
peak force within 10 % of its request (the identified map at work), w at contact larger with pre-configuration than
without (level 2 at work), the figure written.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from conftest import ROOT, binary, fmu_path

IMPACT_KEYS = {
    "desired_force_N",
    "peak_force_N",
    "impulse_Ns",
    "approach_speed_mps",
    "m_eff_kg",
    "w_at_contact",
    "tau_impact_peak",
}
SUMMARY_KEYS = {
    "experiment",
    "payload_kg",
    "simulator",
    "gains",
    "restitution_identified",
    "map",
    "phases",
    "limits",
    "checks",
}
CHECK_KEYS = {
    "acceleration_within_limits",
    "jerk_within_limits",
    "torque_rate_within_limit",
    "tool_deviation_within_0p5mm",
    "whole_phase_tau2_lower_with",
    "quasi_static_all_joints",
    "force_errors_within_3pct",
    "impact_window_tau2_reduction",
    "impact_window_tau2_reduction_at_least_24pct",
}
TRANSITION_KEYS = {
    "start_s",
    "end_s",
    "duration_s",
    "settle_s",
    "max_tool_deviation_m",
    "max_tool_vz_mps",
    "acceleration_ratio",
    "jerk_ratio",
    "peak_abs_tau",
    "hold_before",
    "hold_after",
    "quasi_static_bound",
    "quasi_static",
    "joint_moving_most",
}
MAP_KEYS = {"effective_duration", "mass_exponent", "speed_exponent", "reference_mass", "reference_speed"}


def finite(x: Any, where: str) -> None:
    if isinstance(x, dict):
        for k, v in x.items():
            finite(v, f"{where}.{k}")
    elif isinstance(x, list):
        for i, v in enumerate(x):
            finite(v, f"{where}[{i}]")
    elif isinstance(x, float):
        assert math.isfinite(x), f"{where} = {x}"


def test_short_experiment_through_the_whole_pipeline(tmp_path: Path) -> None:
    fmu_path(2)  # fails with the reason when the FMU is not packaged
    bridge = Path(os.environ.get("PREIMPACT_BRIDGE_BIN", ROOT / "target" / "debug" / "preimpact-bridge"))
    assert bridge.is_file(), f"{bridge}: build it with `cargo build -p preimpact-bridge`"
    env = {**os.environ, "PREIMPACT_BIN": str(binary()), "PREIMPACT_BRIDGE_BIN": str(bridge)}
    cmd = [sys.executable, "-m", "preimpact_nodes.experiment", "run", "--short", "--only", "experiment_1"]
    cmd += ["--out", str(tmp_path), "--skip-gains-check"]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=600, env=env)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "[experiment_1] calibration" in done.stdout, done.stdout  # progress is shown

    out = tmp_path / "experiment_1"
    summary = json.loads((out / "summary.json").read_text())
    assert SUMMARY_KEYS <= summary.keys(), summary.keys()
    assert MAP_KEYS <= summary["map"].keys()
    assert summary["payload_kg"] == 0.75
    finite(summary, "summary")
    assert 0.0 < summary["restitution_identified"] < 1.0
    phases = summary["phases"]
    assert set(phases) == {"without", "with"}, phases.keys()
    for name, phase in phases.items():
        assert len(phase["peak_abs_tau"]) == 7
        # The whole phase holds its impact windows (t_m falls after the first impact's retreat).
        whole, window = phase["peak_abs_tau_phase"], phase["peak_abs_tau"]
        assert all(a >= b for a, b in zip(whole, window, strict=True)), f"{name}: {whole} vs {window}"
        assert len(phase["max_torque_rate"]["per_joint"]) == 7 and phase["max_torque_rate"]["max"] > 0.0
        motion = phase["motion"]
        assert motion["periods"] > motion["excluded_periods"] > 0, motion  # each phase has a contact
        for key in ("acceleration_ratio", "jerk_ratio"):
            assert all(0.0 <= a <= b for a, b in zip(motion[key], motion[key + "_all"], strict=True)), motion
        assert phase["ee_z_rms_error_m"] >= 0.0
        assert len(phase["impacts"]) == 1, f"{name}: {phase['impacts']}"
        for impact in phase["impacts"]:
            assert IMPACT_KEYS <= impact.keys(), impact.keys()
            assert len(impact["tau_impact_peak"]) == 7
            desired, peak = impact["desired_force_N"], impact["peak_force_N"]
            assert abs(peak - desired) <= 0.1 * desired, f"{name}: {peak:.2f} N for {desired} N"
    transition = phases["with"]["transition"]
    assert transition is not None and TRANSITION_KEYS <= transition.keys(), transition
    assert transition["start_s"] == summary["t_m_s"] < transition["end_s"] < phases["with"]["impacts"][0]["t_s"]
    assert 1 <= transition["joint_moving_most"] <= 7
    assert len(summary["limits"]["motion"]["acceleration"]) == 7 and len(summary["limits"]["motion"]["jerk"]) == 7
    checks = summary["checks"]
    assert CHECK_KEYS <= checks.keys(), checks.keys()
    for name, check in checks.items():
        assert check["value"] is not None, f"{name}: {check}"  # both phases and a transition: every check decided
        assert name == "impact_window_tau2_reduction" or isinstance(check["ok"], bool), f"{name}: {check}"
    w = [phases[p]["impacts"][0]["w_at_contact"] for p in ("without", "with")]
    assert w[1] > w[0], f"w at contact {w[0]} without, {w[1]} with pre-configuration"
    commands = summary["commands"]
    assert commands["missed"] == 0 and commands["applied"] == commands["steps"] > 0, commands
    md = (out / "summary.md").read_text()
    assert "29.05" in md and "What agrees, what differs" in md
    assert "peak abs τ2 over the whole phase" in md and "## The reconfiguration after t_m" in md and "## Checks" in md
    assert f"{commands['steps']} control periods, {commands['steps']} of the FMU's commands applied, 0 missed" in md
    png = (out / "figure.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 20_000


def test_a_loop_that_missed_commands_is_refused(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A run whose node held instead of applying some of the controller's commands (a starved machine) is not
    the controller's run: closed_loop refuses it and says how many were missed; a clean one passes through."""
    from preimpact_nodes import experiment, launch

    def fake_loop(missed: int) -> Any:
        def run_loop(*args: Any, **kwargs: Any) -> launch.LoopResult:
            stats = {"steps": 100, "applied": 100 - missed, "missed": missed}
            return launch.LoopResult(0, {}, {"panda0": 0}, {"panda0": stats}, wall_s=1.0)

        return run_loop

    monkeypatch.setattr(experiment, "read_record", lambda path: {})
    monkeypatch.setattr(experiment, "read_physics", lambda path: {})
    plant = experiment.Plant(0.75)
    monkeypatch.setattr(launch, "run_loop", fake_loop(3))
    with pytest.raises(experiment.ExperimentError, match="missed 3 of 100 commands"):
        experiment.closed_loop(tmp_path, tmp_path / "run.json", plant)
    monkeypatch.setattr(launch, "run_loop", fake_loop(0))
    loop = experiment.closed_loop(tmp_path, tmp_path / "run.json", plant)
    assert loop.commands == {"steps": 100, "applied": 100, "missed": 0}
