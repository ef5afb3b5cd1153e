"""Transport-free scheduling: lockstep matching and pause, the real-time plant clock
(on-time / late / missed, hold-back of pipelined commands, safe stop and the resume ramp),
the real-time controller trigger, and the delayed schedule's one-tick torque delay."""

from __future__ import annotations

import numpy as np
import pytest

from services import keys
from services.clock import RealtimePlantClock
from services.inprocess import InProcessBus, run_lockstep
from services.messages import ArmTorque, VelocityElementMsg, WheelTorque, WheelVelocity
from services.nodes import NodeConfig, schedule_fields
from services.nodes.plant import PlantNode
from services.scheduler import LockstepScheduler, RealtimeScheduler

from .doubles import DoublePlant, make_node

DT = 1e-3


def _nodes(cfg: NodeConfig):
    return [make_node("plant", cfg, record=True)] + [make_node(n, cfg) for n in ("platform", "arm", "admittance")]


class _Recorder:
    """Wraps a DoublePlant and keeps every command it was stepped with."""

    def __init__(self) -> None:
        self.p = DoublePlant()
        self.tau: list[np.ndarray] = []
        self.omega: list[np.ndarray] = []

    def reset(self):
        return self.p.reset()

    def step(self, cmd):
        self.tau.append(np.array(cmd.tau_arm))
        self.omega.append(np.array(cmd.wheel_velocity))
        return self.p.step(cmd)


def test_lockstep_result_does_not_depend_on_arrival_order():
    """Deliver every message in a random order (seeded): the plant states are identical."""
    cfg = NodeConfig(duration=0.2)
    ref = run_lockstep(cfg, nodes=_nodes(cfg))["states"]
    nodes = _nodes(cfg)
    bus = InProcessBus(nodes)
    rng = np.random.default_rng(3)
    bus.publish(nodes[0].start())
    while bus.queue:  # pop a random pending message each time instead of FIFO
        i = int(rng.integers(len(bus.queue)))
        bus.queue.rotate(-i)
        stream, m = bus.queue.popleft()
        for sched in bus.routes.get(stream, ()):
            out = sched.offer(stream, m)
            if out:
                bus.publish(out)
    got = nodes[0].states
    assert [s.tick for s in got] == [s.tick for s in ref]
    assert all(a.theta.tobytes() == b.theta.tobytes() for a, b in zip(got, ref, strict=True))


def test_lockstep_pause_buffers_inputs_and_resume_continues_identically():
    cfg = NodeConfig(duration=0.1)
    ref = run_lockstep(cfg, nodes=_nodes(cfg))["states"]
    nodes = _nodes(cfg)
    bus = InProcessBus(nodes)
    plant_sched = bus.scheds["plant"]
    bus.publish(nodes[0].start())
    bus.run(until=lambda: nodes[0].tick >= 40)
    assert plant_sched.set_paused(True) == []
    bus.run()  # everything pending is delivered, but the plant does not step
    assert nodes[0].tick == 40 or nodes[0].tick == 41
    paused_at = nodes[0].tick
    bus.run()
    assert nodes[0].tick == paused_at
    bus.publish(plant_sched.set_paused(False))
    bus.run()
    got = nodes[0].states
    assert len(got) == len(ref)
    assert all(a.theta.tobytes() == b.theta.tobytes() for a, b in zip(got, ref, strict=True))


@pytest.mark.parametrize("schedule", ["serial", "pipelined", "delayed"])
def test_schedules_apply_the_documented_command_ticks(schedule):
    """Record the torque the plant applies at tick k and compare with the arm's answer to
    each state: same tick (serial, pipelined) or the previous one (delayed)."""
    cfg = NodeConfig(duration=0.05, **schedule_fields(schedule))
    rec = _Recorder()
    nodes = [PlantNode(cfg, plant=rec, record=True)] + [make_node(n, cfg) for n in ("platform", "arm", "admittance")]
    answers: dict[int, np.ndarray] = {}
    arm = nodes[2]
    step = arm.step

    def spy(k, inputs):
        out = step(k, inputs)
        answers[k] = next(m.tau for s, m in out if s == keys.ARM_TORQUE and m.tick >= k)
        return out

    arm.step = spy
    run_lockstep(cfg, nodes=nodes)
    delay = 1 if schedule == "delayed" else 0
    for k in range(5, 50):
        np.testing.assert_array_equal(rec.tau[k], answers[k - delay])
    if delay:
        np.testing.assert_array_equal(rec.tau[0], answers[0])  # tick 0: the boundary answer


