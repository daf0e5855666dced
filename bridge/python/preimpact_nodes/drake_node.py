"""Drake simulator node: the MuJoCo node's scene in a discrete Drake MultibodyPlant (issue 12, item 1).

    python -m preimpact_nodes.drake_node --robot panda0 [--payload-mass 0.75] [--physics-dt 1e-4] ...

The scene is the MuJoCo node's (mujoco_node.py; its constants are imported, not repeated):
- `models/panda.urdf` parsed by Drake, `panda_link0` welded to the world. The URDF has no transmissions, so
  the plant has no actuated dofs until the node adds one `JointActuator` per arm joint, its effort limit the
  URDF's (../shared/DESIGN.md, "Drake 1.51.1"); commands are clipped to them by the node;
- the rotor, a solid cylinder of `--payload-mass` welded to `panda_hand_tcp` with its centre of mass at the
  tool origin (the FMU's `payload.com = 0`), touching through the same crowned face (a sphere of
  `CROWN_RADIUS` whose pole is `ROTOR_OVERHANG` beyond the tool origin along tool z);
- the table box, top at `TABLE_TOP`; no self-collision (every robot–robot pair is filtered), so every
  contact is robot–table and the contact force is the sum over ContactResults' point pairs.

Physics: a discrete plant at `--physics-dt` (default 1e-4 s) with point contact and the SAP contact
approximation; the node's command is held over each 1 ms period (10 plant steps), and the safe hold is
re-evaluated every step. The contact force is read from the plant's ContactResults output port, which in a
discrete plant (with sampled output ports, Drake's default) is the force of the last step taken, computed at
the step's start state, as the MuJoCo node's per-substep force is that of mj_step's forward pass.

Contact model and how e ≈ 0.22 was chosen. SAP's point contact is a linear Kelvin–Voigt spring-damper,
f = k (x + τ ẋ) for a penetration x, that cannot pull (f ≥ 0): for an effective mass m it is the MuJoCo node's
ẍ = −ω² x − 2 ζ ω ẋ with ω² = k/m and ζ = τ ω / 2. Hunt–Crossley dissipation (the "lagged"/"similar"
approximations) was not taken: its restitution depends on d·v⁻ (DESIGN.md: e = 0.22 near d·v⁻ ≈ 4.4), so over the
experiments' 5–20 mm/s approaches one d would give e from ~0.1 to ~0.45; SAP's e does not depend on the speed.
Unlike MuJoCo's acceleration-based solref, Drake's k is a force per metre, so e and the duration depend on the
effective mass: the node's scene keys keep the MuJoCo node's names (`contact_omega`, `contact_zeta`) and their
meaning *at a reference effective mass* `M_REF` = 9 kg (the Panda's tool along z with the rotor: 6.9–11.5 kg at
the experiments' postures, DESIGN.md): k = M_REF ω², τ = 2 ζ / ω. With MuJoCo's ζ = 0.67 (`CONTACT_ZETA`, chosen
there for e = 0.22) the calibration drop — a free body of M_REF, the rotor's crowned face down, onto the table,
gravity off — measured e = 0.211 at ω = 400 rad/s (the default: k = 1.44e6 N/m, τ = 3.35 ms; contact 5.7 ms) and
0.217 at the experiments' 150 rad/s (k = 2.0e5 N/m, τ = 8.9 ms), the same at 0.01 and 0.1 m/s, and within 0.001
of the MuJoCo node's drop of the same mass (tests/python/test_nodes_drake.py checks all of it); ζ = 0.646 would
give 0.220 exactly at 400 rad/s, and ζ was left at MuJoCo's so that one scene means one contact in both. At 6.9
and 11.5 kg the same contact gives e = 0.18 and 0.24 (ζ ∝ 1/√m); the experiments identify e in closed loop anyway.
Both geometries of a contact carry the same properties, stiffness 2k and relaxation time τ/2 each
(`contact_properties`): Drake puts the stiffnesses in series and adds the relaxation times, so the pair sees k
and τ — the drop's agreement with MuJoCo's in e, duration and peak is the check of that rule. Friction
μ = `TABLE_FRICTION` on both (Drake's combination 2 μ₁μ₂/(μ₁+μ₂) keeps it).
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

import numpy as np
from pydrake.geometry import (
    AddContactMaterial,
    Box,
    CollisionFilterDeclaration,
    ProximityProperties,
    RoleAssign,
    Sphere,
)
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import AddMultibodyPlant, CoulombFriction, MultibodyPlantConfig
from pydrake.multibody.tree import JacobianWrtVariable, SpatialInertia
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from . import node
from .mujoco_node import (
    CONTACT_OMEGA,
    CONTACT_ZETA,
    CROWN_RADIUS,
    DEFAULT_DAMPING,
    DEFAULT_PAYLOAD_MASS,
    DEFAULT_URDF,
    READY_Q,
    ROTOR_HALF_LENGTH,
    ROTOR_OVERHANG,
    ROTOR_RADIUS,
    TABLE_FRICTION,
    TABLE_HALF,
    TABLE_TOP,
    TOOL_BODY,
)
from .node import ConfigError, FloatArray, HoldFn, PhysicsError, RunConfig, RunRecord

M_REF: Final = 9.0  # kg: the effective mass at which scene.contact_omega / contact_zeta hold (module doc)
SCENE_KEYS: Final = frozenset({"payload_mass", "contact_omega", "contact_zeta"})
APPROXIMATION: Final = "sap"


def _vec(*x: float) -> Any:
    """A 3-vector for pydrake, whose bundled stubs predate numpy 2's array typing (hence Any)."""
    return np.array(x, dtype=float)


