"""The paper's experiments 1 and 2 (Sec. IV, Fig. 4–5) in MuJoCo (or Drake), through preimpact-bridge and PreImpact.fmu.

    python -m preimpact_nodes.experiment run [--out results] [--only experiment_1] [--short] [--sim mujoco|drake]
    python -m preimpact_nodes.experiment sensitivity [--out results]
    python -m preimpact_nodes.experiment compare --mujoco DIR --drake DIR [--out FILE]

`run` does, for each experiment (0.75 kg and 1.5 kg rotor):
1. **calibration** in the same MuJoCo scene and payload, at two postures other than the experiment's
   (`CALIBRATION_TARGETS`, the second with pre-configuration on, so the impacts span the effective mass):
   impacts requested at three forces, hence three approach speeds, through the FMU with the default map;
   the node logs every physics substep near a contact (t, tool v_z, normal force, the contacts' joint torques);
   the log plus the controller's normal effective mass m_eff (the FMU's `effective_mass`: n̂ᵀΩ⁻¹n̂ for these
   impacts, which stick on the table's friction; 1/(n̂ᵀΩn̂), eq. 11, without friction) goes
   to `preimpact identify`, which fits e and the map T(m, v) = T₀ (m/m_ref)^a (v/v_ref)^b
   (src/impact/material.rs derives it);
2. **the experiment**: phase "without" (β = 0, α = 1), then pre-configuration switched on at t_m (β = 0.7
   through the 1 s ramp) and phase "with"; in each phase three sequences of three impacts along −z at 20, 25
   and 30 N, 3 s apart (the paper's schedule), with the identified e and map as FMU parameters;
3. **analysis** of the physics log and the FMU's recorded outputs → `results/<experiment>/summary.json`,
   `summary.md` (side by side with the paper) and `figure.png` (Fig. 4/5's rows and w(t)): per phase the peak
   torques over the impact windows and over the whole phase, the largest torque rate, the reference q̇*'s
   acceleration and jerk against the FMU's own limits (`bounds.acceleration[i]`, `bounds.jerk[i]`); the
   reconfiguration after t_m up to the next approach (`transition`); and `checks` computed from these numbers.

Before the experiments, `run` also tries the paper's gains (K_qp = 10 I, K_qd = 2 I) on one impact sequence
(`results/gains_check/`): in simulation they do not track the approach (see its summary), so the experiments
use Franka's example gains (`precise`), and the summary says so with the measured figures. Every loop tells the
FMU the table's friction (`friction`, so that its impact model uses the sticking impact's normal mass) and samples
eq. 5's damping implicitly (`gains.damping_discretization`, see `IMPLICIT_DAMPING`).

`run --sim drake` does all of this against the Drake node (drake_node.py: the same scene and scene keys, Drake's
Kelvin–Voigt contact matching MuJoCo's ω, ζ at its reference effective mass); write it to its own `--out`, e.g.
`results/drake`. `compare` puts two such runs of the same scenario side by side (tool trajectory, impact forces,
peak torques) → `--out` (default `<drake dir>/comparison.md`).

`sensitivity` reruns a shortened experiment 1 with the simulator's contact stiffness ±50 %, restitution
±0.05 and payload mass ±10 % from what the controller assumes, and at 0.05 ms physics; and with the controller
changed instead (the impact-load measure, explicit damping, a frictionless impact model) → `results/sensitivity.md`.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import subprocess
import sys
import time
import zipfile
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Final

import numpy as np
from numpy.typing import NDArray

from . import launch
from .mujoco_node import (
    CONTACT_ZETA,
    DEFAULT_URDF,
    ROTOR_OVERHANG,
    TABLE_FRICTION,
    TABLE_TOP,
    calibration_drop,
)

Array = NDArray[np.float64]
ROOT: Final = launch.ROOT
STEP_NS: Final = 1_000_000
DT: Final = STEP_NS / 1e9
JOINTS: Final = 7
TARGET: Final = (0.5, 0.0, TABLE_TOP)
CALIBRATION_TARGETS: Final = ((0.42, 0.12, TABLE_TOP), (0.56, -0.12, TABLE_TOP))
# Requested with the default map (T = 10 ms), these give approach speeds of about 5, 9 and 19 mm/s, around the
# experiment's (20–30 N with the identified map: 7–12 mm/s), so the identified map interpolates.
CALIBRATION_FORCES: Final = (4.0, 8.0, 16.0)
FORCES: Final = (20.0, 25.0, 30.0)
# The paper's experiment 1 (Sec. IV): peak |τ2| 29.05 → 22.09 N·m, |τ3| 2.53 → 10.48 N·m.
PAPER: Final = {"peak_abs_tau2": (29.05, 22.09), "peak_abs_tau3": (2.53, 10.48)}
CONTACT_THRESHOLD_N: Final = 1.0  # a contact in the physics log: normal force above this
MERGE_S: Final = 0.005  # contacts closer than this are one contact (chatter)
IMPACT_CLUSTER_S: Final = 0.3  # touches within this of an impact's first belong to that impact
WINDOW_BEFORE_S: Final = 0.05  # the impact window for peak |τ|: from before the contact ...
WINDOW_AFTER_S: Final = 0.15  # ... to after it
GAINS: Final = {"paper": 0, "precise": 1}
# The simulator nodes `run --sim` can drive: their module and the name the reports give them.
SIMULATORS: Final = {"mujoco": ("mujoco_node", "MuJoCo"), "drake": ("drake_node", "Drake")}
# The bench: the node's linear spring-damper contact (ζ = 0.67 for e ≈ 0.22, the paper's wood) with ω = 150 rad/s,
# i.e. k = m_eff ω² ≈ 1.6e5 N/m for the Panda's ~7 kg along z (a steel rotor on wood; the node's default 400 rad/s
# is a stiffer table, 1.1e6 N/m, on which 20 N needs a 6 mm/s approach and a 3 cm approach then lasts 11 s).
TABLE_OMEGA: Final = 150.0
# The pre-impact pose's height: the approach quintic lasts 2 h / v, which should fit the paper's 3 s between
# impacts (with 1 cm: 2.7 s at 7.5 mm/s for 20 N; a slower approach pushes the next impact back).
PRE_IMPACT_HEIGHT: Final = 0.01
# Eq. 5's damping sampled at the end of the period (src/control/impedance.rs, DampingDiscretization): with the
# URDF's wrist inertia Franka's gains have eig(M⁻¹K_d)·Δt up to 3.2 > 2 at 1 kHz, and the explicit law then
# oscillates at 500 Hz (±0.5 N·m on joints 5 and 7, held by the rate limit), which moves each impact's peak force by
# up to ±10 % with where the touch falls in the period (tests/impedance_damping.rs).
IMPLICIT_DAMPING: Final = 1
SEQUENCE_SPACING_S: Final = 16.0  # a 3 s move and three impacts ~3.7 s apart
# The largest normal effective mass along z at these postures (n̂ᵀΩ⁻¹n̂ of the sticking impact: 6.9–11.5 kg), so that
# the calibration's spacing leaves every approach time enough (a lighter guess cut experiment 2's last impact off).
SPACING_M_EFF_KG: Final = 12.0
# The whole-run motion figures (`analyse`). libfranka's torque rate limit (`rate_limiting.h`, kMaxTorqueRate), which
# the FMU's rate limit defaults to (src/control/scenario.rs, TorqueSettings); no FMU parameter exposes it. The joint
# acceleration and jerk limits are the FMU's `bounds.acceleration[i]`, `bounds.jerk[i]` (`motion_limits`).
TORQUE_RATE_LIMIT: Final = 1000.0  # N·m/s
# Relative slack of the limit checks. `--record` prints every float as its shortest round-trip decimal
# (bridge/src/record.rs, `write_float`) and t as t_ns / 1e9 correctly rounded, so the record adds no error of its own:
# what remains is the f64 rounding of the differences (diff(t) at t ~ 100 s is off by ~1e-14 s, ~1e-11 relative to
# a 1 ms period; a difference of q̇* ~ 1 rad/s by ~2e-16 rad/s, ~2e-10 rad/s³ after two divisions by Δt) and the
# controller's own Δt (its control period, not diff(t)). A controller that rides a bound exactly reads 1 ± ~1e-10
# here; 1e-6 leaves four orders of margin above that and still flags any real excess.
LIMIT_TOLERANCE: Final = 1e-6
CONTACT_MARGIN_PERIODS: Final = 3  # q̈*, q⃛* leave out the periods within this many of a contact (planner switches)
HOLD_S: Final = 0.1  # the transition's hold torques: mean |τ| over this long before t_m and before its end
QUASI_STATIC_FACTOR: Final = 1.1  # a quasi-static transition: peak |τ| ≤ factor × max(hold before, after) + margin
QUASI_STATIC_MARGIN_NM: Final = 2.0
SETTLE_FRACTION: Final = 0.01  # w settled: within 1 % of its value at the transition's end, to the end
APPROACH_PHASE: Final = 3  # the FMU's `phase` output (fmu/src/variables.rs): 3 approach
TOOL_DEVIATION_LIMIT_M: Final = 5e-4  # the checks: the tool within 0.5 mm of its reference through the transition
FORCE_ERROR_LIMIT: Final = 0.03  # ... every impact's peak force within 3 % of the request
TAU2_REDUCTION_MIN: Final = 0.24  # ... the impact-window τ2 reduction about the paper's, 1 − 22.09 / 29.05 ≈ 0.240


@dataclass(frozen=True)
class Experiment:
    """One of the paper's experiments."""

    name: str
    payload_kg: float


EXPERIMENTS: Final = (Experiment("experiment_1", 0.75), Experiment("experiment_2", 1.5))


@dataclass(frozen=True)
class Schedule:
    """Impact requests and the pre-configuration switch."""

    impacts: list[dict[str, Any]]
    preconfigure: list[dict[str, Any]]
    duration_s: float
    t_m: float | None


def experiment_schedule(short: bool = False) -> Schedule:
    """The paper's: per phase three sequences (20, 25, 30 N) of three impacts 3 s apart; t_m between the phases.

    `short`: one impact per phase (20 N then 30 N), for the pipeline's test; t_m after the first impact's retreat,
    and the second impact's 3 s move to the pre-impact pose gives the null-space motion time."""
    if short:
        impacts = [impact(1.0, TARGET, 20.0, 1), impact(10.0, TARGET, 30.0, 1)]
        return Schedule(impacts, [{"t": 8.5, "on": True}], 17.0, 8.5)
    s = SEQUENCE_SPACING_S
    t_m = 1.0 + 3 * s
    impacts = [impact(1.0 + s * i, TARGET, f, 3) for i, f in enumerate(FORCES)]
    impacts += [impact(t_m + 2.0 + s * i, TARGET, f, 3) for i, f in enumerate(FORCES)]
    return Schedule(impacts, [{"t": t_m, "on": True}], t_m + 2.0 + 3 * s, t_m)