def _clock(answers=None, stale_ticks=5, resume_ticks=10, startup_ticks=0, **latency):
    cfg = NodeConfig(duration=1.0)
    rec = _Recorder()
    node = PlantNode(cfg, plant=rec)
    node.start()
    return RealtimePlantClock(node, answers or {keys.ARM_TORQUE: 0, keys.WHEEL_VELOCITY: 1},
                              stale_ticks=stale_ticks, resume_ticks=resume_ticks, startup_ticks=startup_ticks,
                              startup_stale_ticks=20, **latency), rec


def test_realtime_clock_tolerates_a_slow_start_but_not_a_stall_after_it():
    """A gap longer than the limit during the first startup_ticks only holds; the same gap
    after them latches the safe stop."""
    clock, rec = _clock(stale_ticks=5, startup_ticks=30)
    for k in range(12):  # ticks 0..11 without any arm torque: 12 > 5, but < 20 (start-up)
        clock.on_command(keys.WHEEL_VELOCITY, _omega(k + 1, 1.0), 0)
        clock.step()
    assert not clock.node.estop_latched
    for _ in range(25):  # commands flow until tick 36, past the start-up window
        k = clock.node.tick
        clock.on_command(keys.ARM_TORQUE, _tau(k, 0.5), 0)
        clock.on_command(keys.WHEEL_VELOCITY, _omega(k + 1, 1.0), 0)
        clock.step()
    assert not clock.node.estop_latched
    for _ in range(7):  # 7 ticks of silence after start-up: latched
        clock.step()
    assert clock.node.estop_latched


def test_the_realtime_master_starts_its_clock_only_once_the_pipelined_stream_answered_too():
    """The wall clock starts once every stream answered state 0: the arm's torque of tick 0
    and the pipelined wheel velocity of tick 1. With the torque alone it still waits (the
    start-up stale limit would otherwise latch the stop while the wheel chain's first step
    runs)."""
    import threading
    import types

    from services.clock import RealtimeMaster
    from services.host_api import ClockLinks, RunState

    clock, _ = _clock()
    stop = threading.Event()
    links = ClockLinks(lock=threading.RLock(), stop=stop, emit=lambda out: None, publish=lambda out: out,
                       end_run=lambda: None)
    cfg = types.SimpleNamespace(robot="r", mode="realtime", pace=1.0, stale_s=1.0, max_samples=100)
    master = RealtimeMaster(clock.node, clock, RunState(), links, cfg)
    started: list[bool] = []
    t = threading.Thread(target=lambda: started.append(master._await_first_answers()), daemon=True)
    t.start()
    clock.on_command(keys.ARM_TORQUE, _tau(0, 0.5), 0)
    t.join(0.3)
    assert t.is_alive(), "the clock started before the pipelined wheel velocity answered state 0"
    clock.on_command(keys.WHEEL_VELOCITY, _omega(1, 1.0), 0)
    t.join(2.0)
    assert started == [True]
    stop.set()


def _tau(k, v):
    return ArmTorque.make(k, k * DT, "t", tau=np.full(7, float(v)))


def _omega(k, v):
    return WheelVelocity.make(k, k * DT, "t", omega=np.full(4, float(v)))


def test_realtime_clock_counts_on_time_late_missed_and_holds_back_future_commands():
    clock, rec = _clock()
    clock.on_command(keys.ARM_TORQUE, _tau(0, 1.0), 0)
    clock.on_command(keys.WHEEL_VELOCITY, _omega(1, 9.0), 0)  # pipelined: meant for tick 1
    clock.step()  # tick 0
    np.testing.assert_array_equal(rec.tau[0], 1.0)
    np.testing.assert_array_equal(rec.omega[0], 0.0)  # the tick-1 command is not used early
    clock.on_command(keys.ARM_TORQUE, _tau(1, 2.0), 0)
    clock.step()  # tick 1
    np.testing.assert_array_equal(rec.omega[1], 9.0)
    np.testing.assert_array_equal(rec.tau[1], 2.0)
    clock.step()  # tick 2: no arm torque for 2 -> held (ZOH), and it arrives late afterwards
    np.testing.assert_array_equal(rec.tau[2], 2.0)
    clock.on_command(keys.ARM_TORQUE, _tau(2, 3.0), 0)
    clock.step()  # tick 3: never arrives -> missed
    summ = clock.summary()[keys.ARM_TORQUE]
    assert (summ["on_time"], summ["late"], summ["missed"]) == (2, 1, 1)
    np.testing.assert_array_equal(rec.tau[3], 3.0)  # the late command still beats an older hold


