"""models/panda.urdf in MuJoCo and Drake: both load it offline with its collision meshes, and their
mass matrices and bias forces agree with `preimpact model` (two more independent oracles)."""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np
import pytest
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.multibody.tree import MultibodyForces
from pydrake.systems.framework import DiagramBuilder

from conftest import ROOT, cli_json
from test_model_oracle import csv, random_states

URDF = ROOT / "models" / "panda.urdf"
STATES = random_states(777, 20)


def test_mujoco_loads_urdf_with_meshes() -> None:
    model = mujoco.MjModel.from_xml_path(str(URDF))
    assert model.nq == 7 and model.nu == 0
    assert model.nmesh == 9, "every collision mesh of models/meshes must load"
    assert model.ngeom >= 9


@pytest.mark.parametrize("k", range(len(STATES)))
def test_mujoco_mass_matrix_and_bias_agree(k: int) -> None:
    q, dq, _ = STATES[k]
    model = mujoco.MjModel.from_xml_path(str(URDF))
    data = mujoco.MjData(model)
    data.qpos[:] = q
    data.qvel[:] = dq
    mujoco.mj_forward(model, data)
    m = np.zeros((7, 7))
    mujoco.mj_fullM(model, data, m)
    ours = cli_json("model", "--q", csv(q), "--dq", csv(dq))
    scale = float(np.max(np.abs(m)))
    assert np.max(np.abs(np.array(ours["M"]) - m)) <= 1e-9 * max(1.0, scale)
    # qfrc_bias = C(q, q̇) q̇ + g(q) = RNEA(q, q̇, 0).
    assert np.allclose(
        ours["tau_id"], data.qfrc_bias, rtol=0, atol=1e-9 * max(1.0, float(np.max(np.abs(data.qfrc_bias))))
    )


def drake_plant() -> tuple[Any, Any]:
    """Drake's bundled stubs predate numpy 2's array typing, so its objects are handled as Any."""
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    Parser(plant).AddModels(URDF)
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("panda_link0"))
    plant.Finalize()
    return plant, scene_graph


def test_drake_loads_urdf_with_meshes() -> None:
    plant, scene_graph = drake_plant()
    assert plant.num_positions() == 7
    assert scene_graph.model_inspector().num_geometries() == 17


@pytest.mark.parametrize("k", range(len(STATES)))
def test_drake_mass_matrix_gravity_and_bias_agree(k: int) -> None:
    q, dq, ddq = STATES[k]
    plant, _ = drake_plant()
    ctx = plant.CreateDefaultContext()
    plant.SetPositions(ctx, q)
    plant.SetVelocities(ctx, dq)
    m = plant.CalcMassMatrix(ctx)
    g = -plant.CalcGravityGeneralizedForces(ctx)
    forces = MultibodyForces(plant)
    plant.CalcForceElementsContribution(ctx, forces)
    tau = plant.CalcInverseDynamics(ctx, ddq, forces)
    ours = cli_json("model", "--q", csv(q), "--dq", csv(dq), "--ddq", csv(ddq))
    for name, ref in (("M", m), ("g", g), ("tau_id", tau)):
        err = float(np.max(np.abs(np.array(ours[name]) - ref)))
        assert err <= 1e-9 * max(1.0, float(np.max(np.abs(ref)))), f"{name}: {err:.3e}"
