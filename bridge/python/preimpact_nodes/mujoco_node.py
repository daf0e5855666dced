"""MuJoCo simulator node: the Panda of models/panda.urdf, torque-controlled, holding a rotor over a table.

    python -m preimpact_nodes.mujoco_node --robot panda0 [--payload-mass 0.75] [--physics-dt 1e-4] ...

The scene (built like tests/python/test_fmu_mujoco.py builds it):
- the URDF through MjSpec; one torque motor per joint (gear 1; the URDF efforts bound the joint force and
  the node clips commands to them);
- the rotor, a steel-like cylinder as a body fixed to `panda_hand_tcp`: its axis is the tool z axis and its
  centre of mass is the tool frame's origin, so the FMU's default `payload.com = [0, 0, 0]` (tool frame)
  and `payload.mass` describe it. It is `ROTOR_RADIUS` wide and reaches `ROTOR_OVERHANG` = 12.5 mm beyond
  the tool origin along tool z, 3 mm beyond the fingertips (9.5 mm): the rotor touches the table first,
  and a tool target on the table must be raised by `ROTOR_OVERHANG` (as the FMU test raises it by the
  fingertip overhang);
- a box table, top at z = `TABLE_TOP` under the tool;
- no self-collision: robot geoms collide with the table only (contype/conaffinity), so every contact is a
  robot–table contact and the contact force is the sum over all of them.

Contact model: the table's solref in MuJoCo's direct form (−stiffness, −damping), acceleration-based (so
e and the duration do not depend on the mass), with solimp (0.99, 0.99): a near-linear spring-damper
ẍ = −ω² x − 2 ζ ω ẋ per unit effective mass. ζ = `CONTACT_ZETA` gives restitution e ≈ 0.22 for a contact
that lets go at zero force (../shared/DESIGN.md; tests/python/test_nodes_mujoco.py measures it), and
ω = `CONTACT_OMEGA` makes it last ≥ 5 ms, resolved by the 0.1 ms physics step.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Final

import mujoco
import numpy as np

from . import node
from .node import ConfigError, FloatArray, HoldFn, PhysicsError, RunConfig, RunRecord

ROOT: Final = Path(__file__).resolve().parents[3]  # bridge/python/preimpact_nodes → repository root
DEFAULT_URDF: Final = ROOT / "models" / "panda.urdf"
READY_Q: Final = (0.0, -0.785398, 0.0, -2.356194, 0.0, 1.570796, 0.785398)
DEFAULT_DAMPING: Final = [10.0, 10.0, 10.0, 10.0, 3.0, 3.0, 3.0]
TOOL_BODY: Final = "panda_hand_tcp"
TABLE_TOP: Final = 0.1  # m
TABLE_HALF: Final = (0.3, 0.4, 0.05)  # m; centred at x = 0.5, y = 0 under the ready pose's tool
ROTOR_RADIUS: Final = 0.04  # m
ROTOR_HALF_LENGTH: Final = 0.0125  # m, along tool z, centred on the tool origin
ROTOR_OVERHANG: Final = ROTOR_HALF_LENGTH  # m: the rotor's face beyond the tool origin
CROWN_RADIUS: Final = 0.1  # m: the face's crown (add_rotor)
DEFAULT_PAYLOAD_MASS: Final = 0.75  # kg
CONTACT_ZETA: Final = 0.67  # damping ratio for e ≈ 0.22 with a contact that cannot pull
CONTACT_OMEGA: Final = 400.0  # rad/s: a 5.4 ms contact (4.3 ms at 500), resolved by a 0.1 ms step
CONTACT_SOLIMP: Final = (0.99, 0.99, 0.001, 0.5, 2.0)
# Coulomb friction of the rotor on the table (MuJoCo's default sliding friction, stated): with it the impacts
# stick, so the impulse's normal effective mass is n̂ᵀΩ⁻¹n̂, not eq. 10's 1/(n̂ᵀΩn̂) (src/impact/contact.rs,
# NormalMass); at the experiments' postures sticking needs μ ≥ 0.19–0.26, steel on wood is ~0.3–0.5.
TABLE_FRICTION: Final = 1.0
SCENE_KEYS: Final = frozenset({"payload_mass", "contact_omega", "contact_zeta"})


def contact_solref(omega: float = CONTACT_OMEGA, zeta: float = CONTACT_ZETA) -> tuple[float, float]:
    """Direct-form solref (−k, −b) of ẍ = −ω² x − 2 ζ ω ẋ."""
    return (-(omega**2), -2.0 * zeta * omega)


def add_table(spec: mujoco.MjSpec, solref: tuple[float, float] | None = None) -> mujoco.MjsGeom:
    """The table box with the node's contact model; it collides with every geom of contype 1."""
    return spec.worldbody.add_geom(
        name="table",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=list(TABLE_HALF),
        pos=[0.5, 0.0, TABLE_TOP - TABLE_HALF[2]],
        contype=0,
        conaffinity=1,
        priority=1,  # its solref/solimp win over the robot geoms' defaults
        solref=list(solref if solref is not None else contact_solref()),
        solimp=list(CONTACT_SOLIMP),
        friction=[TABLE_FRICTION, 0.005, 0.0001],  # sliding, torsional, rolling (MuJoCo's defaults for the last two)
    )