def contact_parameters(omega: float = CONTACT_OMEGA, zeta: float = CONTACT_ZETA) -> tuple[float, float]:
    """(k [N/m], τ [s]) of the pair's Kelvin–Voigt contact: ω and ζ at the effective mass `M_REF`."""
    return M_REF * omega**2, 2.0 * zeta / omega


def contact_properties(stiffness: float, relaxation_time: float, props: ProximityProperties | None = None) -> Any:
    """One geometry's share of the pair's contact: stiffness 2k (two in series give k), relaxation time τ/2
    (Drake adds the pair's, the calibration drop checks the outcome), friction `TABLE_FRICTION`."""
    p = ProximityProperties() if props is None else ProximityProperties(props)
    for name in ("point_contact_stiffness", "relaxation_time", "hunt_crossley_dissipation", "coulomb_friction"):
        if p.HasProperty("material", name):
            p.RemoveProperty("material", name)
    AddContactMaterial(
        properties=p,
        dissipation=0.0,  # Hunt–Crossley: unused by SAP, stated so that no default is guessed
        point_stiffness=2.0 * stiffness,
        friction=CoulombFriction(TABLE_FRICTION, TABLE_FRICTION),
    )
    p.AddProperty("material", "relaxation_time", 0.5 * relaxation_time)
    return p


@dataclass
class Scene:
    """A finalized diagram (plant + scene graph) and what the node needs of it."""

    diagram: Any
    plant: Any
    scene_graph: Any
    tool: Any  # the panda_hand_tcp body
    robot_bodies: frozenset[int]  # body indices of the robot (and rotor)
    table: Any  # GeometryId


def _config(physics_dt: float) -> Any:
    return MultibodyPlantConfig(
        time_step=physics_dt,
        contact_model="point",
        discrete_contact_approximation=APPROXIMATION,
        use_sampled_output_ports=True,
    )


def add_table(plant: Any, stiffness: float, relaxation_time: float) -> Any:
    """The table box, welded to the world, with the node's contact model."""
    pose = RigidTransform(_vec(0.5, 0.0, TABLE_TOP - TABLE_HALF[2]))
    size = Box(*(2.0 * h for h in TABLE_HALF))
    return plant.RegisterCollisionGeometry(
        plant.world_body(), pose, size, "table", contact_properties(stiffness, relaxation_time)
    )


def add_rotor(
    plant: Any, parent_frame: Any, mass: float, stiffness: float, relaxation_time: float, instance: Any
) -> Any:
    """The rotor: a solid cylinder of `mass`, axis along the parent frame's z, centre of mass at its origin,
    welded there; it touches through its crowned face (mujoco_node.add_rotor says why)."""
    inertia = SpatialInertia.SolidCylinderWithMass(mass, ROTOR_RADIUS, 2.0 * ROTOR_HALF_LENGTH, _vec(0.0, 0.0, 1.0))
    body = plant.AddRigidBody("rotor", instance, inertia)
    plant.WeldFrames(parent_frame, body.body_frame(), RigidTransform())
    plant.RegisterCollisionGeometry(
        body,
        RigidTransform(_vec(0.0, 0.0, ROTOR_OVERHANG - CROWN_RADIUS)),
        Sphere(CROWN_RADIUS),
        "rotor_face",
        contact_properties(stiffness, relaxation_time),
    )
    return body


