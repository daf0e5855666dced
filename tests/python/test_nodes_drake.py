"""The Drake node (preimpact_nodes.drake_node): its contact model against the restitution it was chosen for and
against the MuJoCo node's at the same effective mass, its scene and gravity against the MuJoCo node's (same URDF,
same rotor), its safe hold and contact force, one run of the node process against a fake bridge over zenoh, and
one closed-loop impact through the real bridge and PreImpact.fmu."""

from __future__ import annotations

import csv
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import zenoh
from pydrake.multibody.tree import JacobianWrtVariable
from test_nodes_mujoco import _pose_above_table

from preimpact_nodes import drake_node as dn
from preimpact_nodes import mujoco_node as mn
from preimpact_nodes import zconfig
from preimpact_nodes.fake_bridge import FakeBridge
from preimpact_nodes.node import ConfigError, FloatArray, RunConfig
from preimpact_nodes.protocol import FLAG_CONTACT, State

from bridge_support import (
    CONTACT,
    Procs,
    bridge_args,
    finite_within_limits,
    floats,
    free_port,
    node_args,
    read_log,
    write_run_file,
)

STEP_NS = 1_000_000
D: FloatArray = np.array(mn.DEFAULT_DAMPING, dtype=float)


def config(steps: int = 100, step_ns: int = STEP_NS, scene: dict[str, object] | None = None) -> RunConfig:
    return RunConfig(step_ns, steps, "afap", 200_000_000, 10, D, scene or {})


@pytest.mark.parametrize("speed", [0.01, 0.1])
def test_calibration_drop_restitution_and_duration(speed: float) -> None:
    """A free body of the reference effective mass M_REF, the rotor's crowned face down, dropped onto the node's
    table: e ≈ 0.22 (ζ = 0.67 of a contact that cannot pull, DESIGN.md) at every speed (SAP's Kelvin–Voigt
    contact is linear: unlike Hunt–Crossley, e does not depend on v⁻), and a contact of ≥ 5 ms."""
    drop = dn.calibration_drop(speed=speed)
    assert 0.20 <= drop.restitution <= 0.24, drop
    assert drop.duration_s >= 0.005, drop
    # f = k (x + τ ẋ) peaks at the touch (ζ > 0.5): k τ v = 2 ζ M_REF ω v, less what the first step has lost.
    k, tau = dn.contact_parameters()
    assert drop.peak_force == pytest.approx(k * tau * speed, rel=0.05), drop


@pytest.mark.parametrize("omega", [mn.CONTACT_OMEGA, 150.0])
def test_drop_agrees_with_the_mujoco_node_at_the_reference_mass(omega: float) -> None:
    """At M_REF, Drake's k = M_REF ω² and τ = 2ζ/ω are MuJoCo's acceleration-based (ω, ζ): the same drop in the
    MuJoCo node's contact model (an independent implementation) gives the same restitution, duration and peak.
    This also checks how Drake combines the two geometries' stiffness and relaxation time (drake_node doc)."""
    d = dn.calibration_drop(mass=dn.M_REF, speed=0.05, omega=omega)
    m = mn.calibration_drop(mass=dn.M_REF, speed=0.05, solref=mn.contact_solref(omega, mn.CONTACT_ZETA))
    assert d.restitution == pytest.approx(m.restitution, abs=0.01), (d, m)
    assert d.duration_s == pytest.approx(m.duration_s, abs=3e-4), (d, m)
    assert d.peak_force == pytest.approx(m.peak_force, rel=0.05), (d, m)


def test_restitution_depends_on_the_effective_mass_as_documented() -> None:
    """Drake's stiffness is a force per metre: ζ ∝ 1/√m, so over the experiments' 6.9–11.5 kg e spans ~0.18–0.24
    (drake_node doc), where MuJoCo's is the same at every mass."""
    e = [dn.calibration_drop(mass=m).restitution for m in (6.9, dn.M_REF, 11.5)]
    assert 0.15 < e[0] < e[1] < e[2] < 0.28, e