def test_realtime_clock_safe_stop_latches_until_reset_then_ramps():
    """A stale arm stream latches the hold: fresh commands alone do not release it; after
    an explicit reset they are blended in over resume_ticks, so no tick-to-tick jump exceeds
    the step / resume_ticks (plus the hold's own motion), and the fresh command is applied
    exactly at the end of the ramp."""
    clock, rec = _clock(stale_ticks=5, resume_ticks=10)
    for k in range(3):
        clock.on_command(keys.ARM_TORQUE, _tau(k, 0.5), 0)
        clock.on_command(keys.WHEEL_VELOCITY, _omega(k + 1, 2.0), 0)
        clock.step()
    for _ in range(10):  # silence: stale after 5 ticks of age
        clock.step()
    assert clock.summary()[keys.ARM_TORQUE]["stale_events"] == 1
    assert clock.node.estop_latched and "cmd/arm/torque" in clock.node.latched_by
    np.testing.assert_array_equal(rec.omega[-1], 0.0)  # wheels stopped
    hold = rec.tau[-1].copy()

    def feed(n: int) -> None:
        for _ in range(n):
            k = clock.node.tick
            clock.on_command(keys.ARM_TORQUE, _tau(k, 20.0), 0)
            clock.on_command(keys.WHEEL_VELOCITY, _omega(k + 1, 4.0), 0)
            clock.step()

    feed(5)  # fresh commands: still latched, still holding
    assert clock.node.estop_latched
    assert np.abs(np.array(rec.tau[-5:]) - hold).max() < 0.5 and not np.array(rec.omega[-5:]).any()
    clock.node.latch_estop(False, "test reset")
    feed(15)
    applied = np.array(rec.tau[-16:])
    jumps = np.abs(np.diff(applied, axis=0)).max()
    assert jumps <= np.abs(20.0 - hold).max() / 10 + 0.5, jumps
    np.testing.assert_array_equal(rec.tau[-1], 20.0)  # ramp done: the command itself
    w = np.array(rec.omega[-15:])[:, 0]
    np.testing.assert_allclose(w[:11], [0.4 * i for i in range(1, 11)] + [4.0], atol=1e-12)


def _feed(clock, lag: int, n: int, timely_at=()) -> list[bool]:
    """n ticks: the arm torque of tick k - lag each tick (that of k itself on ticks in
    `timely_at`), the wheels on time. Returns whether the stop was latched after each step."""
    latched = []
    for _ in range(n):
        k = clock.node.tick
        clock.on_command(keys.ARM_TORQUE, _tau(k if k in timely_at else max(k - lag, 0), 0.5), 0)
        clock.on_command(keys.WHEEL_VELOCITY, _omega(k + 1, 1.0), 0)
        clock.step()
        latched.append(clock.node.estop_latched)
    return latched


def _first_latch(lag: int, n: int, timely_at, limit: int, window: int, late: int) -> int | None:
    """The oracle: the tick at which `late` of the newest `window` ticks held a torque older
    than `limit`, from the ticks fed as `_feed` feeds them (the newest tick <= k is held)."""
    newest, over = -1, []
    for k in range(n):
        newest = max(newest, k if k in timely_at else max(k - lag, 0))
        over.append(k - newest > limit)
        if sum(over[-window:]) >= late:
            return k
    return None


