"""Which e-stop / reset on `ctl/run` the controllers act on.

Two kinds of sender speak of the safe stop: operators (CLI, dashboard), who ask the clock
master to latch or release it, and the clock master itself (the plant or a robot bridge,
src "plant"), which announces every latch and release with its tick, whatever caused it
(docs/bridge.md, "The safe stop"). The two reach a controller over different zenoh paths,
so in no fixed order: an operator's reset can arrive after the master has latched again
(a stream still stale at the reset tick). A controller that acted on that reset would let
its reference run while the robot is held, and the next real release would lunge.

So once the master has announced anything, its announcements alone drive the controllers;
operators' commands reach them only from a master that never announces (a bridge that
does not implement the announcements: the stop still holds the robot, the reference
resumes from where the operator's commands put it).
"""

from __future__ import annotations

from dataclasses import dataclass

PLANT = "plant"  # the clock master's node name (the plant or a robot bridge), its announcements' src
# The safe stop's two timings, defined here only (tests/services/test_safety_constants.py):
STALE_TICKS = 50  # real time: a command stream older than this latches the stop (50 ms at 1 kHz)
RESUME_TICKS = 50  # after a reset, the applied commands blend from the hold over 50 ms (no jump)
# Real time: the arm torque held older than LATENCY_TICKS on LATENCY_LATE_TICKS of the newest
# LATENCY_WINDOW_TICKS ticks latches the stop too, from the clock's start. The arm law holds 6
# ticks of torque latency and not 7 (in process, `python -m faultsuite.torque_delay`: 6 ticks
# 9e-5 rad off the undelayed run after 20 s; 7 ticks 0.0016 rad after 6 s and 0.71 rad at the
# torque limits after 10 s); below the stale limit that went uncaught. 500 ticks: a loaded
# host's own lateness at 1 kHz ran 44-93 ticks in a row over the limit (and past 100 once) with
# the arm on track; held for 500 ticks, 20 / 30 / 49 ticks late the arm is 21 / 35 / 65 mrad
# off (in process, from rest). 490 of them, not all: a stall of the host running the clock
# lets the commands catch up, and the few timely ticks after it (about LATENCY_TICKS + 1 per
# timely command) restarted a run of 500 in a row (latched at ticks 613, 826 and 970 instead
# of 507). Not fewer: fault-free sets at 1x on a slow 2-core VM held the torque late on up
# to 450 of 500 ticks, and 450 latched one in 8 (docs/decisions.md 51).
LATENCY_TICKS = 6
LATENCY_WINDOW_TICKS = 500
LATENCY_LATE_TICKS = 490


@dataclass
class SafeStopFollower:
    """Maps one e-stop / reset message to the controllers' `safe_stop(latched, t_latch)`.

    Attributes:
        master_announces: an announcement of the clock master has been seen.
    """

    master_announces: bool = False

    def follow(self, src: str, command: str, t: float) -> tuple[bool, float | None] | None:
        """(latched, t_latch) for `Node.safe_stop`, or None: the controllers ignore it.

        Args:
            src: the message's sender; command: "estop" or "reset"; t: its time [s] (the
                latch time in the master's estop announcement).
        """
        latched = command == "estop"
        if src == PLANT:
            self.master_announces = True
            return latched, (t if latched else None)
        if self.master_announces:
            return None
        return latched, None  # an operator's e-stop: "now"
