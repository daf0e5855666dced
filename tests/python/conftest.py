"""Shared fixtures: where the repository and the `preimpact` binary are."""

from __future__ import annotations

import json
import os
import subprocess
import tempfile
import zipfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[2]


def binary() -> Path:
    """The CLI under test: $PREIMPACT_BIN, else the debug build that the test command makes."""
    path = Path(os.environ.get("PREIMPACT_BIN", ROOT / "target" / "debug" / "preimpact"))
    if not path.is_file():
        pytest.fail(f"preimpact binary not found at {path}: build it first (cargo build)")
    return path


def run_cli(*args: str, check: bool = True) -> subprocess.CompletedProcess[str]:
    """Runs the CLI with a time limit and returns the completed process."""
    proc = subprocess.run([str(binary()), *args], capture_output=True, text=True, timeout=120)
    if check and proc.returncode != 0:
        raise AssertionError(f"preimpact {' '.join(args)} failed: {proc.stderr.strip()}")
    return proc


def cli_json(*args: str) -> dict[str, Any]:
    """Runs the CLI with --json and parses its one JSON object."""
    out: dict[str, Any] = json.loads(run_cli(*args, "--json").stdout)
    return out


def assert_absolute_schedule(stats: dict[str, Any], steps: int, step_ns: int) -> None:
    """A node's realtime run kept an absolute schedule (period k starts at t0 + k·Δt), checked from its own
    stats in a way that holds on a loaded machine too.

    Never faster than real time. And the wall time exceeds max(simulated time, the node's working time) by
    little: a relative schedule (sleep Δt after each period's work) would exceed it by min(simulated time,
    working time), all of it, whatever the machine's speed; an absolute one only by the last periods' lateness.
    """
    rtf = stats["real_time_factor"]
    sim_s = steps * step_ns * 1e-9
    wall_s = sim_s / rtf
    cost = stats["step_cost_us"]
    work_s = steps * (cost["physics"] + cost["wait"] + cost["node"]) * 1e-6
    assert rtf <= 1.02, f"ran faster than real time: {stats}"
    excess = wall_s - max(sim_s, work_s)
    bound = 0.5 * min(sim_s, work_s) + 3 * step_ns * 1e-9
    assert excess <= bound, f"wall {wall_s:.3f} s for {sim_s:.3f} s simulated and {work_s:.3f} s of work: {stats}"


@pytest.fixture(scope="session")
def root() -> Path:
    return ROOT


FMU_DIR = ROOT / "target" / "fmu"


def fmu_path(fmi_version: int) -> Path:
    """The packaged FMU of `fmi_version` (2 or 3) that `cargo xtask fmu` writes."""
    name = {2: "PreImpact.fmu", 3: "PreImpact-fmi3.fmu"}[fmi_version]
    path = FMU_DIR / name
    if not path.is_file():
        pytest.fail(f"{path} not found: package the FMUs first (cargo xtask fmu)")
    return path


@pytest.fixture(scope="module", params=[2, 3], ids=lambda v: f"fmi{v}")
def fmi_version(request: pytest.FixtureRequest) -> int:
    """Each FMU test runs for the FMI 2.0 and the FMI 3.0 FMU."""
    version: int = request.param
    return version


@pytest.fixture(scope="module")
def unzipdir(fmi_version: int) -> Iterator[Path]:
    """The FMU of `fmi_version`, extracted once per module into a temporary directory."""
    with tempfile.TemporaryDirectory(prefix="preimpact-fmu-") as tmp, zipfile.ZipFile(fmu_path(fmi_version)) as z:
        z.extractall(tmp)
        yield Path(tmp)


@pytest.fixture
def procs(tmp_path: Path) -> Iterator[Any]:
    """Processes a bridge test starts (bridge_support.Procs): killed by PID and reaped when the test ends."""
    from bridge_support import Procs

    p = Procs(tmp_path)
    try:
        yield p
    finally:
        p.close()
