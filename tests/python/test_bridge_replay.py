"""The recorded real Panda replayed through `preimpact-bridge` and PreImpact.fmu (bridge/PROTOCOL.md).

The replay node streams data/recording.csv at its own time stamps (jitter as recorded); the bridge steps the
FMU over each recorded interval. The node's log must hold every sample once with the recording's q, q̇ and
measured τ unchanged, the FMU's command (finite, within the efforts) and the model torque RNEA + friction
exactly as `preimpact replay-dynamics --torques-csv` computes it. A copy of the recording with a 0.5 s hole
checks the GAP flag and that the loop goes on across it.
"""

from __future__ import annotations

import csv
import json
import subprocess
from pathlib import Path
from typing import Any

from bridge_support import (
    GAP,
    RECORDING,
    Procs,
    bridge_args,
    finite_within_limits,
    floats,
    free_port,
    node_args,
    read_log,
    write_run_file,
)
from conftest import binary


def recording_rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def replay(
    procs: Procs, tmp: Path, recording: Path, command_ns: int = 200_000_000
) -> tuple[dict[str, Any], list[dict[str, str]]]:
    port = free_port()
    # More steps than samples: the node ends the run at the end of its recording (`stopped` event).
    run = write_run_file(tmp, [{"id": "real0"}], 10**6, timeouts={"command_ns": command_ns})
    log, stats_path = tmp / "replay.csv", tmp / "replay.json"
    bridge = procs.start("bridge", bridge_args(run, port))
    extra = ["--recording", str(recording), "--preimpact-bin", str(binary())]
    node = procs.start("replay", node_args("replay_node", "real0", port, log, stats_path, extra=extra))
    assert node.wait(180) == 0, node.output()
    assert bridge.wait(30) == 0, bridge.output()
    stats = bridge.stats()["robots"][0]
    assert stats["result"] == "completed", stats
    return stats, read_log(log)


def test_the_recording_replays_through_the_bridge(procs: Procs, tmp_path: Path) -> None:
    stats, rows = replay(procs, tmp_path, RECORDING)
    rec = recording_rows(RECORDING)
    assert len(rows) == len(rec), (len(rows), len(rec))
    assert stats["steps"] == len(rec) and stats["fmu_steps"] == len(rec) - 1, stats
    assert stats["gaps"] == 0 and sum(stats["discarded"].values()) == 0, stats

    model_csv = tmp_path / "model.csv"
    subprocess.run(
        [str(binary()), "replay-dynamics", str(RECORDING), "--torques-csv", str(model_csv)],
        check=True,
        capture_output=True,
        timeout=120,
    )
    model = recording_rows(model_csv)
    assert len(model) == len(rec)
    for i, (row, r, m) in enumerate(zip(rows, rec, model, strict=True)):
        assert int(row["k"]) == i
        assert abs(float(row["t"]) - float(r["t"])) < 1e-9, "the recording's own time stamps (to the ns)"
        assert floats(row, "q") == floats(r, "q") and floats(row, "dq") == floats(r, "dq")
        assert floats(row, "tau_measured") == floats(r, "tau")
        assert floats(row, "tau_model") == floats(m, "tau_model")
        assert finite_within_limits(floats(row, "tau_command")), (i, row)
        assert int(row["flags"]) & GAP == 0


def test_a_gap_in_the_recording_is_flagged_and_crossed(procs: Procs, tmp_path: Path) -> None:
    rec = recording_rows(RECORDING)[:3000]
    t_hole = float(rec[1500]["t"])
    kept = [r for r in rec if not t_hole < float(r["t"]) < t_hole + 0.5]
    holey = tmp_path / "holey.csv"
    with holey.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rec[0]))
        w.writeheader()
        w.writerows(kept)
    stats, rows = replay(procs, tmp_path, holey)
    assert len(rows) == len(kept)
    flagged = [i for i, r in enumerate(rows) if int(r["flags"]) & GAP]
    after = next(i for i, r in enumerate(kept) if float(r["t"]) > t_hole)
    assert flagged == [after], (flagged, after)
    assert all(finite_within_limits(floats(r, "tau_command")) for r in rows)
    print(json.dumps({"gap_row": after, "bridge": stats["fmu_steps"]}))
