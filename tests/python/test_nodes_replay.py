"""The replay node (preimpact_nodes.replay_node): a recording's samples as states at their own time stamps,
GAP flags, the end of the recording as the end of the run, and its log with the model torques."""

from __future__ import annotations

import csv
import socket
import stat
import sys
import threading
from pathlib import Path

import numpy as np
import pytest
import zenoh

from preimpact_nodes import replay_node as rn
from preimpact_nodes import zconfig
from preimpact_nodes.fake_bridge import FakeBridge
from preimpact_nodes.node import Node
from preimpact_nodes.protocol import FLAG_GAP

from conftest import binary

ROOT = Path(__file__).resolve().parents[2]
N = 7
# Sample times [s]: a 12 ms gap before sample 3, jitter elsewhere.
TIMES = [0.0, 0.001, 0.0021, 0.0141, 0.0150, 0.01613]


def write_recording(path: Path, times: list[float] = TIMES) -> Path:
    head = ["t", *(f"{c}{i}" for c in ("q", "dq", "tau") for i in range(1, N + 1))]
    with path.open("w") as f:
        f.write(",".join(head) + "\n")
        for i, t in enumerate(times):
            row = [t] + [0.1 * i + j for j in range(N)] + [0.01 * i] * N + [-1.0 * i] * N
            f.write(",".join(repr(v) for v in row) + "\n")
    return path


def fake_cli(path: Path, body: str) -> Path:
    """A stand-in `preimpact` that writes --torques-csv as the real CLI documents it."""
    path.write_text(f"#!{sys.executable}\n{body}")
    path.chmod(path.stat().st_mode | stat.S_IEXEC)
    return path


TORQUES_BODY = """import sys
args = sys.argv[1:]
assert args[0] == "replay-dynamics", args
rows = open(args[1]).read().splitlines()[1:]
out = open(args[args.index("--torques-csv") + 1], "w")
out.write("t," + ",".join(f"tau_model{i}" for i in range(1, 8)) + "\\n")
for r in rows:
    t = float(r.split(",")[0])
    out.write(f"{t}," + ",".join(str(1000 * t + j) for j in range(7)) + "\\n")
"""


def test_recording_checks(tmp_path: Path) -> None:
    rec = rn.Recording(write_recording(tmp_path / "r.csv"))
    assert rec.joints == N and rec.rows == len(TIMES)
    assert rec.t_ns.tolist() == [round(t * 1e9) for t in TIMES]
    with pytest.raises(ValueError, match="strictly"):
        rn.Recording(write_recording(tmp_path / "bad.csv", [0.0, 0.001, 0.001]))
    (tmp_path / "cols.csv").write_text("t,q1\n0,1\n")
    with pytest.raises(ValueError, match="columns"):
        rn.Recording(tmp_path / "cols.csv")
    assert rn.effort_limits(ROOT / "models" / "panda.urdf").tolist() == [87.0] * 4 + [12.0] * 3


def test_model_torques_from_the_cli(tmp_path: Path) -> None:
    rec = rn.Recording(write_recording(tmp_path / "r.csv"))
    tau, why = rn.model_torques(rec, fake_cli(tmp_path / "preimpact", TORQUES_BODY))
    assert why is None
    assert np.allclose(tau[:, 0], 1000 * np.array(TIMES)) and np.allclose(tau[:, 6] - tau[:, 0], 6.0)
    tau, why = rn.model_torques(rec, fake_cli(tmp_path / "broken", "import sys; sys.exit('no such flag')"))
    assert why is not None and "no such flag" in why and np.isnan(tau).all()
    tau, why = rn.model_torques(rec, None)
    assert why is not None and np.isnan(tau).all()


def test_replay_run_streams_the_samples(tmp_path: Path) -> None:
    rec = rn.Recording(write_recording(tmp_path / "r.csv"))
    tau_model, why = rn.model_torques(rec, fake_cli(tmp_path / "preimpact", TORQUES_BODY))
    assert why is None
    plant = rn.ReplayPlant(rec, rn.effort_limits(ROOT / "models" / "panda.urdf"), tau_model)
    log = tmp_path / "replay.csv"
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        endpoint = f"tcp/127.0.0.1:{s.getsockname()[1]}"
    with (
        zenoh.open(zconfig.load(listen=[endpoint])) as bs,
        zenoh.open(zconfig.load(connect=[endpoint])) as ns,
    ):
        bridge = FakeBridge(bs, "rec", N)
        node = Node(ns, "rec", plant, log_path=log, runs=1, max_wall_s=30, quiet=True)
        thread = threading.Thread(target=node.serve, daemon=True)
        thread.start()
        try:
            assert bridge.wait_sim(10)
            assert bridge.configure(1_000_000, 100, command_ns=10_000_000, scene={"x": 1})["ack"] is False
            assert bridge.configure(1_000_000, 100, command_ns=10_000_000)["ack"]
            init = bridge.request("initialize", "configured")
            assert init["q"] == rec.q[0].tolist() and init["t_ns"] == 0
            assert bridge.request("start", "initialized")["ack"]
            states = []
            for _ in range(len(TIMES)):
                st = bridge.next_state()
                assert st is not None
                states.append(st)
                tau = [100.0] * N if st.k == 1 else [float(st.k)] * N  # 100 is beyond every limit
                if st.k != 4:  # command 4 missed
                    bridge.command(st.k, st.t_ns, tau)
            assert bridge.wait(lambda: bool(bridge.inbox.events), 5)
            ev = bridge.inbox.events[-1]
        finally:
            node.request_quit()
            thread.join(10)
            node.close()
            bridge.close()
    assert not thread.is_alive()
    assert [s.t_ns for s in states] == rec.t_ns.tolist()
    assert [bool(s.flags & FLAG_GAP) for s in states] == [False, False, False, True, False, False]
    assert np.allclose(states[2].q, rec.q[2]) and np.allclose(states[2].dq, rec.dq[2])
    assert ev["state"] == "stopped" and ev["k"] == len(TIMES)
    assert ev["stats"]["applied"] == len(TIMES) - 1 and ev["stats"]["missed"] == 1
    rows = list(csv.DictReader(log.open()))
    assert len(rows) == len(TIMES)
    assert float(rows[1]["tau_command1"]) == 87.0 and float(rows[1]["tau_command7"]) == 12.0  # clipped
    assert rows[4]["tau_command1"] == "" and float(rows[5]["tau_command3"]) == 5.0
    assert float(rows[3]["tau_measured2"]) == -3.0 and float(rows[3]["tau_model1"]) == pytest.approx(14.1)
    assert [int(r["flags"]) & FLAG_GAP for r in rows] == [0, 0, 0, FLAG_GAP, 0, 0]
    assert list(rows[0])[-1] == "flags"


def test_model_torques_of_the_real_cli() -> None:
    rec = rn.Recording(ROOT / "data" / "recording.csv")
    tau, why = rn.model_torques(rec, binary())  # conftest.binary: a missing CLI fails, never skips
    assert why is None, why
    rms = np.sqrt(np.nanmean((tau - rec.tau) ** 2, axis=0))
    # data/README.md: RMS residual roughly [1.0, 2.8, 1.9, 3.0, 0.5, 0.7, 0.06] N·m
    assert (rms < np.array([2.0, 5.0, 4.0, 5.0, 1.5, 1.5, 0.5])).all(), rms
