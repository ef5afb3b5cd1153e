"""A consumer of a lone node's output streams, in a process of its own (tests only).

    python -m tests.services.consumer ENDPOINT KEY [KEY ...]

A controller declares itself live only once its outputs have a consumer, or after
services.host.ROUTE_WAIT_S (5 s) without one. This process waits (bounded, 60 s) until
ENDPOINT accepts TCP, opens a peer session connected there, subscribes to every KEY and
stays until its stdin closes: a test that starts it beside the node skips that wait
without opening a zenoh session in the test's own process.
"""

from __future__ import annotations

import socket
import sys
import time


def main(argv: list[str]) -> int:
    endpoint, keys = argv[0], argv[1:]
    port = int(endpoint.rsplit(":", 1)[1])
    deadline = time.monotonic() + 60.0
    while time.monotonic() < deadline:
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=0.2):
                break
        except OSError:
            time.sleep(0.05)
    from services.session import SessionConfig, open_session

    s = open_session(SessionConfig(listen=("tcp/127.0.0.1:0",), connect=(endpoint,)))
    try:
        subs = [s.declare_subscriber(k, lambda _sample: None) for k in keys]
        print(f"subscribed to {len(subs)} keys", flush=True)
        sys.stdin.read()  # until the test closes our stdin (or ends us)
    finally:
        s.close()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