def calibration_schedule(short: bool = False) -> Schedule:
    """Three forces at each calibration target, one impact per request, spaced for the 3 s move, the approach
    (2 h / v at the default map's speed for the largest effective mass, `SPACING_M_EFF_KG`) and the 1 s retreat;
    pre-configuration on for the second target. `short`: two forces per target."""
    forces = CALIBRATION_FORCES[1:] if short else CALIBRATION_FORCES
    impacts, pre, t = [], [], 0.5
    for j, target in enumerate(CALIBRATION_TARGETS):
        if j == 1:
            pre.append({"t": t - 0.5, "on": True})
        for f in forces:
            impacts.append(impact(t, target, f, 1))
            default = Material()
            speed = default.effective_duration * f / ((1.0 + default.restitution) * SPACING_M_EFF_KG)
            t += 3.0 + max(0.5, 2.0 * PRE_IMPACT_HEIGHT / speed) + 1.5
    return Schedule(impacts, pre, t + 0.5, None)


def impact(t: float, position: Sequence[float], force: float, repetitions: int) -> dict[str, Any]:
    return {"t": t, "position": list(position), "normal": [0.0, 0.0, 1.0], "force": force, "repetitions": repetitions}


@dataclass(frozen=True)
class Material:
    """The FMU's restitution, force⇄impulse map and friction parameters (src/impact/material.rs); the map's
    defaults until calibrated, the friction the scene's (given, not identified: it decides whether the impacts
    stick, hence which effective mass the map and eq. 10 use)."""

    restitution: float = 0.22
    effective_duration: float = 0.01
    mass_exponent: float = 0.0
    speed_exponent: float = 0.0
    reference_mass: float = 1.0
    reference_speed: float = 0.1
    friction: float = TABLE_FRICTION

    def parameters(self) -> dict[str, float]:
        return {
            "restitution": self.restitution,
            "effective_duration": self.effective_duration,
            "mass_exponent": self.mass_exponent,
            "speed_exponent": self.speed_exponent,
            "reference_mass": self.reference_mass,
            "reference_speed": self.reference_speed,
            "friction": self.friction,
        }


@dataclass(frozen=True)
class Plant:
    """What the simulator does, possibly unlike what the controller assumes (the sensitivity study)."""

    payload_kg: float
    contact_omega: float = TABLE_OMEGA
    contact_zeta: float = CONTACT_ZETA
    physics_dt: float = 1e-4
    sim: str = "mujoco"  # a key of SIMULATORS


def run_file(
    path: Path,
    payload_kg: float,
    plant: Plant,
    material: Material,
    gains: str,
    schedule: Schedule,
    extra: dict[str, Any] | None = None,
) -> Path:
    """Writes a run file for one robot `panda0` against the simulator node (`extra`: more FMU parameters); both
    nodes take the same scene keys."""
    parameters: dict[str, Any] = {
        "payload.mass": payload_kg,
        "payload.com[1]": 0.0,
        "payload.com[2]": 0.0,
        "payload.com[3]": 0.0,
        "contact.offset[3]": ROTOR_OVERHANG,  # the rotor's face is the contact point
        "gains": GAINS[gains],
        "alpha": 1.0,
        "beta": 0.7,
        "ramp_time": 1.0,
        "planner.pre_impact_height": PRE_IMPACT_HEIGHT,
        "gains.damping_discretization": IMPLICIT_DAMPING,
        **material.parameters(),
        **(extra or {}),
    }
    scene = {"payload_mass": plant.payload_kg, "contact_omega": plant.contact_omega, "contact_zeta": plant.contact_zeta}
    run = {
        "fmu": str(ROOT / "target" / "fmu" / "PreImpact.fmu"),
        "step_ns": STEP_NS,
        "duration_s": schedule.duration_s,
        "pacing": "afap",
        "robots": [
            {
                "id": "panda0",
                "parameters": parameters,
                "scene": scene,
                "impacts": schedule.impacts,
                "preconfigure": schedule.preconfigure,
            }
        ],
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(run, indent=2) + "\n")
    return path


@dataclass
class Loop:
    """The files one closed loop left."""

    out: Path
    record: dict[str, Array]
    physics: dict[str, Array]
    wall_s: float
    commands: dict[str, int]  # the node's steps, applied and missed commands


class ExperimentError(RuntimeError):
    """A loop failed or its logs are unusable."""


def closed_loop(out: Path, run: Path, plant: Plant, timeout_s: float = 900.0) -> Loop:
    """Runs one bridge + simulator node loop (`plant.sim`) and loads the FMU record and the physics log."""
    physics = out / "physics.csv"
    node_args = [f"--physics-log={physics}", "--physics-log-window-ms=60", f"--physics-dt={plant.physics_dt!r}"]
    result = launch.run_loop(
        run, SIMULATORS[plant.sim][0], out, node_args, timeout_s=timeout_s, bridge_args=["--record", str(out)]
    )
    if not result.ok:
        tail = (out / "bridge.log").read_text(errors="replace")[-2000:] if (out / "bridge.log").is_file() else ""
        node = (out / "panda0.log").read_text(errors="replace")[-2000:] if (out / "panda0.log").is_file() else ""
        raise ExperimentError(
            f"the loop in {out} failed: bridge exit {result.bridge_status}, node {result.node_status}\n{tail}\n{node}"
        )
    stats = result.node_stats.get("panda0")
    if stats is None:
        raise ExperimentError(f"the loop in {out} left no node statistics (panda0-stats.json)")
    commands = {k: int(stats[k]) for k in ("steps", "applied", "missed")}
    if commands["missed"] or commands["applied"] != commands["steps"]:
        # A missed period is one the node held instead of applying the controller's command: the run
        # is then not the controller's, and its impacts are not evidence.
        raise ExperimentError(
            f"the loop in {out} missed {commands['missed']} of {commands['steps']} commands "
            f"({commands['applied']} applied; the node held for the others): a starved machine, not the "
            "controller. Rerun with the machine less loaded."
        )
    return Loop(out, read_record(out / "panda0.fmu.csv"), read_physics(physics), result.wall_s, commands)


def read_record(path: Path) -> dict[str, Array]:
    """The bridge's `--record` CSV: numeric columns by name (the `status` column as 0 ok, 1 other)."""
    with path.open() as f:
        rows = list(csv.reader(f))
    if len(rows) < 2:
        raise ExperimentError(f"{path}: no rows")
    head, body = rows[0], rows[1:]
    out: dict[str, Array] = {}
    for j, name in enumerate(head):
        if name == "status":
            out[name] = np.array([0.0 if r[j] == "ok" else 1.0 for r in body])
        else:
            out[name] = np.array([float(r[j]) for r in body])
    return out


def read_physics(path: Path) -> dict[str, Array]:
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    head = path.read_text().split("\n", 1)[0].split(",")
    if data.shape[0] == 0:
        return {h: np.zeros(0) for h in head}
    return {h: data[:, j] for j, h in enumerate(head)}


# -- contacts ------------------------------------------------------------------------------------------------
@dataclass
class Contact:
    """One contact cut out of the physics log."""

    t_on: float
    t_off: float
    peak: float
    impulse: float
    v_before: float  # tool v_z fitted before the contact, extrapolated to its start (< 0 approaching)
    v_after: float
    tau_peak: list[float]  # max |Σ J_cᵀ f_c| per joint during the contact


def _line_at(t: Array, v: Array, a: float, b: float, at: float) -> float:
    m = (t >= a) & (t <= b)
    if int(m.sum()) < 2:
        return math.nan
    slope, icpt = np.polyfit(t[m] - at, v[m], 1)
    return float(icpt)


def cut_contacts(physics: dict[str, Array]) -> list[Contact]:
    """Runs of normal force above `CONTACT_THRESHOLD_N`, merged when closer than `MERGE_S`."""
    t, fn, vz = physics["t"], physics["fn"], physics["tool_vz"]
    if len(t) == 0:
        return []
    tau = np.stack([physics[f"tau_c{i}"] for i in range(1, JOINTS + 1)], axis=1)
    above = fn > CONTACT_THRESHOLD_N
    runs: list[list[int]] = []
    k = 0
    while k < len(t):
        if above[k]:
            start = k
            while k + 1 < len(t) and above[k + 1]:
                k += 1
            if runs and t[start] - t[runs[-1][1]] < MERGE_S:
                runs[-1][1] = k
            else:
                runs.append([start, k])
        k += 1
    contacts = []
    for a, b in runs:
        lo, hi = max(a - 1, 0), min(b + 1, len(t) - 1)
        seg = slice(lo, hi + 1)
        impulse = float(np.trapezoid(np.maximum(fn[seg], 0.0), t[seg]))
        t_on, t_off = float(t[a]), float(t[b])
        v_before = _line_at(t, vz, t_on - 0.022, t_on - 0.002, t_on)
        v_after = _line_at(t, vz, t_off + 0.002, t_off + 0.022, t_off)
        peak_tau = np.max(np.abs(tau[a : b + 1]), axis=0)
        contacts.append(
            Contact(t_on, t_off, float(np.max(fn[a : b + 1])), impulse, v_before, v_after, peak_tau.tolist())
        )
    return contacts


@dataclass
class Impact:
    """One planned impact: its first contact and the touches that followed it within `IMPACT_CLUSTER_S`."""

    first: Contact
    touches: int
    peak: float
    tau_peak: list[float]


def group_impacts(contacts: list[Contact]) -> list[Impact]:
    impacts: list[Impact] = []
    for c in contacts:
        if impacts and c.t_on - impacts[-1].first.t_on < IMPACT_CLUSTER_S:
            last = impacts[-1]
            last.touches += 1
            last.peak = max(last.peak, c.peak)
            last.tau_peak = [max(x, y) for x, y in zip(last.tau_peak, c.tau_peak, strict=True)]
        else:
            impacts.append(Impact(c, 1, c.peak, list(c.tau_peak)))
    return impacts


def at_steps(record: dict[str, Array], name: str, times: Array) -> Array:
    """The recorded values of `name` at the steps whose periods hold `times`."""
    k = np.clip(np.searchsorted(record["t"], times, side="right") - 1, 0, len(record["t"]) - 1)
    return record[name][k]


def at(record: dict[str, Array], name: str, t: float) -> float:
    """The recorded value of `name` at the step whose period holds t."""
    return float(at_steps(record, name, np.array([t]))[0])


# -- calibration ---------------------------------------------------------------------------------------------
def identify_log(loop: Loop, path: Path) -> Path:
    """The `t,v_n,f_n,m_eff` log `preimpact identify` reads: the physics log with the FMU's m_eff at each sample."""
    p = loop.physics
    m = at_steps(loop.record, "effective_mass", p["t"])
    rows = np.stack([p["t"], p["tool_vz"], p["fn"], m], axis=1)
    np.savetxt(path, rows, fmt="%.17g", delimiter=",", header="t,v_n,f_n,m_eff", comments="")
    return path


