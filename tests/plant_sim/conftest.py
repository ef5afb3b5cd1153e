"""Shared helpers for the plant tests: pinocchio oracles on the controller model."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from plant_sim.plant import Plant
from vdc_core.model import build_wmm_model
from vdc_core.robot_params import GRAVITY


@pytest.fixture(scope="module")
def wmm():
    return build_wmm_model()


def pin_gravity_arm(wmm, plant: Plant, q_arm: np.ndarray, payload: pin.Inertia | None = None) -> np.ndarray:
    """Arm gravity torques from pinocchio for the plant's current platform pose.

    The planar root cannot tilt; the plant's platform sits on soft contacts and tilts
    by ~1e-5 rad, so gravity is rotated into the planar model's frame instead.
    """
    model = wmm.model.copy()
    if payload is not None:
        ee = model.frames[wmm.ee_frame]
        model.appendBodyToJoint(ee.parentJoint, payload, ee.placement)
    data = model.createData()
    d, ix = plant.data, plant.index
    body = plant.model.jnt_bodyid[plant.model.dof_jntid[ix.free_dof]]
    R_mj = d.xmat[body].reshape(3, 3)
    yaw = np.arctan2(R_mj[1, 0], R_mj[0, 0])
    R_pin = pin.rpy.rpyToMatrix(0.0, 0.0, yaw)
    model.gravity = pin.Motion(np.concatenate([R_pin @ R_mj.T @ np.array([0, 0, -GRAVITY]), np.zeros(3)]))
    x, y = d.qpos[ix.free_qpos:ix.free_qpos + 2]
    q = wmm.q_of(x, y, yaw, q_arm)
    return pin.computeGeneralizedGravity(model, data, q)[3:].copy()
