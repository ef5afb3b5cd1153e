"""The 3-D scene: the WMM drawn from the plant's own MuJoCo model, posed from plant/state.

Every geom of `plant_sim.mjcf.build_model` becomes a viser primitive (box, cylinder,
sphere, capsule mesh; the floor plane becomes a grid). When `wmm meshes fetch` has put
Kinova's Gen3 meshes in place, the model's base and links are those meshes instead of the
capsules, and so is the scene (vdc_core/meshes.py). `RobotScene.update` writes the
state into its own MjData (free joint at Pc: x, y, z = wheel radius, yaw quaternion
w-first; link joints q; motor joints phi), runs `mujoco.mj_kinematics` and sets each
body's frame to its pose in its parent (the geoms are fixed children at the model's geom
offsets), so the scene is the sim's geometry by construction.

Paths (world frame, [m]): the actual EE (plant ee_pose), the desired EE (actual plus
the platform's task error e_ee, or in joint mode the forward kinematics of q + e_q at
pose + e_pose) and the MP path (Pc). Cutting-point frames (Pc, Pp, B1..B7, EE) can be
toggled; a frame's origin is green for a positive VPF, red for a negative one.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque

import mujoco
import numpy as np
import trimesh
import viser

from plant_sim.mjcf import build_model
from services.messages import PlantState
from vdc_core.robot_params import PLATFORM

ARM_LINKS = ("shoulder_link", "half_arm_1_link", "half_arm_2_link", "forearm_link",
             "spherical_wrist_1_link", "spherical_wrist_2_link", "bracelet_link")  # B1..B7
PATH_POINTS = 600  # samples kept per path (20 s at the 30 Hz scene rate)
VPF_COLOURS = {1: (40, 180, 60), -1: (220, 40, 40), 0: (150, 150, 150)}


def _rgb(rgba: np.ndarray) -> tuple[int, int, int]:
    return tuple(int(round(255 * c)) for c in rgba[:3])


def _link_q(st) -> np.ndarray:
    """The link angles to draw: the exact ones (sim/truth), or the sensors' estimate from the
    motor side (RobotState.q_est) for a robot's state."""
    q = getattr(st, "q", None)
    return np.asarray(q if q is not None else st.q_est)