def add_rotor(body: mujoco.MjsBody, mass: float) -> mujoco.MjsGeom:
    """The rotor cylinder, centred on `body`'s origin, axis along its z (a collision geom of the robot), and its
    crowned face: a massless sphere of radius `CROWN_RADIUS` touching the face's centre from inside, which
    collides instead of the flat face's rim. A flat face tilted by θ hits with its rim first as soon as
    θ·r exceeds the penetration (~0.1 mm here: θ > 2.5 mrad), and each hit then splits into rim contacts whose
    first spike depends on the tilt (measured: 15–21 N peaks for one 20 N approach repeated); the crown makes
    the contact one point on the tool axis for tilts up to r/R = 0.4 rad, the controller's contact point."""
    rotor = body.add_geom(
        name="rotor",
        type=mujoco.mjtGeom.mjGEOM_CYLINDER,
        size=[ROTOR_RADIUS, ROTOR_HALF_LENGTH, 0.0],
        mass=mass,
        contype=0,
        conaffinity=0,
    )
    body.add_geom(
        name="rotor_face",
        type=mujoco.mjtGeom.mjGEOM_SPHERE,
        size=[CROWN_RADIUS, 0.0, 0.0],
        pos=[0.0, 0.0, ROTOR_OVERHANG - CROWN_RADIUS],
        mass=0.0,
        contype=1,
        conaffinity=0,
    )
    return rotor


@dataclass(frozen=True)
class Drop:
    """A calibration drop's outcome."""

    restitution: float  # v after / v before, of the body's z velocity
    duration_s: float  # time with the body touching the table
    peak_force: float  # N, total normal force
    substeps: int


def calibration_drop(
    mass: float = DEFAULT_PAYLOAD_MASS,
    speed: float = 0.05,
    physics_dt: float = 1e-4,
    solref: tuple[float, float] | None = None,
    gravity: float = 0.0,
) -> Drop:
    """Drops a free rotor (the node's cylinder, its crowned face down) at `speed` onto the node's table and
    measures its restitution and contact duration in the node's contact model (gravity on)."""
    spec = mujoco.MjSpec()
    spec.option.timestep = physics_dt
    spec.option.gravity = [0.0, 0.0, -gravity]
    # Face down, as on the arm (the tool's z points at the table): the crowned face touches first.
    body = spec.worldbody.add_body(
        name="rotor", pos=[0.5, 0.0, TABLE_TOP + ROTOR_HALF_LENGTH + 1e-4], quat=[0.0, 1.0, 0.0, 0.0]
    )
    body.add_freejoint()
    add_rotor(body, mass)
    add_table(spec, solref)
    m = spec.compile()
    d = mujoco.MjData(m)
    d.qvel[2] = -speed
    f6 = np.zeros(6)
    v_before = v_after = math.nan
    touching, t_on, t_off, peak = False, math.nan, math.nan, 0.0
    for n in range(int(0.2 / physics_dt)):
        vz = float(d.qvel[2])
        mujoco.mj_step(m, d)
        fn = 0.0
        for i in range(d.ncon):
            mujoco.mj_contactForce(m, d, i, f6)
            fn += float(f6[0])
        if fn > 0.0 and not touching:
            touching, t_on, v_before = True, n * physics_dt, vz
        elif touching and fn <= 0.0:
            t_off, v_after = n * physics_dt, vz
            break
        peak = max(peak, fn)
    return Drop(-v_after / v_before, t_off - t_on, peak, n)


