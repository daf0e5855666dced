"""Replay node: streams a recording of the real Panda (data/recording.csv) as states, at its own time stamps.

    python -m preimpact_nodes.replay_node --robot panda0 --recording data/recording.csv [--log OUT.csv]

State k is sample k: `t_ns = round(t·1e9)`, q and q̇ as recorded, f = 0. The plant ignores τ (it is a
recording) but keeps each command's τ. A gap between samples longer than `timeouts.command_ns` sets GAP on
the later sample's state. At the end of the recording the node goes to STOPPED and sends the `stopped` event.

The run log (`--log`) is `k,t,q1..n,dq1..n,tau_measured1..n,tau_command1..n,tau_model1..n,flags`: the
measured torque from the recording, the FMU's command (empty where the command was missed), and the model's
inverse dynamics (RNEA + Gaz friction) from `preimpact replay-dynamics <csv> --torques-csv OUT`, computed
once at start-up and interpolated to the samples' times (empty if the CLI is not available).
"""

from __future__ import annotations

import argparse
import math
import subprocess
import sys
import tempfile
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from pathlib import Path
from typing import Final

import numpy as np

from . import node
from . import protocol as p
from .node import ConfigError, FloatArray, HoldFn, RunConfig, RunRecord

ROOT: Final = Path(__file__).resolve().parents[3]
DEFAULT_URDF: Final = ROOT / "models" / "panda.urdf"
DEFAULT_BINARIES: Final = (ROOT / "target" / "release" / "preimpact", ROOT / "target" / "debug" / "preimpact")
DEFAULT_DAMPING: Final = [10.0, 10.0, 10.0, 10.0, 3.0, 3.0, 3.0]


def effort_limits(urdf: Path) -> FloatArray:
    """`<limit effort>` of the URDF's moving joints, in file order."""
    limits = [
        float(limit.get("effort", "inf"))
        for j in ET.parse(urdf).getroot().iter("joint")
        if j.get("type") in ("revolute", "continuous", "prismatic")
        for limit in [j.find("limit")]
        if limit is not None
    ]
    return np.array(limits)


class Recording:
    """The `data/` CSV: `t,q1..qn,dq1..dqn,tau1..taun` (SI units), time strictly increasing."""

    def __init__(self, path: Path) -> None:
        with path.open() as f:
            header = f.readline().strip().split(",")
        n = (len(header) - 1) // 3
        want = ["t", *(f"{c}{i}" for c in ("q", "dq", "tau") for i in range(1, n + 1))]
        if header != want:
            raise ValueError(f"{path}: columns must be {','.join(want)}, got {','.join(header)}")
        data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
        if data.shape[0] == 0:
            raise ValueError(f"{path}: no samples")
        if not np.isfinite(data).all():
            raise ValueError(f"{path}: non-finite values")
        self.path = path
        self.joints = n
        self.t = data[:, 0]
        self.t_ns = np.rint(self.t * 1e9).astype(np.int64)
        if (np.diff(self.t_ns) <= 0).any():
            i = int(np.argmax(np.diff(self.t_ns) <= 0)) + 1
            raise ValueError(f"{path}: time does not increase strictly at sample {i}")
        self.q = data[:, 1 : 1 + n]
        self.dq = data[:, 1 + n : 1 + 2 * n]
        self.tau = data[:, 1 + 2 * n : 1 + 3 * n]
        self.rows = data.shape[0]


def find_preimpact(explicit: Path | None) -> Path | None:
    if explicit is not None:
        return explicit
    return next((b for b in DEFAULT_BINARIES if b.is_file()), None)


def model_torques(recording: Recording, binary: Path | None) -> tuple[FloatArray, str | None]:
    """τ_model at each sample (NaN if unavailable) and why it is unavailable."""
    nan = np.full((recording.rows, recording.joints), np.nan)
    if binary is None:
        return nan, "no preimpact binary (target/release/preimpact, target/debug/preimpact; --preimpact-bin)"
    with tempfile.TemporaryDirectory(prefix="preimpact-replay-") as tmp:
        out = Path(tmp) / "torques.csv"
        try:
            proc = subprocess.run(
                [str(binary), "replay-dynamics", str(recording.path), "--torques-csv", str(out)],
                capture_output=True,
                text=True,
                timeout=300,
            )
        except (OSError, subprocess.TimeoutExpired) as e:
            return nan, f"{binary} replay-dynamics failed: {e}"
        if proc.returncode != 0 or not out.is_file():
            return nan, f"{binary} replay-dynamics --torques-csv failed: {proc.stderr.strip()[-300:]}"
        with out.open() as f:
            header = f.readline().strip().split(",")
        n = recording.joints
        want = ["t", *(f"tau_model{i}" for i in range(1, n + 1))]
        if header != want:
            return nan, f"{out.name}: columns {header}, expected {want}"
        m = np.loadtxt(out, delimiter=",", skiprows=1, ndmin=2)
    if m.shape[0] < 2:
        return nan, "replay-dynamics wrote fewer than 2 rows"
    # The CLI may resample the recording uniformly; bring its torques back to the samples' times.
    cols = [np.interp(recording.t, m[:, 0], m[:, 1 + j], left=np.nan, right=np.nan) for j in range(n)]
    return np.column_stack(cols), None


