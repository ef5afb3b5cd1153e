"""Task level (eqs. 7, 23, 35, 87, Section V-D) and gain validation."""

import math

import numpy as np
import pinocchio as pin
import pytest

from vdc_core.gains import ArmGains, apply_overrides
from vdc_core.mecanum import forward_matrix
from vdc_core.model import WmmModel
from vdc_core.robot_params import Q_PAPER0
from vdc_core.task import TaskLevel, dls, ee_pose, make_reference, smooth_step


def test_eq_87_endpoints_and_smoothness():
    ref = make_reference("joint")
    d0, dT = ref.desired(0.0), ref.desired(20.0)
    np.testing.assert_allclose(d0.q, Q_PAPER0)
    np.testing.assert_allclose(dT.q[[1, 3, 5]], [0.0, math.pi / 6, math.pi / 3], atol=1e-12)
    assert abs(dT.q_p[0] - 0.5) < 1e-12
    for d in (d0, dT):
        assert np.abs(d.dq).max() < 1e-12 and abs(d.dq_p[0]) < 1e-12
    s, ds, dds = smooth_step(7.3, 20.0)
    h = 1e-6
    assert abs(ds - (smooth_step(7.3 + h, 20)[0] - smooth_step(7.3 - h, 20)[0]) / (2 * h)) < 1e-8
    assert abs(dds - (smooth_step(7.3 + h, 20)[1] - smooth_step(7.3 - h, 20)[1]) / (2 * h)) < 1e-6


def test_eq_87_back_and_forth_returns_and_its_derivatives_match_finite_differences():
    """moves = 4 of T = 5 s: out, back, out, back, then hold at the start; position,
    velocity and acceleration are consistent across the turns (central differences)."""
    ref = make_reference("joint", {"T": 5.0, "moves": 4})
    one = make_reference("joint", {"T": 5.0})
    np.testing.assert_allclose(ref.desired(5.0).q, one.desired(5.0).q, atol=1e-12)  # the first move is eq. (87)'s
    np.testing.assert_allclose(ref.desired(10.0).q, Q_PAPER0, atol=1e-12)
    np.testing.assert_allclose(ref.desired(12.5).q, ref.desired(2.5).q, atol=1e-12)  # the third move is the first
    for t in (2.5, 7.5, 12.5, 17.5):  # mid-move: out at 2.5, 12.5; back at 7.5, 17.5
        sign = 1.0 if t % 10 < 5 else -1.0
        np.testing.assert_allclose(ref.desired(t).dq, sign * one.desired(2.5).dq, atol=1e-12)
    np.testing.assert_allclose(ref.desired(30.0).q, Q_PAPER0, atol=1e-12)  # held after the last move
    assert np.abs(ref.desired(30.0).dq).max() == 0.0
    h = 1e-5
    for t in np.linspace(0.1, 19.9, 37):
        d, lo, hi = ref.desired(t), ref.desired(t - h), ref.desired(t + h)
        np.testing.assert_allclose(d.dq, (hi.q - lo.q) / (2 * h), atol=1e-7)
        np.testing.assert_allclose(d.ddq, (hi.dq - lo.dq) / (2 * h), atol=1e-5)
        assert abs(d.dq_p[0] - (hi.q_p[0] - lo.q_p[0]) / (2 * h)) < 1e-7
    for bad in (0, -1, 1.5, True):
        with pytest.raises(ValueError, match="moves must be an integer >= 1"):
            make_reference("joint", {"moves": bad})


def test_paper_ee_start_point():
    x, _ = ee_pose(WmmModel(*_wmm()), np.zeros(3), np.array(Q_PAPER0))
    np.testing.assert_allclose(x - np.array([0, 0, 0.306]), [0.8435, -0.0246, 0.4921], atol=5e-4)  # Section V-C


def _wmm():
    from vdc_core.model import build_wmm_model

    w = build_wmm_model()
    return w.model, w.ee_frame, w.pp_frame


def test_wmm_jacobian_matches_finite_differences():
    task = TaskLevel(make_reference("ee"))
    rng = np.random.default_rng(0)
    pose, q = np.array([0.3, -0.2, 0.7]), np.array(Q_PAPER0) + rng.normal(scale=0.3, size=7)
    v = rng.normal(size=11)  # wheel rates (4), joint rates (7)
    x0, R0, J = task.jacobian(pose, q)
    h = 1e-6
    xi = forward_matrix() @ v[:4]
    c, s = math.cos(pose[2]), math.sin(pose[2])
    pose_h = pose + h * np.array([c * xi[0] - s * xi[1], s * xi[0] + c * xi[1], xi[2]])
    x1, R1, _ = task.jacobian(pose_h, q + h * v[4:])
    np.testing.assert_allclose((x1 - x0) / h, J[:3] @ v, atol=1e-5)
    np.testing.assert_allclose(pin.log3(R1 @ R0.T) / h, J[3:] @ v, atol=1e-5)