@dataclass
class Scene:
    model: mujoco.MjModel
    tcp: int  # site id at panda_hand_tcp
    table: int  # geom id
    robot_geoms: frozenset[int]


def build_scene(urdf: Path, physics_dt: float, payload_mass: float, solref: tuple[float, float] | None = None) -> Scene:
    spec = mujoco.MjSpec.from_file(str(urdf))
    spec.compiler.discardvisual = False  # keep the rotor's cylinder (mass, no collision: add_rotor)
    spec.option.timestep = physics_dt
    spec.option.gravity = [0.0, 0.0, -9.81]
    tool = spec.body(TOOL_BODY)
    if tool is None:
        raise ValueError(f"{urdf}: no link {TOOL_BODY!r}")
    tool.add_site(name="tcp")
    if payload_mass > 0:
        rotor = tool.add_body(name="rotor")  # fixed to the hand: no joint (fused into link 7 at compile)
        add_rotor(rotor, payload_mass)
    for geom in spec.geoms:
        if geom.name != "rotor":  # the rotor touches through its crowned face (add_rotor)
            geom.contype, geom.conaffinity = 1, 0  # collide with the table only
    for joint in spec.joints:
        spec.add_actuator(
            name=f"{joint.name}_motor",
            target=joint.name,
            trntype=mujoco.mjtTrn.mjTRN_JOINT,
            gear=[1.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        )
    add_table(spec, solref)
    model = spec.compile()
    if model.opt.cone != mujoco.mjtCone.mjCONE_PYRAMIDAL:
        raise ValueError("the contact force sum assumes pyramidal friction cones")
    if model.nu != model.nv or model.nq != model.nv:
        raise ValueError(f"{urdf}: {model.nu} actuators for {model.nq} joints")
    table = model.geom("table").id
    robot = frozenset(i for i in range(model.ngeom) if model.geom_bodyid[i] != 0)
    return Scene(model, model.site("tcp").id, table, robot)


class MujocoPlant:
    """`node.Plant` over a MuJoCo model; the command τ is held over each period of `step_ns`."""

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
        self._payload = payload_mass
        self._solref = contact_solref()
        self._build(payload_mass)
        if len(q0) != self.model.nq:
            raise ValueError(f"q0 has {len(q0)} values, the model {self.model.nq} joints")
        self.q0 = np.array(q0, dtype=float)
        self.step_ns = 1_000_000
        self.substeps = 10
        self._steps = 0
        self._peak = np.zeros(0)
        self._plog = np.zeros((0, 3))
        self._plog_rows = 0

    def _build(self, payload_mass: float) -> None:
        self.scene = build_scene(self.urdf, self.physics_dt, payload_mass, self._solref)
        self.model = self.scene.model
        self.data = mujoco.MjData(self.model)
        self._scratch = mujoco.MjData(self.model)
        self._limits = self.model.jnt_actfrcrange[:, 1].copy()
        self._f6 = np.zeros(6)
        self._f_world = np.zeros(3)
        self._f_normal = 0.0
        self._touching = False
        self._g = np.zeros(self.model.nv)
        self._vel6 = np.zeros(6)
        self._payload = payload_mass

    # -- node.Plant -----------------------------------------------------------------------------------
    @property
    def joints(self) -> int:
        return int(self.model.nv)

    @property
    def effort_limits(self) -> FloatArray:
        return self._limits

    @property
    def default_damping(self) -> list[float]:
        return DEFAULT_DAMPING[: self.joints] + [3.0] * max(self.joints - len(DEFAULT_DAMPING), 0)

    def configure(self, config: RunConfig) -> None:
        unknown = sorted(set(config.scene) - SCENE_KEYS)
        if unknown:
            raise ConfigError(f"unknown scene key(s) {', '.join(unknown)}; the MuJoCo node knows {sorted(SCENE_KEYS)}")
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
        solref = contact_solref(contact["contact_omega"], contact["contact_zeta"])
        if float(mass) != self._payload or solref != self._solref:
            self._solref = solref
            self._build(float(mass))
        self.step_ns = config.step_ns
        self.substeps = config.step_ns // self.dt_ns
        self._steps = config.steps
        self._peak = np.zeros(config.steps)
        if self.physics_log is not None:
            self._plog = np.zeros((config.steps * self.substeps, 3 + self.joints))
        self._plog_rows = 0

    def reset(self) -> tuple[FloatArray, FloatArray]:
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        d.qpos[:] = self.q0
        d.qvel[:] = 0.0
        mujoco.mj_forward(m, d)
        self._contact_force()
        self._touching = d.ncon > 0
        self._plog_rows = 0
        return d.qpos.copy(), d.qvel.copy()

    def t_ns(self, k: int) -> int | None:
        return k * self.step_ns

    def observe(self, k: int) -> tuple[list[float], int]:
        d = self.data
        flags = 1 if d.ncon > 0 else 0  # FLAG_CONTACT: every contact is robot–table
        return d.qpos.tolist() + d.qvel.tolist() + self._f_world.tolist(), flags

    def step(self, k: int, tau: FloatArray | None, hold: HoldFn) -> None:
        m, d = self.model, self.data
        if tau is not None:
            d.ctrl[:] = tau
        peak = 0.0
        logging = self.physics_log is not None
        for _ in range(self.substeps):
            if tau is None:
                d.ctrl[:] = hold(d.qpos, d.qvel)
            t_before = d.time
            mujoco.mj_step(m, d)
            # mj_step's contacts and forces are those of its forward pass at t_before.
            if d.ncon > 0:
                self._f_normal = self.normal_force()
                peak = max(peak, self._f_normal)
                self._touching = True
            else:
                self._f_normal = 0.0
            if logging:
                mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_SITE, self.scene.tcp, self._vel6, 0)
                if self._plog_rows < len(self._plog):
                    row = self._plog[self._plog_rows]
                    row[:3] = (t_before, self._vel6[5], self._f_normal)
                    row[3:] = d.qfrc_constraint  # Σ J_cᵀ f_c of that forward pass: the contacts' joint torques
                    self._plog_rows += 1
        if d.ncon > 0:
            self._contact_force()  # the state's force: at the end of the period, from mj_contactForce
        elif self._touching:
            self._f_world[:] = 0.0
            self._touching = False
        if k < len(self._peak):
            self._peak[k] = peak
        if not (np.isfinite(d.qpos).all() and np.isfinite(d.qvel).all()):
            raise PhysicsError("non-finite joint state")
        if d.warning[mujoco.mjtWarning.mjWARN_BADQACC].number > 0:
            raise PhysicsError("MuJoCo reported a bad acceleration (simulation unstable)")

    def gravity(self, q: FloatArray) -> FloatArray:
        """g_sim(q): MuJoCo's inverse dynamics at q with zero velocity and acceleration (a scratch state)."""
        m, s = self.model, self._scratch
        s.qpos[:] = q
        s.qvel[:] = 0.0
        mujoco.mj_kinematics(m, s)
        mujoco.mj_comPos(m, s)
        mujoco.mj_rne(m, s, 0, self._g)
        return self._g

    def write_log(self, path: Path, record: RunRecord) -> None:
        node.write_run_log(path, record, {"fn_peak": self._peak})
        if self.physics_log is not None:
            rows = self._plog[: self._plog_rows]
            if self.physics_log_window_s > 0 and len(rows):
                # Only the substeps within the window of a contact (the log of a long run stays small).
                touching = (rows[:, 2] > 0).astype(np.int64)
                w = max(int(round(self.physics_log_window_s / self.physics_dt)), 1)
                near = np.convolve(touching, np.ones(2 * w + 1, dtype=np.int64), mode="same") > 0
                rows = rows[near]
            head = ["t", "tool_vz", "fn", *(f"tau_c{i}" for i in range(1, self.joints + 1))]
            np.savetxt(self.physics_log, rows, fmt="%.17g", delimiter=",", header=",".join(head), comments="")

    # -- contact ----------------------------------------------------------------------------------------
    def normal_force(self) -> float:
        """Total normal force of the contacts of the last physics step, N.

        Σ over contacts of the pyramid-edge forces, which is what mj_contactForce sums per contact for a
        pyramidal cone; contact rows come last in efc. ~1.5 µs instead of ~25 µs for four mj_contactForce
        calls at every substep; test_nodes_mujoco checks that both agree at every substep of an impact."""
        d = self.data
        return float(d.efc_force[d.contact.efc_address[0] : d.nefc].sum()) if d.ncon > 0 else 0.0

    def _contact_force(self) -> float:
        """Total contact force on the robot (world axes) and its total normal force, from mj_contactForce."""
        m, d = self.model, self.data
        fw = self._f_world
        fw[:] = 0.0
        normal = 0.0
        table = self.scene.table
        contacts = d.contact
        for i in range(d.ncon):
            mujoco.mj_contactForce(m, d, i, self._f6)
            # The contact force acts from geom1 on geom2, in the contact frame (rows: normal, tangents).
            sign = 1.0 if contacts.geom1[i] == table else -1.0
            fw += sign * (contacts.frame[i].reshape(3, 3).T @ self._f6[:3])
            normal += float(self._f6[0])
        self._f_normal = normal
        return normal

    @property
    def payload_mass(self) -> float:
        return self._payload

    def period_peaks(self) -> FloatArray:
        return self._peak


