"""Linear stability: the leading eigenvalue of every root against the independent oracle's
(another discretisation of the same linearised energy equation: nodes instead of cells,
the trapezoidal rule instead of RK4 for the pressure, central differences instead of
autodiff for the Jacobian; its grid convergence is recorded in oracle.py)."""

import jax.numpy as jnp
import numpy as np
import oracle
import pytest

import jaxchute as jc

CASES = [(40.0, 22.5), (40.0, 26.5), (40.0, 20.55), (11.0, 22.0)]


@pytest.mark.parametrize("H,theta", CASES)
def test_leading_eigenvalue_of_every_root_matches_the_oracle(H, theta, paper):
    states = jc.flowing_states(H, theta, paper)
    n = int(states.n_roots)
    th = np.deg2rad(theta)
    roots = oracle.roots(H, th)
    assert n == len(roots) >= 2
    expected = np.array([oracle.leading_eigenvalue(r, H, th, n=200) for r in roots])
    lam = np.asarray(states.max_eigenvalue[:n])
    # both second order in the grid (128 cells here, 200 nodes there); they agree to 2e-4
    # relative at (40, 26.5 deg), where the oracle's own n = 200 -> 800 moves them by 2.5e-4
    np.testing.assert_allclose(lam, expected, rtol=1e-3)
    np.testing.assert_array_equal(np.asarray(states.stable[:n]), expected < 0)
    assert int(jnp.sum(states.stable)) == 1  # one stable state (the largest tH) at each
