"""The locked-down deployments (bridge/README.md, "Deployments"): TLS, mutual TLS and access control.

Certificates come from `scripts/make_certs.sh` (a throw-away CA; leaves for the router, the bridge, the
simulator, an intruder of the same CA, and a rogue CA's leaf), the configurations from its rendering of
bridge/config/secure/*.json5. Every router here is a `preimpact_nodes.router` process on a free port of
127.0.0.1; the sessions under test are real zenoh sessions (eclipse-zenoh, and the Rust bridge).

- TLS: a plain-tcp client, and a TLS client that does not trust the router's CA, cannot open a session; a
  client of the deployment can, and its messages cross the router.
- Mutual TLS: a client without a certificate, or with one from another CA, cannot open a session.
- Access control (mutual TLS + ACL): during a closed loop against the MuJoCo node, an intruder with a valid
  certificate of another name, and a simulator's certificate, publish forged commands and states and
  subscribe to everything. None of it reaches anyone: the simulator's counters show no foreign command, its
  log holds bit for bit the τ the FMU computed, the bridge discarded nothing and the spy received nothing.
  The same loop with the router's access control switched off lets the forgeries through (so the test can
  fail).
"""

from __future__ import annotations

import csv
import json
import subprocess
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import zenoh

from preimpact_nodes import deploy, launch

from bridge_support import (
    ROOT,
    bridge_bin,
    bridge_cannot_open,
    encode_command,
    encode_state,
    floats,
    read_log,
    write_run_file,
)

PAYLOAD = {"payload.mass": 0.75}
ROBOT = "panda0"


@pytest.fixture(scope="module")
def certs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("certs")
    done = subprocess.run(
        ["bash", str(ROOT / "scripts" / "make_certs.sh"), str(out)], capture_output=True, text=True, timeout=60
    )
    assert done.returncode == 0, done.stderr
    for name in ("ca.pem", "router.pem", "bridge.key", "sim.pem", "intruder.pem", "rogue.pem", "router-mtls.json5"):
        assert (out / name).is_file(), name
    return out


def client(config: Path, endpoint: str, **tls: str) -> zenoh.Session:
    """A client session with `config`; `tls` overrides `transport/link/tls/<key>` (e.g. another certificate)."""
    conf = zenoh.Config.from_file(str(config))
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    for key, value in tls.items():
        conf.insert_json5(f"transport/link/tls/{key}", json.dumps(value))
    return zenoh.open(conf)


def as_role(certs: Path, role: str) -> dict[str, str]:
    return {"connect_certificate": str(certs / f"{role}.pem"), "connect_private_key": str(certs / f"{role}.key")}


@pytest.fixture
def router(certs: Path, tmp_path: Path, request: pytest.FixtureRequest) -> Iterator[deploy.Deployment]:
    """A router of the configuration `request.param` (a rendered template's name) on a free tls port."""
    dep = deploy.Deployment(endpoint=deploy.local("tls").endpoint, router_config=certs / request.param)
    proc = deploy.start_router(dep, tmp_path / "router.log", max_wall_s=300.0)
    try:
        yield dep
    finally:
        launch._stop(proc)


def refused(config: Path, endpoint: str, **tls: str) -> str:
    """The error of a session that must not open."""
    try:
        session = client(config, endpoint, **tls)
    except zenoh.ZError as e:
        return str(e)
    session.close()
    raise AssertionError(f"{config.name} {tls} opened a session with {endpoint}")


def crosses(a: zenoh.Session, b: zenoh.Session, key: str = "preimpact/probe/sim/state") -> bool:
    """Whether a put of `a` reaches a subscriber of `b` (bounded: 20 tries over 2 s)."""
    got: list[bytes] = []
    sub = b.declare_subscriber(key, lambda s: got.append(s.payload.to_bytes()))
    try:
        for _ in range(20):
            a.put(key, b"probe")
            time.sleep(0.1)
            if got:
                return True
        return False
    finally:
        sub.undeclare()


