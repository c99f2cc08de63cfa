"""The disturbance observer (Eqs. 17-19) on the linear model it was designed for, and on the
nonlinear model in the paper's wind."""

import numpy as np
import pytest
from scipy.linalg import expm

from baselines.observer import (
    PAPER_EIGENVALUES,
    PAPER_L,
    DisturbanceObserver,
    design_gain,
    error_dynamics_eigenvalues,
)
from uav_payload_env.integrators import rk5_step
from uav_payload_env.linearize import linearize
from uav_payload_env.params import UAVParams

P = UAVParams()
A, B_U, B_D = linearize(P)
H = 0.002


def run_linear_plant(d_of_t, t_final, observer):
    """Linear model of Eq. 15 integrated with RK5 at 2 ms, observer fed the samples."""
    x = np.zeros(16)
    u_dev = np.zeros(4)
    u = observer.u_hover + u_dev
    observer.reset(x)
    ts, errors = [0.0], [observer.d_hat - d_of_t(0.0)]
    n = round(t_final / H)
    for k in range(n):
        t = k * H
        x = rk5_step(lambda s, xx: A @ xx + B_U @ u_dev + B_D @ d_of_t(s), t, x, H)
        d_hat = observer.update(x, u, H)
        ts.append(t + H)
        errors.append(d_hat - d_of_t(t + H))
    return np.array(ts), np.array(errors)


@pytest.mark.parametrize("channel", range(6))
def test_constant_disturbance_error_follows_eq_19(channel):
    """e_d(t) = expm(-L B_d t) e_d(0) for a constant d (Eq. 19).

    The observer sees the state only at the 2 ms samples and interpolates linearly between them;
    the state is smooth, so this adds an error O(h^2 x_ddot) ~ 1e-6 of the disturbance, and RK5
    adds O(h^5). Tolerance 1e-4 of the step size of d.
    """
    d = np.zeros(6)
    d[channel] = 1.0
    obs = DisturbanceObserver(P, PAPER_L)
    ts, err = run_linear_plant(lambda t: d, 3.0, obs)
    predicted = np.array([expm(obs.F * t) @ (-d) for t in ts])
    np.testing.assert_allclose(err, predicted, atol=1e-4)
    # The observable part, the horizontal components and the sum of the vertical ones, decays at
    # the slowest rate, Re = -4.62; after 3 s that is e^-13.9 ~ 1e-6 times a modal constant (< 20).
    # The split of the vertical force between UAV and payload is unobservable (rank B_d = 5) and
    # with the paper's L it picks up a constant offset from any channel (+-1.3 N here, opposite
    # signs: visible in Fig. 3e-f of the paper and of our reproduction).
    final = err[-1]
    bound = 20 * np.exp(-4.62 * 3.0)
    assert np.max(np.abs(final[[0, 1, 3, 4]])) < bound
    assert abs(final[2] + final[5]) < bound


def test_sinusoidal_disturbance_lags_as_the_transfer_function_predicts():
    """d_hat = (sI - F)^-1 (L B_d) d with F = -L B_d: at 1 rad/s the steady state has the gain and
    phase of that transfer function. After 15 s the slowest transient (e^{-4.62 t}) is 1e-30.
    Sampling and interpolation at 2 ms perturb the response by ~1e-5: tolerance 1e-4."""
    omega = 1.0
    channel = 0
    d = np.zeros(6)
    d[channel] = 1.0
    obs = DisturbanceObserver(P, PAPER_L)
    ts, err = run_linear_plant(lambda t: d * np.sin(omega * t), 15.0, obs)
    d_hat = err + np.outer(np.sin(omega * ts), d)
    G = np.linalg.solve(1j * omega * np.eye(6) - obs.F, -obs.F @ d)  # response to e^{j omega t} d
    tail = ts > 12.0
    expected = np.imag(np.outer(np.exp(1j * omega * ts[tail]), G))  # response to sin = Im(e^{j w t})
    np.testing.assert_allclose(d_hat[tail], expected, atol=1e-4)
    gain = abs(G[channel])
    assert 0.9 < gain < 1.1  # the observer passes 1 rad/s with little attenuation


def test_paper_gain_eigenvalues_and_rank():
    eig = error_dynamics_eigenvalues(PAPER_L)
    # Reproduced: -6.14 +- 9.90j and -4.62 (the paper rounds to two decimals).
    for lam in (-6.14 + 9.90j, -6.14 - 9.90j, -4.62):
        assert np.min(np.abs(eig - lam)) < 0.006
    # The paper's -1.51 +- 6.27j is -15.17 +- 6.28j: a misplaced decimal point.
    for lam in (-15.17 + 6.275j, -15.17 - 6.275j):
        assert np.min(np.abs(eig - lam)) < 0.01
    # B_d has rank 5, so -L B_d is singular for every L: the paper's -7.52 cannot exist.
    assert np.min(np.abs(eig)) < 1e-12
    assert np.min(np.abs(PAPER_EIGENVALUES)) > 1
    assert np.linalg.matrix_rank(B_D) == 5


@pytest.mark.parametrize("bandwidth", [3.0, 8.0, 20.0])
def test_design_gain_places_observable_eigenvalues(bandwidth):
    L = design_gain(P, bandwidth)
    eig = error_dynamics_eigenvalues(L)
    np.testing.assert_allclose(np.sort(eig.real)[:5], -bandwidth, rtol=1e-10)
    assert abs(eig[-1]) < 1e-10
    assert np.all(L[:, :8] == 0)  # acts on velocities only, like Eq. 32


def test_design_gain_rejects_bad_bandwidth():
    with pytest.raises(ValueError, match="bandwidth"):
        design_gain(P, -1.0)


def test_reset_and_bounds():
    obs = DisturbanceObserver(P)
    x0 = np.zeros(16)
    x0[8:11] = [1.0, -2.0, 0.5]
    obs.reset(x0)
    np.testing.assert_allclose(obs.d_hat, 0.0, atol=1e-12)
    obs.reset(x0, d_hat0=np.arange(6.0))
    np.testing.assert_allclose(obs.d_hat, np.arange(6.0), atol=1e-12)
    x_wild = np.full(16, 1e6)
    d_hat = obs.update(x_wild, obs.u_hover, 0.002)
    assert np.all(np.abs(d_hat) <= obs.max_estimate)
    d_nan = obs.update(np.full(16, np.nan), obs.u_hover, 0.002)
    assert np.all(np.isfinite(d_nan))


def test_invalid_gain_shape():
    with pytest.raises(ValueError, match="L must"):
        DisturbanceObserver(P, L=np.zeros((6, 8)))
