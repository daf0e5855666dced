"""Benchmarks of the lock-step bridge (run by scripts/bench_bridge.sh, which builds what it needs).

Prints, all measured in this one run (figures swing ×2–3 with machine load between runs, so only ratios
within a run mean much):

1. the per-message codec cost in Python: the fixed binary layout of bridge/PROTOCOL.md (`struct`) against
   JSON of the same fields;
2. for each zenoh configuration variant: the plain zenoh ping-pong Python → Rust → Python of the same
   payload sizes (176-byte state, 96-byte command; `bridge/examples/pong.rs`) and the lock-step round trip
   the MuJoCo node measures through `preimpact-bridge run` with PreImpact.fmu (state published → command
   received), p50/p99/max; the bridge's added cost is their ratio. Variants are interleaved `--repeat` times;
3. the closed loop MuJoCo (1 kHz control, 0.1 ms physics) through the bridge: its real-time factor.
"""

from __future__ import annotations

import argparse
import json
import os
import queue
import signal
import socket
import struct
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import zenoh

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "bridge" / "config" / "zenoh-loopback.json5"
FMU = ROOT / "target" / "fmu" / "PreImpact.fmu"
STATE_BYTES, COMMAND_BYTES = 176, 96

# name → (json5 insertions on top of the shipped file, extra environment)
VARIANTS: dict[str, tuple[dict[str, Any], dict[str, str]]] = {
    "shipped": ({}, {}),
    "qos-on": ({"transport/unicast/lowlatency": False, "transport/unicast/qos/enabled": True}, {}),
    "lowlatency": ({"transport/unicast/lowlatency": True, "transport/unicast/qos/enabled": False}, {}),
    "no-batching": (
        {
            "transport/unicast/lowlatency": False,
            "transport/unicast/qos/enabled": True,
            "transport/link/tx/queue/batching/enabled": False,
        },
        {},
    ),
    "rx-1-thread": (
        {"transport/unicast/lowlatency": False, "transport/unicast/qos/enabled": True},
        {"ZENOH_RUNTIME": "(rx: (worker_threads: 1))"},
    ),
}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def percentiles(samples_us: list[float]) -> dict[str, float]:
    a = np.asarray(samples_us)
    return {"p50": float(np.percentile(a, 50)), "p99": float(np.percentile(a, 99)), "max": float(a.max())}


# ------------------------------------------------------------------------------------------------
# 1. Codec.
# ------------------------------------------------------------------------------------------------


def bench_codec(n: int = 20000) -> dict[str, float]:
    header = struct.Struct("<4sHHQQq")
    body = struct.Struct("<17dII")
    q = [0.1 * i for i in range(7)]
    dq = [0.01 * i for i in range(7)]
    f = [0.0, 0.0, 12.5]

    def binary() -> None:
        data = header.pack(b"PIMP", 1, 1, 0x1234, 42, 42_000_000) + body.pack(*q, *dq, *f, 0, 0)
        header.unpack_from(data)
        body.unpack_from(data, header.size)

    def as_json() -> None:
        data = json.dumps({"v": 1, "schema": 0x1234, "k": 42, "t_ns": 42_000_000, "q": q, "dq": dq, "f": f, "flags": 0})
        json.loads(data)

    out = {}
    for name, fn in (("binary", binary), ("json", as_json)):
        best = np.inf
        for _ in range(5):
            t0 = time.perf_counter()
            for _ in range(n):
                fn()
            best = min(best, (time.perf_counter() - t0) / n * 1e6)
        out[f"{name}_us"] = best
    return out


# ------------------------------------------------------------------------------------------------
# 2. Ping-pong and the lock-step loop.
# ------------------------------------------------------------------------------------------------


def variant_config(tmp: Path, name: str) -> Path:
    """The shipped file with the variant's keys changed (written as JSON, which json5 reads)."""
    config = zenoh.Config.from_file(str(CONFIG))
    for key, value in VARIANTS[name][0].items():
        config.insert_json5(key, json.dumps(value))
    path = tmp / f"zenoh-{name}.json5"
    path.write_text(str(config))
    return path