def test_realtime_clock_latches_when_the_arm_torque_stays_later_than_its_limit():
    """The arm torque `lag` ticks old on every tick, far below the stale limit: at the limit
    it runs on; over it the stop latches on the tick where `late` of the newest `window`
    ticks held a torque over the limit, as counted independently; a timely command now and
    then (one covers 4 ticks: it stays the newest until the lagged ones pass it) breaks
    every run short of the window, and the stop still latches (the run of late ticks in a
    row would have restarted at each). A latch empties the count: still late after the
    reset, the stop latches again on the `late`-th late tick. The wheel stream, on time, has
    no latency limit."""
    lim, window, late = 3, 20, 16
    clock, _ = _clock(stale_ticks=50, latency_ticks={keys.ARM_TORQUE: lim}, latency_window_ticks=window,
                      latency_late_ticks=late)
    assert not any(_feed(clock, lim, 60))  # at the limit: runs on
    summ = clock.summary()[keys.ARM_TORQUE]
    assert summ["late_run_max_ticks"] == summ["late_in_window_max_ticks"] == 0

    clock, _ = _clock(stale_ticks=50, latency_ticks={keys.ARM_TORQUE: lim}, latency_window_ticks=window,
                      latency_late_ticks=late)
    timely = set(range(0, 200, 15))  # 4 ticks within the limit of every 15: 11 late in a row at most
    latched = _feed(clock, 8, 200, timely)
    due = _first_latch(8, 200, timely, lim, window, late)
    assert due is not None and latched.index(True) == due, (latched.index(True) if any(latched) else None, due)
    assert clock.node.latched_by.startswith("late command stream: cmd/arm/torque"), clock.node.latched_by
    summ = clock.summary()
    assert summ[keys.ARM_TORQUE]["late_run_max_ticks"] == 11 < window  # never a run of the window
    assert summ[keys.ARM_TORQUE]["late_in_window_max_ticks"] >= late
    assert summ[keys.ARM_TORQUE]["latency_events"] == 1 and summ[keys.ARM_TORQUE]["stale_events"] == 0
    assert "latency_limit_ticks" not in summ[keys.WHEEL_VELOCITY]
    _feed(clock, 8, window)  # held: late on every tick, not counted
    clock.node.latch_estop(False, "test reset")
    latched = _feed(clock, 8, 2 * window)  # still late: counted from the reset
    assert latched.index(True) == late - 1, latched
    assert clock.summary()[keys.ARM_TORQUE]["latency_events"] == 2
    clock.node.latch_estop(False, "test reset")
    assert not any(_feed(clock, 0, 3 * window))  # timely again: no latch


def test_realtime_clock_runs_on_while_the_late_ticks_stay_below_the_count():
    """A timely command every 10 ticks keeps 4 of every 10 within the limit: 12 of any 20
    late, short of 16, for good."""
    clock, _ = _clock(stale_ticks=50, latency_ticks={keys.ARM_TORQUE: 3}, latency_window_ticks=20,
                      latency_late_ticks=16)
    assert not any(_feed(clock, 8, 300, set(range(0, 300, 10))))
    summ = clock.summary()[keys.ARM_TORQUE]
    assert summ["late_run_max_ticks"] == 6 and summ["late_in_window_max_ticks"] == 12, summ


def test_the_latency_count_must_fit_its_window():
    node = type("N", (), {"ports": ()})()
    with pytest.raises(ValueError, match="late ticks <= window ticks"):
        RealtimePlantClock(node, {keys.ARM_TORQUE: 0}, latency_window_ticks=10, latency_late_ticks=11)


def test_realtime_clock_counts_the_late_ticks_in_the_start_up_window_too():
    """Late from the first tick, the count starts at tick 4 (the command of tick 0 held, 4
    old): the stop latches on its 10th late tick, 13, inside the start-up window (40 ticks,
    whose stale limit, 20, is not reached)."""
    clock, _ = _clock(stale_ticks=50, startup_ticks=40, latency_ticks={keys.ARM_TORQUE: 3}, latency_window_ticks=10,
                      latency_late_ticks=10)
    for _ in range(80):
        k = clock.node.tick
        clock.on_command(keys.ARM_TORQUE, _tau(max(k - 5, 0), 0.5), 0)
        clock.on_command(keys.WHEEL_VELOCITY, _omega(k + 1, 1.0), 0)
        clock.step()
        if clock.node.estop_latched:
            break
    assert clock.node.estop_latched and clock.node.latched_at == 13, clock.node.latched_at
    assert clock.node.latched_by.startswith("late command stream"), clock.node.latched_by


def test_realtime_trigger_uses_the_lagged_velocity_element_even_when_a_newer_one_is_there():
    cfg = NodeConfig(duration=1.0)
    arm = make_node("arm", cfg)
    seen: list[int] = []
    step = arm.step
    arm.step = lambda k, inputs: (seen.append(inputs[keys.VELOCITY].tick), step(k, inputs))[1]
    sched = RealtimeScheduler(arm)
    plant = PlantNode(cfg, plant=DoublePlant())
    state = plant.start()[0][1]
    z6, z7 = np.zeros(6), np.zeros(7)
    for j in (-1, 0, 1):
        sched.offer(keys.VELOCITY, VelocityElementMsg.make(j, 0.0, "p", V=z6, V_r=z6, dV_r=z6, q_r=z7, dq_r=z7,
                                                           ddq_r=z7))
    sched.offer(keys.STATE, state)  # tick 0 -> velocity -1 (lag 1), although 0 and 1 are there
    assert seen == [-1]


