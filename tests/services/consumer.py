"""A consumer of a lone node's output streams, in a process of its own (tests only).

    python -m tests.services.consumer ROBOT ENDPOINT STREAM [STREAM ...]

A controller declares itself live only once its outputs have a consumer, or after
services.host.ROUTE_WAIT_S (5 s) without one. This process opens `consumer_session`
(tests/services/conftest.py: once ENDPOINT listens, bounded at 60 s) and stays until its
stdin closes: a test that starts it beside the node skips that wait without opening a zenoh
session in the test's own process.
"""

from __future__ import annotations

import sys


def main(argv: list[str]) -> int:
    from tests.services.conftest import consumer_session

    robot, endpoint, streams = argv[0], argv[1], argv[2:]
    s = consumer_session(robot, endpoint, streams, timeout=60.0)
    try:
        print(f"subscribed to {len(streams)} streams", flush=True)
        sys.stdin.read()  # until the test closes our stdin (or ends us)
    finally:
        s.close()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