@dataclass
class Child:
    popen: subprocess.Popen[bytes]

    def stop(self) -> None:
        if self.popen.poll() is None:
            self.popen.send_signal(signal.SIGINT)
            try:
                self.popen.wait(10)
            except subprocess.TimeoutExpired:
                self.popen.kill()
                self.popen.wait(10)


def ping_pong(pong_bin: Path, config: Path, env: dict[str, str], n: int) -> dict[str, float]:
    port = free_port()
    full_env = {**os.environ, **env}
    args = [str(pong_bin), "--zenoh-config", str(config), "--listen", f"tcp/127.0.0.1:{port}"]
    args += ["--id", "bench0", "--reply-bytes", str(COMMAND_BYTES), "--max-wall-s", "120"]
    child = Child(subprocess.Popen(args, env=full_env, stderr=subprocess.DEVNULL))
    os.environ.update(env)  # the Python side's zenoh reads ZENOH_RUNTIME at session open
    try:
        cfg = zenoh.Config.from_file(str(config))
        cfg.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
        with zenoh.open(cfg) as session:
            inbox: queue.SimpleQueue[bytes] = queue.SimpleQueue()
            sub = session.declare_subscriber("bench/bench0/pong", lambda s: inbox.put(s.payload.to_bytes()))
            live = session.liveliness().declare_subscriber("bench/bench0/pong", history=True)
            deadline = time.monotonic() + 30
            while live.try_recv() is None:
                if time.monotonic() > deadline:
                    raise RuntimeError("pong never came up")
                time.sleep(0.01)
            pub = session.declare_publisher(
                "bench/bench0/ping",
                express=True,
                priority=zenoh.Priority.REAL_TIME,
                congestion_control=zenoh.CongestionControl.BLOCK,
            )
            payload = bytes(STATE_BYTES)
            samples = []
            for i in range(n + 200):
                t0 = time.perf_counter()
                pub.put(payload)
                inbox.get(timeout=5.0)
                if i >= 200:  # warm-up
                    samples.append((time.perf_counter() - t0) * 1e6)
            pub.put(b"")
            sub.undeclare()
            live.undeclare()
    finally:
        for key in env:
            os.environ.pop(key, None)
        child.stop()
    return percentiles(samples)