class ReplayPlant:
    """`node.Plant` of a recording: states at the recorded time stamps, commands kept, τ never applied."""

    def __init__(self, recording: Recording, limits: FloatArray, tau_model: FloatArray) -> None:
        if limits.shape != (recording.joints,):
            raise ValueError(f"{recording.joints} joints in the recording, {limits.shape[0]} effort limits")
        self.rec = recording
        self._limits = limits
        self.tau_model = tau_model
        self.tau_command = np.full((recording.rows, recording.joints), np.nan)
        self.gap_ns = node.DEFAULT_COMMAND_NS
        self._zero = np.zeros(recording.joints)

    @property
    def joints(self) -> int:
        return self.rec.joints

    @property
    def effort_limits(self) -> FloatArray:
        return self._limits

    @property
    def default_damping(self) -> list[float]:
        return (DEFAULT_DAMPING + [3.0] * self.joints)[: self.joints]

    def configure(self, config: RunConfig) -> None:
        if config.scene:
            raise ConfigError(f"unknown scene key(s) {', '.join(sorted(config.scene))}: the replay node has none")
        self.gap_ns = config.command_ns

    def reset(self) -> tuple[FloatArray, FloatArray]:
        self.tau_command[:] = np.nan
        return self.rec.q[0].copy(), self.rec.dq[0].copy()

    def t_ns(self, k: int) -> int | None:
        return int(self.rec.t_ns[k]) if k < self.rec.rows else None

    def observe(self, k: int) -> tuple[list[float], int]:
        r = self.rec
        flags = p.FLAG_GAP if k > 0 and r.t_ns[k] - r.t_ns[k - 1] > self.gap_ns else 0
        return r.q[k].tolist() + r.dq[k].tolist() + [0.0, 0.0, 0.0], flags

    def step(self, k: int, tau: FloatArray | None, hold: HoldFn) -> None:
        if tau is not None:
            self.tau_command[k] = tau

    def gravity(self, q: FloatArray) -> FloatArray:
        # A recording cannot fall: its safe hold is nothing (the hold torque is logged, never applied).
        return self._zero

    def write_log(self, path: Path, record: RunRecord) -> None:
        n, rows, r = self.joints, record.rows, self.rec
        head = ["k", "t", *(f"{c}{i}" for c in ("q", "dq") for i in range(1, n + 1))]
        head += [f"{c}{i}" for c in ("tau_measured", "tau_command", "tau_model") for i in range(1, n + 1)]
        head.append("flags")

        def num(v: float) -> str:
            return "" if math.isnan(v) else repr(v)

        with path.open("w") as out:
            out.write(",".join(head) + "\n")
            for k in range(rows):
                fields = [str(k), repr(float(r.t[k]))]
                fields += map(repr, r.q[k].tolist() + r.dq[k].tolist() + r.tau[k].tolist())
                fields += map(num, self.tau_command[k].tolist() + self.tau_model[k].tolist())
                fields.append(str(int(record.flags[k])))
                out.write(",".join(fields) + "\n")


def parser() -> argparse.ArgumentParser:
    ap = node.common_parser("Replay node of preimpact-bridge: a recording's samples as states")
    ap.add_argument("--recording", type=Path, required=True, help="the data/ CSV: t,q1..,dq1..,tau1..")
    ap.add_argument("--urdf", type=Path, default=DEFAULT_URDF, help="effort limits the commands are clipped to")
    ap.add_argument("--preimpact-bin", type=Path, default=None, help="the preimpact CLI (model torques)")
    return ap


def build(args: argparse.Namespace) -> ReplayPlant:
    recording = Recording(args.recording)
    tau_model, why = model_torques(recording, find_preimpact(args.preimpact_bin))
    if why is not None:
        print(f"warning: no model torques in the log: {why}", file=sys.stderr)
    return ReplayPlant(recording, effort_limits(args.urdf), tau_model)


def run(argv: Sequence[str] | None = None) -> int:
    return node.run_cli(argv, build, parser())


if __name__ == "__main__":
    raise SystemExit(run())
