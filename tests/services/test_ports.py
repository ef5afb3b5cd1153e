"""Free port ranges for the process tests: free, and out of the kernel's ephemeral range."""

import contextlib
import socket

import pytest

from services.ports import ephemeral_low, free_port_base


def test_port_ranges_are_free_and_below_the_ephemeral_range():
    """An outgoing connection takes its local port from the ephemeral range at any moment;
    a range picked there can be lost between the check and the node's bind."""
    low = ephemeral_low()
    for n in (1, 4, 8):
        base = free_port_base(n)
        assert 20000 <= base and base + n <= low, (base, n, low)
        with contextlib.ExitStack() as stack:  # every port of the range takes a listener
            for p in range(base, base + n):
                stack.enter_context(socket.create_server(("127.0.0.1", p)))


def test_no_room_is_a_clear_error():
    with pytest.raises(RuntimeError, match="no room for 8 ports"):
        free_port_base(8, lo=30000, hi=30004)