def test_scene_has_actuators_rotor_and_table() -> None:
    plant = dn.DrakePlant()
    p = plant.plant
    assert (p.num_positions(), p.num_velocities(), p.num_actuated_dofs()) == (7, 7, 7)
    assert np.allclose(plant.effort_limits, [87, 87, 87, 87, 12, 12, 12])
    bare = dn.DrakePlant(payload_mass=0.0)
    ctx, ctx0 = p.CreateDefaultContext(), bare.plant.CreateDefaultContext()
    assert p.CalcTotalMass(ctx) - bare.plant.CalcTotalMass(ctx0) == pytest.approx(0.75)
    # The rotor's centre of mass is the tool frame's origin.
    p.SetPositions(ctx, mn.READY_Q)
    rotor = p.GetBodyByName("rotor")
    x_rotor = p.EvalBodyPoseInWorld(ctx, rotor)
    x_tool = p.EvalBodyPoseInWorld(ctx, plant.scene.tool)
    assert np.allclose(x_rotor.translation(), x_tool.translation(), atol=1e-12)
    assert np.allclose(rotor.default_com(), 0.0, atol=1e-15)
    # Robot geometries collide with the table only: no robot–robot pair is a candidate.
    inspector = plant.scene.scene_graph.model_inspector()
    pairs = inspector.GetCollisionCandidates()
    table = plant.scene.table
    assert pairs and all(table in pair for pair in pairs), [tuple(map(inspector.GetName, q)) for q in pairs[:5]]


def test_configure_checks_scene_and_step() -> None:
    plant = dn.DrakePlant()
    with pytest.raises(ConfigError, match="unknown scene"):
        plant.configure(config(scene={"friction": 1.0}))
    with pytest.raises(ConfigError, match="multiple"):
        plant.configure(config(step_ns=1_050_000))
    bad: object
    for bad in (-1, math.nan, True, "1"):
        with pytest.raises(ConfigError, match="payload_mass"):
            plant.configure(config(scene={"payload_mass": bad}))
    for key in ("contact_omega", "contact_zeta"):
        for bad in (0, -3.0, math.inf, False, None):
            with pytest.raises(ConfigError, match=key):
                plant.configure(config(scene={key: bad}))
    plant.configure(config(scene={"payload_mass": 1.5, "contact_omega": 150.0}, step_ns=2_000_000))
    assert plant.substeps == 20 and plant.payload_mass == 1.5
    bare = dn.DrakePlant(payload_mass=0.0)
    mass = plant.plant.CalcTotalMass(plant.plant.CreateDefaultContext())
    assert mass - bare.plant.CalcTotalMass(bare.plant.CreateDefaultContext()) == pytest.approx(1.5)


def test_gravity_agrees_with_the_mujoco_node() -> None:
    """g_sim of the two nodes' scenes (same URDF, same rotor) at the ready pose and at random postures."""
    drake, mujoco = dn.DrakePlant(), mn.MujocoPlant()
    rng = np.random.default_rng(12)
    lo = np.array([-2.8, -1.7, -2.8, -3.0, -2.8, 0.0, -2.8])
    hi = np.array([2.8, 1.7, 2.8, -0.1, 2.8, 3.7, 2.8])
    postures = [np.array(mn.READY_Q)] + [rng.uniform(lo, hi) for _ in range(10)]
    for q in postures:
        g_d, g_m = drake.gravity(q), mujoco.gravity(q).copy()
        assert np.allclose(g_d, g_m, rtol=0, atol=1e-8), (q, g_d - g_m)
    assert abs(drake.gravity(postures[0])[3]) > 1.0  # not vacuous


def test_safe_hold_keeps_the_arm_up_and_no_torque_lets_it_fall() -> None:
    plant = dn.DrakePlant()
    plant.configure(config())
    q, _ = plant.reset()

    def hold(q: FloatArray, dq: FloatArray) -> FloatArray:
        return np.clip(plant.gravity(q) - D * dq, -plant.effort_limits, plant.effort_limits)

    plant.plant.SetVelocities(plant.pc, np.full(7, 0.2))  # a moving arm is damped and stays up
    for k in range(300):
        plant.step(k, None, hold)
    v = plant.plant.GetVelocities(plant.pc)
    assert np.abs(v).max() < 0.05, v
    assert np.abs(plant.plant.GetPositions(plant.pc) - q).max() < 0.1
    plant.reset()
    assert np.allclose(plant.plant.GetPositions(plant.pc), q) and plant._n == 0
    for k in range(200):
        plant.step(k, np.zeros(7), hold)
    assert np.abs(plant.plant.GetPositions(plant.pc) - q).max() > 0.05


