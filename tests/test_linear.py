"""The named linear model and the one discretiser (mjfault.linear)."""

import numpy as np
import pytest
from scipy.linalg import expm

from mjfault.errors import ConfigError
from mjfault.linear import LinearModel, Signal, discretize


def _rk4(f, x, dt, n=2000):
    h = dt / n
    for i in range(n):
        tau = i * h
        k1 = f(tau, x)
        k2 = f(tau + h / 2, x + h / 2 * k1)
        k3 = f(tau + h / 2, x + h / 2 * k2)
        k4 = f(tau + h, x + h * k3)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


def test_zoh_and_foh_together_are_exact():
    rng = np.random.default_rng(1)
    A = np.array([[-3.0, 1.0], [-2.0, -5.0]])
    Bw, Bz = rng.normal(size=(2, 1)), rng.normal(size=(2, 2))
    dt = 0.05
    Phi, Gw, G0, G1 = discretize(A, dt, zoh=Bw, foh=Bz)
    x0, w, z0, z1 = rng.normal(size=2), rng.normal(size=1), rng.normal(size=2), rng.normal(size=2)
    x = _rk4(lambda tau, x: A @ x + Bw @ w + Bz @ (z0 + (z1 - z0) * tau / dt), x0, dt)
    # RK4 at h = 2.5e-5 is exact to round-off on this scale (error ~ h^4)
    np.testing.assert_allclose(Phi @ x0 + Gw @ w + G0 @ z0 + G1 @ (z1 - z0), x, atol=1e-12)


def test_zoh_alone_is_the_two_block_exponential_bit_for_bit():
    """What the observers used before there was one discretiser: the refactor kept their bits."""
    rng = np.random.default_rng(2)
    A, B, dt = rng.normal(size=(4, 4)), rng.normal(size=(4, 3)), 1e-3
    M = np.zeros((7, 7))
    M[:4, :4], M[:4, 4:] = A, B
    E = expm(M * dt)
    Phi, Gamma, G0, G1 = discretize(A, dt, zoh=B)
    assert Phi.tobytes() == E[:4, :4].tobytes() and Gamma.tobytes() == E[:4, 4:].tobytes()
    assert G0.shape == (4, 0) and G1.shape == (4, 0)


def test_sample_holds_every_input_kind():
    s = lambda *names: tuple(Signal(n, "1") for n in names)  # noqa: E731
    m = LinearModel(A=-np.eye(2), B=np.ones((2, 1)), C=np.eye(2), D=np.zeros((2, 1)),
                    states=s("a", "b"), inputs=s("u"), outputs=s("a", "b"),
                    E=np.array([[1.0], [0.0]]), faults=s("f"))
    d = m.sample(0.1)
    assert d.Gamma.shape == (2, 2)  # u and f
    np.testing.assert_allclose(d.Phi, np.exp(-0.1) * np.eye(2), rtol=1e-14)
    np.testing.assert_allclose(d.Gamma[:, 1], [1 - np.exp(-0.1), 0.0], rtol=1e-12)
    foh = m.sample(0.1, "foh")
    np.testing.assert_allclose(foh.Gamma0, d.Gamma, rtol=1e-12)  # the start value held: ZOH
    assert m.state_names == ("a", "b") and m.G.shape == (2, 0)
    with pytest.raises(ConfigError, match="method = 'tustin'"):
        m.sample(0.1, "tustin")


def test_shapes_are_checked_against_the_names():
    s = (Signal("x", "m"),)
    with pytest.raises(ConfigError, match="B has shape"):
        LinearModel(A=np.zeros((1, 1)), B=np.zeros((2, 1)), C=np.zeros((1, 1)), D=np.zeros((1, 1)),
                    states=s, inputs=s, outputs=s)