def test_lockstep_scheduler_resends_last_outputs_on_a_duplicate_trigger():
    cfg = NodeConfig(duration=1.0)
    adm = make_node("admittance", cfg)
    sched = LockstepScheduler(adm)
    first = sched.offer(keys.WHEEL_TORQUE, WheelTorque.make(0, 0.0, "p", tau=np.ones(4)))
    again = sched.offer(keys.WHEEL_TORQUE, WheelTorque.make(0, 0.0, "p", tau=np.ones(4)))
    assert len(first) == 1 and again == first and sched.steps == 1


def test_the_clock_master_counts_a_repeated_trigger_but_does_not_answer_it():
    """Else a stalled loop echoes: the plant re-answers a repeated torque with the state,
    the arm re-answers that state with the torque, and so on while the ticks are kept."""
    cfg = NodeConfig(duration=1.0)
    plant = make_node("plant", cfg)
    sched = LockstepScheduler(plant)
    plant.start()
    sched.offer(keys.ARM_TORQUE, ArmTorque.make(0, 0.0, "arm", tau=np.zeros(7)))
    sched.offer(keys.WHEEL_VELOCITY, WheelVelocity.make(0, 0.0, "admittance", omega=np.zeros(4)))
    assert sched.steps == 1 and sched.sent  # stepped, its outputs kept for the re-send timer
    again = sched.offer(keys.ARM_TORQUE, ArmTorque.make(0, 0.0, "arm", tau=np.zeros(7)))
    assert again == [] and sched.duplicates == 1 and sched.steps == 1


def test_realtime_node_follows_a_trigger_stream_that_resumes_far_ahead_but_not_one_message():
    """A producer restarted seconds later publishes ticks far beyond the window: after
    REANCHOR_RUN consecutive ticks the node steps on them again (before, the admittance
    refused a restarted platform for good and the safe stop re-latched at reset). A single
    far-future message, as the fuzz case sends, stays refused."""
    from services.scheduler import REALTIME_WINDOW, REANCHOR_RUN

    sched = RealtimeScheduler(make_node("admittance", NodeConfig(duration=10.0)))
    for k in range(5):
        assert sched.offer(keys.WHEEL_TORQUE, WheelTorque.make(k, k * DT, "platform", tau=np.ones(4)))
    far = 4 + REALTIME_WINDOW + 1000
    assert sched.offer(keys.WHEEL_TORQUE, WheelTorque.make(10**6, 0.0, "platform", tau=np.ones(4))) == []
    outs = [sched.offer(keys.WHEEL_TORQUE, WheelTorque.make(far + i, 0.0, "platform", tau=np.ones(4)))
            for i in range(REANCHOR_RUN + 3)]
    assert all(o == [] for o in outs[:REANCHOR_RUN - 1]) and all(outs[REANCHOR_RUN - 1:])
    assert sched.too_early == REANCHOR_RUN and sched.reanchored == 1 and sched.steps == 5 + 4


def test_realtime_node_answers_a_repeated_state_of_its_last_step_again():
    """The plant re-sends state 0 until every command stream answered it; a node that
    already stepped on it answers with the same outputs (a consumer that subscribed late
    gets them), and a repeat of an older tick stays refused."""
    sched = RealtimeScheduler(make_node("admittance", NodeConfig(duration=1.0)))
    first = sched.offer(keys.WHEEL_TORQUE, WheelTorque.make(0, 0.0, "platform", tau=np.ones(4)))
    again = sched.offer(keys.WHEEL_TORQUE, WheelTorque.make(0, 0.0, "platform", tau=np.ones(4)))
    assert first and again == first and sched.steps == 1 and sched.repeats == 1
    sched.offer(keys.WHEEL_TORQUE, WheelTorque.make(1, DT, "platform", tau=np.ones(4)))
    assert sched.offer(keys.WHEEL_TORQUE, WheelTorque.make(0, 0.0, "platform", tau=np.ones(4))) == []
    assert sched.too_late == 1 and sched.steps == 2


