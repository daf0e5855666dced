"""One bridge, many robots, through a zenoh router (run by scripts/bench_scale.sh, which builds what it needs).

For each robot count (default 1, 2, 4, 8), one `preimpact-bridge run` serves that many robots, each against its
own MuJoCo node (1 kHz control, 0.1 ms physics, pacing afap), all of them zenoh clients of one
`preimpact_nodes.router` on 127.0.0.1 (bridge/README.md, "Deployments"); `--direct` adds the same counts
without the router (the bridge listens, peer mode) as the baseline. Prints, per count:

- per-robot round trip (state published → command received, measured by each node): the median over robots of
  their p50 and the worst robot's p99;
- aggregate steps per second: all robots' steps over the longest node's run time;
- where one period goes, mean over robots (µs per step, from the nodes' `step_cost_us`): MuJoCo's physics,
  waiting for the command (the bridge's service, the FMU step included, plus four zenoh hops), the node's own
  work; and the bridge's service time p50 (state received → command published) from its statistics;
- CPU: the seconds of CPU all processes of the run used (start-up included), over its wall time: how many
  cores were busy on average (the run prints `os.cpu_count()`).

Figures swing with machine load; only ratios within one run mean much.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from preimpact_nodes import deploy, launch

ROOT = Path(__file__).resolve().parents[1]
FMU = ROOT / "target" / "fmu" / "PreImpact.fmu"


def children_cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def run_file(tmp: Path, robots: int, steps: int) -> Path:
    run = {
        "fmu": str(FMU),
        "step_ns": 1_000_000,
        "steps": steps,
        "robots": [{"id": f"robot{i}", "parameters": {"payload.mass": 0.75}} for i in range(robots)],
    }
    path = tmp / f"run-{robots}.json"
    path.write_text(json.dumps(run, indent=1))
    return path


def measure(robots: int, steps: int, bridge: Path, routed: bool, tmp: Path) -> dict[str, Any]:
    out = tmp / f"{'router' if routed else 'direct'}-{robots}"
    run = run_file(tmp, robots, steps)
    cpu0, t0 = children_cpu_s(), time.monotonic()
    timeout = 60.0 + steps * robots * 0.01
    if routed:
        result = deploy.run(deploy.local(), run, "mujoco_node", out, bridge=bridge, timeout_s=timeout)
    else:
        result = launch.run_loop(run, "mujoco_node", out, bridge=bridge, timeout_s=timeout)
    wall, cpu = time.monotonic() - t0, children_cpu_s() - cpu0
    if not result.ok or len(result.node_stats) != robots:
        raise RuntimeError(f"{robots} robots ({'router' if routed else 'direct'}): {launch.summary(result)}")
    sims = list(result.node_stats.values())
    run_s = [s["steps"] * 1e-3 / s["real_time_factor"] for s in sims]
    cost = {key: statistics.fmean(s["step_cost_us"][key] for s in sims) for key in ("physics", "wait", "node")}
    service = [r["service_us"]["p50"] for r in result.bridge_stats["robots"]]
    return {
        "robots": robots,
        "routed": routed,
        "steps": steps,
        "rtt_p50_us": statistics.median(s["rtt_us"]["p50"] for s in sims),
        "rtt_p99_us": max(s["rtt_us"]["p99"] for s in sims),
        "steps_per_s": sum(s["steps"] for s in sims) / max(run_s),
        "cost_us": cost,
        "bridge_service_p50_us": statistics.median(service),
        "cores_busy": cpu / wall,
        "wall_s": wall,
        "missed": sum(s["missed"] for s in sims),
    }


def table(rows: list[dict[str, Any]]) -> str:
    head = (
        "| path | robots | round trip p50 / p99 [µs] | aggregate steps/s | physics / wait / node [µs per step] "
        "| bridge service p50 [µs] | CPU s / wall s | missed |\n|---|---|---|---|---|---|---|---|"
    )
    lines = [head]
    for r in rows:
        c = r["cost_us"]
        lines.append(
            f"| {'router' if r['routed'] else 'direct'} | {r['robots']} "
            f"| {r['rtt_p50_us']:.0f} / {r['rtt_p99_us']:.0f} "
            f"| {r['steps_per_s']:.0f} | {c['physics']:.0f} / {c['wait']:.0f} / {c['node']:.0f} "
            f"| {r['bridge_service_p50_us']:.0f} | {r['cores_busy']:.2f} | {r['missed']} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--robots", default="1,2,4,8", help="comma-separated robot counts")
    ap.add_argument("--steps", type=int, default=3000, help="steps per robot per run")
    ap.add_argument("--direct", action="store_true", help="also without the router (the bridge listens)")
    ap.add_argument("--bridge", type=Path, default=ROOT / "target" / "release" / "preimpact-bridge")
    ap.add_argument("--json", type=Path, default=None, help="write the rows here too")
    a = ap.parse_args(argv)
    try:
        counts = [int(x) for x in a.robots.split(",")]
    except ValueError:
        ap.error(f"--robots {a.robots!r}: expected comma-separated integers")
    if not counts or min(counts) < 1 or a.steps < 100:
        ap.error("--robots must be ≥ 1 each and --steps ≥ 100")
    for path in (a.bridge, FMU):
        if not path.is_file():
            print(f"error: {path} is missing (bash scripts/bench_scale.sh builds it)", file=sys.stderr)
            return 1
    rows: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory(prefix="bench-scale-") as tmp:
        for routed in (True, False) if a.direct else (True,):
            for n in counts:
                rows.append(measure(n, a.steps, a.bridge, routed, Path(tmp)))
                print(table(rows[-1:]).splitlines()[-1], flush=True)
    print(f"\n{os.cpu_count()} cores; {a.steps} steps per robot; bridge {a.bridge}\n")
    print(table(rows))
    if a.json:
        a.json.write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