def test_dls_inverse_and_task_priority():
    task = TaskLevel(make_reference("dual1"))
    _, _, J = task.jacobian(np.zeros(3), np.array(Q_PAPER0))
    np.testing.assert_allclose(J @ dls(J, 1e-4), np.eye(6), atol=1e-6)
    d2 = 0.05
    np.testing.assert_allclose(dls(J, d2), J.T @ np.linalg.inv(J @ J.T + d2**2 * np.eye(6)), atol=1e-10)
    # dual tracking: the platform task lives in the null space of the EE position task (V-D)
    xi_r, dq_r, d, _ = task.required(2.0, np.zeros(3), np.array(Q_PAPER0))
    v_r = np.concatenate([np.linalg.pinv(forward_matrix()) @ xi_r, dq_r])  # wheel rates back from xi_r
    x, R, _ = task.jacobian(np.zeros(3), np.array(Q_PAPER0))
    dx_r = d.dx_ee + task.lambda_x * (d.x_ee - x)
    np.testing.assert_allclose(J[:3] @ v_r, dx_r, atol=1e-3 * (1 + np.abs(dx_r).max()))
    # the EE task of the circle (V-C) also holds the start orientation
    task_ee = TaskLevel(make_reference("ee"))
    xi_r, dq_r, d, _ = task_ee.required(2.0, np.zeros(3), np.array(Q_PAPER0))
    v_r = np.concatenate([np.linalg.pinv(forward_matrix()) @ xi_r, dq_r])
    dx_r = np.concatenate([d.dx_ee + task_ee.lambda_x * (d.x_ee - x), task_ee.lambda_x * pin.log3(task_ee.R0 @ R.T)])
    np.testing.assert_allclose(J @ v_r, dx_r, atol=1e-3 * (1 + np.abs(dx_r).max()))


def _follow(name: str, duration: float = 20.0, dt: float = 2e-3):
    """Integrate the required velocities exactly (a perfect robot): per step the EE and
    platform position errors, the arm joints and their rates."""
    task = TaskLevel(make_reference(name))
    pose, q = task.ref.pose0.copy(), task.ref.q0.copy()
    e_ee, e_mp, qs, dqs = [], [], [], []
    for k in range(int(duration / dt)):
        xi, dq, d, x = task.required(k * dt, pose, q)
        c, s = math.cos(pose[2]), math.sin(pose[2])
        pose = pose + dt * np.array([c * xi[0] - s * xi[1], s * xi[0] + c * xi[1], xi[2]])
        q = q + dt * dq
        e_ee.append(d.x_ee - x), e_mp.append(d.q_p[:2] - pose[:2]), qs.append(q), dqs.append(dq)
    return np.abs(e_ee), np.abs(e_mp), np.abs(qs), np.abs(dqs)


def test_dual_scenario_1_redundancy_keeps_the_joints_clear_of_their_limits():
    """V-D scenario 1 on a perfect robot: both tasks are met and the null-space push keeps
    joint 4 below 91 % of its 2.58 rad limit (89 %). Holding the EE orientation as well (the
    previous task) drove it into the limit at t = 10 s; without the push it peaks at 99.7 %."""
    from vdc_core.robot_params import ARM_JOINTS

    e_ee, e_mp, q, _ = _follow("dual1")
    assert e_ee.max() < 4e-5 and e_mp.max() < 2.5e-4, (e_ee.max(), e_mp.max())  # measured 2.0e-5, 1.2e-4
    assert q[:, 3].max() <= 0.91 * ARM_JOINTS[3].q_limit, q[:, 3].max()


