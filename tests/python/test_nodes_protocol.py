"""preimpact_nodes.protocol: the layout string, its schema hash and the binary codecs (bridge/PROTOCOL.md)."""

from __future__ import annotations

import json
import struct

import numpy as np
import pytest

from preimpact_nodes import protocol as p
from preimpact_nodes.protocol import Check

PANDA_LAYOUT = (
    "preimpact/1;state{k:u64,t_ns:i64,q:f64[7],dq:f64[7],f:f64[3],flags:u32,pad:u32};"
    "command{k:u64,t_ns:i64,tau:f64[7],status:u32,pad:u32}"
)


def test_layout_is_the_documented_string() -> None:
    assert p.layout(7) == PANDA_LAYOUT
    assert "q:f64[3]" in p.layout(3) and "tau:f64[3]" in p.layout(3)
    with pytest.raises(ValueError):
        p.layout(0)


def test_fnv1a64_reference_vectors() -> None:
    # The FNV reference vectors (Fowler/Noll/Vo test suite).
    assert p.fnv1a64(b"") == 0xCBF29CE484222325
    assert p.fnv1a64(b"a") == 0xAF63DC4C8601EC8C
    assert p.fnv1a64(b"foobar") == 0x85944171F73967E8


def test_schema_text_and_dependence_on_joints() -> None:
    s7 = p.schema_hash(7)
    assert s7 == p.fnv1a64(PANDA_LAYOUT.encode())
    text = p.schema_text(s7)
    assert text.startswith("0x") and len(text) == 18 and text == text.lower()
    assert int(text, 16) == s7
    assert p.schema_hash(6) != s7


def test_message_sizes() -> None:
    c = p.Codec(7)
    assert (c.state_size, c.command_size) == (176, 96)
    assert p.HEADER.size == 32
    assert p.Codec(3).state_size == 32 + 8 * (2 * 3 + 3) + 8


def test_state_round_trip_and_header_fields() -> None:
    c = p.Codec(7)
    values = [float(i) + 0.5 for i in range(17)]
    buf = bytes(c.pack_state(12, 12_000_000, values, p.FLAG_CONTACT | p.FLAG_HELD))
    magic, version, kind, schema, k, t_ns = struct.unpack_from("<4sHHQQq", buf)
    assert (magic, version, kind, schema, k, t_ns) == (b"PIMP", 1, 1, p.schema_hash(7), 12, 12_000_000)
    assert c.check_state(buf) is Check.OK
    s = c.decode_state(buf)
    assert s.k == 12 and s.t_ns == 12_000_000 and s.flags == 3
    assert np.array_equal(np.concatenate([s.q, s.dq, s.f]), values)
    assert buf[-4:] == b"\0\0\0\0"  # pad


def test_command_round_trip() -> None:
    c = p.Codec(7)
    tau = [1.0, -2.0, 3.0, -4.0, 5.0, -6.0, 7.0]
    buf = c.pack_command(5, 5_000_000, tau, p.STATUS_WARNING)
    assert c.check_command(buf) is Check.OK
    assert c.command_k(buf) == 5
    assert np.array_equal(c.command_tau(buf), tau)
    cmd = c.decode_command(buf)
    assert (cmd.k, cmd.t_ns, cmd.status) == (5, 5_000_000, p.STATUS_WARNING)


def test_command_validation() -> None:
    c = p.Codec(7)
    good = c.pack_command(1, 1, [0.0] * 7)
    assert c.check_command(good[:-1]) is Check.MALFORMED
    assert c.check_command(good + b"\0") is Check.MALFORMED
    assert c.check_command(b"XIMP" + good[4:]) is Check.MALFORMED
    assert c.check_command(good[:4] + struct.pack("<H", 2) + good[6:]) is Check.MALFORMED  # version
    assert c.check_command(good[:6] + struct.pack("<H", 1) + good[8:]) is Check.KIND
    assert c.check_command(c.pack_command(1, 1, [0.0] * 7, schema=p.schema_hash(6))) is Check.SCHEMA
    for bad in (float("nan"), float("inf"), -float("inf")):
        assert c.check_command(c.pack_command(1, 1, [0.0] * 6 + [bad])) is Check.MALFORMED
    # a state is not a command, even of the right length class
    assert c.check_command(bytes(c.pack_state(1, 1, [0.0] * 17, 0))) is Check.MALFORMED


def test_requests_and_replies() -> None:
    r = p.parse_request(p.request(3, "start", "initialized"))
    assert (r.seq, r.op, r.expect) == (3, "start", "initialized")
    for bad in (b"{", b"[]", b'{"seq": -1, "op": "start", "expect": "x"}', b'{"seq": 1, "op": "go", "expect": "x"}'):
        with pytest.raises(p.RequestError):
            p.parse_request(bad)
    with pytest.raises(p.RequestError):
        p.parse_request(b'{"seq": true, "op": "start", "expect": "alive"}')
    rep = json.loads(p.reply(3, False, p.SimState.ALIVE, "nope"))
    assert rep == {"seq": 3, "ack": False, "state": "alive", "reason": "nope"}
    conf = json.loads(p.configure_request(1, 7, 1_000_000, 10))
    assert conf["layout"] == PANDA_LAYOUT and conf["schema"] == p.schema_text(p.schema_hash(7))


def test_keys() -> None:
    k = p.Keys("panda0")
    assert k.sim_state == "preimpact/panda0/sim/state" and k.bridge_all == "preimpact/panda0/bridge/*"
    for bad in ("", "a/b", "a*", "pändä"):
        with pytest.raises(ValueError):
            p.Keys(bad)
