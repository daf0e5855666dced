"""Kinematics and dynamics of `preimpact model` against Pinocchio (an independent implementation).

FK, the world-aligned frame Jacobian, J̇q̇, M, g and RNEA on random configurations inside the joint
limits, with and without a payload, must agree to 1e-9 relative; and models/panda.urdf must carry
exactly example-robot-data's inertials and Franka's limits.
"""

from __future__ import annotations

import functools
import sys
from pathlib import Path

import numpy as np
import numpy.typing as npt
import pinocchio as pin
import pytest

from conftest import ROOT, cli_json

URDF = ROOT / "models" / "panda.urdf"
TCP = "panda_hand_tcp"
N_CONFIGS = 200
RTOL = 1e-9

Array = npt.NDArray[np.float64]

# Gaz et al. 2019, Table I (shared/panda/PARAMETERS.md), re-typed here as the test's own oracle.
PHI1 = np.array([0.54615, 0.87224, 0.64068, 1.2794, 0.83904, 0.30301, 0.56489])
PHI2 = np.array([5.1181, 9.0657, 10.136, 5.5903, 8.3469, 17.133, 10.336])
PHI3 = np.array([0.039533, 0.025882, -0.04607, 0.036194, 0.026226, -0.021047, 0.0035526])


def gaz_friction(dq: Array) -> Array:
    sig: Array = PHI1 / (1 + np.exp(-PHI2 * (dq + PHI3))) - PHI1 / (1 + np.exp(-PHI2 * PHI3))
    return sig


def close(name: str, ours: object, ref: Array) -> None:
    a = np.asarray(ours, dtype=float)
    scale = max(1.0, float(np.max(np.abs(ref))))
    err = float(np.max(np.abs(a - ref)))
    assert a.shape == ref.shape, f"{name}: shape {a.shape} vs {ref.shape}"
    assert err <= RTOL * scale, f"{name}: max error {err:.3e} > {RTOL:.0e} x {scale:.3g}"


def csv(x: Array) -> str:
    return ",".join(repr(float(v)) for v in x)


def pin_model(payload: tuple[float, Array, Array] | None) -> tuple[pin.Model, int]:
    model = pin.buildModelFromUrdf(str(URDF))
    fid = model.getFrameId(TCP)
    if payload is not None:
        mass, com, inertia = payload
        frame = model.frames[fid]
        model.inertias[frame.parentJoint] += frame.placement.act(pin.Inertia(mass, com, inertia))
    return model, fid


@functools.cache
def random_states(seed: int, n: int) -> list[tuple[Array, Array, Array]]:
    model = pin.buildModelFromUrdf(str(URDF))
    rng = np.random.default_rng(seed)
    lo, hi = model.lowerPositionLimit, model.upperPositionLimit
    vmax = model.velocityLimit
    return [(rng.uniform(lo, hi), rng.uniform(-vmax, vmax), rng.uniform(-10, 10, model.nv)) for _ in range(n)]


def check_state(q: Array, dq: Array, ddq: Array, payload: tuple[float, Array, Array] | None) -> None:
    model, fid = pin_model(payload)
    data = model.createData()
    args = ["model", "--q", csv(q), "--dq", csv(dq), "--ddq", csv(ddq), "--frame", TCP]
    if payload is not None:
        mass, com, inertia = payload
        i6 = [inertia[0, 0], inertia[1, 1], inertia[2, 2], inertia[0, 1], inertia[0, 2], inertia[1, 2]]
        args += ["--payload-mass", repr(mass), "--payload-com", csv(com)]
        args += ["--payload-inertia", csv(np.array(i6)), "--payload-frame", TCP]
    ours = cli_json(*args)

    pin.forwardKinematics(model, data, q)
    pin.updateFramePlacements(model, data)
    pin.computeJointJacobians(model, data, q)
    placement = data.oMf[fid]
    close("position", ours["position"], placement.translation)
    close("rotation", ours["rotation"], placement.rotation)
    close("J", ours["J"], pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED))
    m = pin.crba(model, data, q)
    m = np.triu(m) + np.triu(m, 1).T
    close("M", ours["M"], m)
    close("g", ours["g"], pin.computeGeneralizedGravity(model, data, q))
    close("tau_id", ours["tau_id"], pin.rnea(model, data, q, dq, ddq))
    close("friction", ours["friction"], gaz_friction(dq))
    pin.forwardKinematics(model, data, q, dq, np.zeros(model.nv))
    acc = pin.getFrameClassicalAcceleration(model, data, fid, pin.LOCAL_WORLD_ALIGNED)
    close("Jdot_dq", ours["Jdot_dq"], acc.vector)


@pytest.mark.parametrize("k", range(N_CONFIGS))
def test_against_pinocchio_without_payload(k: int) -> None:
    q, dq, ddq = random_states(20261212, N_CONFIGS)[k]
    check_state(q, dq, ddq, None)


@pytest.mark.parametrize("k", range(N_CONFIGS))
def test_against_pinocchio_with_payload(k: int) -> None:
    q, dq, ddq = random_states(1212, N_CONFIGS)[k]
    rng = np.random.default_rng(k)
    a = rng.uniform(-1, 1, (3, 3))
    inertia = 0.01 * (a @ a.T + 0.1 * np.eye(3))
    payload = (float(rng.choice([0.75, 1.5])), rng.uniform(-0.05, 0.05, 3), inertia)
    check_state(q, dq, ddq, payload)


def erd_urdf() -> Path:
    pattern = (
        "lib/python3*/site-packages/cmeel.prefix/share/example-robot-data/robots/panda_description/urdf/panda.urdf"
    )
    hits = sorted(Path(sys.prefix).glob(pattern))
    if not hits:
        pytest.fail("example-robot-data's panda.urdf not found: is example-robot-data installed in the venv?")
    return hits[0]


def test_urdf_carries_example_robot_data_inertials_and_franka_limits() -> None:
    ours = pin.buildModelFromUrdf(str(URDF))
    erd = pin.buildModelFromUrdf(str(erd_urdf()))
    fingers = [erd.getJointId(n) for n in ("panda_finger_joint1", "panda_finger_joint2")]
    reduced = pin.buildReducedModel(erd, fingers, pin.neutral(erd))
    assert ours.nq == reduced.nq == 7
    for j in range(1, ours.njoints):
        assert ours.names[j] == reduced.names[j]
        close(f"inertia {j}", ours.inertias[j].toDynamicParameters(), reduced.inertias[j].toDynamicParameters())
        close(f"placement {j}", ours.jointPlacements[j].homogeneous, reduced.jointPlacements[j].homogeneous)
    franka = np.array(
        [
            [-2.8973, 2.8973, 2.1750, 87],
            [-1.7628, 1.7628, 2.1750, 87],
            [-2.8973, 2.8973, 2.1750, 87],
            [-3.0718, -0.0698, 2.1750, 87],
            [-2.8973, 2.8973, 2.6100, 12],
            [-0.0175, 3.7525, 2.6100, 12],
            [-2.8973, 2.8973, 2.6100, 12],
        ]
    )
    close("lower", ours.lowerPositionLimit, franka[:, 0])
    close("upper", ours.upperPositionLimit, franka[:, 1])
    close("velocity", ours.velocityLimit, franka[:, 2])
    close("effort", ours.effortLimit, franka[:, 3])
    tcp = ours.frames[ours.getFrameId(TCP)]
    assert tcp.parentJoint == 7