def test_dual_scenario_2_keeps_the_ee_priority_at_the_reach_limit():
    """V-D scenario 2: the platform moves away from the EE, the arm stretches out and the
    platform task becomes singular in the EE task's null space. The EE stays on its
    trajectory, the platform falls behind (Table IV: 257 mm in x) and the joint rates stay
    within the Gen3's limits; an undamped secondary inverse spun joints at ~500 rad/s and lost
    the EE by 276 mm."""
    from vdc_core.robot_params import ARM_JOINTS

    e_ee, e_mp, _, dq = _follow("dual2")
    assert e_ee.max() < 2e-4, e_ee.max(0)  # measured 8.9e-5 m
    assert e_mp[:, 0].max() > 0.2, e_mp.max(0)  # the platform cannot follow: the EE has priority
    assert np.all(dq.max(0) <= [j.dq_limit for j in ARM_JOINTS]), dq.max(0)  # joint 4 at 79 %
    # Only the direction that loses rank is damped, so the platform keeps its y task where the
    # arm leaves it free: within Table IV's MP y (41.49 / 9.05 / 16.08 mm), as is MP x
    # (257.05 / 82.79 / 128.83). One scalar damping of both directions gave 70.8 / 20.6 / 32.0.
    mp_y = [e_mp[:, 1].max(), e_mp[:, 1].mean(), np.sqrt((e_mp[:, 1] ** 2).mean())]
    assert np.all(np.array(mp_y) <= [41.49e-3, 9.05e-3, 16.08e-3]), mp_y  # measured 38.7 / 7.6 / 14.6 mm
    mp_x = [e_mp[:, 0].max(), e_mp[:, 0].mean(), np.sqrt((e_mp[:, 0] ** 2).mean())]
    assert np.all(np.array(mp_x) <= [257.05e-3, 82.79e-3, 128.83e-3]), mp_x


def test_secondary_inverse_damps_only_the_direction_that_loses_rank():
    """(J2 N1)^+ near the algorithmic singularity is the numerically filtered inverse
    (Maciejewski and Klein 1988): against an SVD oracle, the smallest singular value gets the
    damping lambda^2 = 0.1^2 (1 - (sigma_min / sigma_floor)^2), the other only the DLS
    damping; far from it, the plain DLS inverse."""
    task = TaskLevel(make_reference("dual2"))
    rng = np.random.default_rng(3)
    for sigma_min_share in (0.0, 0.05, 0.5, 0.89, 1.5):
        U, _ = np.linalg.qr(rng.normal(size=(2, 2)))
        V, _ = np.linalg.qr(rng.normal(size=(11, 2)))
        S = np.array([2.0 * task._sigma_floor, sigma_min_share * task._sigma_floor])
        A = U @ np.diag(S) @ V.T
        lam2 = np.full(2, task.damping**2)
        if sigma_min_share < 1.0:
            lam2[1] += 0.1**2 * (1.0 - sigma_min_share**2)
        oracle = V @ np.diag(S / (S**2 + lam2)) @ U.T
        np.testing.assert_allclose(task._secondary_inverse(A), oracle, rtol=1e-9, atol=1e-9)


def test_task_references_enter_from_rest():
    """The V-C and V-D references start at rest and ramp to the paper's trajectory: their
    velocities are the central differences of their positions across the ramp, and after it
    they are the paper's formula start_ramp / 2 later; start_ramp = 0 gives the paper's step."""
    dt = 1e-4
    for name in ("ee", "dual1"):
        ref = make_reference(name)
        ramp = ref.params.start_ramp
        ts = np.arange(0.0, ramp + 0.5, dt)
        ds = [ref.desired(float(t)) for t in ts]
        pos = np.array([np.concatenate([d.x_ee, d.q_p]) for d in ds])
        vel = np.array([np.concatenate([d.dx_ee, d.dq_p]) for d in ds])
        assert np.abs(vel[0]).max() == 0.0
        np.testing.assert_allclose((pos[2:] - pos[:-2]) / (2 * dt), vel[1:-1], atol=1e-8)
        step = make_reference(name, {"start_ramp": 0.0})
        late, paper = ref.desired(ramp + 0.3), step.desired(ramp + 0.3 - ramp / 2)
        np.testing.assert_allclose(late.x_ee, paper.x_ee, atol=1e-15)
        np.testing.assert_allclose(late.dx_ee, paper.dx_ee, atol=1e-15)
        assert np.abs(step.desired(0.0).dx_ee).max() > 0.04  # the paper's start: a velocity step
    with pytest.raises(ValueError, match="start_ramp"):
        make_reference("dual1", {"start_ramp": -1.0})


def test_gain_overrides_are_validated():
    g = ArmGains()
    assert apply_overrides(g, {"K_EE": 5.0}).K_EE.tolist() == [5.0] * 6
    with pytest.raises(ValueError, match="unknown gain 'K_XX'; valid gains"):
        apply_overrides(g, {"K_XX": 1.0})
    with pytest.raises(ValueError, match="upper bound"):
        apply_overrides(g, {"k_vq": 1e6})
    with pytest.raises(ValueError, match="lower bound"):
        apply_overrides(g, {"rho_link": -1.0})
    with pytest.raises(ValueError, match="shape"):
        apply_overrides(g, {"K_B": [1.0, 2.0]})
    with pytest.raises(ValueError, match="finite"):
        apply_overrides(g, {"rho_ee": float("nan")})