def preimpact_bin() -> Path:
    env = os.environ.get("PREIMPACT_BIN")
    if env:
        return Path(env)
    for profile in ("release", "debug"):
        p = ROOT / "target" / profile / "preimpact"
        if p.is_file():
            return p
    raise ExperimentError("no preimpact binary: build it with `cargo build --release -p preimpact`")


def identify(log: Path, friction: float) -> dict[str, Any]:
    cmd = [str(preimpact_bin()), "identify", str(log), "--json", "--force-threshold", str(CONTACT_THRESHOLD_N)]
    cmd += ["--friction", repr(friction)]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    if done.returncode != 0:
        raise ExperimentError(f"{' '.join(cmd)} failed: {done.stderr.strip()}")
    result: dict[str, Any] = json.loads(done.stdout)
    return result


def material_of(identified: dict[str, Any]) -> Material:
    return Material(
        restitution=float(identified["restitution"]),
        effective_duration=float(identified["effective_duration"]),
        mass_exponent=float(identified["mass_exponent"]),
        speed_exponent=float(identified["speed_exponent"]),
        reference_mass=float(identified["reference_mass"]),
        reference_speed=float(identified["reference_speed"]),
        friction=float(identified["material"]["friction"]),
    )


def calibrate(
    out: Path, exp: Experiment, plant: Plant, gains: str, short: bool, friction: float = TABLE_FRICTION
) -> dict[str, Any]:
    """Calibration impacts in the same scene → the identified e and map, for a controller that assumes
    `friction` (its m_eff, logged with the impacts, depends on it)."""
    out.mkdir(parents=True, exist_ok=True)
    material = Material(friction=friction)
    run = run_file(out / "run.json", exp.payload_kg, plant, material, gains, calibration_schedule(short))
    loop = closed_loop(out, run, plant)
    identified = identify(identify_log(loop, out / "identify.csv"), friction)
    identified["loop_wall_s"] = loop.wall_s
    (out / "identified.json").write_text(json.dumps(identified, indent=2) + "\n")
    return identified


# -- analysis ------------------------------------------------------------------------------------------------
def phase_of(t: float, t_m: float | None) -> str:
    return "without" if t_m is None or t < t_m else "with"


@dataclass
class Motion:
    """What the record says of the reference's motion, per row k (one control period): q̈*ₖ = (q̇*ₖ − q̇*ₖ₋₁)/Δtₖ,
    q⃛*ₖ = (q̈*ₖ − q̈*ₖ₋₁)/Δtₖ (the HQP's acceleration and jerk bands, src/tasks/limits.rs), |τₖ − τₖ₋₁|/Δtₖ, with
    Δtₖ = tₖ − tₖ₋₁ from the record's t; NaN where a row has no predecessor. `near_contact`: the rows within
    `CONTACT_MARGIN_PERIODS` periods of a contact, [t_on − 3Δt, t_off + 3Δt], where the planner switches phase and
    the contact jolts the state."""

    acceleration: Array  # (rows, joints) rad/s²
    jerk: Array  # rad/s³
    torque_rate: Array  # N·m/s
    near_contact: NDArray[np.bool_]


def motion_of(record: dict[str, Array], contacts: Sequence[Contact]) -> Motion:
    t = record["t"]
    dt = np.diff(t)
    if (dt <= 0).any():
        k = int(np.argmax(dt <= 0)) + 1
        raise ExperimentError(f"the record's t does not increase at row {k} (t = {t[k]})")
    dq = np.stack([record[f"dq_star[{i}]"] for i in range(1, JOINTS + 1)], axis=1)
    tau = np.stack([record[f"tau[{i}]"] for i in range(1, JOINTS + 1)], axis=1)
    acc = np.full_like(dq, np.nan)
    acc[1:] = np.diff(dq, axis=0) / dt[:, None]
    jerk = np.full_like(dq, np.nan)
    jerk[2:] = np.diff(acc[1:], axis=0) / dt[1:, None]
    rate = np.full_like(tau, np.nan)
    rate[1:] = np.abs(np.diff(tau, axis=0)) / dt[:, None]
    period = float(np.median(dt)) if len(dt) else DT
    margin = CONTACT_MARGIN_PERIODS * period
    near = np.zeros(len(t), dtype=bool)
    for c in contacts:
        near |= (t >= c.t_on - margin) & (t <= c.t_off + margin)
    return Motion(acc, jerk, rate, near)


def _max_abs(x: Array, rows: NDArray[np.bool_]) -> list[float]:
    """Per column, max |x| over `rows` where x is defined (NaN when none is)."""
    sel = np.abs(x[rows])
    sel = sel[np.isfinite(sel).all(axis=1)]
    return (sel.max(axis=0) if len(sel) else np.full(x.shape[1], np.nan)).tolist()


def _ratios(peaks: Sequence[float], limits: Sequence[float]) -> list[float]:
    return [p / lim if math.isfinite(lim) else 0.0 for p, lim in zip(peaks, limits, strict=True)]


def _largest(x: Sequence[float]) -> float:
    finite_ = [v for v in x if math.isfinite(v)]
    return max(finite_) if finite_ else math.nan


def motion_figures(m: Motion, rows: NDArray[np.bool_], limits: MotionLimits) -> dict[str, Any]:
    """Max |q̈*|, |q⃛*| per joint over `rows` and relative to the limits, leaving out the rows near contacts, and the
    same over all of `rows` (`*_all`); `excluded_periods` counts the rows left out."""
    kept = rows & ~m.near_contact
    out: dict[str, Any] = {"excluded_periods": int((rows & m.near_contact).sum()), "periods": int(rows.sum())}
    for suffix, sel in (("", kept), ("_all", rows)):
        acc, jerk = _max_abs(m.acceleration, sel), _max_abs(m.jerk, sel)
        ra, rj = _ratios(acc, limits.acceleration), _ratios(jerk, limits.jerk)
        out |= {
            f"max_abs_acceleration{suffix}": acc,
            f"max_abs_jerk{suffix}": jerk,
            f"acceleration_ratio{suffix}": ra,
            f"jerk_ratio{suffix}": rj,
            f"max_acceleration_ratio{suffix}": _largest(ra),
            f"max_jerk_ratio{suffix}": _largest(rj),
        }
    return out


def torque_rate_figures(m: Motion, rows: NDArray[np.bool_]) -> dict[str, Any]:
    per_joint = _max_abs(m.torque_rate, rows)
    return {"per_joint": per_joint, "max": _largest(per_joint)}


def approach_start_after(record: dict[str, Array], t_m: float) -> int | None:
    """The first row after t_m that starts an approach (phase 3 after a row that was not), or None."""
    phase = record["phase"]
    starts = np.flatnonzero((phase[1:] == APPROACH_PHASE) & (phase[:-1] != APPROACH_PHASE)) + 1
    later = starts[record["t"][starts] > t_m]
    return int(later[0]) if len(later) else None


def quasi_static_bound(hold_before: Sequence[float], hold_after: Sequence[float]) -> list[float]:
    """Per joint, the largest |τ| a quasi-static move between the two holds may show: 1.1 × the larger hold + 2 N·m."""
    return [
        QUASI_STATIC_FACTOR * max(b, a) + QUASI_STATIC_MARGIN_NM for b, a in zip(hold_before, hold_after, strict=True)
    ]


def transition_figures(record: dict[str, Array], t_m: float, m: Motion, limits: MotionLimits) -> dict[str, Any] | None:
    """The reconfiguration after t_m, to the first approach that starts after it (None without one)."""
    t = record["t"]
    e = approach_start_after(record, t_m)
    if e is None:
        return None
    end = float(t[e])
    rows = (t >= t_m) & (t < end)
    if not rows.any():
        return None
    tau = np.abs(np.stack([record[f"tau[{i}]"] for i in range(1, JOINTS + 1)], axis=1))
    dq = np.stack([record[f"dq_star[{i}]"] for i in range(1, JOINTS + 1)], axis=1)
    # w settles: the first row from which it stays within 1 % of its value at the end, through the end.
    w = record["w"]
    span = np.flatnonzero((t >= t_m) & (t <= end))
    off = np.abs(w[span] - w[e]) > SETTLE_FRACTION * abs(w[e])
    settled = span[np.flatnonzero(off)[-1] + 1] if off.any() else span[0]
    deviation = np.linalg.norm(
        np.stack([record[f"tool.position[{i}]"] - record[f"reference.position[{i}]"] for i in (1, 2, 3)], axis=1),
        axis=1,
    )

    def hold(a: float, b: float) -> list[float]:
        sel = (t >= a) & (t < b)
        return tau[sel].mean(axis=0).tolist() if sel.any() else [math.nan] * JOINTS

    before, after = hold(t_m - HOLD_S, t_m), hold(end - HOLD_S, end)
    peak = tau[rows].max(axis=0).tolist()
    bound = quasi_static_bound(before, after)
    motion = motion_figures(m, rows, limits)
    return {
        "start_s": t_m,
        "end_s": end,
        "duration_s": end - t_m,
        "settle_s": float(t[settled]) - t_m,
        "w_end": float(w[e]),
        "max_tool_deviation_m": float(deviation[rows].max()),
        "max_tool_vz_mps": float(np.abs(record["tool.velocity[3]"][rows]).max()),
        "acceleration_ratio": motion["acceleration_ratio"],
        "jerk_ratio": motion["jerk_ratio"],
        "max_acceleration_ratio": motion["max_acceleration_ratio"],
        "max_jerk_ratio": motion["max_jerk_ratio"],
        "excluded_periods": motion["excluded_periods"],
        "max_torque_rate": torque_rate_figures(m, rows),
        "peak_abs_tau": peak,
        "hold_before": before,
        "hold_after": after,
        "quasi_static_bound": bound,
        "quasi_static": [bool(p <= b) for p, b in zip(peak, bound, strict=True)],
        "joint_moving_most": int(np.argmax(np.abs(dq[rows]).max(axis=0))) + 1,
    }