class RobotScene:
    """Scene handles and the MjData they are posed from.

    The scene mirrors the model's body tree: one viser frame per body, each geom and cut
    frame a fixed child of its body. An update sends only the relative poses that changed
    (a hinge child: its orientation; the platform: its pose), about 13 small messages
    instead of one per geom and frame, because viser serializes every message once per
    viewer.

    Args:
        server: the viser server.
    """

    def __init__(self, server: viser.ViserServer) -> None:
        self.server = server
        self.model, self.index = build_model(wheels="ideal")
        self.data = mujoco.MjData(self.model)
        self._desired = mujoco.MjData(self.model)
        self._lock = threading.Lock()
        self.tick = -1
        self.paths = {k: deque(maxlen=PATH_POINTS) for k in ("ee", "ee_desired", "mp")}
        self._paths_drawn = -1  # tick of the last path redraw
        self._pushed = deque(maxlen=65)  # monotonic times of the last scene pushes
        m = self.model
        server.scene.set_up_direction("+z")
        # Plain lights, no environment map, no shadows: in software WebGL (headless Chromium,
        # a VM, a remote desktop) the map's prefiltering and the shadow passes held the first
        # frame for about 20 s (measured: the browser test's first screenshot 21 s -> 5.5 s).
        server.scene.configure_environment_map(hdri=None)
        server.scene.configure_default_lights(True, cast_shadow=False)
        server.initial_camera.position = (1.6, -2.4, 1.6)
        server.initial_camera.look_at = (0.5, 0.0, 0.6)
        server.scene.add_grid("/floor", width=6.0, height=6.0, cell_size=0.25)
        self._cuts = self._cut_frames()
        mujoco.mj_kinematics(m, self.data)
        self.body_path = self._body_tree()
        self.bodies = {b: server.scene.add_frame(path, show_axes=False)
                       for b, path in self.body_path.items()}
        self.moving = [b for b in self.bodies if m.body_jntnum[b] > 0]
        self._row = np.full(m.nbody, -1)  # body id -> row of the last sent poses
        self._row[list(self.bodies)] = np.arange(len(self.bodies))
        self._sent_pos, self._sent_quat = np.zeros((len(self.bodies), 3)), np.zeros((len(self.bodies), 4))
        self._send_poses(list(self.bodies), force=True)  # fixed bodies (hubs, Pp) once, at their offsets
        self.geoms: list[tuple[int, object]] = []
        for g in range(m.ngeom):
            h = self._add_geom(g)
            if h is not None:
                self.geoms.append((g, h))
        self.frames = {name: self._add_cut(name, kind, i) for name, (kind, i) in self._cuts.items()}
        self._cut_colour = {name: VPF_COLOURS[0] for name in self._cuts}
        self.path_handles: dict[str, object] = {}
        self._path_colours = {"ee": (30, 110, 230), "ee_desired": (240, 150, 20), "mp": (120, 60, 200)}
        self.update(None)

    def _body_tree(self) -> dict[int, str]:
        """Body id -> scene path, for every body that carries a geom or cut frame or has a
        descendant that does (the rotors carry nothing and are left out)."""
        m = self.model
        keep = {int(m.geom_bodyid[g]) for g in range(m.ngeom) if m.geom_bodyid[g] != 0}
        keep |= {i if kind == "body" else int(m.site_bodyid[i]) for kind, i in self._cuts.values()}
        for b in sorted(keep, reverse=True):  # parents have smaller ids than their children
            while m.body_parentid[b] != 0:
                b = int(m.body_parentid[b])
                keep.add(b)
        paths: dict[int, str] = {}
        for b in sorted(keep):
            parent = int(m.body_parentid[b])
            name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b) or f"body_{b}"
            paths[b] = f"{paths.get(parent, '/robot')}/{name}"
        return paths

    def relative_poses(self, bodies: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Poses of `bodies` in their parents' frames: positions (n, 3) [m], quaternions
        (n, 4) w-first. One numpy pass (per body, in Python, it was a fifth of an update)."""
        d, parents = self.data, self.model.body_parentid[bodies]
        qp, qb = d.xquat[parents], d.xquat[bodies]
        w, v = qp[:, :1], qp[:, 1:]  # q_p^-1 = (w, -v) for a unit quaternion
        r = d.xpos[bodies] - d.xpos[parents]
        t = 2.0 * np.cross(-v, r)  # rotate r by q_p^-1: r + w t + (-v) x t
        pos = r + w * t + np.cross(-v, t)
        wb, vb = qb[:, :1], qb[:, 1:]  # q_p^-1 (x) q_b
        quat = np.hstack((w * wb + np.sum(v * vb, axis=1, keepdims=True),
                          w * vb - wb * v - np.cross(v, vb)))
        return pos, quat

    def _send_poses(self, bodies: list[int], force: bool = False, tol: float = 1e-6) -> int:
        """Set the frames of `bodies` to their relative poses; only what moved by more than
        `tol` is sent (a viser property write costs ~0.1 ms and one message per viewer).
        Returns the number of properties sent."""
        if not bodies:
            return 0
        ids = np.asarray(bodies)
        pos, quat = self.relative_poses(ids)
        rows = self._row[ids]
        moved_pos = force | (np.abs(pos - self._sent_pos[rows]).max(axis=1) > tol)
        moved_quat = force | (np.abs(quat - self._sent_quat[rows]).max(axis=1) > tol)
        for k in np.flatnonzero(moved_pos):
            self.bodies[bodies[k]].position = self._sent_pos[rows[k]] = pos[k]
        for k in np.flatnonzero(moved_quat):
            self.bodies[bodies[k]].wxyz = self._sent_quat[rows[k]] = quat[k]
        return int(moved_pos.sum() + moved_quat.sum())

    def _add_geom(self, g: int):
        m, s = self.model, self.server.scene
        kind = mujoco.mjtGeom(int(m.geom_type[g]))
        body = int(m.geom_bodyid[g])
        if body not in self.body_path:
            return None  # the world's plane: drawn as the grid
        size, colour = m.geom_size[g], _rgb(m.geom_rgba[g])
        name, pose = f"{self.body_path[body]}/geom_{g}", {"position": m.geom_pos[g], "wxyz": m.geom_quat[g]}
        if kind == mujoco.mjtGeom.mjGEOM_BOX:
            return s.add_box(name, color=colour, dimensions=2 * size, **pose)
        if kind == mujoco.mjtGeom.mjGEOM_CYLINDER:
            return s.add_cylinder(name, radius=float(size[0]), height=float(2 * size[1]), color=colour, **pose)
        if kind == mujoco.mjtGeom.mjGEOM_SPHERE:
            return s.add_icosphere(name, radius=float(size[0]), color=colour, subdivisions=2, **pose)
        if kind == mujoco.mjtGeom.mjGEOM_CAPSULE:  # along local z, half-length size[1]
            mesh = trimesh.creation.capsule(height=float(2 * size[1]), radius=float(size[0]), count=[12, 12])
            return s.add_mesh_simple(name, vertices=np.asarray(mesh.vertices, np.float32),
                                     faces=np.asarray(mesh.faces, np.uint32), color=colour, **pose)
        if kind == mujoco.mjtGeom.mjGEOM_MESH:  # the Gen3 meshes (vdc_core/meshes.py), in the geom frame
            mid = int(m.geom_dataid[g])
            v0, f0 = int(m.mesh_vertadr[mid]), int(m.mesh_faceadr[mid])
            verts = m.mesh_vert[v0:v0 + int(m.mesh_vertnum[mid])]
            faces = m.mesh_face[f0:f0 + int(m.mesh_facenum[mid])]  # indices into this mesh's vertices
            return s.add_mesh_simple(name, vertices=np.asarray(verts, np.float32),
                                     faces=np.asarray(faces, np.uint32), color=colour, **pose)
        return None  # types the model does not use

    def _add_cut(self, name: str, kind: str, i: int):
        """A cut's frame, fixed in its body: B1..B7 are the link frames, Pc, Pp, EE sites."""
        m = self.model
        body, pose = (i, {}) if kind == "body" else \
            (int(m.site_bodyid[i]), {"position": m.site_pos[i], "wxyz": m.site_quat[i]})
        return self.server.scene.add_frame(f"{self.body_path[body]}/cut_{name}", axes_length=0.12,
                                           axes_radius=0.006, origin_radius=0.025, origin_color=VPF_COLOURS[0],
                                           **pose)

    def _cut_frames(self) -> dict[str, tuple[str, int]]:
        """Cut name -> (kind "site"/"body", id) of its frame in the model."""
        m = self.model
        cuts = {"Pc": ("site", mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "Pc")),
                "Pp": ("site", self.index.pp_site)}
        for i, body in enumerate(ARM_LINKS):
            cuts[f"B{i + 1}"] = ("body", mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, body))
        cuts["EE"] = ("site", self.index.ee_site)
        return cuts

    def _set_qpos(self, d: mujoco.MjData, pose: np.ndarray, q: np.ndarray, phi: np.ndarray | None) -> None:
        ix = self.index
        x, y, yaw = (float(v) for v in pose)
        a = ix.free_qpos
        d.qpos[a:a + 3] = (x, y, PLATFORM.wheel_radius)
        d.qpos[a + 3:a + 7] = (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))
        d.qpos[ix.q_qpos] = q
        if phi is not None:
            d.qpos[ix.phi_qpos] = phi
        mujoco.mj_kinematics(self.model, d)

    def _desired_ee(self, st: PlantState, tel: dict[str, np.ndarray]) -> np.ndarray | None:
        if "e_ee" in tel and np.size(tel["e_ee"]) >= 3:
            return st.ee_pose[:3] + np.ravel(tel["e_ee"])[:3]
        if "e_q" in tel and "e_pose" in tel:
            self._set_qpos(self._desired, st.pose + np.ravel(tel["e_pose"])[:3], _link_q(st) + np.ravel(tel["e_q"])[:7],
                           None)
            return self._desired.site_xpos[self.index.ee_site].copy()
        return None

    def update(self, st: PlantState | None, platform_tel: dict | None = None, vpf: dict | None = None) -> int:
        """Pose the scene from `st` (None: the model's initial pose) and colour the cuts by
        VPF. Returns the number of properties sent (0 while nobody watches)."""
        m, d = self.model, self.data
        with self._lock:
            if st is None:
                mujoco.mj_kinematics(m, d)
            else:
                self._set_qpos(d, st.pose, _link_q(st), st.phi)  # the rotors: exact (truth) or measured
                self.tick = st.tick
                self.paths["ee"].append(st.ee_pose[:3].copy())
                self.paths["mp"].append(np.array([st.pose[0], st.pose[1], 0.01]))
                des = self._desired_ee(st, platform_tel or {})
                if des is not None:
                    self.paths["ee_desired"].append(des)
            if not self.server.get_clients():  # nobody watches: pose only what the API reports
                return 0
            return self.push(vpf)

    def push(self, vpf: dict | None = None) -> int:
        """Send the moved body poses and the changed cut colours (caller holds the lock)."""
        self._pushed.append(time.monotonic())
        n = 0
        with self.server.atomic():
            n += self._send_poses(self.moving)
            for name in self._cuts:
                v = (vpf or {}).get(name)
                colour = VPF_COLOURS[0 if v is None or v == 0 else int(math.copysign(1, v))]
                if self._cut_colour.get(name) != colour:  # each property set is a message
                    self.frames[name].origin_color = self._cut_colour[name] = colour
                    n += 1
        return n

    def draw_paths(self) -> None:
        """Redraw the three paths as line segments (call at a few Hz; nothing is sent while
        nobody watches or the robot has not moved on since the last redraw)."""
        if not self.server.get_clients() or self.tick == self._paths_drawn:
            return
        with self._lock:
            self._paths_drawn = self.tick
            pts = {k: np.array(p) for k, p in self.paths.items() if len(p) >= 2}
        for k, p in pts.items():
            segs = np.stack([p[:-1], p[1:]], axis=1).astype(np.float32)
            h = self.path_handles.get(k)
            if h is not None:  # one property message; a new handle re-derives viser's type hints
                h.points = segs
            else:
                self.path_handles[k] = self.server.scene.add_line_segments(
                    f"/paths/{k}", points=segs, colors=self._path_colours[k], thickness=0.004)

    def show_cuts(self, visible: bool) -> None:
        for f in self.frames.values():
            f.visible = visible

    def snapshot(self) -> dict:
        """World poses the scene shows: tick, platform body, Pc, EE [m] (for tests and the API)."""
        with self._lock:
            d, m = self.data, self.model
            pc = self._cuts["Pc"][1]
            return {"tick": self.tick, "Pc": d.site_xpos[pc].tolist(),
                    "EE": d.site_xpos[self.index.ee_site].tolist(),
                    "geoms": len(self.geoms), "bodies": m.nbody,
                    "paths": {k: len(v) for k, v in self.paths.items()}, "push_hz": self.push_hz()}

    def push_hz(self, over_s: float = 2.0) -> float:
        """Scene updates sent to the viewers per second over the last `over_s` (0: none)."""
        now = time.monotonic()
        t = [x for x in self._pushed if now - x <= over_s]
        return (len(t) - 1) / (t[-1] - t[0]) if len(t) > 2 and t[-1] > t[0] else 0.0
