"""The linear stability classification does not depend on the weight or the resolution."""

import equinox as eqx
import jax.numpy as jnp
import numpy as np
import pytest

import jaxchute as jc
from jaxchute._stability import leading_eigenvalue as _leading_eigenvalue

leading_eigenvalue = eqx.filter_jit(_leading_eigenvalue)


@pytest.mark.parametrize("H,theta", [(40.0, 22.5), (40.0, 20.55), (11.0, 22.0)])
def test_classification_independent_of_weight_and_grid(H, theta, paper):
    states = jc.flowing_states(H, theta, paper)
    n = int(states.n_roots)
    assert n >= 2
    th = jnp.deg2rad(theta)
    for i in range(n):
        x = jnp.log(states.tH[i])
        lam = float(states.max_eigenvalue[i])
        lam_one = float(leading_eigenvalue(x, H, th, paper, jc.Options(), weight="one"))
        lam_coarse = float(leading_eigenvalue(x, H, th, paper, jc.Options(n_cells=64)))
        lam_fine = float(leading_eigenvalue(x, H, th, paper, jc.Options(n_cells=256)))
        assert np.sign(lam) == np.sign(lam_one) == np.sign(lam_coarse) == np.sign(lam_fine)
        # second-order finite volumes: the leading eigenvalue converges with the grid
        assert abs(lam - lam_fine) < 0.02 * max(abs(lam_fine), 0.05)
    assert int(jnp.sum(states.stable)) == 1
