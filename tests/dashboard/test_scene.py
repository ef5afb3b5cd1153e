"""The 3-D scene against MuJoCo: the body tree it sends composes to the plant's geom poses,
and an update sends only what moved (viser serializes each message once per viewer)."""

from __future__ import annotations

from types import SimpleNamespace

import mujoco
import numpy as np
import pytest
import viser

from dashboard.scene import RobotScene
from services.ports import free_port_base


@pytest.fixture(scope="module")
def scene():
    server = viser.ViserServer(host="127.0.0.1", port=free_port_base(1), verbose=False)
    yield RobotScene(server)
    server.stop()


def _state(pose, q, tick=1):
    q = np.asarray(q, float)
    return SimpleNamespace(tick=tick, pose=np.asarray(pose, float), q=q, phi=q.copy(), ee_pose=np.zeros(6))


def _world(scene: RobotScene, b: int) -> tuple[np.ndarray, np.ndarray]:
    """World pose of body b composed from the frames' relative poses as viser holds them."""
    m = scene.model
    chain = []
    while b in scene.bodies:
        chain.append(b)
        b = int(m.body_parentid[b])
    pos, quat = np.zeros(3), np.array([1.0, 0, 0, 0])
    for b in reversed(chain):
        h = scene.bodies[b]
        step = np.empty(3)
        mujoco.mju_rotVecQuat(step, np.asarray(h.position, float), quat)
        pos = pos + step
        out = np.empty(4)
        mujoco.mju_mulQuat(out, quat, np.asarray(h.wxyz, float))
        quat = out
    return pos, quat


def test_body_tree_composes_to_the_plants_geom_poses(scene):
    rng = np.random.default_rng(3)
    st = _state([0.4, -0.3, 0.8], rng.uniform(-1.2, 1.2, 7))
    assert scene.update(st) == 0  # no viewer: nothing sent
    with scene._lock:
        scene.push()
    d, m = scene.data, scene.model
    for g, h in scene.geoms:
        bpos, bquat = _world(scene, int(m.geom_bodyid[g]))
        gpos, gquat = np.empty(3), np.empty(4)
        mujoco.mju_rotVecQuat(gpos, np.asarray(h.position, float), bquat)
        mujoco.mju_mulQuat(gquat, bquat, np.asarray(h.wxyz, float))
        R = np.empty(9)
        mujoco.mju_quat2Mat(R, gquat)
        np.testing.assert_allclose(bpos + gpos, d.geom_xpos[g], atol=1e-9)
        np.testing.assert_allclose(R, d.geom_xmat[g], atol=1e-9)
    # The cut frames are the link frames and the sites, fixed in their bodies.
    for name, (kind, i) in scene._cuts.items():
        body = i if kind == "body" else int(m.site_bodyid[i])
        bpos, bquat = _world(scene, body)
        f = scene.frames[name]
        p = np.empty(3)
        mujoco.mju_rotVecQuat(p, np.asarray(f.position, float), bquat)
        want = d.xpos[i] if kind == "body" else d.site_xpos[i]
        np.testing.assert_allclose(bpos + p, want, atol=1e-9)


def test_an_update_sends_only_what_moved(scene):
    q = np.linspace(-0.5, 0.5, 7)
    st = _state([0.1, 0.2, 0.3], q)
    scene.update(st)
    with scene._lock:
        first = scene.push()
    # At most the platform's position and orientation plus one orientation per hinge body
    # (7 links, 4 wheels): the old scene sent 46 (a position and an orientation per geom and cut).
    assert first <= 2 + 7 + 4, first
    scene.update(st)
    with scene._lock:
        assert scene.push() == 0  # nothing moved
    q2 = q.copy()
    q2[3] += 0.1
    scene.update(_state([0.1, 0.2, 0.3], q2))
    with scene._lock:
        assert scene.push() == 1  # joint 4: one child's orientation; the rest ride along
    scene.update(_state([0.1, 0.2, 0.3], q2), vpf={"B4": -2.0})
    with scene._lock:
        assert scene.push({"B4": -2.0}) == 1  # the cut's colour, once per sign change
        assert scene.push({"B4": -3.0}) == 0


def test_paths_are_redrawn_into_the_same_handles(scene, monkeypatch):
    """A redraw sets the segments of the path's existing handle (one property message)
    instead of adding a new scene node; the segments join the recorded points in order."""
    monkeypatch.setattr(scene.server, "get_clients", lambda: {0: object()})  # one viewer
    for k in range(1, 4):
        scene.update(_state([0.1 * k, 0.0, 0.0], np.zeros(7), tick=100 + k))
    scene.draw_paths()
    handle = scene.path_handles["mp"]
    for k in range(4, 9):
        scene.update(_state([0.1 * k, 0.0, 0.0], np.zeros(7), tick=100 + k))
    scene.draw_paths()
    assert scene.path_handles["mp"] is handle
    pts = np.array(scene.paths["mp"], dtype=np.float32)
    np.testing.assert_array_equal(np.asarray(handle.points), np.stack([pts[:-1], pts[1:]], axis=1))
    assert np.asarray(handle.points)[-1, 1, 0] == pytest.approx(0.8)