def build_scene(urdf: Path, physics_dt: float, payload_mass: float, stiffness: float, relaxation_time: float) -> Scene:
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlant(_config(physics_dt), builder)
    (panda,) = Parser(plant).AddModels(urdf)
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("panda_link0", panda))
    tool = plant.GetBodyByName(TOOL_BODY, panda)
    for j in plant.GetJointIndices(panda):
        joint = plant.get_joint(j)
        if joint.num_velocities() == 1:
            plant.AddJointActuator(f"{joint.name()}_motor", joint, _effort_limit(urdf, joint.name()))
    if payload_mass > 0:
        add_rotor(plant, tool.body_frame(), payload_mass, stiffness, relaxation_time, panda)
    table = add_table(plant, stiffness, relaxation_time)
    plant.Finalize()
    robot = [plant.get_body(b) for b in plant.GetBodyIndices(panda)]
    # The URDF's collision geometries: SAP needs a relaxation time on every one; they get the table's model.
    inspector = scene_graph.model_inspector()
    source = plant.get_source_id()
    for gid in (g for b in robot for g in plant.GetCollisionGeometriesForBody(b)):
        if inspector.GetName(gid).endswith("rotor_face"):
            continue
        props = inspector.GetProximityProperties(gid)
        if props is not None:
            scene_graph.AssignRole(
                source, gid, contact_properties(stiffness, relaxation_time, props), RoleAssign.kReplace
            )
    # Robot geometries collide with the table only.
    robot_geometries = plant.CollectRegisteredGeometries(robot)
    scene_graph.collision_filter_manager().Apply(CollisionFilterDeclaration().ExcludeWithin(robot_geometries))
    diagram = builder.Build()
    if plant.num_actuated_dofs() != plant.num_velocities():
        raise ValueError(f"{urdf}: {plant.num_actuated_dofs()} actuators for {plant.num_velocities()} joints")
    return Scene(diagram, plant, scene_graph, tool, frozenset(int(b.index()) for b in robot), table)


def _effort_limit(urdf: Path, joint: str) -> float:
    import xml.etree.ElementTree as ET

    for j in ET.parse(urdf).getroot().iter("joint"):
        limit = j.find("limit")
        if j.get("name") == joint and limit is not None and limit.get("effort") is not None:
            return float(limit.get("effort", "nan"))
    raise ValueError(f"{urdf}: joint {joint!r} has no effort limit")


@dataclass(frozen=True)
class Drop:
    """A calibration drop's outcome."""

    restitution: float  # v after / v before, of the body's z velocity
    duration_s: float  # time with the body touching the table
    peak_force: float  # N, normal force
    steps: int


def calibration_drop(
    mass: float = M_REF,
    speed: float = 0.05,
    physics_dt: float = 1e-4,
    omega: float = CONTACT_OMEGA,
    zeta: float = CONTACT_ZETA,
) -> Drop:
    """Drops a free body of `mass` with the rotor's crowned face down at `speed` onto the node's table (gravity
    off: the arm is gravity-compensated) and measures its restitution, contact duration and peak force.
    `mass` defaults to `M_REF`, the effective mass at which the scene's ω and ζ are defined."""
    k, tau = contact_parameters(omega, zeta)
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlant(_config(physics_dt), builder)
    plant.mutable_gravity_field().set_gravity_vector([0.0, 0.0, 0.0])
    instance = plant.AddModelInstance("drop")
    inertia = SpatialInertia.SolidCylinderWithMass(mass, ROTOR_RADIUS, 2.0 * ROTOR_HALF_LENGTH, _vec(0.0, 0.0, 1.0))
    body = plant.AddRigidBody("rotor", instance, inertia)
    plant.RegisterCollisionGeometry(
        body,
        RigidTransform(_vec(0.0, 0.0, ROTOR_OVERHANG - CROWN_RADIUS)),
        Sphere(CROWN_RADIUS),
        "rotor_face",
        contact_properties(k, tau),
    )
    add_table(plant, k, tau)
    plant.Finalize()
    diagram = builder.Build()
    sim = Simulator(diagram)
    ctx = sim.get_mutable_context()
    pc = plant.GetMyMutableContextFromRoot(ctx)
    # Face down (tool z along −world z): rotated by π about x; the face's pole 0.1 mm above the table.
    pose = RigidTransform(RollPitchYaw(math.pi, 0.0, 0.0), _vec(0.5, 0.0, TABLE_TOP + ROTOR_OVERHANG + 1e-4))
    plant.SetFreeBodyPose(pc, body, pose)
    v = np.zeros(6)
    v[5] = -speed
    plant.SetVelocities(pc, v)
    sim.Initialize()
    port = plant.get_contact_results_output_port()
    touching, t_on, t_off, peak = False, math.nan, math.nan, 0.0
    v_before = v_after = math.nan
    n = 0
    for n in range(int(0.2 / physics_dt)):
        vz = float(plant.GetVelocities(pc)[5])
        sim.AdvanceTo((n + 0.5) * physics_dt)
        res = port.Eval(pc)
        fn = sum(
            abs(float(res.point_pair_contact_info(i).contact_force()[2])) for i in range(res.num_point_pair_contacts())
        )
        if fn > 0.0 and not touching:
            touching, t_on, v_before = True, n * physics_dt, vz
        elif touching and fn <= 0.0:
            t_off, v_after = n * physics_dt, vz
            break
        peak = max(peak, fn)
    return Drop(-v_after / v_before, t_off - t_on, peak, n)