def analyse(loop: Loop, schedule: Schedule, limits: Sequence[float], motion: MotionLimits) -> dict[str, Any]:
    """Per phase: peak |τ| over the impact windows (`peak_abs_tau`) and over the whole phase (`peak_abs_tau_phase`,
    the transition included), the largest torque rate, the reference's acceleration and jerk against `motion`'s
    limits, the impacts, the tool's z tracking; for the phase after t_m its `transition`."""
    rec = loop.record
    t = rec["t"]
    tau = np.stack([rec[f"tau[{i}]"] for i in range(1, JOINTS + 1)], axis=1)
    contacts = cut_contacts(loop.physics)
    impacts = group_impacts(contacts)
    moving = motion_of(rec, contacts)
    phases: dict[str, Any] = {}
    for name in ("without", "with"):
        mine = [i for i in impacts if phase_of(i.first.t_on, schedule.t_m) == name]
        if not mine:
            continue
        window = np.zeros(len(t), dtype=bool)
        for i in mine:
            window |= (t >= i.first.t_on - WINDOW_BEFORE_S) & (t <= i.first.t_off + WINDOW_AFTER_S)
        without = t < schedule.t_m if schedule.t_m is not None else np.full(len(t), True)
        whole = without if name == "without" else ~without
        in_phase = whole.copy()
        if schedule.t_m is not None and name == "with":
            in_phase &= t >= schedule.t_m + 1.0  # after the β ramp
        # Tracking of z away from contacts (the surface, not the controller, stops the tool there).
        free = in_phase.copy()
        for i in impacts:
            free &= ~((t >= i.first.t_on) & (t <= i.first.t_on + WINDOW_AFTER_S))
        ez = rec["tool.position[3]"][free] - rec["reference.position[3]"][free]
        entries: list[dict[str, Any]] = []
        for i in mine:
            c = i.first
            entries.append(
                {
                    "t_s": c.t_on,
                    "desired_force_N": at(rec, "in.impact.force", c.t_on),
                    "peak_force_N": i.peak,
                    "impulse_Ns": c.impulse,
                    "approach_speed_mps": -c.v_before,
                    "planned_speed_mps": abs(at(rec, "reference.velocity[3]", c.t_on - 0.002)),
                    "restitution": -c.v_after / c.v_before if c.v_before < 0 else math.nan,
                    "m_eff_kg": at(rec, "effective_mass", c.t_on),
                    "w_at_contact": at(rec, "w", c.t_on),
                    "predicted_impulse_Ns": at(rec, "predicted_impulse", c.t_on),
                    "touches": i.touches,
                    "tau_impact_peak": i.tau_peak,
                }
            )
        loads = np.array([e["tau_impact_peak"] for e in entries])
        relative = loads / np.asarray(limits)[None, :]
        phases[name] = {
            "peak_abs_tau": np.max(np.abs(tau[window]), axis=0).tolist(),
            "peak_abs_tau_phase": np.max(np.abs(tau[whole]), axis=0).tolist(),
            "max_torque_rate": torque_rate_figures(moving, whole),
            "motion": motion_figures(moving, whole, motion),
            "impacts": entries,
            "ee_z_rms_error_m": float(np.sqrt(np.mean(ez**2))) if len(ez) else math.nan,
            "tau_impact_peak_mean": loads.mean(axis=0).tolist(),
            "tau_impact_peak_max_over_limit": float(relative.max()),
            "tau_impact_spread_cv": float(np.std(loads.mean(axis=0)) / np.mean(loads.mean(axis=0))),
            "force_error_rel": [abs(e["peak_force_N"] - e["desired_force_N"]) / e["desired_force_N"] for e in entries],
        }
        if name == "with" and schedule.t_m is not None:
            phases[name]["transition"] = transition_figures(rec, schedule.t_m, moving, motion)
    return phases


def _check(ok: bool | None, value: float | None, limit: float | None, what: str) -> dict[str, Any]:
    return {"ok": ok, "value": value, "limit": limit, "what": what}


def run_checks(phases: dict[str, Any]) -> dict[str, Any]:
    """The run's checks, each computed from `analyse`'s numbers: `ok` (None where the run lacks what it needs:
    a phase, the transition) beside the `value` it was decided on and the `limit`."""
    ps = list(phases.values())
    wo, wi = phases.get("without"), phases.get("with")
    tr = wi.get("transition") if wi is not None else None
    slack = 1.0 + LIMIT_TOLERANCE
    out: dict[str, Any] = {}

    def worst(key: str) -> float | None:
        vals = [p["motion"][key] for p in ps if math.isfinite(p["motion"][key])]
        return max(vals) if vals else None

    for kind, symbol in (("acceleration", "q̈*"), ("jerk", "q⃛*")):
        v = worst(f"max_{kind}_ratio")
        out[f"{kind}_within_limits"] = _check(
            None if v is None else v <= slack,
            v,
            slack,
            f"max |{symbol}_i| / limit_i over both phases, the periods within {CONTACT_MARGIN_PERIODS} of a contact "
            "left out",
        )
    rates = [p["max_torque_rate"]["max"] for p in ps if math.isfinite(p["max_torque_rate"]["max"])]
    r = max(rates) if rates else None
    out["torque_rate_within_limit"] = _check(
        None if r is None else r <= TORQUE_RATE_LIMIT * slack,
        r,
        TORQUE_RATE_LIMIT * slack,
        "max |Δτ_i|/Δt over both phases [N·m/s]",
    )
    d = tr["max_tool_deviation_m"] if tr is not None else None
    out["tool_deviation_within_0p5mm"] = _check(
        None if d is None else d <= TOOL_DEVIATION_LIMIT_M,
        d,
        TOOL_DEVIATION_LIMIT_M,
        "max |tool − reference| through the transition [m]",
    )
    t2 = (wo["peak_abs_tau_phase"][1], wi["peak_abs_tau_phase"][1]) if wo is not None and wi is not None else None
    out["whole_phase_tau2_lower_with"] = _check(
        None if t2 is None else t2[1] < t2[0],
        None if t2 is None else t2[1],
        None if t2 is None else t2[0],
        "peak |τ2| over the whole phase with pre-configuration (the transition included) [N·m], below the "
        "phase without (the limit)",
    )
    q = None
    if tr is not None:
        q = max(p / b for p, b in zip(tr["peak_abs_tau"], tr["quasi_static_bound"], strict=True))
    out["quasi_static_all_joints"] = _check(
        None if tr is None else all(tr["quasi_static"]),
        q,
        1.0,
        f"max over joints of the transition's peak |τ_i| / ({QUASI_STATIC_FACTOR} × max(hold before, hold after) + "
        f"{QUASI_STATIC_MARGIN_NM} N·m)",
    )
    errors = [e for p in ps for e in p["force_error_rel"]]
    fe = max(errors) if errors else None
    out["force_errors_within_3pct"] = _check(
        None if fe is None else fe <= FORCE_ERROR_LIMIT,
        fe,
        FORCE_ERROR_LIMIT,
        "the worst |peak − desired| / desired over every impact",
    )
    red = None
    if wo is not None and wi is not None and wo["peak_abs_tau"][1] > 0:
        red = 1.0 - wi["peak_abs_tau"][1] / wo["peak_abs_tau"][1]
    out["impact_window_tau2_reduction"] = _check(
        None, red, None, "1 − with / without of the peak |τ2| over the impact windows (a figure, not a pass/fail)"
    )
    out["impact_window_tau2_reduction_at_least_24pct"] = _check(
        None if red is None else red >= TAU2_REDUCTION_MIN,
        red,
        TAU2_REDUCTION_MIN,
        "the impact-window τ2 reduction, at least about the paper's (1 − 22.09 / 29.05 = 0.2396)",
    )
    return out


# -- reports -------------------------------------------------------------------------------------------------
def impacts_mean(phase: dict[str, Any], key: str, joint: int | None = None) -> float:
    """The mean over a phase's impacts of `key`, or with `joint` of that joint's `tau_impact_peak` per newton of
    peak force."""
    if joint is None:
        return float(np.mean([e[key] for e in phase["impacts"]]))
    return float(np.mean([e[key][joint] / e["peak_force_N"] for e in phase["impacts"]]))