def test_controllers_apply_and_reject_live_gain_edits():
    from vdc_core.controllers import ArmController, PlatformController, WheelAdmittance

    arm = ArmController()
    active = arm.set_gains({"K_EE": 4.0, "k_vphi": [90.0] * 7})
    assert active["K_EE"] == [4.0] * 6 and arm.params.joint_gains[1].tolist() == [90.0] * 7
    with pytest.raises(ValueError, match="upper bound"):
        arm.set_gains({"K_EE": 1e9})
    assert arm.get_gains()["K_EE"] == [4.0] * 6  # a rejected edit changes nothing
    plat = PlatformController("hold")
    plat.set_gains({"lambda_q": 2.0, "lp_cutoff_hz": 5.0})
    assert plat.task.lambda_q == 2.0
    with pytest.raises(ValueError, match="valid gains"):
        plat.set_gains({"nope": 1.0})
    adm = WheelAdmittance()
    assert adm.set_gains({"damping": 3.0})["damping"] == 3.0
    with pytest.raises(ValueError, match="outside"):
        adm.set_gains({"inertia": -1.0})


def test_the_task_level_closes_its_feedback_on_the_measured_posture_and_inverts_at_q_kin():
    """TaskLevel.required with q_kin: the EE position it returns (and feeds back, eq. 23) is
    the forward kinematics at the measured q, not at q_kin; with q_kin = q it is the same
    solution as without (one Jacobian, one posture); a q_kin away from q moves dq_r by the
    inverse's change only."""
    task = TaskLevel(make_reference("dual2"))
    q = np.array(Q_PAPER0, dtype=float)
    pose = np.zeros(3)
    t = 6.0  # mid-run, the references' ramp done
    xi0, dq0, _, x0 = task.required(t, pose, q)
    xi1, dq1, _, x1 = task.required(t, pose, q, q.copy())
    np.testing.assert_allclose(x1, x0, rtol=0, atol=1e-12)
    np.testing.assert_allclose(dq1, dq0, rtol=0, atol=1e-12)
    np.testing.assert_allclose(xi1, xi0, rtol=0, atol=1e-12)
    q_kin = q + 1e-3
    _, dq2, _, x2 = task.required(t, pose, q, q_kin)
    np.testing.assert_allclose(x2, ee_pose(task.wmm, pose, q)[0], rtol=0, atol=1e-12)  # at q
    assert np.linalg.norm(x2 - ee_pose(task.wmm, pose, q_kin)[0]) > 1e-4  # not at q_kin
    assert 0 < np.abs(dq2 - dq0).max() < 0.05 * np.abs(dq0).max()  # only the inverse moved


def test_the_kinematic_posture_is_q_r_plus_the_tracking_error_without_its_noise():
    """PlatformController.kinematic_posture (decision 46): for a constant tracking error
    under white noise it converges on q_r plus that error, and keeps a first-order 5 Hz
    low-pass's share of the noise (sqrt(a / (2 - a)) = 0.125 at 1 kHz); None in joint mode,
    whose task level has no Jacobian, and before q_r exists."""
    from vdc_core.controllers import KINEMATIC_CUTOFF_HZ, PlatformController

    c = PlatformController(trajectory="dual1")
    q0 = np.array(Q_PAPER0, dtype=float)
    assert c.kinematic_posture(q0) is None  # no q_r yet (the first step)
    c.q_r = q0.copy()
    rng = np.random.default_rng(7)
    offset, std = np.linspace(-2e-3, 2e-3, 7), 1e-4
    out = np.array([c.kinematic_posture(q0 + offset + rng.normal(0.0, std, 7)) for _ in range(3000)])
    err = out[1000:] - (q0 + offset)  # after 1 s, 31 time constants
    assert np.all(np.abs(err.mean(0)) < 2e-5), err.mean(0)
    a = 1.0 - math.exp(-2 * math.pi * KINEMATIC_CUTOFF_HZ * c.dt)
    share = err.std(0) / std
    assert np.all(np.abs(share - math.sqrt(a / (2 - a))) < 0.03), share
    j = PlatformController(trajectory="joint")
    j.q_r = q0.copy()
    assert j.kinematic_posture(q0 + 1e-3) is None
