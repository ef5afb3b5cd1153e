"""The virtual-stability checker (vdc_core.stability) on MuJoCo closed loops (services
in process): the inequality of eq. (54) per subsystem within the documented discrete-time
excess, VPF cancellation at every cut, mutations that must make the checker fire and name
the subsystem, and required accelerations that are derivatives of the required velocities.
"""

from dataclasses import replace

import numpy as np
import pytest

from experiments.stability import Mutation, run
from vdc_core.gains import PlatformGains
from vdc_core.model import PLATFORM_O_C
from vdc_core.platform import PlatformInputs, PlatformState, make_platform_params, platform_step
from vdc_core.stability import PlatformStability, arm_cuts, arm_subsystems, platform_cuts, platform_subsystems

pytestmark = pytest.mark.cpu  # in one process, no clocks: `make test` runs two at a time

SHORT = 0.4  # [s] fast tests
DT = 1e-3
# (required velocity, the required acceleration the stability terms use), per tick as
# StabilityRun(trace=True) records them: arm bodies (local frames), motor side, task-level
# joint rates, P_p, the platform's body twist, wheel rates and body/wheel twists.
ACCELERATIONS = [("V_r", "dV_r"), ("dphi_r", "ddphi_r"), ("dq_r", "ddq_r"), ("V_r_Pp", "dV_r_Pp"),
                 ("xi_r", "dxi_r"), ("omega_r", "domega_r"), ("V_r_plat", "dV_r_plat")]
FD_TOL = 2e-3  # relative to max |acceleration|: the analytic feedforward parts differ by ~dt/2 |da/dt|


def _violators(rep):
    return {k for k, st in rep["subsystems"].items() if st["violations"]}


def fd_errors(required: dict, skip: int = 20) -> dict[str, float]:
    """max_k |(v_k - v_{k-1}) / dt - a_k| / max |a| per pair (the law differentiates its
    feedback parts exactly in discrete time, so the backward difference is the reference)."""
    out = {}
    for v, a in ACCELERATIONS:
        x, y = np.array(required[v])[skip:], np.array(required[a])[skip:]
        fd = (x[1:] - x[:-1]) / DT
        out[a] = float(np.abs(fd - y[1:]).max() / (np.abs(y).max() + 1e-12))
    return out


def test_short_nominal_run_covers_every_subsystem_and_cancels():
    rep, _ = run("nominal", SHORT)
    assert set(rep["subsystems"]) == set(arm_subsystems()) | set(platform_subsystems())
    assert len(rep["subsystems"]) == 30  # 15 arm + env, 10 platform + 4 wheel-ground contacts
    assert set(rep["cuts"]) == set(arm_cuts()) | set(platform_cuts())
    assert not _violators(rep), rep["subsystems"]
    worst = max(c["cancel_err"] for c in rep["cuts"].values())
    assert worst < 1e-9
    # the cuts carry power (Pc: e^T K_vm e is tiny; C: no contact, f_e_hat starts at 0)
    assert all(c["max_abs_vpf"] > 0 for k, c in rep["cuts"].items() if k not in ("Pc", "C"))


# Mutations. With the scenario's Gen3-like sensor noise, the backward difference of nu
# carries -1/2 De^T M De / dt (exact, always <= 0): 0.4-0.8 W of slack on the distal links
# against 2 e^T K e ~ 0.02 W for a flipped gain, so only the proximal links are caught
# there. Noise-free, every link is (docs/decisions.md 31).
@pytest.mark.parametrize("link", [0, 3, 6])
def test_flipped_link_gain_fires_and_names_the_link(link):
    rep, _ = run("nominal", SHORT, Mutation(link_K_sign=link), noise=False)
    assert f"link{link + 1}" in _violators(rep)
    assert f"link{link + 1}" in rep["flagged"]
    assert not {f"link{i + 1}" for i in range(7) if i != link} & set(rep["flagged"])


def test_flipped_link_gain_fires_with_sensor_noise():
    rep, _ = run("nominal", SHORT, Mutation(link_K_sign=1))
    assert "link2" in rep["flagged"]


def test_wrong_required_acceleration_fires():
    """A biased required acceleration at P_p (not the derivative of V_r) is caught, on the
    links it reaches."""
    rep, _ = run("nominal", SHORT, Mutation(dV_r_bias=0.5), noise=False)
    assert {f"link{i + 1}" for i in range(7)} <= set(rep["flagged"]), rep["flagged"]


def test_contact_force_along_the_free_direction_fires_the_ground_check():
    """A contact map that pushes the wheels along their rollers' free direction breaks eq.
    (45); the wheel-ground subsystems (eqs. 71-72) are the ones named."""
    rep, _ = run("nominal", SHORT, Mutation(contact_free=0.5))
    assert {f"ground_{w}" for w in ("fl", "fr", "bl", "br")} <= set(rep["flagged"])