def figure(
    path: Path,
    loop: Loop,
    schedule: Schedule,
    title: str,
    sim_name: str = "MuJoCo",
    transition: dict[str, Any] | None = None,
) -> None:
    """Fig. 4/5's rows: joint torques; impact force with the desired levels; tool z and its reference; tool z
    velocity and its reference; plus w(t). t_m is marked; with a `transition` (analyse's) it is shaded on every
    panel, and a last panel shows q̇* of the joint that moves most in it."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rec = loop.record
    t = rec["t"]
    panels = 6 if transition is not None else 5
    fig, ax = plt.subplots(panels, 1, figsize=(12, 2.6 * panels), sharex=True)
    for i in range(1, JOINTS + 1):
        ax[0].plot(t, rec[f"tau[{i}]"], lw=0.7, label=f"τ{i}")
    ax[0].set_ylabel("τ [N·m]")
    ax[0].legend(ncol=7, fontsize=8, loc="upper right")
    p = loop.physics
    # The physics log holds only the substeps near contacts: plot them as points joined within a contact.
    fn = np.where(p["fn"] > 0, p["fn"], np.nan)
    ax[1].plot(p["t"], fn, lw=0.8, color="C3", label=f"normal force ({sim_name}, 0.1 ms)")
    for f in FORCES:
        ax[1].axhline(f, ls=":", lw=0.8, color="k")
    ax[1].set_ylabel("F [N]")
    ax[1].set_ylim(0, max(40.0, float(np.nanmax(fn)) * 1.1 if np.isfinite(fn).any() else 40.0))
    ax[1].legend(fontsize=8, loc="upper right")
    ax[2].plot(t, rec["tool.position[3]"], lw=0.8, label="tool z")
    ax[2].plot(t, rec["reference.position[3]"], lw=0.8, ls="--", label="reference")
    ax[2].set_ylabel("z [m]")
    ax[2].legend(fontsize=8, loc="upper right")
    ax[3].plot(t, rec["tool.velocity[3]"], lw=0.8, label="tool ż")
    ax[3].plot(t, rec["reference.velocity[3]"], lw=0.8, ls="--", label="reference")
    ax[3].set_ylabel("ż [m/s]")
    ax[3].legend(fontsize=8, loc="upper right")
    ax[4].plot(t, rec["w"], lw=0.8, color="C4")
    ax[4].set_ylabel("w (eq. 12)")
    if transition is not None:
        j = int(transition["joint_moving_most"])
        ax[5].plot(
            t, rec[f"dq_star[{j}]"], lw=0.8, color="C5", label=f"q̇*_{j} of joint {j}, the one that moves most after t_m"
        )
        ax[5].set_ylabel("q̇* [rad/s]")
        ax[5].legend(fontsize=8, loc="upper right")
    ax[-1].set_xlabel("t [s]")
    for a in ax:
        a.grid(alpha=0.3)
        if schedule.t_m is not None:
            a.axvline(schedule.t_m, color="k", lw=1.2, ls="-.")
        if transition is not None:
            a.axvspan(transition["start_s"], transition["end_s"], color="0.85", alpha=0.6, lw=0, zorder=0)
    if schedule.t_m is not None:
        ax[0].annotate("t_m", (schedule.t_m, ax[0].get_ylim()[1]), ha="left", va="top")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def fmt(x: float, digits: int = 2) -> str:
    return "—" if not math.isfinite(x) else f"{x:.{digits}f}"


def summary_md(summary: dict[str, Any]) -> str:
    sim_name = str(summary["simulator"]).split(" ", 1)[0]
    ph = summary["phases"]
    wo, wi = ph.get("without"), ph.get("with")
    lines = [f"# {summary['experiment']}: {summary['payload_kg']} kg rotor, {summary['simulator']}", ""]
    cal, mp = summary["calibration"], summary["map"]
    if "commands" in summary:
        c = summary["commands"]
        lines += [
            f"Closed loop: {c['steps']} control periods, {c['applied']} of the FMU's commands applied, "
            f"{c['missed']} missed (a run with a missed command is refused).",
            "",
        ]
    lines += [
        f"Gains: `{summary['gains']}`. {summary['gains_note']}",
        "",
        f"Calibration ({cal['impacts']} impacts at two postures other than the experiment's, three speeds): "
        f"e = {fmt(summary['restitution_identified'], 3)} (spread {fmt(cal['restitution_spread'], 3)}), map "
        f"T(m, v) = {fmt(1e3 * mp['effective_duration'], 3)} ms · (m/{fmt(mp['reference_mass'])} kg)^"
        f"{fmt(mp['mass_exponent'], 3)} · (v/{fmt(mp['reference_speed'], 3)} m/s)^{fmt(mp['speed_exponent'], 3)}, "
        f"fit RMS {fmt(100 * cal['duration_fit_rms'], 1)} %.",
        "",
    ]
    if wo is None or wi is None:
        lines.append("One phase had no impact: nothing to compare.")
        return "\n".join(lines) + "\n"

    def peak(p: dict[str, Any], j: int) -> float:
        return float(p["peak_abs_tau"][j])

    def mean_err(p: dict[str, Any]) -> float:
        return 100.0 * float(np.mean(p["force_error_rel"]))

    def worst_err(p: dict[str, Any]) -> float:
        return 100.0 * float(np.max(p["force_error_rel"]))

    def own(p: dict[str, Any], j: int) -> float:
        return float(p["tau_impact_peak_mean"][j])

    def per_newton(p: dict[str, Any], j: int) -> float:
        return impacts_mean(p, "tau_impact_peak", j)

    def whole(p: dict[str, Any], j: int) -> float:
        return float(p["peak_abs_tau_phase"][j])

    def motion(p: dict[str, Any], key: str) -> str:
        m = p["motion"]
        return f"{fmt(m[key], 3)} / {fmt(m[key + '_all'], 3)}"

    lines += [
        "| quantity | paper, exp. 1: without → with | simulation: without | simulation: with |",
        "|---|---|---|---|",
        f"| peak abs τ2 over the whole phase [N·m] | 29.05 → 22.09 | {fmt(whole(wo, 1))} | {fmt(whole(wi, 1))} |",
        f"| peak abs τ2 over the impact windows [N·m] | — | {fmt(peak(wo, 1))} | {fmt(peak(wi, 1))} |",
        f"| peak abs τ3 over the whole phase [N·m] | 2.53 → 10.48 | {fmt(whole(wo, 2))} | {fmt(whole(wi, 2))} |",
        f"| peak abs τ3 over the impact windows [N·m] | — | {fmt(peak(wo, 2))} | {fmt(peak(wi, 2))} |",
        f"| peak abs τ4 over the whole phase [N·m] | — | {fmt(whole(wo, 3))} | {fmt(whole(wi, 3))} |",
        f"| peak abs τ4 over the impact windows [N·m] | — | {fmt(peak(wo, 3))} | {fmt(peak(wi, 3))} |",
        f"| largest torque rate over the whole phase [N·m/s] (limit {TORQUE_RATE_LIMIT:g}) | — "
        f"| {fmt(wo['max_torque_rate']['max'], 1)} | {fmt(wi['max_torque_rate']['max'], 1)} |",
        f"| max abs(q̈*)/limit over the joints, contacts ±{CONTACT_MARGIN_PERIODS} periods left out / all periods | — "
        f"| {motion(wo, 'max_acceleration_ratio')} | {motion(wi, 'max_acceleration_ratio')} |",
        f"| max abs(q⃛*)/limit, the same | — | {motion(wo, 'max_jerk_ratio')} | {motion(wi, 'max_jerk_ratio')} |",
        f"| impacts | 9 + 9 | {len(wo['impacts'])} | {len(wi['impacts'])} |",
        f"| force error, mean / worst [%] | 'better adherence with' | {fmt(mean_err(wo), 1)} / {fmt(worst_err(wo), 1)}"
        f" | {fmt(mean_err(wi), 1)} / {fmt(worst_err(wi), 1)} |",
        f"| impact's own load on joint 2, mean peak abs(J_vᵀf) [N·m] | — | {fmt(own(wo, 1))} | {fmt(own(wi, 1))} |",
        f"| impact's own load on joint 4 [N·m] | — | {fmt(own(wo, 3))} | {fmt(own(wi, 3))} |",
        f"| joint 2 load per newton of peak force [N·m/N] | — | {fmt(per_newton(wo, 1), 4)} "
        f"| {fmt(per_newton(wi, 1), 4)} |",
        f"| largest own load / joint torque limit | — | {fmt(wo['tau_impact_peak_max_over_limit'], 3)} "
        f"| {fmt(wi['tau_impact_peak_max_over_limit'], 3)} |",
        f"| spread of own loads over joints (CV, lower is more even) | 'uniform' | "
        f"{fmt(wo['tau_impact_spread_cv'], 3)} | {fmt(wi['tau_impact_spread_cv'], 3)} |",
        f"| m_eff along −z at contact, mean [kg] | — | {fmt(impacts_mean(wo, 'm_eff_kg'), 3)} "
        f"| {fmt(impacts_mean(wi, 'm_eff_kg'), 3)} |",
        f"| w at contact, mean | — | {impacts_mean(wo, 'w_at_contact'):.4g} | {impacts_mean(wi, 'w_at_contact'):.4g} |",
        f"| tool z tracking RMS away from contacts [mm] | 'precise' | {fmt(1e3 * wo['ee_z_rms_error_m'], 3)} "
        f"| {fmt(1e3 * wi['ee_z_rms_error_m'], 3)} |",
        "",
        "## What agrees, what differs, and why",
        "",
    ]
    lines += findings(wo, wi, sim_name)
    lines += transition_md(wi.get("transition"), summary.get("limits"))
    lines += checks_md(summary.get("checks"))
    lines += [
        "",
        "## Impacts",
        "",
        "| phase | t [s] | desired [N] | peak [N] | impulse [N·s] | v [m/s] | m_eff [kg] "
        "| w | own abs τ2 / abs τ4 [N·m] | touches |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, p in (("without", wo), ("with", wi)):
        for e in p["impacts"]:
            lines.append(
                f"| {name} | {e['t_s']:.3f} | {e['desired_force_N']:.0f} | {e['peak_force_N']:.2f} | "
                f"{e['impulse_Ns']:.4f} | {e['approach_speed_mps']:.4f} | {e['m_eff_kg']:.3f} | "
                f"{e['w_at_contact']:.4g} | {e['tau_impact_peak'][1]:.2f} / {e['tau_impact_peak'][3]:.2f} | "
                f"{e['touches']} |"
            )
    regenerate = (
        "`python -m preimpact_nodes.experiment run` (the README's main command runs it)."
        if sim_name == "MuJoCo"
        else f"`python -m preimpact_nodes.experiment run --sim {sim_name.lower()} --out results/{sim_name.lower()}`."
    )
    lines += ["", f"Regenerate: {regenerate}", ""]
    return "\n".join(lines)


def transition_md(tr: dict[str, Any] | None, limits: dict[str, Any] | None) -> list[str]:
    """The summary's section on the reconfiguration after t_m (nothing without one)."""
    if tr is None:
        return []

    def joints(xs: Sequence[float], digits: int = 3) -> str:
        return ", ".join(fmt(float(x), digits) for x in xs)

    rate = tr["max_torque_rate"]
    lines = [
        "",
        "## The reconfiguration after t_m",
        "",
        f"From t_m = {tr['start_s']:.3f} s to the start of the first approach after it, {tr['end_s']:.3f} s: "
        f"{tr['duration_s']:.3f} s (shaded in the figure; it includes the move to the next pre-impact pose). "
        f"w settles within {100 * SETTLE_FRACTION:g} % of its value at the end ({tr['w_end']:.4g}) "
        f"{tr['settle_s']:.3f} s after t_m.",
        "",
        f"- max distance of the tool from its reference: {fmt(1e3 * tr['max_tool_deviation_m'], 3)} mm; max abs "
        f"tool v_z {fmt(1e3 * tr['max_tool_vz_mps'], 2)} mm/s",
        f"- max abs(q̈*_i)/limit_i per joint: {joints(tr['acceleration_ratio'])} (largest "
        f"{fmt(tr['max_acceleration_ratio'], 3)})",
        f"- max abs(q⃛*_i)/limit_i per joint: {joints(tr['jerk_ratio'])} (largest {fmt(tr['max_jerk_ratio'], 3)})",
        f"- largest torque rate: {fmt(rate['max'], 1)} N·m/s (limit {TORQUE_RATE_LIMIT:g}); per joint "
        f"{joints(rate['per_joint'], 1)}",
        f"- the joint that moves most (max abs q̇*): joint {tr['joint_moving_most']}",
    ]
    if tr["excluded_periods"]:
        lines.append(f"- {tr['excluded_periods']} periods near a contact left out of the q̈*, q⃛* figures")
    if limits is not None:
        lines.append(
            f"- limits (from {limits['motion']['source']}): acceleration {joints(limits['motion']['acceleration'], 1)}"
            f" rad/s², jerk {joints(limits['motion']['jerk'], 0)} rad/s³"
        )
    lines += [
        "",
        f"Quasi-static: the transition's peak abs τ_i within {QUASI_STATIC_FACTOR:g} × the larger of the mean abs "
        f"τ_i held over the {HOLD_S:g} s before t_m and before the end, + {QUASI_STATIC_MARGIN_NM:g} N·m.",
        "",
        "| joint | hold before [N·m] | hold after [N·m] | transition peak [N·m] | bound [N·m] | ok |",
        "|---|---|---|---|---|---|",
    ]
    for j in range(JOINTS):
        lines.append(
            f"| {j + 1} | {fmt(tr['hold_before'][j])} | {fmt(tr['hold_after'][j])} | {fmt(tr['peak_abs_tau'][j])} "
            f"| {fmt(tr['quasi_static_bound'][j])} | {'yes' if tr['quasi_static'][j] else 'NO'} |"
        )
    return lines


def checks_md(checks: dict[str, Any] | None) -> list[str]:
    """The summary's list of `run_checks`."""
    if not checks:
        return []
    lines = ["", "## Checks", ""]
    for name, c in checks.items():
        verdict = {True: "pass", False: "FAIL", None: "—"}[c["ok"]]
        value = "—" if c["value"] is None else f"{c['value']:.6g}"
        limit = "" if c["limit"] is None else f", limit {c['limit']:.7g}"
        lines.append(f"- `{name}`: {verdict} (value {value}{limit}): {c['what']}")
    return lines