def test_contact_force_on_the_robot() -> None:
    """Pressing the rotor on the table with 20 N (τ = g + Jᵀ F − D q̇): the state's force is the table's push on
    the robot, +z, ≈ 20 N, CONTACT is flagged; the period's peak is kept for the log; the logged contact joint
    torques are Jᵀ f at the contact."""
    plant = dn.DrakePlant(physics_log=Path(os.devnull))
    plant.q0 = _pose_above_table(mn.MujocoPlant(), 0.001)
    steps = 600
    plant.configure(config(steps=steps))
    plant.reset()
    p, pc = plant.plant, plant.pc
    tool = plant.scene.tool.body_frame()
    push = np.array([0.0, 0.0, -20.0])
    flags = []
    for k in range(steps):
        jp = p.CalcJacobianTranslationalVelocity(
            pc, JacobianWrtVariable.kV, tool, [0, 0, 0], p.world_frame(), p.world_frame()
        )
        tau = plant.gravity(p.GetPositions(pc)) + jp.T @ push - 5.0 * p.GetVelocities(pc)
        plant.step(k, tau, lambda q, dq: np.zeros(7))
        flags.append(plant.observe(k + 1)[1])
    values, _ = plant.observe(steps)
    f = np.array(values[14:17])
    assert flags[-1] & FLAG_CONTACT and not flags[0] & FLAG_CONTACT
    assert f[2] == pytest.approx(20.0, rel=0.1), f
    assert np.hypot(f[0], f[1]) < 2.0, f
    assert plant.period_peaks()[:steps].max() > 20.0  # the impact's peak exceeds the static push
    # The contact's joint torques: at the contact point ≈ the rotor's pole, so ≈ J_toolᵀ f (the pole is 12.5 mm
    # along the tool axis from the tool origin, nearly parallel to f: the moment arm is tiny).
    row = plant._plog[plant._plog_rows - 1]
    assert row[2] == pytest.approx(plant.normal_force())
    jp = p.CalcJacobianTranslationalVelocity(
        pc, JacobianWrtVariable.kV, tool, [0, 0, 0], p.world_frame(), p.world_frame()
    )
    assert np.allclose(row[3:], jp.T @ f, atol=0.05 * np.abs(jp.T @ f).max()), (row[3:], jp.T @ f)