def test_required_accelerations_are_derivatives_of_required_velocities():
    """Short closed loop; and the same check catches a biased dV_r (it can fail)."""
    _, run_ok = run("nominal", SHORT, trace=True)
    err = fd_errors(run_ok.required)
    assert max(err.values()) < FD_TOL, err
    _, run_bad = run("nominal", 0.1, Mutation(dV_r_bias=0.5), trace=True)
    bad = fd_errors(run_bad.required)
    assert bad["dV_r_Pp"] > 0.1 and bad["dV_r"] > 0.1, bad


@pytest.mark.slow
def test_required_motor_velocity_is_derivative_of_required_motor_angle():
    """Noise-free: phi_r = q_r + LP(tau_td / k_f_hat) differences to dphi_r (decision 48). It
    failed with phi_r from the unfiltered tau_td (the 3 Hz filter's lag), and by 0.68 % of
    max |dphi_r| (a tick of ddq_r) while q_r took dq_r a tick late; it holds to 7e-11 now, so
    the bound is round-off's, not FD_TOL (the feedforward accelerations' dt/2 lag)."""
    _, r = run("nominal", SHORT, trace=True, noise=False)
    x, y = np.array(r.required["phi_r"])[20:], np.array(r.required["dphi_r"])[20:]
    fd = (x[1:] - x[:-1]) / DT
    assert np.abs(fd - y[1:]).max() / np.abs(y).max() < 1e-8


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason="the flexible joints' nu holds 1/2 k_f (u - d)^2 with u = phi_r - q_r, now the "
                   "low-passed tau_td / k_f_hat (decision 48), while eq. (38)'s torque carries tau_td unfiltered: "
                   "likely the rest, as the proof's exact derivatives have no such difference. Noise-free "
                   "nothing masks it: joints 1-7 exceed the excess by up to 6.3e-6 J per 50 ms window (1e-5 "
                   "before decision 48)")
def test_noise_free_nominal_run_holds_the_joint_inequality():
    rep, _ = run("nominal", SHORT, noise=False)
    assert not _violators(rep), {k: v for k, v in rep["subsystems"].items() if v["violations"]}


_TEN_S: dict[str, tuple] = {}


def _ten_second_run(scenario):
    if scenario not in _TEN_S:  # one run per scenario for the tests below
        _TEN_S[scenario] = run(scenario, 10.0, trace=True)
    return _TEN_S[scenario]


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["nominal",
                                      pytest.param("payload", marks=pytest.mark.xdist_group("stability_payload_10s"))])
def test_ten_second_runs_hold_the_inequality(scenario):
    """10 s on the nominal robot and on `payload` (realistic mismatch, an unknown 1.5 kg
    payload the EE estimates must learn, adaptation on): every subsystem within the
    excess (the flexible joints of `payload`: the test below), every cut cancelling to
    1e-9, accelerations = derivatives of velocities."""
    rep, r = _ten_second_run(scenario)
    assert len(rep["subsystems"]) == 30
    assert rep["ticks"] > 0.99 * 2 * 10_000  # both sides, every tick after the warm-up
    bad = _violators(rep) - ({f"joint{i}" for i in range(1, 8)} if scenario == "payload" else set())
    assert not bad, {k: rep["subsystems"][k] for k in bad}
    assert max(c["cancel_err"] for c in rep["cuts"].values()) < 1e-9
    assert set(rep["cuts"]) == set(arm_cuts()) | set(platform_cuts())
    err = fd_errors(r.required)
    assert max(err.values()) < FD_TOL, err


@pytest.mark.slow
@pytest.mark.xdist_group("stability_payload_10s")  # the payload run above, once: one worker runs both
@pytest.mark.xfail(strict=True, reason="the open item of the xfail above (phi_r carries the low-passed tau_td, the "
                   "torque the unfiltered one): since k_f_hat starts at K1 (docs/decisions.md 43) u is 1.68x "
                   "larger, and joints 1, 2, 4 and 6 exceed the excess, joint 2 by up to 1.9e-3 J in 52 windows")
def test_ten_second_payload_run_holds_the_flexible_joints_inequality():
    """Joint 2 missed by 3.6e-5 J in the payload's start-up (docs/decisions.md 36); since a
    joint at rest does not learn its Coulomb friction (decision 39) it held, by 2.5e-5 J. The
    open item of the xfail above grows with u: with k_f_hat at K1 (decision 43) joint 2
    missed again, by 5.8e-4 J with phi_r from the unfiltered tau_td, by 1.9e-3 J (52 windows)
    since decision 48."""
    rep, _ = _ten_second_run("payload")
    assert not _violators(rep), {k: v for k, v in rep["subsystems"].items() if v["violations"]}


