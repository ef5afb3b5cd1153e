"""Sliding mode with an online-adapted RBF network for the unknown dynamics.

    s = e_dot + lam e
    u = m (ddr + lam e_dot) + K s + W_hat^T phi(z) + eta sat(s / phi_s)
    W_hat_dot = Gamma (phi(z) s^T - sigma W_hat),  |W_hat| <= w_max  (e-modification, projection)

phi(z) are Gaussian radial basis functions of the network input z (for the arm the
joint positions and required rates, so the network can learn gravity, Coriolis and
friction; for the platform the pose rates), plus a constant unit neuron that carries
the static part (gravity at the start). The centres are fixed and spread over the
working range; only the output weights adapt.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vdc_core.baselines.asmc import sat


@dataclass(frozen=True)
class NnsmcParams:
    """Attributes:
        lam, K, m, eta, phi_s: per axis (n,), as AsmcParams (eta: fixed switching gain [u]).
        centres: RBF centres (N, d) in input units; width: Gaussian width (d,) [input units].
        gamma: weight adaptation rate; sigma: e-modification [1/s]; w_max: weight bound [u].
    """

    lam: np.ndarray
    K: np.ndarray
    m: np.ndarray
    eta: np.ndarray
    phi_s: np.ndarray
    centres: np.ndarray
    width: np.ndarray
    gamma: float
    sigma: float
    w_max: float


@dataclass
class NnsmcState:
    """Attributes: W: output weights (N + 1, n) [u] (last row: the unit neuron)."""

    W: np.ndarray


def rbf_features(p: NnsmcParams, z: np.ndarray) -> np.ndarray:
    """phi(z): N Gaussians exp(-|(z - c) / width|^2 / 2) and a trailing 1, shape (N + 1,)."""
    d = (z[None, :] - p.centres) / p.width
    return np.append(np.exp(-0.5 * np.einsum("ij,ij->i", d, d)), 1.0)


def nnsmc_step(p: NnsmcParams, st: NnsmcState, e: np.ndarray, de: np.ndarray, ddr: np.ndarray, z: np.ndarray,
               dt: float) -> tuple[NnsmcState, np.ndarray]:
    """One tick with network input z (d,): (new state, command u (n,))."""
    s = de + p.lam * e
    f = rbf_features(p, z)
    u = p.m * (ddr + p.lam * de) + p.K * s + f @ st.W + p.eta * sat(s / p.phi_s)
    W = np.clip(st.W + p.gamma * (np.outer(f, s) - p.sigma * st.W) * dt, -p.w_max, p.w_max)
    return NnsmcState(W), u
