"""`preimpact step` against an independent re-solve of its HQP cascade with ProxQP.

For each state the CLI prints the data that define each level (A, b, linear term, the equalities
carried from the levels above), the box on χ = q̇ and the two-sided general rows. ProxQP (dense,
box constraints, eps_abs 1e-12) re-solves the cascade from that data alone:

- level 1, `min ½‖A₁χ − b₁‖² + ℓ₁ᵀχ` within the box and the general rows: our q̇* must be feasible and
  reach the same objective, and ProxQP's A₁χ̂₁ (unique at a least-squares optimum) must equal the
  carried right-hand side of level 2, whose matrix must be A₁;
- level 2 under the carried equalities: its mid-range and damping rows make the optimum unique, so
  our q̇* must be ProxQP's χ.

Objectives are compared with ProxQP's solution polished on the face it ends on (see `polish`).

τ must be finite, within the Panda's effort limits, and equal to eq. 5 on Pinocchio's g(q) after the
first-step torque limiter (saturation, and the rate limit around the initial command sat(g(q))).

Coverage: a fresh controller's first step has q* = q and a planner holding the measured pose
(b₁ = 0), so level 1 is only non-trivial where the box excludes χ = 0 (the states at or beyond a
joint limit). The chained states therefore take a first step with an impact request and the
pre-configuration on, save the controller state (`--save-state`), and re-solve the step 0.8 s
later from that state (`--state`): the planner is then moving the tool (b₁ ≠ 0) and the eq. 16 row
is active (β = 0.7), and `test_chained_states_exercise_clik_and_eq_16` checks that they do.
"""

from __future__ import annotations

import functools
import json
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin
import proxsuite
import pytest
import scipy.linalg

from conftest import cli_json
from test_model_oracle import TCP, URDF, Array, csv, random_states

N_INSIDE = 300
N_EDGE = 100
N_FRESH = N_INSIDE + N_EDGE
N_CHAINED = 100
N_STATES = N_FRESH + N_CHAINED
EFFORT = np.array([87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0])
# Eq. 5 with the scenario defaults: `precise` gains, 1 kHz, 1000 N·m/s rate limit.
KP = np.array([600.0, 600.0, 600.0, 600.0, 250.0, 150.0, 50.0])
KD = np.array([50.0, 50.0, 50.0, 50.0, 30.0, 25.0, 15.0])
DT = 0.001
RATE_STEP = 1000.0 * DT

PROX = proxsuite.proxqp
PROX_EPS = 1e-12
OBJ_RTOL = 1e-8
OBJ_ATOL = 1e-10  # ProxQP's KKT tolerance times |χ| ~ 1: below this objectives are equal
FEAS_TOL = 1e-9
ACTIVE_TOL = 1e-6  # a constraint ProxQP holds active lies on its face within this
CARRIED_TOL = 1e-6
CHI_TOL = 1e-6
TAU_TOL = 1e-9

SCENARIOS: dict[str, dict[str, Any]] = {
    "default": {},
    "preconfiguration": {"preconfiguration": {"active": True, "activate_at": 0.0}},
    "payload": {"payload": {"mass": 1.5, "com": [0.0, 0.0, 0.05]}},
    "paper": {"preconfiguration": {"formulation": "paper"}},
}
# Level 2's rows per formulation (`preconfiguration.formulation`): eq. 16's one row, eq. 17, damping;
# or eq. 16's row left zero, the Newton step's velocity request (src/tasks/newton_step.rs), damping.
LEVEL_2_TASKS = {
    "paper": [["impact_measure", [0, 1]], ["joint_midrange", [1, 8]], ["damping", [8, 15]]],
    "newton": [["unused", [0, 1]], ["newton_step", [1, 8]], ["damping", [8, 15]]],
}
TARGETS = (
    None,
    {"preconfigure": True},
    {"impact_request": 1, "impact_position": [0.5, 0.0, 0.1], "impact_force": 20.0},
)


@functools.cache
def states() -> list[tuple[Array, Array, float]]:
    """q uniform inside the limits, then q with 1–3 joints at, just inside (within the bound's
    margin) or outside their limits; dq within the velocity limits; a step time t."""
    model = pin.buildModelFromUrdf(str(URDF))
    lo, hi = model.lowerPositionLimit, model.upperPositionLimit
    rng = np.random.default_rng(8086)
    base = random_states(4242, N_STATES)
    out: list[tuple[Array, Array, float]] = []
    for k, (q, dq, _) in enumerate(base):
        q = q.copy()
        if N_INSIDE <= k < N_FRESH:
            for j in rng.choice(model.nq, size=int(rng.integers(1, 4)), replace=False):
                limit = hi[j] if rng.random() < 0.5 else lo[j]
                inward = -1.0 if limit == hi[j] else 1.0
                kind = k % 3
                offset = 0.0 if kind == 0 else rng.uniform(0.0, 0.01) if kind == 1 else -rng.uniform(0.0, 0.2)
                q[j] = limit + inward * offset
        out.append((q, dq, float(rng.uniform(0.0, 5.0))))
    return out


