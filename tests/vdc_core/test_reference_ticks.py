"""The compiled ticks against their numpy forms (vdc_core.testing.reference_ticks), and the
shared compiled rigid-body block against rigid_body.required_net_force."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vdc_core.arm import (
    COULOMB_REST,
    ArmResult,
    ArmState,
    arm_kinematics,
    arm_step,
    initial_arm_state,
    make_arm_params,
)
from vdc_core.buffers import out_fields
from vdc_core.gains import PlatformGains
from vdc_core.jit import rigid_body_force_into
from vdc_core.model import gen3_chain, random_chain
from vdc_core.platform import (
    PlatformInputs,
    PlatformResult,
    PlatformState,
    initial_platform_state,
    make_platform_params,
    platform_step,
)
from vdc_core.rigid_body import required_net_force
from vdc_core.signals import ArmMeasurement, VelocityElement
from vdc_core.testing.reference_ticks import arm_tick_reference, platform_tick_reference

CHAINS = {"gen3": gen3_chain, "chain12": lambda: random_chain(12, seed=3), "chain1": lambda: random_chain(1, seed=5)}


def _close(name, got, want):
    scale = 1.0 + np.abs(want).max(initial=0.0)
    np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-10 * scale, err_msg=name)


def _random_arm_case(rng, params, k):
    n = params.chain.n
    q = rng.uniform(-3, 3, n)
    if k % 3 == 0 and n >= 4:  # near-singular: q2, q4 (and q6) near 0 align joint axes
        q[1::2] = rng.normal(scale=1e-7, size=q[1::2].shape)
    dq = rng.normal(size=n)
    meas = ArmMeasurement(q, dq, q + rng.normal(scale=1e-3, size=n), dq + rng.normal(scale=0.1, size=n),
                          dq_frame=None if k % 2 else dq + rng.normal(scale=0.05, size=n))  # a smoothed dq
    vel = VelocityElement(rng.normal(size=6), rng.normal(size=6), rng.normal(size=6),
                          q + rng.normal(scale=1e-2, size=n), rng.normal(size=n), rng.normal(size=n))
    theta = params.lower + rng.uniform(size=params.lower.size) * (params.upper - params.lower)
    started = bool(k % 4)
    state = ArmState(theta=theta, x_d1=rng.normal(size=(params.d1.order, 2 * n + 6)), du_prev=rng.normal(size=n),
                     u_f=rng.normal(size=n),
                     acc_meas=rng.normal(size=n + 6), started=started)
    return state, meas, vel


@pytest.mark.parametrize("adapt", [True, False])
@pytest.mark.parametrize("name", sorted(CHAINS))
def test_arm_tick_equals_its_numpy_reference(name, adapt):
    """Every output of the compiled arm tick equals arm_tick_reference, random states and poses."""
    chain = CHAINS[name]()
    params = make_arm_params(chain)
    data = chain.pin_model.createData()
    rng = np.random.default_rng(17)
    for k in range(30):
        state, meas, vel = _random_arm_case(rng, params, k)
        theta0 = state.theta.copy()
        new_state, res = arm_step(params, state, meas, vel, data, adapt=adapt)
        U, S = arm_kinematics(params, meas.q, data)
        ref = arm_tick_reference(params, state, meas, vel, U, S, adapt=adapt)
        assert set(ref) == {f.name for f in out_fields(ArmResult)}
        for field, want in ref.items():
            _close(field, getattr(res, field), want)
        np.testing.assert_array_equal(state.theta, theta0)  # the step never writes its input state
        np.testing.assert_array_equal(new_state.theta, res.theta)
        if not adapt:
            np.testing.assert_array_equal(res.theta, theta0)


@pytest.mark.parametrize("ticks", [2, 3, 7])
def test_arm_tick_over_a_gap_equals_its_numpy_reference(ticks):
    """After ticks not seen the compiled filter bank steps through them as the reference does
    (the straight line from the last input), every output equal; a first step ignores it."""
    params = make_arm_params(gen3_chain())
    data = params.chain.pin_model.createData()
    rng = np.random.default_rng(29)
    for k in range(12):
        state, meas, vel = _random_arm_case(rng, params, k)
        _, res = arm_step(params, state, meas, vel, data, ticks=ticks)
        U, S = arm_kinematics(params, meas.q, data)
        ref = arm_tick_reference(params, state, meas, vel, U, S, ticks=ticks)
        for field, want in ref.items():
            _close(field, getattr(res, field), want)
        one = arm_tick_reference(params, state, meas, vel, U, S)
        assert np.array_equal(one["x_f"], ref["x_f"]) != state.started  # the gap matters once started


def test_a_gap_leaves_the_filtered_derivative_of_a_ramp_at_its_slope():
    """dq ramping at a constant rate: at steady state the bank's ddq_meas is that rate. Over
    a gap the step sees the ramp's rise over several ticks; told the ticks, the filtered
    derivative stays at the rate, told one tick it jumps (the difference of a gap over dt)."""
    params = make_arm_params(gen3_chain())
    data = params.chain.pin_model.createData()
    n, dt, rate = 7, params.dt, np.linspace(0.5, 2.0, 7)
    q = np.full(n, 0.3)
    z6 = np.zeros(6)

    def step(state, t, ticks):
        meas = ArmMeasurement(q, rate * t, q, rate * t)
        vel = VelocityElement(z6, z6, z6, q, np.zeros(n), np.zeros(n))
        return arm_step(params, state, meas, vel, data, adapt=False, ticks=ticks)[0]

    state = step(initial_arm_state(params), 0.0, 1)
    for k in range(1, 3000):  # 3 s: the 3 Hz filter settles on the ramp
        state = step(state, k * dt, 1)
    np.testing.assert_allclose(state.acc_meas[:n], rate, rtol=1e-8)  # settled: 4e-10 of the rate
    worst = {}
    for told in (5, 1):  # 4 ticks not seen, then 200 ticks on the ramp
        s, err = step(state, (3000 + 4) * dt, told), 0.0
        for k in range(3005, 3205):
            err = max(err, np.max(np.abs(s.acc_meas[:n] / rate - 1.0)))
            s = step(s, k * dt, 1)
        worst[told] = err
    assert worst[5] < 1e-8  # as settled before the gap (4e-10)
    assert worst[1] > 0.02  # the 4 ticks' rise differenced over one: the filtered rate overshoots (2.9 %)


def test_joints_at_rest_do_not_learn_their_coulomb_estimates():
    """A joint whose reference rate is within COULOMB_REST (decision 39) gets no Coulomb
    signal on either side, the other joints and estimates theirs; compiled = reference."""
    from dataclasses import replace

    params = make_arm_params(gen3_chain())
    data = params.chain.pin_model.createData()
    sl_q, sl_p = params.slices["q"], params.slices["phi"]
    rng = np.random.default_rng(23)
    for k in range(12):
        state, meas, vel = _random_arm_case(rng, params, k)
        rest = np.arange(7) % 2 == k % 2
        moving = np.sign(vel.dq_r) * (COULOMB_REST + np.abs(vel.dq_r))
        dq_r = np.where(rest, rng.uniform(-1, 1, 7) * COULOMB_REST, moving)
        vel = replace(vel, dq_r=dq_r)
        _, res = arm_step(params, state, meas, vel, data)
        U, S = arm_kinematics(params, meas.q, data)
        ref = arm_tick_reference(params, state, meas, vel, U, S)
        for field, want in ref.items():
            _close(field, getattr(res, field), want)
        s_cq, s_cp = res.s[sl_q][1::2], res.s[sl_p][2::3]
        free = np.abs(res.tau) < params.chain.tau_limit  # a saturated joint learns nothing anyway
        assert np.all(s_cq[rest] == 0.0) and np.all(s_cp[rest] == 0.0)
        assert np.all(s_cq[~rest & free] != 0.0) and np.all(res.s[sl_q][0::2][rest & free] != 0.0)


def _random_platform_inputs(rng, k):
    return PlatformInputs(twist=rng.normal(size=3), wheel_angle=rng.uniform(-3, 3, 4), wheel_rate=rng.normal(size=4),
                          xi_r=rng.normal(size=3), dxi_r=rng.normal(size=3), omega_r=rng.normal(size=4),
                          domega_r=rng.normal(size=4), F_r_Pp=rng.normal(size=6) * 30,
                          F_Pp_measured=rng.normal(size=6) if k % 2 else None)


@pytest.mark.parametrize("adapt", [True, False])
def test_platform_tick_equals_its_numpy_reference(adapt):
    # every estimate adapted, theta_c's too (its default rho_c is 0)
    params = make_platform_params(gains=PlatformGains(rho_c=1.0))
    rng = np.random.default_rng(23)
    for k in range(40):
        inp = _random_platform_inputs(rng, k)
        theta = params.lower + rng.uniform(size=params.lower.size) * (params.upper - params.lower)
        state = PlatformState(theta=theta) if k else initial_platform_state(params)
        _, res = platform_step(params, state, inp, adapt=adapt)
        ref = platform_tick_reference(params, state, inp, adapt=adapt)
        assert set(ref) == {f.name for f in out_fields(PlatformResult)}
        for field, want in ref.items():
            _close(field, getattr(res, field), want)
        assert res.vpf["Pc"] == res.vpf_Pc[0]


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_compiled_rigid_body_block_equals_required_net_force(seed):
    """jit.rigid_body_force_into (used by both kernels) = rigid_body.required_net_force."""
    rng = np.random.default_rng(seed)
    a, V_r, e, K = rng.normal(size=6), rng.normal(size=6), rng.normal(size=6), rng.uniform(0, 100, 6)
    w, theta = rng.normal(size=3), rng.normal(size=10)
    F, s, Y = np.empty(6), np.empty(10), np.empty((6, 10))
    rigid_body_force_into(a, V_r, w, theta, K, e, Y, F, s)
    F_ref, s_ref = required_net_force(a, V_r, w, theta, K, e)
    _close("F", F, F_ref)
    _close("s", s, s_ref)
