"""Linear stability: the leading eigenvalue of every root against the independent oracle's
(another discretisation of the same linearised energy equation: nodes instead of cells,
the trapezoidal rule instead of RK4 for the pressure, central differences instead of
autodiff for the Jacobian; its grid convergence is recorded in oracle.py)."""

import jax
import jax.numpy as jnp
import numpy as np
import oracle
import pytest

import jaxchute as jc
from jaxchute._stability import leading_eigenvalue_on_cells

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


# (three grids, three small programs: slow until 2026-12-25, when the default run had room)
def test_the_verdict_does_not_depend_on_the_weight_or_the_grid(paper):
    """The dynamics are phi dt/dtime = E(t): diag(phi)^-1 J is their linearisation, J alone
    (the weight "one") another matrix with other eigenvalues. docs/numerics.md says that
    the verdict depends on neither the weight nor the grid (64 to 256 cells): checked at
    every root of the four-root point (40, 22.5 deg), on the oracle's steady temperatures
    (its roots and trajectories, sampled at the cell centres)."""
    H, th = 40.0, np.deg2rad(22.5)
    roots = oracle.roots(H, th)
    expected = np.array([False, False, False, True])  # the largest root alone is stable
    for n_cells, weight in [(128, "one"), (64, "phi"), (256, "phi")]:
        z = (np.arange(n_cells) + 0.5) * H / n_cells  # cell centres, bottom first
        t = np.stack([oracle.shoot(r, H, th, dense=z[::-1])[::-1, 1] for r in roots])
        lam = jax.jit(
            jax.vmap(lambda t_: leading_eigenvalue_on_cells(t_, H, th, paper, weight))  # noqa: B023
        )(jnp.asarray(t))
        np.testing.assert_array_equal(np.asarray(lam) < 0, expected, err_msg=f"{n_cells} {weight}")


def test_below_a_bound_is_the_shifted_spectrums_sign(paper):
    """`leading_eigenvalue_is_below` (the thick fold's marginal check) against the oracle's
    leading eigenvalue at every root of (40, 22.5 deg), on the oracle's own steady
    temperatures: true for a bound above it, false below, the bound 2e-3 of |lambda| (plus
    the 1e-3 relative agreement of the two grids) away on either side."""
    from jaxchute._stability import leading_eigenvalue_is_below

    H, th = 40.0, np.deg2rad(22.5)
    roots = oracle.roots(H, th)
    lam = np.array([oracle.leading_eigenvalue(r, H, th, n=200) for r in roots])
    z = (np.arange(128) + 0.5) * H / 128  # cell centres, bottom first
    t = np.stack([oracle.shoot(r, H, th, dense=z[::-1])[::-1, 1] for r in roots])
    margin = 3e-3 * np.abs(lam)
    bounds = np.concatenate([lam + margin, lam - margin])
    below = jax.jit(jax.vmap(lambda t_, c: leading_eigenvalue_is_below(t_, H, th, paper, c)))(
        jnp.asarray(np.concatenate([t, t])), jnp.asarray(bounds)
    )
    expected = np.concatenate([np.ones(len(roots), bool), np.zeros(len(roots), bool)])
    np.testing.assert_array_equal(np.asarray(below), expected)