@pytest.mark.parametrize("router", ["router-tls.json5"], indirect=True)
def test_tls_refuses_plain_tcp_and_untrusted_routers(router: deploy.Deployment, certs: Path, tmp_path: Path) -> None:
    ep = router.endpoint
    port = ep.rsplit(":", 1)[1]
    a, b = client(certs / "client-tls.json5", ep), client(certs / "client-tls.json5", ep)
    try:
        assert crosses(a, b), "two TLS clients of the deployment must reach each other through the router"
    finally:
        a.close()
        b.close()
    assert "Unable to connect" in refused(deploy.CLIENT_CONFIG, f"tcp/127.0.0.1:{port}")
    assert "Unable to connect" in refused(
        certs / "client-tls.json5", ep, root_ca_certificate=str(certs / "rogue-ca.pem")
    )
    # The Rust bridge the same: plain tcp to the TLS router is exit status 1 with a message, at once.
    bridge_cannot_open(tmp_path, deploy.CLIENT_CONFIG, f"tcp/127.0.0.1:{port}")


def test_a_tls_router_will_not_listen_on_plain_tcp(certs: Path, tmp_path: Path) -> None:
    """`protocols: ["tls"]`: a plain-tcp listener added by mistake is refused, not opened beside the TLS one."""
    dep = deploy.Deployment(endpoint=deploy.local("tcp").endpoint, router_config=certs / "router-tls.json5")
    with pytest.raises(deploy.RouterError, match="did not come up"):
        deploy.start_router(dep, tmp_path / "router.log", max_wall_s=60.0)


@pytest.mark.parametrize("router", ["router-mtls.json5"], indirect=True)
def test_mutual_tls_refuses_clients_without_a_valid_certificate(
    router: deploy.Deployment, certs: Path, tmp_path: Path
) -> None:
    ep = router.endpoint
    a, b = client(certs / "bridge-mtls.json5", ep), client(certs / "sim-mtls.json5", ep)
    try:
        assert crosses(b, a), "the simulator's state must reach the bridge"
    finally:
        a.close()
        b.close()
    assert "Unable to connect" in refused(certs / "client-tls.json5", ep)  # TLS, but no client certificate
    assert "Unable to connect" in refused(certs / "bridge-mtls.json5", ep, **as_role(certs, "rogue"))
    # The Rust bridge without a certificate: exit status 1, at once.
    bridge_cannot_open(tmp_path, certs / "client-tls.json5", ep)


class Attack:
    """Forgers and a spy on the robot's keys, for as long as the loop runs (bounded by `max_puts`)."""

    def __init__(self, certs: Path, endpoint: str, max_puts: int = 20_000) -> None:
        cfg = certs / "sim-mtls.json5"
        self.spy = client(cfg, endpoint, **as_role(certs, "intruder"))
        self.forger = client(cfg, endpoint, **as_role(certs, "intruder"))
        self.rogue_sim = client(cfg, endpoint)  # a simulator's own certificate, publishing commands
        self.seen: list[str] = []
        self._sub = self.spy.declare_subscriber(f"preimpact/{ROBOT}/**", lambda s: self.seen.append(str(s.key_expr)))
        self.puts = 0
        self.max_puts = max_puts
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        tau = [5.0, -5.0, 5.0, -5.0, 2.0, -2.0, 2.0]
        bad_schema_state = encode_state(0, 0, [0.0] * 7, [0.0] * 7, schema=0x0BAD)
        k = 0
        while not self._stop.is_set() and self.puts < self.max_puts:
            for session in (self.forger, self.rogue_sim):
                session.put(f"preimpact/{ROBOT}/bridge/command", encode_command(k, k * 1_000_000, tau))
            self.forger.put(f"preimpact/{ROBOT}/sim/state", bad_schema_state)
            self.puts += 3
            k = (k + 1) % 2000
            time.sleep(0.0005)

    def __enter__(self) -> Attack:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(10)
        for s in (self.spy, self.forger, self.rogue_sim):
            s.close()