def findings(wo: dict[str, Any], wi: dict[str, Any], sim_name: str = "MuJoCo") -> list[str]:
    """Plain statements computed from the numbers (no sentence here is fixed in advance)."""
    out = []

    def trend(key: str) -> str:
        t2 = (wo[key][1], wi[key][1])
        t3 = (wo[key][2], wi[key][2])
        d2 = "falls" if t2[1] < t2[0] else "rises"
        d3 = "rises" if t3[1] > t3[0] else "falls"
        agree2 = "as in the paper" if t2[1] < t2[0] else "unlike the paper (29.05 → 22.09)"
        agree3 = "as in the paper" if t3[1] > t3[0] else "unlike the paper (2.53 → 10.48)"
        return (
            f"peak abs τ2 {d2} from {t2[0]:.2f} to {t2[1]:.2f} N·m ({agree2}); abs τ3 {d3} from {t3[0]:.2f} to "
            f"{t3[1]:.2f} N·m ({agree3})"
        )

    out.append(
        f"- Over the whole phase, transition included, {trend('peak_abs_tau_phase')}. Over the impact windows "
        f"alone, {trend('peak_abs_tau')}. These peaks are dominated by the static torque of the posture (gravity "
        "and the held rotor), which pre-configuration changes."
    )
    tr = wi.get("transition")
    if tr is not None:
        t2, phase2 = tr["peak_abs_tau"][1], wi["peak_abs_tau_phase"][1]
        where = "the largest of the phase" if t2 >= phase2 else f"below the phase's largest, {phase2:.2f} N·m"
        out.append(
            f"- The reconfiguration after t_m ({tr['duration_s']:.2f} s to the next approach) peaks at abs τ2 "
            f"{t2:.2f} N·m, {where}; its reference q̇* reaches {tr['max_acceleration_ratio']:.3f} of the acceleration "
            f"and {tr['max_jerk_ratio']:.3f} of the jerk limits, and the tool stays within "
            f"{1e3 * tr['max_tool_deviation_m']:.3f} mm of its reference."
        )
    own = (float(np.mean(wo["tau_impact_peak_mean"])), float(np.mean(wi["tau_impact_peak_mean"])))
    j2 = (wo["tau_impact_peak_mean"][1], wi["tau_impact_peak_mean"][1])
    pn = [impacts_mean(p, "tau_impact_peak", 1) for p in (wo, wi)]
    verdict = "reduces" if j2[1] < j2[0] and pn[1] < pn[0] else "does not reduce"
    out.append(
        f"- The impact's own load (peak abs(J_vᵀf) per joint, from {sim_name}'s contact forces) on joint 2 is "
        f"{j2[0]:.2f} N·m without and {j2[1]:.2f} N·m with pre-configuration ({pn[0]:.4f} → {pn[1]:.4f} N·m per "
        f"newton); over all joints the mean is {own[0]:.2f} → {own[1]:.2f} N·m. So here pre-configuration "
        f"{verdict} the impact's own load on joint 2; the spread over the joints (coefficient of variation) goes "
        f"{wo['tau_impact_spread_cv']:.3f} → {wi['tau_impact_spread_cv']:.3f}."
    )
    w = [impacts_mean(p, "w_at_contact") for p in (wo, wi)]
    m = [impacts_mean(p, "m_eff_kg") for p in (wo, wi)]
    out.append(
        f"- w at contact {'rises' if w[1] > w[0] else 'falls'} {w[0]:.4g} → {w[1]:.4g} (level 2 maximises it), "
        f"while the effective mass along the impact normal goes {m[0]:.3f} → {m[1]:.3f} kg: Walker's measure "
        "weighs all six directions of the tool's motion, not the one the impact comes from."
    )
    e = [100.0 * float(np.max(p["force_error_rel"])) for p in (wo, wi)]
    out.append(
        f"- Force tracking: worst error {e[0]:.1f} % without and {e[1]:.1f} % with pre-configuration, through the "
        "map identified in calibration (the map carries m_eff, so the changed posture is accounted for)."
    )
    return out


def gains_note(check: dict[str, Any] | None, where: str = "results/gains_check/") -> str:
    if check is None:
        return "The paper's gains were not tried in this run."
    peaks = ", ".join(f"{f:.1f}" for f in check["peaks"])
    return (
        "The paper's gains (K_qp = 10 I, K_qd = 2 I) were tried first on one sequence of three 20 N impacts with "
        f"experiment 1's calibrated map (`{where}`): tool z tracking RMS "
        f"{1e3 * check['ee_z_rms_error_m']:.2f} mm, measured/planned approach speed {check['speed_ratio']:.2f}, "
        f"{check['impacts']} contacts with peaks {peaks} N. The paper reports precise tracking with these gains on "
        "the real robot; in this simulation they do not track (its figure: the tool lags the 3 s move to the "
        "pre-impact pose, overshoots it into the table — the first contact, unplanned — and oscillates about the "
        "approaches), so "
        "the experiments use Franka's example gains (`precise`: K_p = 600/600/600/600/250/150/50, "
        "K_d = 50/50/50/50/30/25/15)."
    )


# -- drivers -------------------------------------------------------------------------------------------------
def effort_limits(urdf: Path = DEFAULT_URDF) -> list[float]:
    """The joint torque limits of the URDF's movable joints, in order (what the FMU saturates to)."""
    import xml.etree.ElementTree as ET

    limits = []
    for joint in ET.parse(urdf).getroot().iter("joint"):
        limit = joint.find("limit")
        if joint.get("type") in ("revolute", "continuous", "prismatic") and limit is not None:
            limits.append(float(limit.get("effort", "nan")))
    if len(limits) != JOINTS or not all(math.isfinite(x) and x > 0 for x in limits):
        raise ExperimentError(f"{urdf}: expected {JOINTS} finite effort limits, got {limits}")
    return limits


@dataclass(frozen=True)
class MotionLimits:
    """The joint acceleration and jerk limits of a run's HQP (the FMU's `bounds.acceleration[i]`, `bounds.jerk[i]`)."""

    acceleration: list[float]  # rad/s², +inf for none
    jerk: list[float]  # rad/s³
    source: str  # where they were read

    def as_dict(self) -> dict[str, Any]:
        return {"acceleration": self.acceleration, "jerk": self.jerk, "source": self.source}


def fmu_start_values(fmu: Path) -> dict[str, float]:
    """The `start` of every Real (FMI 2 `ScalarVariable/Real`, FMI 3 `Float64`) in the FMU's modelDescription.xml."""
    import xml.etree.ElementTree as ET

    try:
        with zipfile.ZipFile(fmu) as z:
            root = ET.fromstring(z.read("modelDescription.xml"))
    except (OSError, KeyError, zipfile.BadZipFile, ET.ParseError) as e:
        raise ExperimentError(f"{fmu}: cannot read its modelDescription.xml ({e})") from e
    starts: dict[str, float] = {}
    for sv in root.iter("ScalarVariable"):
        real = sv.find("Real")
        name = sv.get("name")
        if name is not None and real is not None and real.get("start") is not None:
            starts[name] = float(str(real.get("start")))
    for var in root.iter("Float64"):
        name, start = var.get("name"), var.get("start")
        if name is not None and start is not None:
            starts[name] = float(start)
    return starts


def motion_limits(run: Path) -> MotionLimits:
    """The acceleration and jerk limits the run's FMU uses: each `bounds.acceleration[i]`, `bounds.jerk[i]` from the
    run file's parameters (robot `panda0`, else the first) where set there, else the start value in the
    modelDescription.xml of the FMU it names (`fmu`). One source: the FMU's own table, never a copy kept here."""
    doc = json.loads(run.read_text())
    robots = doc.get("robots") or [{}]
    robot = next((r for r in robots if r.get("id") == "panda0"), robots[0])
    given: dict[str, Any] = robot.get("parameters") or {}
    fmu = Path(doc["fmu"]) if "fmu" in doc else None
    starts: dict[str, float] | None = None
    tables: dict[str, list[float]] = {}
    sources: set[str] = set()
    for kind in ("acceleration", "jerk"):
        values = []
        for i in range(1, JOINTS + 1):
            name = f"bounds.{kind}[{i}]"
            if name in given:
                values.append(float(given[name]))
                sources.add(f"run file {_shown(run)}")
                continue
            if starts is None:
                starts = fmu_start_values(fmu) if fmu is not None and fmu.is_file() else {}
            if name not in starts:
                where = (
                    f"the FMU {fmu} has no start value for it"
                    if fmu is not None and fmu.is_file()
                    else (f"its FMU {fmu} does not exist" if fmu is not None else "it names no FMU (key `fmu`)")
                )
                raise ExperimentError(
                    f"{name}: the run file {run} does not set it and {where} (an FMU built before the "
                    "acceleration/jerk bounds? rebuild it: `cargo xtask fmu`)"
                )
            values.append(starts[name])
            assert fmu is not None  # starts came from it
            sources.add(f"modelDescription.xml of {_shown(fmu)}")
        bad = [f"bounds.{kind}[{i + 1}] = {v}" for i, v in enumerate(values) if not v > 0]
        if bad:
            raise ExperimentError(f"{run}: limits must be > 0 (inf for none): {', '.join(bad)}")
        tables[kind] = values
    return MotionLimits(tables["acceleration"], tables["jerk"], "; ".join(sorted(sources)))


def gains_check(out: Path, payload_kg: float, material: Material, sim: str = "mujoco") -> dict[str, Any]:
    """One sequence of three 20 N impacts with the paper's gains and `material` (experiment 1's calibration)."""
    schedule = Schedule([impact(1.0, TARGET, 20.0, 3)], [], 16.0, None)
    plant = Plant(payload_kg, sim=sim)
    run = run_file(out / "run.json", payload_kg, plant, material, "paper", schedule)
    loop = closed_loop(out, run, plant)
    rec = loop.record
    impacts = group_impacts(cut_contacts(loop.physics))
    approach = rec["phase"] == 3
    ratio = math.nan
    if approach.any():
        ratio = float(
            np.mean(np.abs(rec["tool.velocity[3]"][approach])) / np.mean(np.abs(rec["reference.velocity[3]"][approach]))
        )
    ez = rec["tool.position[3]"] - rec["reference.position[3]"]
    result = {
        "gains": "paper",
        "ee_z_rms_error_m": float(np.sqrt(np.mean(ez**2))),
        "speed_ratio": ratio,
        "peaks": [i.peak for i in impacts],
        "impacts": len(impacts),
    }
    (out / "summary.json").write_text(json.dumps(result, indent=2) + "\n")
    name = SIMULATORS[sim][1]
    title = f"The paper's gains in {name}: one sequence of three 20 N impacts"
    figure(out / "figure.png", loop, schedule, title, name)
    return result


def run_calibration(
    out: Path, exp: Experiment, gains: str, short: bool, log: Any = print, sim: str = "mujoco"
) -> dict[str, Any]:
    n = len(calibration_schedule(short).impacts)
    log(f"[{exp.name}] calibration: {n} impacts at two postures (the second pre-configured), several speeds ...")
    return calibrate(out / "calibration", exp, Plant(exp.payload_kg, sim=sim), gains, short)


