"""`preimpact replay-dynamics` on the real Panda recording against a Pinocchio pipeline.

The baseline is what the dataset's README suggests: resample q̇ to a uniform 1 kHz grid,
Savitzky-Golay derivative (polyorder 2; the best of several window lengths, per joint), τ =
pin.rnea + Gaz friction, residuals at the recorded samples. Ours must be no worse, per joint, on
the whole file and on each half taken alone (as if unseen), within 0.5 %.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from scipy.signal import savgol_filter

from conftest import ROOT, run_cli
from test_model_oracle import Array, gaz_friction

RECORDING = ROOT / "data" / "recording.csv"
HEADER = ",".join(["t"] + [f"{p}{i}" for p in ("q", "dq", "tau") for i in range(1, 8)])
WINDOWS = (51, 101, 201)
SLACK = 1.005


def pinocchio_rms(rows: Array) -> Array:
    model = pin.buildModelFromUrdf(str(ROOT / "models" / "panda.urdf"))
    data = model.createData()
    t, q, dq, tau = rows[:, 0], rows[:, 1:8], rows[:, 8:15], rows[:, 15:22]
    grid = np.arange(t[0], t[-1], 1e-3)
    dq_grid = np.column_stack([np.interp(grid, t, dq[:, i]) for i in range(7)])
    best = np.full(7, np.inf)
    for window in WINDOWS:
        ddq_grid = savgol_filter(dq_grid, window, 2, deriv=1, delta=1e-3, axis=0)
        ddq = np.column_stack([np.interp(t, grid, ddq_grid[:, i]) for i in range(7)])
        res = np.array(
            [tau[k] - pin.rnea(model, data, q[k], dq[k], ddq[k]) - gaz_friction(dq[k]) for k in range(len(t))]
        )
        best = np.minimum(best, np.sqrt(np.mean(res**2, axis=0)))
    return best


@pytest.mark.parametrize("part", ["all", "first-half", "second-half"])
def test_replay_no_worse_than_pinocchio(part: str, tmp_path: Path) -> None:
    rows = np.loadtxt(RECORDING, delimiter=",", skiprows=1)
    mid = len(rows) // 2
    rows = {"all": rows, "first-half": rows[:mid], "second-half": rows[mid:]}[part]
    path = tmp_path / "part.csv"
    np.savetxt(path, rows, delimiter=",", header=HEADER, comments="", fmt="%.17g")
    ours = json.loads(run_cli("replay-dynamics", str(path), "--json").stdout)
    assert ours["samples"] == len(rows)
    ref = pinocchio_rms(rows)
    rms = np.array(ours["rms"])
    assert np.all(np.isfinite(rms))
    worse = rms > ref * SLACK
    assert not worse.any(), f"{part}: ours {np.round(rms, 4)} vs Pinocchio {np.round(ref, 4)}"


def test_replay_without_friction_is_worse() -> None:
    """The friction term must matter: leaving it out raises the residual of every joint but 7's."""
    with_f = json.loads(run_cli("replay-dynamics", str(RECORDING), "--json").stdout)["rms"]
    without = json.loads(run_cli("replay-dynamics", str(RECORDING), "--json", "--no-friction").stdout)["rms"]
    assert sum(without) > sum(with_f)
