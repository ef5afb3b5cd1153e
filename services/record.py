"""Recording every wmm key expression to MCAP, and re-publishing a recording.

MCAP layout (docs/bridge.md "Recording and replay"): one channel per key expression
(topic = the full key, e.g. ``wmm/default/plant/state``), ``message_encoding`` "msgpack"
(the payload exactly as it crossed zenoh, services.messages), no schema (schema id 0),
zstd-compressed chunks; ``log_time`` is the recorder's wall clock at arrival [ns],
``publish_time`` the sender's ``stamp_ns`` when the payload carries one. Operator inputs
(gain updates, ``ctl/run``) are ordinary samples under the prefix and are recorded too.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import msgpack
import zenoh
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

PROFILE = "wmm"  # MCAP header profile


def _stamp(payload: bytes) -> int | None:
    try:
        d = msgpack.unpackb(payload, raw=False, strict_map_key=False)
        s = d.get("stamp_ns") if isinstance(d, dict) else None
        return s if isinstance(s, int) and s > 0 else None
    except Exception:  # not a wmm message: recorded as it is
        return None


class McapFile:
    """An MCAP file of wmm samples: one channel per key, msgpack, zstd (the layout above)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.f = open(self.path, "wb")
        self.w = Writer(self.f, compression=CompressionType.ZSTD)
        self.w.start(profile=PROFILE, library="wmm-vdc")
        self.channels: dict[str, int] = {}
        self.seq: dict[str, int] = {}
        self.counts: dict[str, int] = {}

    def write(self, key: str, data: bytes, ns: int) -> None:
        """One sample: its full key, the payload as it crossed zenoh, its log time [ns]."""
        ch = self.channels.get(key)
        if ch is None:
            ch = self.channels[key] = self.w.register_channel(topic=key, message_encoding="msgpack", schema_id=0)
            self.seq[key] = 0
        self.seq[key] += 1
        self.counts[key] = self.counts.get(key, 0) + 1
        self.w.add_message(ch, log_time=ns, data=data, publish_time=_stamp(data) or ns, sequence=self.seq[key])

    def close(self) -> dict[str, int]:
        """Write the summary and close; the message count per key."""
        self.w.finish()
        self.f.close()
        return dict(self.counts)


class McapRecorder:
    """Subscribes to ``wmm/<robot>/**`` and writes every sample to an MCAP file.

    Samples are queued by the zenoh callback and written by one thread (the callback
    never waits on the file).
    """

    def __init__(self, session: zenoh.Session, robot: str, path: str | Path) -> None:
        self.file = McapFile(path)
        self.path = self.file.path
        self.q: deque[tuple[str, bytes, int]] = deque()
        self.stop = threading.Event()
        self.sub = session.declare_subscriber(f"wmm/{robot}/**", self._cb)
        self.thread = threading.Thread(target=self._loop, name="mcap-writer", daemon=True)
        self.thread.start()

    def _cb(self, sample: zenoh.Sample) -> None:
        self.q.append((str(sample.key_expr), sample.payload.to_bytes(), time.time_ns()))

    def _loop(self) -> None:
        while True:
            while self.q:
                self.file.write(*self.q.popleft())
            if self.stop.is_set():
                return
            time.sleep(0.01)

    def close(self) -> dict[str, int]:
        """Flush, write the summary, close the file; the message count per key."""
        try:
            self.sub.undeclare()
        except Exception:  # zenoh may be closing
            pass
        self.stop.set()
        self.thread.join(timeout=10.0)
        while self.q:
            self.file.write(*self.q.popleft())
        return self.file.close()


@dataclass(frozen=True)
class Recorded:
    topic: str
    log_time: int
    data: bytes


def read_mcap(path: str | Path, topics: Callable[[str], bool] | None = None) -> Iterator[Recorded]:
    """The messages of a recording in log-time order (optionally only the topics accepted)."""
    with open(path, "rb") as f:
        r = make_reader(f)
        for _, ch, msg in r.iter_messages(log_time_order=True):
            if topics is None or topics(ch.topic):
                yield Recorded(ch.topic, msg.log_time, msg.data)


def retarget(topic: str, robot: str | None) -> str:
    """``wmm/<old>/rest`` -> ``wmm/<robot>/rest`` (None: unchanged)."""
    if robot is None:
        return topic
    parts = topic.split("/", 2)
    return f"wmm/{robot}/{parts[2]}" if len(parts) == 3 and parts[0] == "wmm" else topic


def replay(session: zenoh.Session, path: str | Path, speed: float = 1.0, robot: str | None = None,
           topics: Callable[[str], bool] | None = None, stop: threading.Event | None = None) -> dict[str, int]:
    """Re-publish a recording: at `speed` x the recorded pace (0: as fast as possible)."""
    pubs: dict[str, zenoh.Publisher] = {}
    counts: dict[str, int] = {}
    t0_rec = t0_wall = None
    for m in read_mcap(path, topics):
        if stop is not None and stop.is_set():
            break
        if speed > 0:
            if t0_rec is None:
                t0_rec, t0_wall = m.log_time, time.monotonic_ns()
            due = t0_wall + (m.log_time - t0_rec) / speed  # type: ignore[operator]
            delay = (due - time.monotonic_ns()) / 1e9
            if delay > 0:
                time.sleep(delay)
        key = retarget(m.topic, robot)
        pub = pubs.get(key)
        if pub is None:
            pub = pubs[key] = session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)
        pub.put(m.data)
        counts[key] = counts.get(key, 0) + 1
    return counts
