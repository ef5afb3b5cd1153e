"""A robot bridge to start from: plain zenoh + msgpack, written from docs/bridge.md alone
(it imports no project code, so it can be copied to a robot's computer as it is).

The "robot" here is a stand-in: seven elastic joints without gravity and four wheels with
a velocity servo (`Toy`). To drive a real robot, replace `Toy` with your robot's driver:
`Toy.step(tau, omega)` applies one tick of commands, and `Bridge.publish` reads the
sensors it sends. Everything else (keys, encoding, the clock, the safe stop, the
announcements, the status reply) is the contract, and `wmm bridge check` tests it:

    python examples/toy_bridge.py                       # robot "default", tcp/127.0.0.1:7447
    wmm bridge check --yes                              # it is not the simulator: --yes, or confirm
    wmm up --without plant                              # the controllers against it

    python examples/toy_bridge.py --robot R --listen tcp/127.0.0.1:PORT [--mode realtime]

For the test suite it can also break the contract on purpose (`--break`, never on a
robot): no-token | bad-encoding | skip-ticks | late | drop-late | no-saturation |
no-safe-stop | no-latency-stop | latency-in-a-row | ignore-pause | wrong-src | no-announce.
`late` steps tick k with the command of tick k - 1; `latency-in-a-row` latches the latency
stop only on ARM_LATENCY_LATE_TICKS late ticks in a row (one timely tick restarts it);
`drop-late` drops every command that arrives after its tick (real time: the contract
applies it, the newest replacing the held one); `--version V` speaks contract version V
(`v` of every message it sends and accepts); `--relatch-resets N` answers the first N
resets by latching again at the reset's own tick (as a bridge whose command stream is still
stale at the reset does), announcing both.
"""

from __future__ import annotations

import argparse
import collections
import json
import math
import os
import threading
import time

import msgpack
import numpy as np
import zenoh

# --- the contract's constants (docs/bridge.md) ----------------------------------------
DT = 0.001  # one control tick [s]: tick k is t = k * DT
TAU_LIMIT = np.array([39.0, 39.0, 39.0, 39.0, 13.0, 13.0, 13.0])  # motor torque limits [N m] ("Limits")
WHEEL_LIMIT = 20.0  # wheel rate command limit [rad/s] ("Limits")
KP = np.array([400.0, 400.0, 400.0, 400.0, 150.0, 150.0, 150.0])  # hold law stiffness [N m/rad] ("The safe stop")
KD = np.array([20.0, 20.0, 20.0, 20.0, 8.0, 8.0, 8.0])  # hold law damping [N m s/rad]
K_F = np.array([16000.0] * 4 + [7100.0] * 3)  # joint spring stiffness [N m/rad] (the hold law's k_f)
HOLD_WINDOW_TICKS = 100  # the hold's set point: the mean of the newest 100 states ("The safe stop")
Q0 = [0.0, math.pi / 6, 0.0, math.pi / 2, 0.0, -math.pi / 6, 0.0]  # the `realistic` scenario's start [rad]
RESEND_DEPTH = 4  # states re-sent when the lockstep loop stalls ("Lockstep")
RESUME_TICKS = 50  # the blend from the hold back to the commands after a reset
STALE_TICKS = 50  # real time: a command stream older than this latches the safe stop
ARM_LATENCY_TICKS = 6  # real time: the arm torque older than this ...
ARM_LATENCY_WINDOW_TICKS = 500  # ... on ARM_LATENCY_LATE_TICKS of the newest this many ticks
ARM_LATENCY_LATE_TICKS = 490  # ... latches it too ("Latency")

# --- the stand-in robot: replace with your robot's driver ------------------------------
B = np.array([0.4] * 4 + [0.22] * 3)  # rotor inertia [kg m^2]
J = np.array([1.0] * 4 + [0.3] * 3)  # toy link inertia [kg m^2]
C = np.array([100.0] * 4 + [40.0] * 3)  # toy link damping [N m s/rad] (well damped)
F_V = np.array([3.7] * 4 + [4.35] * 3)  # motor viscous friction [N m s/rad] (Gen3)
WHEEL_TAU = 0.01  # wheel servo time constant [s]
FIELDS = {"pose": 3, "pose_stamp": 1, "wheel_angle": 4, "wheel_rate": 4, "theta": 7, "dtheta": 7, "tau_t": 7,
          "motor_current": 7, "ft_pp": 6, "ee_pose": 7}


def arr(a, broken: bool = False):
    """An array field on the wire: [shape, little-endian float64 bytes] (docs/bridge.md, "Encoding")."""
    a = np.asarray(a, dtype="<f8")
    return [list(a.shape), a.tolist() if broken else a.tobytes()]


