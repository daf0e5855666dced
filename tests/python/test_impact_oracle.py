"""`preimpact impact` and `preimpact measure` against Pinocchio.

The impulse of eq. 10 and the velocity jump of eq. 8 against `pin.impulseDynamics` with the
normal-contact constraint Jacobian n̂ᵀJ_v; a sticking impact (`--friction` large) against
`pin.impulseDynamics` with the point's full 3-D constraint J_v (all three velocity components
reversed by e, which for an approach along n̂ is the sticking impact); Walker's measure (eq. 12)
against numpy on Pinocchio's M and J, and its gradient against central differences of that numpy value.
"""

from __future__ import annotations

import functools

import numpy as np
import pinocchio as pin
import pytest

from conftest import cli_json
from test_model_oracle import TCP, URDF, Array, close, csv, random_states

N_STATES = 100
E_VALUES = (0.0, 0.22, 0.5, 1.0)


@functools.cache
def states() -> list[tuple[Array, Array, Array, float, float]]:
    rng = np.random.default_rng(31415)
    out = []
    for q, dq, _ in random_states(2718, N_STATES):
        normal = rng.normal(size=3)
        normal /= np.linalg.norm(normal)
        out.append((q, dq, normal, float(rng.choice(E_VALUES)), float(rng.choice([0.0, 0.75, 1.5]))))
    return out


def pin_model(payload_mass: float) -> tuple[pin.Model, int]:
    model = pin.buildModelFromUrdf(str(URDF))
    fid = model.getFrameId(TCP)
    if payload_mass > 0:
        frame = model.frames[fid]
        inertia = pin.Inertia(payload_mass, np.array([0.0, 0.0, 0.05]), np.zeros((3, 3)))
        model.inertias[frame.parentJoint] += frame.placement.act(inertia)
    return model, fid


def payload_args(mass: float) -> list[str]:
    return ["--payload-mass", repr(mass), "--payload-com", "0,0,0.05"] if mass > 0 else []


@pytest.mark.parametrize("k", range(N_STATES))
def test_impulse_and_jump_match_impulse_dynamics(k: int) -> None:
    q, dq, normal, e, mass = states()[k]
    model, fid = pin_model(mass)
    data = model.createData()
    pin.computeJointJacobians(model, data, q)
    pin.updateFramePlacements(model, data)
    jv = pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED)[:3]
    if normal @ jv @ dq > 0:  # make the tool approach the surface
        normal = -normal
    jn = (normal @ jv).reshape(1, -1)
    v_after = pin.impulseDynamics(model, data, q, dq, jn, e)
    ref_impulse = float(data.impulse_c[0])
    ours = cli_json(
        "impact",
        "--q",
        csv(q),
        "--dq",
        csv(dq),
        "--normal",
        csv(normal),
        "--restitution",
        repr(e),
        "--frame",
        TCP,
        *payload_args(mass),
    )
    assert ours["approaching"] is True
    close("impulse", ours["impulse"], np.array(ref_impulse))
    close("dq_jump", ours["dq_jump"], v_after - dq)
    m = pin.crba(model, data, q)
    m = np.triu(m) + np.triu(m, 1).T
    close("omega", ours["omega"], jv @ np.linalg.solve(m, jv.T))
    # Eq. 6 after the jump: the normal velocity is −e times the one before.
    close("restitution", jn @ v_after, -e * (jn @ dq))


