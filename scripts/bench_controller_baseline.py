"""Baseline for `cargo bench --bench controller`: the same control step written the way a Python user
would, with Pinocchio for the model terms and ProxQP for the two HQP levels. Prints the per-step
p50/p99 in µs on one line (scripts/bench_controller.sh turns it into a speed ratio).

One step, as `Controller::step` does it (src/control/controller.rs, src/tasks/*.rs), for a robot that
tracks perfectly (q* = q, as in the Rust bench) over random states inside the joint limits:

- FK, the TCP frame Jacobian J (LOCAL_WORLD_ALIGNED, `panda_hand_tcp`), M (crba) and g;
- Walker's measure w = sqrt(det(J⁺ᵀ M Mᵀ J⁺)) in numpy and ∇w by central differences (14 more
  evaluations of J and M: a Python user has no analytic gradient), both divided by the first w;
- level 1, CLIK (eq. 4): J χ = K_p e towards a fixed target pose, K_p = (20, 20, 20, 10, 10, 10);
- level 2, √β (Δt ∇wᵀ χ − w) (eq. 16, β = 0.7, Δt = 1 s), √α (Δt χ + q − q̄)/s (eq. 17, α = 1, s the
  half-ranges) and √1e-6 χ (damping), under A₁χ = A₁χ₁*;
- both under the q̇ bounds of src/tasks/limits.rs (½ v_max, 0.05 s position horizon, 0.01 rad margin)
  and the Cartesian rows −(1.7, 2.5) ≤ J χ ≤ (1.7, 2.5);
- τ = K_d (q̇* − q̇) + K_p (q* − q) + g with the `precise` gains and q* ← q* + Δt q̇*, saturated and
  rate limited (1000 N·m/s).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import numpy.typing as npt
import pinocchio as pin
import proxsuite

ROOT = Path(__file__).resolve().parent.parent
TCP = "panda_hand_tcp"
Array = npt.NDArray[np.float64]

DT = 0.001
CLIK_GAINS = np.array([20.0, 20.0, 20.0, 10.0, 10.0, 10.0])
BETA, ALPHA, HORIZON, DAMPING = 0.7, 1.0, 1.0, 1e-6
VELOCITY_SCALE, POSITION_HORIZON, POSITION_MARGIN = 0.5, 0.05, 0.01
CARTESIAN = np.array([1.7, 1.7, 1.7, 2.5, 2.5, 2.5])
KP = np.array([600.0, 600.0, 600.0, 600.0, 250.0, 150.0, 50.0])
KD = np.array([50.0, 50.0, 50.0, 50.0, 30.0, 25.0, 15.0])
RATE_LIMIT = 1000.0
FD_STEP = 1e-6
QP_EPS = 1e-9  # the dense HQP's feasibility tolerance
READY = np.array([0.0, -0.2, 0.0, -2.2, 0.0, 2.0, 0.785])
WARMUP, STEPS, N_STATES = 300, 3000, 64


class Baseline:
    """The controller's state and buffers: model, data, the two QPs, w's normaliser, the last τ."""

    def __init__(self) -> None:
        self.model = pin.buildModelFromUrdf(str(ROOT / "models" / "panda.urdf"))
        self.data = self.model.createData()
        self.fid = self.model.getFrameId(TCP)
        lo, hi = self.model.lowerPositionLimit, self.model.upperPositionLimit
        self.q_lo, self.q_hi = lo, hi
        self.mid, self.half = 0.5 * (lo + hi), 0.5 * (hi - lo)
        self.vmax = VELOCITY_SCALE * self.model.velocityLimit
        self.effort = self.model.effortLimit
        n = self.model.nv
        self.n = n
        self.qp1 = self.make_qp(0)
        self.qp2 = self.make_qp(6)
        self.w_ref = 0.0
        self.tau = np.zeros(n)
        pin.framesForwardKinematics(self.model, self.data, READY)
        ready = self.data.oMf[self.fid]
        # A fixed target 5 cm from the ready pose, turned 0.1 rad about x.
        self.target_p = ready.translation + np.array([0.05, 0.0, -0.05])
        self.target_r = pin.exp3(np.array([0.1, 0.0, 0.0])) @ ready.rotation
        # Level 2's eq. 17 and damping rows do not depend on q: write them once.
        self.a2 = np.zeros((1 + 2 * n, n))
        self.b2 = np.zeros(1 + 2 * n)
        self.a2[1 : 1 + n] = np.sqrt(ALPHA) * HORIZON * np.diag(1.0 / self.half)
        self.a2[1 + n :] = np.sqrt(DAMPING) * np.eye(n)

    def make_qp(self, n_eq: int) -> proxsuite.proxqp.dense.QP:
        qp = proxsuite.proxqp.dense.QP(self.model.nv, n_eq, 6, True)
        qp.settings.eps_abs = QP_EPS
        qp.settings.eps_rel = 0.0
        # Level 2's feasible set is a single point when level 1 saturates bounds (see
        # tests/python/test_step_oracle.py): accept the closest feasible point then.
        qp.settings.primal_infeasibility_solving = True
        return qp

    def jacobian_and_mass(self, q: Array) -> tuple[Array, Array]:
        j = pin.computeFrameJacobian(self.model, self.data, q, self.fid, pin.LOCAL_WORLD_ALIGNED)
        m = pin.crba(self.model, self.data, q)
        return j, np.triu(m) + np.triu(m, 1).T

    @staticmethod
    def measure(j: Array, m: Array) -> float:
        """w = sqrt(det(J⁺ᵀ M Mᵀ J⁺)), J⁺ = Jᵀ(J Jᵀ)⁻¹; 0 where J loses rank."""
        x = np.linalg.solve(j @ j.T, j)  # J⁺ᵀ
        b = x @ m
        det = float(np.linalg.det(b @ b.T))
        return float(np.sqrt(det)) if det > 0.0 else 0.0

    def measure_and_gradient(self, q: Array, j: Array, m: Array) -> tuple[float, Array]:
        w = self.measure(j, m)
        grad = np.empty(self.n)
        for k in range(self.n):
            dq = np.zeros(self.n)
            dq[k] = FD_STEP
            wp = self.measure(*self.jacobian_and_mass(q + dq))
            wm = self.measure(*self.jacobian_and_mass(q - dq))
            grad[k] = (wp - wm) / (2.0 * FD_STEP)
        return w, grad

    def velocity_bounds(self, q: Array) -> tuple[Array, Array]:
        lo = np.clip((self.q_lo + POSITION_MARGIN - q) / POSITION_HORIZON, -self.vmax, self.vmax)
        hi = np.clip((self.q_hi - POSITION_MARGIN - q) / POSITION_HORIZON, -self.vmax, self.vmax)
        crossed = lo > hi
        mean = 0.5 * (lo + hi)
        return np.where(crossed, mean, lo), np.where(crossed, mean, hi)

    def step(self, q: Array, dq: Array) -> Array:
        model, data = self.model, self.data
        q_star = q.copy()  # perfect tracking
        g = pin.computeGeneralizedGravity(model, data, q).copy()
        pin.framesForwardKinematics(model, data, q_star)
        pose = data.oMf[self.fid].copy()  # a view otherwise: the ∇w evaluations below move it
        j, m = self.jacobian_and_mass(q_star)
        w, grad = self.measure_and_gradient(q_star, j, m)
        if self.w_ref == 0.0 and w > 0.0:
            self.w_ref = w
        scale = 1.0 / self.w_ref if self.w_ref > 0.0 else 1.0

        # Level 1, eq. 4: J χ = ẋ_d + K_p e with ẋ_d = 0 and e = (p_d − p, log(R_d Rᵀ)).
        error = np.concatenate([self.target_p - pose.translation, pin.log3(self.target_r @ pose.rotation.T)])
        b1 = CLIK_GAINS * error
        lower, upper = self.velocity_bounds(q_star)
        self.qp1.init(j.T @ j, -j.T @ b1, None, None, j, -CARTESIAN, CARTESIAN, lower, upper)
        self.qp1.solve()
        chi1 = self.qp1.results.x

        # Level 2: β · eq. 16 + α · eq. 17 + damping, under A₁ χ = A₁ χ₁*.
        n, a2, b2 = self.n, self.a2, self.b2
        a2[0] = np.sqrt(BETA) * HORIZON * scale * grad
        b2[0] = np.sqrt(BETA) * scale * w
        b2[1 : 1 + n] = -np.sqrt(ALPHA) * (q_star - self.mid) / self.half
        self.qp2.init(a2.T @ a2, -a2.T @ b2, j, j @ chi1, j, -CARTESIAN, CARTESIAN, lower, upper)
        self.qp2.solve()
        chi = np.array(self.qp2.results.x)

        # Eq. 5, then saturation and the rate limit.
        q_star = q_star + DT * chi
        tau = KD * (chi - dq) + KP * (q_star - q) + g
        step = RATE_LIMIT * DT
        tau = np.clip(np.clip(tau, self.tau - step, self.tau + step), -self.effort, self.effort)
        self.tau = tau
        return tau


def main() -> None:
    ctl = Baseline()
    rng = np.random.default_rng(0)
    model = ctl.model
    qs = [rng.uniform(model.lowerPositionLimit, model.upperPositionLimit) for _ in range(N_STATES)]
    dqs = [rng.uniform(-ctl.vmax, ctl.vmax) for _ in range(N_STATES)]
    ctl.tau = pin.computeGeneralizedGravity(model, ctl.data, qs[0]).copy()
    for k in range(WARMUP):
        ctl.step(qs[k % N_STATES], dqs[k % N_STATES])
    times = np.empty(STEPS)
    for s in range(STEPS):
        q, dq = qs[s % N_STATES], dqs[s % N_STATES]
        t0 = time.perf_counter_ns()
        tau = ctl.step(q, dq)
        times[s] = (time.perf_counter_ns() - t0) * 1e-3
        if not np.all(np.isfinite(tau)):
            raise SystemExit(f"non-finite τ at step {s}")
    p50, p99 = np.percentile(times, [50, 99])
    print(f"python baseline (pinocchio+proxsuite) step  p50 {p50:.1f} µs  p99 {p99:.1f} µs")


if __name__ == "__main__":
    main()
