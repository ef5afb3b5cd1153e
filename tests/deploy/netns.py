"""Linux network namespaces joined by veth pairs, for the multi-host tests (root only).

    with Hosts(["r", "p", "c"], links=[("r", "p"), ("r", "c")]) as h:
        h.addr("p")["r"]            # the address of r on the p-r link, as seen from p
        h.popen("p", [...])         # a process inside namespace p

Every namespace is named wmm<pid>-<name> (unique to this test process); each link is a
veth pair created directly inside its two namespaces (nothing in the host's namespace) with
private addresses 10.<base>.<i>.1/24 and .2/24. `close` (also on error) kills the
processes started here (by their pid), deletes the namespaces (their veths go with them),
and checks that none is left.
"""

from __future__ import annotations

import os
import signal
import subprocess
import time


def _ip(*args: str) -> None:
    r = subprocess.run(["ip", *args], capture_output=True, text=True, timeout=20)
    if r.returncode != 0:
        raise RuntimeError(f"ip {' '.join(args)}: {r.stderr.strip() or r.returncode}")


def ours() -> list[str]:
    r = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True, timeout=20)
    return [ln.split()[0] for ln in r.stdout.splitlines() if ln.startswith(f"wmm{os.getpid()}-")]


class Hosts:
    def __init__(self, names: list[str], links: list[tuple[str, str]], base: int = 77) -> None:
        self.names, self.links, self.base = names, links, base
        self.ns = {n: f"wmm{os.getpid()}-{n}" for n in names}
        self.addrs: dict[str, dict[str, str]] = {n: {} for n in names}  # seen from a: address of b
        self.procs: list[subprocess.Popen] = []

    def __enter__(self) -> Hosts:
        try:
            for n in self.names:
                _ip("netns", "add", self.ns[n])
                _ip("-n", self.ns[n], "link", "set", "lo", "up")
            for i, (a, b) in enumerate(self.links, start=1):
                va, vb = f"v{i}{a}"[:15], f"v{i}{b}"[:15]
                _ip("link", "add", va, "netns", self.ns[a], "type", "veth", "peer", "name", vb, "netns", self.ns[b])
                ia, ib = f"10.{self.base}.{i}.1", f"10.{self.base}.{i}.2"
                _ip("-n", self.ns[a], "addr", "add", f"{ia}/24", "dev", va)
                _ip("-n", self.ns[b], "addr", "add", f"{ib}/24", "dev", vb)
                _ip("-n", self.ns[a], "link", "set", va, "up")
                _ip("-n", self.ns[b], "link", "set", vb, "up")
                self.addrs[a][b], self.addrs[b][a] = ib, ia
        except BaseException:
            self.close()
            raise
        return self

    def addr(self, frm: str) -> dict[str, str]:
        return self.addrs[frm]

    def popen(self, host: str, cmd: list[str], **kw) -> subprocess.Popen:
        p = subprocess.Popen(["ip", "netns", "exec", self.ns[host], *cmd], **kw)  # ip execs cmd: same pid
        self.procs.append(p)
        return p

    def stop_procs(self, timeout: float = 4.0) -> None:
        for p in self.procs:
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + timeout
        for p in self.procs:
            try:
                p.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=2)

    def close(self) -> None:
        self.stop_procs()
        errors = []
        for n in self.names:
            if self.ns[n] in ours():
                try:
                    _ip("netns", "del", self.ns[n])
                except RuntimeError as e:
                    errors.append(str(e))
        left = ours()
        if errors or left:
            raise RuntimeError(f"network namespaces left behind: {left} {errors}")

    def __exit__(self, *exc) -> None:
        self.close()