@pytest.mark.parametrize("k", range(0, N_STATES, 4))
def test_a_sticking_impact_matches_the_3d_impulse_dynamics(k: int) -> None:
    q, _, normal, e, mass = states()[k]
    model, fid = pin_model(mass)
    data = model.createData()
    pin.computeJointJacobians(model, data, q)
    pin.updateFramePlacements(model, data)
    jv = pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED)[:3]
    dq = np.linalg.pinv(jv) @ (-0.02 * normal)  # the contact point approaches along −n̂
    v_after = pin.impulseDynamics(model, data, q, dq, jv, e)
    ref = np.array(data.impulse_c[:3])
    args = ["impact", "--q", csv(q), "--dq", csv(dq), "--normal", csv(normal), "--restitution", repr(e)]
    ours = cli_json(*args, "--friction", "1e6", "--frame", TCP, *payload_args(mass))
    assert ours["sticking"] is True
    close("impulse vector", ours["impulse_vector"], ref)
    close("normal impulse", ours["impulse"], np.array(ref @ normal))
    close("dq_jump", ours["dq_jump"], v_after - dq)
    omega = np.array(ours["omega"])
    close("sticking mass", ours["effective_mass"], np.array(normal @ np.linalg.solve(omega, normal)))
    # With μ below what sticking needs, the impact slides: a smaller normal mass, on the cone.
    need = float(np.linalg.norm(ours["friction_ratio"]))
    slid = cli_json(*args, "--friction", repr(0.5 * need), "--frame", TCP, *payload_args(mass))
    assert slid["sticking"] is False
    assert 1 / (normal @ omega @ normal) <= slid["effective_mass"] <= ours["effective_mass"]
    assert float(np.linalg.norm(slid["friction_ratio"])) == pytest.approx(0.5 * need, rel=1e-9)


@pytest.mark.parametrize("k", range(0, N_STATES, 5))
def test_approach_speed_inverts_eq_10(k: int) -> None:
    q, dq, normal, e, mass = states()[k]
    desired = 0.3
    ours = cli_json(
        "impact",
        "--q",
        csv(q),
        "--dq",
        csv(dq),
        "--normal",
        csv(normal),
        "--restitution",
        repr(e),
        "--desired-impulse",
        repr(desired),
        *payload_args(mass),
    )
    omega = np.array(ours["omega"])
    n = np.asarray(normal)
    # An approach at that speed along −n̂ gives back the desired impulse through eq. 10.
    close("eq10", (1 + e) * ours["approach_speed"] / (n @ omega @ n), np.array(desired))
    # With friction, the same through the normal mass the CLI reports.
    args = ["impact", "--q", csv(q), "--dq", csv(dq), "--normal", csv(normal), "--restitution", repr(e)]
    rough = cli_json(*args, "--friction", "0.3", "--desired-impulse", repr(desired), *payload_args(mass))
    close("eq10 μ", (1 + e) * rough["approach_speed"] * rough["effective_mass"], np.array(desired))


def w_numpy(model: pin.Model, fid: int, q: Array) -> float:
    data = model.createData()
    m = pin.crba(model, data, q)
    m = np.triu(m) + np.triu(m, 1).T
    pin.computeJointJacobians(model, data, q)
    pin.updateFramePlacements(model, data)
    j = pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED)
    jp = np.linalg.pinv(j)
    b = m @ jp
    return float(np.prod(np.linalg.svd(b, compute_uv=False)))


@pytest.mark.parametrize("k", range(0, N_STATES, 4))
def test_measure_and_gradient(k: int) -> None:
    q, _, _, _, mass = states()[k]
    model, fid = pin_model(mass)
    ours = cli_json("measure", "--q", csv(q), "--frame", TCP, *payload_args(mass))
    assert ours["status"] == "Ok"
    w = w_numpy(model, fid, q)
    assert abs(ours["w"] - w) <= 1e-9 * w
    h = 1e-6
    fd = np.array(
        [
            (w_numpy(model, fid, q + h * np.eye(7)[i]) - w_numpy(model, fid, q - h * np.eye(7)[i])) / (2 * h)
            for i in range(7)
        ]
    )
    grad = np.array(ours["grad_w"])
    scale = max(float(np.max(np.abs(fd))), w)
    assert np.max(np.abs(grad - fd)) <= 1e-6 * scale, f"grad {grad} vs fd {fd}"


def test_payload_adds_its_mass_to_the_operational_inertia() -> None:
    """A point mass m at the contact point adds exactly m·I₃ to Ω⁻¹ (Woodbury on M + m JᵀJ)."""
    q, dq, normal, e, _ = states()[0]
    base = ["impact", "--q", csv(q), "--dq", csv(dq), "--normal", csv(normal), "--restitution", repr(e)]
    omega0 = np.array(cli_json(*base)["omega"])
    omega1 = np.array(cli_json(*base, "--payload-mass", "1.5", "--payload-com", "0,0,0")["omega"])
    close("Ω⁻¹ shift", np.linalg.inv(omega1) - np.linalg.inv(omega0), 1.5 * np.eye(3))
