"""The MuJoCo node (preimpact_nodes.mujoco_node): its contact model, its scene, its gravity and safe hold, the
contact force it reports, and one run of the node process against a fake bridge over zenoh."""

from __future__ import annotations

import csv
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import mujoco
import numpy as np
import pytest
import zenoh

from preimpact_nodes import mujoco_node as mn
from preimpact_nodes import zconfig
from preimpact_nodes.fake_bridge import FakeBridge
from preimpact_nodes.node import ConfigError, FloatArray, RunConfig
from preimpact_nodes.protocol import FLAG_CONTACT, State

STEP_NS = 1_000_000
D = np.array(mn.DEFAULT_DAMPING)


def config(steps: int = 100, step_ns: int = STEP_NS, scene: dict[str, object] | None = None) -> RunConfig:
    return RunConfig(step_ns, steps, "afap", 200_000_000, 10, D, scene or {})


@pytest.mark.parametrize("mass", [0.75, 1.5])
@pytest.mark.parametrize("speed", [0.01, 0.1])
def test_calibration_drop_restitution_and_duration(mass: float, speed: float) -> None:
    """A free rotor of the node's geometry dropped flat onto the node's table: e ≈ 0.22 (DESIGN.md's ζ = 0.67)
    and a contact of ≥ 5 ms, independent of mass and speed (the direct solref is acceleration-based).
    Gravity is off: the arm is gravity-compensated, and gravity would press a slow free body into the table."""
    drop = mn.calibration_drop(mass=mass, speed=speed)
    assert 0.20 <= drop.restitution <= 0.25, drop
    assert drop.duration_s >= 0.005, drop
    assert drop.peak_force > mass * speed * mn.CONTACT_OMEGA * 0.5, drop


def test_a_1ms_step_cannot_resolve_the_contact() -> None:
    """Why 0.1 ms: at 1 ms the same contact model gives another restitution (DESIGN.md)."""
    coarse = mn.calibration_drop(physics_dt=1e-3, speed=0.1)
    assert abs(coarse.restitution - 0.22) > 0.03, coarse


def test_scene_has_motors_rotor_and_table() -> None:
    plant = mn.MujocoPlant()
    m = plant.model
    assert (m.nq, m.nv, m.nu) == (7, 7, 7)
    assert np.allclose(plant.effort_limits, [87, 87, 87, 87, 12, 12, 12])
    rotor = m.geom("rotor")
    assert rotor.type[0] == mujoco.mjtGeom.mjGEOM_CYLINDER and float(rotor.size[1]) == mn.ROTOR_HALF_LENGTH
    bare = mn.MujocoPlant(payload_mass=0.0)
    assert float(m.body_subtreemass[0] - bare.model.body_subtreemass[0]) == pytest.approx(0.75)
    # The rotor's centre of mass is the tool frame's origin: link 7's COM moves toward the TCP by exactly
    # the payload's share.
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    tcp = d.site_xpos[plant.scene.tcp]
    db = mujoco.MjData(bare.model)
    mujoco.mj_forward(bare.model, db)
    b7 = m.body("panda_link7").id
    m_bare = float(bare.model.body_mass[b7])
    com = (m_bare * db.xipos[b7] + 0.75 * tcp) / (m_bare + 0.75)
    assert np.allclose(d.xipos[b7], com, atol=1e-9)


def test_configure_checks_scene_and_step() -> None:
    plant = mn.MujocoPlant()
    with pytest.raises(ConfigError, match="unknown scene"):
        plant.configure(config(scene={"friction": 1.0}))
    with pytest.raises(ConfigError, match="multiple"):
        plant.configure(config(step_ns=1_050_000))
    with pytest.raises(ConfigError, match="payload_mass"):
        plant.configure(config(scene={"payload_mass": -1}))
    plant.configure(config(scene={"payload_mass": 1.5}, step_ns=2_000_000))
    assert plant.substeps == 20 and plant.payload_mass == 1.5
    bare = mn.MujocoPlant(payload_mass=0.0)
    assert float(plant.model.body_subtreemass[0] - bare.model.body_subtreemass[0]) == pytest.approx(1.5)


def test_gravity_and_safe_hold() -> None:
    plant = mn.MujocoPlant()
    plant.configure(config())
    q, _ = plant.reset()
    s = mujoco.MjData(plant.model)
    s.qpos[:] = q
    mujoco.mj_forward(plant.model, s)
    assert np.allclose(plant.gravity(q), s.qfrc_bias, atol=1e-9)
    assert abs(plant.gravity(q)[3]) > 1.0  # not vacuous

    def hold(q: FloatArray, dq: FloatArray) -> FloatArray:
        return np.clip(plant.gravity(q) - D * dq, -plant.effort_limits, plant.effort_limits)

    plant.data.qvel[:] = 0.2  # a moving arm is damped and stays up
    for k in range(500):
        plant.step(k, None, hold)
    assert np.abs(plant.data.qvel).max() < 0.05
    assert np.abs(plant.data.qpos - q).max() < 0.1
    # without torque it falls
    plant.reset()
    for k in range(200):
        plant.step(k, np.zeros(7), hold)
    assert np.abs(plant.data.qpos - q).max() > 0.05