def test_node_process_runs_against_a_fake_bridge(tmp_path: Path) -> None:
    """`python -m preimpact_nodes.drake_node` over zenoh: 1000 lock-step periods holding the arm with τ = g(q),
    the run log, the physics log and the stats file; a bad scene is NACKed; then SIGTERM ends it with status 0."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    log, plog, stats = tmp_path / "run.csv", tmp_path / "physics.csv", tmp_path / "stats.json"
    steps = 1000
    cmd = [sys.executable, "-m", "preimpact_nodes.drake_node", "--robot", "p0", "--connect", endpoint]
    cmd += ["--log", str(log), "--physics-log", str(plog), "--stats-json", str(stats), "--max-wall-s", "60"]
    gravity_model = dn.DrakePlant()
    with zenoh.open(zconfig.load(listen=[endpoint])) as session:
        bridge = FakeBridge(session, "p0", 7)
        proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True, env=os.environ | {"PYTHONUNBUFFERED": "1"})
        try:
            assert bridge.wait_sim(20.0), "the node never came up"
            nack = bridge.configure(STEP_NS, 10, scene={"contact_stiffness": 1e5})
            assert not nack["ack"] and "unknown scene key" in nack["reason"], nack

            def torque(s: State) -> list[float]:
                t: list[float] = gravity_model.gravity(np.asarray(s.q)).tolist()
                return t

            result = bridge.run(STEP_NS, steps, torque, damping=list(mn.DEFAULT_DAMPING), scene={"payload_mass": 0.75})
            st = result["stats"]
            assert st["applied"] == steps and st["missed"] == 0, st
            deadline = time.monotonic() + 20
            while time.monotonic() < deadline and not stats.exists():
                time.sleep(0.05)
            rows = list(csv.DictReader(log.open()))
            assert len(rows) == steps and rows[-1]["source"] == "command"
            assert "fn_peak" in rows[0] and float(rows[-1]["fn_peak"]) == 0.0
            assert abs(float(rows[-1]["q4"]) - mn.READY_Q[3]) < 1e-6, "τ = g(q) holds the arm still"
            prow = plog.read_text().splitlines()
            assert prow[0] == "t,tool_vz,fn," + ",".join(f"tau_c{i}" for i in range(1, 8))
            assert len(prow) == 1 + steps * 10
            assert float(prow[-1].split(",")[0]) == pytest.approx((steps * 10 - 1) * 1e-4)
            assert json.loads(stats.read_text())["applied"] == steps
            # A second run, left by SIGTERM while the node waits for command 0: an error event, status 0.
            assert bridge.request("reset", "stopped")["ack"]
            assert bridge.configure(STEP_NS, 1000, command_ns=5_000_000_000)["ack"]
            assert bridge.request("initialize", "configured")["ack"]
            assert bridge.request("start", "initialized")["ack"]
            assert bridge.next_state(5.0) is not None
            proc.send_signal(signal.SIGTERM)
            assert proc.wait(20.0) == 0
            assert bridge.wait(lambda: bool(bridge.inbox.events), 5.0)
            assert bridge.inbox.events[-1]["state"] == "error" and "interrupted" in bridge.inbox.events[-1]["reason"]
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait(10)
            assert proc.stderr is not None
            err = proc.stderr.read()
            proc.stderr.close()
            bridge.close()
    assert "run over (stopped)" in err, err


# The node's rotor for the FMU: COM at the tool frame, its face (the contact point) ROTOR_OVERHANG beyond it.
PAYLOAD: dict[str, Any] = {
    "payload.mass": 0.75,
    "payload.com[1]": 0.0,
    "payload.com[2]": 0.0,
    "payload.com[3]": 0.0,
    "contact.offset[3]": mn.ROTOR_OVERHANG,
}


def test_closed_loop_impact_through_the_bridge(procs: Procs, tmp_path: Path) -> None:
    """One preimpact-bridge with PreImpact.fmu serves two robots on the same schedule, one 20 N impact requested at
    t = 1 s on the table (the MuJoCo node's test scene, tests/python/test_bridge_mujoco.py): `dk` in the Drake node
    and `mj` in the MuJoCo node, the oracle. In Drake every period is applied, the rotor touches only after the
    request, the force is of the request's order and the planner retreats; and the two simulators agree: the same
    joint trajectory up to the first touch (same URDF, rotor and controller), touching within a few ms of each
    other with peaks within 25 % (the same contact at ~9 kg: drake_node's doc)."""
    port = free_port()
    steps = 8000
    impacts = [{"t": 1.0, "position": [0.5, 0.0, mn.TABLE_TOP], "normal": [0, 0, 1], "force": 20.0, "repetitions": 1}]
    robots = [{"id": rid, "parameters": dict(PAYLOAD), "impacts": impacts} for rid in ("dk", "mj")]
    run = write_run_file(tmp_path, robots, steps)
    logs = {rid: tmp_path / f"{rid}.csv" for rid in ("dk", "mj")}
    stats_paths = {rid: tmp_path / f"{rid}.json" for rid in ("dk", "mj")}
    bridge = procs.start("bridge", bridge_args(run, port))
    nodes = [
        procs.start(rid, node_args(module, rid, port, logs[rid], stats_paths[rid], max_wall_s=150))
        for rid, module in (("dk", "drake_node"), ("mj", "mujoco_node"))
    ]
    for node in nodes:
        assert node.wait(160) == 0, node.output()
    assert bridge.wait(30) == 0, bridge.output()

    stats = {r["id"]: r for r in bridge.stats()["robots"]}
    contacts: dict[str, list[int]] = {}
    peaks: dict[str, float] = {}
    for rid in ("dk", "mj"):
        assert stats[rid]["result"] == "completed" and stats[rid]["steps"] == steps, stats
        sim = json.loads(stats_paths[rid].read_text())
        assert sim["applied"] == steps and sim["missed"] == 0, sim
        assert sum(sim["discarded"].values()) == 0, sim
        rows = read_log(logs[rid])
        assert [int(r["k"]) for r in rows] == list(range(steps))
        assert all(r["source"] == "command" for r in rows)
        assert all(finite_within_limits(floats(r, "tau")) for r in rows)
        contacts[rid] = [int(r["k"]) for r in rows if int(r["flags"]) & CONTACT]
        assert contacts[rid], f"{rid}: the rotor never touched the table"
        assert contacts[rid][0] > 1000, f"{rid}: no contact before the request"
        assert contacts[rid][-1] < steps - 500, f"{rid}: the planner retreats after the impact"
        peaks[rid] = max(float(r["fn_peak"]) for r in rows)
        state_peak = max(abs(float(r["fz"])) for r in rows)
        # 20 N requested with the FMU's default map (not identified for this contact): the order of magnitude.
        assert 5.0 < peaks[rid] < 150.0 and state_peak <= peaks[rid] + 1e-9, (rid, peaks[rid], state_peak)
    dk, mj = (read_log(logs[rid]) for rid in ("dk", "mj"))
    first = min(contacts["dk"][0], contacts["mj"][0])
    dq = max(
        max(abs(a - b) for a, b in zip(floats(x, "q"), floats(y, "q"), strict=True))
        for x, y in zip(dk[:first], mj[:first], strict=True)
    )
    assert dq < 6e-3, f"joint trajectories differ by {dq:.2e} rad before the first touch"  # measured 3.9e-3
    assert abs(contacts["dk"][0] - contacts["mj"][0]) <= 10, contacts
    assert peaks["dk"] == pytest.approx(peaks["mj"], rel=0.25), peaks
    print(
        f"closed loop, Drake vs MuJoCo: first touch k = {contacts['dk'][0]} vs {contacts['mj'][0]}, peak "
        f"{peaks['dk']:.2f} vs {peaks['mj']:.2f} N, max |Δq| before it {dq:.2e} rad"
    )


def _fake_run(root: Path, sim: str, peaks: list[float], dz: float) -> None:
    """A `run` output directory for experiment_1 with the fields `compare` reads, and an FMU record whose tool z
    is offset by `dz` after t = 5 s."""
    out = root / "experiment_1"
    out.mkdir(parents=True)
    impacts = [
        {
            "t_s": 5.0 + i,
            "desired_force_N": 20.0,
            "peak_force_N": f,
            "approach_speed_mps": 0.01,
            "restitution": 0.22,
            "tau_impact_peak": [0.0, 8.0, 0.0, 4.0, 0.0, 0.0, 0.0],
        }
        for i, f in enumerate(peaks)
    ]
    phase = {"impacts": impacts, "force_error_rel": [abs(f - 20.0) / 20.0 for f in peaks], "peak_abs_tau": [1.0] * 7}
    summary = {
        "simulator": f"{sim} x.y through preimpact-bridge",
        "restitution_identified": 0.25,
        "map": {"effective_duration": 0.006, "mass_exponent": -0.1, "speed_exponent": -0.05},
        "loop_wall_s": 90.0,
        "phases": {"without": phase, "with": phase},
    }
    (out / "summary.json").write_text(json.dumps(summary))
    t = np.arange(10_000) * 1e-3
    z = 0.2 + np.where(t >= 5.0, dz, 0.0)
    rows = np.stack([t, np.full_like(t, 0.5), np.zeros_like(t), z], axis=1)
    head = "t,tool.position[1],tool.position[2],tool.position[3]"
    np.savetxt(out / "panda0.fmu.csv", rows, delimiter=",", header=head, comments="", fmt="%.17g")


def test_compare_reports_both_runs_side_by_side(tmp_path: Path) -> None:
    """`experiment compare`: the tool trajectory difference (here 2 mm in z after 5 s, none before), every impact's
    peak from both runs, and the phases' force errors; a directory pair without a common experiment is an error."""
    from preimpact_nodes import experiment

    _fake_run(tmp_path / "m", "MuJoCo", [19.9, 20.4], 0.0)
    _fake_run(tmp_path / "d", "Drake", [21.0, 18.0], 0.002)
    report = experiment.compare(tmp_path / "m", tmp_path / "d")
    assert "max 2.000 mm (z 2.000 mm)" in report and "(t < 4 s) max 0.0e+00 m" in report, report
    assert "| without | 1 | 20 | 19.90 | 21.00 |" in report and "| with | 2 | 20 | 20.40 | 18.00 |" in report, report
    assert "| without | 1.2 / 2.0 | 7.5 / 10.0 |" in report, report
    with pytest.raises(experiment.ExperimentError, match="no experiment"):
        experiment.compare(tmp_path / "m", tmp_path / "nothing")
