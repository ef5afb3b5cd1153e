"""Closed-loop tracking on the MuJoCo plant (noise on): the paper's Table III and EE figures.

The controllers and the plant are wired in one process here. tests/services runs the same
loop as separate processes and checks that the results are identical.
"""

import numpy as np
import pytest

from plant_sim.plant import Plant, PlantCommand
from vdc_core.controllers import ArmController, PlatformController, WheelAdmittance
from vdc_core.signals import ArmMeasurement, PlatformMeasurement


def _run(trajectory: str, seconds: float):
    plant = Plant(noise=True, seed=1)
    st = plant.reset()
    plat, arm, adm = PlatformController(trajectory), ArmController(), WheelAdmittance()
    F_r_Pp, err = np.zeros(6), []
    for _ in range(int(seconds * 1000)):
        pm = PlatformMeasurement(st.t, st.pose, st.twist, st.wheel_angle, st.wheel_rate, st.q, st.dq)
        out_p = plat.step(pm, F_r_Pp)
        out_a = arm.step(ArmMeasurement(st.q, st.dq, st.phi, st.dphi), out_p.velocity, telemetry=False)
        F_r_Pp = out_a.F_r_Pp  # reaches the platform one tick late
        st = plant.step(PlantCommand(out_a.tau, adm.step(out_p.tau_wheels)))
        tel = out_p.telemetry
        err.append(np.concatenate([tel.get("e_q", tel.get("e_ee")), tel.get("e_pose", np.zeros(3))]))
        assert np.all(np.isfinite(err[-1]))
    return np.array(err)


@pytest.mark.slow
def test_joint_trajectory_meets_table_iii():
    """eq. (87), T = 20 s: RMS errors at most the paper's VDC row of Table III."""
    E = _run("joint", 20.0)
    rms = np.sqrt((E**2).mean(axis=0))
    assert rms[1] <= 1.2e-3 and rms[3] <= 7e-4 and rms[5] <= 9e-4  # joints 2, 4, 6 [rad]
    assert rms[7] <= 0.71e-3  # platform x [m]
    assert np.abs(E[:, :7]).max() <= 2.1e-3  # the paper's max joint error with VDC [rad]


@pytest.mark.slow
def test_ee_trajectory_meets_section_v_c():
    """Section V-C circle: max EE error within the paper's VDC figures (y 1.51 mm, z 3.02 mm)."""
    E = _run("ee", 15.0)
    assert np.abs(E[:, 1]).max() <= 1.51e-3 and np.abs(E[:, 2]).max() <= 3.02e-3


@pytest.mark.slow
def test_dual_tracking_scenario_1_meets_table_iv():
    """Section V-D scenario 1 (one 20 s period): EE and platform errors within Table IV.

    L2 (RMS) over the whole run; e_M after the first 0.5 s, because the reference starts
    with a velocity step (0.063 m/s for the EE in x and for the platform in y) whose
    transient peaks at 3.4 mm / 2.8 mm in the first 0.1 s.
    """
    E = _run("dual1", 20.0)
    rms = np.sqrt((E**2).mean(axis=0))
    assert rms[0] <= 0.77e-3 and rms[1] <= 0.48e-3  # L2, EE x and y [m]
    assert rms[3] <= 1.13e-3 and rms[4] <= 0.83e-3  # L2, platform x and y [m]
    late = np.abs(E[500:])
    assert late[:, 0].max() <= 2.56e-3 and late[:, 1].max() <= 1.08e-3  # e_M, EE x and y
    assert late[:, 3].max() <= 1.89e-3 and late[:, 4].max() <= 1.57e-3  # e_M, platform x and y


@pytest.mark.slow
def test_schedule_tracking_cost_is_small():
    """The lockstep schedules through the service nodes (MuJoCo plant, noise on), eq. (87)
    for 6 s: pipelining (velocity element, wheel velocity one tick late) and the delayed
    schedule (also the arm torque) cost at most 10 % / 30 % of joint RMS error over the
    serial schedule, and all stay inside the paper's VDC row of Table III."""
    from services.inprocess import run_lockstep
    from services.nodes import NodeConfig, schedule_fields

    rms = {}
    for name in ("serial", "pipelined", "delayed"):
        r = run_lockstep(NodeConfig(duration=6.0, **schedule_fields(name)))
        ref = r["nodes"][1].controller.reference
        E = np.array([ref.desired(s.t).q - s.q for s in r["states"]])
        rms[name] = np.sqrt((E**2).mean(axis=0))
        assert np.all(np.isfinite(E))
    assert np.all(rms["pipelined"] <= 1.10 * rms["serial"] + 1e-6), rms
    assert np.all(rms["delayed"] <= 1.30 * rms["serial"] + 1e-6), rms
    for name, e in rms.items():
        assert e[1] <= 1.2e-3 and e[3] <= 7e-4 and e[5] <= 9e-4, (name, e)