def parser() -> argparse.ArgumentParser:
    ap = node.common_parser("MuJoCo simulator node of preimpact-bridge (bridge/PROTOCOL.md)")
    ap.add_argument("--urdf", type=Path, default=DEFAULT_URDF, help=f"robot description (default {DEFAULT_URDF})")
    ap.add_argument("--payload-mass", type=float, default=DEFAULT_PAYLOAD_MASS, help="rotor mass, kg (0: none)")
    ap.add_argument("--physics-dt", type=float, default=1e-4, help="MuJoCo time step, s")
    ap.add_argument(
        "--physics-log",
        type=Path,
        default=None,
        help="per substep: t, tool z velocity, normal force, the contacts' joint torques (qfrc_constraint)",
    )
    ap.add_argument(
        "--physics-log-window-ms",
        type=float,
        default=0.0,
        help="keep only the substeps within this of a contact (0: all)",
    )
    ap.add_argument(
        "--q0",
        type=lambda s: [float(v) for v in s.split(",")],
        default=list(READY_Q),
        help="initial joint positions, comma-separated (default: the FMU's ready pose)",
    )
    return ap


def build(args: argparse.Namespace) -> MujocoPlant:
    if args.payload_mass < 0:
        raise ValueError(f"--payload-mass must be >= 0, got {args.payload_mass}")
    if not (math.isfinite(args.physics_log_window_ms) and args.physics_log_window_ms >= 0):
        raise ValueError(f"--physics-log-window-ms must be >= 0, got {args.physics_log_window_ms}")
    return MujocoPlant(
        args.urdf, args.physics_dt, args.payload_mass, args.q0, args.physics_log, args.physics_log_window_ms / 1e3
    )


def run(argv: Sequence[str] | None = None) -> int:
    return node.run_cli(argv, build, parser())


if __name__ == "__main__":
    raise SystemExit(run())
