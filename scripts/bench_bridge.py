"""Benchmarks of the lock-step bridge (run by scripts/bench_bridge.sh, which builds what it needs).

Prints, all measured in this one run (figures swing ×2–3 with machine load between runs, so only ratios
within a run mean much):

1. the per-message codec cost in Python: the fixed binary layout of bridge/PROTOCOL.md (`struct`) against
   JSON of the same fields;
2. for each zenoh configuration variant, four round trips Python → Rust → Python of the same payload sizes
   (176-byte state, 96-byte command): the plain zenoh ping-pong (`bridge/examples/pong.rs`); the same with
   the pinger spinning between pings as long as MuJoCo's physics takes per period ("ping+work": idle
   threads wake up slower, which the lock-step loop pays too); `preimpact-bridge echo` (the protocol, no
   FMU) and `preimpact-bridge run` with PreImpact.fmu against the MuJoCo node (state published → command
   received, measured by the node). The bridge's added cost is bridge / ping+work. Variants are
   interleaved `--repeat` times;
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

from preimpact_nodes.launch import run_loop, summary
from preimpact_nodes.mujoco_node import ROTOR_OVERHANG, TABLE_TOP

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "bridge" / "config" / "zenoh-loopback.json5"
FMU = ROOT / "target" / "fmu" / "PreImpact.fmu"
STATE_BYTES, COMMAND_BYTES = 176, 96

# name → (json5 insertions on top of the shipped file, extra environment)
VARIANTS: dict[str, tuple[dict[str, Any], dict[str, str]]] = {
    "shipped": ({}, {}),
    "default": ({"transport/unicast/lowlatency": False, "transport/unicast/qos/enabled": True}, {}),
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


def ping_pong(pong_bin: Path, config: Path, env: dict[str, str], n: int, work_us: float = 0.0) -> dict[str, float]:
    """Round trips of a plain ping-pong; with `work_us`, the pinger spins that long between pings, as the
    MuJoCo node's physics does between a command and the next state (idle threads wake up slower)."""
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
                t1 = time.perf_counter()
                if i >= 200:  # warm-up
                    samples.append((t1 - t0) * 1e6)
                while time.perf_counter() - t1 < work_us * 1e-6:
                    pass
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
    robot: dict[str, Any] = {"id": "bench0", "parameters": {"payload.mass": 0.75}}
    if impact:
        target = [0.5, 0.0, TABLE_TOP + ROTOR_OVERHANG]
        robot["impacts"] = [{"t": 0.5, "position": target, "force": 20.0}]
    run = {"fmu": str(FMU), "step_ns": 1_000_000, "steps": steps, "robots": [robot]}
    run_file = tmp / "bench-run.json"
    run_file.write_text(json.dumps(run))
    result = run_loop(run_file, "mujoco_node", tmp / "loop", bridge=bridge_bin, zenoh_config=config, env=env)
    if not result.ok:
        log = (tmp / "loop" / "bench0.log").read_text(errors="replace")
        raise RuntimeError(f"lock-step run failed: {summary(result)}\n{log}")
    stats: dict[str, Any] = result.node_stats["bench0"]
    stats["wall_s_with_startup"] = result.wall_s
    return stats


def lock_step_echo(bridge_bin: Path, config: Path, env: dict[str, str], steps: int, tmp: Path) -> dict[str, Any]:
    """`preimpact-bridge echo` (the protocol, zero torques, no FMU) against the MuJoCo node."""
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    full_env = {**os.environ, **env}
    echo = Child(
        subprocess.Popen(
            [str(bridge_bin), "echo", "--robot", "bench0", "--steps", str(steps), "--zenoh-config", str(config)]
            + ["--listen", endpoint, "--quiet"],
            env=full_env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
    )
    stats_file = tmp / "echo-node.json"
    try:
        args = [sys.executable, "-m", "preimpact_nodes.mujoco_node", "--robot", "bench0", "--connect", endpoint]
        args += ["--zenoh-config", str(config), "--runs", "1", "--max-wall-s", "300", "--quiet"]
        node = subprocess.run([*args, "--stats-json", str(stats_file)], env=full_env, check=False, timeout=360)
        if node.returncode != 0 or echo.popen.wait(60) != 0:
            raise RuntimeError(f"echo run failed: node {node.returncode}, echo {echo.popen.returncode}")
    finally:
        echo.stop()
    stats: dict[str, Any] = json.loads(stats_file.read_text())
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
        kinds = ("ping", "ping_work", "echo", "bridge")
        runs: dict[str, dict[str, list[dict[str, float]]]] = {v: {k: [] for k in kinds} for v in variants}
        physics_us: list[float] = []
        for r in range(a.repeat):
            for v in variants:
                env = VARIANTS[v][1]
                stats = lock_step(a.bridge, configs[v], env, a.steps, tmp)
                runs[v]["bridge"].append(stats["rtt_us"])
                physics_us.append(stats["step_cost_us"]["physics"])
                runs[v]["echo"].append(lock_step_echo(a.bridge, configs[v], env, a.steps, tmp)["rtt_us"])
                runs[v]["ping"].append(ping_pong(a.pong, configs[v], env, a.steps))
                work = stats["step_cost_us"]["physics"]
                runs[v]["ping_work"].append(ping_pong(a.pong, configs[v], env, a.steps, work_us=work))
                print(f"  repetition {r + 1}/{a.repeat} {v}: done", file=sys.stderr, flush=True)
        print(
            f"\nround trip Python → Rust → Python, µs, p50 / p99 (median over {a.repeat} interleaved runs of {a.steps})"
        )
        print(f"MuJoCo physics between exchanges: {np.median(physics_us):.0f} µs per period (median)")
        head = " | ".join(f"{k:>15}" for k in kinds)
        print(f"{'variant':<12} | {head} | bridge / ping+work p50")
        table = {}
        for v in variants:
            row = {
                f"{kind}_{stat}": float(np.median([m[stat] for m in runs[v][kind]]))
                for kind in kinds
                for stat in ("p50", "p99", "max")
            }
            row["ratio_p50"] = row["bridge_p50"] / row["ping_work_p50"]
            table[v] = row
            cells = " | ".join(f"{row[k + '_p50']:7.1f}/{row[k + '_p99']:7.1f}" for k in kinds)
            print(f"{v:<12} | {cells} | {row['ratio_p50']:.2f}")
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
