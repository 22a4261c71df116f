"""A client that listens where it is told, for tests that must run it on another host (a network
namespace): ``python -m tests.support.spy ENDPOINT ACL_DIR USER SECONDS [--tls DIR] --expr EXPR ...``

Each key expression gets a session of its own (a session's subscribers also receive what its other
subscribers bring in), and after SECONDS it prints one JSON line: how many samples each received.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import time
from pathlib import Path

from zenfdi.bus.zenoh_bus import ZenohBus, zenoh_config
from zenfdi.deployment import read_acl, tls_files


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("endpoint")
    parser.add_argument("acl")
    parser.add_argument("user")
    parser.add_argument("seconds", type=float)
    parser.add_argument("--tls")
    parser.add_argument("--expr", action="append", default=[])
    args = parser.parse_args()
    login = read_acl(Path(args.acl)).login(args.user)
    conf = zenoh_config("client", connect=[args.endpoint], login=login, tls=tls_files(args.tls, args.user))
    with contextlib.ExitStack() as stack:
        subscriptions = {}
        for expr in args.expr:
            bus = stack.enter_context(ZenohBus.open(conf, wait=10.0))
            subscriptions[expr] = bus.subscribe(expr, depth=100_000)
        time.sleep(args.seconds)
        print(json.dumps({expr: len(s.drain()) for expr, s in subscriptions.items()}), flush=True)


if __name__ == "__main__":
    main()
