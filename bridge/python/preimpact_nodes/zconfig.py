"""The zenoh configuration of the lock-step loop: bridge/config/zenoh-loopback.json5 plus endpoints."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import zenoh

# bridge/python/preimpact_nodes/zconfig.py → bridge/config/zenoh-loopback.json5 of the source tree.
DEFAULT_CONFIG = Path(__file__).resolve().parents[2] / "config" / "zenoh-loopback.json5"
DEFAULT_CONNECT = "tcp/127.0.0.1:7447"


def load(
    path: str | Path | None = None,
    connect: Sequence[str] = (),
    listen: Sequence[str] = (),
) -> zenoh.Config:
    """Loads `path` (default: the shipped loopback file) and sets the endpoints.

    Given endpoints replace the file's; with neither `connect` nor `listen`, a node connects to
    `DEFAULT_CONNECT` (bridge/README.md, "The simulator nodes").
    """
    conf = zenoh.Config.from_file(str(path if path is not None else DEFAULT_CONFIG))
    if not connect and not listen:
        connect = [DEFAULT_CONNECT]
    if connect:
        conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
    if listen:
        conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
    return conf