class DrakePlant:
    """`node.Plant` over a Drake MultibodyPlant; the command τ is held over each period of `step_ns`."""

    def __init__(
        self,
        urdf: Path = DEFAULT_URDF,
        physics_dt: float = 1e-4,
        payload_mass: float = DEFAULT_PAYLOAD_MASS,
        q0: Sequence[float] = READY_Q,
        physics_log: Path | None = None,
        physics_log_window_s: float = 0.0,
    ) -> None:
        self.urdf = urdf
        self.physics_dt = physics_dt
        self.dt_ns = round(physics_dt * 1e9)
        if self.dt_ns <= 0 or abs(self.dt_ns - physics_dt * 1e9) > 1e-6:
            raise ValueError(f"--physics-dt {physics_dt} s must be a whole number of ns")
        self.default_payload = payload_mass
        self.physics_log = physics_log
        self.physics_log_window_s = physics_log_window_s
        self._contact = contact_parameters()
        self._build(payload_mass)
        if len(q0) != self.plant.num_positions():
            raise ValueError(f"q0 has {len(q0)} values, the model {self.plant.num_positions()} joints")
        self.q0 = np.array(q0, dtype=float)
        self.step_ns = 1_000_000
        self.substeps = 10
        self._peak = np.zeros(0)
        self._plog = np.zeros((0, 3))
        self._plog_rows = 0

    def _build(self, payload_mass: float) -> None:
        k, tau = self._contact
        self.scene = build_scene(self.urdf, self.physics_dt, payload_mass, k, tau)
        self.plant = self.scene.plant
        self.simulator = Simulator(self.scene.diagram)
        self.context = self.simulator.get_mutable_context()
        self.pc = self.plant.GetMyMutableContextFromRoot(self.context)
        self._scratch = self.plant.CreateDefaultContext()
        self._actuation = self.plant.get_actuation_input_port()
        self._results = self.plant.get_contact_results_output_port()
        n = self.plant.num_velocities()
        self._limits = np.array(
            [self.plant.get_joint_actuator(a).effort_limit() for a in self.plant.GetJointActuatorIndices()]
        )
        self._f_world = np.zeros(3)
        self._f_normal = 0.0
        self._ncontacts = 0
        self._tau_c = np.zeros(n)
        self._payload = payload_mass
        self._n = 0  # plant steps taken since reset

    # -- node.Plant -----------------------------------------------------------------------------------
    @property
    def joints(self) -> int:
        return int(self.plant.num_velocities())

    @property
    def effort_limits(self) -> FloatArray:
        return self._limits

    @property
    def default_damping(self) -> list[float]:
        return DEFAULT_DAMPING[: self.joints] + [3.0] * max(self.joints - len(DEFAULT_DAMPING), 0)

    def configure(self, config: RunConfig) -> None:
        unknown = sorted(set(config.scene) - SCENE_KEYS)
        if unknown:
            raise ConfigError(f"unknown scene key(s) {', '.join(unknown)}; the Drake node knows {sorted(SCENE_KEYS)}")
        mass = config.scene.get("payload_mass", self.default_payload)
        if not isinstance(mass, int | float) or isinstance(mass, bool) or not math.isfinite(mass) or mass < 0:
            raise ConfigError(f"scene.payload_mass must be a number >= 0 kg, got {mass!r}")
        contact = {"contact_omega": CONTACT_OMEGA, "contact_zeta": CONTACT_ZETA}
        for key in contact:
            value = config.scene.get(key, contact[key])
            if (
                not isinstance(value, int | float)
                or isinstance(value, bool)
                or not (math.isfinite(value) and value > 0)
            ):
                raise ConfigError(f"scene.{key} must be a number > 0, got {value!r}")
            contact[key] = float(value)
        if config.step_ns % self.dt_ns != 0:
            raise ConfigError(f"step_ns {config.step_ns} is not a multiple of the physics step {self.dt_ns} ns")
        params = contact_parameters(contact["contact_omega"], contact["contact_zeta"])
        if float(mass) != self._payload or params != self._contact:
            self._contact = params
            self._build(float(mass))
        self.step_ns = config.step_ns
        self.substeps = config.step_ns // self.dt_ns
        self._peak = np.zeros(config.steps)
        if self.physics_log is not None:
            self._plog = np.zeros((config.steps * self.substeps, 3 + self.joints))
        self._plog_rows = 0

    def reset(self) -> tuple[FloatArray, FloatArray]:
        ctx, pc, plant = self.context, self.pc, self.plant
        ctx.SetTime(0.0)
        self.scene.diagram.SetDefaultContext(ctx)
        plant.SetPositions(pc, self.q0)
        plant.SetVelocities(pc, np.zeros(self.joints))
        self._actuation.FixValue(pc, np.zeros(self.joints))
        self.simulator.Initialize()
        self._n = 0
        self._f_world[:] = 0.0
        self._f_normal = 0.0
        self._ncontacts = 0
        self._plog_rows = 0
        return plant.GetPositions(pc), plant.GetVelocities(pc)

    def t_ns(self, k: int) -> int | None:
        return k * self.step_ns

    def observe(self, k: int) -> tuple[list[float], int]:
        plant, pc = self.plant, self.pc
        flags = 1 if self._ncontacts > 0 else 0  # FLAG_CONTACT: every contact is robot–table
        values: list[float] = plant.GetPositions(pc).tolist() + plant.GetVelocities(pc).tolist()
        return values + self._f_world.tolist(), flags

    def step(self, k: int, tau: FloatArray | None, hold: HoldFn) -> None:
        plant, pc, sim = self.plant, self.pc, self.simulator
        if tau is not None:
            self._actuation.FixValue(pc, tau)
        peak = 0.0
        logging = self.physics_log is not None
        dt = self.physics_dt
        for _ in range(self.substeps):
            if tau is None:
                self._actuation.FixValue(pc, hold(plant.GetPositions(pc), plant.GetVelocities(pc)))
            t_before = self._n * dt
            vz = float(plant.EvalBodySpatialVelocityInWorld(pc, self.scene.tool).translational()[2]) if logging else 0.0
            # Half a step past the n-th update's time: the float event times never round the wrong way.
            try:
                sim.AdvanceTo((self._n + 0.5) * dt)
            except RuntimeError as e:  # e.g. SAP's solver failing to converge: the run cannot go on
                raise PhysicsError(f"Drake: {e}") from e
            self._n += 1
            # The sampled ContactResults: those of the step just taken, from its start state (at t_before).
            self._read_contacts(logging)
            peak = max(peak, self._f_normal)
            if logging and self._plog_rows < len(self._plog):
                row = self._plog[self._plog_rows]
                row[:3] = (t_before, vz, self._f_normal)
                row[3:] = self._tau_c
                self._plog_rows += 1
        if k < len(self._peak):
            self._peak[k] = peak
        if not (np.isfinite(plant.GetPositions(pc)).all() and np.isfinite(plant.GetVelocities(pc)).all()):
            raise PhysicsError("non-finite joint state")

    def gravity(self, q: FloatArray) -> FloatArray:
        """g_sim(q): minus Drake's generalized gravity force at q (a scratch context)."""
        self.plant.SetPositions(self._scratch, q)
        g: FloatArray = -self.plant.CalcGravityGeneralizedForces(self._scratch)
        return g

    def write_log(self, path: Path, record: RunRecord) -> None:
        node.write_run_log(path, record, {"fn_peak": self._peak})
        if self.physics_log is not None:
            rows = self._plog[: self._plog_rows]
            if self.physics_log_window_s > 0 and len(rows):
                touching = (rows[:, 2] > 0).astype(np.int64)
                w = max(int(round(self.physics_log_window_s / self.physics_dt)), 1)
                near = np.convolve(touching, np.ones(2 * w + 1, dtype=np.int64), mode="same") > 0
                rows = rows[near]
            head = ["t", "tool_vz", "fn", *(f"tau_c{i}" for i in range(1, self.joints + 1))]
            np.savetxt(self.physics_log, rows, fmt="%.17g", delimiter=",", header=",".join(head), comments="")

    # -- contact ----------------------------------------------------------------------------------------
    def _read_contacts(self, joint_torques: bool) -> None:
        """Total contact force on the robot (world axes), total normal force and (if asked) the contacts' joint
        torques Σ J_cᵀ f_c, from the sampled ContactResults of the last step."""
        plant, pc = self.plant, self.pc
        res = self._results.Eval(pc)
        n = res.num_point_pair_contacts()
        self._ncontacts = n
        fw = self._f_world
        fw[:] = 0.0
        normal = 0.0
        if joint_torques:
            self._tau_c[:] = 0.0
        robot = self.scene.robot_bodies
        for i in range(n):
            info = res.point_pair_contact_info(i)
            f_b = np.asarray(info.contact_force())  # on body B, world axes, at the contact point
            b_robot = int(info.bodyB_index()) in robot
            f = f_b if b_robot else -f_b
            fw += f
            nhat = np.asarray(info.point_pair().nhat_BA_W)
            normal += abs(float(f_b @ nhat))
            if joint_torques:
                body = plant.get_body(info.bodyB_index() if b_robot else info.bodyA_index())
                p_w = np.asarray(info.contact_point())
                p_b = plant.CalcPointsPositions(pc, plant.world_frame(), p_w, body.body_frame())
                jv = plant.CalcJacobianTranslationalVelocity(
                    pc, JacobianWrtVariable.kV, body.body_frame(), p_b, plant.world_frame(), plant.world_frame()
                )
                self._tau_c += jv.T @ f
        self._f_normal = normal

    def contact_force(self) -> FloatArray:
        """The state's contact force on the robot, world axes, N (from the last step's ContactResults)."""
        return self._f_world

    def normal_force(self) -> float:
        return self._f_normal

    @property
    def payload_mass(self) -> float:
        return self._payload

    def period_peaks(self) -> FloatArray:
        return self._peak