def test_lockstep_scheduler_joins_a_running_set_at_the_first_complete_tick():
    """A restarted node cannot start at tick 0 while the set runs at tick 1500: without
    `join` it refuses the re-sent ticks as too early for good; joined, it steps first at the
    earliest tick whose inputs are all there and goes on from there."""
    cfg = NodeConfig(duration=1.0)
    fresh = LockstepScheduler(make_node("admittance", cfg))
    assert fresh.offer(keys.WHEEL_TORQUE, WheelTorque.make(1501, 1.501, "p", tau=np.ones(4))) == []
    assert fresh.too_early == 1 and fresh.steps == 0

    arm = make_node("arm", cfg)
    sched = LockstepScheduler(arm)
    sched.join(1504)
    z6, z7 = np.zeros(6), np.zeros(7)
    state = PlantNode(cfg, plant=DoublePlant()).start()[0][1]

    def vel(k: int):
        return VelocityElementMsg.make(k, k * 1e-3, "p", V=z6, V_r=z6, dV_r=z6, q_r=z7, dq_r=z7, ddq_r=z7)

    def st(k: int):
        return type(state).make(k, k * 1e-3, "plant", **{n: getattr(state, n) for n in type(state).ARRAYS})

    assert sched.offer(keys.STATE, st(9000)) == [] and sched.too_early == 1  # outside the join window
    assert sched.offer(keys.STATE, st(1501)) == []  # velocity@1500 never comes (the set moved on)
    assert sched.offer(keys.STATE, st(1502)) == []
    out = sched.offer(keys.VELOCITY, vel(1501))  # state@1502 + velocity@1501: the first complete tick
    assert sched.next_k == 1503 and sched.steps == 1 and sched.joining is None  # stepped 1502
    assert {m.tick for _, m in out} == {1502, 1503}  # force@1502, torque@1503 (one-tick delay)
    sched.offer(keys.VELOCITY, vel(1502))
    assert sched.offer(keys.STATE, st(1503)) and sched.steps == 2 and not sched.buf[keys.STATE]


def _restart_controllers(kill: tuple[str, ...], rounds: int = 6):
    """A lockstep set (doubles) runs to tick 300; the nodes `kill` die with whatever was in
    flight, fresh ones join at the plant's tick, and the stalled master re-sends its recent
    states (services.clock.LockstepMaster) up to `rounds` times. Returns the plant node, the
    plant's tick at the restart, the new schedulers and the rounds the set needed."""
    from services.clock import states_to_resend
    from services.routing import Router

    cfg = NodeConfig(duration=0)
    nodes = _nodes(cfg)
    bus = InProcessBus(nodes)
    bus.publish(nodes[0].start())
    bus.run(until=lambda: nodes[0].tick >= 300)
    bus.queue.clear()  # the dead nodes' messages in flight are lost
    master = bus.scheds["plant"]
    T = master.next_k  # the plant's newest state: the tick it steps next (status `tick`)
    fresh = {n: LockstepScheduler(make_node(n, cfg)) for n in kill}
    for s in fresh.values():
        s.join(T)
    router = Router([bus.scheds[n] for n in bus.scheds if n not in fresh] + list(fresh.values()))
    for r in range(1, rounds + 1):
        router.put([(keys.STATE, m) for m in states_to_resend(master, [])])
        router.drain(until=lambda: nodes[0].tick >= T + 200)
        if nodes[0].tick >= T + 200:
            return nodes[0], T, fresh, r
    return nodes[0], T, fresh, None


def test_a_whole_controller_set_restarted_joins_the_running_master():
    """All three controllers restart while the master waits at tick T. Each joins, but no
    tick is complete for any: the arm waits on the platform's velocity element, the
    platform on the arm's force element (before, the set waited on itself for good). After
    JOIN_PATIENCE re-sent states with no force element, the platform starts as at tick 0,
    without one, at T - 1, the tick whose answers the master waits for; the arm and the
    admittance join on its outputs, and the plant steps on from T."""
    from services.scheduler import JOIN_PATIENCE, RESEND_DEPTH

    plant, T, fresh, rounds = _restart_controllers(("platform", "arm", "admittance"))
    assert rounds == -(-JOIN_PATIENCE // RESEND_DEPTH), (rounds, plant.tick, T)  # then it runs on
    assert fresh["platform"].origin == T - 1 and fresh["arm"].origin == fresh["admittance"].origin == 0
    for name, s in fresh.items():  # each stepped every tick from T - 1 on (next_k counts from there)
        assert s.steps >= 200 and s.next_k - s.steps == T - 1, (name, s.next_k, s.steps, T)


def test_a_lone_restarted_platform_joins_on_the_arms_answers_without_a_bootstrap():
    """Only the platform restarts: the live arm answers the re-sent states with its force
    elements, so the platform joins at a complete tick in the first round (no bootstrap)."""
    plant, T, fresh, rounds = _restart_controllers(("platform",))
    assert rounds == 1 and fresh["platform"].origin == 0, (rounds, plant.tick, T)
