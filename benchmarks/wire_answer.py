"""The answering process of `wmm bench wire` (benchmarks.wire.pong), started by the bench:
`python -m benchmarks.wire_answer ENDPOINT PREFIX LOWLATENCY` (LOWLATENCY: 1 or 0)."""

from __future__ import annotations

import sys

from benchmarks.wire import pong

if __name__ == "__main__":
    if len(sys.argv) != 4 or sys.argv[3] not in ("0", "1"):
        print("usage: python -m benchmarks.wire_answer ENDPOINT PREFIX LOWLATENCY(0|1)", file=sys.stderr)
        sys.exit(2)
    sys.exit(pong(sys.argv[1], sys.argv[2], sys.argv[3] == "1"))
