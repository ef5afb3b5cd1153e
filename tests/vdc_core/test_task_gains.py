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
    # dual tracking: the platform task lives in the EE task's null space
    xi_r, dq_r, d, _ = task.required(2.0, np.zeros(3), np.array(Q_PAPER0))
    v_r = np.concatenate([np.linalg.pinv(forward_matrix()) @ xi_r, dq_r])  # wheel rates back from xi_r
    x, R, _ = task.jacobian(np.zeros(3), np.array(Q_PAPER0))
    dx_r = np.concatenate([d.dx_ee + task.lambda_x * (d.x_ee - x), task.lambda_x * pin.log3(task.R0 @ R.T)])
    np.testing.assert_allclose(J @ v_r, dx_r, atol=1e-3 * (1 + np.abs(dx_r).max()))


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