def parser() -> argparse.ArgumentParser:
    ap = node.common_parser("Drake simulator node of preimpact-bridge (bridge/PROTOCOL.md)")
    ap.add_argument("--urdf", type=Path, default=DEFAULT_URDF, help=f"robot description (default {DEFAULT_URDF})")
    ap.add_argument("--payload-mass", type=float, default=DEFAULT_PAYLOAD_MASS, help="rotor mass, kg (0: none)")
    ap.add_argument("--physics-dt", type=float, default=1e-4, help="Drake plant time step, s")
    ap.add_argument(
        "--physics-log",
        type=Path,
        default=None,
        help="per plant step: t, tool z velocity, normal force, the contacts' joint torques (Σ J_cᵀ f_c)",
    )
    ap.add_argument(
        "--physics-log-window-ms",
        type=float,
        default=0.0,
        help="keep only the steps within this of a contact (0: all)",
    )
    ap.add_argument(
        "--q0",
        type=lambda s: [float(v) for v in s.split(",")],
        default=list(READY_Q),
        help="initial joint positions, comma-separated (default: the FMU's ready pose)",
    )
    return ap


def build(args: argparse.Namespace) -> DrakePlant:
    if args.payload_mass < 0:
        raise ValueError(f"--payload-mass must be >= 0, got {args.payload_mass}")
    if not (math.isfinite(args.physics_log_window_ms) and args.physics_log_window_ms >= 0):
        raise ValueError(f"--physics-log-window-ms must be >= 0, got {args.physics_log_window_ms}")
    return DrakePlant(
        args.urdf, args.physics_dt, args.payload_mass, args.q0, args.physics_log, args.physics_log_window_ms / 1e3
    )


def run(argv: Sequence[str] | None = None) -> int:
    return node.run_cli(argv, build, parser())


if __name__ == "__main__":
    raise SystemExit(run())
