"""A zenoh router: the meeting point of bridges and simulator nodes on several hosts (bridge/README.md, "Deployments").

    python -m preimpact_nodes.router [--zenoh-config FILE] --listen ENDPOINT [--listen ...] [--set KEY=JSON5 ...]
                                     [--max-wall-s S]

A session of eclipse-zenoh (the version the bridge links) in router mode: it forwards the messages of every
robot between the bridges and simulators connected to it as clients, and enforces the configuration's access
control and TLS. zenohd of the same version loads the same files; this module exists so that a deployment
needs nothing beyond the project's venv, and so that tests can start and stop a router like any other node.

- `--zenoh-config` defaults to the shipped `bridge/config/zenoh-router.json5` (plain tcp, no access control);
  `bridge/config/secure/router-*.json5`, rendered by `scripts/make_certs.sh`, are the TLS and mutual-TLS ones.
- `--set KEY=JSON5` writes one configuration value over the file (zenoh's `insert_json5`), e.g.
  `--set access_control/enabled=false`.
- When the session is open it prints one line, `router ready <zid> <endpoints JSON>`, and flushes stdout; it
  then serves until SIGTERM / SIGINT (exit 0) or `--max-wall-s` (exit 4, a bound for tests).
- A configuration zenoh refuses, or an endpoint it cannot listen on: one `error:` line on stderr, exit 1.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
from collections.abc import Sequence
from pathlib import Path
from types import FrameType
from typing import Final

import zenoh

DEFAULT_CONFIG: Final = Path(__file__).resolve().parents[2] / "config" / "zenoh-router.json5"
EXIT_CONFIG: Final = 1
EXIT_WALL: Final = 4


def load(path: str | Path | None, listen: Sequence[str], overrides: Sequence[str]) -> zenoh.Config:
    """The router's configuration: the file, then `listen` endpoints, then each `KEY=JSON5` override."""
    conf = zenoh.Config.from_file(str(path if path is not None else DEFAULT_CONFIG))
    if listen:
        conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
    for item in overrides:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise ValueError(f"--set {item!r}: expected KEY=JSON5")
        conf.insert_json5(key, value)
    return conf


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m preimpact_nodes.router", description=__doc__.split("\n")[0])
    ap.add_argument("--zenoh-config", type=Path, default=None, help="zenoh configuration (router mode)")
    ap.add_argument("--listen", action="append", default=[], metavar="ENDPOINT", help="e.g. tcp/10.77.0.1:7447")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=JSON5", help="override one value")
    ap.add_argument("--max-wall-s", type=float, default=0.0, help="exit (status 4) after this long; 0 = never")
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    args = parser().parse_args(argv)
    try:
        conf = load(args.zenoh_config, args.listen, args.set)
        if '"router"' not in conf.get_json("mode"):
            raise ValueError(f'{args.zenoh_config or DEFAULT_CONFIG}: mode must be "router"')
        session = zenoh.open(conf)
    except (ValueError, zenoh.ZError, OSError) as e:
        print(f"error: {e}", file=sys.stderr)
        return EXIT_CONFIG
    stop = threading.Event()

    def on_signal(signum: int, frame: FrameType | None) -> None:
        stop.set()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    try:
        print(f"router ready {session.zid()} {conf.get_json('listen/endpoints')}", flush=True)
        return 0 if stop.wait(args.max_wall_s if args.max_wall_s > 0 else None) else EXIT_WALL
    finally:
        session.close()


if __name__ == "__main__":
    sys.exit(main())