class Toy:
    """Seven elastic joints (motor side phi, link side q, spring K_F) and four wheels."""

    def __init__(self) -> None:
        self.q = np.array(Q0)
        self.dq = np.zeros(7)
        self.phi = self.q.copy()
        self.dphi = np.zeros(7)
        self.w = np.zeros(4)
        self.wa = np.zeros(4)

    def step(self, tau: np.ndarray, omega: np.ndarray) -> None:
        """One tick with motor torques `tau` [N m] and wheel rate commands `omega` [rad/s]."""
        for _ in range(4):
            h = DT / 4
            spring = K_F * (self.phi - self.q)
            self.dphi += h * (tau - spring - F_V * self.dphi) / B
            self.dq += h * (spring - C * self.dq) / J
            self.phi += h * self.dphi
            self.q += h * self.dq
            self.w += h * (omega - self.w) / WHEEL_TAU
            self.wa += h * self.w


class Bridge:
    """The contract around the robot: zenoh keys, the clock, the safe stop, run control."""

    def __init__(self, args) -> None:
        self.a = args
        self.brk = args.brk
        self.robot = args.robot
        self.v = args.version
        self.relatch_left = args.relatch_resets
        self.toy = Toy()
        self.lock = threading.Lock()
        self.cmds = {"tau": {}, "w": {}}
        self.sent: collections.deque = collections.deque(maxlen=RESEND_DEPTH)  # the newest states, packed
        self.tick = 0
        self.paused = False
        self.stop = threading.Event()
        self.latched = False
        self.ramp = RESUME_TICKS  # ticks since the last reset (RESUME_TICKS: not blending)
        self.hold = None
        self.window = collections.deque(maxlen=HOLD_WINDOW_TICKS)  # the newest (phi, tau_t)
        self.remember()
        self.pipelined = args.schedule != "serial"
        conf = zenoh.Config()
        conf.insert_json5("mode", '"peer"')
        conf.insert_json5("listen/endpoints", json.dumps([args.listen]))
        conf.insert_json5("scouting/multicast/enabled", "false")
        conf.insert_json5("scouting/gossip/enabled", "false")
        conf.insert_json5("transport/unicast/lowlatency", "true")
        conf.insert_json5("transport/unicast/qos/enabled", "false")
        self.s = zenoh.open(conf)
        k = f"wmm/{self.robot}/"
        self.pub = self.s.declare_publisher(k + "plant/state", express=True)
        self.subs = [self.s.declare_subscriber(k + "cmd/arm/torque", lambda s: self.on_cmd("tau", "tau", s)),
                     self.s.declare_subscriber(k + "cmd/wheels/velocity", lambda s: self.on_cmd("w", "omega", s)),
                     self.s.declare_subscriber(k + "ctl/run", self.on_run)]
        self.qbl = self.s.declare_queryable(k + "status/plant", self.on_status)
        self.token = None if self.brk == "no-token" else self.s.liveliness().declare_token(k + "node/plant")
        self.progress = threading.Event()

    # --- wire ---------------------------------------------------------------------------
    def on_cmd(self, stream: str, field: str, sample) -> None:
        try:
            d = msgpack.unpackb(sample.payload.to_bytes(), raw=False)
            shape, data = d[field]
            v = np.frombuffer(data, dtype="<f8").reshape(shape)
            if d["v"] != self.v or not np.isfinite(v).all():
                return
        except Exception:  # a bad message is dropped
            return
        with self.lock:
            if self.brk == "drop-late" and int(d["tick"]) < self.tick:  # its tick already stepped
                return
            self.cmds[stream][int(d["tick"])] = v.copy()
            for old in [t for t in self.cmds[stream] if t < self.tick - 200]:
                del self.cmds[stream][old]
        self.progress.set()

    def on_run(self, sample) -> None:
        d = msgpack.unpackb(sample.payload.to_bytes(), raw=False)
        if d.get("src") == "plant":  # this bridge's own announcement
            return
        c = d.get("command")
        if c == "stop":
            self.stop.set()
        elif c in ("pause", "resume") and self.brk != "ignore-pause":
            self.paused = c == "pause"
            self.progress.set()
        elif c == "estop":
            self.latch(True)
        elif c == "reset":
            self.latch(False)

    def on_status(self, query) -> None:
        msg = {"v": self.v, "type": "node_status", "tick": self.tick, "t": self.tick * DT, "stamp_ns": time.time_ns(),
               "src": "plant", "node": "plant", "mode": self.a.mode, "rate_hz": 0.0, "pid": os.getpid(),
               "host": "toy", "counters": {"tick": self.tick, "paused": int(self.paused),
                                           "estop_latched": int(self.latched)}}
        query.reply(f"wmm/{self.robot}/status/plant", msgpack.packb(msg, use_bin_type=True))

    def publish(self) -> None:
        t = self.toy
        tick = self.tick
        if self.brk == "skip-ticks" and tick > 0 and tick % 100 == 0:
            tick += 1
        tau_t = K_F * (t.phi - t.q)
        # theta: the motor side, zeroed on the link angle at start (the toy starts unloaded, phi = q)
        vals = {"pose": np.zeros(3), "pose_stamp": [-1.0], "wheel_angle": t.wa, "wheel_rate": t.w, "theta": t.phi,
                "dtheta": t.dphi, "tau_t": tau_t, "motor_current": np.zeros(7), "ft_pp": np.zeros(6),
                "ee_pose": [0.6, 0.0, 0.9, 1.0, 0.0, 0.0, 0.0]}
        bad = self.brk == "bad-encoding"
        msg = {"v": self.v, "type": "plant_state", "tick": tick, "t": tick if bad else tick * DT,
               "stamp_ns": time.time_ns(), "src": "bridge" if self.brk == "wrong-src" else "plant"}
        msg.update({n: arr(v, bad) for n, v in vals.items()})
        raw = msgpack.packb(msg, use_bin_type=True)
        self.sent.append(raw)
        self.pub.put(raw)

    def resend(self) -> None:
        """A stalled lockstep loop: the newest RESEND_DEPTH states again, oldest first."""
        for raw in list(self.sent):
            self.pub.put(raw)

    def announce(self, on: bool, reason: str, tick: int) -> None:
        """Every latch and release of the safe stop, on ctl/run (docs/bridge.md, run_control)."""
        if self.brk == "no-announce":
            return
        msg = {"v": self.v, "type": "run_control", "tick": tick, "t": tick * DT, "stamp_ns": time.time_ns(),
               "src": "plant", "command": "estop" if on else "reset", "arg": reason}
        self.s.put(f"wmm/{self.robot}/ctl/run", msgpack.packb(msg, use_bin_type=True))

    # --- control ------------------------------------------------------------------------
    def latch(self, on: bool, reason: str = "e-stop") -> None:
        with self.lock:
            changed = on != self.latched
            relatch = changed and not on and self.relatch_left > 0
            if on and not self.latched:
                self.hold = self.hold_point()
            self.latched = on or relatch
            self.ramp = 0
            k = self.tick
            if relatch:
                self.relatch_left -= 1
                self.hold = self.hold_point()
        if changed:
            self.announce(on, reason if on else "", k)
        if relatch:
            self.announce(True, "stale command stream (at the reset tick)", k)

    def remember(self) -> None:
        """Keep the toy's motor side and spring torque for the hold's set point."""
        t = self.toy
        self.window.append((t.phi.copy(), K_F * (t.phi - t.q)))

    def hold_point(self) -> tuple[np.ndarray, np.ndarray]:
        """phi0, tau0 of a hold that starts now: the means over the window ("The safe stop")."""
        return (np.mean([phi for phi, _ in self.window], axis=0),
                np.mean([tau for _, tau in self.window], axis=0))

    def hold_tau(self) -> np.ndarray:
        t = self.toy
        phi0, tau0 = self.hold
        return tau0 + KP * (phi0 - t.phi) - KD * t.dphi

    def newest(self, stream: str, k: int):
        due = [j for j in self.cmds[stream] if j <= k]
        return (max(due), self.cmds[stream][max(due)]) if due else (None, None)

    def apply(self, k: int, tau, w) -> None:
        if self.latched or self.ramp < RESUME_TICKS:
            ht = self.hold_tau()
            if self.latched:
                tau, w = ht, np.zeros(4)
            else:
                self.ramp += 1
                a = self.ramp / RESUME_TICKS
                tau, w = ht + a * (tau - ht), a * w
        if self.brk != "no-saturation":
            tau = np.clip(tau, -TAU_LIMIT, TAU_LIMIT)
            w = np.clip(w, -WHEEL_LIMIT, WHEEL_LIMIT)
        self.toy.step(tau, w)
        self.remember()

    def wait_controllers(self) -> bool:
        need = {"platform", "arm", "admittance"}
        while not self.stop.is_set():
            live = {str(r.ok.key_expr).rsplit("/", 1)[-1]
                    for r in self.s.liveliness().get(f"wmm/{self.robot}/node/*", timeout=0.3) if r.ok is not None}
            if need <= live:
                return not self.stop.wait(0.3)
            self.stop.wait(0.05)
        return False

    def run(self) -> None:
        """Wait for the controllers' tokens, publish state 0, then step until `stop`."""
        if not self.wait_controllers():
            return
        self.publish()
        if self.a.mode == "lockstep":
            self.lockstep()
        else:
            self.realtime()

    def lockstep(self) -> None:
        """Lockstep (a simulator may wait, a robot may not): step tick k once both commands
        labelled k arrived; re-send the newest states after 1 s without progress."""
        last = time.monotonic()
        while not self.stop.is_set():
            with self.lock:
                k = self.tick
                kc = k - 1 if self.brk == "late" else k
                tau = self.cmds["tau"].get(kc) if kc >= 0 else np.zeros(7)
                wneed = not (self.pipelined and k == 0)
                w = self.cmds["w"].get(k) if wneed else np.zeros(4)
                ready = tau is not None and w is not None and not self.paused
                if ready:
                    self.apply(k, tau, w)
                    self.tick += 1
            if ready:
                self.publish()
                last = time.monotonic()
                continue
            if time.monotonic() - last > 1.0:
                self.resend()
                last = time.monotonic()
            self.progress.wait(0.001)
            self.progress.clear()

    def realtime(self) -> None:
        """Real time (a robot): step on this bridge's own 1 kHz clock with the newest command
        of each stream (zero-order hold); a stale stream latches the safe stop, and so does an
        arm torque later than ARM_LATENCY_TICKS on ARM_LATENCY_LATE_TICKS of the newest
        ARM_LATENCY_WINDOW_TICKS ticks."""
        while not self.stop.is_set():  # start-up: re-send state 0 until both streams answered
            with self.lock:
                ok = 0 in self.cmds["tau"] and (1 if self.pipelined else 0) in self.cmds["w"]
            if ok:
                break
            self.stop.wait(0.02)
            self.publish()
        t0 = time.monotonic()
        n = run = late_count = 0
        recent = collections.deque(maxlen=ARM_LATENCY_WINDOW_TICKS)  # released ticks: was the arm torque late
        while not self.stop.is_set():
            if self.paused:
                self.stop.wait(0.001)
                t0 = time.monotonic() - n * DT
                continue
            n += 1
            due = t0 + n * DT
            late = time.monotonic() - due
            if late > DT:  # this bridge missed its slot (a busy host): re-anchor, never catch up
                t0 += late
            while time.monotonic() < t0 + n * DT:
                time.sleep(0)
            with self.lock:
                k = self.tick
                jt, tau = self.newest("tau", k - 1 if self.brk == "late" else k)
                jw, w = self.newest("w", k)
                tau = np.zeros(7) if tau is None else tau
                w = np.zeros(4) if w is None else w
                age = k - min(jt if jt is not None else -10**9, jw if jw is not None else k)
                over = jt is not None and k - jt > ARM_LATENCY_TICKS
                if self.latched:  # a latch empties the count: held, the commands are not applied
                    recent.clear()
                    late_count = 0
                else:
                    late_count += over - (recent[0] if len(recent) == recent.maxlen else 0)
                    recent.append(over)
                run = run + 1 if over else 0
                counted = run if self.brk == "latency-in-a-row" else late_count
                stale = age > STALE_TICKS and self.brk != "no-safe-stop" and not self.latched
                late = (counted >= ARM_LATENCY_LATE_TICKS and self.brk not in ("no-safe-stop", "no-latency-stop")
                        and not self.latched and not stale)
                if stale or late:
                    self.hold = self.hold_point()
                    self.latched, self.ramp = True, 0
                self.apply(k, tau, w)
                self.tick += 1
            if stale or late:
                self.announce(True, "stale command stream" if stale else "late command stream: cmd/arm/torque", k)
            self.publish()


def main() -> None:
    p = argparse.ArgumentParser(description="a robot bridge with a stand-in robot (docs/bridge.md)")
    p.add_argument("--robot", default="default", help="key prefix wmm/<robot>/ (default %(default)s)")
    p.add_argument("--listen", default="tcp/127.0.0.1:7447",
                   help="the endpoint the controllers connect to (default %(default)s)")
    p.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep",
                   help="the controllers' --mode (default %(default)s)")
    p.add_argument("--schedule", default="delayed", help="the controllers' --schedule (default %(default)s)")
    p.add_argument("--break", dest="brk", default="", help="break the contract on purpose (tests only; see above)")
    p.add_argument("--version", type=int, default=2, help="the contract version spoken (v)")
    p.add_argument("--relatch-resets", type=int, default=0, help="latch again at the tick of the first N resets")
    b = Bridge(p.parse_args())
    try:
        b.run()
    except KeyboardInterrupt:  # Ctrl-C: leave like a run control "stop"
        pass
    finally:
        b.s.close()


if __name__ == "__main__":
    main()
