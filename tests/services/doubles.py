"""Small deterministic stand-ins for the plant and the controllers (transport tests only).

They are chaotic enough that any change of schedule (which tick's input a node used)
changes the trajectory bits, so bit-equality checks really test the scheduling.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from services.nodes import DEFAULT_CONFIG, NodeConfig
from services.nodes.admittance import AdmittanceNode
from services.nodes.arm import ArmNode
from services.nodes.plant import PlantNode
from services.nodes.platform import PlatformNode
from vdc_core.signals import ArmOutput, PlatformOutput, VelocityElement

DT = 1e-3


class DoublePlant:
    def reset(self):
        self.k = 0
        self.x = np.linspace(0.1, 0.7, 7)
        self.v = np.zeros(7)
        self.p = np.zeros(3)
        self.w = np.zeros(4)
        return self._state()

    def _state(self):
        z4 = np.zeros(4)
        return SimpleNamespace(tick=self.k, t=self.k * DT, pose=self.p.copy(), pose_stamp=-np.ones(1),
                               wheel_angle=self.w, wheel_rate=z4 + self.w.sum(), theta=self.x.copy(),
                               dtheta=self.v.copy(), tau_t=np.sin(self.x), motor_current=np.cos(self.x),
                               ft_pp=np.zeros(6), ee_pose=np.r_[self.p, 1, 0, 0, 0])

    def step(self, cmd):
        tau, wv = np.asarray(cmd.tau_arm), np.asarray(cmd.wheel_velocity)
        self.v = self.v + DT * (tau - 3.0 * np.sin(self.x) - 0.2 * self.v)
        self.x = self.x + DT * self.v
        self.w = self.w + DT * wv
        self.p = self.p + DT * np.array([wv.mean(), wv[0] - wv[1], np.cos(self.p[2]) * wv[2]])
        self.k += 1
        return self._state()


class DoublePlatform:
    def __init__(self):
        self.acc = np.zeros(6)

    def get_gains(self):
        return {"kp": 2.0}

    def set_gains(self, g):
        if not 0 <= float(g.get("kp", 2.0)) <= 10:
            raise ValueError("gain 'kp' outside [0, 10]")
        return {"kp": float(g.get("kp", 2.0))}

    def initial_velocity_element(self, meas):
        z = np.zeros(6)
        return VelocityElement(V=z, V_r=z, dV_r=z, q_r=np.asarray(meas.q).copy(), dq_r=np.zeros(7), ddq_r=np.zeros(7))

    def step(self, meas, F, telemetry=True):
        self.acc = 0.9 * self.acc + np.tanh(F) + 0.01 * meas.t
        V = np.r_[0.5 * meas.pose, self.acc[:3]]
        ve = VelocityElement(V=V, V_r=V + 0.1 * self.acc, dV_r=np.sin(self.acc), q_r=np.cos(meas.q),
                             dq_r=0.1 * np.sin(meas.q * 3), ddq_r=np.zeros(7))
        tau_w = np.array([self.acc[0], -self.acc[1], self.acc[2], np.sin(meas.t * 5)])
        return PlatformOutput(velocity=ve, tau_wheels=tau_w, telemetry={"acc": self.acc.copy()})


class DoubleArm:
    def __init__(self):
        self.i = np.zeros(7)

    def step(self, meas, vel, telemetry=True, ticks=1):
        e = vel.q_r - meas.theta
        self.i = self.i + DT * e
        tau = 20 * e - 2 * meas.dtheta + 5 * self.i + 0.3 * vel.V_r[0]
        F = np.r_[tau[:3], np.sin(tau[3:6])]
        return ArmOutput(tau=tau, F_r_Pp=F, telemetry={"e": e})


class DoubleAdmittance:
    def __init__(self):
        self.v = np.zeros(4)

    def get_gains(self):
        return {"damping": 1.0}

    def set_gains(self, g):
        return self.get_gains()

    def step(self, tau):
        self.v = (self.v + DT * np.asarray(tau)) / (1 + DT)
        return self.v.copy()


def make_node(name: str, cfg: NodeConfig = DEFAULT_CONFIG, **kw):
    """`--node-factory tests.services.doubles:make_node`."""
    if name == "plant":
        node = PlantNode(cfg, plant=DoublePlant(), **kw)
        if node.n_ticks is None and cfg.duration is None:
            node.n_ticks = None
        return node
    return {"platform": lambda: PlatformNode(cfg, controller=DoublePlatform()),
            "arm": lambda: ArmNode(cfg, controller=DoubleArm()),
            "admittance": lambda: AdmittanceNode(cfg, controller=DoubleAdmittance())}[name]()
