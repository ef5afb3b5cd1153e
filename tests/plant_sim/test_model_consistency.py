"""The MuJoCo plant and the controller's pinocchio model describe the same robot."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from plant_sim.mjcf import build_model
from vdc_core.model import platform_body_inertia
from vdc_core.robot_params import ARM_JOINTS, PLATFORM


def _set_config(m, d, ix, x, y, yaw, q):
    a = ix.free_qpos
    d.qpos[a:a + 7] = (x, y, PLATFORM.wheel_radius, math.cos(yaw / 2), 0, 0, math.sin(yaw / 2))
    d.qpos[ix.q_qpos] = q
    d.qpos[ix.phi_qpos] = q + 0.1  # the motor side must not influence the EE
    mujoco.mj_kinematics(m, d)
    mujoco.mj_comPos(m, d)


@pytest.mark.parametrize("wheels", ["ideal", "rollers"])
def test_ee_pose_and_jacobian_match_pinocchio(wmm, wheels):
    m, ix = build_model(wheels)
    d = mujoco.MjData(m)
    pm, pd = wmm.model, wmm.model.createData()
    rng = np.random.default_rng(1)
    lim = np.array([min(j.q_limit, math.pi) for j in ARM_JOINTS])
    jacp, jacr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    for _ in range(100):
        x, y = rng.uniform(-5, 5, 2)
        yaw = rng.uniform(-math.pi, math.pi)
        q = rng.uniform(-lim, lim)
        _set_config(m, d, ix, x, y, yaw, q)
        qp = wmm.q_of(x, y, yaw, q)
        pin.framesForwardKinematics(pm, pd, qp)
        oMee = pd.oMf[wmm.ee_frame]
        np.testing.assert_allclose(d.site_xpos[ix.ee_site], oMee.translation, atol=1e-9)
        np.testing.assert_allclose(d.site_xmat[ix.ee_site].reshape(3, 3), oMee.rotation, atol=1e-9)
        # Jacobians: pinocchio v = [vx, vy (Pc axes), wz, dq]; MuJoCo free joint has the
        # linear velocity in world axes and the angular velocity in body axes.
        J_pin = pin.computeFrameJacobian(pm, pd, qp, wmm.ee_frame, pin.LOCAL_WORLD_ALIGNED)
        mujoco.mj_jacSite(m, d, jacp, jacr, ix.ee_site)
        J_mj = np.vstack([jacp, jacr])
        v = ix.free_dof
        c, s = math.cos(yaw), math.sin(yaw)
        J_mj_planar = np.column_stack([
            c * J_mj[:, v] + s * J_mj[:, v + 1],  # body vx = world (cos, sin)
            -s * J_mj[:, v] + c * J_mj[:, v + 1],  # body vy = world (-sin, cos)
            J_mj[:, v + 5],  # body wz (platform flat)
            J_mj[:, ix.q_dof],
        ])
        np.testing.assert_allclose(J_mj_planar, J_pin, atol=1e-9)
        # The rotors never move the EE.
        assert np.all(J_mj[:, ix.phi_dof] == 0.0)


def test_platform_inertia_is_the_tables():
    m, _ = build_model("ideal")
    body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "platform")
    ref = platform_body_inertia()
    assert m.body_mass[body] == pytest.approx(ref.mass, rel=1e-12)
    np.testing.assert_allclose(m.body_ipos[body], ref.lever, atol=1e-12)
    # MuJoCo stores principal inertia + frame; rebuild the full matrix to compare.
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, m.body_iquat[body])
    R = R.reshape(3, 3)
    np.testing.assert_allclose(R @ np.diag(m.body_inertia[body]) @ R.T, ref.inertia, atol=1e-9)


def test_arm_mass_matrix_matches_pinocchio(wmm):
    """Link inertias: the arm block of the joint-space mass matrix agrees (rotors excluded)."""
    m, ix = build_model("ideal")
    d = mujoco.MjData(m)
    rng = np.random.default_rng(2)
    for _ in range(10):
        q = rng.uniform(-2, 2, 7)
        _set_config(m, d, ix, 0.3, -0.2, 0.5, q)
        mujoco.mj_forward(m, d)
        M = np.zeros((m.nv, m.nv))
        mujoco.mj_fullM(m, d, M)
        Mp = pin.crba(wmm.model, wmm.model.createData(), wmm.q_of(0.3, -0.2, 0.5, q))
        Mp = np.triu(Mp) + np.triu(Mp, 1).T
        arm = np.ix_(ix.q_dof, ix.q_dof)
        np.testing.assert_allclose(M[arm], Mp[3:, 3:], atol=1e-5)  # rotor bodies: 1e-6 kg


def test_joint_limits_and_torque_limits_from_table():
    m, ix = build_model("ideal")
    for i, jp in enumerate(ARM_JOINTS):
        j = m.dof_jntid[ix.q_dof[i]]
        if math.isfinite(jp.q_limit):
            assert m.jnt_limited[j] and m.jnt_range[j, 1] == pytest.approx(jp.q_limit)
        else:
            assert not m.jnt_limited[j]
        assert m.actuator_ctrlrange[ix.arm_act[i], 1] == pytest.approx(jp.tau_limit)
        assert m.dof_armature[ix.phi_dof[i]] == pytest.approx(jp.rotor_inertia)