def run_experiment(
    out: Path,
    exp: Experiment,
    gains: str,
    short: bool,
    note: str,
    identified: dict[str, Any],
    log: Any = print,
    sim: str = "mujoco",
) -> dict[str, Any]:
    plant = Plant(exp.payload_kg, sim=sim)
    sim_name = SIMULATORS[sim][1]
    fig_number = 4 if exp.name.endswith("1") else 5
    material = material_of(identified)
    log(
        f"[{exp.name}]   e = {material.restitution:.4f}, T0 = {1e3 * material.effective_duration:.3f} ms, "
        f"mass exponent {material.mass_exponent:.3f}, speed exponent {material.speed_exponent:.3f} "
        f"({identified['impacts']} impacts)"
    )
    schedule = experiment_schedule(short)
    log(f"[{exp.name}] experiment: {schedule.duration_s:.0f} s simulated, t_m = {schedule.t_m} s ...")
    run = run_file(out / "run.json", exp.payload_kg, plant, material, gains, schedule)
    motion = motion_limits(run)  # before the loop: an FMU without the bounds fails here, not after the run
    loop = closed_loop(out, run, plant)
    phases = analyse(loop, schedule, effort_limits(), motion)
    checks = run_checks(phases)
    summary = {
        "experiment": exp.name,
        "payload_kg": exp.payload_kg,
        "simulator": simulator_description(sim),
        "gains": gains,
        "gains_note": note,
        "restitution_identified": material.restitution,
        "map": material.parameters()
        | {
            "form": "T(m, v) = effective_duration (m/reference_mass)^mass_exponent "
            "(v/reference_speed)^speed_exponent; impulse = T(m, v) · force"
        },
        "calibration": {
            k: identified[k]
            for k in (
                "impacts",
                "restitution_spread",
                "duration_fit_rms",
                "mass_exponent_identified",
                "speed_exponent_identified",
                "rejected",
            )
            if k in identified
        },
        "t_m_s": schedule.t_m,
        "limits": {"motion": motion.as_dict(), "torque_rate_Nm_per_s": TORQUE_RATE_LIMIT},
        "phases": phases,
        "checks": checks,
        "loop_wall_s": loop.wall_s,
        "commands": loop.commands,
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    (out / "summary.md").write_text(summary_md(summary))
    figure(
        out / "figure.png",
        loop,
        schedule,
        f"{exp.name}: {exp.payload_kg} kg rotor in {sim_name} (cf. the paper's Fig. {fig_number})",
        sim_name,
        phases.get("with", {}).get("transition"),
    )
    for name, p in phases.items():
        forces = ", ".join(f"{e['peak_force_N']:.1f}/{e['desired_force_N']:.0f}" for e in p["impacts"])
        log(
            f"[{exp.name}]   {name}: peak/desired N {forces}; peak abs τ2 {p['peak_abs_tau'][1]:.2f} N·m over the "
            f"impact windows, {p['peak_abs_tau_phase'][1]:.2f} N·m over the whole phase"
        )
        tr = p.get("transition")
        if tr is not None:
            log(
                f"[{exp.name}]   transition after t_m: {tr['duration_s']:.3f} s, max tool deviation "
                f"{1e3 * tr['max_tool_deviation_m']:.3f} mm, max abs(q̈*)/limit {tr['max_acceleration_ratio']:.3f}, "
                f"max abs(q⃛*)/limit {tr['max_jerk_ratio']:.3f}"
            )
    failed = [k for k, c in checks.items() if c["ok"] is False]
    log(f"[{exp.name}]   checks: {'all pass' if not failed else 'FAILED ' + ', '.join(failed)}")
    log(f"[{exp.name}] wrote {out}/summary.json, summary.md, figure.png")
    return summary


def mujoco_version() -> str:
    import mujoco

    return str(mujoco.__version__)


def simulator_description(sim: str) -> str:
    """The summary's `simulator` line; it starts with the simulator's name (summary_md reads it back)."""
    if sim == "mujoco":
        return "MuJoCo " + mujoco_version() + " through preimpact-bridge (Zenoh) and PreImpact.fmu"
    from importlib.metadata import version

    from .drake_node import APPROXIMATION, M_REF

    return (
        f"Drake {version('drake')} (discrete MultibodyPlant, {APPROXIMATION.upper()} point contact at 0.1 ms, "
        f"ω and ζ of the table at m_eff = {M_REF:g} kg) through preimpact-bridge (Zenoh) and PreImpact.fmu"
    )


def _shown(path: Path) -> str:
    """`path` relative to the repository when it lies inside it (as the reports name their files)."""
    try:
        return str(path.resolve().relative_to(ROOT))
    except ValueError:
        return str(path)


def run_main(a: argparse.Namespace) -> int:
    t0 = time.monotonic()
    note = gains_note(None)
    log = lambda s: print(s, flush=True)  # noqa: E731
    for exp in EXPERIMENTS:
        if a.only and exp.name not in a.only:
            continue
        out = a.out / exp.name
        identified = run_calibration(out, exp, a.gains, a.short, log, a.sim)
        if exp is EXPERIMENTS[0] and not a.short and a.gains == "precise" and not a.skip_gains_check:
            log("[gains_check] the paper's gains on one sequence of three 20 N impacts, experiment 1's map ...")
            check = gains_check(a.out / "gains_check", exp.payload_kg, material_of(identified), a.sim)
            note = gains_note(check, _shown(a.out / "gains_check") + "/")
            peaks = ", ".join(f"{p:.1f}" for p in check["peaks"])
            log(
                f"[gains_check]   tool z RMS {1e3 * check['ee_z_rms_error_m']:.2f} mm, measured/planned approach "
                f"speed {check['speed_ratio']:.2f}, {check['impacts']} impacts, peaks {peaks} N"
            )
        run_experiment(out, exp, a.gains, a.short, note, identified, log, a.sim)
    print(f"done in {time.monotonic() - t0:.0f} s", flush=True)
    return 0


# -- sensitivity ---------------------------------------------------------------------------------------------
def zeta_for_restitution(target: float) -> float:
    """The node's damping ratio whose free rotor drop rebounds with restitution `target` (bisection)."""
    lo, hi = 0.05, 2.0
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        e = calibration_drop(solref=(-(TABLE_OMEGA**2), -2.0 * mid * TABLE_OMEGA)).restitution
        lo, hi = (mid, hi) if e > target else (lo, mid)
    return 0.5 * (lo + hi)


@dataclass
class Variant:
    name: str
    plant: Plant
    what: str = ""
    extra: dict[str, Any] = field(default_factory=dict)
    friction: float = TABLE_FRICTION  # what the controller assumes; another value gets its own calibration


def sensitivity(a: argparse.Namespace) -> int:
    exp = EXPERIMENTS[0]
    out: Path = a.out / "sensitivity"
    nominal = Plant(exp.payload_kg)
    e0 = calibration_drop(solref=(-(TABLE_OMEGA**2), -2.0 * CONTACT_ZETA * TABLE_OMEGA)).restitution
    variants = [
        Variant("nominal", nominal, "the calibrated scene"),
        Variant("stiffness +50 %", replace(nominal, contact_omega=TABLE_OMEGA * math.sqrt(1.5)), "ω² × 1.5"),
        Variant("stiffness −50 %", replace(nominal, contact_omega=TABLE_OMEGA * math.sqrt(0.5)), "ω² × 0.5"),
        Variant("e +0.05", replace(nominal, contact_zeta=zeta_for_restitution(e0 + 0.05)), f"e {e0 + 0.05:.3f}"),
        Variant("e −0.05", replace(nominal, contact_zeta=zeta_for_restitution(e0 - 0.05)), f"e {e0 - 0.05:.3f}"),
        Variant("payload +10 %", replace(nominal, payload_kg=exp.payload_kg * 1.1), "simulated rotor 0.825 kg"),
        Variant("payload −10 %", replace(nominal, payload_kg=exp.payload_kg * 0.9), "simulated rotor 0.675 kg"),
        Variant("physics 0.05 ms", replace(nominal, physics_dt=5e-5), "MuJoCo step 0.05 ms"),
        Variant(
            "impact-load measure",
            nominal,
            "nominal; level 2 minimises the joint torque per newton along n̂ (beyond the paper)",
            {"preconfiguration.measure": 1},
        ),
        Variant(
            "explicit damping",
            nominal,
            "nominal; eq. 5's damping sampled explicitly (eig(M⁻¹K_d)Δt up to 3.2: a 500 Hz ripple)",
            {"gains.damping_discretization": 0},
        ),
        Variant(
            "frictionless model",
            nominal,
            "nominal; the controller assumes μ = 0 (the paper's eq. 10, m = 1/(n̂ᵀΩn̂)), calibrated so",
            friction=0.0,
        ),
    ]
    print("[sensitivity] calibration in the nominal scene ...", flush=True)
    identified = {TABLE_FRICTION: calibrate(out / "calibration", exp, nominal, a.gains, short=False)}
    for mu in sorted({v.friction for v in variants} - {TABLE_FRICTION}):
        print(f"[sensitivity] calibration in the nominal scene for a controller that assumes μ = {mu} ...", flush=True)
        identified[mu] = calibrate(out / f"calibration_mu{mu:g}", exp, nominal, a.gains, False, mu)
    materials = {mu: material_of(i) for mu, i in identified.items()}
    material = materials[TABLE_FRICTION]
    # Per phase three 20 N and three 30 N impacts (repeated, so that the table shows their scatter), each request
    # after the previous one's last retreat (a 3 s move, three impacts 3 s apart); t_m between the phases.
    schedule = Schedule(
        [
            impact(1.0, TARGET, 20.0, 3),
            impact(14.0, TARGET, 30.0, 3),
            impact(29.0, TARGET, 20.0, 3),
            impact(42.0, TARGET, 30.0, 3),
        ],
        [{"t": 27.5, "on": True}],
        55.0,
        27.5,
    )
    limits = effort_limits()
    rows = []
    for v in variants:
        print(f"[sensitivity] {v.name} ({v.what}) ...", flush=True)
        d = out / v.name.replace(" ", "_").replace("%", "pct").replace("−", "minus").replace("+", "plus")
        run = run_file(d / "run.json", exp.payload_kg, v.plant, materials[v.friction], a.gains, schedule, v.extra)
        motion = motion_limits(run)
        phases = analyse(closed_loop(d, run, v.plant), schedule, limits, motion)
        rows.append((v, phases))

    def calibrated(mu: float) -> str:
        m, i = materials[mu], identified[mu]
        return (
            f"e = {m.restitution:.4f}, T0 = {1e3 * m.effective_duration:.3f} ms, mass exponent {m.mass_exponent:.3f} "
            f"(± {i['mass_exponent_std_error']:.2f}), speed exponent {m.speed_exponent:.3f}, fit RMS "
            f"{100 * i['duration_fit_rms']:.1f} %"
        )

    others = "; ".join(f"assuming μ = {mu:g}: {calibrated(mu)}" for mu in sorted(materials) if mu != TABLE_FRICTION)
    lines = [
        "# Sensitivity of experiment 1 (MuJoCo) to what the controller does not know",
        "",
        f"The controller keeps the nominal calibration ({calibrated(TABLE_FRICTION)}, friction μ = "
        f"{material.friction:g} as the scene's) and payload {exp.payload_kg} kg; the simulator changes. Per phase "
        "three 20 N and three 30 N impacts. The last rows keep the scene and change the controller instead: the "
        "impact-load measure at level 2; eq. 5's damping sampled explicitly; a frictionless impact model (the "
        "paper's eq. 10), whose m_eff is 1/(n̂ᵀΩn̂) where the others use the sticking impact's n̂ᵀΩ⁻¹n̂, with its own "
        f"calibration in the same scene ({others}).",
        "",
        "| variant | simulator | phase | peak / desired [N] | force error [%] | peak abs τ2 | peak abs τ3 "
        "| own abs τ2 per newton [N·m/N] | largest own load / limit per newton [1/kN] | m_eff [kg] | w at contact |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for v, phases in rows:
        for name, p in phases.items():
            imps = p["impacts"]
            forces = ", ".join(f"{e['peak_force_N']:.1f}/{e['desired_force_N']:.0f}" for e in imps)
            errors = ", ".join(
                f"{100 * (e['peak_force_N'] - e['desired_force_N']) / e['desired_force_N']:+.1f}" for e in imps
            )
            per_n = impacts_mean(p, "tau_impact_peak", 1)
            # What the impact-load measure lowers: the most loaded joint relative to its limit, per newton.
            worst = np.mean([max(np.asarray(e["tau_impact_peak"]) / limits) / e["peak_force_N"] for e in imps])
            m_eff = impacts_mean(p, "m_eff_kg")
            w = impacts_mean(p, "w_at_contact")
            lines.append(
                f"| {v.name} | {v.what} | {name} | {forces} | {errors} | {p['peak_abs_tau'][1]:.2f} | "
                f"{p['peak_abs_tau'][2]:.2f} | {per_n:.4f} | {1e3 * worst:.3f} | {m_eff:.3f} | {w:.4g} |"
            )
    lines += ["", "Regenerate: `python -m preimpact_nodes.experiment sensitivity`.", ""]
    (a.out / "sensitivity.md").write_text("\n".join(lines))
    print(f"[sensitivity] wrote {a.out / 'sensitivity.md'}", flush=True)
    return 0


# -- MuJoCo vs Drake ---------------------------------------------------------------------------------------
FREE_MOTION_S: Final = 4.0  # the first request's 3 s move to the pre-impact pose ends by then: same plan in both


def trajectory_difference(a: dict[str, Array], b: dict[str, Array]) -> dict[str, float]:
    """Tool position of two FMU records (bridge --record, same step) compared on their common steps, m."""
    n = min(len(a["t"]), len(b["t"]))
    if n == 0 or not np.array_equal(a["t"][:n], b["t"][:n]):
        raise ExperimentError("the two records do not share their time steps")
    pa = np.stack([a[f"tool.position[{i}]"][:n] for i in (1, 2, 3)], axis=1)
    pb = np.stack([b[f"tool.position[{i}]"][:n] for i in (1, 2, 3)], axis=1)
    d = np.linalg.norm(pa - pb, axis=1)
    free = a["t"][:n] < FREE_MOTION_S
    return {
        "duration_s": float(a["t"][n - 1]),
        "rms_m": float(np.sqrt(np.mean(d**2))),
        "max_m": float(d.max()),
        "max_z_m": float(np.abs(pa[:, 2] - pb[:, 2]).max()),
        "free_motion_max_m": float(d[free].max()) if free.any() else math.nan,
    }


def compare(mujoco_dir: Path, drake_dir: Path) -> str:
    """The report of `compare`: per experiment present in both directories, the calibrations, the tool trajectory
    difference (when both FMU records are there), every impact's force and the phases' peak torques."""
    lines = [
        "# MuJoCo vs Drake on the same scenario",
        "",
        f"MuJoCo: `{mujoco_dir}`; Drake: `{drake_dir}`. Same run files (schedule, targets, gains, scene keys); each "
        "simulator calibrated its own e and force map (`preimpact identify`), as the pipeline does.",
        "",
    ]
    found = 0
    for exp in EXPERIMENTS:
        sm, sd = (d / exp.name / "summary.json" for d in (mujoco_dir, drake_dir))
        if not (sm.is_file() and sd.is_file()):
            continue
        found += 1
        m, d = json.loads(sm.read_text()), json.loads(sd.read_text())
        lines += [
            f"## {exp.name} ({exp.payload_kg} kg)",
            "",
            f"- MuJoCo: {m['simulator']}",
            f"- Drake: {d['simulator']}",
        ]
        for name, s in (("MuJoCo", m), ("Drake", d)):
            mp = s["map"]
            lines.append(
                f"- {name} calibration: e = {s['restitution_identified']:.3f}, "
                f"T0 = {1e3 * mp['effective_duration']:.3f} ms, mass exponent {mp['mass_exponent']:.3f}, "
                f"speed exponent {mp['speed_exponent']:.3f}; experiment loop "
                f"{s['loop_wall_s']:.0f} s wall"
            )
        rm, rd = (x / exp.name / "panda0.fmu.csv" for x in (mujoco_dir, drake_dir))
        if rm.is_file() and rd.is_file():
            tr = trajectory_difference(read_record(rm), read_record(rd))
            lines.append(
                f"- Tool trajectory (FMU records, {tr['duration_s']:.1f} s): |Δp| RMS {1e3 * tr['rms_m']:.3f} mm, max "
                f"{1e3 * tr['max_m']:.3f} mm (z {1e3 * tr['max_z_m']:.3f} mm); in the first move to the pre-impact "
                f"pose (t < {FREE_MOTION_S:g} s) max {tr['free_motion_max_m']:.1e} m"
            )
        else:
            lines.append("- Tool trajectory: no FMU record in one of the directories (panda0.fmu.csv)")
        lines += [
            "",
            "| phase | # | desired [N] | MuJoCo peak [N] | Drake peak [N] | MuJoCo t [s] | Drake t [s] "
            "| MuJoCo / Drake v [mm/s] | MuJoCo / Drake e | MuJoCo / Drake own abs τ2 [N·m] |",
            "|---|---|---|---|---|---|---|---|---|---|",
        ]
        for phase in ("without", "with"):
            im = m["phases"].get(phase, {}).get("impacts", [])
            id_ = d["phases"].get(phase, {}).get("impacts", [])
            for i in range(max(len(im), len(id_))):
                a = im[i] if i < len(im) else None
                b = id_[i] if i < len(id_) else None

                def g(e: dict[str, Any] | None, key: str, scale: float = 1.0, digits: int = 2) -> str:
                    return "—" if e is None else fmt(scale * float(e[key]), digits)

                def own(e: dict[str, Any] | None) -> str:
                    return "—" if e is None else fmt(float(e["tau_impact_peak"][1]))

                desired = (a or b or {}).get("desired_force_N", math.nan)
                lines.append(
                    f"| {phase} | {i + 1} | {desired:.0f} | {g(a, 'peak_force_N')} | {g(b, 'peak_force_N')} "
                    f"| {g(a, 't_s', 1.0, 3)} | {g(b, 't_s', 1.0, 3)} | {g(a, 'approach_speed_mps', 1e3)} / "
                    f"{g(b, 'approach_speed_mps', 1e3)} | {g(a, 'restitution', 1.0, 3)} / "
                    f"{g(b, 'restitution', 1.0, 3)} | {own(a)} / {own(b)} |"
                )
        lines += [
            "",
            "| phase | force error mean / worst, MuJoCo [%] | Drake [%] | peak abs τ1..τ7 over the impact windows, "
            "MuJoCo [N·m] | Drake [N·m] | over the whole phase, MuJoCo [N·m] | Drake [N·m] |",
            "|---|---|---|---|---|---|---|",
        ]
        for phase in ("without", "with"):
            pm, pd = m["phases"].get(phase), d["phases"].get(phase)
            if pm is None or pd is None:
                continue

            def err(p: dict[str, Any]) -> str:
                e = 100.0 * np.asarray(p["force_error_rel"])
                return f"{e.mean():.1f} / {e.max():.1f}"

            def taus(p: dict[str, Any], key: str = "peak_abs_tau") -> str:
                # A summary written before the whole-phase figures has no `peak_abs_tau_phase`.
                return ", ".join(f"{x:.2f}" for x in p[key]) if key in p else "—"

            lines.append(
                f"| {phase} | {err(pm)} | {err(pd)} | {taus(pm)} | {taus(pd)} | {taus(pm, 'peak_abs_tau_phase')} "
                f"| {taus(pd, 'peak_abs_tau_phase')} |"
            )
        lines.append("")
    if not found:
        raise ExperimentError(f"no experiment has a summary.json in both {mujoco_dir} and {drake_dir}")
    lines += [
        "Regenerate: `python -m preimpact_nodes.experiment compare --mujoco DIR --drake DIR` after `run` and "
        "`run --sim drake` into those directories.",
        "",
    ]
    return "\n".join(lines)


def compare_main(a: argparse.Namespace) -> int:
    report = compare(a.mujoco, a.drake)
    out: Path = a.out or a.drake / "comparison.md"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(report)
    print(report, flush=True)
    print(f"wrote {out}", flush=True)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run", help="calibration and both experiments")
    r.add_argument("--out", type=Path, default=ROOT / "results")
    r.add_argument("--only", action="append", default=[], help="experiment_1 | experiment_2 (repeatable)")
    r.add_argument("--short", action="store_true", help="one impact per phase and a short calibration (the test)")
    r.add_argument("--gains", choices=sorted(GAINS), default="precise")
    r.add_argument("--skip-gains-check", action="store_true", help="do not try the paper's gains first")
    r.add_argument("--sim", choices=sorted(SIMULATORS), default="mujoco", help="the simulator node (default mujoco)")
    c = sub.add_parser("compare", help="two runs of the same scenario side by side (MuJoCo and Drake)")
    c.add_argument("--mujoco", type=Path, required=True, help="a `run` --out directory (MuJoCo)")
    c.add_argument("--drake", type=Path, required=True, help="a `run --sim drake` --out directory")
    c.add_argument("--out", type=Path, default=None, help="the report (default <drake dir>/comparison.md)")
    s = sub.add_parser("sensitivity", help="simulator parameters unlike the controller's assumptions")
    s.add_argument("--out", type=Path, default=ROOT / "results")
    s.add_argument("--gains", choices=sorted(GAINS), default="precise")
    a = ap.parse_args(argv)
    for name in getattr(a, "only", []):
        if name not in {e.name for e in EXPERIMENTS}:
            ap.error(f"--only {name}: not one of {', '.join(e.name for e in EXPERIMENTS)}")
    try:
        if a.command == "compare":
            return compare_main(a)
        return run_main(a) if a.command == "run" else sensitivity(a)
    except (ExperimentError, OSError, ValueError, KeyError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
