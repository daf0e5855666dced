"""Baseline for `cargo bench --bench model`: the same set (FK, TCP frame Jacobian, M, g) computed by
Pinocchio through its Python bindings, on the same URDF. Prints per-call p50/p99 in ns."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pinocchio as pin

ROOT = Path(__file__).resolve().parent.parent
SAMPLES = 20_000


def main() -> None:
    model = pin.buildModelFromUrdf(str(ROOT / "models" / "panda.urdf"))
    data = model.createData()
    fid = model.getFrameId("panda_hand_tcp")
    rng = np.random.default_rng(0)
    qs = [rng.uniform(model.lowerPositionLimit, model.upperPositionLimit) for _ in range(64)]

    def step(q: np.ndarray) -> None:
        pin.computeJointJacobians(model, data, q)  # includes forward kinematics
        pin.updateFramePlacement(model, data, fid)
        pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED)
        pin.crba(model, data, q)
        pin.computeGeneralizedGravity(model, data, q)

    for k in range(2000):
        step(qs[k % 64])
    times = np.empty(SAMPLES)
    for s in range(SAMPLES):
        q = qs[s % 64]
        t0 = time.perf_counter_ns()
        step(q)
        times[s] = time.perf_counter_ns() - t0
    p50, p99 = np.percentile(times, [50, 99])
    print(f"{'pinocchio (python) fk+J+M+g':<28} p50 {p50:>8.1f} ns   p99 {p99:>8.1f} ns   min {times.min():>8.1f} ns")


if __name__ == "__main__":
    main()