def test_the_checkers_reference_model_is_rigid_bodys():
    """The checker's reference world (vdc_core.stability._ref_forces, the law's compiled
    regressor) gives rigid_body's readable definitions on random bodies and motions: the
    net force M a + C(w) V_r and s = Y^T e with regressor_explicit, to round-off; its
    row-wise cross products give np.cross's bits; its closed-form inverses of force
    transforms give np.linalg.inv's to round-off."""
    from vdc_core.rigid_body import coriolis_matrix, mass_matrix, regressor_explicit
    from vdc_core.spatial import motion_cross
    from vdc_core.stability import _cross, _motion_cross, _ref_forces

    rng = np.random.default_rng(7)
    for b in (5, 8):
        theta = rng.normal(size=(b, 10))
        for _ in range(20):
            w, (a, V_r, e) = rng.normal(size=(b, 3)), rng.normal(size=(3, b, 6))
            F, s = _ref_forces(theta, a, V_r, w, e)
            F_ref = (np.einsum("bij,bj->bi", mass_matrix(theta), a)
                     + np.einsum("bij,bj->bi", coriolis_matrix(theta, w), V_r))
            np.testing.assert_allclose(F, F_ref, rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(s, np.einsum("brc,br->bc", regressor_explicit(a, V_r, w), e),
                                       rtol=1e-12, atol=1e-12)
            assert np.array_equal(_cross(w, a[:, :3]), np.cross(w, a[:, :3]))
            np.testing.assert_allclose(_motion_cross(a, V_r), motion_cross(a, V_r), rtol=1e-14, atol=1e-14)
    # the force transforms' inverses in closed form, against LAPACK's
    import pinocchio as pin

    from vdc_core.stability import _inverse
    pin.seed(3)
    U = np.array([pin.SE3.Random().dualAction for _ in range(50)])
    np.testing.assert_allclose(_inverse(U), np.linalg.inv(U), rtol=0, atol=1e-13)


@pytest.mark.parametrize("flip", [False, True])
def test_ground_inequality_of_the_theta_c_law_is_tight_and_a_flipped_update_breaks_it(flip):
    """Eqs. (71)-(72) per tick, random inputs through the platform step itself: with
    theta_c adapting (off its bounds), the wheel-ground residual nu_Ci' - p_Ci is exactly the
    discrete-time excess 1/2 rho_c |s_c|^2 dt (nu against the checker's reference theta_c =
    0, the nominal). With the update's sign flipped it is -2 s_c . theta_c_hat + excess."""
    rho_c = 0.05
    params = make_platform_params(gains=PlatformGains(rho_c=rho_c))
    law = params
    if flip:
        rho = params.rho.copy()
        rho[PLATFORM_O_C:] *= -1.0
        law = replace(params, rho=rho)
    checker = PlatformStability(params)
    rng = np.random.default_rng(11)
    theta = params.theta0.copy()
    theta[PLATFORM_O_C:] = rng.uniform(2.0, 8.0, 8)  # inside (0, upper): no projection
    state = PlatformState(theta=theta)
    for _ in range(3):
        inp = PlatformInputs(twist=rng.normal(size=3) * 0.3, wheel_angle=rng.uniform(-3, 3, 4),
                             wheel_rate=rng.normal(size=4), xi_r=rng.normal(size=3) * 0.3, dxi_r=rng.normal(size=3),
                             omega_r=rng.normal(size=4), domega_r=rng.normal(size=4), F_r_Pp=rng.normal(size=6) * 10)
        theta_in = state.theta.copy()
        state, res = platform_step(law, state, inp)
        t = checker.update(res, inp, theta_in)
    chi_r, chi = res.chi
    e_c = chi_r - chi
    s_c = np.stack([chi_r * e_c, np.sign(chi_r) * e_c], -1)
    th_in = theta_in[PLATFORM_O_C:].reshape(4, 2)
    for i, w in enumerate(("fl", "fr", "bl", "br")):
        r, ex = t.residual[f"ground_{w}"], t.excess[f"ground_{w}"]
        np.testing.assert_allclose(ex, 0.5 * rho_c * (s_c[i] ** 2).sum() * DT, rtol=1e-12)
        # the flipped law steps by -rho s dt: r = -2 s . theta_in + excess (reference theta_c = 0)
        want = ex + (-2.0 * s_c[i] @ th_in[i] if flip else 0.0)
        scale = np.abs(s_c[i] @ th_in[i]) + ex
        assert abs(r - want) < 1e-7 * scale + 1e-12, (w, r, want)