def lock_step(
    bridge_bin: Path, config: Path, env: dict[str, str], steps: int, tmp: Path, impact: bool = False
) -> dict[str, Any]:
    """One run of the bridge (PreImpact.fmu) against the MuJoCo node; returns the node's statistics."""
    port = free_port()
    full_env = {**os.environ, **env}
    robot: dict[str, Any] = {"id": "bench0", "parameters": {}}
    if impact:
        robot["impacts"] = [{"t": 0.5, "position": [0.5, 0.0, 0.1], "force": 20.0}]
    run = {"fmu": str(FMU), "steps": steps, "robots": [robot]}
    run_file = tmp / "bench-run.json"
    run_file.write_text(json.dumps(run))
    stats_file = tmp / "bench-node.json"
    bridge = Child(
        subprocess.Popen(
            [str(bridge_bin), "run", "--run-file", str(run_file), "--zenoh-config", str(config)]
            + ["--listen", f"tcp/127.0.0.1:{port}", "--quiet"],
            env=full_env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
    )
    node_args = [sys.executable, "-m", "preimpact_nodes.mujoco_node", "--robot", "bench0"]
    node_args += ["--connect", f"tcp/127.0.0.1:{port}", "--zenoh-config", str(config), "--runs", "1"]
    node_args += ["--max-wall-s", "600", "--stats-json", str(stats_file)]
    t0 = time.perf_counter()
    node = subprocess.run(node_args, env=full_env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, check=False)
    wall = time.perf_counter() - t0
    code = bridge.popen.wait(60)
    if node.returncode != 0 or code != 0:
        raise RuntimeError(f"lock-step run failed: node {node.returncode}, bridge {code}: {node.stderr.decode()}")
    stats: dict[str, Any] = json.loads(stats_file.read_text())
    stats["wall_s_with_startup"] = wall
    return stats


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--bridge", type=Path, default=ROOT / "target" / "release" / "preimpact-bridge")
    ap.add_argument("--pong", type=Path, default=ROOT / "target" / "release" / "examples" / "pong")
    ap.add_argument("--steps", type=int, default=5000, help="exchanges per measurement")
    ap.add_argument("--repeat", type=int, default=3, help="interleaved repetitions of every variant")
    ap.add_argument("--variants", default=",".join(VARIANTS), help="comma-separated subset of " + ",".join(VARIANTS))
    ap.add_argument("--rtf-seconds", type=float, default=10.0, help="simulated seconds of the real-time-factor run")
    ap.add_argument("--json", type=Path, help="also write every figure here")
    a = ap.parse_args()
    for p in (a.bridge, a.pong, FMU):
        if not p.is_file():
            sys.exit(f"bench_bridge: {p} missing (scripts/bench_bridge.sh builds it)")
    variants = [v for v in a.variants.split(",") if v]
    unknown = set(variants) - set(VARIANTS)
    if unknown:
        sys.exit(f"bench_bridge: unknown variants {sorted(unknown)}")

    report: dict[str, Any] = {"codec": bench_codec()}
    c = report["codec"]
    print(
        f"codec (Python, per state message encode+decode): binary {c['binary_us']:.2f} µs, JSON {c['json_us']:.2f} µs"
    )

    with tempfile.TemporaryDirectory(prefix="bench-bridge-") as tmpdir:
        tmp = Path(tmpdir)
        configs = {v: variant_config(tmp, v) for v in variants}
        runs: dict[str, dict[str, list[dict[str, float]]]] = {v: {"ping": [], "bridge": []} for v in variants}
        for r in range(a.repeat):
            for v in variants:
                env = VARIANTS[v][1]
                runs[v]["ping"].append(ping_pong(a.pong, configs[v], env, a.steps))
                runs[v]["bridge"].append(lock_step(a.bridge, configs[v], env, a.steps, tmp)["rtt_us"])
                print(f"  repetition {r + 1}/{a.repeat} {v}: done", file=sys.stderr, flush=True)
        print(f"\nround trip Python → Rust → Python, µs (median over {a.repeat} interleaved runs of {a.steps})")
        print(
            f"{'variant':<12} {'ping p50':>9} {'p99':>8} {'max':>8} | "
            f"{'bridge p50':>10} {'p99':>8} {'max':>8} | ratio p50"
        )
        table = {}
        for v in variants:
            row = {
                f"{kind}_{stat}": float(np.median([m[stat] for m in runs[v][kind]]))
                for kind in ("ping", "bridge")
                for stat in ("p50", "p99", "max")
            }
            row["ratio_p50"] = row["bridge_p50"] / row["ping_p50"]
            table[v] = row
            print(
                f"{v:<12} {row['ping_p50']:9.1f} {row['ping_p99']:8.1f} {row['ping_max']:8.1f} | "
                f"{row['bridge_p50']:10.1f} {row['bridge_p99']:8.1f} {row['bridge_max']:8.1f} | {row['ratio_p50']:.2f}"
            )
        report["round_trip"] = table

        steps = int(round(a.rtf_seconds * 1000))
        stats = lock_step(a.bridge, CONFIG, {}, steps, tmp, impact=True)
        report["closed_loop"] = stats
        print(
            f"\nclosed loop MuJoCo (1 kHz control, 0.1 ms physics) through the bridge, shipped config, "
            f"{a.rtf_seconds:g} s with one impact: real-time factor {stats['real_time_factor']:.2f}×, "
            f"round trip p50 {stats['rtt_us']['p50']:.1f} µs, p99 {stats['rtt_us']['p99']:.1f} µs, "
            f"missed {stats['missed']}"
        )
    if a.json:
        a.json.write_text(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
