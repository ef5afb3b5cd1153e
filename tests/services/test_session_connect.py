"""`wait_connected`: an observer asks the mesh only once its links are up (bounded)."""

from __future__ import annotations

import time

from services.launch import endpoint, free_port_base
from services.session import SessionConfig, open_session, wait_connected


def test_wait_connected_returns_the_peer_count_and_is_bounded():
    port = free_port_base(1)
    a = open_session(SessionConfig(listen=(endpoint(port),), gossip=False))
    b = open_session(SessionConfig(listen=("tcp/127.0.0.1:0",), connect=(endpoint(port),), connect_timeout_ms=2000,
                                   gossip=False))
    try:
        assert wait_connected(b, 1, timeout=5.0) == 1
        t0 = time.monotonic()
        assert wait_connected(b, 2, timeout=0.3) == 1  # a second peer never comes: back after the bound
        assert 0.25 <= time.monotonic() - t0 < 2.0
    finally:
        b.close()
        a.close()
