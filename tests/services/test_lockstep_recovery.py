"""Lockstep recovers from a lost message: the clock master re-sends the newest state when
the loop stalls (services.clock.LockstepMaster), and every node answers a re-sent trigger
with the outputs of its last step, so the lost message is sent again. Transport-free: a
Router whose transport drops one message; the run must equal a lossless one bit for bit."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from services import keys
from services.clock import states_to_resend
from services.inprocess import run_lockstep
from services.nodes import NODE_NAMES, SCHEDULES, NodeConfig, make_node, schedule_fields
from services.routing import Router
from services.scheduler import LockstepScheduler

CFG = NodeConfig(duration=0.08)


def _cfg(schedule: str) -> NodeConfig:
    return replace(CFG, **schedule_fields(schedule))


def _run_losing(lost: set[tuple[str, int]], cfg: NodeConfig = CFG) -> tuple[list, int]:
    nodes = [make_node("plant", cfg, record=True)] + [make_node(n, cfg) for n in NODE_NAMES if n != "plant"]
    plant = nodes[0]
    todo = set(lost)

    def transport(out):
        keep = [(s, m) for s, m in out if (s, m.tick) not in todo]
        todo.difference_update((s, m.tick) for s, m in out)
        return keep

    scheds = [LockstepScheduler(n) for n in nodes]
    router = Router(scheds, transport)
    start = plant.start()
    router.put(start)
    resends = 0
    while True:
        router.drain()
        if plant.done or resends >= 20:
            break
        resends += 1  # stalled: what LockstepMaster does after --stale
        router.put([(keys.STATE, m) for m in states_to_resend(scheds[0], start)])
    return plant.truth_states, resends


@pytest.mark.parametrize("schedule", sorted(SCHEDULES))
@pytest.mark.parametrize("stream", [keys.STATE, keys.VELOCITY, keys.FORCE, keys.ARM_TORQUE, keys.WHEEL_TORQUE,
                                    keys.WHEEL_VELOCITY])
def test_one_lost_message_is_recovered_and_the_run_is_unchanged(stream, schedule):
    ref = run_lockstep(_cfg(schedule))["truth_states"]
    got, resends = _run_losing({(stream, 10)}, _cfg(schedule))
    assert len(got) == len(ref), f"stalled at tick {len(got) - 1} after {resends} re-sends"
    assert 1 <= resends <= 2
    for a, b in zip(got, ref, strict=True):
        assert np.array_equal(a.q, b.q) and np.array_equal(a.pose, b.pose)


@pytest.mark.parametrize("stream", [keys.VELOCITY, keys.FORCE, keys.WHEEL_TORQUE, keys.STATE])
def test_an_answer_to_the_initial_state_lost_at_start_up_is_recovered(stream):
    """A consumer whose subscription had not reached its producer yet misses tick 0 (seen on
    a loaded host: the admittance never got wheel torque 0 and the set stalled at tick 1)."""
    ref = run_lockstep(CFG)["truth_states"]
    got, resends = _run_losing({(stream, 0)})
    assert len(got) == len(ref), f"stalled at tick {len(got) - 1} after {resends} re-sends"
    assert np.array_equal(np.array([s.q for s in got]), np.array([s.q for s in ref]))


def test_messages_lost_on_two_streams_of_consecutive_ticks_are_recovered():
    ref = run_lockstep(CFG)["truth_states"]
    got, resends = _run_losing({(keys.FORCE, 20), (keys.VELOCITY, 21), (keys.ARM_TORQUE, 40)})
    assert len(got) == len(ref), f"stalled at tick {len(got) - 1} after {resends} re-sends"
    assert np.array_equal(np.array([s.q for s in got]), np.array([s.q for s in ref]))