def _pose_above_table(plant: mn.MujocoPlant, gap: float) -> FloatArray:
    """Joint positions with the rotor's face `gap` above the table, tool axes as in the ready pose."""
    m, d = plant.model, mujoco.MjData(plant.model)
    d.qpos[:] = mn.READY_Q
    mujoco.mj_forward(m, d)
    site = plant.scene.tcp
    target = np.array([0.45, 0.0, mn.TABLE_TOP + mn.ROTOR_OVERHANG + gap])
    rot0 = d.site_xmat[site].reshape(3, 3).copy()
    jp, jr = np.zeros((3, 7)), np.zeros((3, 7))
    lo, hi = m.jnt_range[:, 0], m.jnt_range[:, 1]
    for _ in range(400):
        mujoco.mj_forward(m, d)
        ep = target - d.site_xpos[site]
        r = d.site_xmat[site].reshape(3, 3)
        er = 0.5 * sum(np.cross(r[:, i], rot0[:, i]) for i in range(3))
        mujoco.mj_jacSite(m, d, jp, jr, site)
        j = np.vstack([jp, jr])
        e = np.concatenate([ep, er])
        step = j.T @ np.linalg.solve(j @ j.T + 1e-4 * np.eye(6), e)
        d.qpos[:] = np.clip(d.qpos + step * min(1.0, 0.1 / np.abs(step).max()), lo, hi)
    assert np.abs(e).max() < 1e-8
    return d.qpos.copy()


def test_contact_force_on_the_robot() -> None:
    """Pressing the rotor on the table with 20 N (τ = g + Jᵀ F − D q̇): the state's force is the table's push
    on the robot, +z, ≈ 20 N; the period's peak is kept for the log."""
    plant = mn.MujocoPlant()
    plant.configure(config(steps=800))
    plant.reset()
    plant.q0 = _pose_above_table(plant, 0.001)
    plant.reset()
    m, d = plant.model, plant.data
    jp = np.zeros((3, 7))
    push = np.array([0.0, 0.0, -20.0])
    flags = []
    for k in range(800):
        mujoco.mj_jacSite(m, d, jp, None, plant.scene.tcp)
        tau = plant.gravity(d.qpos) + jp.T @ push - 5.0 * d.qvel
        plant.step(k, tau, lambda q, dq: np.zeros(7))
        flags.append(plant.observe(k + 1)[1])
    values, _ = plant.observe(800)
    f = np.array(values[14:17])
    assert flags[-1] & FLAG_CONTACT and not flags[0] & FLAG_CONTACT
    assert f[2] == pytest.approx(20.0, rel=0.1), f
    assert np.hypot(f[0], f[1]) < 2.0, f
    assert plant.period_peaks()[:800].max() > 20.0  # the impact's peak exceeds the static push


def test_fast_normal_force_equals_mj_contact_force() -> None:
    """The per-substep normal force (a sum over efc rows) against mj_contactForce, through an impact: the
    rotor starts 1 mm above the table and is pushed down."""
    plant = mn.MujocoPlant()
    plant.configure(config(steps=100))
    plant.q0 = _pose_above_table(plant, 0.001)
    plant.reset()
    m, d = plant.model, plant.data
    jp = np.zeros((3, 7))
    compared = 0
    for _ in range(3000):
        mujoco.mj_jacSite(m, d, jp, None, plant.scene.tcp)
        d.ctrl[:] = plant.gravity(d.qpos) + jp.T @ np.array([0.0, 0.0, -20.0]) - 5.0 * d.qvel
        mujoco.mj_step(m, d)
        fast = plant.normal_force()
        exact = plant._contact_force()
        assert fast == pytest.approx(exact, rel=1e-9, abs=1e-9)
        compared += d.ncon > 0
    assert compared > 1000, "the rotor never touched the table"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


def test_node_process_runs_against_a_fake_bridge(tmp_path: Path) -> None:
    """`python -m preimpact_nodes.mujoco_node` over zenoh: 2000 lock-step periods holding the arm with τ = g(q),
    the run log, the physics log and the stats file; then SIGTERM ends it with status 0."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    log, plog, stats = tmp_path / "run.csv", tmp_path / "physics.csv", tmp_path / "stats.json"
    steps = 2000
    cmd = [sys.executable, "-m", "preimpact_nodes.mujoco_node", "--robot", "p0", "--connect", endpoint]
    cmd += ["--log", str(log), "--physics-log", str(plog), "--stats-json", str(stats), "--max-wall-s", "60"]
    gravity_model = mn.MujocoPlant()
    with zenoh.open(zconfig.load(listen=[endpoint])) as session:
        bridge = FakeBridge(session, "p0", 7)
        proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True, env=os.environ | {"PYTHONUNBUFFERED": "1"})
        try:
            assert bridge.wait_sim(20.0), "the node never came up"

            def torque(s: State) -> list[float]:
                t: list[float] = gravity_model.gravity(s.q).tolist()
                return t

            t0 = time.perf_counter()
            result = bridge.run(STEP_NS, steps, torque, damping=list(mn.DEFAULT_DAMPING), scene={"payload_mass": 0.75})
            wall = time.perf_counter() - t0
            st = result["stats"]
            assert st["applied"] == steps and st["missed"] == 0, st
            print(f"rtf {steps / 1000 / wall:.2f} (bridge side), node stats {json.dumps(st)}")
            # The logs are written right after the stop ACK, the stats file last.
            deadline = time.monotonic() + 20
            while time.monotonic() < deadline and not stats.exists():
                time.sleep(0.05)
            rows = list(csv.DictReader(log.open()))
            assert len(rows) == steps and rows[-1]["source"] == "command"
            assert abs(float(rows[-1]["q4"]) - mn.READY_Q[3]) < 1e-6, "τ = g(q) holds the arm still"
            prow = plog.read_text().splitlines()
            assert prow[0] == "t,tool_vz,fn," + ",".join(f"tau_c{i}" for i in range(1, 8))
            assert len(prow) == 1 + steps * 10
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
    rows = list(csv.DictReader(log.open()))
    assert rows == [], "the log is overwritten by each run: the interrupted one has no rows"
    assert json.loads(stats.read_text())["steps"] == 0  # the stats of the last (interrupted) run