@pytest.fixture(scope="session")
def scenario_files(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    folder = tmp_path_factory.mktemp("step_scenarios")
    files = {}
    for name, body in SCENARIOS.items():
        files[name] = folder / f"{name}.json"
        files[name].write_text(json.dumps(body))
    return files


def scenario_of(k: int) -> str:
    return list(SCENARIOS)[k % len(SCENARIOS)]


CHAIN_TARGETS = {"impact_request": 1, "impact_position": [0.5, 0.0, 0.1], "preconfigure": True}
CHAIN_DELAY = 0.8


@functools.cache
def step(k: int, scenario: Path) -> dict[str, Any]:
    """The step of state k; for chained states, the second of two steps (see the module doc),
    with the first step's saved state under key `previous_state`."""
    q, dq, t = states()[k]
    args = ["step", "--scenario", str(scenario), "--q", csv(q), "--dq", csv(dq)]
    if k < N_FRESH:
        targets = TARGETS[(k // len(SCENARIOS)) % len(TARGETS)]
        extra = ["--targets", json.dumps(targets)] if targets is not None else []
        return cli_json(*args, "--t", repr(t), *extra)
    saved = scenario.parent / f"state_{k}.json"
    cli_json(*args, "--t", repr(t), "--targets", json.dumps(CHAIN_TARGETS), "--save-state", str(saved))
    previous = json.loads(saved.read_text())
    out = cli_json(*args, "--t", repr(t + CHAIN_DELAY), "--targets", json.dumps(CHAIN_TARGETS), "--state", str(saved))
    out["previous_state"] = previous
    return out


def arr(x: object) -> Array:
    return np.asarray(x, dtype=float)


def objective(level: dict[str, Any], chi: Array) -> float:
    a, b, lin = arr(level["A"]), arr(level["b"]), arr(level["linear"])
    r = a @ chi - b
    return float(0.5 * r @ r + lin @ chi)


def constraints(out: dict[str, Any]) -> tuple[Array, Array, Array, Array, Array]:
    g = out["general"]
    return (
        arr(out["bounds"]["lower"]),
        arr(out["bounds"]["upper"]),
        arr(g["C"]).reshape(-1, 7),
        arr(g["lower"]),
        arr(g["upper"]),
    )


def proxqp_level(out: dict[str, Any], k: int) -> tuple[Array, Array]:
    """Solves level k (0-based) of the printed problem with ProxQP; returns its χ, and χ polished
    on the face it ends on (see `polish`); both are checked to be feasible."""
    level = out["levels"][k]
    a, b, lin = arr(level["A"]), arr(level["b"]), arr(level["linear"])
    lower, upper, c, c_lo, c_up = constraints(out)
    n = a.shape[1]
    e = arr(level["carried_A"]).reshape(-1, n)
    f = arr(level["carried_b"])
    ok = (PROX.QPSolverOutput.PROXQP_SOLVED, PROX.QPSolverOutput.PROXQP_SOLVED_CLOSEST_PRIMAL_FEASIBLE)
    # ProxQP's ADMM-like iterations can stall short of 1e-12 on the nearly degenerate 1-D faces of
    # level 2; a looser tolerance is then enough, because what is compared is the solution
    # polished exactly on the face ProxQP identifies (and its raw χ at CHI_TOL).
    for eps in (PROX_EPS, 1e-10, 1e-9):
        qp = PROX.dense.QP(n, e.shape[0], c.shape[0], True)
        qp.settings.eps_abs = eps
        qp.settings.eps_rel = 0.0
        qp.settings.max_iter = 100_000
        # When level 1 pins χ with active bounds, level 2's feasible set is a single point: ProxQP's
        # infeasibility test then fires although the problem is feasible. Let it return the closest
        # feasible point instead, and check below that this point is feasible.
        qp.settings.primal_infeasibility_solving = True
        qp.init(a.T @ a, lin - a.T @ b, e if e.size else None, f if f.size else None, c, c_lo, c_up, lower, upper)
        qp.solve()
        status = qp.results.info.status
        if status in ok:
            break
    assert status in ok, f"ProxQP level {k + 1}: {status}"
    x = np.array(qp.results.x)
    polished = polish(level, out, x, np.array(qp.results.z))
    for what, chi in (("ProxQP", x), ("polished ProxQP", polished)):
        viol = violation(out, chi, level)
        assert viol <= FEAS_TOL, f"{what} level {k + 1} is infeasible by {viol:.3e}"
    return x, polished


def polish(level: dict[str, Any], out: dict[str, Any], x: Array, z: Array) -> Array:
    """The exact minimiser of the level on the face ProxQP ends on. ProxQP's nonzero multipliers z
    (general rows first, then the box) name the active constraints; with the carried equalities
    they hold with equality and the level is a least-squares problem in their null space. ProxQP
    stops at KKT residuals of ~1e-12, but where a bound is nearly parallel to the line the carried
    equalities leave, a violation that small moves χ along the line and buys more objective than
    1e-8 relative; on the face the objective is exact, with ProxQP still choosing the face."""
    a, b, lin = arr(level["A"]), arr(level["b"]), arr(level["linear"])
    lower, upper, c, c_lo, c_up = constraints(out)
    n = a.shape[1]
    rows = np.vstack([c, np.eye(n)])
    lo, up = np.r_[c_lo, lower], np.r_[c_up, upper]
    norms = np.maximum(np.linalg.norm(rows, axis=1), 1e-300)
    eq_rows, eq_rhs = [arr(level["carried_A"]).reshape(-1, n)], [arr(level["carried_b"])]
    for i in np.flatnonzero(z):
        to_lo, to_up = (rows[i] @ x - lo[i]) / norms[i], (up[i] - rows[i] @ x) / norms[i]
        if min(to_lo, to_up) <= ACTIVE_TOL:
            eq_rows.append(rows[i : i + 1])
            eq_rhs.append(np.array([up[i] if to_up <= to_lo else lo[i]]))
    g, h = np.vstack(eq_rows), np.concatenate(eq_rhs)
    # The face's point nearest ProxQP's, then its minimiser nearest that point (level 1 leaves the
    # null space of A₁ free: the smallest move keeps the inactive constraints inactive).
    x0 = x + np.linalg.lstsq(g, h - g @ x, rcond=None)[0]
    basis = scipy.linalg.null_space(g)
    if basis.shape[1] == 0:
        return x0
    grad = a.T @ (a @ x0 - b) + lin
    hz = basis.T @ a.T @ a @ basis
    step = np.linalg.lstsq(hz, -basis.T @ grad, rcond=None)[0]
    out_x: Array = x0 + basis @ step
    return out_x


def violation(out: dict[str, Any], chi: Array, level: dict[str, Any] | None = None) -> float:
    """Largest violation of the box, of the general rows (per unit row norm) and, given a level,
    of its carried equalities."""
    lower, upper, c, c_lo, c_up = constraints(out)
    cx = c @ chi
    scale = np.maximum(1.0, np.linalg.norm(c, axis=1))
    parts = [0.0, float(np.max(lower - chi)), float(np.max(chi - upper))]
    parts += [float(np.max((c_lo - cx) / scale)), float(np.max((cx - c_up) / scale))]
    if level is not None and len(level["carried_b"]):
        e = arr(level["carried_A"]).reshape(-1, chi.size)
        parts.append(float(np.max(np.abs(e @ chi - arr(level["carried_b"])))))
    return max(parts)


def check_objective(name: str, ours: float, ref: float) -> None:
    err = abs(ours - ref)
    tol = OBJ_RTOL * abs(ref) + OBJ_ATOL
    assert err <= tol, f"{name}: ours {ours:.15e} vs ProxQP {ref:.15e} (error {err:.3e} > {tol:.3e})"


@pytest.mark.parametrize("k", range(N_STATES))
def test_level_1_matches_proxqp(k: int, scenario_files: dict[str, Path]) -> None:
    out = step(k, scenario_files[scenario_of(k)])
    l1, l2 = out["levels"]
    assert [lv["status"] for lv in out["levels"]] == ["Optimal", "Optimal"]
    assert arr(l1["carried_A"]).size == 0 and arr(l1["carried_b"]).size == 0
    assert [t["rows"] for t in l1["tasks"]] == [[0, 6]]
    chi = arr(out["qdot_star"])
    viol = violation(out, chi)
    assert viol <= FEAS_TOL, f"q̇* is infeasible by {viol:.3e}"
    chi1, polished = proxqp_level(out, 0)
    check_objective("level-1 objective", objective(l1, chi), objective(l1, polished))
    a1 = arr(l1["A"])
    assert np.array_equal(arr(l2["carried_A"]), a1), "level 2's carried_A is not A₁"
    err = float(np.max(np.abs(a1 @ chi1 - arr(l2["carried_b"]))))
    assert err <= CARRIED_TOL, f"ProxQP's A₁χ̂₁ vs carried_b: {err:.3e}"


@pytest.mark.parametrize("k", range(N_STATES))
def test_level_2_matches_proxqp(k: int, scenario_files: dict[str, Path]) -> None:
    out = step(k, scenario_files[scenario_of(k)])
    l2 = out["levels"][1]
    assert [[t["name"], t["rows"]] for t in l2["tasks"]] == LEVEL_2_TASKS[out["formulation"]]
    assert out["formulation"] == ("paper" if scenario_of(k) == "paper" else "newton")
    chi = arr(out["qdot_star"])
    viol = violation(out, chi, l2)
    assert viol <= FEAS_TOL, f"q̇* is infeasible at level 2 by {viol:.3e}"
    chi2, polished = proxqp_level(out, 1)
    for what, ref in (("ProxQP", chi2), ("polished ProxQP", polished)):
        err = float(np.max(np.abs(chi - ref)))
        assert err <= CHI_TOL, f"q̇* {chi} vs {what} {ref}: {err:.3e}"
    check_objective("level-2 objective", objective(l2, chi), objective(l2, polished))


@functools.cache
def gravity_model(payload: bool) -> tuple[pin.Model, pin.Data]:
    model = pin.buildModelFromUrdf(str(URDF))
    if payload:
        frame = model.frames[model.getFrameId(TCP)]
        inertia = pin.Inertia(1.5, np.array([0.0, 0.0, 0.05]), np.zeros((3, 3)))
        model.inertias[frame.parentJoint] += frame.placement.act(inertia)
    return model, model.createData()


@pytest.mark.parametrize("k", range(N_STATES))
def test_tau_is_eq_5_within_the_limits(k: int, scenario_files: dict[str, Path]) -> None:
    name = scenario_of(k)
    out = step(k, scenario_files[name])
    tau = arr(out["tau"])
    assert tau.shape == (7,) and np.all(np.isfinite(tau))
    assert np.all(np.abs(tau) <= EFFORT), f"τ {tau} outside the effort limits"
    q, dq, _ = states()[k]
    model, data = gravity_model(name == "payload")
    g = pin.computeGeneralizedGravity(model, data, q)
    chi = arr(out["qdot_star"])
    if "previous_state" in out:
        # From a restored state: q* continues from the saved one, the rate limit from its τ.
        q_star = arr(out["previous_state"]["q_star"]) + DT * chi
        anchor = arr(out["previous_state"]["tau"])
    else:
        q_star = q + DT * chi
        anchor = np.clip(g, -EFFORT, EFFORT)
    np.testing.assert_allclose(arr(out["q_star"]), q_star, rtol=0, atol=1e-12)
    want = np.clip(
        np.clip(KD * (chi - dq) + KP * (q_star - q) + g, anchor - RATE_STEP, anchor + RATE_STEP), -EFFORT, EFFORT
    )
    err = float(np.max(np.abs(tau - want)))
    assert err <= TAU_TOL, f"τ {tau} vs eq. 5 {want}: {err:.3e}"


def test_chained_states_exercise_clik_and_eq_16(scenario_files: dict[str, Path]) -> None:
    """The chained states are what makes the re-solve cover CLIK tracking, eq. 16 (the paper's
    formulation) and the Newton step's request (the default)."""
    moving = active = paper = 0
    for k in range(N_FRESH, N_STATES):
        out = step(k, scenario_files[scenario_of(k)])
        l1, l2 = out["levels"]
        moving += float(np.linalg.norm(arr(l1["b"]))) > 1e-6
        if out["formulation"] == "paper":
            paper += 1
            active += out["diagnostics"]["beta"] > 0.0 and float(np.linalg.norm(arr(l2["A"])[0])) > 0.0
        else:
            active += out["diagnostics"]["beta"] > 0.0 and float(np.linalg.norm(arr(l2["b"])[1:8])) > 0.0
    assert moving >= 0.9 * N_CHAINED, f"only {moving} of {N_CHAINED} chained steps have b₁ ≠ 0"
    assert paper > 0, "no chained step runs the paper's formulation"
    assert active == N_CHAINED, f"only {active} of {N_CHAINED} chained steps have an active level-2 request"