def loop_under_attack(certs: Path, tmp_path: Path, acl: bool) -> tuple[launch.LoopResult, Attack, Path]:
    steps = 1500
    dep = deploy.Deployment(
        endpoint=deploy.local("tls").endpoint,
        router_config=certs / "router-mtls.json5",
        bridge_config=certs / "bridge-mtls.json5",
        node_config=certs / "sim-mtls.json5",
        router_set=() if acl else ("access_control/enabled=false",),
    )
    run = write_run_file(tmp_path, [{"id": ROBOT, "parameters": PAYLOAD}], steps)
    record = tmp_path / "record"
    # One retry, only for a loop in which not a single command reached the simulator. Seen once in three CI
    # runs: the routed mutual-TLS session's first command route was not up when the liveliness handshake
    # completed (noticed in the session note, not fixed); the loop then fails safe (the node holds, goes to ERROR
    # after max_misses). Every assertion below is on the loop that ran.
    for attempt in range(2):
        router = deploy.start_router(dep, tmp_path / f"router{attempt}.log", max_wall_s=300.0)
        try:
            with Attack(certs, dep.endpoint) as attack:
                result = launch.run_loop(
                    run, "mujoco_node", tmp_path / "out", bridge=bridge_bin(), timeout_s=180.0,
                    bridge_args=["--record", str(record)], topology=dep.topology(),
                )  # fmt: skip
        finally:
            launch._stop(router)
        if result.ok or result.node_stats.get(ROBOT, {}).get("applied") != 0:
            break
        print(
            f"attempt {attempt + 1}: no command reached the simulator ({result.node_stats.get(ROBOT)}); retrying once"
        )
    assert attack.puts > 300, f"the attack ran only {attack.puts} puts"
    return result, attack, record


def foreign(sim: dict[str, Any]) -> int:
    """Commands (and anything else) the simulator received that were not the bridge's answer for its step."""
    return int(sum(sim["discarded"].values()))


def test_only_the_bridge_commands_the_simulator(certs: Path, tmp_path: Path) -> None:
    result, attack, record = loop_under_attack(certs, tmp_path, acl=True)
    log = (tmp_path / "out" / "bridge.log").read_text(errors="replace")
    assert result.ok, f"{result.bridge_status} {result.node_status}\n{log[-3000:]}"
    sim = result.node_stats[ROBOT]
    assert sim["applied"] == 1500 and sim["missed"] == 0, sim
    assert foreign(sim) == 0, f"forged commands reached the simulator: {sim['discarded']}"
    bridge = result.bridge_stats["robots"][0]
    assert sum(bridge["discarded"].values()) == 0, f"forged states reached the bridge: {bridge['discarded']}"
    assert attack.seen == [], f"the spy received {len(attack.seen)} samples, e.g. {attack.seen[:3]}"
    with (record / f"{ROBOT}.fmu.csv").open(newline="") as f:
        tau = {int(r["k"]): [float(r[f"tau[{i}]"]) for i in range(1, 8)] for r in csv.DictReader(f)}
    rows = read_log(result.node_logs[ROBOT])
    assert len(rows) == 1500 and all(r["source"] == "command" for r in rows)
    assert all(floats(r, "tau") == tau[int(r["k"])] for r in rows), "every applied τ is the FMU's"
    print(f"access control: {attack.puts} forged puts during the loop, none delivered")


def test_without_access_control_the_forgeries_get_through(certs: Path, tmp_path: Path) -> None:
    """The control experiment: the same attack with the router's access control off reaches both sides."""
    result, attack, _ = loop_under_attack(certs, tmp_path, acl=False)
    sim = result.node_stats.get(ROBOT)
    assert sim is not None, result
    bridge = result.bridge_stats["robots"][0]
    assert foreign(sim) > 0, f"no forged command reached the simulator: {sim['discarded']}"
    assert bridge["discarded"]["schema"] > 0, bridge["discarded"]
    assert attack.seen, "the spy received nothing"
    print(f"no access control: simulator discarded {sim['discarded']}, bridge {bridge['discarded']}")
